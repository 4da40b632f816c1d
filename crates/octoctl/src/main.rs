//! `octoctl`: the operator's command-line client.
//!
//! `octoctl kin ik|fk` runs the leg kinematics of the robot description for
//! calibration and checks, without a daemon.

mod kin;

use clap::{Parser, Subcommand};

/// Command-line client for the octopus leg controller.
#[derive(Debug, Parser)]
#[command(name = "octoctl", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Leg kinematics from the robot description (no daemon needed).
    Kin(kin::KinArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Kin(args) => kin::run(&args, &mut std::io::stdout()),
    }
}
