//! `octopusd`: the octopus leg-controller daemon. See `octopusd --help`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};
use octopus_rt::RtConfig;
use octopusd::daemon::{BackendChoice, DaemonOptions};

/// The octopus leg controller for Octopus III.
#[derive(Debug, Parser)]
#[command(name = "octopusd", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the daemon (the default).
    Run(Box<RunArgs>),
    /// The main job: run the daemon on the simulated robot, walk onto the
    /// paper's bricks through the operator interface, write log and report.
    Demo(octopusd::demo::DemoArgs),
    /// Validate the configuration files (robot, estimation, gait, safety,
    /// scenario or EtherCAT, key file, calibration) as `run` would, without
    /// starting anything; prints the effective configuration as JSON.
    /// Exit 0 when valid, 1 with the error naming the file and key.
    CheckConfig(Box<RunArgs>),
    /// Serve the simulated robot as 18 emulated EtherCAT drives on a network
    /// interface (a "virtual robot bus", e.g. one end of a veth pair).
    VirtualBus(octopusd::virtual_bus::VirtualBusArgs),
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum BackendKind {
    /// The built-in simulated robot.
    Sim,
    /// EtherCAT drives on `--interface`.
    Ethercat,
}

#[derive(Debug, Clone, Args)]
struct RunArgs {
    /// Robot description (default: the built-in config/octopus3.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Estimator configuration (default: the built-in config/estimation.toml).
    #[arg(long)]
    estimation: Option<PathBuf>,
    /// Gait configuration (default: the built-in config/gait.toml).
    #[arg(long)]
    gait: Option<PathBuf>,
    /// Safety supervisor limits: a TOML table of overrides on the limits
    /// derived from the robot description (docs/configuration.md).
    #[arg(long)]
    safety: Option<PathBuf>,
    /// Drive backend.
    #[arg(long, value_enum, default_value = "sim")]
    backend: BackendKind,
    /// Simulation scenario: flat, brick-10cm, bricks-20cm, or a TOML file.
    #[arg(long, default_value = "flat")]
    scenario: String,
    /// Network interface for `--backend ethercat`.
    #[arg(long)]
    interface: Option<String>,
    /// EtherCAT backend configuration (drive map, PDO mapping, scaling);
    /// default: the real robot's (see crates/octopus-ethercat/ethercat.example.toml).
    #[arg(long)]
    ethercat_config: Option<PathBuf>,
    /// Directory for the MCAP log.
    #[arg(long, default_value = "runs")]
    log_dir: PathBuf,
    /// Log file name inside the log directory.
    #[arg(long)]
    log_name: Option<String>,
    /// Unix socket (default /run/octopus/octopusd.sock, or a temp dir without /run access).
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Also listen on TCP, e.g. 127.0.0.1:7878. A non-loopback address
    /// needs --auth-token-file.
    #[arg(long)]
    tcp: Option<SocketAddr>,
    /// Serve the web operator console on this address, e.g. 127.0.0.1:8080
    /// (open http://127.0.0.1:8080/ in a browser). A non-loopback address
    /// needs --auth-token-file; with a key the page asks for it.
    #[arg(long)]
    console: Option<SocketAddr>,
    /// Pre-shared key for a non-loopback --tcp address: a file of at least
    /// 16 bytes that only its owner may access (mode 0600 or 0400). Every
    /// connection on that listener must send it first (`auth`).
    #[arg(long)]
    auth_token_file: Option<PathBuf>,
    /// Operator lease timeout (s, wall clock): the holder must send a
    /// heartbeat within it, or the robot finishes its step and stops.
    #[arg(long, default_value_t = octopusd::operator::DEFAULT_LEASE_TIMEOUT_S)]
    lease_timeout_s: f64,
    /// SCHED_FIFO priority of the control thread (1-99; 0 = normal priority).
    #[arg(long, default_value_t = 80)]
    rt_priority: u8,
    /// Pin the control thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Do not lock memory (mlockall).
    #[arg(long)]
    no_mlock: bool,
    /// Simulation only: run as fast as possible instead of at 1 kHz wall time.
    #[arg(long)]
    fast: bool,
    /// Force-estimator calibration file (default: <log-dir>/calibration.toml).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Missed 1 ms periods the loop may accumulate before it faults
    /// (`loop_overruns`; one leaks out every 10 cycles). 100 = a 100 ms
    /// stall. Raise it only where timing is not under test (normal priority
    /// on a shared machine).
    #[arg(long, default_value_t = octopus_control::controller::OVERRUN_BUDGET)]
    overrun_budget: u32,
}

impl RunArgs {
    fn options(&self) -> Result<DaemonOptions> {
        let backend = match self.backend {
            BackendKind::Sim => BackendChoice::Sim {
                scenario: self.scenario.clone(),
            },
            BackendKind::Ethercat => BackendChoice::Ethercat {
                interface: self.interface.clone().ok_or_else(|| {
                    anyhow::anyhow!("--backend ethercat needs --interface NAME (e.g. enp2s0)")
                })?,
                config: self.ethercat_config.clone(),
            },
        };
        Ok(DaemonOptions {
            config: self.config.clone(),
            estimation: self.estimation.clone(),
            gait: self.gait.clone(),
            safety: self.safety.clone(),
            backend,
            log_dir: self.log_dir.clone(),
            log_name: self.log_name.clone(),
            socket: self
                .socket
                .clone()
                .unwrap_or_else(octopusd::server::default_socket),
            tcp: self.tcp,
            auth_token_file: self.auth_token_file.clone(),
            console: self.console,
            lease_timeout_s: self.lease_timeout_s,
            rt: RtConfig {
                fifo_priority: (self.rt_priority > 0).then_some(self.rt_priority),
                cpu: self.cpu,
                lock_memory: !self.no_mlock,
                ..RtConfig::default()
            },
            fast: self.fast,
            shutdown_timeout_s: 120.0,
            calibration: self.calibration.clone(),
            overrun_budget: self.overrun_budget,
        })
    }
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Demo(args)) => octopusd::demo::run(&args),
        Some(Command::VirtualBus(args)) => octopusd::virtual_bus::run(&args),
        Some(Command::Run(args)) => run(&args),
        Some(Command::CheckConfig(args)) => check_config(&args),
        None => run(&cli.run),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("octopusd: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn check_config(args: &RunArgs) -> Result<()> {
    let cfg = octopusd::daemon::check_config(&args.options()?)?;
    println!("{}", serde_json::to_string_pretty(&cfg)?);
    eprintln!("octopusd: configuration valid");
    Ok(())
}

fn run(args: &RunArgs) -> Result<()> {
    let opts = args.options()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let end = octopusd::daemon::run(&opts, stop)?;
    eprintln!(
        "octopusd: stopped after {} cycles; drives {}; log {} ({} cycles written, {} dropped)",
        end.cycles,
        if end.safe {
            "in the safe state"
        } else {
            "NOT confirmed safe (shutdown timed out)"
        },
        end.log.path.display(),
        end.log.cycles,
        end.log.dropped
    );
    if !end.safe {
        anyhow::bail!("shutdown did not reach the safe state in time");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! The documentation matches the code: every flag of `octopusd` and
    //! every configuration key appear in the docs.

    use super::*;
    use clap::CommandFactory;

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
            flags(s, &format!("{path} {}", s.get_name()), out);
        }
    }

    /// `word` occurs in `text` delimited (not as part of a longer name).
    fn mentions(text: &str, word: &str) -> bool {
        text.match_indices(word).any(|(i, _)| {
            let after = text[i + word.len()..].chars().next();
            let before = text[..i].chars().next_back();
            let name =
                |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '-');
            // A flag may follow anything; a key must start a word.
            let starts_word = !name(before) || word.starts_with("--");
            !name(after) && starts_word
        })
    }

    #[test]
    fn every_flag_is_documented() {
        let docs = docs();
        let mut all = Vec::new();
        flags(&Cli::command(), "octopusd", &mut all);
        assert!(all.len() > 20, "{all:?}");
        let missing: Vec<_> = all.iter().filter(|(_, f)| !mentions(&docs, f)).collect();
        assert!(
            missing.is_empty(),
            "flags the docs do not mention: {missing:?}"
        );
    }

    /// The keys of a TOML or JSON tree (every table and array-of-tables level).
    fn keys(v: &serde_json::Value, out: &mut std::collections::BTreeSet<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    out.insert(k.clone());
                    keys(x, out);
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|x| keys(x, out)),
            _ => {}
        }
    }

    #[test]
    fn every_config_key_is_documented() {
        let docs = docs();
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut all = std::collections::BTreeSet::new();
        // The shipped files.
        let mut files = vec![
            root.join("config/octopus3.toml"),
            root.join("config/estimation.toml"),
            root.join("config/gait.toml"),
            root.join("crates/octopus-ethercat/ethercat.example.toml"),
        ];
        for e in std::fs::read_dir(root.join("config/scenarios")).unwrap() {
            files.push(e.unwrap().path());
        }
        for f in &files {
            let v: toml::Value = toml::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
            keys(&serde_json::to_value(v).unwrap(), &mut all);
        }
        // Every key the serde structs accept (a file may set any of them).
        let robot = octopus_robot::RobotDescription::octopus3();
        keys(
            &serde_json::to_value(octopus_gait::GaitConfig::default()).unwrap(),
            &mut all,
        );
        keys(
            &serde_json::to_value(octopus_estimation::EstimationConfig::default()).unwrap(),
            &mut all,
        );
        keys(
            &serde_json::to_value(octopus_safety::SafetyConfig::for_robot(&robot)).unwrap(),
            &mut all,
        );
        assert!(all.len() > 80, "{all:?}");
        let missing: Vec<_> = all.iter().filter(|k| !mentions(&docs, k)).collect();
        assert!(
            missing.is_empty(),
            "config keys the docs do not mention: {missing:?}"
        );
    }
}
