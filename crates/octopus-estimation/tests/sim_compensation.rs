//! The model terms matter, measured against the simulator's ground truth:
//! one leg swings freely (lift 0.08 m, 0.10 m forward and back, down to
//! 0.02 m above the ground, at the paper's 0.05 m/s with 0.5 m/s² ramps)
//! while the other five stand. The truth is zero force on that foot; the
//! estimation error is the estimate itself. The default estimator runs next
//! to copies with compensation terms switched off (`CompensationConfig`
//! flags), all fed the same feedback, uncalibrated (the terms, not a bias,
//! must explain a free leg).

#[path = "sim_support.rs"]
mod support;

use octopus_estimation::{CompensationConfig, EstimationConfig};
use octopus_kinematics::Vec3;
use octopus_sim::Scenario;
use support::*;

/// The variants compared, the full model first.
fn variants() -> Vec<(&'static str, EstimationConfig)> {
    let with = |f: fn(&mut CompensationConfig)| {
        let mut c = EstimationConfig::default();
        f(&mut c.compensation);
        c
    };
    vec![
        ("full model", EstimationConfig::default()),
        ("all off", with(|c| *c = CompensationConfig::disabled())),
        ("no actuator inertia", with(|c| c.actuator_inertia = false)),
        ("no Coulomb friction", with(|c| c.coulomb_friction = false)),
        ("no viscous friction", with(|c| c.viscous_friction = false)),
        ("no thigh gravity", with(|c| c.leg_gravity = false)),
        ("no thigh inertia", with(|c| c.leg_inertia = false)),
        (
            "no inertia, no friction",
            with(|c| {
                c.actuator_inertia = false;
                c.coulomb_friction = false;
                c.viscous_friction = false;
                c.leg_inertia = false;
            }),
        ),
    ]
}

/// Error statistics of one variant over the free swing of one leg.
#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    sum_sq: f64,
    peak_n: f64,
    n: usize,
}

impl Stats {
    fn add(&mut self, err: &Vec3) {
        let e = err.norm();
        self.sum_sq += e * e;
        self.peak_n = self.peak_n.max(e);
        self.n += 1;
    }
    fn rms_n(&self) -> f64 {
        (self.sum_sq / self.n as f64).sqrt()
    }
}

/// Per variant, the error over the free swing of `leg`.
fn free_swing_errors(leg: usize) -> Vec<Stats> {
    free_swing_errors_with(leg, Scenario::builtin("flat").unwrap())
}

fn free_swing_errors_with(leg: usize, scenario: Scenario) -> Vec<Stats> {
    let vs = variants();
    let extra: Vec<EstimationConfig> = vs[1..].iter().map(|(_, c)| c.clone()).collect();
    let mut rig = Rig::new(&scenario, &vs[0].1, &extra);
    let mut stats = vec![Stats::default(); vs.len()];
    let mut air_since = None;
    let mut observe = |s: &Sample| {
        let foot = &s.truth.feet[leg];
        if foot.in_contact {
            air_since = None;
            return;
        }
        let since = *air_since.get_or_insert(s.cycle);
        // Free swing: 50 ms after lift-off the filters have forgotten the support.
        if s.cycle < since + 50 {
            return;
        }
        let truth = foot.total_force_body_n;
        stats[0].add(&(s.estimate.legs[leg].force_body_n - truth));
        for (st, est) in stats[1..].iter_mut().zip(&s.extra) {
            st.add(&(est.legs[leg].force_body_n - truth));
        }
    };
    let none = &mut |_: &Sample, _: usize| false;
    for delta in [
        Vec3::new(0.0, 0.08, 0.0),
        Vec3::new(0.0, 0.0, -0.10),
        Vec3::new(0.0, 0.0, 0.10),
        Vec3::new(0.0, -0.06, 0.0),
    ] {
        rig.move_feet(&[leg], delta, SWING_SPEED_M_S, none, &mut observe);
    }
    rig.hold(200, &mut observe);
    assert!(
        stats[0].n > 4000,
        "leg {}: {} free-swing cycles",
        leg + 1,
        stats[0].n
    );
    stats
}

#[test]
fn switching_compensation_off_makes_the_free_swing_error_grow() {
    let names: Vec<_> = variants().iter().map(|(n, _)| *n).collect();
    let all: Vec<Vec<Stats>> = (0..6).map(free_swing_errors).collect();
    for (leg, st) in all.iter().enumerate() {
        for (name, s) in names.iter().zip(st) {
            println!(
                "leg {} ({}): {name:24} rms {:7.1} N, peak {:7.1} N",
                leg + 1,
                LEG_NAMES[leg],
                s.rms_n(),
                s.peak_n
            );
        }
    }
    for (leg, st) in all.iter().enumerate() {
        let rms = |i: usize| st[i].rms_n();
        let full = rms(0);
        let leg = leg + 1;
        // Everything off: the raw Jacobian image of the screw forces.
        assert!(
            rms(1) > 5.0 * full,
            "leg {leg}: all off {:.1} vs {full:.1} N",
            rms(1)
        );
        assert!(
            st[1].peak_n > 500.0,
            "leg {leg}: all off peak {:.1} N",
            st[1].peak_n
        );
        // The motion terms (inertia and friction) off, thigh gravity kept.
        assert!(
            rms(7) > 4.0 * full,
            "leg {leg}: motion terms off {:.1} vs {full:.1} N",
            rms(7)
        );
        // One at a time: the big terms each matter on their own.
        assert!(
            rms(2) > 4.0 * full,
            "leg {leg}: actuator inertia off {:.1} vs {full:.1} N",
            rms(2)
        );
        assert!(
            rms(3) > 2.0 * full,
            "leg {leg}: Coulomb off {:.1} vs {full:.1} N",
            rms(3)
        );
        assert!(
            rms(5) > 2.0 * full,
            "leg {leg}: thigh gravity off {:.1} vs {full:.1} N",
            rms(5)
        );
    }
}

/// Where the full model's remaining free-swing error comes from: the plant
/// integrates each cycle in `simulation.substeps` sub-steps and reports the
/// current of the last one. Under a constant acceleration the velocity loop's
/// force falls through the cycle (the CSP feed-forward is constant per
/// cycle), so the end-of-cycle sample is below the cycle's mean force: 28 N
/// per actuator at 0.45 m/s² with 2 sub-steps (the default), 42 N with 8,
/// none with 1 (then motor force = 560·l̈ + friction + load holds to 0.1 N).
/// The estimator assumes the reported current is the cycle's force.
fn with_substeps(n: u32) -> Scenario {
    let mut s = Scenario::builtin("flat").unwrap();
    s.substeps = n;
    s
}

#[test]
fn free_swing_error_is_a_few_newtons_when_the_plant_reports_its_cycle_force() {
    for leg in [0, 4] {
        let full = free_swing_errors_with(leg, with_substeps(1))[0];
        println!(
            "leg {}, 1 sub-step: full model rms {:.1} N, peak {:.1} N",
            leg + 1,
            full.rms_n(),
            full.peak_n
        );
        // Measured 5 N rms, 37 N peak; the peak comes where an actuator
        // reverses (the plant smooths the Coulomb sign over 1 mm/s, the
        // estimator over 0.2 mm/s).
        assert!(
            full.peak_n < 50.0,
            "leg {}: peak {:.1} N",
            leg + 1,
            full.peak_n
        );
        assert!(
            full.rms_n() < 8.0,
            "leg {}: rms {:.1} N",
            leg + 1,
            full.rms_n()
        );
    }
}

/// With the simulator's default 2 sub-steps the free-swing peak was 92–97 N
/// at the foot (body y) during every 0.5 m/s² ramp, from an end-of-cycle
/// current sample. The simulator now reports the cycle-mean current (as a
/// drive reports its filtered current); the peak fell to at most 54.8 N
/// (leg 3), the rest within 50 N. Still ignored: the remaining gap to the
/// 1-sub-step value (37–42 N) is the mean of two sub-step currents against
/// the sub-stepped motion, not yet modelled by the estimator.
#[test]
#[ignore]
fn bug_free_swing_peak_from_end_of_cycle_current_sample() {
    for leg in 0..6 {
        let full = free_swing_errors(leg)[0];
        assert!(
            full.peak_n < 50.0,
            "leg {}: peak {:.1} N",
            leg + 1,
            full.peak_n
        );
    }
}
