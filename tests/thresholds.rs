//! Why the daemon's touchdown threshold is not the paper's 1000 N, measured
//! on the simulated 270 kg robot: three landing feet pushing to 1000 N each
//! (3000 N) outweigh the robot (2650 N), so before the swing tripod can
//! register touchdown it has lifted the body off the other tripod.

use octopus_control::ControlCommand;
use octopus_estimation::EstimationConfig;
use octopus_gait::HaltReason;
use octopus_scenarios::{Run, default_estimation, default_gait};
use octopus_sim::Scenario;

fn two_steps(est: &EstimationConfig) -> Run {
    let mut r = Run::new(&Scenario::builtin("flat").unwrap(), est, default_gait());
    r.enable_and_stand();
    r.monitor = true;
    r.command(ControlCommand::Walk {
        steps: 2,
        stride_m: Some(0.1),
        heading_rad: 0.0,
    });
    r.run_until_rest(200_000, "walk");
    r
}

#[test]
fn the_papers_1000_n_unloads_the_supporting_tripod() {
    let r = two_steps(&EstimationConfig::default());
    assert_eq!(EstimationConfig::default().contact.touchdown_on_n, 1000.0);
    let ctx = r.summary();
    // The stance tripod really lost its load (truth), and the gait noticed.
    assert!(r.stats.min_stance_truth_n < 100.0, "{ctx}");
    assert!(
        matches!(r.halt_reason(), Some(HaltReason::SupportLost { .. })),
        "{ctx}"
    );
    eprintln!("1000 N: {ctx}");
}

#[test]
fn the_daemons_threshold_keeps_both_tripods_loaded() {
    let est = default_estimation();
    let r = two_steps(&est);
    let ctx = r.summary();
    assert_eq!(r.halt_reason(), None, "{ctx}");
    // Margin of the lift-off threshold on the lightest-loaded stance foot.
    assert!(
        r.stats.min_stance_estimate_n > 2.0 * est.contact.touchdown_off_n,
        "{ctx}"
    );
    r.assert_statically_stable();
    eprintln!("{} N: {ctx}", est.contact.touchdown_on_n);
}
