//! Experiment 5.1 against the simulator's ground truth: the robot stands on
//! five legs, a known load hangs from the sixth (lifted) foot in steps of
//! 0–600 N; after a reference at 0 N the estimate along the load is within
//! 5 % of the load + 20 N, for every leg.

#[path = "sim_support.rs"]
mod support;

use octopus_estimation::report::load_tolerance_n;
use octopus_estimation::{CompensationConfig, EstimationConfig, FilterKind};
use support::*;

fn check_leg(leg: usize) {
    check_leg_with(leg, &EstimationConfig::default());
}

fn check_leg_with(leg: usize, config: &EstimationConfig) {
    let steps = experiment_5_1(leg, &LOADS_N, config);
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

/// The low-latency detection config of the touchdown and obstacle tests
/// (Butterworth 30 Hz) keeps the static accuracy: the filter only changes
/// how fast the estimate settles.
#[test]
fn static_load_with_the_butterworth_30_hz_filter() {
    let mut config = EstimationConfig::default();
    config.filter.kind = FilterKind::Butterworth;
    config.filter.butterworth_cutoff_hz = 30.0;
    for leg in [0, 4] {
        check_leg_with(leg, &config);
    }
}

/// At rest the model terms are constant (the thigh's weight) or zero
/// (inertia, friction), so the calibration takes them out with the bias, as
/// the paper did ("the gravity of the leg was considered as system bias"):
/// with every term off the static result stays within the band. The terms
/// matter in motion (`sim_compensation.rs`).
#[test]
fn static_load_after_calibration_needs_no_model_terms() {
    let config = EstimationConfig {
        compensation: CompensationConfig::disabled(),
        ..EstimationConfig::default()
    };
    check_leg_with(4, &config);
}
