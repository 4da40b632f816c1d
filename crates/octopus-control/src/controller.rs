//! One control cycle, as the paper's real-time program runs it: read the 18
//! drives → forward kinematics → force estimate and contact detection →
//! adaptive gait → inverse kinematics → limits → 18 targets.
//!
//! Runs on the real-time thread: after [`Controller::new`] nothing here
//! allocates, locks, logs or blocks. Commands arrive and answers leave
//! through preallocated rings; the record of every cycle is filled in place.

use octopus_bus::cia402::{Cia402State, ControlWord, Enabler};
use octopus_bus::{AXIS_COUNT, BusError, BusFeedback, DriveCommand, OperationMode};
use octopus_estimation::{
    AttitudeConfig, AttitudeEstimate, AttitudeEstimator, ContactEstimation, ContactEventKind,
    EstimationConfig, EstimatorInput,
};
use octopus_gait::{
    ContactFlags, Gait, GaitCommand, GaitConfig, GaitError, GaitEvent, GaitInputs, GaitState,
    LegEvent, LegInput, LegPhase,
};
use octopus_kinematics::{BodyKinematics, FkSeed, LEG_COUNT, Vec3};
use octopus_robot::RobotDescription;
use octopus_safety::{
    BusMonitor, Conditions, DriveReaction, FaultEvent, FaultMachine, FaultState, GaitReaction,
    LegPhaseClass, LegReaction, OverrunMonitor, ResetRefused,
};
use octopus_telemetry::{AttitudeRecord, CycleRecord, EventRecord};

use crate::command::{CalibrationInfo, ControlCommand, Refusal, Snapshot};

/// Margin kept inside every stroke end by the limit stage (m).
pub const STROKE_MARGIN_M: f64 = 0.001;
/// Cycles the drives get to reach operation enabled.
pub const ENABLE_TIMEOUT_CYCLES: u64 = 2000;
/// Cycles after enabling before motion is accepted: the servos pick up the
/// load and the force filters settle, then the contact state is preset.
pub const SETTLE_CYCLES: u64 = 300;
/// Consecutive failed bus cycles tolerated before the bus counts as faulted.
pub const BUS_FAULT_BUDGET: u32 = 10;
/// Missed control periods tolerated in the overrun bucket before the loop
/// counts as faulted: a stall of more than 100 ms, or overruns on more than
/// one cycle in [`OVERRUN_LEAK_CYCLES`] for a sustained time.
pub const OVERRUN_BUDGET: u32 = 100;
/// One missed period leaks out of the overrun bucket every this many cycles.
pub const OVERRUN_LEAK_CYCLES: u32 = 10;
/// Speed at which a swinging foot is put down after a stance leg failed (m/s):
/// the paper's touchdown speed class, slow enough for the detector (400 N)
/// to stop it before the leg pushes the body up.
pub const PLACE_DOWN_SPEED_M_S: f64 = 0.03;

/// Power/safety mode of the daemon; the gait runs only in `Enabled`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Drives disabled (brakes hold).
    Disabled,
    /// Walking the drives through CiA 402 to operation enabled.
    Enabling {
        /// Cycle the sequence started.
        since: u64,
    },
    /// Drives enabled; the gait owns the targets.
    Enabled,
    /// Taking the drives down to switch-on disabled.
    Disabling,
    /// A fault stopped the robot; every leg holds what it can.
    Fault,
    /// Operator e-stop: every drive in quick stop.
    EStop,
}

impl Mode {
    /// Numeric code for the log.
    pub fn code(self) -> u8 {
        match self {
            Mode::Disabled => 0,
            Mode::Enabling { .. } => 1,
            Mode::Enabled => 2,
            Mode::Disabling => 3,
            Mode::Fault => 4,
            Mode::EStop => 5,
        }
    }
}

/// Why the controller faulted (static text: no allocation on the loop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    /// Numeric code for the log.
    pub code: u16,
    /// What happened.
    pub cause: &'static str,
    /// Axis index 0–17 or leg index 0–5 it concerns, if any.
    pub location: Option<u8>,
}

/// Gait phase code for the log (see `docs/telemetry.md`).
pub fn phase_code(p: LegPhase) -> u8 {
    match p {
        LegPhase::Stance => 0,
        LegPhase::Lift => 1,
        LegPhase::Forward => 2,
        LegPhase::Down => 3,
        LegPhase::BackOff => 4,
        LegPhase::WaitRaise => 5,
        LegPhase::Held => 6,
    }
}

fn phase_name(p: LegPhase) -> &'static str {
    match p {
        LegPhase::Stance => "stance",
        LegPhase::Lift => "lift",
        LegPhase::Forward => "forward",
        LegPhase::Down => "down",
        LegPhase::BackOff => "back-off",
        LegPhase::WaitRaise => "wait-raise",
        LegPhase::Held => "held",
    }
}

fn gait_state_name(s: GaitState) -> &'static str {
    match s {
        GaitState::Home => "home",
        GaitState::StandingUp => "standing-up",
        GaitState::Standing => "standing",
        GaitState::Walking => "walking",
        GaitState::Turning => "turning",
        GaitState::SittingDown => "sitting-down",
        GaitState::Halted => "halted",
    }
}

/// The per-cycle brain of the daemon.
pub struct Controller {
    body: BodyKinematics,
    /// The safety supervisor between the gait's targets and the drives.
    supervisor: octopus_safety::Supervisor,
    strokes: [(f64, f64); AXIS_COUNT],
    dt_s: f64,
    estimation: ContactEstimation,
    est_input: EstimatorInput,
    /// Body attitude and support plane from the force estimate (no IMU).
    attitude: AttitudeEstimator,
    gait: Gait,
    seeds: Option<[FkSeed; LEG_COUNT]>,
    enablers: [Enabler; AXIS_COUNT],
    mode: Mode,
    fault: Option<Fault>,
    cycle: u64,
    /// Targets sent last cycle (m).
    targets_m: [f64; AXIS_COUNT],
    /// Whether `targets_m` holds a valid last target.
    have_targets: bool,
    feet_m: [Vec3; LEG_COUNT],
    feet_target_m: [Vec3; LEG_COUNT],
    phases: [LegPhase; LEG_COUNT],
    gait_state: GaitState,
    steps_done: u32,
    gait_halt: Option<octopus_gait::HaltReason>,
    motion: Option<&'static str>,
    /// Latched fault events and their reactions (docs/safety.md section 2).
    faults: FaultMachine,
    bus_monitor: BusMonitor,
    overruns: OverrunMonitor,
    /// Whole periods the loop woke late before this cycle (`note_timing`).
    missed_periods: u64,
    /// Whether the latest bus exchange succeeded.
    bus_ok: bool,
    /// Per axis: its drive reported fault last cycle (events on the edge).
    drive_faulted: [bool; AXIS_COUNT],
    /// Per axis: out of Operation Enabled without a fault (edge detection).
    drive_off: [bool; AXIS_COUNT],
    /// Operator commands that become fault events in the next cycle.
    pending_estop: bool,
    pending_link_lost: bool,
    /// Link lost during a walk: the gait still has to be told to stop.
    link_stop_pending: bool,
    /// Per leg being put down after a fault: its current foot target (B, m).
    place_down: [Option<Vec3>; LEG_COUNT],
    /// Legs whose place-down ended on the ground (until reset-fault): shown
    /// as placed down, and not lowered again by a later fault.
    placed_down: [bool; LEG_COUNT],
    /// Re-seed the gait with the measured feet when the drives are enabled.
    reseed_pending: bool,
    force_y_n: [f64; LEG_COUNT],
    /// Shutdown requested: finish the motion, then disable.
    deferred_stop: bool,
    /// Cycle at which the drives reached operation enabled.
    enabled_at: u64,
    /// The detector's contact state still has to be preset from the load.
    contact_preset_pending: bool,
}

/// Why the controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The estimator configuration is invalid.
    #[error("estimator: {0}")]
    Estimation(#[from] octopus_estimation::ConfigError),
    /// The gait configuration is invalid.
    #[error("gait: {0}")]
    Gait(#[from] GaitError),
    /// The gait configuration file does not parse.
    #[error("gait configuration: {0}")]
    GaitConfig(#[from] octopus_gait::ConfigError),
    /// The safety configuration is invalid.
    #[error("safety: {0}")]
    Safety(#[from] octopus_safety::SupervisorError),
}

impl Controller {
    /// Builds every stage; the only allocations of the controller's life.
    pub fn new(
        robot: &RobotDescription,
        estimation: &EstimationConfig,
        gait: GaitConfig,
        dt_s: f64,
    ) -> Result<Self, ControllerError> {
        Self::with_safety(
            robot,
            estimation,
            gait,
            octopus_safety::SafetyConfig::for_robot(robot),
            dt_s,
        )
    }

    /// Like [`Controller::new`] with an explicit safety configuration.
    pub fn with_safety(
        robot: &RobotDescription,
        estimation: &EstimationConfig,
        gait: GaitConfig,
        safety: octopus_safety::SafetyConfig,
        dt_s: f64,
    ) -> Result<Self, ControllerError> {
        let mut strokes = [(0.0, 0.0); AXIS_COUNT];
        for (i, leg) in robot.legs.iter().enumerate() {
            for (a, s) in leg.geometry.strokes().iter().enumerate() {
                strokes[i * 3 + a] = (s.min_m + STROKE_MARGIN_M, s.max_m - STROKE_MARGIN_M);
            }
        }
        // Until the first feedback the supervisor tracks the stroke minima;
        // it re-tracks the measured lengths every cycle the drives are off.
        let start: [f64; AXIS_COUNT] = std::array::from_fn(|ax| strokes[ax].0);
        Ok(Controller {
            supervisor: octopus_safety::Supervisor::new(robot, safety, dt_s, &start)?,
            body: robot.body_kinematics(),
            strokes,
            dt_s,
            estimation: ContactEstimation::new(robot, estimation)?,
            est_input: EstimatorInput::default(),
            attitude: AttitudeEstimator::new(AttitudeConfig::for_mass(robot.mass.total_mass_kg())),
            gait: Gait::new(robot, gait)?,
            seeds: None,
            enablers: [Enabler::new(); AXIS_COUNT],
            mode: Mode::Disabled,
            fault: None,
            cycle: 0,
            targets_m: [0.0; AXIS_COUNT],
            have_targets: false,
            feet_m: [Vec3::zeros(); LEG_COUNT],
            feet_target_m: [Vec3::zeros(); LEG_COUNT],
            phases: [LegPhase::Held; LEG_COUNT],
            gait_state: GaitState::Home,
            steps_done: 0,
            gait_halt: None,
            motion: None,
            faults: FaultMachine::new(),
            bus_monitor: BusMonitor::new(BUS_FAULT_BUDGET),
            overruns: OverrunMonitor::new(OVERRUN_BUDGET, OVERRUN_LEAK_CYCLES),
            missed_periods: 0,
            bus_ok: true,
            drive_faulted: [false; AXIS_COUNT],
            drive_off: [false; AXIS_COUNT],
            pending_estop: false,
            pending_link_lost: false,
            link_stop_pending: false,
            place_down: [None; LEG_COUNT],
            placed_down: [false; LEG_COUNT],
            reseed_pending: false,
            force_y_n: [0.0; LEG_COUNT],
            deferred_stop: false,
            enabled_at: 0,
            contact_preset_pending: false,
        })
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The active fault.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Whether the drives are enabled and settled (contact preset done):
    /// motion commands are accepted from now on.
    pub fn settled(&self) -> bool {
        self.mode == Mode::Enabled && !self.contact_preset_pending
    }

    /// The gait's state.
    pub fn gait_state(&self) -> GaitState {
        self.gait_state
    }

    /// Whether the robot is at rest (no motion in progress).
    pub fn at_rest(&self) -> bool {
        matches!(
            self.gait_state,
            GaitState::Home | GaitState::Standing | GaitState::Halted
        )
    }

    fn mode_name(&self) -> &'static str {
        match self.mode {
            Mode::Disabled => "disabled",
            Mode::Enabling { .. } => "enabling",
            Mode::Enabled if self.contact_preset_pending => "settling",
            Mode::Enabled => gait_state_name(self.gait_state),
            Mode::Disabling => "disabling",
            Mode::Fault => "fault",
            Mode::EStop => "estop",
        }
    }

    fn refuse(&self, reason: &'static str) -> Result<(), Refusal> {
        Err(Refusal {
            mode: self.mode_name(),
            reason,
        })
    }

    fn gait_command(&mut self, cmd: GaitCommand, name: &'static str) -> Result<(), Refusal> {
        if self.faults.state() == FaultState::LinkLost || self.pending_link_lost {
            return self.refuse("the operator link was lost: reset-fault with the lease first");
        }
        if self.mode != Mode::Enabled {
            return self.refuse("the drives are not enabled (send enable first)");
        }
        if self.contact_preset_pending {
            return self
                .refuse("the drives are settling after enable; wait for mode home/standing");
        }
        match self.gait.command(cmd) {
            Ok(()) => {
                self.motion = Some(name);
                Ok(())
            }
            Err(e) => self.refuse(gait_refusal(&e)),
        }
    }

    /// Applies an operator command (state checks only: ranges were checked by the server).
    pub fn handle(&mut self, cmd: ControlCommand) -> Result<(), Refusal> {
        match cmd {
            ControlCommand::Enable if self.faults.motion_blocked() || self.pending_link_lost => {
                self.refuse("clear the fault first (reset-fault)")
            }
            ControlCommand::Enable => match self.mode {
                Mode::Disabled => {
                    self.mode = Mode::Enabling { since: self.cycle };
                    self.enablers = [Enabler::new(); AXIS_COUNT];
                    Ok(())
                }
                Mode::Enabled | Mode::Enabling { .. } => Ok(()),
                _ => self.refuse("clear the fault first (reset-fault)"),
            },
            ControlCommand::Disable => match self.mode {
                Mode::Enabled if self.at_rest() => {
                    self.mode = Mode::Disabling;
                    Ok(())
                }
                Mode::Enabled => self.refuse("the robot is moving; stop it first"),
                Mode::Disabled | Mode::Disabling => Ok(()),
                Mode::Enabling { .. } | Mode::Fault | Mode::EStop => {
                    self.mode = Mode::Disabling;
                    Ok(())
                }
            },
            ControlCommand::Home | ControlCommand::Sit => {
                self.gait_command(GaitCommand::SitDown, "sit")
            }
            ControlCommand::Stand => self.gait_command(GaitCommand::StandUp, "stand"),
            ControlCommand::Walk {
                steps,
                stride_m,
                heading_rad,
            } => {
                let step_m = stride_m.unwrap_or(self.gait.config().default_step_m);
                self.gait_command(
                    GaitCommand::Walk {
                        steps,
                        step_m,
                        heading_rad,
                    },
                    "walk",
                )
            }
            ControlCommand::Turn { angle_rad } => {
                self.gait_command(GaitCommand::Turn { angle_rad }, "turn")
            }
            ControlCommand::Stop => match self.mode {
                // Stopping never needs anything but the drives enabled: it
                // is accepted even while the link-lost latch blocks motion.
                Mode::Enabled => match self.stop_walk() {
                    Ok(()) => Ok(()),
                    Err(e) => self.refuse(gait_refusal(&e)),
                },
                _ => Ok(()),
            },
            // Both become fault events at the start of this cycle (the
            // loop runs `handle` just before `cycle`), so they are logged.
            ControlCommand::LinkLost => {
                self.pending_link_lost = true;
                Ok(())
            }
            ControlCommand::Estop => {
                self.pending_estop = true;
                self.mode = Mode::EStop;
                Ok(())
            }
            ControlCommand::ResetFault => self.reset_fault(),
            ControlCommand::Calibrate => {
                if self.mode == Mode::Enabled && self.at_rest() {
                    self.estimation.estimator.start_calibration();
                    Ok(())
                } else {
                    self.refuse("calibrate needs the robot enabled and at rest")
                }
            }
        }
    }

    /// Asks for a safe shutdown: finish the motion, then disable.
    pub fn request_shutdown(&mut self) {
        self.deferred_stop = true;
    }

    /// Whether a requested shutdown has reached its safe state.
    pub fn shutdown_done(&self) -> bool {
        self.deferred_stop && self.mode == Mode::Disabled
    }

    /// A fault the fault machine has no event for (forward kinematics,
    /// enable timeout): every axis holds and the gait halts.
    fn raise(&mut self, fault: Fault, rec: &mut CycleRecord) {
        if self.fault.is_none() {
            self.fault = Some(fault);
            rec.push_event(EventRecord {
                leg: fault.location.map_or(0, |l| l + 1),
                kind: fault.cause,
                value: fault.code as f64,
            });
        }
        self.supervisor.hold_all();
        self.place_down = [None; LEG_COUNT];
        self.placed_down = [false; LEG_COUNT];
        self.halt_gait();
        if self.mode != Mode::EStop {
            self.mode = Mode::Fault;
        }
    }

    /// Stops the motion in progress for a fault: the gait halts (a gait at
    /// rest stays as it is).
    fn halt_gait(&mut self) {
        if self.gait.halt_external() {
            self.motion = None;
            self.gait_state = self.gait.state();
        }
    }

    /// A walk or turn in progress finishes its step into full stance and
    /// stops; at rest there is nothing to stop.
    fn stop_walk(&mut self) -> Result<(), GaitError> {
        if matches!(self.gait_state, GaitState::Walking | GaitState::Turning) {
            self.gait.command(GaitCommand::Stop)?;
            self.motion = Some("stop");
        }
        Ok(())
    }

    /// Latches `ev` in the fault machine (with the legs' current phases),
    /// logs it, and applies the combined reactions: mode, held axes, legs
    /// to put down, gait halt or stop (docs/safety.md section 2).
    fn on_fault(&mut self, ev: FaultEvent, rec: &mut CycleRecord) {
        let classes = self.phases.map(|p| {
            if p.is_swinging() {
                LegPhaseClass::Swing
            } else {
                LegPhaseClass::Stance
            }
        });
        self.faults.on_event(ev, &classes, self.cycle);
        rec.push_event(ev.event());
        if self.fault.is_none() {
            self.fault = Some(Fault {
                code: ev.code(),
                cause: ev.name(),
                location: match ev {
                    FaultEvent::DriveFault { axis, .. } | FaultEvent::DriveDisabled { axis } => {
                        Some(axis)
                    }
                    FaultEvent::Violation(v) => Some(match v.site {
                        octopus_safety::ViolationSite::Axis(a) => a,
                        octopus_safety::ViolationSite::Leg(l) => l,
                    }),
                    _ => None,
                },
            });
        }
        let r = *self.faults.reactions();
        match self.faults.state() {
            FaultState::EStop => self.mode = Mode::EStop,
            FaultState::Fault if self.mode != Mode::EStop => self.mode = Mode::Fault,
            _ => {}
        }
        if r.gait == GaitReaction::FinishStepThenStop {
            self.link_stop_pending = true;
        }
        if r.gait == GaitReaction::Halt {
            self.halt_gait();
        }
        self.supervisor.hold_axes(&r.held_axes());
        for leg in 0..LEG_COUNT {
            if r.legs[leg] != LegReaction::PlaceDown {
                self.place_down[leg] = None;
            } else if self.place_down[leg].is_none()
                && !self.placed_down[leg]
                && self.phases[leg].is_swinging()
            {
                self.place_down[leg] = Some(self.feet_target_m[leg]);
            }
        }
    }

    /// The operator's `reset-fault`: refused while a cause is still there
    /// (naming it); otherwise clears the latch and re-enables the drives
    /// from where they are (a link-lost latch alone only unblocks motion).
    fn reset_fault(&mut self) -> Result<(), Refusal> {
        // A drive still in fault is found by the enable sequence, which
        // pulses fault reset first and names the drive if it stays faulted.
        let now = Conditions {
            drive_fault: [false; AXIS_COUNT],
            bus_ok: self.bus_ok,
            timing_ok: self.overruns.within_budget(),
            estop_released: true,
            // The server accepts reset-fault only from the lease holder.
            operator_present: true,
        };
        if let Err(e) = self.faults.reset(&now) {
            return self.refuse(match e {
                ResetRefused::BusStillFailing => "the drive bus is still failing",
                ResetRefused::TimingStillBad => "the control loop still overruns its budget",
                ResetRefused::EStopEngaged => "the emergency stop is still engaged",
                ResetRefused::NoOperator => "no operator holds the motion lease",
                ResetRefused::DriveStillFaulted { .. } => "a drive still reports a fault",
            });
        }
        self.fault = None;
        self.pending_link_lost = false;
        self.link_stop_pending = false;
        self.place_down = [None; LEG_COUNT];
        self.placed_down = [false; LEG_COUNT];
        if matches!(self.mode, Mode::Fault | Mode::EStop) {
            self.pending_estop = false;
            self.supervisor.release();
            self.enablers = [Enabler::new(); AXIS_COUNT];
            self.mode = Mode::Enabling { since: self.cycle };
        }
        Ok(())
    }

    /// Sets the overrun budget (missed periods; see [`OVERRUN_BUDGET`]).
    pub fn set_overrun_budget(&mut self, budget: u32) {
        self.overruns = OverrunMonitor::new(budget, OVERRUN_LEAK_CYCLES);
    }

    /// Tells the controller how many whole periods the loop woke late
    /// before the coming cycle (0 normally); feeds the overrun budget.
    pub fn note_timing(&mut self, missed_periods: u64) {
        self.missed_periods = missed_periods;
    }

    /// Runs one cycle: `feedback` just read (or the bus error), `out` the
    /// commands to send next, `rec` the cycle's record (filled here).
    pub fn cycle(
        &mut self,
        feedback: &BusFeedback,
        bus: Result<(), &BusError>,
        out: &mut [DriveCommand; AXIS_COUNT],
        rec: &mut CycleRecord,
    ) {
        rec.cycle = self.cycle;
        rec.time_s = self.cycle as f64 * self.dt_s;
        self.bus_ok = bus.is_ok();
        if let Some(ev) = self.bus_monitor.cycle(self.bus_ok) {
            self.on_fault(ev, rec);
        }
        let missed = self.missed_periods.min(u32::MAX as u64) as u32;
        self.missed_periods = 0;
        if let Some(ev) = self.overruns.cycle_missed(missed) {
            self.on_fault(ev, rec);
        }
        if self.pending_estop {
            self.pending_estop = false;
            self.on_fault(FaultEvent::EStop, rec);
        }
        if self.pending_link_lost {
            self.pending_link_lost = false;
            self.on_fault(FaultEvent::LinkLost, rec);
        }
        // 1. Feedback and drive faults.
        let mut lengths = [Vec3::zeros(); LEG_COUNT];
        for (ax, fb) in feedback.axes.iter().enumerate() {
            lengths[ax / 3][ax % 3] = fb.position_m;
            rec.position_m[ax] = fb.position_m;
            rec.velocity_m_s[ax] = fb.velocity_m_s;
            rec.current_a[ax] = fb.current_a;
            rec.status_word[ax] = fb.status_word.0;
            let st = fb.status_word.state();
            let faulted = matches!(st, Cia402State::Fault | Cia402State::FaultReactionActive);
            // A drive that faults while it should be following is an event
            // (once, on the edge); in the enable sequence the enabler resets it.
            if faulted
                && !self.drive_faulted[ax]
                && matches!(self.mode, Mode::Enabled | Mode::Fault)
            {
                self.on_fault(
                    FaultEvent::DriveFault {
                        axis: ax as u8,
                        error_code: fb.error_code,
                    },
                    rec,
                );
            }
            self.drive_faulted[ax] = faulted;
            // A drive that should follow but is no longer in Operation
            // Enabled (switched off, quick-stopped by itself, or powered
            // down by a bus re-initialisation) does not follow its targets:
            // an event like a fault. Only on fresh feedback.
            let off = !faulted && st != Cia402State::OperationEnabled;
            if off && self.bus_ok && self.mode == Mode::Enabled && !self.drive_off[ax] {
                self.on_fault(FaultEvent::DriveDisabled { axis: ax as u8 }, rec);
            }
            self.drive_off[ax] = off;
        }
        // 2. Forward kinematics of the measured lengths.
        let fk_ok = match self.body.forward(&lengths, self.seeds.as_ref()) {
            Ok((sols, feet)) => {
                self.seeds = Some(sols.map(|s| s.seed));
                self.feet_m = feet;
                true
            }
            Err(e) => {
                let leg = match e {
                    octopus_kinematics::BodyKinematicsError::Forward { leg, .. } => leg as u8 - 1,
                    _ => 0,
                };
                if self.mode == Mode::Enabled {
                    self.raise(
                        Fault {
                            code: 30,
                            cause: "forward_kinematics_failed",
                            location: Some(leg),
                        },
                        rec,
                    );
                }
                false
            }
        };
        // 3. Force estimate and contact detection.
        self.est_input.fill_from_bus(feedback);
        let mut flags = [ContactFlags::default(); LEG_COUNT];
        if let Ok((est, events)) = self.estimation.update(&self.est_input) {
            for (i, l) in est.legs.iter().enumerate() {
                rec.foot_force_n[i] = l.force_body_n.into();
                self.force_y_n[i] = l.force_body_n.y;
            }
            let a = self.attitude.update(est);
            rec.attitude = AttitudeRecord {
                rpy_rad: [
                    a.attitude.roll_rad,
                    a.attitude.pitch_rad,
                    a.attitude.yaw_rad,
                ],
                terrain_rp_rad: [a.terrain.roll_rad, a.terrain.pitch_rad],
                height_above_support_m: a.height_above_support_m,
                stance_mask: a.stance_mask,
                flags: a.force_valid as u8 | (a.support_valid as u8) << 1,
            };
            for ev in events.iter() {
                rec.push_event(EventRecord {
                    leg: ev.leg as u8 + 1,
                    kind: match ev.kind {
                        ContactEventKind::Touchdown => "touchdown",
                        ContactEventKind::LiftOff => "lift_off",
                        ContactEventKind::Obstacle => "obstacle",
                        ContactEventKind::ObstacleCleared => "obstacle_cleared",
                    },
                    value: 0.0,
                });
            }
        }
        for (i, f) in flags.iter_mut().enumerate() {
            let s = self.estimation.detector.state(i);
            f.ground = s.touchdown;
            f.obstacle = s.obstacle;
            rec.contact[i] = s.touchdown as u8 | (s.obstacle as u8) << 1;
        }
        // 4. Mode logic and targets.
        if !self.have_targets {
            for ax in 0..AXIS_COUNT {
                self.targets_m[ax] = feedback.axes[ax].position_m;
            }
            self.have_targets = true;
        }
        let mut control = ControlWord::DISABLE_VOLTAGE;
        let mut per_axis_cw: Option<[ControlWord; AXIS_COUNT]> = None;
        let mut desired = self.targets_m;
        let mut ik_failed = [false; LEG_COUNT];
        match self.mode {
            Mode::Disabled => {
                // Follow the measured lengths so enabling starts without a jump.
                desired = measured(feedback);
                self.targets_m = desired;
            }
            Mode::Enabling { since } => {
                let mut cws = [ControlWord::DISABLE_VOLTAGE; AXIS_COUNT];
                let mut all = true;
                for ax in 0..AXIS_COUNT {
                    let s = self.enablers[ax].step(feedback.axes[ax].status_word);
                    cws[ax] = s.control_word;
                    all &= s.enabled;
                    if !s.enabled {
                        // Hold where the drive is while it powers up.
                        desired[ax] = feedback.axes[ax].position_m;
                    }
                }
                per_axis_cw = Some(cws);
                if all {
                    self.mode = Mode::Enabled;
                    self.gait_state = self.gait.state();
                    self.enabled_at = self.cycle;
                    self.reseed_pending = true;
                    self.contact_preset_pending = true;
                    rec.push_event(EventRecord {
                        leg: 0,
                        kind: "enabled",
                        value: 0.0,
                    });
                } else if self.cycle - since > ENABLE_TIMEOUT_CYCLES {
                    let stuck = (0..AXIS_COUNT)
                        .find(|&ax| {
                            feedback.axes[ax].status_word.state() != Cia402State::OperationEnabled
                        })
                        .unwrap_or(0);
                    self.mode = Mode::Fault;
                    self.fault = Some(Fault {
                        code: 11,
                        cause: "enable_timeout",
                        location: Some(stuck as u8),
                    });
                    rec.push_event(EventRecord {
                        leg: (stuck / 3) as u8 + 1,
                        kind: "enable_timeout",
                        value: stuck as f64,
                    });
                }
            }
            Mode::Enabled => {
                control = ControlWord::ENABLE_OPERATION;
                if self.contact_preset_pending && self.cycle >= self.enabled_at + SETTLE_CYCLES {
                    // No IMU and no foot sensors: the robot is taken to rest on
                    // the feet that carry load (the paper's start assumption).
                    // A foot above the touchdown release threshold starts in
                    // contact, without an event.
                    self.contact_preset_pending = false;
                    let off = self.estimation.estimator.config().contact.touchdown_off_n;
                    for leg in 0..LEG_COUNT {
                        if self.force_y_n[leg] > off {
                            let mut st = self.estimation.detector.state(leg);
                            st.touchdown = true;
                            self.estimation.detector.set_state(leg, st);
                        }
                    }
                    rec.push_event(EventRecord {
                        leg: 0,
                        kind: "contact_preset",
                        value: 0.0,
                    });
                }
                if self.deferred_stop {
                    match self.gait_state {
                        GaitState::Walking | GaitState::Turning => {
                            let _ = self.gait.command(GaitCommand::Stop);
                        }
                        _ => {
                            if self.at_rest() {
                                self.mode = Mode::Disabling;
                            }
                        }
                    }
                }
                if self.link_stop_pending {
                    // Operator gone: finish the step into full stance, stop.
                    self.link_stop_pending = false;
                    let _ = self.stop_walk();
                }
                if self.reseed_pending && fk_ok {
                    // The drives may have moved while held, quick-stopped or
                    // off: the gait goes on from where the feet are.
                    self.reseed_pending = false;
                    let _ = self.gait.reseed(&self.feet_m);
                }
                if fk_ok {
                    let inputs = GaitInputs {
                        dt_s: self.dt_s,
                        legs: std::array::from_fn(|i| LegInput {
                            foot_m: self.feet_m[i],
                            ground_contact: flags[i].ground,
                            obstacle_contact: flags[i].obstacle,
                        }),
                    };
                    let g = self.gait.step(&inputs);
                    self.gait_state = g.state;
                    self.steps_done = g.steps_done;
                    self.gait_halt = g.last_fault;
                    for (i, l) in g.legs.iter().enumerate() {
                        // The obstacle pushes a swinging foot back against its
                        // horizontal motion: aim the detector at that direction.
                        let mut v = l.target_m - self.feet_target_m[i];
                        v.y = 0.0;
                        if l.phase == LegPhase::Forward && v.norm() > 1e-7 {
                            let _ = self.estimation.detector.set_obstacle_direction(i, -v);
                        }
                        self.feet_target_m[i] = l.target_m;
                        self.phases[i] = l.phase;
                        if let Some(ev) = l.event {
                            rec.push_event(leg_event(i, &ev));
                        }
                    }
                    if let Some(ev) = g.event {
                        rec.push_event(gait_event(&ev));
                        if matches!(ev, GaitEvent::CommandDone | GaitEvent::Aborted(_)) {
                            self.motion = None;
                        }
                    }
                    for leg in 0..LEG_COUNT {
                        let p_leg = self.body.mounting(leg).to_leg(&self.feet_target_m[leg]);
                        match self.body.leg(leg).inverse(&p_leg) {
                            Ok(sol) => {
                                for a in 0..3 {
                                    desired[leg * 3 + a] = sol.lengths_m[a];
                                }
                            }
                            // The supervisor holds the robot and names the leg.
                            Err(_) => ik_failed[leg] = true,
                        }
                    }
                }
            }
            Mode::Disabling => {
                control = ControlWord::DISABLE_VOLTAGE;
                let all_off = feedback
                    .axes
                    .iter()
                    .all(|a| !a.status_word.state().power_stage_on());
                if all_off {
                    self.mode = Mode::Disabled;
                    self.motion = None;
                    rec.push_event(EventRecord {
                        leg: 0,
                        kind: "disabled",
                        value: 0.0,
                    });
                }
            }
            Mode::Fault => {
                // Per drive, the fault machine's reaction: held axes keep
                // their last target (the supervisor brings them to rest), a
                // quick-stopped drive ramps down on its own, a disabled one
                // brakes; a faulted drive is in its own fault reaction.
                let reactions = *self.faults.reactions();
                per_axis_cw = Some(std::array::from_fn(|ax| match reactions.drives[ax] {
                    DriveReaction::Run | DriveReaction::Hold => {
                        if feedback.axes[ax].status_word.state().power_stage_on() {
                            ControlWord::ENABLE_OPERATION
                        } else {
                            ControlWord::DISABLE_VOLTAGE
                        }
                    }
                    DriveReaction::QuickStop => ControlWord::QUICK_STOP,
                    DriveReaction::Disable => ControlWord::DISABLE_VOLTAGE,
                }));
                self.place_down_step(&flags, &mut desired, rec);
                if self.deferred_stop {
                    self.mode = Mode::Disabling;
                }
            }
            Mode::EStop => {
                control = ControlWord::QUICK_STOP;
                desired = measured(feedback);
                if self.deferred_stop {
                    self.mode = Mode::Disabling;
                }
            }
        }
        // 5. The safety supervisor: with the drives powered every target goes
        // through it (stroke window, speed and acceleration shaping, jumps,
        // following error, current, foot force, IK failure); a hold or stop
        // rule latches, holds every axis and faults the controller.
        if !self.bus_ok {
            // The feedback is the last good reading again.
            self.supervisor.feedback_stale();
        }
        if matches!(self.mode, Mode::Enabled | Mode::Fault) {
            let forces: [Vec3; LEG_COUNT] = rec.foot_force_n.map(Vec3::from);
            let sup = *self.supervisor.check(&octopus_safety::SupervisorInput {
                desired_m: &desired,
                feedback,
                foot_force_n: &forces,
                ik_failed,
            });
            desired = sup.targets_m;
            // Limit rules only shape; hold and stop rules are fault events
            // (the supervisor has already latched its hold).
            for v in sup.violations() {
                if v.rule.reaction() == octopus_safety::Reaction::Limit {
                    rec.push_event(v.event());
                } else {
                    self.on_fault(FaultEvent::Violation(*v), rec);
                }
            }
        } else {
            self.supervisor.track(&measured(feedback));
        }
        // Defence in depth: whatever happened above, the stroke margin holds.
        for ax in 0..AXIS_COUNT {
            let (lo, hi) = self.strokes[ax];
            let mut t = desired[ax];
            if !t.is_finite() {
                t = feedback.axes[ax].position_m;
            }
            if !t.is_finite() {
                t = self.targets_m[ax];
            }
            let limited = t.clamp(lo, hi);
            self.targets_m[ax] = limited;
            out[ax] = DriveCommand {
                target_position_m: limited,
                control_word: per_axis_cw.map_or(control, |c| c[ax]),
                mode: OperationMode::CyclicSyncPosition,
            };
            rec.target_position_m[ax] = limited;
        }
        for i in 0..LEG_COUNT {
            rec.foot_position_m[i] = self.feet_m[i].into();
            rec.foot_target_m[i] = self.feet_target_m[i].into();
            rec.leg_phase[i] = phase_code(self.phases[i]);
        }
        rec.mode = self.mode.code();
        rec.fault = self.fault.map_or(0, |f| f.code);
        self.cycle += 1;
    }

    /// Lowers each leg being put down after a fault straight down (B −y) at
    /// [`PLACE_DOWN_SPEED_M_S`] until its detector reports touchdown or the
    /// foot reaches the bottom of its workspace; then the leg holds.
    fn place_down_step(
        &mut self,
        flags: &[ContactFlags; LEG_COUNT],
        desired: &mut [f64; AXIS_COUNT],
        rec: &mut CycleRecord,
    ) {
        for leg in 0..LEG_COUNT {
            let Some(mut foot) = self.place_down[leg] else {
                continue;
            };
            let mut done = flags[leg].ground.then_some("placed_down");
            if done.is_none() {
                foot.y -= PLACE_DOWN_SPEED_M_S * self.dt_s;
                match self
                    .gait
                    .workspace()
                    .lengths(leg, &foot, octopus_gait::HeightLimit::Ignored)
                {
                    Some(l) => {
                        for a in 0..3 {
                            desired[leg * 3 + a] = l[a];
                        }
                        self.feet_target_m[leg] = foot;
                        self.place_down[leg] = Some(foot);
                    }
                    None => done = Some("place_down_no_ground"),
                }
            }
            if let Some(kind) = done {
                self.place_down[leg] = None;
                self.placed_down[leg] = kind == "placed_down";
                let mut mask = [false; AXIS_COUNT];
                mask[leg * 3..leg * 3 + 3].fill(true);
                self.supervisor.hold_axes(&mask);
                rec.push_event(EventRecord {
                    leg: leg as u8 + 1,
                    kind,
                    value: foot.y,
                });
            }
        }
    }

    /// Applies a stored calibration (before the loop starts); refuses one
    /// taken with another description or estimator configuration.
    pub fn apply_calibration(
        &mut self,
        cal: octopus_estimation::Calibration,
    ) -> Result<(), octopus_estimation::CalibrationError> {
        self.estimation.estimator.apply_calibration(cal)
    }

    /// The identifier a calibration must carry to be applied here.
    pub fn calibration_config_id(&self) -> &str {
        self.estimation.estimator.config_id()
    }

    fn calibration_info(&self) -> CalibrationInfo {
        use octopus_estimation::CalibrationStatus as S;
        let est = &self.estimation.estimator;
        match (est.calibration_status(), est.calibration()) {
            (S::Capturing { captured, target }, _) => CalibrationInfo::Capturing {
                captured: *captured,
                target: *target,
            },
            (S::Failed(_), _) => CalibrationInfo::Failed,
            (_, Some(c)) => CalibrationInfo::Applied {
                cycles: c.cycles,
                bias_actuator_n: c.bias_actuator_n,
            },
            _ => CalibrationInfo::None,
        }
    }

    /// Each leg's phase for operators: while faulted, a leg that was
    /// swinging is shown as held, as placing down while it is lowered, and
    /// as placed down once it stands on the ground.
    fn leg_names(&self) -> [&'static str; LEG_COUNT] {
        std::array::from_fn(|i| {
            let p = self.phases[i];
            if !matches!(self.mode, Mode::Fault | Mode::EStop) || !p.is_swinging() {
                phase_name(p)
            } else if self.place_down[i].is_some() {
                "placing-down"
            } else if self.placed_down[i] {
                "placed-down"
            } else {
                "held"
            }
        })
    }

    /// The latest body attitude and support estimate.
    pub fn attitude(&self) -> &AttitudeEstimate {
        self.attitude.estimate()
    }

    /// The state for operators.
    pub fn snapshot(&self, body_position_m: Option<[f64; 3]>) -> Snapshot {
        Snapshot {
            cycle: self.cycle,
            time_s: self.cycle as f64 * self.dt_s,
            mode: self.mode_name(),
            legs: self.leg_names(),
            motion: self.motion,
            fault: self.fault.map(|f| f.cause),
            fault_where: self.fault.and_then(|f| f.location),
            steps_done: self.steps_done,
            gait_halt: self.gait_halt,
            force_y_n: self.force_y_n,
            calibration: self.calibration_info(),
            body_position_m,
            finished: false,
        }
    }
}

/// The measured actuator lengths.
fn measured(feedback: &BusFeedback) -> [f64; AXIS_COUNT] {
    feedback.axes.map(|a| a.position_m)
}

fn gait_refusal(e: &GaitError) -> &'static str {
    match e {
        GaitError::WrongState { .. } => "the gait cannot do that in its current state",
        GaitError::NotFinite { .. } => "a parameter is not a finite number",
        GaitError::ZeroSteps => "walk needs at least one step",
        GaitError::StepNotPositive { .. } => "the stride must be positive",
        GaitError::ZeroAngle => "the turn angle must not be zero",
        GaitError::OutOfWorkspace { .. } => {
            "the motion would take a foot out of its workspace (try a shorter stride)"
        }
        GaitError::Unstable { .. } => "the support polygon would not hold the centre of mass",
        GaitError::Config(_) => "the gait configuration is invalid",
    }
}

fn leg_event(i: usize, ev: &LegEvent) -> EventRecord {
    let (kind, value) = match ev {
        LegEvent::LiftOff => ("gait_lift_off", 0.0),
        LegEvent::Touchdown { foot_m } => ("gait_touchdown", foot_m.y),
        LegEvent::Blocked { retry, .. } => ("blocked_retry", *retry as f64),
        LegEvent::RaiseRequested { raise_m } => ("raise_requested", *raise_m),
        LegEvent::GaveUp(_) => ("obstacle_too_high", 0.0),
        LegEvent::Halted(_) => ("leg_halted", 0.0),
    };
    EventRecord {
        leg: i as u8 + 1,
        kind,
        value,
    }
}

fn gait_event(ev: &GaitEvent) -> EventRecord {
    let (kind, value) = match ev {
        GaitEvent::SwingStarted { tripod } => ("swing_started", *tripod as f64),
        GaitEvent::StepDone { steps } => ("step_done", *steps as f64),
        GaitEvent::BodyRaised { raise_m } => ("body_raised", *raise_m),
        GaitEvent::CommandDone => ("command_done", 0.0),
        GaitEvent::Aborted(_) => ("motion_aborted", 0.0),
        GaitEvent::Halted(_) => ("gait_halted", 0.0),
    };
    EventRecord {
        leg: 0,
        kind,
        value,
    }
}
