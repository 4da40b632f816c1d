//! Compute time of one full control cycle (see docs/benchmarks.md).
//!
//! `full_cycle_walking`: one cycle as the daemon's sim backend runs it (the
//! plant's exchange, then FK, estimator, gait, IK, limits, record) while the
//! robot walks; `sim_exchange_walking`: the plant alone, the baseline. The
//! controller's own cost is the difference.

use divan::{Bencher, black_box};
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand};
use octopus_control::ControlCommand;
use octopus_control::Controller;
use octopus_gait::GaitState;
use octopus_robot::RobotDescription;
use octopus_sim::{Scenario, SimRobot};
use octopus_telemetry::CycleRecord;

fn main() {
    divan::main();
}

struct Rig {
    sim: SimRobot,
    ctl: Controller,
    fb: BusFeedback,
    cmds: [DriveCommand; AXIS_COUNT],
}

impl Rig {
    fn step(&mut self) {
        let bus = self.sim.exchange(&self.cmds, &mut self.fb);
        let mut rec = CycleRecord::default();
        self.ctl
            .cycle(&self.fb, bus.as_ref().map(|_| ()), &mut self.cmds, &mut rec);
        black_box(&rec);
    }
}

/// A robot standing up and walking on flat ground.
fn walking_rig() -> Rig {
    let robot = RobotDescription::octopus3();
    let sim = SimRobot::new(&robot, &Scenario::builtin("flat").unwrap()).unwrap();
    let ctl = octopus_control::defaults::controller(&robot, 0.001).unwrap();
    let mut rig = Rig {
        sim,
        ctl,
        fb: BusFeedback::default(),
        cmds: [DriveCommand::default(); AXIS_COUNT],
    };
    rig.ctl.handle(ControlCommand::Enable).unwrap();
    for _ in 0..500 {
        rig.step();
    }
    rig.ctl.handle(ControlCommand::Stand).unwrap();
    while rig.ctl.gait_state() != GaitState::Standing {
        rig.step();
    }
    rig.ctl
        .handle(ControlCommand::Walk {
            steps: 1000,
            stride_m: None,
            heading_rad: 0.0,
        })
        .unwrap();
    for _ in 0..2000 {
        rig.step();
    }
    rig
}

#[divan::bench(sample_count = 50, sample_size = 200)]
fn sim_exchange_walking(b: Bencher) {
    let mut rig = walking_rig();
    b.bench_local(|| {
        let _ = rig.sim.exchange(&rig.cmds, &mut rig.fb);
    });
}

#[divan::bench(sample_count = 50, sample_size = 200)]
fn full_cycle_walking(b: Bencher) {
    let mut rig = walking_rig();
    b.bench_local(|| rig.step());
    // Say what was measured: the gait state at the end of the samples.
    eprintln!(
        "full_cycle_walking ended in {:?} ({:?})",
        rig.ctl.gait_state(),
        rig.ctl.snapshot(None).gait_halt
    );
}
