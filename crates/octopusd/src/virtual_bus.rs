//! `octopusd virtual-bus`: the simulated robot behind 18 emulated EtherCAT
//! drives on a network interface, so the EtherCAT backend (and the whole
//! daemon) can be run and tested without the robot. Each process-data frame
//! advances the simulation by one control period.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use octopus_ecat_emu::Segment;
use octopus_ecat_emu::net::SegmentServer;
use octopus_robot::RobotDescription;
use octopus_sim::{Scenario, SimRobot};

/// Options of `octopusd virtual-bus`.
#[derive(Debug, Clone, Args)]
pub struct VirtualBusArgs {
    /// Interface to serve on (e.g. the peer end of a veth pair).
    #[arg(long)]
    pub interface: String,
    /// Simulation scenario: flat, brick-10cm, bricks-20cm, or a TOML file.
    #[arg(long, default_value = "bricks-20cm")]
    pub scenario: String,
    /// Robot description (default: the built-in real robot).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Serves until SIGINT/SIGTERM.
pub fn run(args: &VirtualBusArgs) -> Result<()> {
    let robot = match &args.config {
        Some(p) => RobotDescription::load(p)?,
        None => RobotDescription::octopus3(),
    };
    let sc = if args.scenario.ends_with(".toml") {
        Scenario::load(std::path::Path::new(&args.scenario))?
    } else {
        Scenario::builtin(&args.scenario)?
    };
    let sim = SimRobot::new(&robot, &sc)?;
    let segment = Arc::new(Mutex::new(Segment::for_robot(&robot, Box::new(sim))));
    let _server = SegmentServer::start(&args.interface, segment.clone())
        .with_context(|| format!("cannot serve on {}", args.interface))?;
    eprintln!(
        "octopusd virtual-bus: 18 emulated drives of the simulated robot ({}) on {}",
        sc.name, args.interface
    );
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let s = segment.lock().map(|s| s.stats()).unwrap_or_default();
    eprintln!(
        "octopusd virtual-bus: stopped after {} frames, {} cycles, {} rejected, {} lost \
         (the simulator's frame-loss bursts)",
        s.frames, s.cycles, s.rejected, s.lost_replies
    );
    Ok(())
}
