//! `octopusd`, the daemon that owns the robot: it runs the control cycle of
//! `octopus_control` (feedback → kinematics → force estimate → gait → IK →
//! limits → drives) at 1 kHz on a real-time thread, and adds the operator
//! interface, per-cycle telemetry and the main experiment.
//!
//! Threads: the real-time loop ([`runloop`]) talks only through wait-free
//! rings to the bridge ([`bridge`]), which serves the operator threads
//! ([`server`]) and the web console ([`console`]); the log writer
//! ([`logging`]) drains the telemetry ring and feeds the console's live view
//! ([`live`]).
#![deny(missing_docs)]

/// The control cycle lives in its own crate; re-exported under its old path.
pub use octopus_control::controller;

pub mod backend;
pub mod bridge;
pub mod console;
pub mod daemon;
pub mod demo;
pub mod link;
pub mod live;
pub mod logging;
pub mod notify;
pub mod operator;
pub mod runloop;
pub mod server;
pub mod virtual_bus;
