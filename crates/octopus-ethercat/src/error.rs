//! Start-up and operation errors of the EtherCAT backend; each names the
//! drive (axis and bus position) and what went wrong.

use octopus_bus::AxisId;
use octopus_bus::cia402::Cia402State;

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
            EthercatError::Bus { message, .. } | EthercatError::Sdo { message, .. } => {
                message.starts_with("timeout")
            }
            _ => false,
        }
    }
}
