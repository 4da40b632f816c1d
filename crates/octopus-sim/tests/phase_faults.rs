//! Phase-conditioned scenario faults (`when = "swing"` / `"stance"`) and
//! frame-loss bursts, on a robot walking the blind scripted tripod gait.
//!
//! Every check of the firing condition is made here from the raw ground
//! truth (foot position, contact force, terrain height), not through the
//! simulator's own `is_airborne` / `leg_in_stance`, so a wrong rule in the
//! simulator shows up as a failure.

mod common;

use common::*;
use octopus_bus::cia402::Cia402State;
use octopus_bus::{BusError, DriveFeedback};
use octopus_robot::{AxisId, RobotDescription};
use octopus_sim::{FaultFiring, GroundTruth, Scenario, SimRobot};

/// The faulted drive: leg 5 (right middle, tripod 1-3-5), actuator 1.
const AXIS: AxisId = AxisId {
    leg: 5,
    actuator: 1,
};
const LEG: usize = 4;

const GAIT: ScriptedGait = ScriptedGait {
    step_m: 0.14,
    lift_m: 0.115,
    half_period_s: 1.6,
};

/// The fault entries of one kind, with `at_s` and `when` still to fill.
const KINDS: [(&str, &str); 4] = [
    (
        "drive-fault",
        "kind = \"drive-fault\"\nleg = 5\nactuator = 1\nerror_code = 0x7500\n",
    ),
    (
        "current-spike",
        "kind = \"current-spike\"\nleg = 5\nactuator = 1\namplitude_a = 4.0\nduration_s = 0.005\n",
    ),
    (
        "stuck-encoder",
        "kind = \"stuck-encoder\"\nleg = 5\nactuator = 1\nduration_s = 0.05\n",
    ),
    (
        "frame-loss",
        "kind = \"frame-loss\"\nleg = 5\ncycles = 10\n",
    ),
];

fn sim_with(extra: &str) -> (RobotDescription, SimRobot) {
    let desc = RobotDescription::octopus3();
    let text = format!("{}\n{extra}", octopus_sim::BUILTIN_SCENARIOS[0].1);
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("phase-test")).unwrap();
    let sim = SimRobot::new(&desc, &sc).unwrap();
    (desc, sim)
}

/// What one cycle left behind: the truth, the bus result, the faulted
/// axis's feedback as the controller saw it.
struct Cycle {
    truth: GroundTruth,
    result: Result<(), BusError>,
    feedback: DriveFeedback,
}

/// Walks the scripted gait with one fault entry until it has fired and
/// `after` more cycles ran (at most `max_cycles`). `cycles[k]` is cycle k+1.
fn walk(
    fault: &str,
    after: usize,
    max_cycles: usize,
) -> (RobotDescription, Vec<Cycle>, FaultFiring) {
    let (desc, mut sim) = sim_with(&format!("[[faults]]\n{fault}"));
    let mut h = Holder::new(standing_targets(&desc));
    h.auto_reset = false;
    let mut cycles = Vec::new();
    let mut fired_at = None;
    for c in 0..max_cycles {
        h.targets = GAIT.targets(&desc, c as f64 * 1e-3);
        let result = h.try_step(&mut sim);
        let truth = sim.ground_truth().clone();
        fired_at = fired_at.or(truth.fault_firings[0].map(|_| c));
        cycles.push(Cycle {
            truth,
            result,
            feedback: h.feedback.axes[AXIS.index()],
        });
        if fired_at.is_some_and(|f| c >= f + after) {
            break;
        }
    }
    let firing = sim.ground_truth().fault_firings[0].expect("the fault fired");
    (desc, cycles, firing)
}

/// Gap between a foot sphere and the flat ground at y = 0 (m), from the raw
/// foot position.
fn height_above_flat_ground_m(desc: &RobotDescription, t: &GroundTruth, leg: usize) -> f64 {
    t.feet[leg].position_world_m.y - desc.legs[leg].foot_radius_m
}

/// The swing condition, judged here from the raw truth.
fn in_air(desc: &RobotDescription, t: &GroundTruth, leg: usize) -> bool {
    t.feet[leg].contact_force_world_n == nalgebra::Vector3::zeros()
        && height_above_flat_ground_m(desc, t, leg) >= 0.010
}

/// The stance condition, judged here from the raw truth.
fn loaded_mid_step(desc: &RobotDescription, t: &GroundTruth, leg: usize) -> bool {
    t.feet[leg].contact_force_world_n.y >= 50.0 && (0..6).any(|j| j != leg && in_air(desc, t, j))
}

/// The firing is the first cycle from `at_s` on whose truth met `cond`, its
/// time and cycle agree with that truth, and the fault acts from the next
/// cycle on (checked per kind).
fn check_firing(
    kind: &str,
    cycles: &[Cycle],
    firing: FaultFiring,
    at_s: f64,
    cond: impl Fn(&GroundTruth) -> bool,
) {
    let k = firing.cycle as usize - 1;
    let decided = &cycles[k].truth;
    assert_eq!(decided.cycle, firing.cycle, "{kind}");
    assert_eq!(decided.time_s, firing.time_s, "{kind}");
    assert!(
        firing.time_s >= at_s - 1e-9,
        "{kind}: fired at {} s",
        firing.time_s
    );
    assert!(cond(decided), "{kind}: condition holds at the firing cycle");
    for c in &cycles[..k] {
        if c.truth.time_s >= at_s - 1e-9 {
            assert!(
                !cond(&c.truth),
                "{kind}: condition already held at {} s, fired only at {} s",
                c.truth.time_s,
                firing.time_s
            );
        }
        assert!(
            c.truth.fault_firings[0].is_none(),
            "{kind}: fired too early"
        );
    }
    // The fault acts from the next cycle on.
    let (before, next) = (&cycles[k], &cycles[k + 1]);
    match kind {
        "drive-fault" => {
            assert_eq!(
                before.feedback.status_word.state(),
                Cia402State::OperationEnabled
            );
            assert!(
                matches!(
                    next.feedback.status_word.state(),
                    Cia402State::FaultReactionActive | Cia402State::Fault
                ),
                "{}",
                next.feedback.status_word.state()
            );
        }
        "current-spike" => {
            let jump = next.feedback.current_a - before.feedback.current_a;
            assert!((jump - 4.0).abs() < 0.5, "current jumped {jump} A");
        }
        "stuck-encoder" => {
            assert_ne!(before.feedback.velocity_m_s, 0.0);
            assert_eq!(next.feedback.velocity_m_s, 0.0);
        }
        "frame-loss" => {
            assert!(before.result.is_ok());
            let lost = cycles[k + 1..]
                .iter()
                .take_while(|c| c.result.is_err())
                .count();
            assert_eq!(lost, 10, "ten lost frames right after the firing");
            assert!(cycles[k + 11].result.is_ok());
        }
        _ => unreachable!(),
    }
}

#[test]
fn swing_triggered_faults_fire_with_the_foot_in_the_air() {
    // Leg 5 swings in 0-1.6 s, is in stance in 1.6-3.2 s and swings again
    // from 3.2 s: a fault armed at 2.0 s must wait for the second swing.
    for (kind, entry) in KINDS {
        let at_s = 2.0;
        let (desc, cycles, firing) = walk(
            &format!("{entry}at_s = {at_s}\nwhen = \"swing\"\n"),
            20,
            5000,
        );
        let decided = &cycles[firing.cycle as usize - 1].truth;
        let foot = &decided.feet[LEG];
        let clear = height_above_flat_ground_m(&desc, decided, LEG);
        println!(
            "{kind}: fired at {:.3} s (cycle {}), foot {clear:.4} m above ground, force {:?}",
            firing.time_s, firing.cycle, foot.contact_force_world_n
        );
        assert!(
            (3.2..3.6).contains(&firing.time_s),
            "{kind}: fired at {} s, the second swing starts at 3.2 s",
            firing.time_s
        );
        assert!(!foot.in_contact && foot.contact_force_world_n.norm() == 0.0);
        assert!(clear >= 0.010, "{kind}: foot {clear} m above the ground");
        // The simulator's own clearance agrees with the raw geometry.
        assert!((foot.clearance_m - clear).abs() < 1e-9);
        check_firing(kind, &cycles, firing, at_s, |t| in_air(&desc, t, LEG));
    }
}

#[test]
fn stance_triggered_faults_fire_with_the_foot_loaded_mid_step() {
    // Armed at 1.0 s while leg 5 swings: fires once it has landed and the
    // other tripod (legs 2, 4, 6) is off the ground.
    for (kind, entry) in KINDS {
        let at_s = 1.0;
        let (desc, cycles, firing) = walk(
            &format!("{entry}at_s = {at_s}\nwhen = \"stance\"\n"),
            20,
            3000,
        );
        let decided = &cycles[firing.cycle as usize - 1].truth;
        let load = decided.feet[LEG].contact_force_world_n.y;
        let airborne: Vec<usize> = (0..6)
            .filter(|&j| j != LEG && in_air(&desc, decided, j))
            .map(|j| j + 1)
            .collect();
        println!(
            "{kind}: fired at {:.3} s (cycle {}), leg 5 carries {load:.0} N, legs {airborne:?} in the air",
            firing.time_s, firing.cycle
        );
        assert!(
            (1.6..2.0).contains(&firing.time_s),
            "{kind}: fired at {} s, leg 5 lands at 1.6 s",
            firing.time_s
        );
        assert!(load >= 50.0, "{kind}: leg 5 carries {load} N");
        assert!(!airborne.is_empty(), "{kind}: another foot is in the air");
        check_firing(kind, &cycles, firing, at_s, |t| {
            loaded_mid_step(&desc, t, LEG)
        });
    }
}

#[test]
fn phase_triggers_never_fire_on_a_robot_just_standing() {
    let (desc, mut sim) = sim_with(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 0.0\nwhen = \"stance\"\nleg = 1\nactuator = 1\n\
         [[faults]]\nkind = \"frame-loss\"\nat_s = 0.0\nwhen = \"swing\"\nleg = 2\ncycles = 5\n\
         [[faults]]\nkind = \"stuck-encoder\"\nat_s = 0.5\nleg = 3\nactuator = 2\nduration_s = 0.1\n",
    );
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 1000);
    let t = sim.ground_truth();
    // Every foot is loaded, none in the air: no swing, and no stance mid-step.
    assert!(t.feet.iter().all(|f| f.is_loaded() && !f.is_airborne()));
    // Sorted by at_s: the two phase faults first, then the timed one.
    assert_eq!(t.fault_firings[..2], [None, None]);
    let timed = t.fault_firings[2].expect("the timed fault fired");
    assert_eq!(timed.cycle, 500);
    assert!((timed.time_s - 0.5).abs() < 1e-9);
}

#[test]
fn frame_loss_burst_loses_exactly_n_frames_then_recovers() {
    let (desc, mut sim) = sim_with("[[faults]]\nkind = \"frame-loss\"\nat_s = 0.3\ncycles = 25\n");
    let mut h = Holder::new(standing_targets(&desc));
    let i = AXIS.index();
    let start = h.targets[i];
    h.run(&mut sim, 300);
    let fb_before = h.feedback;
    let length_before = sim.ground_truth().actuator_length_m[i];
    // The controller moves a target by 5 mm during the burst: the drive
    // never hears of it until the frames come back.
    h.targets[i] = start + 0.005;
    let mut results = Vec::new();
    for _ in 0..25 {
        let r = h.try_step(&mut sim);
        let t = sim.ground_truth();
        assert!(t.frame_lost);
        assert_eq!(h.feedback, fb_before, "feedback keeps its last values");
        assert!(
            (t.actuator_length_m[i] - length_before).abs() < 2e-4,
            "the drive holds its last target: moved {} m",
            t.actuator_length_m[i] - length_before
        );
        results.push((r, t.cycle, t.frame_loss_cycles_left));
    }
    let firing = sim.ground_truth().fault_firings[0].unwrap();
    assert_eq!(firing.cycle, 300);
    assert!((firing.time_s - 0.3).abs() < 1e-9);
    for (k, (r, cycle, left)) in results.iter().enumerate() {
        assert_eq!(
            r,
            &Err(BusError::Timeout { timeout_us: 1000 }),
            "cycle {cycle}"
        );
        assert_eq!(*cycle, 301 + k as u64, "physics and the cycle count run on");
        assert_eq!(*left, 24 - k as u32);
    }
    // Recovery: every later frame arrives, the feedback is live again and
    // the drive goes to the new target.
    for _ in 0..500 {
        h.try_step(&mut sim).expect("frames arrive again");
        assert!(!sim.ground_truth().frame_lost);
    }
    let t = sim.ground_truth();
    assert!((t.time_s - 0.825).abs() < 1e-9);
    assert!((t.actuator_length_m[i] - (start + 0.005)).abs() < 1e-3);
    assert!((h.feedback.axes[i].position_m - t.actuator_length_m[i]).abs() < 1e-5);
    assert!(
        h.feedback
            .axes
            .iter()
            .all(|a| a.status_word.state() == Cia402State::OperationEnabled)
    );
}

#[test]
fn lose_frames_extends_a_running_burst() {
    let (desc, mut sim) = sim_with("");
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 10);
    sim.lose_frames(5);
    assert!(h.try_step(&mut sim).is_err());
    sim.lose_frames(2); // shorter than what is left: no change
    sim.lose_frames(6); // longer: extends to 6 from now
    let lost = (0..20)
        .map(|_| h.try_step(&mut sim))
        .take_while(Result::is_err)
        .count();
    assert_eq!(lost, 6);
}
