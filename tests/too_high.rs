//! An obstacle taller than the workspace allows: the gait stops that leg
//! safely (it lands behind the obstacle), reports why, and the robot stays
//! standing on six feet.

use octopus_control::ControlCommand;
use octopus_gait::{GaitState, HaltReason};
use octopus_kinematics::Vec3;
use octopus_scenarios::{Run, default_estimation, default_gait};
use octopus_sim::{Scenario, TerrainBox};

#[test]
fn a_wall_under_the_right_legs_stops_the_walk_safely() {
    let mut sc = Scenario::builtin("flat").unwrap();
    // 0.5 m high: far above the swing height plus every body raise.
    sc.terrain.boxes.push(TerrainBox {
        min_m: Vec3::new(0.15, 0.0, -2.0),
        max_m: Vec3::new(0.75, 0.5, -0.9),
    });
    let mut r = Run::new(&sc, &default_estimation(), default_gait());
    r.enable_and_stand();
    let (a, _) = r.monitored(
        ControlCommand::Walk {
            steps: 10,
            stride_m: None,
            heading_rad: 0.0,
        },
        1_000_000,
    );
    let ctx = r.summary();
    assert!(r.ctl.fault().is_none(), "{ctx}");
    assert_eq!(r.ctl.gait_state(), GaitState::Standing, "{ctx}");
    match r.halt_reason() {
        Some(HaltReason::ObstacleTooHigh { leg, .. }) => assert_eq!(leg, 4, "{ctx}"),
        other => panic!("expected obstacle too high, got {other:?}: {ctx}"),
    }
    assert!(
        r.events_of("obstacle_too_high").any(|e| e.leg == 4),
        "{ctx}"
    );
    assert!(r.events_of("motion_aborted").count() == 1, "{ctx}");
    // The leg tried: back-offs (and body raises) before giving up.
    assert!(
        r.events_of("blocked_retry").filter(|e| e.leg == 4).count() >= 2,
        "{ctx}"
    );
    // Standing on all six feet, on the ground, the body where it started
    // height-wise, nothing pushed into the wall.
    let t = r.truth();
    for (i, f) in t.feet.iter().enumerate() {
        assert!(
            f.on_ground && f.contact_force_world_n.y > 150.0,
            "leg {} supports: {ctx}",
            i + 1
        );
    }
    assert!(
        t.feet[3].contact_force_world_n.z.abs() < 100.0,
        "leg 4 not pressing the wall: {ctx}"
    );
    r.assert_statically_stable();
    r.assert_safe(a.position_m.y, 3.0, 0.03);
    assert!(
        (t.body_pose.position_m.y - a.position_m.y).abs() < 0.01,
        "{ctx}"
    );
    // It stays standing: a few more seconds change nothing.
    let still = t.body_pose.position_m;
    for _ in 0..3000 {
        r.step();
    }
    assert!((r.body_m() - still).norm() < 0.002, "{}", r.summary());
    assert_eq!(r.ctl.gait_state(), GaitState::Standing);
}
