//! One emulated SubDevice: ESC register memory with the side effects
//! ethercrab relies on (SII access, AL control, sync manager mailboxes,
//! FMMU logical addressing, DC latches and system time, the process-data
//! watchdog) around a CiA 402 drive application.

use crate::al::{AlState, code};
use crate::coe::CoeServer;
use crate::drive::{Drive, DriveConfig};
use crate::layout::{self, reg};
use crate::sii;

/// Delay of one hop (ESC processing plus cable) in the emulated line (ns).
pub const HOP_DELAY_NS: u64 = 600;

/// Logical (FMMU) access kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Logical {
    /// LRD.
    Read,
    /// LWR.
    Write,
    /// LRW.
    ReadWrite,
}

/// One emulated SubDevice.
#[derive(Debug, Clone)]
pub struct EscDevice {
    mem: Vec<u8>,
    eeprom: Vec<u16>,
    state: AlState,
    error: bool,
    /// The drive application.
    pub drive: Drive,
    coe: CoeServer,
    /// Clock skew of this device's free-running local clock (ns).
    local_offset_ns: u64,
    /// Time of the last outputs write (ns, segment time).
    last_output_write_ns: Option<u64>,
    /// Outputs written during the current frame.
    outputs_written: bool,
    /// Output and input image lengths fixed at SAFE-OP.
    image_bytes: (usize, usize),
    /// Watchdog expired since outputs were last written.
    watchdog_expired: bool,
}

fn put(mem: &mut [u8], at: u16, bytes: &[u8]) {
    let at = at as usize;
    mem[at..at + bytes.len()].copy_from_slice(bytes);
}

fn get_u16(mem: &[u8], at: u16) -> u16 {
    u16::from_le_bytes([mem[at as usize], mem[at as usize + 1]])
}

fn get_u32(mem: &[u8], at: u16) -> u32 {
    let a = at as usize;
    u32::from_le_bytes([mem[a], mem[a + 1], mem[a + 2], mem[a + 3]])
}

fn get_u64(mem: &[u8], at: u16) -> u64 {
    let a = at as usize;
    let mut b = [0u8; 8];
    b.copy_from_slice(&mem[a..a + 8]);
    u64::from_le_bytes(b)
}

impl EscDevice {
    /// A powered-on device (INIT) at `position` in the line.
    pub fn new(config: DriveConfig, position: usize) -> Self {
        let drive = Drive::new(config.clone());
        let eeprom = sii::build_image(
            config.identity,
            config.alias,
            &config.name,
            drive.rx_mapping(),
            drive.tx_mapping(),
        );
        let mut d = EscDevice {
            mem: vec![0; layout::MEMORY_SIZE],
            eeprom,
            state: AlState::Init,
            error: false,
            drive,
            coe: CoeServer::default(),
            local_offset_ns: 1_000_000_007 * (position as u64 + 1),
            last_output_write_ns: None,
            outputs_written: false,
            image_bytes: (0, 0),
            watchdog_expired: false,
        };
        d.power_on(config.alias);
        d
    }

    fn power_on(&mut self, alias: u16) {
        let m = &mut self.mem;
        m[reg::TYPE as usize] = 0x11;
        m[0x0001] = 0x01; // revision
        m[reg::FMMU_COUNT as usize] = 8;
        m[reg::SM_COUNT as usize] = 8;
        m[reg::RAM_SIZE as usize] = 4;
        m[reg::PORT_DESC as usize] = 0x0F; // ports 0, 1: MII
        // DC supported, 64-bit, enhanced DC sync.
        put(m, reg::SUPPORT_FLAGS, &0x010Cu16.to_le_bytes());
        put(m, reg::STATION_ALIAS, &alias.to_le_bytes());
        put(m, reg::WD_DIVIDER, &2498u16.to_le_bytes()); // 100 µs
        put(m, reg::WD_TIME_PD, &1000u16.to_le_bytes()); // 100 ms
        put(m, reg::WD_STATUS_PD, &1u16.to_le_bytes());
        // SII: 8-byte reads.
        m[reg::SII_CONTROL as usize] = 0x40;
        self.update_al();
    }

    /// Current AL state.
    pub fn al_state(&self) -> AlState {
        self.state
    }

    /// AL error flag and status code.
    pub fn al_error(&self) -> Option<u16> {
        self.error.then(|| get_u16(&self.mem, reg::AL_STATUS_CODE))
    }

    /// Configured station address.
    pub fn station_address(&self) -> u16 {
        get_u16(&self.mem, reg::STATION_ADDRESS)
    }

    /// Sets the DL status for a device with (`last`) or without a
    /// downstream neighbour.
    pub fn set_line_end(&mut self, last: bool) {
        let v: u16 = if last { 0x5613 } else { 0x5A33 };
        put(&mut self.mem, reg::DL_STATUS, &v.to_le_bytes());
    }

    /// Forces the device into `state` with the error flag and `al_code`
    /// (a fault injected by a test, like a drive losing sync).
    pub fn inject_al_error(&mut self, state: AlState, al_code: u16) {
        if state < self.state {
            self.leave_to(state);
        }
        self.error = true;
        put(&mut self.mem, reg::AL_STATUS_CODE, &al_code.to_le_bytes());
        self.update_al();
    }

    fn update_al(&mut self) {
        let v = self.state as u16 | if self.error { 0x10 } else { 0 };
        put(&mut self.mem, reg::AL_STATUS, &v.to_le_bytes());
        if !self.error {
            put(&mut self.mem, reg::AL_STATUS_CODE, &0u16.to_le_bytes());
        }
    }

    fn fail(&mut self, al_code: u16) {
        self.error = true;
        put(&mut self.mem, reg::AL_STATUS_CODE, &al_code.to_le_bytes());
    }

    fn leave_to(&mut self, state: AlState) {
        if state < AlState::SafeOp {
            self.image_bytes = (0, 0);
            self.last_output_write_ns = None;
        }
        if state < AlState::PreOp {
            self.coe = CoeServer::default();
            self.set_mailbox_full(1, false);
        }
        self.state = state;
    }

    fn sm(&self, n: u16) -> (u16, u16, u8, bool) {
        let base = reg::SM0 + 8 * n;
        (
            get_u16(&self.mem, base),
            get_u16(&self.mem, base + 2),
            self.mem[(base + 4) as usize],
            self.mem[(base + 6) as usize] & 1 != 0,
        )
    }

    fn mailbox_ok(&self) -> bool {
        let (a0, l0, c0, e0) = self.sm(0);
        let (a1, l1, c1, e1) = self.sm(1);
        e0 && e1
            && a0 == layout::MBX_OUT_ADDR
            && l0 == layout::MBX_SIZE
            && c0 & 0x0F == layout::SM_CONTROL_MBX_OUT & 0x0F
            && a1 == layout::MBX_IN_ADDR
            && l1 == layout::MBX_SIZE
            && c1 & 0x0F == layout::SM_CONTROL_MBX_IN & 0x0F
    }

    fn al_control(&mut self, value: u16) {
        let ack = value & 0x10 != 0;
        if self.error && !ack {
            // A request without acknowledge leaves the error pending
            // (ETG1000.6 §6.4.1.4); only a move down is still taken.
            if let Some(req) = AlState::from_bits(value as u8) {
                if req < self.state {
                    self.leave_to(req);
                }
            }
            self.update_al();
            return;
        }
        if ack {
            self.error = false;
        }
        let Some(req) = AlState::from_bits(value as u8) else {
            self.fail(code::UNKNOWN_STATE);
            self.update_al();
            return;
        };
        use AlState::*;
        match (self.state, req) {
            (_, Bootstrap) => self.fail(code::BOOTSTRAP_NOT_SUPPORTED),
            (s, r) if r == s => {}
            (s, r) if r < s => self.leave_to(r),
            (Init, PreOp) => {
                if self.mailbox_ok() {
                    self.state = PreOp;
                } else {
                    self.fail(code::INVALID_MAILBOX_CONFIG);
                }
            }
            (PreOp, SafeOp) => {
                let (out_b, in_b) = self.drive.activate_mapping();
                let (a2, l2, _, e2) = self.sm(2);
                let (a3, l3, _, e3) = self.sm(3);
                let out_ok =
                    out_b == 0 || (e2 && a2 == layout::OUTPUTS_ADDR && l2 as usize == out_b);
                let in_ok = in_b == 0 || (e3 && a3 == layout::INPUTS_ADDR && l3 as usize == in_b);
                if !out_ok {
                    self.fail(code::INVALID_OUTPUT_CONFIG);
                } else if !in_ok {
                    self.fail(code::INVALID_INPUT_CONFIG);
                } else {
                    self.image_bytes = (out_b, in_b);
                    self.watchdog_expired = false;
                    self.state = SafeOp;
                    self.refresh_inputs();
                }
            }
            (SafeOp, Op) => self.state = Op,
            _ => self.fail(code::INVALID_STATE_CHANGE),
        }
        self.update_al();
    }

    fn set_mailbox_full(&mut self, sm: u16, full: bool) {
        let at = (reg::SM0 + 8 * sm + 5) as usize;
        if full {
            self.mem[at] |= 0x08;
        } else {
            self.mem[at] &= !0x08;
        }
    }

    fn local_time(&self, now_ns: u64, position: usize) -> u64 {
        now_ns + self.local_offset_ns + position as u64 * HOP_DELAY_NS
    }

    fn system_time(&self, now_ns: u64, position: usize) -> u64 {
        let offset = get_u64(&self.mem, reg::DC_SYSTEM_TIME_OFFSET);
        self.local_time(now_ns, position).wrapping_add(offset)
    }

    /// Called before each datagram touches this device: refreshes the
    /// registers whose value depends on time.
    pub fn prepare(&mut self, now_ns: u64, position: usize) {
        let t = self.system_time(now_ns, position);
        put(&mut self.mem, reg::DC_SYSTEM_TIME, &t.to_le_bytes());
    }

    /// Physical read of `len` bytes at `addr` into `out` (BRD ORs).
    pub fn read(&mut self, addr: u16, out: &mut [u8], or: bool) {
        for (i, b) in out.iter_mut().enumerate() {
            let a = addr as usize + i;
            let v = self.mem.get(a).copied().unwrap_or(0);
            if or {
                *b |= v;
            } else {
                *b = v;
            }
        }
        self.after_read(addr, out.len());
    }

    fn after_read(&mut self, addr: u16, len: usize) {
        // Reading the last byte of the send mailbox empties it.
        let end = addr as usize + len;
        let last = (layout::MBX_IN_ADDR + layout::MBX_SIZE - 1) as usize;
        if (addr as usize) <= last && end > last {
            self.set_mailbox_full(1, false);
        }
    }

    /// Physical write of `data` at `addr`, with register side effects.
    pub fn write(&mut self, addr: u16, data: &[u8], now_ns: u64, position: usize) {
        let start = addr as usize;
        let end = (start + data.len()).min(layout::MEMORY_SIZE);
        if start >= layout::MEMORY_SIZE {
            return;
        }
        let old_sm_status: Vec<u8> = (0..16)
            .map(|n| self.mem[(reg::SM0 + 8 * n + 5) as usize])
            .collect();
        for a in start..end {
            if Self::writable(a) {
                self.mem[a] = data[a - start];
            }
        }
        // Sync manager status bytes are read-only for the master.
        for (n, s) in old_sm_status.into_iter().enumerate() {
            self.mem[reg::SM0 as usize + 8 * n + 5] = s;
        }
        let touches = |r: u16, n: usize| start < r as usize + n && end > r as usize;
        if touches(reg::AL_CONTROL, 2) {
            let v = get_u16(&self.mem, reg::AL_CONTROL);
            self.al_control(v);
        }
        if touches(reg::SII_CONTROL, 2) {
            self.sii_command();
        }
        if touches(reg::DC_TIME_PORT0, 1) {
            self.latch_receive_times(now_ns, position);
        }
        if touches(reg::DC_SYSTEM_TIME, 8) && data.len() >= 4 {
            self.sync_system_time(now_ns, position);
        }
        let mbx_last = (layout::MBX_OUT_ADDR + layout::MBX_SIZE - 1) as usize;
        if start <= mbx_last && end > mbx_last && self.state >= AlState::PreOp && self.sm(0).3 {
            self.mailbox_request();
        }
        let out = layout::OUTPUTS_ADDR as usize;
        if self.state >= AlState::SafeOp
            && self.image_bytes.0 > 0
            && start < out + self.image_bytes.0
            && end > out
        {
            self.outputs_written = true;
            self.last_output_write_ns = Some(now_ns);
            self.watchdog_expired = false;
            put(&mut self.mem, reg::WD_STATUS_PD, &1u16.to_le_bytes());
        }
    }

    fn writable(a: usize) -> bool {
        let a = a as u16;
        !(a < 0x0010
            || (0x0110..0x0120).contains(&a)
            || (0x0130..0x0140).contains(&a)
            || (0x0440..0x0444).contains(&a))
    }

    fn sii_command(&mut self) {
        let ctrl = self.mem[reg::SII_CONTROL as usize + 1];
        let word = get_u32(&self.mem, reg::SII_ADDRESS) as usize;
        // Keep the 8-byte read size, clear command/busy bits: instant completion.
        self.mem[reg::SII_CONTROL as usize] = (self.mem[reg::SII_CONTROL as usize] & 0x01) | 0x40;
        self.mem[reg::SII_CONTROL as usize + 1] = 0;
        if ctrl & 0x01 != 0 {
            for k in 0..4 {
                let w = self.eeprom.get(word + k).copied().unwrap_or(0xFFFF);
                put(
                    &mut self.mem,
                    reg::SII_DATA + 2 * k as u16,
                    &w.to_le_bytes(),
                );
            }
        } else if ctrl & 0x02 != 0 {
            let w = get_u16(&self.mem, reg::SII_DATA);
            if let Some(slot) = self.eeprom.get_mut(word) {
                *slot = w;
            }
        }
    }

    fn latch_receive_times(&mut self, now_ns: u64, position: usize) {
        // Filled in by the segment, which knows the line length.
        let t = self.local_time(now_ns, position);
        put(&mut self.mem, reg::DC_RECEIVE_TIME, &t.to_le_bytes());
        put(&mut self.mem, reg::DC_TIME_PORT0, &(t as u32).to_le_bytes());
    }

    /// Records the port 1 receive time of the returning frame.
    pub fn latch_port1(&mut self, t_ns: u64) {
        put(
            &mut self.mem,
            reg::DC_TIME_PORT0 + 4,
            &(t_ns as u32).to_le_bytes(),
        );
    }

    /// Where `now_ns` falls in this device's SYNC0 cycle: system time since
    /// the last SYNC0 pulse (ns), from the start time (0x0990) and cycle
    /// time (0x09A0) the MainDevice wrote; None while cyclic operation with
    /// SYNC0 (0x0981 bits 0 and 1) is off.
    pub fn sync0_phase_ns(&self, now_ns: u64, position: usize) -> Option<u64> {
        if self.mem[reg::DC_SYNC_ACTIVE as usize] & 0x03 != 0x03 {
            return None;
        }
        let cycle = get_u32(&self.mem, reg::DC_SYNC0_CYCLE) as i128;
        if cycle == 0 {
            return None;
        }
        let start = get_u64(&self.mem, reg::DC_SYNC_START) as i128;
        let t = self.system_time(now_ns, position) as i128;
        Some((t - start).rem_euclid(cycle) as u64)
    }

    /// Local time of this device at `now_ns` for `position`.
    pub fn local_time_at(&self, now_ns: u64, position: usize) -> u64 {
        self.local_time(now_ns, position)
    }

    fn sync_system_time(&mut self, now_ns: u64, position: usize) {
        // The written value is the reference's system time; our control
        // loop snaps to it (an ideal DC PLL) after the transmission delay.
        let written = get_u64(&self.mem, reg::DC_SYSTEM_TIME);
        let delay = get_u32(&self.mem, reg::DC_TRANSMISSION_DELAY) as u64;
        let own = self.system_time(now_ns, position);
        let target = written.wrapping_add(delay);
        let diff = target.wrapping_sub(own) as i64;
        let offset = get_u64(&self.mem, reg::DC_SYSTEM_TIME_OFFSET).wrapping_add(diff as u64);
        put(
            &mut self.mem,
            reg::DC_SYSTEM_TIME_OFFSET,
            &offset.to_le_bytes(),
        );
        let mag = diff.unsigned_abs().min(0x7FFF_FFFF) as u32;
        let d = if diff < 0 { mag | 0x8000_0000 } else { mag };
        put(&mut self.mem, reg::DC_SYSTEM_TIME_DIFF, &d.to_le_bytes());
        let t = self.system_time(now_ns, position);
        put(&mut self.mem, reg::DC_SYSTEM_TIME, &t.to_le_bytes());
    }

    fn mailbox_request(&mut self) {
        let a = layout::MBX_OUT_ADDR as usize;
        let req = self.mem[a..a + layout::MBX_SIZE as usize].to_vec();
        let pre_op = self.state == AlState::PreOp;
        let reply = self
            .coe
            .handle(&mut self.drive, &req, pre_op, layout::MBX_SIZE as usize);
        if !reply.is_empty() {
            put(&mut self.mem, layout::MBX_IN_ADDR, &reply);
            self.set_mailbox_full(1, true);
        }
    }

    /// FMMU logical access: the part of `data` at logical `addr` that one
    /// of our FMMUs maps. Returns the working counter increment.
    pub fn logical(
        &mut self,
        kind: Logical,
        addr: u32,
        data: &mut [u8],
        now_ns: u64,
        position: usize,
    ) -> u16 {
        let mut did_read = false;
        let mut did_write = false;
        for n in 0..8u16 {
            let base = reg::FMMU0 + 16 * n;
            if self.mem[(base + 12) as usize] & 1 == 0 {
                continue;
            }
            let log = get_u32(&self.mem, base);
            let len = get_u16(&self.mem, base + 4) as u32;
            let phys = get_u16(&self.mem, base + 8);
            let ty = self.mem[(base + 11) as usize];
            let lo = log.max(addr);
            let hi = (log + len).min(addr + data.len() as u32);
            if lo >= hi {
                continue;
            }
            let p = phys + (lo - log) as u16;
            let d = (lo - addr) as usize..(hi - addr) as usize;
            // Process data only flows once the SMs are active (SAFE-OP).
            if self.state < AlState::SafeOp {
                continue;
            }
            if ty & 0x01 != 0 && kind != Logical::Write {
                let mut buf = vec![0u8; d.len()];
                self.read(p, &mut buf, false);
                // LRW: the device's inputs replace the datagram bytes.
                data[d.clone()].copy_from_slice(&buf);
                did_read = true;
            }
            if ty & 0x02 != 0 && kind != Logical::Read {
                let src = data[d].to_vec();
                self.write(p, &src, now_ns, position);
                did_write = true;
            }
        }
        match kind {
            Logical::Read => did_read as u16,
            Logical::Write => did_write as u16,
            Logical::ReadWrite => did_read as u16 + 2 * did_write as u16,
        }
    }

    /// Outputs arrived in this frame (and clears the flag).
    pub fn take_outputs_written(&mut self) -> bool {
        std::mem::take(&mut self.outputs_written)
    }

    /// Decodes the outputs buffer into the drive's objects. In SAFE-OP the
    /// outputs stay in their safe state (not applied).
    pub fn apply_outputs(&mut self) -> bool {
        if self.state != AlState::Op || self.watchdog_expired {
            return false;
        }
        let a = layout::OUTPUTS_ADDR as usize;
        let buf = self.mem[a..a + self.image_bytes.0].to_vec();
        self.drive.decode_outputs(&buf);
        true
    }

    /// Encodes the drive's actual values into the inputs buffer.
    pub fn refresh_inputs(&mut self) {
        if self.image_bytes.1 == 0 {
            return;
        }
        let a = layout::INPUTS_ADDR as usize;
        let mut buf = vec![0u8; self.image_bytes.1];
        self.drive.encode_inputs(&mut buf);
        self.mem[a..a + buf.len()].copy_from_slice(&buf);
    }

    /// Checks the process-data watchdog at `now_ns`: in OP without outputs
    /// for longer than the watchdog time the device drops to SAFE-OP with
    /// AL status code 0x001B.
    pub fn check_watchdog(&mut self, now_ns: u64) {
        if self.state < AlState::SafeOp || self.mem[(reg::SM0 + 16 + 4) as usize] & 0x40 == 0 {
            return;
        }
        let divider = get_u16(&self.mem, reg::WD_DIVIDER) as u64;
        let time = get_u16(&self.mem, reg::WD_TIME_PD) as u64;
        if time == 0 {
            return;
        }
        let limit_ns = time * (divider + 2) * 40;
        let Some(last) = self.last_output_write_ns else {
            return;
        };
        if now_ns.saturating_sub(last) > limit_ns && !self.watchdog_expired {
            self.watchdog_expired = true;
            put(&mut self.mem, reg::WD_STATUS_PD, &0u16.to_le_bytes());
            if self.state == AlState::Op {
                self.state = AlState::SafeOp;
                self.fail(code::SM_WATCHDOG);
                self.update_al();
            }
        }
    }

    /// Raw memory view (tests, diagnostics).
    pub fn memory(&self) -> &[u8] {
        &self.mem
    }
}
