//! Why a drive bus is not running, as plain `Copy` values that the
//! real-time path can carry into status, events, telemetry and the log
//! line without allocating: which drive, which start-up step, the timeout,
//! the working counter, the EtherCAT AL status code and its name.

use octopus_robot::AxisId;
use std::fmt;

/// The step of bringing an EtherCAT segment up in which something failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StartupStep {
    /// Scanning the line and INIT → PRE-OP (EEPROM, mailbox set-up).
    Init,
    /// Checking every configured drive is where the drive map says.
    DriveMap,
    /// Process-data watchdog registers.
    Watchdog,
    /// PDO assignment and mapping by SDO (0x1C12/0x1C13, 0x1600/0x1A00).
    PdoMapping,
    /// Mode of operation 0x6060 by SDO.
    OperationMode,
    /// Sync mode and cycle time 0x1C32/0x1C33.
    SyncMode,
    /// FMMU/process image set-up from the mapping.
    ProcessData,
    /// DC static drift compensation and SYNC0 start.
    DcSync,
    /// PRE-OP → SAFE-OP.
    SafeOp,
    /// SAFE-OP → OP.
    Op,
    /// AL error acknowledge and return to OP (no re-initialisation).
    AlAcknowledge,
}

impl StartupStep {
    /// The step's name for messages.
    pub fn name(self) -> &'static str {
        match self {
            StartupStep::Init => "init (INIT -> PRE-OP)",
            StartupStep::DriveMap => "drive map check",
            StartupStep::Watchdog => "watchdog set-up",
            StartupStep::PdoMapping => "PDO mapping",
            StartupStep::OperationMode => "mode of operation",
            StartupStep::SyncMode => "sync mode (0x1C32)",
            StartupStep::ProcessData => "process data configuration",
            StartupStep::DcSync => "DC SYNC0 configuration",
            StartupStep::SafeOp => "PRE-OP -> SAFE-OP",
            StartupStep::Op => "SAFE-OP -> OP",
            StartupStep::AlAcknowledge => "AL error acknowledge",
        }
    }
}

/// What went wrong, without where (see [`BusFault`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// No (valid) reply within the timeout (µs).
    Timeout {
        /// The timeout that ran out (µs).
        timeout_us: u64,
    },
    /// Fewer drives took part in a datagram than it addressed.
    WorkingCounter {
        /// What a full exchange gives.
        expected: u16,
        /// What came back.
        got: u16,
    },
    /// No carrier on the network interface.
    LinkDown,
    /// A drive is not in the AL state it should be in.
    AlState {
        /// The AL status register's state bits (0x0130 & 0x0F: 1 INIT,
        /// 2 PRE-OP, 3 BOOT, 4 SAFE-OP, 8 OP).
        state: u8,
        /// The error indication bit (0x0130 bit 4).
        error: bool,
        /// The AL status code (0x0134), see [`al_status_code_name`]; None
        /// until it was read (off the real-time thread).
        al_status_code: Option<u16>,
    },
    /// The line has fewer SubDevices than the drive map needs.
    MissingDrive {
        /// SubDevices found.
        found: u16,
    },
    /// The SubDevice at a position has another vendor/product.
    WrongIdentity {
        /// Its vendor ID.
        vendor_id: u32,
        /// Its product code.
        product_code: u32,
    },
    /// A SubDevice the drive map does not list.
    ExtraDevice,
    /// An SDO transfer was aborted by the drive.
    SdoAbort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The abort code (ETG1000.6 table 41).
        code: u32,
    },
    /// The process image size differs from the configured mapping.
    ImageSize {
        /// Bytes the mapping needs.
        expected: u16,
        /// Bytes the drive has.
        got: u16,
    },
    /// The drive's feedback failed the plausibility check before motion.
    Implausible(Implausible),
    /// Anything else the bus library reported (static description).
    Other(&'static str),
}

/// Why a drive's feedback is not believed (checked after enabling, before
/// the controller may move the robot).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implausible {
    /// The status word does not decode to a CiA 402 state, or says
    /// "operation enabled" without voltage.
    StatusWord {
        /// The status word.
        status_word: u16,
    },
    /// The actual position is outside the actuator's range.
    PositionOutOfRange {
        /// Position (µm).
        position_um: i64,
    },
    /// The position does not follow the target while enabled.
    PositionNotFollowing {
        /// Largest |target - actual| seen (µm).
        error_um: i64,
    },
    /// The drive moved, so it carried load, but its current object never
    /// changed: the current feedback is not live (e.g. 0x6078 never
    /// filled), so force estimation would read 0 N.
    CurrentNotLive {
        /// The value it kept reporting (mA).
        current_ma: i64,
    },
    /// The current is beyond what the drive can deliver: wrong scale.
    CurrentOutOfRange {
        /// The value (mA).
        current_ma: i64,
    },
}

/// A bus fault: what went wrong, on which drive, in which step. `Copy`, so
/// that the real-time path can carry it anywhere without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusFault {
    /// What went wrong.
    pub kind: FaultKind,
    /// The drive concerned, if one is.
    pub axis: Option<AxisId>,
    /// Its bus position (0 = nearest the MainDevice), if one is concerned.
    pub position: Option<u16>,
    /// The start-up or recovery step, if the fault happened in one (None:
    /// the cyclic exchange).
    pub step: Option<StartupStep>,
}

impl BusFault {
    /// A fault of the cyclic exchange, no drive named.
    pub const fn cyclic(kind: FaultKind) -> Self {
        BusFault {
            kind,
            axis: None,
            position: None,
            step: None,
        }
    }

    /// A short machine-readable code for events and telemetry.
    pub fn code(&self) -> &'static str {
        match self.kind {
            FaultKind::Timeout { .. } => "bus_timeout",
            FaultKind::WorkingCounter { .. } => "bus_working_counter",
            FaultKind::LinkDown => "bus_link_down",
            FaultKind::AlState { .. } => "bus_al_state",
            FaultKind::MissingDrive { .. } => "bus_missing_drive",
            FaultKind::WrongIdentity { .. } => "bus_wrong_identity",
            FaultKind::ExtraDevice => "bus_extra_device",
            FaultKind::SdoAbort { .. } => "bus_sdo_abort",
            FaultKind::ImageSize { .. } => "bus_image_size",
            FaultKind::Implausible(_) => "bus_implausible_feedback",
            FaultKind::Other(_) => "bus_other",
        }
    }
}

/// The name of an AL state (0x0130 & 0x0F).
pub fn al_state_name(state: u8) -> &'static str {
    match state {
        1 => "INIT",
        2 => "PRE-OP",
        3 => "BOOT",
        4 => "SAFE-OP",
        8 => "OP",
        0 => "unknown (not read)",
        _ => "unknown",
    }
}

/// The name of an EtherCAT AL status code (ETG1000.6 table 11, 0x0134).
pub fn al_status_code_name(code: u16) -> &'static str {
    match code {
        0x0000 => "no error",
        0x0001 => "unspecified error",
        0x0002 => "no memory",
        0x0004 => "invalid device setup",
        0x0011 => "invalid requested state change",
        0x0012 => "unknown requested state",
        0x0013 => "bootstrap not supported",
        0x0014 => "no valid firmware",
        0x0015 => "invalid mailbox configuration (bootstrap)",
        0x0016 => "invalid mailbox configuration",
        0x0017 => "invalid sync manager configuration",
        0x0018 => "no valid inputs available",
        0x0019 => "no valid outputs",
        0x001A => "synchronization error",
        0x001B => "sync manager watchdog",
        0x001C => "invalid sync manager types",
        0x001D => "invalid output configuration",
        0x001E => "invalid input configuration",
        0x001F => "invalid watchdog configuration",
        0x0020 => "device needs cold start",
        0x0021 => "device needs INIT",
        0x0022 => "device needs PRE-OP",
        0x0023 => "device needs SAFE-OP",
        0x0024 => "invalid input mapping",
        0x0025 => "invalid output mapping",
        0x0026 => "inconsistent settings",
        0x0027 => "free run not supported",
        0x0028 => "synchronization not supported",
        0x0029 => "free run needs 3-buffer mode",
        0x002A => "background watchdog",
        0x002B => "no valid inputs and outputs",
        0x002C => "fatal sync error",
        0x002D => "no sync error",
        0x002E => "cycle time too small",
        0x0030 => "invalid DC SYNC configuration",
        0x0031 => "invalid DC latch configuration",
        0x0032 => "PLL error",
        0x0033 => "DC sync IO error",
        0x0034 => "DC sync timeout",
        0x0035 => "DC invalid sync cycle time",
        0x0036 => "DC SYNC0 cycle time",
        0x0037 => "DC SYNC1 cycle time",
        0x0041 => "mailbox AoE",
        0x0042 => "mailbox EoE",
        0x0043 => "mailbox CoE",
        0x0044 => "mailbox FoE",
        0x0045 => "mailbox SoE",
        0x004F => "mailbox VoE",
        0x0050 => "EEPROM no access",
        0x0051 => "EEPROM error",
        0x0060 => "device restarted locally",
        0x0061 => "device identification value updated",
        0x00F0 => "application controller available",
        0x8000..=0xFFFF => "vendor specific",
        _ => "reserved",
    }
}

/// The name of a CoE SDO abort code (ETG1000.6 table 41), for the codes a
/// start-up meets.
pub fn sdo_abort_name(code: u32) -> &'static str {
    match code {
        0x0503_0000 => "toggle bit not changed",
        0x0504_0000 => "SDO protocol timeout",
        0x0504_0001 => "command specifier not valid",
        0x0601_0000 => "unsupported access",
        0x0601_0001 => "read of a write-only object",
        0x0601_0002 => "write of a read-only object",
        0x0601_0003 => "sub-index 0 must be 0 for this write",
        0x0602_0000 => "object does not exist",
        0x0604_0041 => "object cannot be mapped to the PDO",
        0x0604_0042 => "mapped objects exceed the PDO length",
        0x0607_0010 => "data type or length does not match",
        0x0609_0011 => "sub-index does not exist",
        0x0609_0030 => "value range exceeded",
        0x0800_0000 => "general error",
        0x0800_0020 => "data cannot be transferred or stored",
        0x0800_0021 => "data cannot be transferred: local control",
        0x0800_0022 => "data cannot be transferred in the present device state",
        _ => "other abort code",
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FaultKind::Timeout { timeout_us } => {
                write!(f, "no valid reply within {timeout_us} us")
            }
            FaultKind::WorkingCounter { expected, got } => write!(
                f,
                "working counter {got}, expected {expected}: some drives did not take part"
            ),
            FaultKind::LinkDown => write!(f, "link down (no carrier)"),
            FaultKind::AlState {
                state,
                error,
                al_status_code,
            } => {
                write!(
                    f,
                    "AL state {}{}",
                    al_state_name(state),
                    if error { " + error" } else { "" }
                )?;
                match al_status_code {
                    Some(c) => write!(f, " (AL status code {c:#06x}: {})", al_status_code_name(c)),
                    None => write!(f, " (AL status code not read yet)"),
                }
            }
            FaultKind::MissingDrive { found } => {
                write!(f, "no drive there (only {found} SubDevices answer)")
            }
            FaultKind::WrongIdentity {
                vendor_id,
                product_code,
            } => write!(
                f,
                "another device there (vendor {vendor_id:#010x}, product {product_code:#010x})"
            ),
            FaultKind::ExtraDevice => write!(f, "a SubDevice the drive map does not list"),
            FaultKind::SdoAbort { index, sub, code } => write!(
                f,
                "SDO {index:#06x}:{sub} aborted with {code:#010x} ({})",
                sdo_abort_name(code)
            ),
            FaultKind::ImageSize { expected, got } => write!(
                f,
                "process image is {got} bytes, the configured mapping needs {expected}"
            ),
            FaultKind::Implausible(i) => write!(f, "implausible feedback: {i}"),
            FaultKind::Other(s) => f.write_str(s),
        }
    }
}

impl fmt::Display for Implausible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Implausible::StatusWord { status_word } => {
                write!(f, "status word {status_word:#06x} is not a CiA 402 state")
            }
            Implausible::PositionOutOfRange { position_um } => write!(
                f,
                "position {:.3} m is outside the actuator range (scale or offset wrong?)",
                position_um as f64 * 1e-6
            ),
            Implausible::PositionNotFollowing { error_um } => write!(
                f,
                "position does not follow the target ({:.2} mm behind while enabled)",
                error_um as f64 * 1e-3
            ),
            Implausible::CurrentNotLive { current_ma } => write!(
                f,
                "the drive moved but its current stayed at {:.3} A: current feedback not live \
                 (is the current object filled? see current_source)",
                current_ma as f64 * 1e-3
            ),
            Implausible::CurrentOutOfRange { current_ma } => write!(
                f,
                "current {:.1} A is beyond the drive's range (current scale wrong?)",
                current_ma as f64 * 1e-3
            ),
        }
    }
}

impl fmt::Display for BusFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.axis, self.position) {
            (Some(a), Some(p)) => write!(f, "{a} (bus position {p}): ")?,
            (Some(a), None) => write!(f, "{a}: ")?,
            (None, Some(p)) => write!(f, "bus position {p}: ")?,
            (None, None) => {}
        }
        if let Some(s) = self.step {
            write!(f, "{}: ", s.name())?;
        }
        write!(f, "{}", self.kind)
    }
}

/// The state of a drive bus, for status displays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BusLinkState {
    /// Cyclic exchange running, every drive operational.
    #[default]
    Running,
    /// Riding through bad cycles within the budget.
    RidingThrough,
    /// Not running; recovery (acknowledge or re-initialisation) under way
    /// off the real-time thread.
    Recovering,
    /// Not running and not recovering (automatic recovery off).
    Down,
}

impl BusLinkState {
    /// Name for status displays.
    pub fn name(self) -> &'static str {
        match self {
            BusLinkState::Running => "running",
            BusLinkState::RidingThrough => "riding through",
            BusLinkState::Recovering => "recovering",
            BusLinkState::Down => "down",
        }
    }
}

/// What a backend reports about its bus for `status`: state, counters,
/// the last fault, per-drive AL states. `Copy`: the control thread hands
/// it on without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStatus {
    /// Where the bus is.
    pub state: BusLinkState,
    /// Exchanges done.
    pub cycles: u64,
    /// Cycles without a valid reply or with a wrong working counter.
    pub bad_cycles: u64,
    /// Re-initialisations of the segment completed.
    pub reinits: u64,
    /// Recovery attempts that failed.
    pub failed_recoveries: u64,
    /// Replies that came after their frame's timeout (refused).
    pub late_replies: u64,
    /// The fault that stopped the bus last (kept after recovery).
    pub last_fault: Option<BusFault>,
    /// Time from the segment answering again to all drives in OP, at the
    /// last recovery (ms).
    pub last_recovery_ms: Option<u32>,
    /// AL state per axis index as last seen in the cyclic frame
    /// (0x0130 & 0x0F; 0: no reply).
    pub al_state: [u8; octopus_robot::AXIS_COUNT],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_watchdog_fault_names_drive_code_and_meaning() {
        let f = BusFault {
            kind: FaultKind::AlState {
                state: 4,
                error: true,
                al_status_code: Some(0x001B),
            },
            axis: Some(AxisId {
                leg: 2,
                actuator: 3,
            }),
            position: Some(5),
            step: None,
        };
        let s = f.to_string();
        assert!(s.contains("bus position 5"), "{s}");
        assert!(s.contains("SAFE-OP + error"), "{s}");
        assert!(s.contains("0x001b: sync manager watchdog"), "{s}");
        assert_eq!(f.code(), "bus_al_state");
    }

    #[test]
    fn a_start_up_abort_names_the_step_and_the_abort() {
        let f = BusFault {
            kind: FaultKind::SdoAbort {
                index: 0x1C32,
                sub: 2,
                code: 0x0601_0002,
            },
            axis: None,
            position: Some(0),
            step: Some(StartupStep::SyncMode),
        };
        let s = f.to_string();
        assert!(s.starts_with("bus position 0: sync mode (0x1C32): "), "{s}");
        assert!(
            s.contains("0x06010002 (write of a read-only object)"),
            "{s}"
        );
    }

    #[test]
    fn every_named_al_code_is_distinct_from_reserved() {
        // ETG1000.6 codes used by the emulator and met on real drives.
        for c in [0x0011u16, 0x0017, 0x001A, 0x001B, 0x0035] {
            assert_ne!(al_status_code_name(c), "reserved", "{c:#06x}");
        }
        assert_eq!(al_status_code_name(0x0003), "reserved");
        assert_eq!(al_status_code_name(0x8001), "vendor specific");
    }
}
