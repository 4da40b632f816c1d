//! What crosses between the real-time loop and the other threads. Everything
//! is `Copy` and travels through preallocated wait-free rings (rtrb): the
//! loop never allocates, locks or blocks to talk to the outside.
//!
//! The command, refusal and snapshot types are the controller's
//! (`octopus_control::command`); the envelope and ack add the request id.

pub use octopus_control::{CalibrationInfo, ControlCommand, Refusal, Snapshot};

/// A command with the id its reply will carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Request id (unique per daemon run).
    pub id: u64,
    /// The command.
    pub command: ControlCommand,
}

/// The loop's answer to an [`Envelope`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// The request id.
    pub id: u64,
    /// Accepted, or why not.
    pub result: Result<(), Refusal>,
}
