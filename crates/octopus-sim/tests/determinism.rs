//! Same scenario and seed: bit-identical trajectories. The seed drives only
//! the current measurement noise.

mod common;

use common::*;
use octopus_bus::BusFeedback;
use octopus_robot::RobotDescription;
use octopus_sim::{Scenario, SimRobot};

/// Every bit of the ground truth and feedback of `cycles` cycles of a
/// scripted walk, folded into one list.
fn run(scenario: &Scenario, cycles: usize) -> (Vec<u64>, Vec<u64>) {
    let desc = RobotDescription::octopus3();
    let mut sim = SimRobot::new(&desc, scenario).unwrap();
    let gait = ScriptedGait {
        step_m: 0.12,
        lift_m: 0.08,
        half_period_s: 1.0,
    };
    let mut h = Holder::new(standing_targets(&desc));
    let mut physics = Vec::new();
    let mut currents = Vec::new();
    for c in 0..cycles {
        h.targets = gait.targets(&desc, c as f64 * 1e-3);
        h.step(&mut sim);
        let t = sim.ground_truth();
        physics.extend(t.body_pose.position_m.iter().map(|v| v.to_bits()));
        physics.extend(t.body_pose.rotation.matrix().iter().map(|v| v.to_bits()));
        physics.extend(t.body_velocity_world_m_s.iter().map(|v| v.to_bits()));
        for f in &t.feet {
            physics.extend(f.contact_force_world_n.iter().map(|v| v.to_bits()));
        }
        physics.extend(t.actuator_length_m.iter().map(|v| v.to_bits()));
        physics.extend(t.actuator_load_n.iter().map(|v| v.to_bits()));
        let fb: &BusFeedback = &h.feedback;
        for a in &fb.axes {
            physics.push(a.position_m.to_bits());
            physics.push(a.status_word.0 as u64);
            currents.push(a.current_a.to_bits());
        }
    }
    (physics, currents)
}

#[test]
fn same_scenario_and_seed_give_bit_identical_runs() {
    let sc = Scenario::builtin("bricks-20cm").unwrap();
    let a = run(&sc, 1500);
    let b = run(&sc, 1500);
    assert!(a == b, "two runs differ");
    // The run moved: this is not a trivially constant trajectory.
    let first = f64::from_bits(a.0[2]);
    let last = f64::from_bits(a.0[a.0.len() / 1500 * 1499 + 2]);
    assert!((first - last).abs() > 1e-3, "body z {first} -> {last}");
}

#[test]
fn another_seed_changes_only_the_current_noise() {
    let sc = Scenario::builtin("flat").unwrap();
    let mut other = sc.clone();
    other.seed = sc.seed + 1;
    let a = run(&sc, 300);
    let b = run(&other, 300);
    assert_eq!(a.0, b.0, "physics does not depend on the noise seed");
    assert_ne!(a.1, b.1, "the measured currents do");
}

#[test]
fn sim_robot_can_move_to_another_thread() {
    fn send<T: Send + 'static>(_: &T) {}
    let (_, sim) = robot("flat");
    send(&sim);
    let handle = std::thread::spawn(move || sim.time_s());
    assert_eq!(handle.join().unwrap(), 0.0);
}
