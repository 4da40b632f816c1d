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

#[cfg(test)]
mod tests {
    //! The documentation matches the code: every flag of `octoctl` appears
    //! in the docs.

    use super::*;

    /// README.md, docs/*.md and the crates' README.md files, as one text.
    fn docs() -> String {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut files = vec![root.join("README.md")];
        for dir in [root.join("docs"), root.join("crates")] {
            for e in std::fs::read_dir(&dir).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "md") {
                    files.push(p.clone());
                }
                if p.join("README.md").is_file() {
                    files.push(p.join("README.md"));
                }
            }
        }
        files
            .iter()
            .map(|f| std::fs::read_to_string(f).unwrap())
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Every long flag of `cmd` and its subcommands, with the command path.
    fn flags(cmd: &clap::Command, path: &str, out: &mut Vec<(String, String)>) {
        for a in cmd.get_arguments() {
            if let Some(l) = a.get_long()
                && !matches!(l, "help" | "version")
            {
                out.push((path.to_string(), format!("--{l}")));
            }
        }
        for s in cmd.get_subcommands() {
            out.push((path.to_string(), s.get_name().to_string()));
            flags(s, &format!("{path} {}", s.get_name()), out);
        }
    }

    /// Every flag and every subcommand name appears as `--flag` (not as
    /// part of a longer flag) or `octoctl … name` in the docs.
    #[test]
    fn every_flag_and_command_is_documented() {
        let docs = docs();
        let mut all = Vec::new();
        flags(&Cli::command(), "octoctl", &mut all);
        assert!(all.len() > 25, "{all:?}");
        let missing: Vec<_> = all
            .iter()
            .filter(|(path, f)| {
                if f.starts_with("--") {
                    !docs.match_indices(f.as_str()).any(|(i, _)| {
                        let next = docs[i + f.len()..].chars().next();
                        !next.is_some_and(|c| c.is_alphanumeric() || c == '-' || c == '_')
                    })
                } else {
                    // A subcommand: `octoctl [flags] … name` on one line.
                    let parent = path.rsplit(' ').next().unwrap_or("octoctl");
                    !docs.lines().any(|l| {
                        l.contains("octoctl")
                            && (parent == "octoctl" || l.contains(parent))
                            && l.split(|c: char| !(c.is_alphanumeric() || c == '-'))
                                .any(|w| w == f)
                    })
                }
            })
            .collect();
        assert!(missing.is_empty(), "not in the docs: {missing:?}");
    }
}
