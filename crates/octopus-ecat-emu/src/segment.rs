//! A line of emulated SubDevices answering EtherCAT frames (EtherType
//! 0x88A4) in place, as the frame would come back from a real segment,
//! and the per-cycle call into the plant that moves the drives.

use crate::drive::DriveConfig;
use crate::esc::{EscDevice, HOP_DELAY_NS, Logical};
use crate::layout::reg;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand};

/// EtherType of EtherCAT.
pub const ETHERCAT_ETHERTYPE: u16 = 0x88A4;
const ETH_HEADER: usize = 14;
const PDU_HEADER: usize = 10;

/// Datagram command codes (ETG1000.4 table 14).
pub mod cmd {
    /// No operation.
    pub const NOP: u8 = 0;
    /// Auto-increment physical read.
    pub const APRD: u8 = 1;
    /// Auto-increment physical write.
    pub const APWR: u8 = 2;
    /// Auto-increment physical read/write.
    pub const APRW: u8 = 3;
    /// Configured-address physical read.
    pub const FPRD: u8 = 4;
    /// Configured-address physical write.
    pub const FPWR: u8 = 5;
    /// Configured-address physical read/write.
    pub const FPRW: u8 = 6;
    /// Broadcast read.
    pub const BRD: u8 = 7;
    /// Broadcast write.
    pub const BWR: u8 = 8;
    /// Broadcast read/write.
    pub const BRW: u8 = 9;
    /// Logical read.
    pub const LRD: u8 = 10;
    /// Logical write.
    pub const LWR: u8 = 11;
    /// Logical read/write.
    pub const LRW: u8 = 12;
    /// Auto-increment read, multiple write.
    pub const ARMW: u8 = 13;
    /// Configured-address read, multiple write.
    pub const FRMW: u8 = 14;
}

/// Counters of what the segment saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SegmentStats {
    /// Frames answered.
    pub frames: u64,
    /// Frames dropped as malformed or not EtherCAT.
    pub rejected: u64,
    /// Process-data cycles (plant steps).
    pub cycles: u64,
    /// Plant exchanges that returned an error.
    pub plant_errors: u64,
}

/// The emulated segment: devices in line order, the first nearest the
/// MainDevice. Device `k` (k < 18) drives axis `k`.
pub struct Segment {
    devices: Vec<EscDevice>,
    plant: Box<dyn DriveBus + Send>,
    commands: [DriveCommand; AXIS_COUNT],
    feedback: BusFeedback,
    stats: SegmentStats,
}

impl std::fmt::Debug for Segment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Segment")
            .field("devices", &self.devices.len())
            .field("stats", &self.stats)
            .finish()
    }
}

impl Segment {
    /// A line of drives with `configs` (in line order) moving `plant`.
    /// Devices beyond the 18th answer the bus but drive no axis.
    pub fn new(configs: Vec<DriveConfig>, mut plant: Box<dyn DriveBus + Send>) -> Self {
        let n = configs.len();
        let mut devices: Vec<EscDevice> = configs
            .into_iter()
            .enumerate()
            .map(|(i, c)| EscDevice::new(c, i))
            .collect();
        for (i, d) in devices.iter_mut().enumerate() {
            d.set_line_end(i + 1 == n);
        }
        let commands = [DriveCommand::default(); AXIS_COUNT];
        let mut feedback = BusFeedback::default();
        // Power-on: the drives read the plant's actual values once.
        let _ = plant.exchange(&commands, &mut feedback);
        let mut s = Segment {
            devices,
            plant,
            commands,
            feedback,
            stats: SegmentStats::default(),
        };
        s.apply_feedback();
        s
    }

    /// The 18 drives of `desc` (its position scaling and motor data), in
    /// axis order, moving `plant`.
    pub fn for_robot(
        desc: &octopus_robot::RobotDescription,
        plant: Box<dyn DriveBus + Send>,
    ) -> Self {
        let c = DriveConfig::from_description(&desc.drive);
        let configs = (0..AXIS_COUNT)
            .map(|i| {
                let mut c = c.clone();
                c.identity.serial = i as u32 + 1;
                c
            })
            .collect();
        Segment::new(configs, plant)
    }

    /// Number of devices.
    pub fn len(&self) -> usize {
        self.devices.len()
    }

    /// Whether the segment has no devices.
    pub fn is_empty(&self) -> bool {
        self.devices.is_empty()
    }

    /// Device at line position `i`.
    pub fn device(&self, i: usize) -> &EscDevice {
        &self.devices[i]
    }

    /// Device at line position `i`, for fault injection.
    pub fn device_mut(&mut self, i: usize) -> &mut EscDevice {
        &mut self.devices[i]
    }

    /// What the segment has done so far.
    pub fn stats(&self) -> SegmentStats {
        self.stats
    }

    /// The commands the plant last received (SI), per axis.
    pub fn last_commands(&self) -> &[DriveCommand; AXIS_COUNT] {
        &self.commands
    }

    /// Runs the time-driven parts (watchdogs) without a frame.
    pub fn tick(&mut self, now_ns: u64) {
        for d in &mut self.devices {
            d.check_watchdog(now_ns);
        }
    }

    /// Processes one Ethernet frame in place, as it passes through the
    /// line and returns: datagrams executed, working counters incremented,
    /// the source MAC marked locally administered by the first device.
    /// `now_ns` is the segment's time base (DC clocks, watchdog). Returns
    /// false (and leaves the frame alone) for frames that are not valid
    /// EtherCAT; a real segment would drop those.
    pub fn process_frame(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        if !self.valid(frame) {
            self.stats.rejected += 1;
            return false;
        }
        self.tick(now_ns);
        frame[6] |= 0x02;
        let hdr = u16::from_le_bytes([frame[ETH_HEADER], frame[ETH_HEADER + 1]]);
        let len = (hdr & 0x07FF) as usize;
        let end = ETH_HEADER + 2 + len;
        let mut at = ETH_HEADER + 2;
        while at + PDU_HEADER + 2 <= end {
            let dlen = (u16::from_le_bytes([frame[at + 6], frame[at + 7]]) & 0x07FF) as usize;
            let more = frame[at + 7] & 0x80 != 0;
            if at + PDU_HEADER + dlen + 2 > end {
                break;
            }
            let (head, rest) = frame[at..].split_at_mut(PDU_HEADER);
            let (data, wkc_bytes) = rest.split_at_mut(dlen);
            let mut wkc = u16::from_le_bytes([wkc_bytes[0], wkc_bytes[1]]);
            self.datagram(head, data, &mut wkc, now_ns);
            wkc_bytes[..2].copy_from_slice(&wkc.to_le_bytes());
            at += PDU_HEADER + dlen + 2;
            if !more {
                break;
            }
        }
        self.stats.frames += 1;
        if self
            .devices
            .iter_mut()
            .fold(false, |any, d| d.take_outputs_written() | any)
        {
            self.cycle();
        }
        true
    }

    fn valid(&self, frame: &[u8]) -> bool {
        if frame.len() < ETH_HEADER + 2 + PDU_HEADER + 2 {
            return false;
        }
        if u16::from_be_bytes([frame[12], frame[13]]) != ETHERCAT_ETHERTYPE {
            return false;
        }
        let hdr = u16::from_le_bytes([frame[ETH_HEADER], frame[ETH_HEADER + 1]]);
        let len = (hdr & 0x07FF) as usize;
        hdr >> 12 == 1 && ETH_HEADER + 2 + len <= frame.len()
    }

    fn datagram(&mut self, head: &mut [u8], data: &mut [u8], wkc: &mut u16, now_ns: u64) {
        let command = head[0];
        let adp = u16::from_le_bytes([head[2], head[3]]);
        let ado = u16::from_le_bytes([head[4], head[5]]);
        let logical = u32::from_le_bytes([head[2], head[3], head[4], head[5]]);
        let n = self.devices.len();
        let mut position_addr = adp;
        for i in 0..n {
            let dev = &mut self.devices[i];
            dev.prepare(now_ns, i);
            let addressed_ap = position_addr == 0;
            let addressed_fp = dev.station_address() == adp;
            match command {
                cmd::APRD | cmd::FPRD
                    if (command == cmd::APRD && addressed_ap)
                        || (command == cmd::FPRD && addressed_fp) =>
                {
                    dev.read(ado, data, false);
                    *wkc += 1;
                }
                cmd::APWR | cmd::FPWR
                    if (command == cmd::APWR && addressed_ap)
                        || (command == cmd::FPWR && addressed_fp) =>
                {
                    dev.write(ado, data, now_ns, i);
                    *wkc += 1;
                }
                cmd::APRW | cmd::FPRW
                    if (command == cmd::APRW && addressed_ap)
                        || (command == cmd::FPRW && addressed_fp) =>
                {
                    let w = data.to_vec();
                    dev.read(ado, data, false);
                    dev.write(ado, &w, now_ns, i);
                    *wkc += 3;
                }
                cmd::BRD => {
                    dev.read(ado, data, true);
                    *wkc += 1;
                }
                cmd::BWR => {
                    dev.write(ado, data, now_ns, i);
                    *wkc += 1;
                }
                cmd::BRW => {
                    let w = data.to_vec();
                    let mut r = vec![0u8; data.len()];
                    dev.read(ado, &mut r, false);
                    dev.write(ado, &w, now_ns, i);
                    for (d, v) in data.iter_mut().zip(r) {
                        *d |= v;
                    }
                    *wkc += 3;
                }
                cmd::ARMW | cmd::FRMW => {
                    let me = if command == cmd::ARMW {
                        addressed_ap
                    } else {
                        addressed_fp
                    };
                    if me {
                        dev.read(ado, data, false);
                    } else {
                        dev.write(ado, data, now_ns, i);
                    }
                    *wkc += 1;
                }
                cmd::LRD => *wkc += dev.logical(Logical::Read, logical, data, now_ns, i),
                cmd::LWR => *wkc += dev.logical(Logical::Write, logical, data, now_ns, i),
                cmd::LRW => *wkc += dev.logical(Logical::ReadWrite, logical, data, now_ns, i),
                _ => {}
            }
            if matches!(command, cmd::APRD | cmd::APWR | cmd::APRW | cmd::ARMW) {
                position_addr = position_addr.wrapping_add(1);
            }
        }
        if matches!(command, cmd::APRD | cmd::APWR | cmd::APRW | cmd::ARMW) {
            head[2..4].copy_from_slice(&position_addr.to_le_bytes());
        }
        // A write to the port-0 receive time latches every port: the frame
        // comes back through port 1 after visiting everything downstream.
        let writes = matches!(command, cmd::BWR | cmd::APWR | cmd::FPWR);
        if writes
            && ado <= reg::DC_TIME_PORT0
            && ado as usize + data.len() > reg::DC_TIME_PORT0 as usize
        {
            for i in 0..n.saturating_sub(1) {
                let back = 2 * (n - 1 - i) as u64 * HOP_DELAY_NS;
                let t = self.devices[i].local_time_at(now_ns, i) + back;
                self.devices[i].latch_port1(t);
            }
        }
    }

    fn cycle(&mut self) {
        for (i, d) in self.devices.iter_mut().enumerate().take(AXIS_COUNT) {
            self.commands[i] = if d.apply_outputs() {
                d.drive.command()
            } else {
                // Outputs in safe state: power stage off, hold position.
                DriveCommand {
                    target_position_m: self.feedback.axes[i].position_m,
                    control_word: octopus_bus::cia402::ControlWord::DISABLE_VOLTAGE,
                    mode: d.drive.command().mode,
                }
            };
        }
        if self
            .plant
            .exchange(&self.commands, &mut self.feedback)
            .is_err()
        {
            self.stats.plant_errors += 1;
        }
        self.stats.cycles += 1;
        self.apply_feedback();
    }

    fn apply_feedback(&mut self) {
        for (i, d) in self.devices.iter_mut().enumerate().take(AXIS_COUNT) {
            d.drive.apply_feedback(&self.feedback.axes[i]);
            d.refresh_inputs();
        }
    }
}
