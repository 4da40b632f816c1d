//! Property tests of the supervisor's guarantee: whatever the desired
//! targets, feedback and force estimates (NaN and infinities included), the
//! targets sent stay inside the stroke window and within the speed and
//! acceleration limits of the targets sent before.

use octopus_bus::BusFeedback;
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;
use octopus_safety::{AXES, LEGS, SafetyConfig, Supervisor, SupervisorInput};
use proptest::prelude::*;

const DT: f64 = 0.001;

/// One value as the gait or a drive might hand it over, good or hostile.
#[derive(Debug, Clone, Copy)]
enum Gen {
    /// A step from the previous value (m).
    Delta(f64),
    /// An absolute value anywhere near the strokes (m).
    Abs(f64),
    /// Any bit pattern of an f64.
    Bits(f64),
    Nan,
    Inf,
    NegInf,
    /// Exactly the axis' stroke maximum (inside the stroke, beyond the margin).
    StrokeMax,
    /// Exactly the axis' stroke minimum.
    StrokeMin,
}

fn value() -> impl Strategy<Value = Gen> {
    prop_oneof![
        8 => (-3e-4..3e-4f64).prop_map(Gen::Delta),
        3 => (-6e-3..6e-3f64).prop_map(Gen::Delta),
        2 => (0.6..1.2f64).prop_map(Gen::Abs),
        1 => any::<f64>().prop_map(Gen::Bits),
        1 => Just(Gen::Nan),
        1 => Just(Gen::Inf),
        1 => Just(Gen::NegInf),
    ]
}

fn apply(prev: f64, g: Gen) -> f64 {
    match g {
        Gen::Delta(d) if prev.is_finite() => prev + d,
        Gen::Delta(_) => 0.85,
        Gen::Abs(x) | Gen::Bits(x) => x,
        Gen::Nan => f64::NAN,
        Gen::Inf => f64::INFINITY,
        Gen::NegInf => f64::NEG_INFINITY,
        Gen::StrokeMax | Gen::StrokeMin => unreachable!("resolved per axis"),
    }
}

#[derive(Debug, Clone)]
struct Cycle {
    desired: [Gen; AXES],
    feedback: [Gen; AXES],
    current_a: f64,
    force: [Gen; LEGS],
    ik_failed: u8,
    /// Release a latched hold before this cycle (an accepted reset).
    release: bool,
    /// Axes the fault machine holds from this cycle on (bit per axis).
    hold_mask: u32,
}

fn cycle() -> impl Strategy<Value = Cycle> {
    (
        prop::array::uniform18(value()),
        prop::array::uniform18(value()),
        prop_oneof![3 => -3.0..3.0f64, 1 => -20.0..20.0f64, 1 => Just(f64::NAN)],
        prop::array::uniform6(value()),
        prop_oneof![9 => Just(0u8), 1 => any::<u8>()],
        prop::bool::weighted(0.2),
        prop_oneof![19 => Just(0u32), 1 => any::<u32>()],
    )
        .prop_map(
            |(desired, feedback, current_a, force, ik_failed, release, hold_mask)| Cycle {
                desired,
                feedback,
                current_a,
                force,
                ik_failed,
                release,
                hold_mask,
            },
        )
}

fn check_sequence(
    start_frac: [f64; AXES],
    cycles: &[Cycle],
    max_jump_m: f64,
) -> Result<(), TestCaseError> {
    let robot = RobotDescription::octopus3();
    let cfg = SafetyConfig {
        max_jump_m,
        ..SafetyConfig::for_robot(&robot)
    };
    let probe = Supervisor::new(&robot, cfg, DT, &[0.9; AXES]).unwrap();
    let lims: [_; AXES] = std::array::from_fn(|a| *probe.axis_limits(a));
    let start: [f64; AXES] =
        std::array::from_fn(|a| lims[a].lo_m + start_frac[a] * (lims[a].hi_m - lims[a].lo_m));
    let mut sup = Supervisor::new(&robot, cfg, DT, &start).unwrap();
    let mut desired = start;
    let mut fb = BusFeedback::default();
    for (a, f) in fb.axes.iter_mut().enumerate() {
        f.position_m = start[a];
        f.status_word = StatusWord(StatusWord::encode(Cia402State::OperationEnabled));
    }
    let mut force = [Vec3::new(0.0, 400.0, 0.0); LEGS];
    let mut prev_p = start;
    let mut prev_v = [0.0; AXES];
    for (k, c) in cycles.iter().enumerate() {
        if c.release {
            sup.release();
        }
        if c.hold_mask != 0 {
            sup.hold_axes(&std::array::from_fn(|a| c.hold_mask & (1 << a) != 0));
        }
        for a in 0..AXES {
            desired[a] = match c.desired[a] {
                Gen::StrokeMax => lims[a].hi_m + cfg.stroke_margin_m,
                Gen::StrokeMin => lims[a].lo_m - cfg.stroke_margin_m,
                g => apply(desired[a], g),
            };
            fb.axes[a].position_m = apply(fb.axes[a].position_m, c.feedback[a]);
            fb.axes[a].velocity_m_s = if c.feedback[a].is_bad() {
                f64::NAN
            } else {
                0.01
            };
            fb.axes[a].current_a = c.current_a;
        }
        for (l, f) in force.iter_mut().enumerate() {
            f.y = apply(f.y / 1e4, c.force[l]) * 1e4;
        }
        let ik_failed = std::array::from_fn(|l| c.ik_failed & (1 << l) != 0);
        let out = sup.check(&SupervisorInput {
            desired_m: &desired,
            feedback: &fb,
            foot_force_n: &force,
            ik_failed,
        });
        for a in 0..AXES {
            let p = out.targets_m[a];
            let l = &lims[a];
            prop_assert!(p.is_finite(), "cycle {k} axis {a}: {p}");
            prop_assert!(
                p >= l.lo_m && p <= l.hi_m,
                "cycle {k} axis {a}: {p} outside [{}, {}]",
                l.lo_m,
                l.hi_m
            );
            let v = (p - prev_p[a]) / DT;
            prop_assert!(
                v.abs() <= l.max_speed_m_s * (1.0 + 1e-9),
                "cycle {k} axis {a}: rate {v}"
            );
            let acc = (v - prev_v[a]) / DT;
            prop_assert!(
                acc.abs() <= l.max_accel_m_s2 * (1.0 + 1e-6),
                "cycle {k} axis {a}: acceleration {acc} (rate {} -> {v})",
                prev_v[a]
            );
            prev_p[a] = p;
            prev_v[a] = v;
        }
    }
    Ok(())
}

impl Gen {
    fn is_bad(&self) -> bool {
        matches!(self, Gen::Nan | Gen::Inf | Gen::NegInf)
    }
}

/// Runs a property on a thread with a large stack: the strategies' value
/// trees (18-element arrays of unions, hundreds of cycles) overflow the
/// default 2 MB test stack in unoptimised builds.
fn run_property<S, F>(strategy: S, test: F)
where
    S: Strategy + Send + 'static,
    S::Value: std::fmt::Debug,
    F: Fn(S::Value) -> Result<(), TestCaseError> + Send + 'static,
{
    std::thread::Builder::new()
        .stack_size(256 << 20)
        .spawn(move || {
            let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
                cases: 64,
                ..ProptestConfig::default()
            });
            if let Err(e) = runner.run(&strategy, test) {
                panic!("{e}");
            }
        })
        .unwrap()
        .join()
        .unwrap();
}

#[test]
fn no_input_sequence_yields_a_target_outside_the_limits() {
    run_property(
        (
            prop::array::uniform18(0.0..=1.0f64),
            prop::collection::vec(cycle(), 1..400),
        ),
        |(start, cycles)| check_sequence(start, &cycles, 0.005),
    );
}

/// The same with the jump guard opened wide, so that shaping (not the
/// latched hold) has to keep far-away targets within the limits.
#[test]
fn without_the_jump_guard_shaping_alone_keeps_the_limits() {
    run_property(
        (
            prop::array::uniform18(0.0..=1.0f64),
            prop::collection::vec(cycle(), 1..400),
        ),
        |(start, cycles)| check_sequence(start, &cycles, 10.0),
    );
}

/// Desired targets that sit on the stroke ends for runs of cycles: the
/// axes accelerate to full speed towards them and the braking guarantee
/// must stop every axis inside the margin window.
#[test]
fn chasing_the_stroke_ends_never_leaves_the_window() {
    let runs = prop::collection::vec(
        (
            prop::array::uniform18(prop_oneof![Just(Gen::StrokeMax), Just(Gen::StrokeMin)]),
            1..400usize,
        ),
        1..12,
    );
    run_property(
        (prop::array::uniform18(0.0..=1.0f64), runs),
        |(start, runs)| {
            let cycles: Vec<Cycle> = runs
                .into_iter()
                .flat_map(|(desired, n)| std::iter::repeat_n(desired, n))
                .map(|desired| Cycle {
                    desired,
                    feedback: [Gen::Delta(0.0); AXES],
                    current_a: 0.0,
                    force: [Gen::Delta(0.0); LEGS],
                    ik_failed: 0,
                    release: true,
                    hold_mask: 0,
                })
                .collect();
            // Jump guard open: the targets run into the stroke ends at full speed.
            check_sequence(start, &cycles, 10.0)
        },
    );
}

/// Starting at the home stop (below the margin): targets only move into the
/// window, never further out, under the same limits.
#[test]
fn from_the_home_stop_targets_only_move_in() {
    let robot = RobotDescription::octopus3();
    let cfg = SafetyConfig::for_robot(&robot);
    let home: [f64; AXES] = std::array::from_fn(|a| if a % 3 == 0 { 0.676 } else { 0.698 });
    let mut sup = Supervisor::new(&robot, cfg, DT, &home).unwrap();
    let mut fb = BusFeedback::default();
    for (a, f) in fb.axes.iter_mut().enumerate() {
        f.position_m = home[a];
    }
    let force = [Vec3::zeros(); LEGS];
    // The gait asks for exactly the stroke minimum for a while, then for a
    // point 4 mm out (within the jump bound: shaped, not held).
    let mut prev = home;
    for k in 0..400 {
        let want: [f64; AXES] =
            std::array::from_fn(|a| home[a] + if k < 100 { 0.0 } else { 0.004 });
        let out = sup.check(&SupervisorInput {
            desired_m: &want,
            feedback: &fb,
            foot_force_n: &force,
            ik_failed: [false; LEGS],
        });
        assert!(out.latched.is_none(), "cycle {k}: {:?}", out.latched);
        for a in 0..AXES {
            let p = out.targets_m[a];
            assert!(p >= prev[a], "cycle {k} axis {a}: moved out");
            assert!(p - prev[a] <= cfg.max_speed_m_s * DT * (1.0 + 1e-9));
            if k < 100 {
                assert_eq!(p, home[a], "at the stop and asked to stay: stays");
            }
        }
        prev = out.targets_m;
    }
    for a in 0..AXES {
        assert!(
            (prev[a] - (home[a] + 0.004)).abs() < 1e-9,
            "axis {a} arrived: {}",
            prev[a]
        );
    }
}
