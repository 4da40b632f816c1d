//! `octoctl`: the operator's command-line client for `octopusd`, plus
//! kinematics checks (`octoctl kin`) and log tools that need no daemon.

mod export;
mod kin;
mod ops;
mod report;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Command-line client for the octopus leg controller.
#[derive(Debug, Parser)]
#[command(name = "octoctl", version, about)]
struct Cli {
    /// The daemon's Unix socket (default: $OCTOPUS_SOCKET, /run/octopus/octopusd.sock).
    #[arg(long, global = true)]
    socket: Option<PathBuf>,
    /// Talk to the daemon over TCP instead of the Unix socket (e.g. 127.0.0.1:7878).
    #[arg(long, global = true)]
    tcp: Option<std::net::SocketAddr>,
    /// The pre-shared key for a daemon's non-loopback TCP listener: a file
    /// only its owner may access (mode 0600/0400). Sent first (`auth`).
    #[arg(long, global = true)]
    token_file: Option<PathBuf>,
    /// Print replies as JSON lines.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Leg kinematics from the robot description (no daemon needed).
    Kin(kin::KinArgs),
    /// Convert an MCAP log to CSV (no daemon needed).
    Export(export::ExportArgs),
    /// Figures and a summary of a run log (no daemon needed).
    Report(report::ReportArgs),
    #[command(flatten)]
    Op(ops::Op),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let mut out = std::io::stdout();
    match &cli.command {
        Command::Kin(args) => kin::run(args, &mut out),
        Command::Export(args) => export::run(args, &mut out),
        Command::Report(args) => report::run(args, &mut out),
        Command::Op(op) => {
            let target = match cli.tcp {
                Some(addr) => ops::Target::Tcp(addr),
                None => ops::Target::Unix(ops::socket_path(cli.socket.as_deref())),
            };
            ops::run(op, &target, cli.token_file.as_deref(), cli.json, &mut out)
        }
    }
}
