//! Start-up and operation errors of the EtherCAT backend; each names the
//! drive (axis and bus position) and what went wrong.

use octopus_bus::cia402::Cia402State;
use octopus_bus::{AxisId, BusFault, FaultKind, StartupStep};

/// Why the backend could not start, enable, or recover.
#[derive(Debug, thiserror::Error)]
pub enum EthercatError {
    /// Configuration refused.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The network interface could not be opened.
    #[error("interface {interface}: {source}")]
    Interface {
        /// The interface.
        interface: String,
        /// OS error.
        source: std::io::Error,
    },
    /// An EtherCAT operation failed.
    #[error("EtherCAT {during}: {message}")]
    Bus {
        /// The step (e.g. "init", "PRE-OP -> SAFE-OP").
        during: String,
        /// The step as a value, where it is one of start-up's.
        step: Option<StartupStep>,
        /// What went wrong, as a value.
        kind: FaultKind,
        /// The drive concerned, if one is.
        position: Option<u16>,
        /// ethercrab's message.
        message: String,
    },
    /// Fewer SubDevices than the drive map needs.
    #[error("{axis}: no drive at bus position {position} (only {found} SubDevices found)")]
    MissingDrive {
        /// The axis.
        axis: AxisId,
        /// Its configured position.
        position: u16,
        /// SubDevices on the bus.
        found: usize,
    },
    /// A SubDevice the drive map does not list.
    #[error(
        "unexpected SubDevice at bus position {position}: {name} (vendor {vendor_id:#010x}, product {product_code:#010x})"
    )]
    ExtraDevice {
        /// Its position.
        position: u16,
        /// Its name.
        name: String,
        /// Its vendor ID.
        vendor_id: u32,
        /// Its product code.
        product_code: u32,
    },
    /// The drive at a position is not the one configured.
    #[error(
        "{axis}: bus position {position} is {name} (vendor {vendor_id:#010x}, product {product_code:#010x}), expected vendor {expected_vendor_id:#010x}, product {expected_product_code:#010x}"
    )]
    WrongIdentity {
        /// The axis.
        axis: AxisId,
        /// Position.
        position: u16,
        /// Found name.
        name: String,
        /// Found vendor.
        vendor_id: u32,
        /// Found product.
        product_code: u32,
        /// Expected vendor.
        expected_vendor_id: u32,
        /// Expected product.
        expected_product_code: u32,
    },
    /// An SDO transfer failed.
    #[error("{axis} (bus position {position}): SDO {action} {index:#06x}:{sub}: {message}")]
    Sdo {
        /// The axis.
        axis: AxisId,
        /// Position.
        position: u16,
        /// "write" or "read".
        action: &'static str,
        /// Object.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The start-up step it belongs to.
        step: StartupStep,
        /// The SDO abort code, if the drive aborted the transfer.
        code: Option<u32>,
        /// ethercrab's message (abort code).
        message: String,
    },
    /// The drive's process image is not the configured mapping.
    #[error(
        "{axis} (bus position {position}): {direction} process image is {got} bytes, the configured mapping needs {expected}"
    )]
    ImageSize {
        /// The axis.
        axis: AxisId,
        /// Position.
        position: u16,
        /// "output" or "input".
        direction: &'static str,
        /// Bytes expected.
        expected: usize,
        /// Bytes found.
        got: usize,
    },
    /// A drive did not reach operation enabled in time.
    #[error(
        "{axis}: not enabled after {timeout_s} s, stuck in \"{state}\" (status word {status_word:#06x}, error code {error_code:#06x})"
    )]
    EnableTimeout {
        /// The axis.
        axis: AxisId,
        /// The state it is stuck in.
        state: Cia402State,
        /// Last status word.
        status_word: u16,
        /// Last error code (0x603F).
        error_code: u16,
        /// The timeout.
        timeout_s: f64,
    },
    /// The cyclic exchange failed while enabling or disabling.
    #[error("{0}")]
    Exchange(#[from] octopus_bus::BusError),
}

impl EthercatError {
    /// Whether a frame or mailbox timed out (a retry may succeed), as
    /// opposed to a wrong configuration or device.
    pub fn is_timeout(&self) -> bool {
        match self {
            EthercatError::Bus { kind, .. } => matches!(kind, FaultKind::Timeout { .. }),
            EthercatError::Sdo { code, message, .. } => {
                code.is_none() && message.starts_with("timeout")
            }
            _ => false,
        }
    }

    /// The cause as a `Copy` value (drive, step, what) for status and
    /// events.
    pub fn cause(&self) -> BusFault {
        let at = |axis: Option<AxisId>, position: Option<u16>, step, kind| BusFault {
            kind,
            axis,
            position,
            step,
        };
        match self {
            EthercatError::Config(_) => BusFault::cyclic(FaultKind::Other("configuration refused")),
            EthercatError::Interface { .. } => {
                BusFault::cyclic(FaultKind::Other("network interface cannot be opened"))
            }
            EthercatError::Bus {
                step,
                kind,
                position,
                ..
            } => at(None, *position, *step, *kind),
            EthercatError::MissingDrive {
                axis,
                position,
                found,
            } => at(
                Some(*axis),
                Some(*position),
                Some(StartupStep::DriveMap),
                FaultKind::MissingDrive {
                    found: (*found).min(u16::MAX as usize) as u16,
                },
            ),
            EthercatError::ExtraDevice { position, .. } => at(
                None,
                Some(*position),
                Some(StartupStep::DriveMap),
                FaultKind::ExtraDevice,
            ),
            EthercatError::WrongIdentity {
                axis,
                position,
                vendor_id,
                product_code,
                ..
            } => at(
                Some(*axis),
                Some(*position),
                Some(StartupStep::DriveMap),
                FaultKind::WrongIdentity {
                    vendor_id: *vendor_id,
                    product_code: *product_code,
                },
            ),
            EthercatError::Sdo {
                axis,
                position,
                index,
                sub,
                step,
                code,
                ..
            } => at(
                Some(*axis),
                Some(*position),
                Some(*step),
                match code {
                    Some(c) => FaultKind::SdoAbort {
                        index: *index,
                        sub: *sub,
                        code: *c,
                    },
                    None => FaultKind::Other("SDO transfer failed (no abort code)"),
                },
            ),
            EthercatError::ImageSize {
                axis,
                position,
                expected,
                got,
                ..
            } => at(
                Some(*axis),
                Some(*position),
                Some(StartupStep::ProcessData),
                FaultKind::ImageSize {
                    expected: (*expected).min(u16::MAX as usize) as u16,
                    got: (*got).min(u16::MAX as usize) as u16,
                },
            ),
            EthercatError::EnableTimeout { axis, .. } => at(
                Some(*axis),
                None,
                None,
                FaultKind::Other("drive not enabled in time"),
            ),
            EthercatError::Exchange(e) => e.cause(),
        }
    }
}

/// What went wrong in an ethercrab error, as a value; `timeout_us` is the
/// frame timeout in force.
pub(crate) fn fault_kind(e: &ethercrab::error::Error, timeout_us: u64) -> FaultKind {
    use ethercrab::error::{Error, MailboxError};
    match e {
        Error::Timeout(_) => FaultKind::Timeout { timeout_us },
        Error::WorkingCounter { expected, received } => FaultKind::WorkingCounter {
            expected: *expected,
            got: *received,
        },
        Error::Mailbox(MailboxError::Aborted {
            code,
            address,
            sub_index,
        }) => FaultKind::SdoAbort {
            index: *address,
            sub: *sub_index,
            code: u32::from(*code),
        },
        Error::SubDevice(code) => FaultKind::AlState {
            state: 0,
            error: true,
            al_status_code: Some(u16::from(*code)),
        },
        Error::SendFrame => FaultKind::LinkDown,
        Error::Mailbox(_) => FaultKind::Other("mailbox error"),
        Error::Eeprom(_) => FaultKind::Other("EEPROM error"),
        Error::Pdu(_) => FaultKind::Other("PDU error (frame storage or reply)"),
        Error::StateTransition => FaultKind::Other("state transition refused"),
        Error::InvalidState { .. } => FaultKind::Other("SubDevice in an unexpected state"),
        Error::DistributedClock(_) => FaultKind::Other("distributed clock error"),
        _ => FaultKind::Other("EtherCAT error"),
    }
}
