//! The fault-injection matrix of issue 8 on the simulated robot: each fault
//! injected into leg 5 while it swings and while it stands (the other tripod
//! swinging), during a walk on flat ground.
//!
//! The loop body is the daemon's own (controller, simulated drives), run
//! cycle by cycle in this thread as `runloop` runs it; the log and the
//! flight-recorder dumps are written by the daemon's own writer thread
//! (`octopusd::logging`). The operator link is the server's business: a lost
//! link reaches the controller as `ControlCommand::LinkLost`, which is what
//! is sent here (the server side is tested in `daemon_e2e.rs`).
//!
//! Each case checks, against the simulator's ground truth and the log:
//! - every target sent stays inside the stroke window and, while the drives
//!   are powered, within the speed limit of the last one;
//! - the body does not fall: its height stays within [`MAX_BODY_DROP_M`] of
//!   its height at the injection;
//! - the drives end in the state `docs/safety.md` gives for the fault;
//! - the fault event is in the log, with a flight-recorder dump naming it,
//!   and the log accounts for every cycle (no gap, no drop);
//! - `reset-fault` recovers and the robot then sits down from where it
//!   stopped without another fault (no jump from a stale plan).

use std::collections::BTreeMap;
use std::path::PathBuf;

use octopus_bus::cia402::{Cia402State, StatusWord};
use octopus_bus::{AXIS_COUNT, BusFeedback, DriveCommand};
use octopus_control::ControlCommand;
use octopus_control::controller::{Controller, Mode, STROKE_MARGIN_M};
use octopus_gait::GaitState;
use octopus_robot::{AxisId, RobotDescription};
use octopus_sim::{InjectedFault, Scenario, SimRobot};
use octopus_telemetry::{CycleRecord, TelemetryProducer};
use octopusd::backend::Backend;
use octopusd::logging::LogSummary;

/// How far the body may sink after a fault (m): the legs that hold keep
/// their targets, so only servo compliance under the load shift moves it.
const MAX_BODY_DROP_M: f64 = 0.02;
/// The leg faults are injected into (index; leg 5, tripod 1-3-5).
const LEG: usize = 4;
/// A leg of the other tripod (leg 2).
const OTHER: usize = 1;
/// Leg 5's first actuator.
const AXIS: usize = LEG * 3;
/// Cycles run after the injection before the end state is checked (5 s;
/// a stuck encoder gets [`STUCK_AFTER_CYCLES`]).
const AFTER_CYCLES: u64 = 5000;
/// A stance leg stands still while the other tripod swings, so a frozen
/// encoder shows only when the body moves: 12 s (the freeze lasts 10 s).
const STUCK_AFTER_CYCLES: u64 = 12_000;
/// Phase codes in the log (docs/telemetry.md).
const STANCE: u8 = 0;
const FORWARD: u8 = 2;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Inject {
    Drive(InjectedFault),
    /// Frames lost for this many consecutive cycles.
    FrameLoss(u32),
    /// The loop woke this many periods late once (a stall).
    Stall(u64),
    LinkLost,
    EStop,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum When {
    /// Leg 5 in the air, 150 ms into its forward swing.
    Swing,
    /// Leg 5 on the ground carrying load, 150 ms into the other tripod's
    /// forward swing.
    Stance,
}

/// What the drives must be doing at the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DrivesEnd {
    /// Leg 5's first drive off (fault, or disabled with its brake), every
    /// other drive enabled.
    InjectedOffOthersEnabled,
    /// Every drive in quick stop.
    AllQuickStop,
    /// Every drive enabled (holding or walking).
    AllEnabled,
}

struct Case {
    inject: Inject,
    when: When,
    /// Fault causes the status may show (empty: rides through, no fault).
    causes: &'static [&'static str],
    mode: Mode,
    drives: DrivesEnd,
}

/// What a case measured (printed with --nocapture for docs/fault-matrix.md;
/// the fields are read only through Debug).
#[derive(Debug)]
#[allow(dead_code)]
struct Outcome {
    cause: Option<&'static str>,
    /// Cycles (ms) from the injection to the fault.
    detect_ms: Option<u64>,
    body_drop_m: f64,
    max_rate_m_s: f64,
    gait_end: GaitState,
    dumps: usize,
    cycles_logged: u64,
}

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("octopus-faults-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Rig {
    robot: RobotDescription,
    ctl: Controller,
    backend: Backend,
    fb: BusFeedback,
    cmds: [DriveCommand; AXIS_COUNT],
    tx: Option<TelemetryProducer>,
    last: CycleRecord,
    cycles: u64,
}

impl Rig {
    fn new(dir: &std::path::Path) -> (Self, std::thread::JoinHandle<anyhow::Result<LogSummary>>) {
        let robot = RobotDescription::octopus3();
        let sim = SimRobot::new(&robot, &Scenario::builtin("flat").unwrap()).unwrap();
        let ctl = octopus_control::defaults::controller(&robot, 0.001).unwrap();
        let (tx, rx) = octopus_telemetry::channel(4096);
        let meta = BTreeMap::from([("scenario".to_string(), "flat".to_string())]);
        let writer = octopusd::logging::spawn(dir.join("run.mcap"), meta, rx).unwrap();
        (
            Rig {
                robot,
                ctl,
                backend: Backend::Sim(Box::new(sim)),
                fb: BusFeedback::default(),
                cmds: [DriveCommand::default(); AXIS_COUNT],
                tx: Some(tx),
                last: CycleRecord::default(),
                cycles: 0,
            },
            writer,
        )
    }

    fn sim(&mut self) -> &mut SimRobot {
        match &mut self.backend {
            Backend::Sim(s) => s,
            Backend::Bus(_) => unreachable!("the matrix runs on the simulator"),
        }
    }

    /// One loop cycle as `runloop` runs it: exchange, control, log.
    fn step(&mut self) {
        let bus = self.backend.exchange(&self.cmds, &mut self.fb);
        let mut rec = CycleRecord {
            truth: self.backend.truth(),
            ..Default::default()
        };
        self.ctl
            .cycle(&self.fb, bus.as_ref().map(|_| ()), &mut self.cmds, &mut rec);
        self.last = rec;
        self.cycles += 1;
        let tx = self.tx.as_mut().unwrap();
        let mut r = rec;
        while let Err(back) = tx.try_push(r) {
            r = back;
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    }

    fn run_until(&mut self, what: &str, max: u64, mut done: impl FnMut(&Rig) -> bool) {
        for _ in 0..max {
            self.step();
            if done(self) {
                return;
            }
        }
        panic!(
            "{what}: not reached in {max} cycles (mode {:?}, gait {:?}, fault {:?})",
            self.ctl.mode(),
            self.ctl.gait_state(),
            self.ctl.fault()
        );
    }

    fn body_y_m(&self) -> f64 {
        self.last.truth.unwrap().body_position_m[1]
    }
}

fn state(w: u16) -> Cia402State {
    StatusWord(w).state()
}

fn run_case(c: &Case) -> Outcome {
    let tag =
        format!("{:?}-{:?}", c.inject, c.when).replace(|ch: char| !ch.is_ascii_alphanumeric(), "");
    let dir = tempdir(&tag);
    let (mut rig, writer) = Rig::new(&dir);
    let strokes: Vec<(f64, f64)> = rig
        .robot
        .legs
        .iter()
        .flat_map(|l| l.geometry.strokes().map(|s| (s.min_m, s.max_m)))
        .collect();
    let v_max = rig.robot.drive.max_speed_m_s;

    // Enable, stand, walk.
    rig.ctl.handle(ControlCommand::Enable).unwrap();
    rig.run_until("enabled and settled", 5000, |r| r.ctl.settled());
    rig.ctl.handle(ControlCommand::Stand).unwrap();
    rig.run_until("standing", 30_000, |r| {
        r.ctl.gait_state() == GaitState::Standing
    });
    rig.ctl
        .handle(ControlCommand::Walk {
            steps: 4,
            stride_m: None,
            heading_rad: 0.0,
        })
        .unwrap();
    // Into the phase asked for: 150 ms into leg 5's forward swing, or into
    // leg 2's (leg 5 then carries load).
    let mut in_phase = 0;
    rig.run_until("the phase to inject in", 60_000, |r| {
        let p = &r.last.leg_phase;
        let hit = match c.when {
            When::Swing => p[LEG] == FORWARD,
            When::Stance => p[LEG] == STANCE && p[OTHER] == FORWARD,
        };
        in_phase = if hit { in_phase + 1 } else { 0 };
        in_phase >= 150
    });
    if c.when == When::Swing {
        // Ground truth: the foot is in the air.
        assert_eq!(rig.last.truth.unwrap().contact[LEG], 0, "leg 5 swings");
    } else {
        assert_ne!(rig.last.truth.unwrap().contact[LEG], 0, "leg 5 stands");
        assert_eq!(rig.last.truth.unwrap().contact[OTHER], 0, "leg 2 swings");
    }
    let y0 = rig.body_y_m();
    let inject_cycle = rig.cycles;
    let length_at_injection = rig.sim().ground_truth().actuator_length_m[AXIS];
    match c.inject {
        Inject::Drive(f) => rig.sim().inject_fault(AxisId::from_index(AXIS).unwrap(), f),
        // The simulator loses the frames: its drives keep their last target
        // (as CSP drives do), the exchange times out, the feedback is stale.
        Inject::FrameLoss(n) => rig.sim().lose_frames(n),
        Inject::Stall(missed) => rig.ctl.note_timing(missed),
        Inject::LinkLost => rig.ctl.handle(ControlCommand::LinkLost).unwrap(),
        Inject::EStop => rig.ctl.handle(ControlCommand::Estop).unwrap(),
    }

    // The reaction, cycle by cycle.
    let mut min_y = y0;
    let mut max_rate = 0.0f64;
    let mut prev = rig.last;
    let after = match c.inject {
        Inject::Drive(InjectedFault::StuckEncoder { .. }) => STUCK_AFTER_CYCLES,
        _ => AFTER_CYCLES,
    };
    for _ in 0..after {
        rig.step();
        let r = rig.last;
        for (ax, &(lo, hi)) in strokes.iter().enumerate() {
            let t = r.target_position_m[ax];
            assert!(
                t >= lo + STROKE_MARGIN_M - 1e-9 && t <= hi - STROKE_MARGIN_M + 1e-9,
                "cycle {}: axis {ax} target {t} outside [{lo}, {hi}] less the margin",
                r.cycle
            );
            let powered = |rec: &CycleRecord| rec.mode == 2 || rec.mode == 4;
            if powered(&r) && powered(&prev) {
                let rate = (t - prev.target_position_m[ax]).abs() / 0.001;
                max_rate = max_rate.max(rate);
                assert!(
                    rate <= v_max * (1.0 + 1e-9),
                    "cycle {}: axis {ax} target rate {rate} m/s > {v_max}",
                    r.cycle
                );
            }
        }
        min_y = min_y.min(rig.body_y_m());
        prev = r;
    }
    let drop = y0 - min_y;
    assert!(
        drop <= MAX_BODY_DROP_M,
        "the body sank {drop:.4} m (bound {MAX_BODY_DROP_M} m)"
    );

    // End state.
    let fault = rig.ctl.fault();
    let cause = fault.map(|f| f.cause);
    if c.causes.is_empty() {
        assert_eq!(fault, None, "rides through");
    } else {
        let got = cause.expect("a fault is reported");
        assert!(
            c.causes.contains(&got),
            "cause {got}, expected one of {:?}",
            c.causes
        );
    }
    assert_eq!(rig.ctl.mode(), c.mode, "mode");
    let states: Vec<Cia402State> = rig.last.status_word.iter().map(|&w| state(w)).collect();
    for (ax, s) in states.iter().enumerate() {
        let ok = match c.drives {
            DrivesEnd::AllEnabled => *s == Cia402State::OperationEnabled,
            DrivesEnd::AllQuickStop => *s == Cia402State::QuickStopActive,
            DrivesEnd::InjectedOffOthersEnabled if ax == AXIS => !s.power_stage_on(),
            DrivesEnd::InjectedOffOthersEnabled => *s == Cia402State::OperationEnabled,
        };
        assert!(ok, "axis {ax} ends in {s:?}, expected {:?}", c.drives);
    }
    let gait_end = rig.ctl.gait_state();
    let truth = rig.last.truth.unwrap();
    if matches!(c.inject, Inject::Drive(InjectedFault::DriveFault { .. })) && c.when == When::Stance
    {
        // A stance leg lost a drive: the swinging tripod was put down, so
        // all six feet are on the ground (ground truth).
        assert!(
            truth.contact.iter().all(|&k| k != 0),
            "feet: {:?}",
            truth.contact
        );
    }
    if !c.causes.is_empty() && c.causes != ["link_lost"] {
        assert_eq!(gait_end, GaitState::Halted, "a fault halts the walk");
    }
    if c.inject == Inject::LinkLost {
        // The step in progress is finished into full stance, then the robot
        // stands: fewer steps than the 4 asked for, and motion is refused
        // until reset-fault.
        rig.run_until("standing after the link loss", 60_000, |r| {
            r.ctl.gait_state() == GaitState::Standing
        });
        let steps = rig.ctl.snapshot(None).steps_done;
        assert!(steps < 4, "stopped early: {steps} steps");
        assert!(
            rig.ctl
                .handle(ControlCommand::Turn { angle_rad: 0.2 })
                .is_err()
        );
        assert!(
            rig.ctl.handle(ControlCommand::Stop).is_ok(),
            "stop is always accepted"
        );
    }

    // Recovery: reset-fault, the drives enable again, and the robot sits
    // down from where it is (a halted walk) or is standing (link lost).
    let stuck = matches!(c.inject, Inject::Drive(InjectedFault::StuckEncoder { .. }));
    if stuck {
        // With its loops closed on the frozen reading the simulated drive
        // lets the actuator run away while the target hardly moves: 39 mm in
        // swing (0.25 s until the target had moved the rule's 0.05 mm), 13 mm
        // in stance once the body move began (0.29 s), then its brake holds.
        // Only the drive can see this sooner (docs/fault-matrix.md); this
        // bound makes a slower detection or a missing brake fail here.
        let moved = (rig.sim().ground_truth().actuator_length_m[AXIS] - length_at_injection).abs();
        assert!(
            moved < 0.05,
            "the actuator ran {moved} m while its encoder was frozen"
        );
        eprintln!(
            "stuck encoder in {:?}: the actuator ran {moved:.4} m",
            c.when
        );
    }
    if fault.is_some() {
        rig.ctl.handle(ControlCommand::ResetFault).unwrap();
        rig.run_until("re-enabled after reset", 5000, |r| {
            r.ctl.fault().is_none() && r.ctl.settled()
        });
    }
    match rig.ctl.gait_state() {
        GaitState::Halted | GaitState::Standing => {
            rig.ctl.handle(ControlCommand::Sit).unwrap();
            rig.run_until("sat down after the fault", 40_000, |r| {
                assert!(
                    r.ctl.fault().is_none(),
                    "fault while sitting: {:?}",
                    r.ctl.fault()
                );
                r.ctl.gait_state() == GaitState::Home
            });
        }
        GaitState::Walking => {
            rig.run_until("walk finished", 60_000, |r| {
                r.ctl.gait_state() == GaitState::Standing
            });
        }
        g => panic!("gait in {g:?} after the fault"),
    }

    // The log: every cycle there, the event and the flight recorder on disk.
    // Dropping the producer lets the writer finish.
    rig.tx = None;
    let summary = writer.join().unwrap().unwrap();
    assert_eq!(summary.cycles, rig.cycles, "every cycle logged");
    assert_eq!((summary.dropped, summary.gaps), (0, 0));
    let mut detect_ms = None;
    if let Some(cause) = cause {
        assert_eq!(summary.flight_dumps.len(), 1, "{:?}", summary.flight_dumps);
        let dump = octopus_telemetry::read_log(&summary.flight_dumps[0]).unwrap();
        assert_eq!(
            dump.metadata.get("fault_cause").map(String::as_str),
            Some(cause)
        );
        let at: u64 = dump.metadata["fault_cycle"].parse().unwrap();
        assert!(at >= inject_cycle && at < inject_cycle + after, "{at}");
        detect_ms = Some(at - inject_cycle);
        // Contiguous, from before the fault to a second after it.
        let cycles: Vec<u64> = dump.cycles.iter().map(|m| m.cycle).collect();
        assert!(cycles.windows(2).all(|w| w[1] == w[0] + 1));
        assert!(cycles[0] < at && *cycles.last().unwrap() >= at + 999);
        let log = octopus_telemetry::read_log(&summary.path).unwrap();
        if matches!(c.inject, Inject::Drive(InjectedFault::DriveFault { .. }))
            && c.when == When::Stance
        {
            let placed: Vec<u32> = log
                .events
                .iter()
                .filter(|e| e.kind == "placed_down")
                .map(|e| e.leg)
                .collect();
            assert_eq!(
                placed.len(),
                3,
                "the swinging tripod is put down: {placed:?}"
            );
        }
        assert!(
            log.events.iter().any(|e| e.kind == cause && e.cycle == at),
            "the fault event {cause} at cycle {at} is in the log"
        );
    } else {
        assert!(summary.flight_dumps.is_empty());
    }
    let _ = std::fs::remove_dir_all(&dir);
    Outcome {
        cause,
        detect_ms,
        body_drop_m: drop,
        max_rate_m_s: max_rate,
        gait_end,
        dumps: summary.flight_dumps.len(),
        cycles_logged: summary.cycles,
    }
}

const SPIKE: InjectedFault = InjectedFault::CurrentSpike {
    amplitude_a: 6.0,
    duration_s: 0.3,
};
const STUCK: InjectedFault = InjectedFault::StuckEncoder { duration_s: 10.0 };
const DRIVE: InjectedFault = InjectedFault::DriveFault { error_code: 0x7500 };

fn check(inject: Inject, causes: &'static [&'static str], mode: Mode, drives: DrivesEnd) {
    for when in [When::Swing, When::Stance] {
        let c = Case {
            inject,
            when,
            causes,
            mode,
            drives,
        };
        let o = run_case(&c);
        println!("{inject:?} in {when:?}: {o:?}");
    }
}

#[test]
fn drive_fault() {
    check(
        Inject::Drive(DRIVE),
        &["drive_fault"],
        Mode::Fault,
        DrivesEnd::InjectedOffOthersEnabled,
    );
}

#[test]
fn current_spike() {
    check(
        Inject::Drive(SPIKE),
        &["foot_force_limit", "over_current"],
        Mode::Fault,
        DrivesEnd::AllEnabled,
    );
}

#[test]
fn stuck_encoder() {
    check(
        Inject::Drive(STUCK),
        &["frozen_feedback"],
        Mode::Fault,
        DrivesEnd::InjectedOffOthersEnabled,
    );
}

#[test]
fn short_frame_loss_rides_through() {
    check(
        Inject::FrameLoss(5),
        &[],
        Mode::Enabled,
        DrivesEnd::AllEnabled,
    );
}

#[test]
fn long_frame_loss_is_a_bus_fault() {
    check(
        Inject::FrameLoss(100),
        &["bus_fault"],
        Mode::Fault,
        DrivesEnd::AllQuickStop,
    );
}

#[test]
fn stall_beyond_the_overrun_budget() {
    check(
        Inject::Stall(150),
        &["loop_overruns"],
        Mode::Fault,
        DrivesEnd::AllEnabled,
    );
}

#[test]
fn operator_link_lost() {
    check(
        Inject::LinkLost,
        &["link_lost"],
        Mode::Enabled,
        DrivesEnd::AllEnabled,
    );
}

#[test]
fn emergency_stop() {
    check(
        Inject::EStop,
        &["estop"],
        Mode::EStop,
        DrivesEnd::AllQuickStop,
    );
}
