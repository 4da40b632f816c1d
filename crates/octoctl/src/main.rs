//! `octoctl`: the operator's command-line client for `octopusd`, plus
//! kinematics checks (`octoctl kin`) and log tools that need no daemon.

mod export;
mod kin;
mod ops;
mod outcome;
mod report;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};
use outcome::{Exit, Failure};

/// Command-line client for the octopus leg controller.
#[derive(Debug, Parser)]
#[command(name = "octoctl", version, about, after_help = outcome::EXIT_HELP)]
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
    /// Print JSON: replies and progress as JSON lines, `kin` as one object,
    /// errors as `{"ok":false,"error":{"code":…}}` on stdout.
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
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell).
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    #[command(flatten)]
    Op(ops::Op),
}

impl Command {
    /// The command's name, for error messages.
    fn name(&self) -> &'static str {
        match self {
            Command::Kin(_) => "kin",
            Command::Export(_) => "export",
            Command::Report(_) => "report",
            Command::Completions { .. } => "completions",
            Command::Op(op) => op.name(),
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(e),
    };
    let mut out = std::io::stdout();
    let result = match &cli.command {
        Command::Kin(args) => kin::run(args, cli.json, &mut out),
        Command::Export(args) => export::run(args, cli.json, &mut out),
        Command::Report(args) => report::run(args, cli.json, &mut out),
        Command::Completions { shell } => {
            clap_complete::generate(*shell, &mut Cli::command(), "octoctl", &mut out);
            Ok(())
        }
        Command::Op(op) => {
            let target = match cli.tcp {
                Some(addr) => ops::Target::Tcp(addr),
                None => ops::Target::Unix(ops::socket_path(cli.socket.as_deref())),
            };
            ops::run(op, &target, cli.token_file.as_deref(), cli.json, &mut out)
        }
    };
    match result {
        Ok(()) => ExitCode::from(Exit::Done as u8),
        Err(e) => {
            let f = Failure::from_anyhow(cli.command.name(), e);
            f.print(cli.json, &mut out, &mut std::io::stderr());
            ExitCode::from(f.exit as u8)
        }
    }
}

/// A command line clap refused: its message (or, with `--json` among the
/// arguments, a JSON error object) and exit 2; `--help`/`--version` print
/// and exit 0.
fn usage_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        return ExitCode::from(
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                Exit::Usage as u8
            } else {
                Exit::Done as u8
            },
        );
    }
    if std::env::args().any(|a| a == "--json") {
        let detail = e.to_string();
        let first = detail
            .lines()
            .next()
            .unwrap_or("invalid command line")
            .trim_start_matches("error: ")
            .to_string();
        Failure::new(Exit::Usage, "usage", "", first)
            .hint("octoctl --help")
            .print(true, &mut std::io::stdout(), &mut std::io::stderr());
    } else {
        let _ = e.print();
    }
    ExitCode::from(Exit::Usage as u8)
}
