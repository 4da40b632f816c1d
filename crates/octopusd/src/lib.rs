//! `octopusd`, the daemon that owns the robot: the 1 kHz control loop
//! (feedback → kinematics → force estimate → gait → IK → limits → drives),
//! the operator interface, per-cycle telemetry and the main experiment.
//!
//! Threads: the real-time loop ([`runloop`]) talks only through wait-free
//! rings to the bridge ([`bridge`]), which serves the operator threads
//! ([`server`]) and the web console ([`console`]); the log writer
//! ([`logging`]) drains the telemetry ring and feeds the console's live view
//! ([`live`]).
#![deny(missing_docs)]

pub mod backend;
pub mod bridge;
pub mod console;
pub mod controller;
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
