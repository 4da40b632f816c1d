//! The robot description: geometry, mountings, tripods, drive and mass
//! constants of Octopus III, loaded from a TOML file and validated.
//!
//! Every rule a file can break gives a [`DescriptionError`] naming the file,
//! the key path (`legs[2].u2_m`) and the rule; a malformed file never panics.
//! The real robot's description (`config/octopus3.toml`) is built in.
#![deny(missing_docs)]

mod axis;
mod description;
mod error;
mod raw;

pub use axis::{AXIS_COUNT, AxisId};
pub use description::{DriveParameters, LegDescription, MassProperties, RobotDescription, Side};
pub use error::DescriptionError;

/// The text of `config/octopus3.toml`, the real robot, built into the binary.
pub const OCTOPUS3_TOML: &str = include_str!("../../../config/octopus3.toml");
