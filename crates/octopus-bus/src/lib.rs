//! The drive bus: one call per control cycle hands 18 commands to a backend
//! (simulated robot, EtherCAT) and returns 18 feedbacks, all in SI units.
//! Counts and vendor scaling stay inside each backend.
//!
//! Also the CiA 402 (IEC 61800-7-201) drive state model shared by every
//! backend: the device side ([`cia402::Cia402Device`]) that simulated and
//! emulated drives run, and the controller side ([`cia402::enable_step`])
//! that walks a drive to operation-enabled.
#![deny(missing_docs)]

pub mod cia402;
pub mod fault;
mod interface;
pub mod plausibility;

pub use fault::{BusFault, BusLinkState, BusStatus, FaultKind, Implausible, StartupStep};
pub use interface::{BusError, BusFeedback, DriveBus, DriveCommand, DriveFeedback, OperationMode};
pub use octopus_robot::{AXIS_COUNT, AxisId};
