//! `octopusd`: the daemon that owns the robot.
//!
//! Work in progress: the building blocks (operator server, loop links,
//! bridge, telemetry writer, systemd notification) are here; the control
//! loop is wired to the estimator, gait and simulated robot as those land.

#![allow(dead_code)] // building blocks are wired into the loop in the next commits

mod bridge;
mod link;
mod logging;
mod notify;
mod server;

fn main() -> anyhow::Result<()> {
    anyhow::bail!("octopusd: the control loop is not integrated yet (see docs/status.md)")
}
