//! Injected and detected drive faults: the status word, the error code and
//! what the actuator does afterwards (brake or free-wheel).

mod common;

use common::*;
use nalgebra::Vector3;
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_robot::{AxisId, RobotDescription};
use octopus_sim::{InjectedFault, Scenario, SimRobot};

const AXIS: AxisId = AxisId {
    leg: 5,
    actuator: 1,
};

fn with(extra: &str) -> (RobotDescription, SimRobot) {
    let desc = RobotDescription::octopus3();
    let text = format!("{}\n{extra}", octopus_sim::BUILTIN_SCENARIOS[0].1);
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("fault-test")).unwrap();
    let sim = SimRobot::new(&desc, &sc).unwrap();
    (desc, sim)
}

const FAULT_AT_0_3: &str = "[[faults]]
kind = \"drive-fault\"
at_s = 0.3
leg = 5
actuator = 1
error_code = 0x7500
";

#[test]
fn injected_fault_with_brake_stops_the_force_and_holds_the_actuator() {
    let (desc, mut sim) = with(FAULT_AT_0_3);
    let mut h = Holder::new(standing_targets(&desc));
    h.auto_reset = false;
    let i = AXIS.index();
    h.run(&mut sim, 299);
    let fb = h.feedback.axes[i];
    assert_eq!(fb.status_word.state(), Cia402State::OperationEnabled);
    let load_before = sim.ground_truth().motor_force_n[i];
    assert!(
        load_before.abs() > 50.0,
        "the axis carried load: {load_before} N"
    );
    h.run(&mut sim, 3);
    let fb = h.feedback.axes[i];
    assert_eq!(
        fb.status_word.state(),
        Cia402State::Fault,
        "{:#06x}",
        fb.status_word.0
    );
    assert_eq!(fb.error_code, 0x7500);
    let l0 = sim.ground_truth().actuator_length_m[i];
    h.run(&mut sim, 500);
    let t = sim.ground_truth();
    let fb = h.feedback.axes[i];
    assert_eq!(fb.status_word.state(), Cia402State::Fault);
    assert_eq!(t.motor_force_n[i], 0.0);
    assert_eq!(t.motor_current_a[i], 0.0);
    assert!(fb.current_a.abs() < 0.06, "reported current is noise only");
    assert!(t.braked[i]);
    assert_eq!(t.actuator_length_m[i], l0, "the brake holds");
    // The others keep working.
    for (k, a) in h.feedback.axes.iter().enumerate() {
        if k != i {
            assert_eq!(a.status_word.state(), Cia402State::OperationEnabled);
        }
    }
}

/// Faults all three drives of leg 5 (RM) at 0.3 s with the given power-off
/// behaviour; returns (foot force before, foot force 0.5 s after, largest
/// actuator travel, the truth at the end).
fn fault_whole_leg(power_off: &str) -> (f64, f64, f64, octopus_sim::GroundTruth) {
    let desc = RobotDescription::octopus3();
    let text = octopus_sim::BUILTIN_SCENARIOS[0].1.replace(
        "power_off = \"brake\"",
        &format!("power_off = \"{power_off}\""),
    );
    let mut faults = String::new();
    for a in 1..=3 {
        faults += &FAULT_AT_0_3.replace("actuator = 1", &format!("actuator = {a}"));
    }
    let sc =
        Scenario::from_toml_str(&format!("{text}\n{faults}"), std::path::Path::new("leg")).unwrap();
    assert_eq!(sc.faults.len(), 3);
    let mut sim = SimRobot::new(&desc, &sc).unwrap();
    let mut h = Holder::new(standing_targets(&desc));
    h.auto_reset = false;
    h.run(&mut sim, 299);
    let before = sim.ground_truth().feet[4].contact_force_world_n.y;
    let l0 = sim.ground_truth().actuator_length_m;
    h.run(&mut sim, 500);
    for a in 12..15 {
        assert_eq!(h.feedback.axes[a].status_word.state(), Cia402State::Fault);
    }
    let t = sim.ground_truth().clone();
    let travel = (12..15)
        .map(|a| (t.actuator_length_m[a] - l0[a]).abs())
        .fold(0.0, f64::max);
    (before, t.feet[4].contact_force_world_n.y, travel, t)
}

#[test]
fn faulted_leg_with_brakes_keeps_carrying_its_load() {
    let (before, after, travel, t) = fault_whole_leg("brake");
    assert!((12..15).all(|a| t.braked[a] && t.motor_force_n[a] == 0.0));
    assert!(travel < 1e-9, "brakes hold the lengths: moved {travel} m");
    assert!(
        (after - before).abs() < 0.1 * before,
        "{before} N -> {after} N"
    );
}

#[test]
fn faulted_leg_free_wheeling_gives_way_under_the_body() {
    let (before, after, travel, t) = fault_whole_leg("free-wheel");
    assert!((12..15).all(|a| !t.braked[a] && t.motor_force_n[a] == 0.0));
    // Unpowered and unbraked, the leg is back-driven until it carries only
    // what friction and its actuators' inertia can hold.
    assert!(travel > 2e-3, "actuators moved {travel} m");
    assert!(after < 0.3 * before, "{before} N -> {after} N");
}

#[test]
fn fault_reset_brings_the_drive_back() {
    let (desc, mut sim) = with(FAULT_AT_0_3);
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 295);
    // The enabler resets the fault (rising edge of bit 7) and re-enables.
    let mut saw_fault = false;
    for _ in 0..20 {
        h.step(&mut sim);
        saw_fault |= h.feedback.axes[AXIS.index()].status_word.state() == Cia402State::Fault;
    }
    assert!(saw_fault);
    let fb = h.feedback.axes[AXIS.index()];
    assert_eq!(fb.status_word.state(), Cia402State::OperationEnabled);
    assert_eq!(fb.error_code, 0);
}

#[test]
fn following_error_faults_the_drive() {
    let (desc, mut sim) = robot("flat");
    let mut h = Holder::new(standing_targets(&desc));
    h.auto_reset = false;
    h.run(&mut sim, 100);
    let i = AXIS.index();
    // A 5 cm jump: at most 0.236 m/s the drive needs > 0.2 s; the error stays
    // above the 0.02 m window longer than 0.02 s.
    h.targets[i] -= 0.05;
    let mut faulted_after = None;
    let mut warned = false;
    for c in 0..200 {
        h.step(&mut sim);
        let fb = h.feedback.axes[i];
        if fb.status_word.has(StatusWord::FOLLOWING_ERROR) && !warned {
            // The status bit warns while the timeout runs.
            assert_eq!(fb.status_word.state(), Cia402State::OperationEnabled);
            warned = true;
        }
        if fb.status_word.state() == Cia402State::Fault {
            faulted_after = Some(c);
            assert_eq!(fb.error_code, 0x8611);
            break;
        }
    }
    let c = faulted_after.expect("following error fault");
    assert!((20..=40).contains(&c), "faulted after {c} cycles");
}

#[test]
fn stuck_encoder_freezes_the_feedback_then_recovers() {
    let (desc, mut sim) = robot("flat");
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 100);
    let i = AXIS.index();
    sim.inject_fault(AXIS, InjectedFault::StuckEncoder { duration_s: 0.2 });
    // Move the target slowly by 5 mm: the true actuator follows only if the
    // drive sees it move; with the encoder frozen it does not know.
    let start = h.targets[i];
    let mut frozen = None;
    for c in 0..150 {
        h.targets[i] = start + 0.005 * (c as f64 / 100.0).min(1.0);
        h.step(&mut sim);
        let fb = h.feedback.axes[i];
        let f = *frozen.get_or_insert(fb.position_m);
        assert_eq!(fb.position_m, f);
        assert_eq!(fb.velocity_m_s, 0.0);
    }
    h.run(&mut sim, 400);
    let fb = h.feedback.axes[i];
    let truth = sim.ground_truth().actuator_length_m[i];
    println!(
        "fb {} truth {} state {} err {:#x}",
        fb.position_m,
        truth,
        fb.status_word.state(),
        fb.error_code
    );
    assert!(
        (fb.position_m - truth).abs() < 1e-6,
        "feedback tracks the truth again"
    );
    assert!(
        (truth - (start + 0.005)).abs() < 1e-3,
        "and reaches the target"
    );
}

#[test]
fn current_spike_shows_in_the_feedback_only() {
    let (desc, mut sim) = with(
        "[[faults]]
kind = \"current-spike\"
at_s = 0.2
leg = 5
actuator = 1
amplitude_a = 4.0
duration_s = 0.005
",
    );
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 200);
    let i = AXIS.index();
    let before = h.feedback.axes[i].current_a;
    h.step(&mut sim);
    let t = sim.ground_truth();
    let during = h.feedback.axes[i].current_a;
    assert!((during - before - 4.0).abs() < 0.1, "{before} -> {during}");
    assert!(
        (t.motor_current_a[i] - before).abs() < 0.1,
        "the motor current itself is unchanged"
    );
    h.run(&mut sim, 10);
    assert!((h.feedback.axes[i].current_a - before).abs() < 0.1);
}

#[test]
fn invalid_targets_are_rejected_without_moving_anything() {
    use octopus_bus::{BusFeedback, DriveBus, DriveCommand};
    let (_, mut sim) = robot("flat");
    let before = sim.ground_truth().clone();
    let mut cmds = [DriveCommand::default(); 18];
    cmds[7].target_position_m = f64::NAN;
    let mut fb = BusFeedback::default();
    let err = sim.exchange(&cmds, &mut fb).unwrap_err();
    assert!(err.to_string().contains("leg 3 actuator 2"), "{err}");
    assert_eq!(sim.cycle(), 0);
    assert_eq!(sim.ground_truth(), &before);
    assert!(sim.set_foot_external_force(6, Vector3::zeros()).is_err());
}
