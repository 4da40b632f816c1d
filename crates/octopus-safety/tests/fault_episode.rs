//! One fault episode through every piece, wired as `docs/safety.md` §5 says:
//! a drive of a stance leg faults while the other tripod swings; the
//! supervisor holds the stance legs' axes while the swing legs may still be
//! placed down, the flight recorder's dump names the cause and cycle, and a
//! reset is refused until the drive's fault is gone.

use std::collections::BTreeMap;

use octopus_bus::BusFeedback;
use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;
use octopus_safety::{
    AXES, Conditions, FaultEvent, FaultMachine, FaultState, FaultTrigger, FlightRecorder, LEGS,
    LegPhaseClass, LegReaction, ResetRefused, SafetyConfig, Supervisor, SupervisorInput, Verdict,
};
use octopus_telemetry::{CycleRecord, read_log};

const DT: f64 = 0.001;
const FAULT_CYCLE: u64 = 600;

#[test]
fn drive_fault_in_stance_holds_stance_places_swing_down_and_dumps() {
    use LegPhaseClass::{Stance, Swing};
    let robot = RobotDescription::octopus3();
    let cfg = SafetyConfig::for_robot(&robot);
    let start = [0.86; AXES];
    let mut sup = Supervisor::new(&robot, cfg, DT, &start).unwrap();
    let mut fm = FaultMachine::new();
    let mut fr = FlightRecorder::new(500);
    let mut trigger = FaultTrigger::new();
    let mut fb = BusFeedback::default();
    for f in fb.axes.iter_mut() {
        f.position_m = 0.86;
        f.status_word = StatusWord(StatusWord::encode(Cia402State::OperationEnabled));
    }
    let force = [Vec3::new(0.0, 900.0, 0.0); LEGS];
    // Legs 1, 3, 5 swing, 2, 4, 6 stand.
    let phases = [Swing, Stance, Swing, Stance, Swing, Stance];
    let mut last = start;
    let mut at_fault = start;
    let mut stamp = None;
    let path = std::env::temp_dir().join(format!(
        "octopus-safety-episode-{}.mcap",
        std::process::id()
    ));
    let mut written = 0;
    for k in 0..1200u64 {
        // Every actuator moves at 0.05 m/s (a smooth ramp in from rest).
        let v = 0.05 * ((k as f64) / 50.0).min(1.0);
        let desired: [f64; AXES] = std::array::from_fn(|a| last[a] + v * DT);
        let mut rec = CycleRecord {
            cycle: k,
            time_s: k as f64 * DT,
            ..Default::default()
        };
        if k == FAULT_CYCLE {
            // Leg 4 (stance), actuator 1 = axis 9.
            fb.axes[9].status_word = StatusWord(StatusWord::encode(Cia402State::Fault));
            let ev = FaultEvent::DriveFault {
                axis: 9,
                error_code: 0x2310,
            };
            assert!(fm.on_event(ev, &phases, k), "a new episode");
            rec.push_event(ev.event());
            sup.hold_axes(&fm.reactions().held_axes());
            at_fault = last;
        }
        let out = sup.check(&SupervisorInput {
            desired_m: &desired,
            feedback: &fb,
            foot_force_n: &force,
            ik_failed: [false; LEGS],
        });
        for v in out.violations() {
            rec.push_event(v.event());
        }
        assert!(out.latched.is_none(), "cycle {k}: {:?}", out.latched);
        rec.target_position_m = out.targets_m;
        rec.fault = if fm.state() == FaultState::Normal {
            0
        } else {
            10
        };
        last = out.targets_m;
        for (a, f) in fb.axes.iter_mut().enumerate() {
            f.position_m = last[a]; // ideal drives
        }
        fr.push(&rec);
        if let Some(s) = trigger.watch(&rec) {
            stamp = Some(s);
        }
        // The writer thread's policy: 200 cycles after the fault, dump.
        if let Some(s) = stamp
            && k == s.cycle + 200
        {
            written = fr.write_mcap(&path, &s, &BTreeMap::new()).unwrap();
        }
        if k > FAULT_CYCLE {
            assert_eq!(out.verdict, Verdict::Hold);
        }
    }
    // The reactions: leg 4's faulted drive disabled, stance legs held,
    // swing legs placed down.
    let r = fm.reactions();
    assert_eq!(
        r.legs,
        [
            LegReaction::PlaceDown,
            LegReaction::Hold,
            LegReaction::PlaceDown,
            LegReaction::Hold,
            LegReaction::PlaceDown,
            LegReaction::Hold
        ]
    );
    // Held axes stopped within the braking distance of 0.05 m/s at 13.8 m/s²
    // (≈ 0.09 mm); the place-down legs kept following their targets.
    let brake = octopus_safety::braking_distance_m(0.05, cfg.max_accel_m_s2, DT) + 0.05 * DT;
    for a in 0..AXES {
        let moved = last[a] - at_fault[a];
        if [1, 3, 5].contains(&(a / 3)) {
            assert!(moved >= 0.0 && moved <= brake + 1e-12, "axis {a}: {moved}");
        } else {
            assert!(
                (moved - 0.05 * 600.0 * DT).abs() < 1e-6,
                "axis {a}: {moved}"
            );
        }
    }
    // The dump: the fault's cause and cycle, 300 cycles before it and 200 after.
    let stamp = stamp.expect("the trigger fired");
    assert_eq!(
        (stamp.cycle, stamp.cause, stamp.leg),
        (FAULT_CYCLE, "drive_fault", 4)
    );
    assert_eq!(written, 500);
    let log = read_log(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(log.metadata["fault_cycle"], "600");
    assert_eq!(log.metadata["fault_cause"], "drive_fault");
    let cycles: Vec<u64> = log.cycles.iter().map(|c| c.cycle).collect();
    assert_eq!(
        cycles,
        (301..=800).collect::<Vec<_>>(),
        "every cycle accounted for"
    );
    let ev = log.events.iter().find(|e| e.kind == "drive_fault").unwrap();
    assert_eq!((ev.cycle, ev.leg), (600, 4));
    // Recovery: refused while the drive reports its fault, then accepted.
    let mut now = Conditions::CLEAR;
    now.drive_fault[9] = true;
    assert_eq!(
        fm.reset(&now),
        Err(ResetRefused::DriveStillFaulted { axis: 9 })
    );
    assert!(fm.motion_blocked());
    fm.reset(&Conditions::CLEAR).unwrap();
    sup.release();
    assert!(!fm.motion_blocked());
    assert!(sup.held_axes().iter().all(|h| !h));
}
