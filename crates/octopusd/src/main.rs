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
