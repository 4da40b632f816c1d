//! The safety layer of the octopus daemon.
//!
//! Everything here is pure logic: no clock (times are passed in), no I/O
//! (except [`FlightRecorder::write_mcap`], meant for a non-real-time thread),
//! and no allocation on the per-cycle paths after construction.
//!
//! - [`Supervisor`]: the per-cycle stage between the gait's desired actuator
//!   targets and the drives. Its output always respects the stroke window,
//!   the velocity and the acceleration limits, whatever the input.
//! - [`FaultMachine`]: latches fault events and says, per drive and per leg,
//!   what to do, and whether the gait halts or finishes its step.
//! - [`Lease`], [`RateLimiter`], [`AuthToken`]: who may command motion, how
//!   often anyone may send requests, and the pre-shared-key check.
//! - [`FlightRecorder`]: the last N cycle records, dumped to MCAP on a fault.
//!
//! The policy is documented in `docs/safety.md`.
#![deny(missing_docs)]

mod config;
mod fault;
mod lease;
mod recorder;
mod shaping;
mod supervisor;
mod violation;

pub use config::{ConfigError, SafetyConfig};
pub use fault::{
    BusMonitor, Conditions, DriveReaction, FaultCause, FaultEvent, FaultMachine, FaultState,
    GaitReaction, LegPhaseClass, LegReaction, OverrunMonitor, Reactions, ResetRefused,
};
pub use lease::{
    AuthToken, ClientId, Lease, LeaseError, LeaseEvent, RateLimiter, TokenError, constant_time_eq,
};
pub use recorder::{DumpError, FaultStamp, FaultTrigger, FlightRecorder};
pub use shaping::{AxisLimits, braking_distance_m};
pub use supervisor::{
    MAX_VIOLATIONS, SupervisedTargets, Supervisor, SupervisorError, SupervisorInput, Verdict,
};
pub use violation::{Reaction, Rule, Violation, ViolationSite};

/// Number of drive axes (3 per leg).
pub const AXES: usize = octopus_bus::AXIS_COUNT;
/// Number of legs.
pub const LEGS: usize = octopus_kinematics::LEG_COUNT;
