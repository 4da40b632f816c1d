//! Start-up, wiring and orderly shutdown of the daemon.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use octopus_estimation::EstimationConfig;
use octopus_gait::GaitConfig;
use octopus_robot::RobotDescription;
use octopus_rt::{CycleStats, DmaLatencyGuard, Pacing, RtConfig};
use octopus_sim::{Scenario, SimRobot};

use crate::backend::Backend;
use crate::logging::LogSummary;
use crate::notify::Notifier;
use crate::operator::Authority;
use crate::runloop::{LoopParts, spawn};
use crate::server::{Shared, bind_tcp, bind_unix, load_token, serve_tcp, serve_unix};
use crate::{bridge, console, logging};
use octopus_control::Controller;

/// Which drives to run on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BackendChoice {
    /// The built-in simulated robot with a scenario (built-in name or TOML path).
    Sim {
        /// Scenario name (`flat`, `brick-10cm`, `bricks-20cm`) or file.
        scenario: String,
    },
    /// EtherCAT on a network interface.
    Ethercat {
        /// Interface name.
        interface: String,
        /// Backend configuration (drive map, PDO mapping, scaling, timeouts);
        /// `None` for the real robot's defaults.
        config: Option<PathBuf>,
    },
}

/// Everything `octopusd run` is told.
#[derive(Debug, Clone)]
pub struct DaemonOptions {
    /// Robot description file (`None`: the built-in real robot).
    pub config: Option<PathBuf>,
    /// Estimator configuration file (`None`: the paper's defaults).
    pub estimation: Option<PathBuf>,
    /// Gait configuration file (`None`: the paper's defaults).
    pub gait: Option<PathBuf>,
    /// Safety limits file: overrides on the robot-derived defaults (`None`:
    /// the defaults).
    pub safety: Option<PathBuf>,
    /// Backend.
    pub backend: BackendChoice,
    /// Where the MCAP log goes.
    pub log_dir: PathBuf,
    /// Log file name (default: `octopus-<UTC time>.mcap`).
    pub log_name: Option<String>,
    /// Unix socket path.
    pub socket: PathBuf,
    /// Optional TCP address: loopback, or any other with `auth_token_file`.
    pub tcp: Option<SocketAddr>,
    /// The pre-shared key for a non-loopback TCP listener (a file only its
    /// owner may access, at least 16 bytes).
    pub auth_token_file: Option<PathBuf>,
    /// The web console's address (`--console`): loopback, or any other
    /// with `auth_token_file` (then every page must enter the key).
    pub console: Option<SocketAddr>,
    /// The operator lease's timeout (s, wall clock): the holder must
    /// heartbeat within it, or the link counts as lost.
    pub lease_timeout_s: f64,
    /// Real-time thread set-up.
    pub rt: RtConfig,
    /// Run the simulation as fast as possible instead of at 1 kHz wall time.
    pub fast: bool,
    /// Maximum time for a safe shutdown (finish the step, disable) (s).
    pub shutdown_timeout_s: f64,
    /// Force-estimator calibration file: loaded at start if it exists,
    /// written when `calibrate` completes (default `<log_dir>/calibration.toml`).
    pub calibration: Option<PathBuf>,
    /// Missed periods tolerated before `loop_overruns` (see
    /// [`octopus_control::controller::OVERRUN_BUDGET`]).
    pub overrun_budget: u32,
}

/// What a finished run reports.
#[derive(Debug)]
pub struct DaemonEnd {
    /// Cycles run.
    pub cycles: u64,
    /// Whether the drives reached the safe state before exit.
    pub safe: bool,
    /// The log.
    pub log: LogSummary,
}

pub use octopus_control::defaults::{DEFAULT_ESTIMATION_TOML, DEFAULT_GAIT_TOML};

/// The controller with the built-in estimator and gait configurations for a
/// bus of period `dt_s` (see `octopus_control::defaults::controller`).
pub fn default_controller(robot: &RobotDescription, dt_s: f64) -> Result<Controller> {
    Ok(octopus_control::defaults::controller(robot, dt_s)?)
}

/// The estimator configuration from `path`, or the built-in defaults.
pub fn estimation_config(path: Option<&Path>) -> Result<EstimationConfig> {
    Ok(match path {
        Some(p) => load_toml(p, |t| Ok(EstimationConfig::from_toml_str(t, p)?))?,
        None => EstimationConfig::from_toml_str(
            DEFAULT_ESTIMATION_TOML,
            Path::new("<built-in config/estimation.toml>"),
        )?,
    })
}

/// The gait configuration from `path`, or the built-in defaults.
pub fn gait_config(path: Option<&Path>) -> Result<GaitConfig> {
    Ok(match path {
        Some(p) => load_toml(p, |t| Ok(GaitConfig::from_toml_str(t)?))?,
        None => {
            GaitConfig::from_toml_str(DEFAULT_GAIT_TOML).context("<built-in config/gait.toml>")?
        }
    })
}

fn load_toml<T>(path: &Path, parse: impl FnOnce(&str) -> Result<T>) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    parse(&text).with_context(|| format!("{}", path.display()))
}

/// The supervisor's limits: the defaults derived from `robot`, with the
/// overrides of `path` if given (validated against the robot).
pub fn safety_config(
    path: Option<&Path>,
    robot: &RobotDescription,
) -> Result<octopus_safety::SafetyConfig> {
    Ok(match path {
        Some(p) => load_toml(p, |t| {
            Ok(octopus_safety::SafetyConfig::from_toml_str(t, robot, p)?)
        })?,
        None => octopus_safety::SafetyConfig::for_robot(robot),
    })
}

/// The daemon's effective configuration as JSON (what `octoctl config
/// show` prints): every estimator, gait and safety value in force (files
/// merged with the defaults), the robot and backend it runs, and the
/// daemon's own settings.
pub fn config_json(
    opts: &DaemonOptions,
    robot: &RobotDescription,
    estimation: &EstimationConfig,
    gait: &GaitConfig,
    safety: &octopus_safety::SafetyConfig,
    backend: serde_json::Value,
) -> serde_json::Value {
    let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
    serde_json::json!({
        "robot": {
            "name": robot.name,
            "source": robot.source.display().to_string(),
            "legs": robot.legs.iter().map(|l| l.name.clone()).collect::<Vec<_>>(),
        },
        "estimation": estimation,
        "estimation_file": path(&opts.estimation),
        "gait": gait,
        "gait_file": path(&opts.gait),
        "safety": safety,
        "safety_file": path(&opts.safety),
        "backend": backend,
        "daemon": {
            "log_dir": opts.log_dir.display().to_string(),
            "socket": opts.socket.display().to_string(),
            "tcp": opts.tcp.map(|a| a.to_string()),
            "authentication": opts.auth_token_file.is_some(),
            "lease_timeout_s": opts.lease_timeout_s,
            "rt_priority": opts.rt.fifo_priority,
            "cpu": opts.rt.cpu,
            "lock_memory": opts.rt.lock_memory,
            "fast": opts.fast,
            "shutdown_timeout_s": opts.shutdown_timeout_s,
            "calibration": opts
                .calibration
                .clone()
                .unwrap_or_else(|| opts.log_dir.join("calibration.toml"))
                .display()
                .to_string(),
            "overrun_budget": opts.overrun_budget,
        },
    })
}

/// The scenario of a simulated run: a built-in name or a TOML file.
fn load_scenario(scenario: &str) -> Result<Scenario> {
    Ok(
        if Path::new(scenario).exists() || scenario.ends_with(".toml") {
            Scenario::load(Path::new(scenario))?
        } else {
            Scenario::builtin(scenario)?
        },
    )
}

/// `octopusd check-config`: loads and validates every file `opts` names
/// (robot, estimator, gait, safety, scenario or EtherCAT configuration,
/// the key file, a calibration file if present) exactly as the daemon
/// would at start-up, without opening a socket, a log or the bus; the
/// effective configuration when everything is valid.
pub fn check_config(opts: &DaemonOptions) -> Result<serde_json::Value> {
    if let Some(f) = &opts.auth_token_file {
        load_token(f)?;
    }
    let robot = match &opts.config {
        Some(p) => RobotDescription::load(p)?,
        None => RobotDescription::octopus3(),
    };
    let est_cfg = estimation_config(opts.estimation.as_deref())?;
    let gait_cfg = gait_config(opts.gait.as_deref())?;
    let safety_cfg = safety_config(opts.safety.as_deref(), &robot)?;
    let (backend, dt) = match &opts.backend {
        BackendChoice::Sim { scenario } => {
            let sc = load_scenario(scenario)?;
            (
                serde_json::json!({"kind": "sim", "scenario": sc.name}),
                0.001,
            )
        }
        BackendChoice::Ethercat { interface, config } => {
            let cfg = match config {
                Some(p) => octopus_ethercat::EthercatConfig::load(p)?,
                None => octopus_ethercat::EthercatConfig::default(),
            };
            (
                serde_json::json!({
                    "kind": "ethercat",
                    "interface": interface,
                    "config_file": config.as_ref().map(|p| p.display().to_string()),
                }),
                cfg.cycle_period_s,
            )
        }
    };
    let mut controller =
        Controller::with_safety(&robot, &est_cfg, gait_cfg.clone(), safety_cfg, dt)?;
    let cal_path = opts
        .calibration
        .clone()
        .unwrap_or_else(|| opts.log_dir.join("calibration.toml"));
    if cal_path.exists() {
        let text = std::fs::read_to_string(&cal_path)
            .with_context(|| format!("{}: cannot read", cal_path.display()))?;
        let cal = octopus_estimation::Calibration::from_toml_str(&text, &cal_path)?;
        controller.apply_calibration(cal).with_context(|| {
            format!(
                "{}: this calibration belongs to another robot description or estimator \
                 configuration",
                cal_path.display()
            )
        })?;
    }
    Ok(config_json(
        opts,
        &robot,
        &est_cfg,
        &gait_cfg,
        &safety_cfg,
        backend,
    ))
}

/// UTC `YYYYMMDD-HHMMSS` for log names, now.
pub fn utc_stamp() -> String {
    utc_stamp_at(jiff::Timestamp::now())
}

/// UTC `YYYYMMDD-HHMMSS` of `t` (jiff: a timestamp formats in UTC, no
/// time-zone database needed).
pub fn utc_stamp_at(t: jiff::Timestamp) -> String {
    t.strftime("%Y%m%d-%H%M%S").to_string()
}

/// Runs the daemon until SIGINT/SIGTERM (or `stop` is set), then shuts down
/// safely. Prints start-up information and warnings to stderr.
pub fn run(opts: &DaemonOptions, stop: Arc<AtomicBool>) -> Result<DaemonEnd> {
    let authority = Authority::new(opts.lease_timeout_s)?;
    // The key is checked before anything else starts, so that a bad file
    // never leaves a half-started daemon.
    let token = opts
        .auth_token_file
        .as_deref()
        .map(load_token)
        .transpose()?
        .map(Arc::new);
    let robot = match &opts.config {
        Some(p) => RobotDescription::load(p)?,
        None => RobotDescription::octopus3(),
    };
    let est_cfg = estimation_config(opts.estimation.as_deref())?;
    let gait_cfg = gait_config(opts.gait.as_deref())?;
    let safety_cfg = safety_config(opts.safety.as_deref(), &robot)?;
    let workspace = octopus_gait::Workspace::new(&robot, &gait_cfg);
    let mut metadata = BTreeMap::new();
    metadata.insert("robot".to_string(), robot.name.clone());
    metadata.insert(
        "robot_source".to_string(),
        robot.source.display().to_string(),
    );
    metadata.insert("started_utc".to_string(), utc_stamp());
    let (backend, pacing) = match &opts.backend {
        BackendChoice::Sim { scenario } => {
            let sc = load_scenario(scenario)?;
            metadata.insert("backend".to_string(), "sim".to_string());
            metadata.insert("scenario".to_string(), sc.name.clone());
            let sim = SimRobot::new(&robot, &sc)?;
            let pacing = if opts.fast {
                Pacing::AsFastAsPossible
            } else {
                Pacing::RealTime
            };
            (Backend::Sim(Box::new(sim)), pacing)
        }
        BackendChoice::Ethercat { interface, config } => {
            let cfg = match config {
                Some(p) => octopus_ethercat::EthercatConfig::load(p)?,
                None => octopus_ethercat::EthercatConfig::default(),
            };
            metadata.insert("backend".to_string(), format!("ethercat:{interface}"));
            eprintln!("octopusd: bringing up the EtherCAT segment on {interface}");
            let bus = octopus_ethercat::EthercatBus::open(cfg, &robot, interface)
                .with_context(|| format!("EtherCAT start-up on {interface}"))?;
            for w in bus.startup_warnings() {
                eprintln!("octopusd: EtherCAT start-up on {interface}: warning: {w}");
            }
            let pacing = if opts.fast {
                eprintln!(
                    "octopusd: warning: --fast on EtherCAT runs cycles back to back; \
                     only for the emulated bus in tests"
                );
                Pacing::AsFastAsPossible
            } else {
                Pacing::RealTime
            };
            (Backend::Bus(Box::new(bus)), pacing)
        }
    };
    let dt = backend.cycle_period_s();
    let config = config_json(
        opts,
        &robot,
        &est_cfg,
        &gait_cfg,
        &safety_cfg,
        match &opts.backend {
            BackendChoice::Sim { .. } => serde_json::json!({
                "kind": "sim",
                "scenario": metadata.get("scenario"),
                "fast": opts.fast,
            }),
            BackendChoice::Ethercat { interface, config } => serde_json::json!({
                "kind": "ethercat",
                "interface": interface,
                "config_file": config.as_ref().map(|p| p.display().to_string()),
                "cycle_period_s": dt,
            }),
        },
    );
    let mut controller = Controller::with_safety(&robot, &est_cfg, gait_cfg, safety_cfg, dt)?;
    controller.set_overrun_budget(opts.overrun_budget);
    let cal_path = opts
        .calibration
        .clone()
        .unwrap_or_else(|| opts.log_dir.join("calibration.toml"));
    if cal_path.exists() {
        let text = std::fs::read_to_string(&cal_path)
            .with_context(|| format!("{}: cannot read", cal_path.display()))?;
        let cal = octopus_estimation::Calibration::from_toml_str(&text, &cal_path)?;
        controller.apply_calibration(cal).with_context(|| {
            format!(
                "{}: this calibration belongs to another robot description or estimator \
                 configuration; recalibrate (octoctl calibrate) or remove the file",
                cal_path.display()
            )
        })?;
        eprintln!(
            "octopusd: force calibration loaded from {}",
            cal_path.display()
        );
    }
    let calibration_file = Some((
        cal_path,
        controller.calibration_config_id().to_string(),
        robot.name.clone(),
    ));

    std::fs::create_dir_all(&opts.log_dir)
        .with_context(|| format!("cannot create log directory {}", opts.log_dir.display()))?;
    let log_path = opts.log_dir.join(
        opts.log_name
            .clone()
            .unwrap_or_else(|| format!("octopus-{}.mcap", utc_stamp())),
    );
    let (producer, consumer) = octopus_telemetry::channel(16_384);
    let dropped = consumer.dropped_counter();
    let live = Arc::new(crate::live::Live::new());
    let writer = logging::spawn_with_live(
        log_path.clone(),
        metadata,
        consumer,
        opts.console.map(|_| live.clone()),
    )?;

    let unix = bind_unix(&opts.socket)?;
    let tcp = opts
        .tcp
        .map(|a| bind_tcp(a, token.as_deref()).map(|l| (a, l)))
        .transpose()?;
    let console = opts
        .console
        .map(|a| console::bind(a, token.as_deref()).map(|l| (a, l)))
        .transpose()?;
    let (ports, side) = bridge::rings();
    let (cmd_tx, cmd_rx) = mpsc::channel();
    let stats = Arc::new(CycleStats::default());
    let shared = Arc::new(Shared {
        config,
        latest: Mutex::new(crate::link::Snapshot::default()),
        stats: stats.clone(),
        dropped: dropped.clone(),
        commands: Mutex::new(cmd_tx),
        stopping: AtomicBool::new(false),
        calibration_file,
        authority,
        live,
    });
    let dma = DmaLatencyGuard::acquire();
    if let Err(e) = &dma {
        eprintln!("octopusd: warning: cannot hold /dev/cpu_dma_latency at 0: {e}");
    }
    let mut rt = opts.rt.clone();
    if pacing == Pacing::AsFastAsPossible && rt.fifo_priority.is_some() {
        // A loop that never sleeps must not run at SCHED_FIFO: it would starve
        // every normal thread on its CPU (the log writer, the server, and the
        // EtherCAT transport of a virtual bus on the same machine).
        rt.fifo_priority = None;
        eprintln!("octopusd: --fast: the loop runs at normal priority (it never sleeps)");
    }
    let (ready_tx, ready_rx) = mpsc::channel();
    let loop_handle = spawn(
        LoopParts {
            controller,
            backend,
            side,
            telemetry: producer,
            stats: stats.clone(),
            stop: stop.clone(),
            pacing,
            rt,
            shutdown_budget_cycles: (opts.shutdown_timeout_s / dt) as u64,
        },
        ready_tx,
    )?;
    if let Ok(report) = ready_rx.recv_timeout(Duration::from_secs(5)) {
        for w in &report.warnings {
            eprintln!("octopusd: warning: {w}");
        }
    }
    {
        let s = shared.clone();
        std::thread::Builder::new()
            .name("octopus-unix".into())
            .spawn(move || serve_unix(unix, s))?;
    }
    if let Some((addr, l)) = tcp {
        let s = shared.clone();
        // Loopback stays key-free (like the Unix socket, reachable only from
        // this machine); any other address needs the key on every connection.
        let key = token.clone().filter(|_| !addr.ip().is_loopback());
        eprintln!(
            "octopusd: listening on TCP {addr}{}",
            if key.is_some() {
                " (authentication required)"
            } else {
                ""
            }
        );
        std::thread::Builder::new()
            .name("octopus-tcp".into())
            .spawn(move || serve_tcp(l, s, key))?;
    }
    if let Some((addr, l)) = console {
        let s = shared.clone();
        // A configured key is required by the console on every address: a
        // web page is reachable by any browser tab and process on the machine.
        let c = Arc::new(console::Console::new(addr, token.clone(), workspace));
        eprintln!(
            "octopusd: web console on http://{addr}/{}",
            if token.is_some() {
                " (the page asks for the key)"
            } else {
                ""
            }
        );
        std::thread::Builder::new()
            .name("octopus-console".into())
            .spawn(move || console::serve(l, s, c))?;
    }
    {
        let s = shared.clone();
        std::thread::Builder::new()
            .name("octopus-deadman".into())
            .spawn(move || crate::operator::watch(&s.authority, &s.commands, &s.stopping))?;
    }
    let bridge_handle = {
        let s = shared.clone();
        std::thread::Builder::new()
            .name("octopus-bridge".into())
            .spawn(move || bridge::run(ports, cmd_rx, s))?
    };
    let notifier = Notifier::from_env();
    notifier.ready();
    eprintln!(
        "octopusd: running; socket {}, log {}",
        opts.socket.display(),
        log_path.display()
    );
    // Watchdog: pet systemd only while the loop keeps cycling. The stop
    // flag is looked at every 10 ms, so that STOPPING=1 goes out as the
    // safe shutdown starts (SIGTERM), with how long it may take.
    let interval = Notifier::watchdog_interval().map(|d| d / 2);
    let mut last_cycles = 0;
    let mut last_pet = Instant::now();
    let mut stopping_sent = false;
    let budget = Duration::from_secs_f64(opts.shutdown_timeout_s + 10.0);
    while !loop_handle.is_finished() {
        if !stopping_sent && stop.load(Ordering::Relaxed) {
            notifier.stopping(Some(budget));
            stopping_sent = true;
        }
        std::thread::sleep(Duration::from_millis(10));
        if let Some(iv) = interval
            && last_pet.elapsed() >= iv.min(Duration::from_millis(100))
        {
            let c = stats.snapshot().cycles;
            if c > last_cycles {
                notifier.watchdog();
            }
            last_cycles = c;
            last_pet = Instant::now();
        }
    }
    if !stopping_sent {
        // The loop ended on its own (a fatal bus error), or the stop came
        // within the last 10 ms.
        notifier.stopping(stop.load(Ordering::Relaxed).then_some(budget));
    }
    let end = loop_handle
        .join()
        .map_err(|_| anyhow::anyhow!("the control loop panicked"))?;
    shared.stopping.store(true, Ordering::Relaxed);
    let _ = bridge_handle.join();
    let log = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the log writer panicked"))??;
    let _ = std::fs::remove_file(&opts.socket);
    drop(dma);
    Ok(DaemonEnd {
        cycles: end.cycles,
        safe: end.safe,
        log,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps_of_known_instants() {
        let at = |secs| utc_stamp_at(jiff::Timestamp::from_second(secs).unwrap());
        assert_eq!(at(0), "19700101-000000");
        // A leap day, and the last second of a year (hand-computed).
        assert_eq!(at(951_782_400), "20000229-000000");
        assert_eq!(at(1_798_761_599), "20261231-235959");
        let s = utc_stamp();
        assert_eq!(s.len(), 15, "{s}");
        assert!(s.starts_with("20"), "{s}");
    }
}
