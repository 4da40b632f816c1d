//! The adaptive tripod static gait of Octopus III (Xu, Gao, Pan, Chai 2016,
//! section 4.2): straight-line foot moves that adapt to contact, tripods
//! that alternate with the body moved only on a stable support, and the
//! motion commands the operator gives.
//!
//! Pure: no clock, no I/O, no allocation per cycle. Everything is in the body
//! frame B (x right, y up, z backward; forward is −z; gravity −y).
//!
//! Use: [`Gait::new`] with the robot description and a [`GaitConfig`], then
//! [`Gait::command`] to give a [`GaitCommand`] and [`Gait::step`] every
//! cycle with the measured feet and contact flags ([`GaitInputs`]); it
//! returns the foot targets and what happened ([`GaitOutputs`]).
#![deny(missing_docs)]

mod config;
mod gait;
mod leg;
mod profile;
mod support;
mod sync_move;
mod workspace;

pub use config::{ConfigError, GaitConfig};
pub use gait::{
    Gait, GaitCommand, GaitError, GaitEvent, GaitInputs, GaitOutputs, GaitState, LegInput,
    LegOutput,
};
pub use leg::{ContactFlags, HaltReason, LegEvent, LegPhase};
pub use profile::{MotionLimits, Profile, Segment};
pub use support::{SupportReport, support_margin_m};
pub use workspace::{HeightLimit, Workspace};
