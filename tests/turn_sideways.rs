//! Turning 90° in place and walking sideways on flat ground, judged by the
//! simulator's truth.

use octopus_control::ControlCommand;
use octopus_scenarios::Run;

#[test]
fn turns_ninety_degrees_in_place() {
    let mut r = Run::builtin("flat");
    r.enable_and_stand();
    let angle = std::f64::consts::FRAC_PI_2;
    let (a, b) = r.monitored(ControlCommand::Turn { angle_rad: angle }, 1_000_000);
    let ctx = r.summary();
    assert_eq!(r.halt_reason(), None, "{ctx}");
    // Yaw about world +y (counter-clockwise seen from above = left).
    let rel = a.rotation.inverse() * b.rotation;
    let fwd = rel * nalgebra::Vector3::new(0.0, 0.0, -1.0);
    let yaw = (-fwd.x).atan2(-fwd.z);
    assert!(
        (yaw - angle).abs() < 0.05 * angle,
        "turned {:.2}° for 90°: {ctx}",
        yaw.to_degrees()
    );
    let moved = (b.position_m - a.position_m).xz().norm();
    assert!(
        moved < 0.03,
        "the body moved {moved:.3} m while turning in place: {ctx}"
    );
    r.assert_statically_stable();
    r.assert_safe(a.position_m.y, 2.0, 0.01);
    eprintln!(
        "turn: {:.2}° in {:.1} s, drift {moved:.4} m, min margin {:.3} m",
        yaw.to_degrees(),
        r.stats.cycles as f64 * 1e-3,
        r.stats.min_margin_m
    );
}

#[test]
fn walks_sideways_left_and_right() {
    let mut r = Run::builtin("flat");
    r.enable_and_stand();
    for (heading, sign) in [
        (std::f64::consts::FRAC_PI_2, -1.0),
        (-std::f64::consts::FRAC_PI_2, 1.0),
    ] {
        let steps = 4;
        let stride = 0.08;
        r.stats = Default::default();
        let (a, b) = r.monitored(
            ControlCommand::Walk {
                steps,
                stride_m: Some(stride),
                heading_rad: heading,
            },
            1_000_000,
        );
        let ctx = r.summary();
        assert_eq!(r.halt_reason(), None, "{ctx}");
        // Left is world -x (the body starts facing -z, right is +x).
        let dx = b.position_m.x - a.position_m.x;
        let want = sign * f64::from(steps) * stride;
        assert!(
            (dx - want).abs() < 0.05 * want.abs(),
            "moved {dx:.4} m for {want} m: {ctx}"
        );
        assert!((b.position_m.z - a.position_m.z).abs() < 0.02, "{ctx}");
        r.assert_statically_stable();
        r.assert_safe(a.position_m.y, 2.0, 0.01);
        eprintln!(
            "sideways {heading:+.2}: {dx:.4} m, min margin {:.3} m",
            r.stats.min_margin_m
        );
    }
}
