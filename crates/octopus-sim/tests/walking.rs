//! A blind scripted tripod gait on the brick scenarios: the plant stays
//! stable, feet land on brick tops (vertical force) and run into brick sides
//! (horizontal force), and the robot carries its weight throughout.

mod common;

use common::*;
use octopus_bus::cia402::Cia402State;
use octopus_robot::AxisId;
use octopus_sim::{InjectedFault, Surface};

fn finite(t: &octopus_sim::GroundTruth) -> bool {
    t.body_pose.position_m.iter().all(|v| v.is_finite())
        && t.actuator_length_m.iter().all(|v| v.is_finite())
        && t.actuator_load_n.iter().all(|v| v.is_finite())
}

#[test]
fn walking_onto_one_brick_layer_lands_feet_on_top() {
    let (desc, mut sim) = robot("brick-10cm");
    let gait = ScriptedGait {
        step_m: 0.14,
        lift_m: 0.115,
        half_period_s: 1.6,
    };
    let mut h = Holder::new(standing_targets(&desc));
    let mut on_top = [false; 6];
    let mut max_top_force: f64 = 0.0;
    let cycles = 16_000;
    for c in 0..cycles {
        h.targets = gait.targets(&desc, c as f64 * 1e-3);
        h.step(&mut sim);
        let t = sim.ground_truth();
        assert!(finite(t), "finite at {} s", t.time_s);
        for (i, f) in t.feet.iter().enumerate() {
            if let Some(Surface::BoxTop(_)) = f.surface {
                on_top[i] = true;
                max_top_force = max_top_force.max(f.contact_force_world_n.y);
                // A foot on a brick top is pushed up, not sideways.
                assert!(f.contact_force_world_n.y > 0.0);
            }
        }
        let y = t.body_pose.position_m.y;
        assert!(
            (0.75..1.1).contains(&y),
            "body height {y} m at {} s",
            t.time_s
        );
    }
    let t = sim.ground_truth();
    println!(
        "walked to z = {:.3} m, on top: {on_top:?}, max top force {max_top_force:.0} N",
        t.body_pose.position_m.z
    );
    assert!(
        t.body_pose.position_m.z < -0.5,
        "walked forward (-z): {}",
        t.body_pose.position_m.z
    );
    // Right feet (legs 4-6) got onto the brick, left ones never.
    assert!(on_top[3] && on_top[4], "{on_top:?}");
    assert!(!on_top[0] && !on_top[1] && !on_top[2]);
    assert!(max_top_force > 300.0);
    assert!(
        h.feedback
            .axes
            .iter()
            .all(|a| a.status_word.state() == Cia402State::OperationEnabled)
    );
}

#[test]
fn a_swing_into_a_brick_side_meets_a_horizontal_force() {
    // A blind swing (lift 0.115 m on a sine arc) does not clear every brick
    // edge: sooner or later the right front foot runs into a brick's side.
    let (desc, mut sim) = robot("bricks-20cm");
    let gait = ScriptedGait {
        step_m: 0.14,
        lift_m: 0.115,
        half_period_s: 1.6,
    };
    let mut h = Holder::new(standing_targets(&desc));
    h.auto_reset = false;
    let mut side_hit = None;
    for c in 0..30_000 {
        h.targets = gait.targets(&desc, c as f64 * 1e-3);
        h.step(&mut sim);
        let t = sim.ground_truth();
        assert!(finite(t), "finite at {} s", t.time_s);
        let f = &t.feet[3];
        if f.on_box_side && f.contact_force_world_n.z > 200.0 {
            side_hit = Some((t.time_s, f.contact_force_world_n, f.position_world_m));
            break;
        }
    }
    let (time, force, pos) = side_hit.expect("RF foot hits the second layer's side");
    println!("side hit at {time:.2} s: force {force:?} N at {pos:?}");
    // The bricks' near faces look forward-backward (normal +z): the force
    // pushes the foot back (+z), friction (mu = 0.8) bounds the vertical
    // part, and the foot centre is below the brick's top edge.
    assert!(
        force.z > 200.0 && force.y.abs() <= 0.8 * force.z + 1.0,
        "{force:?}"
    );
    let top = sim.terrain().height_below(pos.x, pos.z - 0.05);
    assert!(pos.y < top, "foot centre {} below the top {top}", pos.y);
}

#[test]
fn runaway_actuator_with_stuck_encoder_stays_finite() {
    let (desc, mut sim) = robot("flat");
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 100);
    let ax = AxisId {
        leg: 5,
        actuator: 1,
    };
    sim.inject_fault(
        ax,
        InjectedFault::StuckEncoder {
            duration_s: f64::INFINITY,
        },
    );
    let i = ax.index();
    let start = h.targets[i];
    let mut max_speed: f64 = 0.0;
    for c in 0..3000 {
        h.targets[i] = start + 0.005 * (c as f64 / 100.0).min(1.0);
        h.step(&mut sim);
        let t = sim.ground_truth();
        assert!(finite(t), "finite at {} s", t.time_s);
        max_speed = max_speed.max(t.actuator_velocity_m_s[i].abs());
    }
    let t = sim.ground_truth();
    // The drive never sees the motion, so it runs away, but the motor's
    // voltage limit caps the speed near 0.2362 m/s and the joint stops hold.
    assert!(max_speed < 0.27, "max speed {max_speed}");
    assert!(t.actuator_length_m[i] > start + 0.05, "ran away");
}

#[test]
fn physics_step_is_converged_at_the_default_two_substeps() {
    // The same 4 s walk onto a brick at 2 (default) and 8 sub-steps per
    // cycle: body pose and foot forces agree closely, so the step size is not
    // what the results depend on.
    let desc = octopus_robot::RobotDescription::octopus3();
    let gait = ScriptedGait {
        step_m: 0.14,
        lift_m: 0.115,
        half_period_s: 1.6,
    };
    let run = |substeps: u32| {
        let mut sc = octopus_sim::Scenario::builtin("brick-10cm").unwrap();
        assert_eq!(sc.substeps, 2);
        sc.substeps = substeps;
        let mut sim = octopus_sim::SimRobot::new(&desc, &sc).unwrap();
        let mut h = Holder::new(standing_targets(&desc));
        for c in 0..4000 {
            h.targets = gait.targets(&desc, c as f64 * 1e-3);
            h.step(&mut sim);
        }
        sim.ground_truth().clone()
    };
    let (a, b) = (run(2), run(8));
    let dp = (a.body_pose.position_m - b.body_pose.position_m).norm();
    assert!(dp < 1e-3, "body position differs by {dp} m");
    assert!(a.body_pose.rotation.angle_to(&b.body_pose.rotation) < 1e-3);
    // Vertical foot forces agree to a newton or so. The tangential ones are
    // statically indeterminate (stance feet stuck to the ground pull against
    // each other) and depend on the history of slip events, which the step
    // size shifts: they agree to tens of newtons.
    for (fa, fb) in a.feet.iter().zip(&b.feet) {
        let (fa, fb) = (fa.contact_force_world_n, fb.contact_force_world_n);
        assert!(
            (fa.y - fb.y).abs() < 2.0 + 0.01 * fb.y.abs(),
            "{fa:?} vs {fb:?}"
        );
        assert!((fa.xz() - fb.xz()).norm() < 50.0, "{fa:?} vs {fb:?}");
    }
}
