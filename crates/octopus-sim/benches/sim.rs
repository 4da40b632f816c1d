//! Simulation speed: simulated seconds per wall-clock second for the whole
//! robot (18 drives, six legs, body, terrain) on one core.
//!
//! `walk_bricks_20cm_1s` runs 1000 control cycles (1 simulated second) of a
//! scripted tripod walk on `bricks-20cm`, the targets precomputed so only the
//! plant is timed; `stand_flat_1s` is the baseline: the same robot standing
//! on flat ground. Real-time factor = 1 s / the time per iteration.

use divan::{Bencher, black_box};
use nalgebra::Vector3;
use octopus_bus::cia402::Enabler;
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveBus, DriveCommand, OperationMode};
use octopus_robot::RobotDescription;
use octopus_sim::{STANDING_FEET_BODY_M, Scenario, SimRobot};

fn main() {
    divan::main();
}

/// Scripted tripod gait targets for `cycles` cycles (step 0.14 m, lift
/// 0.115 m, 1.6 s per half-cycle), from the controller's IK.
fn gait_targets(desc: &RobotDescription, cycles: usize) -> Vec<[f64; AXIS_COUNT]> {
    let kin = desc.body_kinematics();
    (0..cycles)
        .map(|c| {
            let t = c as f64 * 1e-3;
            let half_period = 1.6;
            let ramp = (t / (2.0 * half_period)).min(1.0);
            let phase = t / half_period;
            let half = phase.floor() as usize;
            let tau = phase - half as f64;
            let mut feet = STANDING_FEET_BODY_M.map(Vector3::from);
            for (i, f) in feet.iter_mut().enumerate() {
                let swinging = half % 2 == i % 2;
                let s = (std::f64::consts::PI * tau).cos();
                let u = if swinging { -s } else { s };
                f.z -= 0.07 * ramp * u;
                if swinging {
                    f.y += 0.115 * ramp * (std::f64::consts::PI * tau).sin();
                }
            }
            let ik = kin.inverse(&feet).expect("gait in workspace");
            let mut out = [0.0; AXIS_COUNT];
            for (i, s) in ik.iter().enumerate() {
                out[3 * i..3 * i + 3].copy_from_slice(s.lengths_m.as_slice());
            }
            out
        })
        .collect()
}

/// A robot enabled and driven `warmup` cycles into `targets`, ready to time.
struct Run {
    sim: SimRobot,
    enablers: [Enabler; AXIS_COUNT],
    fb: BusFeedback,
    next: usize,
}

impl Run {
    fn new(scenario: &str, targets: &[[f64; AXIS_COUNT]], warmup: usize) -> Run {
        let desc = RobotDescription::octopus3();
        let sc = Scenario::builtin(scenario).unwrap();
        let mut run = Run {
            sim: SimRobot::new(&desc, &sc).unwrap(),
            enablers: [Enabler::new(); AXIS_COUNT],
            fb: BusFeedback::default(),
            next: 0,
        };
        for _ in 0..warmup {
            run.cycle(targets);
        }
        run
    }

    fn cycle(&mut self, targets: &[[f64; AXIS_COUNT]]) {
        let t = &targets[self.next.min(targets.len() - 1)];
        self.next += 1;
        let mut cmds = [DriveCommand::default(); AXIS_COUNT];
        for (i, c) in cmds.iter_mut().enumerate() {
            let s = self.enablers[i].step(self.fb.axes[i].status_word);
            *c = DriveCommand {
                target_position_m: t[i],
                control_word: s.control_word,
                mode: OperationMode::CyclicSyncPosition,
            };
        }
        self.sim.exchange(black_box(&cmds), &mut self.fb).unwrap();
    }
}

impl Clone for Run {
    fn clone(&self) -> Self {
        Run {
            sim: self.sim.clone(),
            enablers: self.enablers,
            fb: self.fb,
            next: self.next,
        }
    }
}

const CYCLES_PER_SECOND: usize = 1000;

#[divan::bench(sample_count = 20, sample_size = 1)]
fn walk_bricks_20cm_1s(b: Bencher) {
    let desc = RobotDescription::octopus3();
    let targets = gait_targets(&desc, 8000);
    // Start mid-walk (after the 3.2 s ramp-up), one simulated second per iteration.
    let start = Run::new("bricks-20cm", &targets, 4000);
    b.with_inputs(|| start.clone())
        .bench_local_values(|mut run| {
            for _ in 0..CYCLES_PER_SECOND {
                run.cycle(&targets);
            }
            run.sim.time_s()
        });
}

#[divan::bench(sample_count = 20, sample_size = 1)]
fn stand_flat_1s(b: Bencher) {
    let desc = RobotDescription::octopus3();
    let targets = gait_targets(&desc, 1);
    let start = Run::new("flat", &targets, 100);
    b.with_inputs(|| start.clone())
        .bench_local_values(|mut run| {
            for _ in 0..CYCLES_PER_SECOND {
                run.cycle(&targets);
            }
            run.sim.time_s()
        });
}
