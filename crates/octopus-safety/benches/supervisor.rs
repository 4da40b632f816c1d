//! Cost of one supervised cycle, against the baseline of the daemon's
//! previous limit stage (clamp to the stroke margin and the per-cycle speed
//! step), measured in the same run.

use std::hint::black_box;

use octopus_bus::BusFeedback;
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;
use octopus_safety::{AXES, LEGS, SafetyConfig, Supervisor, SupervisorInput};

fn main() {
    divan::main();
}

struct Setup {
    sup: Supervisor,
    fb: BusFeedback,
    force: [Vec3; LEGS],
    desired: Vec<[f64; AXES]>,
    strokes: [(f64, f64); AXES],
}

fn setup() -> Setup {
    let robot = RobotDescription::octopus3();
    let cfg = SafetyConfig::for_robot(&robot);
    let start = [0.85; AXES];
    let sup = Supervisor::new(&robot, cfg, 0.001, &start).unwrap();
    let mut fb = BusFeedback::default();
    for f in fb.axes.iter_mut() {
        f.position_m = 0.85;
        f.status_word = StatusWord(StatusWord::encode(Cia402State::OperationEnabled));
    }
    // A smooth sine per axis (what the gait sends): mostly pass-through.
    let desired = (0..1000)
        .map(|k| std::array::from_fn(|a| 0.85 + 0.01 * ((k as f64) * 0.005 + a as f64).sin()))
        .collect();
    let strokes = std::array::from_fn(|a| {
        let s = sup.axis_limits(a);
        (s.lo_m, s.hi_m)
    });
    Setup {
        sup,
        fb,
        force: [Vec3::new(0.0, 450.0, 0.0); LEGS],
        desired,
        strokes,
    }
}

/// The supervisor: every check, shaping with braking room, 1000 cycles.
#[divan::bench]
fn supervisor_1000_cycles(b: divan::Bencher) {
    let mut s = setup();
    b.bench_local(|| {
        for d in &s.desired {
            let out = s.sup.check(&SupervisorInput {
                desired_m: d,
                feedback: &s.fb,
                foot_force_n: &s.force,
                ik_failed: [false; LEGS],
            });
            black_box(out.targets_m[0]);
        }
    });
}

/// Baseline: the controller's old "5. Limits" stage, 1000 cycles.
#[divan::bench]
fn baseline_clamp_1000_cycles(b: divan::Bencher) {
    let s = setup();
    let max_step = 0.2362 * 0.001;
    let mut targets = [0.85; AXES];
    b.bench_local(|| {
        for d in &s.desired {
            for ax in 0..AXES {
                let (lo, hi) = s.strokes[ax];
                let mut t = d[ax];
                if !t.is_finite() {
                    t = targets[ax];
                }
                let prev = targets[ax];
                let mut l = prev + (t - prev).clamp(-max_step, max_step);
                if !l.is_finite() {
                    l = s.fb.axes[ax].position_m;
                }
                targets[ax] = l.clamp(lo, hi);
            }
            black_box(targets[0]);
        }
    });
}
