//! The adaptive tripod static gait of Octopus III (Xu, Gao, Pan, Chai 2016,
//! section 4.2): straight-line foot moves that adapt to contact, tripods
//! that alternate with the body moved only on a stable support, and the
//! motion commands the operator gives.
//!
//! Pure: no clock, no I/O, no allocation per cycle. Everything is in the body
//! frame B (x right, y up, z backward; forward is −z; gravity −y).
#![deny(missing_docs)]

mod config;
mod profile;
mod workspace;

pub use config::{ConfigError, GaitConfig};
pub use profile::{MotionLimits, Profile, Segment};
pub use workspace::{HeightLimit, Workspace};
