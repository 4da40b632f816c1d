//! The paper's experiment (Fig. 13-20): walking forward onto bricks under
//! the right-side legs, one layer (`brick-10cm`) and two layers
//! (`bricks-20cm`). Judged by the simulator's truth: the right feet end on
//! top of the bricks, every leg that hit a brick side backed off and
//! retried, no actuator left its stroke, the body stayed level within a few
//! degrees and never dropped more than a few centimetres.

use octopus_control::ControlCommand;
use octopus_scenarios::Run;
use octopus_sim::Surface;

/// Walks `steps` default strides on `scenario` and checks the outcome;
/// `tops[i]` is the box whose top right leg `i + 4` must end on.
fn onto_bricks(scenario: &str, steps: u32, stride_m: Option<f64>, tops: [usize; 3]) {
    let mut r = Run::builtin(scenario);
    r.enable_and_stand();
    let (a, b) = r.monitored(
        ControlCommand::Walk {
            steps,
            stride_m,
            heading_rad: 0.0,
        },
        1_000_000,
    );
    let ctx = r.summary();
    assert_eq!(r.halt_reason(), None, "{ctx}");
    let t = r.truth();
    for (k, &bx) in tops.iter().enumerate() {
        let leg = k + 3;
        assert_eq!(
            t.feet[leg].surface,
            Some(Surface::BoxTop(bx)),
            "leg {} must end on the top of box {bx}: {ctx}",
            leg + 1
        );
        assert!(
            t.feet[leg].contact_force_world_n.y > octopus_scenarios::SUPPORT_FORCE_N,
            "leg {} carries load: {ctx}",
            leg + 1
        );
    }
    for leg in 0..3 {
        assert!(
            t.feet[leg].on_ground,
            "left leg {} on the ground: {ctx}",
            leg + 1
        );
    }
    // The right legs met brick sides: the back-off path was exercised.
    assert!(r.events_of("blocked_retry").count() >= 2, "{ctx}");
    assert!(r.stats.side_hit_cycles[3..].iter().any(|&c| c > 0), "{ctx}");
    r.assert_statically_stable();
    r.assert_safe(a.position_m.y, 3.0, 0.03);
    // The body rose onto the bricks (the highest stance foot back at the
    // standing height), less where the left feet reach the bottom of their
    // workspace first, never more.
    let top = t.feet[3..]
        .iter()
        .map(|f| f.position_world_m.y)
        .fold(f64::MIN, f64::max)
        - t.feet[0].position_world_m.y;
    let rise = b.position_m.y - a.position_m.y;
    assert!(
        rise > top - 0.03 && rise < top + 0.01,
        "body rose {rise:.3} m, brick {top:.3} m: {ctx}"
    );
    eprintln!(
        "{scenario}: {steps} steps, {:.3} m in {:.1} s, retries {}, body raises {}, rise {rise:.3} m, min margin {:.3} m, roll {:.2}° pitch {:.2}°, lightest stance foot {:.0} N (estimate {:.0} N)",
        -(b.position_m.z - a.position_m.z),
        r.stats.cycles as f64 * 1e-3,
        r.events_of("blocked_retry").count(),
        r.events_of("body_raised").count(),
        r.stats.min_margin_m,
        r.stats.max_roll_rad.to_degrees(),
        r.stats.max_pitch_rad.to_degrees(),
        r.stats.min_stance_truth_n,
        r.stats.min_stance_estimate_n,
    );
}

#[test]
fn right_feet_step_onto_a_10cm_brick() {
    // Brick from z = -0.90 to -2.50: after 17 steps of 0.1 m the rear right
    // foot is 0.15 m past its near edge, the front right foot 0.15 m before
    // its far one.
    onto_bricks("brick-10cm", 17, Some(0.1), [0, 0, 0]);
}

#[test]
fn right_feet_step_onto_the_first_then_the_second_layer() {
    // First layer from z = -0.90, second from -1.60: after 18 steps of
    // 0.1 m (the default stride) the rear right foot stands on the first
    // layer (0.25 m past its edge), the middle and front ones on the second
    // (box 1). This is the walk `octopusd demo` should run.
    onto_bricks("bricks-20cm", 18, None, [1, 1, 0]);
}

#[test]
fn twelve_longer_strides_climb_both_layers_too() {
    // The demo's 12 steps reach the same end with 0.15 m strides
    // (`octopusd demo --stride 0.15`).
    onto_bricks("bricks-20cm", 12, Some(0.15), [1, 1, 0]);
}
