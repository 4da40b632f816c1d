//! Experiment 5.1 against the simulator's ground truth: the robot stands on
//! five legs, a known load hangs from the sixth (lifted) foot in steps of
//! 0–600 N; after a reference at 0 N the estimate along the load is within
//! 5 % of the load + 20 N, for every leg.

#[path = "sim_support.rs"]
mod support;

use octopus_estimation::EstimationConfig;
use octopus_estimation::report::load_tolerance_n;
use support::*;

fn check_leg(leg: usize) {
    let steps = experiment_5_1(leg, &LOADS_N, &EstimationConfig::default());
    for s in &steps {
        println!(
            "leg {} ({}): applied {:5.0} N, truth {:7.1} N, estimated {:7.1} N, error {:+6.1} N",
            leg + 1,
            LEG_NAMES[leg],
            s.applied_n,
            s.truth_n,
            s.estimated_n,
            s.estimated_n - s.applied_n
        );
    }
    for s in &steps {
        // The plant really carries the load on that foot (sanity of the setup).
        assert!(
            (s.truth_n - s.applied_n).abs() < 1.0,
            "leg {}: truth {} N for {} N applied",
            leg + 1,
            s.truth_n,
            s.applied_n
        );
        let err = s.estimated_n - s.applied_n;
        assert!(
            err.abs() <= load_tolerance_n(s.applied_n),
            "leg {} ({}): {} N applied, {:.1} N estimated, error {:.1} N beyond {:.1} N",
            leg + 1,
            LEG_NAMES[leg],
            s.applied_n,
            s.estimated_n,
            err,
            load_tolerance_n(s.applied_n)
        );
    }
}

#[test]
fn static_load_leg_1_lf() {
    check_leg(0);
}
#[test]
fn static_load_leg_2_lm() {
    check_leg(1);
}
#[test]
fn static_load_leg_3_lr() {
    check_leg(2);
}
#[test]
fn static_load_leg_4_rf() {
    check_leg(3);
}
#[test]
fn static_load_leg_5_rm() {
    check_leg(4);
}
#[test]
fn static_load_leg_6_rr() {
    check_leg(5);
}
