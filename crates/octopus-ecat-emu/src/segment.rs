//! A line of emulated SubDevices answering EtherCAT frames (EtherType
//! 0x88A4) in place, as the frame would come back from a real segment,
//! and the per-cycle call into the plant that moves the drives.

use crate::drive::DriveConfig;
use crate::esc::{EscDevice, HOP_DELAY_NS, Logical};
use crate::layout::reg;
use octopus_bus::{AXIS_COUNT, BusError, BusFeedback, DriveBus, DriveCommand};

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
    /// Process-data frames whose reply the plant declared lost (a
    /// frame-loss burst of the simulated robot: its exchange timed out).
    pub lost_replies: u64,
}

/// The emulated segment: devices in line order, the first nearest the
/// MainDevice. Device `k` (k < 18) drives axis `k`.
pub struct Segment {
    devices: Vec<EscDevice>,
    plant: Box<dyn DriveBus + Send>,
    commands: [DriveCommand; AXIS_COUNT],
    feedback: BusFeedback,
    stats: SegmentStats,
    /// How much faster the devices' clocks run than the time passed in
    /// (parts per billion).
    clock_rate_offset_ppb: i64,
    /// SYNC0 phase of the reference clock when the last process-data
    /// datagram passed it.
    last_pdi_sync0_phase_ns: Option<u64>,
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
            clock_rate_offset_ppb: 0,
            last_pdi_sync0_phase_ns: None,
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

    /// Power-cycles the whole line, as a segment that was switched off and
    /// on (or whose supply dipped): every device starts again in INIT with
    /// its power-on registers, default PDO mapping and no DC set-up, so the
    /// MainDevice must initialise it from scratch. The devices for which
    /// `present` is false (line positions before the restart) do not come
    /// back, as a drive that failed to boot or a cable cut behind it: the
    /// line closes after the last one present. The plant (the robot) keeps
    /// its state.
    pub fn power_cycle(&mut self, present: impl Fn(usize) -> bool) {
        let configs: Vec<DriveConfig> = self
            .devices
            .iter()
            .enumerate()
            .filter(|&(i, _)| present(i))
            .map(|(_, d)| d.drive.config.clone())
            .collect();
        let n = configs.len();
        self.devices = configs
            .into_iter()
            .enumerate()
            .map(|(i, c)| EscDevice::new(c, i))
            .collect();
        for (i, d) in self.devices.iter_mut().enumerate() {
            d.set_line_end(i + 1 == n);
        }
        self.last_pdi_sync0_phase_ns = None;
        self.apply_feedback();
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

    /// Makes every device's clock run `ppb` parts per billion faster than
    /// the time given to [`process_frame`](Self::process_frame) (negative:
    /// slower), like a segment whose DC reference crystal differs from the
    /// host's: 100 000 ppb (100 ppm) moves SYNC0 100 ns per 1 ms cycle
    /// against the host. Set it before start-up.
    pub fn set_clock_rate_offset_ppb(&mut self, ppb: i64) {
        self.clock_rate_offset_ppb = ppb;
    }

    /// The segment's time at host time `now_ns` (see
    /// [`set_clock_rate_offset_ppb`](Self::set_clock_rate_offset_ppb)).
    pub fn segment_time_ns(&self, now_ns: u64) -> u64 {
        let extra = now_ns as i128 * self.clock_rate_offset_ppb as i128 / 1_000_000_000;
        (now_ns as i128 + extra).max(0) as u64
    }

    /// Where the last process-data datagram (LRW/LRD/LWR) passed the DC
    /// reference clock (the first device) in its SYNC0 cycle: ns since the
    /// last SYNC0 pulse; its lead before the next pulse is the cycle time
    /// minus this. None before SYNC0 is configured. This is the segment's
    /// own view of how the MainDevice's cycle sits against SYNC0.
    pub fn last_pdi_sync0_phase_ns(&self) -> Option<u64> {
        self.last_pdi_sync0_phase_ns
    }

    /// Runs the time-driven parts (watchdogs) without a frame. `now_ns` is
    /// host time, as for [`process_frame`](Self::process_frame).
    pub fn tick(&mut self, now_ns: u64) {
        let now_ns = self.segment_time_ns(now_ns);
        self.tick_at(now_ns);
    }

    fn tick_at(&mut self, now_ns: u64) {
        for d in &mut self.devices {
            d.check_watchdog(now_ns);
        }
    }

    /// Processes one Ethernet frame in place, as it passes through the
    /// line and returns: datagrams executed, working counters incremented,
    /// the source MAC marked locally administered by the first device.
    /// `now_ns` is the host's time; the segment's time base (DC clocks,
    /// watchdog) is derived from it at the set clock rate. Returns
    /// whether the reply goes back to the MainDevice: false (and the frame
    /// left alone) for frames that are not valid EtherCAT, which a real
    /// segment would drop, and false for a frame whose cycle the plant
    /// lost (its exchange timed out: the simulated robot's frame-loss
    /// bursts), so the MainDevice sees a missing reply.
    pub fn process_frame(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        if !self.valid(frame) {
            self.stats.rejected += 1;
            return false;
        }
        let now_ns = self.segment_time_ns(now_ns);
        self.tick_at(now_ns);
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
            return self.cycle();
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
        if matches!(command, cmd::LRW | cmd::LRD | cmd::LWR) {
            self.last_pdi_sync0_phase_ns = self
                .devices
                .first()
                .and_then(|d| d.sync0_phase_ns(now_ns, 0));
        }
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

    /// One plant cycle with the devices' outputs; false if the plant lost
    /// its frame.
    fn cycle(&mut self) -> bool {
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
        let delivered = match self.plant.exchange(&self.commands, &mut self.feedback) {
            Ok(()) => true,
            // The plant's bus lost this cycle's frame (the simulated robot's
            // frame-loss bursts): the reply must not reach the MainDevice.
            Err(BusError::Timeout { .. }) => {
                self.stats.lost_replies += 1;
                false
            }
            Err(_) => {
                self.stats.plant_errors += 1;
                true
            }
        };
        self.stats.cycles += 1;
        self.apply_feedback();
        delivered
    }

    fn apply_feedback(&mut self) {
        for (i, d) in self.devices.iter_mut().enumerate().take(AXIS_COUNT) {
            d.drive.apply_feedback(&self.feedback.axes[i]);
            d.refresh_inputs();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::al::{AlState, code};
    use crate::layout::{self, reg};
    use crate::plant::FollowerPlant;

    #[test]
    fn a_power_cycle_restarts_every_device_and_can_lose_one() {
        let mut s = segment(18);
        s.device_mut(3)
            .inject_al_error(AlState::SafeOp, code::SYNC_ERROR);
        s.power_cycle(|i| i != 7);
        assert_eq!(s.len(), 17);
        for i in 0..17 {
            assert_eq!(s.device(i).al_state(), AlState::Init, "device {i}");
            assert_eq!(s.device(i).al_error(), None, "device {i}");
        }
        s.power_cycle(|_| true);
        assert_eq!(s.len(), 17);
    }

    fn segment(n: usize) -> Segment {
        let desc = octopus_robot::RobotDescription::octopus3();
        let c = DriveConfig::from_description(&desc.drive);
        Segment::new(vec![c; n], Box::new(FollowerPlant::new(&desc, 0.8, 0.02)))
    }

    /// One frame with the given datagrams (command, address, data).
    fn frame(pdus: &[(u8, u32, Vec<u8>)]) -> Vec<u8> {
        let mut f = vec![0xFF; 6];
        f.extend([0x10; 6]);
        f.extend(ETHERCAT_ETHERTYPE.to_be_bytes());
        let mut body = Vec::new();
        for (k, (c, addr, data)) in pdus.iter().enumerate() {
            body.push(*c);
            body.push(k as u8);
            body.extend(addr.to_le_bytes());
            let more = if k + 1 < pdus.len() { 0x8000 } else { 0 };
            body.extend((data.len() as u16 | more).to_le_bytes());
            body.extend([0, 0]);
            body.extend(data);
            body.extend([0, 0]);
        }
        f.extend((body.len() as u16 | 0x1000).to_le_bytes());
        f.extend(body);
        f
    }

    /// (data, wkc) of datagram `k` in a processed frame.
    fn pdu(f: &[u8], k: usize) -> (Vec<u8>, u16) {
        let mut at = 16;
        for _ in 0..k {
            let len = (u16::from_le_bytes([f[at + 6], f[at + 7]]) & 0x7FF) as usize;
            at += 12 + len;
        }
        let len = (u16::from_le_bytes([f[at + 6], f[at + 7]]) & 0x7FF) as usize;
        let data = f[at + 10..at + 10 + len].to_vec();
        (
            data,
            u16::from_le_bytes([f[at + 10 + len], f[at + 11 + len]]),
        )
    }

    fn addr(adp: u16, ado: u16) -> u32 {
        adp as u32 | (ado as u32) << 16
    }

    fn send(s: &mut Segment, pdus: &[(u8, u32, Vec<u8>)]) -> Vec<u8> {
        let mut f = frame(pdus);
        assert!(s.process_frame(&mut f, 0));
        f
    }

    #[test]
    fn broadcast_read_counts_every_device_and_marks_the_source_mac() {
        let mut s = segment(5);
        let f = send(&mut s, &[(cmd::BRD, addr(0, reg::TYPE), vec![0])]);
        assert_eq!(pdu(&f, 0), (vec![0x11], 5));
        assert_eq!(f[6], 0x12, "locally administered bit set");
        assert_eq!(&f[7..12], &[0x10; 5]);
    }

    #[test]
    fn auto_increment_addresses_the_nth_device_and_fixed_address_finds_it_again() {
        let mut s = segment(4);
        // APWR with ADP = -2 reaches the third device.
        let f = send(
            &mut s,
            &[(
                cmd::APWR,
                addr(0u16.wrapping_sub(2), reg::STATION_ADDRESS),
                0x1002u16.to_le_bytes().to_vec(),
            )],
        );
        assert_eq!(pdu(&f, 0).1, 1);
        // Every device incremented the position address on the way.
        assert_eq!(
            u16::from_le_bytes([f[18], f[19]]),
            0u16.wrapping_sub(2).wrapping_add(4)
        );
        assert_eq!(s.device(2).station_address(), 0x1002);
        assert_eq!(s.device(1).station_address(), 0);
        let f = send(
            &mut s,
            &[
                (cmd::FPRD, addr(0x1002, reg::STATION_ADDRESS), vec![0, 0]),
                (cmd::FPRD, addr(0x7777, 0), vec![0]),
            ],
        );
        assert_eq!(pdu(&f, 0), (vec![0x02, 0x10], 1));
        assert_eq!(pdu(&f, 1).1, 0, "nobody has address 0x7777");
    }

    #[test]
    fn a_fast_clock_moves_the_sync0_phase_of_process_data() {
        let mut s = segment(1);
        s.set_clock_rate_offset_ppb(100_000);
        assert_eq!(s.segment_time_ns(1_000_000_000), 1_000_100_000);
        send(
            &mut s,
            &[(cmd::APWR, addr(0, reg::STATION_ADDRESS), vec![0x00, 0x10])],
        );
        let lrw = |s: &mut Segment, host_ns: u64| {
            let mut f = frame(&[(cmd::LRW, 0, vec![0; 4])]);
            assert!(s.process_frame(&mut f, host_ns));
            s.last_pdi_sync0_phase_ns()
        };
        assert_eq!(lrw(&mut s, 0), None, "no SYNC0 configured yet");
        // SYNC0 every 1 ms from system time 0 (the offset register is 0).
        for (r, v) in [
            (reg::DC_SYNC_START, 0u64.to_le_bytes().to_vec()),
            (reg::DC_SYNC0_CYCLE, 1_000_000u32.to_le_bytes().to_vec()),
            (reg::DC_SYNC_ACTIVE, vec![0x03]),
        ] {
            send(&mut s, &[(cmd::FPWR, addr(0x1000, r), v)]);
        }
        // Host cycles of exactly 1 ms: the segment's clock gains 100 ns on
        // each (the device's own fixed clock offset cancels out).
        let p0 = lrw(&mut s, 10_000_000).expect("SYNC0 on");
        assert_eq!(lrw(&mut s, 11_000_000), Some(p0 + 100));
        assert_eq!(lrw(&mut s, 1_010_000_000), Some(p0 + 100_000));
    }

    #[test]
    fn read_multiple_write_distributes_the_reference_value() {
        let mut s = segment(3);
        for i in 0..3u16 {
            send(
                &mut s,
                &[(
                    cmd::APWR,
                    addr(0u16.wrapping_sub(i), reg::STATION_ADDRESS),
                    (0x1000 + i).to_le_bytes().to_vec(),
                )],
            );
        }
        // The MainDevice measured device 2's propagation delay: 2 hops.
        send(
            &mut s,
            &[(
                cmd::FPWR,
                addr(0x1002, reg::DC_TRANSMISSION_DELAY),
                ((2 * HOP_DELAY_NS) as u32).to_le_bytes().to_vec(),
            )],
        );
        // FRMW from the first device's system time: the other two write it.
        let f = send(
            &mut s,
            &[(cmd::FRMW, addr(0x1000, reg::DC_SYSTEM_TIME), vec![0; 8])],
        );
        let (data, wkc) = pdu(&f, 0);
        assert_eq!(wkc, 3);
        let reference = u64::from_le_bytes(data.try_into().unwrap());
        // The others snapped to it plus their delay (ideal PLL): at one
        // instant all clocks agree, so a frame reading them sees device 2's
        // time later by the 2 hops it travelled.
        let f = send(
            &mut s,
            &[
                (cmd::FPRD, addr(0x1000, reg::DC_SYSTEM_TIME), vec![0; 8]),
                (cmd::FPRD, addr(0x1002, reg::DC_SYSTEM_TIME), vec![0; 8]),
            ],
        );
        let t0 = u64::from_le_bytes(pdu(&f, 0).0.try_into().unwrap());
        let t2 = u64::from_le_bytes(pdu(&f, 1).0.try_into().unwrap());
        assert_eq!(t0, reference, "time frozen at now = 0 in this test");
        assert_eq!(t2, t0 + 2 * HOP_DELAY_NS);
    }

    #[test]
    fn malformed_and_foreign_frames_are_dropped() {
        let mut s = segment(2);
        let mut f = frame(&[(cmd::BRD, addr(0, 0), vec![0])]);
        f[12] = 0x08; // IPv4
        assert!(!s.process_frame(&mut f, 0));
        let mut f = frame(&[(cmd::BRD, addr(0, 0), vec![0])]);
        f[14] = 0xFF; // length beyond the frame
        f[15] = 0x17;
        assert!(!s.process_frame(&mut f, 0));
        assert!(!s.process_frame(&mut [0u8; 10], 0));
        assert_eq!(s.stats().rejected, 3);
    }

    fn write_sm(s: &mut Segment, sm: u16, start: u16, len: u16, control: u8) {
        let mut v = Vec::new();
        v.extend(start.to_le_bytes());
        v.extend(len.to_le_bytes());
        v.extend([control, 0, 1, 0]);
        send(s, &[(cmd::FPWR, addr(0x1000, reg::SM0 + 8 * sm), v)]);
    }

    /// The first device gets station address 0x1000.
    fn set_station_address(s: &mut Segment) {
        send(
            s,
            &[(
                cmd::APWR,
                addr(0, reg::STATION_ADDRESS),
                0x1000u16.to_le_bytes().to_vec(),
            )],
        );
    }

    /// SM0/SM1: the mailbox, as ethercrab sets it up for PRE-OP.
    fn write_mailbox_sms(s: &mut Segment) {
        let out = layout::SM_CONTROL_MBX_OUT;
        write_sm(s, 0, layout::MBX_OUT_ADDR, layout::MBX_SIZE, out);
        let inp = layout::SM_CONTROL_MBX_IN;
        write_sm(s, 1, layout::MBX_IN_ADDR, layout::MBX_SIZE, inp);
    }

    /// SM2/SM3: the process data, sized to the default mapping (6 bytes each).
    fn write_process_data_sms(s: &mut Segment) {
        write_sm(s, 2, layout::OUTPUTS_ADDR, 6, layout::SM_CONTROL_OUTPUTS);
        write_sm(s, 3, layout::INPUTS_ADDR, 6, layout::SM_CONTROL_INPUTS);
    }

    fn al(s: &mut Segment, v: u16) -> (u16, u16) {
        send(
            s,
            &[(
                cmd::FPWR,
                addr(0x1000, reg::AL_CONTROL),
                v.to_le_bytes().to_vec(),
            )],
        );
        let f = send(s, &[(cmd::FPRD, addr(0x1000, reg::AL_STATUS), vec![0; 6])]);
        let d = pdu(&f, 0).0;
        (
            u16::from_le_bytes([d[0], d[1]]),
            u16::from_le_bytes([d[4], d[5]]),
        )
    }

    #[test]
    fn al_state_machine_checks_configuration_and_needs_acknowledge() {
        let mut s = segment(1);
        set_station_address(&mut s);
        // PRE-OP without mailbox SMs: refused with 0x0016, error flag set.
        assert_eq!(al(&mut s, 2), (0x11, code::INVALID_MAILBOX_CONFIG));
        // A new request without acknowledge changes nothing.
        assert_eq!(al(&mut s, 2), (0x11, code::INVALID_MAILBOX_CONFIG));
        write_mailbox_sms(&mut s);
        assert_eq!(al(&mut s, 0x12), (0x02, 0), "acknowledged, then PRE-OP");
        // Skipping SAFE-OP is not allowed.
        assert_eq!(al(&mut s, 0x08), (0x12, code::INVALID_STATE_CHANGE));
        // SAFE-OP needs SM2/SM3 sized to the mapping (6 bytes each by default).
        assert_eq!(al(&mut s, 0x14), (0x12, code::INVALID_OUTPUT_CONFIG));
        assert_eq!(s.device(0).al_state(), AlState::PreOp);
        write_process_data_sms(&mut s);
        assert_eq!(al(&mut s, 0x14), (0x04, 0));
        assert_eq!(al(&mut s, 0x08), (0x08, 0));
    }

    #[test]
    fn process_data_watchdog_drops_op_to_safe_op() {
        let mut s = segment(1);
        set_station_address(&mut s);
        write_mailbox_sms(&mut s);
        write_process_data_sms(&mut s);
        // FMMU 0: logical 0..6 → outputs (write), FMMU 1: logical 6..12 → inputs (read).
        for (n, log, phys, ty) in [
            (0u16, 0u32, layout::OUTPUTS_ADDR, 2u8),
            (1, 6, layout::INPUTS_ADDR, 1),
        ] {
            let mut v = Vec::new();
            v.extend(log.to_le_bytes());
            v.extend(6u16.to_le_bytes());
            v.extend([0, 7]);
            v.extend(phys.to_le_bytes());
            v.extend([0, ty, 1, 0, 0, 0]);
            send(&mut s, &[(cmd::FPWR, addr(0x1000, reg::FMMU0 + 16 * n), v)]);
        }
        al(&mut s, 2);
        al(&mut s, 4);
        al(&mut s, 8);
        // LRW over both: outputs written (+2), inputs read (+1).
        let mut f = frame(&[(cmd::LRW, 0, vec![0; 12])]);
        assert!(s.process_frame(&mut f, 1_000_000));
        assert_eq!(pdu(&f, 0).1, 3);
        assert_eq!(s.stats().cycles, 1);
        // 100 ms (ESC default) later without outputs: not yet; just after: SAFE-OP + 0x001B.
        s.tick(101_000_000);
        assert_eq!(s.device(0).al_state(), AlState::Op);
        s.tick(101_000_001);
        assert_eq!(s.device(0).al_state(), AlState::SafeOp);
        assert_eq!(s.device(0).al_error(), Some(code::SM_WATCHDOG));
    }
}
