//! `octopus-control`, the control cycle as a library: one call per bus
//! cycle takes the 18 drives' feedback through forward kinematics, the
//! force estimate and contact detection, the adaptive gait, inverse
//! kinematics and the safety supervisor to 18 drive commands and the
//! cycle's record.
//!
//! The daemon (`octopusd`) owns the threads, rings, operator server and
//! wiring around it; the scenario tests, benchmarks and offline tools drive
//! the same [`Controller`] cycle by cycle.
#![deny(missing_docs)]

pub mod command;
pub mod controller;
pub mod defaults;

pub use command::{CalibrationInfo, ControlCommand, Refusal, Snapshot};
pub use controller::{Controller, ControllerError, Fault, Mode};
