//! Flat ground, 10 steps of 0.1 m, judged by the simulator's truth: every
//! foot lands, the body advances by the commanded distance within 5 %, at
//! least three feet on both sides support it and the centre of mass stays
//! inside their polygon at every cycle.

use octopus_control::ControlCommand;
use octopus_scenarios::Run;

#[test]
fn ten_steps_on_flat_ground() {
    let mut r = Run::builtin("flat");
    r.enable_and_stand();
    let steps = 10;
    let stride = 0.1;
    let (a, b) = r.monitored(
        ControlCommand::Walk {
            steps,
            stride_m: Some(stride),
            heading_rad: 0.0,
        },
        400_000,
    );
    let ctx = r.summary();
    assert_eq!(r.halt_reason(), None, "{ctx}");
    assert!(r.events_of("command_done").count() >= 1, "{ctx}");
    // Forward is -z in the world (the body starts level, heading -z).
    let advance = -(b.position_m.z - a.position_m.z);
    let want = f64::from(steps) * stride;
    assert!(
        (advance - want).abs() < 0.05 * want,
        "advanced {advance:.4} m for {want} m: {ctx}"
    );
    let lateral = (b.position_m.x - a.position_m.x).abs();
    assert!(lateral < 0.02, "drifted {lateral:.4} m sideways: {ctx}");
    // Every foot landed after every swing: tripod 1-3-5 swings steps/2 + 1
    // times (the last one closes), 2-4-6 steps/2 times; a true touchdown is
    // air -> a supporting force.
    for leg in 0..6 {
        let swings = if leg % 2 == 0 {
            steps / 2 + 1
        } else {
            steps / 2
        };
        assert_eq!(
            r.stats.touchdowns[leg],
            swings,
            "leg {}: true touchdowns: {ctx}",
            leg + 1
        );
        assert!(
            r.truth().feet[leg].on_ground,
            "leg {} ends on the ground: {ctx}",
            leg + 1
        );
    }
    assert_eq!(
        r.events_of("gait_touchdown").count() as u32,
        3 * (steps + 1),
        "{ctx}"
    );
    assert_eq!(
        r.events_of("blocked_retry").count(),
        0,
        "no false obstacles: {ctx}"
    );
    r.assert_statically_stable();
    r.assert_safe(a.position_m.y, 2.0, 0.01);
    eprintln!(
        "flat: {advance:.4} m in {:.1} s ({:.4} m/s), min margin {:.3} m",
        r.stats.cycles as f64 * 1e-3,
        advance / (r.stats.cycles as f64 * 1e-3),
        r.stats.min_margin_m
    );
}
