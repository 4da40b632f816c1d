//! The application-layer (AL) state machine of an EtherCAT SubDevice
//! (ETG1000.6 §6.4): states, status codes and the transition rules.

/// AL states, as encoded in AL control/status bits 0–3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum AlState {
    /// Initialisation.
    Init = 1,
    /// Pre-operational: mailbox works.
    PreOp = 2,
    /// Bootstrap (firmware update): not supported by the emulation.
    Bootstrap = 3,
    /// Safe-operational: inputs valid, outputs in safe state.
    SafeOp = 4,
    /// Operational.
    Op = 8,
}

impl AlState {
    /// Decodes bits 0–3.
    pub fn from_bits(b: u8) -> Option<AlState> {
        Some(match b & 0x0F {
            1 => AlState::Init,
            2 => AlState::PreOp,
            3 => AlState::Bootstrap,
            4 => AlState::SafeOp,
            8 => AlState::Op,
            _ => return None,
        })
    }
}

/// AL status codes (ETG1000.6 table 11) the emulation reports.
pub mod code {
    /// No error.
    pub const NO_ERROR: u16 = 0x0000;
    /// Invalid requested state change.
    pub const INVALID_STATE_CHANGE: u16 = 0x0011;
    /// Unknown requested state.
    pub const UNKNOWN_STATE: u16 = 0x0012;
    /// Bootstrap not supported.
    pub const BOOTSTRAP_NOT_SUPPORTED: u16 = 0x0013;
    /// Invalid mailbox configuration.
    pub const INVALID_MAILBOX_CONFIG: u16 = 0x0016;
    /// Sync manager watchdog.
    pub const SM_WATCHDOG: u16 = 0x001B;
    /// Invalid output configuration.
    pub const INVALID_OUTPUT_CONFIG: u16 = 0x001D;
    /// Invalid input configuration.
    pub const INVALID_INPUT_CONFIG: u16 = 0x001E;
    /// Synchronisation error (used for injected faults).
    pub const SYNC_ERROR: u16 = 0x001A;
}
