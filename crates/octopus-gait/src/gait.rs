//! The tripod coordinator and the motion commands (paper Fig. 8).
//!
//! A step: one tripod swings (each leg adapts on its own, so they may finish
//! at different times) while the other stands still; when every swinging leg
//! has touched down, the body moves with all six feet on the ground (every
//! stance foot moves backward in B together, rigidly); then the other tripod
//! swings. The body height follows the terrain during the body move (the
//! highest stance foot returns to the standing height) and, when a blocked
//! foot is at its height limit, the supporting legs raise the body.

use nalgebra::Rotation3;
use octopus_kinematics::{LEG_COUNT, Vec3};
use octopus_robot::{RobotDescription, Side};

use crate::config::{ConfigError, GaitConfig};
use crate::leg::{ContactFlags, HaltReason, LegEvent, LegMachine, LegPhase};
use crate::support::{SupportReport, support_margin_m};
use crate::sync_move::{MoveKind, SyncMove};
use crate::workspace::{HeightLimit, Workspace};

/// Bisection steps when shrinking a body height change to what the
/// workspace allows.
const HEIGHT_BISECTIONS: u32 = 8;
/// Candidate body heights tried between the preferred and the lowest.
const HEIGHT_SAMPLES: u32 = 10;
/// A body raise below this is none (m).
const MIN_RAISE_M: f64 = 1e-3;

/// A motion command from the operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GaitCommand {
    /// From home (all actuators at minimum stroke) move every foot down to
    /// the standing footprint at the standing height.
    StandUp,
    /// From standing (or after a halt) move every foot back to home.
    SitDown,
    /// Walk `steps` steps, the body advancing `step_m` per step in the
    /// horizontal direction `heading_rad` (0 forward (−z), +π/2 left (−x),
    /// −π/2 right, π backward), then bring the trailing tripod back to the
    /// footprint. Each swinging foot travels up to 2·`step_m`.
    Walk {
        /// Number of steps (body advances), ≥ 1.
        steps: u32,
        /// Body advance per step (m), > 0.
        step_m: f64,
        /// Direction in the horizontal plane (rad), counter-clockwise seen from above.
        heading_rad: f64,
    },
    /// Turn in place by `angle_rad` (positive left, counter-clockwise seen
    /// from above), in steps of at most `max_turn_step_rad`.
    Turn {
        /// Total angle (rad), non-zero.
        angle_rad: f64,
    },
    /// Finish the current step, bring the trailing tripod to the footprint
    /// and stand on all six legs.
    Stop,
}

impl GaitCommand {
    fn name(&self) -> &'static str {
        match self {
            GaitCommand::StandUp => "stand up",
            GaitCommand::SitDown => "sit down",
            GaitCommand::Walk { .. } => "walk",
            GaitCommand::Turn { .. } => "turn",
            GaitCommand::Stop => "stop",
        }
    }
}

/// What the gait as a whole is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GaitState {
    /// At home (sitting); targets follow the measured feet.
    Home,
    /// Moving from home to the standing pose.
    StandingUp,
    /// Standing on all six legs.
    Standing,
    /// Executing a walk.
    Walking,
    /// Executing an in-place turn.
    Turning,
    /// Moving from standing to home.
    SittingDown,
    /// Stopped by a fault; every foot holds. Only `SitDown` is accepted.
    Halted,
}

/// Why a command was refused. The robot does not move.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GaitError {
    /// The command is not allowed in the current state.
    #[error("cannot {command} while {state:?}")]
    WrongState {
        /// The command.
        command: &'static str,
        /// The gait's state.
        state: GaitState,
    },
    /// A parameter is NaN or infinite.
    #[error("{command}: {param} must be a finite number (got {value})")]
    NotFinite {
        /// The command.
        command: &'static str,
        /// The parameter.
        param: &'static str,
        /// The value given.
        value: f64,
    },
    /// Walk with zero steps.
    #[error("walk: steps must be at least 1")]
    ZeroSteps,
    /// Walk with a step length that is not positive.
    #[error("walk: step_m must be greater than 0 (got {step_m} m)")]
    StepNotPositive {
        /// The value given (m).
        step_m: f64,
    },
    /// Turn by zero.
    #[error("turn: angle_rad must not be zero")]
    ZeroAngle,
    /// The motion would take a foot out of its workspace.
    #[error(
        "{command}: leg {leg} would leave its workspace (strokes with margin, height limit); the longest step possible in this direction is {max_step_m:.3} m"
    )]
    OutOfWorkspace {
        /// The command.
        command: &'static str,
        /// Leg number 1–6.
        leg: u8,
        /// Longest step (or turn step, rad) admissible with these settings.
        max_step_m: f64,
    },
    /// The support polygon would not hold the centre of mass.
    #[error("{command}: support margin {margin_m:.3} m below the required {required_m:.3} m")]
    Unstable {
        /// The command.
        command: &'static str,
        /// Worst margin (m).
        margin_m: f64,
        /// Required margin (m).
        required_m: f64,
    },
    /// The gait configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Measured state of one leg for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegInput {
    /// Foot position in B from the forward kinematics of measured lengths (m).
    pub foot_m: Vec3,
    /// Touchdown detected (force along body y over threshold, with hysteresis).
    pub ground_contact: bool,
    /// Obstacle detected (force along body z over threshold, with hysteresis).
    pub obstacle_contact: bool,
}

/// Everything the gait needs for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitInputs {
    /// Time since the previous cycle (s), in (0, 1).
    pub dt_s: f64,
    /// Legs 1–6.
    pub legs: [LegInput; LEG_COUNT],
}

/// The gait's decision for one leg this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegOutput {
    /// Foot target in B (m); always inside the workspace.
    pub target_m: Vec3,
    /// What the leg is doing.
    pub phase: LegPhase,
    /// Back-offs in the current swing.
    pub retries: u8,
    /// Unit horizontal direction of the swing (B), zero when not swinging.
    /// The paper detects obstacles by the force along body z because it walks
    /// forward; for sideways steps and turns the detector should watch the
    /// force opposing this direction instead.
    pub swing_dir: Vec3,
    /// What happened to the leg this cycle, if anything.
    pub event: Option<LegEvent>,
}

/// Something that happened to the gait this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GaitEvent {
    /// A tripod began to swing.
    SwingStarted {
        /// Tripod 0 or 1 (index into `RobotDescription::tripods`).
        tripod: usize,
    },
    /// A step's body move finished.
    StepDone {
        /// Steps done in this command.
        steps: u32,
    },
    /// The supporting legs raised the body for a blocked foot.
    BodyRaised {
        /// Height (m).
        raise_m: f64,
    },
    /// The command finished; the robot stands (or sits).
    CommandDone,
    /// A walk or turn ended early, safely standing on six legs.
    Aborted(HaltReason),
    /// The gait halted; every foot holds.
    Halted(HaltReason),
}

/// The gait's output for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitOutputs {
    /// Legs 1–6.
    pub legs: [LegOutput; LEG_COUNT],
    /// The gait's state after this cycle.
    pub state: GaitState,
    /// Support of this cycle (checked every cycle).
    pub support: SupportReport,
    /// What happened this cycle, if anything.
    pub event: Option<GaitEvent>,
    /// Body advances done in the current (or last) command.
    pub steps_done: u32,
    /// The reason of the last abort or halt, kept until the next command.
    pub last_fault: Option<HaltReason>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion {
    /// Body translation per step in B (y = 0).
    t: Vec3,
    /// Body turn per step about y (rad).
    yaw_rad: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum WalkPhase {
    StartSwing,
    Swing,
    Raise(SyncMove),
    BodyMove(SyncMove),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Walk {
    motion: Motion,
    steps: u32,
    group: usize,
    phase: WalkPhase,
    stop: bool,
    closing: bool,
    abort: Option<HaltReason>,
}

/// Goals of whole-robot moves still to come (at most two), in order.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GoalQueue {
    goals: [[Vec3; LEG_COUNT]; 2],
    len: usize,
    next: usize,
}

impl GoalQueue {
    fn new(goals: &[[Vec3; LEG_COUNT]; 2]) -> Self {
        GoalQueue {
            goals: *goals,
            len: 2,
            next: 0,
        }
    }

    fn pop(&mut self) -> Option<[Vec3; LEG_COUNT]> {
        (self.next < self.len).then(|| {
            self.next += 1;
            self.goals[self.next - 1]
        })
    }
}

// Variants are kept inline (no Box): mode changes happen inside `step`,
// which must not allocate.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Home,
    /// A whole-robot move and the goals of the moves queued after it.
    Sync(GaitState, SyncMove, GoalQueue),
    Standing,
    Walk(GaitState, Walk),
    Halted(HaltReason),
}

/// The adaptive tripod gait. Build once, then call [`Gait::step`] every cycle.
#[derive(Debug, Clone)]
pub struct Gait {
    cfg: GaitConfig,
    ws: Workspace,
    sides: [Side; LEG_COUNT],
    tripods: [[usize; 3]; 2],
    legs: [LegMachine; LEG_COUNT],
    mode: Mode,
    steps_done: u32,
    last_fault: Option<HaltReason>,
    event: Option<GaitEvent>,
    leg_events: [Option<LegEvent>; LEG_COUNT],
    /// How long each supporting foot's touchdown flag has been off (s).
    contact_lost_s: [f64; LEG_COUNT],
}

impl Gait {
    /// A gait for `robot` at home, its targets the home feet until the first
    /// cycle replaces them with the measured feet.
    pub fn new(robot: &RobotDescription, cfg: GaitConfig) -> Result<Self, GaitError> {
        cfg.validate()?;
        let ws = Workspace::new(robot, &cfg);
        let legs = std::array::from_fn(|i| LegMachine::new(i, ws.home_foot_m(i)));
        Ok(Gait {
            sides: robot.legs.each_ref().map(|l| l.side),
            tripods: robot.tripods,
            legs,
            ws,
            cfg,
            mode: Mode::Home,
            steps_done: 0,
            last_fault: None,
            event: None,
            leg_events: [None; LEG_COUNT],
            contact_lost_s: [0.0; LEG_COUNT],
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &GaitConfig {
        &self.cfg
    }

    /// The workspace the gait checks targets against.
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }

    /// The current state.
    pub fn state(&self) -> GaitState {
        match self.mode {
            Mode::Home => GaitState::Home,
            Mode::Sync(s, ..) | Mode::Walk(s, _) => s,
            Mode::Standing => GaitState::Standing,
            Mode::Halted(_) => GaitState::Halted,
        }
    }

    fn targets(&self) -> [Vec3; LEG_COUNT] {
        std::array::from_fn(|i| self.legs[i].target_m())
    }

    fn footprint(&self) -> [Vec3; LEG_COUNT] {
        std::array::from_fn(|i| self.cfg.standing_foot_m(i))
    }

    /// Accepts a command, or refuses it (the robot does not move) with the reason.
    pub fn command(&mut self, cmd: GaitCommand) -> Result<(), GaitError> {
        let name = cmd.name();
        let state = self.state();
        let wrong = || GaitError::WrongState {
            command: name,
            state,
        };
        match cmd {
            GaitCommand::StandUp => {
                if state != GaitState::Home {
                    return Err(wrong());
                }
                // The feet move in the air (the body resting on its belly):
                // down out of the home corner of the workspace, across to
                // the footprint, then straight down to the ground, lifting
                // the body; no foot slides while loaded.
                let start = self.targets();
                let f = self.footprint();
                let y = self.transit_y_m();
                let down: [Vec3; LEG_COUNT] =
                    std::array::from_fn(|i| Vec3::new(start[i].x, y, start[i].z));
                let across: [Vec3; LEG_COUNT] =
                    std::array::from_fn(|i| Vec3::new(f[i].x, y, f[i].z));
                let first = self.sync_move(name, start, down, true)?;
                self.sync_move(name, down, across, false)?;
                self.sync_move(name, across, f, false)?;
                for leg in &mut self.legs {
                    leg.reset();
                }
                self.begin(Mode::Sync(
                    GaitState::StandingUp,
                    first,
                    GoalQueue::new(&[across, f]),
                ));
            }
            GaitCommand::SitDown => {
                if !matches!(state, GaitState::Standing | GaitState::Halted) {
                    return Err(wrong());
                }
                // Standing up backwards: straight up (the body settles on
                // its belly), across in the air, up into home.
                let start = self.targets();
                let home: [Vec3; LEG_COUNT] = std::array::from_fn(|i| self.ws.home_foot_m(i));
                let y = self.transit_y_m();
                let up: [Vec3; LEG_COUNT] =
                    std::array::from_fn(|i| Vec3::new(start[i].x, y, start[i].z));
                let across: [Vec3; LEG_COUNT] =
                    std::array::from_fn(|i| Vec3::new(home[i].x, y, home[i].z));
                let first = self.sync_move(name, start, up, false)?;
                self.sync_move(name, up, across, false)?;
                self.sync_move(name, across, home, true)?;
                for leg in &mut self.legs {
                    leg.hold();
                }
                self.begin(Mode::Sync(
                    GaitState::SittingDown,
                    first,
                    GoalQueue::new(&[across, home]),
                ));
            }
            GaitCommand::Walk {
                steps,
                step_m,
                heading_rad,
            } => {
                if state != GaitState::Standing {
                    return Err(wrong());
                }
                for (param, value) in [("step_m", step_m), ("heading_rad", heading_rad)] {
                    if !value.is_finite() {
                        return Err(GaitError::NotFinite {
                            command: name,
                            param,
                            value,
                        });
                    }
                }
                if steps == 0 {
                    return Err(GaitError::ZeroSteps);
                }
                if step_m <= 0.0 {
                    return Err(GaitError::StepNotPositive { step_m });
                }
                let dir = Vec3::new(-heading_rad.sin(), 0.0, -heading_rad.cos());
                let motion = |s: f64| Motion {
                    t: dir * s,
                    yaw_rad: 0.0,
                };
                self.validate_motion(name, &motion(step_m), |g, s| g.check_motion(&motion(s)))?;
                self.begin_walk(GaitState::Walking, motion(step_m), steps);
            }
            GaitCommand::Turn { angle_rad } => {
                if state != GaitState::Standing {
                    return Err(wrong());
                }
                if !angle_rad.is_finite() {
                    return Err(GaitError::NotFinite {
                        command: name,
                        param: "angle_rad",
                        value: angle_rad,
                    });
                }
                if angle_rad == 0.0 {
                    return Err(GaitError::ZeroAngle);
                }
                let n = (angle_rad.abs() / self.cfg.max_turn_step_rad)
                    .ceil()
                    .max(1.0);
                let motion = |a: f64| Motion {
                    t: Vec3::zeros(),
                    yaw_rad: a,
                };
                let m = motion(angle_rad / n);
                self.validate_motion(name, &m, |g, a| {
                    g.check_motion(&motion(a.copysign(angle_rad)))
                })?;
                self.begin_walk(GaitState::Turning, m, n as u32);
            }
            GaitCommand::Stop => match &mut self.mode {
                Mode::Walk(_, w) => w.stop = true,
                Mode::Standing => {}
                _ => return Err(wrong()),
            },
        }
        Ok(())
    }

    /// Height of the feet's move in the air between home and the footprint
    /// when standing up or sitting down: `transit_drop_m` below the lowest
    /// home foot (the top of the workspace is concave near home, where every
    /// actuator is at its minimum, so the feet must leave that corner first).
    pub fn transit_y_m(&self) -> f64 {
        let lowest = (0..LEG_COUNT)
            .map(|i| self.ws.home_foot_m(i).y)
            .fold(f64::INFINITY, f64::min);
        lowest - self.cfg.transit_drop_m
    }

    /// A linear whole-robot move, checked against the strokes (the height
    /// limit does not apply: home lies above it). Home itself is at the
    /// minimum stroke, so a move from or to it (`near_home`) is checked
    /// against the plain strokes, the others with the margin.
    fn sync_move(
        &self,
        name: &'static str,
        start: [Vec3; LEG_COUNT],
        goal: [Vec3; LEG_COUNT],
        near_home: bool,
    ) -> Result<SyncMove, GaitError> {
        let mv = SyncMove::new(
            start,
            [true; LEG_COUNT],
            MoveKind::Linear(goal),
            &self.cfg.body,
        );
        mv.check(&self.ws, HeightLimit::Ignored, 0.0, near_home)
            .map_err(|leg| GaitError::OutOfWorkspace {
                command: name,
                leg: leg as u8 + 1,
                max_step_m: 0.0,
            })?;
        Ok(mv)
    }

    fn begin(&mut self, mode: Mode) {
        self.mode = mode;
        self.steps_done = 0;
        self.last_fault = None;
    }

    fn begin_walk(&mut self, state: GaitState, motion: Motion, steps: u32) {
        self.begin(Mode::Walk(
            state,
            Walk {
                motion,
                steps,
                group: 0,
                phase: WalkPhase::StartSwing,
                stop: false,
                closing: false,
                abort: None,
            },
        ));
    }

    /// Checks `m`; on failure finds the largest admissible size by bisection
    /// (`check(size)`, sizes from 0 to the requested one) for the message.
    fn validate_motion(
        &self,
        name: &'static str,
        m: &Motion,
        check: impl Fn(&Self, f64) -> Result<(), MotionProblem>,
    ) -> Result<(), GaitError> {
        let size = if m.yaw_rad != 0.0 {
            m.yaw_rad.abs()
        } else {
            m.t.norm()
        };
        match check(self, size) {
            Ok(()) => Ok(()),
            Err(MotionProblem::Unstable(margin)) => Err(GaitError::Unstable {
                command: name,
                margin_m: margin,
                required_m: self.cfg.min_stability_margin_m,
            }),
            Err(MotionProblem::Leg(leg)) => {
                let (mut lo, mut hi) = (0.0, size);
                for _ in 0..30 {
                    let mid = 0.5 * (lo + hi);
                    if check(self, mid).is_ok() {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                Err(GaitError::OutOfWorkspace {
                    command: name,
                    leg: leg as u8 + 1,
                    max_step_m: lo,
                })
            }
        }
    }

    /// Whether a periodic step with motion `m` keeps every foot in its
    /// workspace on flat ground: trailing and leading footholds, the swing
    /// at lift height between them, the body move, and the support margin.
    fn check_motion(&self, m: &Motion) -> Result<(), MotionProblem> {
        let f = self.footprint();
        let r = Rotation3::from_axis_angle(&Vec3::y_axis(), m.yaw_rad);
        let lead: [Vec3; LEG_COUNT] = std::array::from_fn(|i| r * f[i] + m.t);
        let trail: [Vec3; LEG_COUNT] =
            std::array::from_fn(|i| r.inverse_transform_vector(&(f[i] - m.t)));
        let lift = Vec3::new(0.0, self.cfg.step_lift_m, 0.0);
        let top = self.ws.max_foot_y_m();
        for i in 0..LEG_COUNT {
            let mut lo_t = trail[i] + lift;
            let mut lo_l = lead[i] + lift;
            lo_t.y = lo_t.y.min(top);
            lo_l.y = lo_l.y.min(top);
            for (a, b) in [(trail[i], trail[i]), (lo_t, lo_l), (lead[i], lead[i])] {
                let far = self.ws.farthest_along(i, &a, &b, HeightLimit::Enforced);
                if !self.ws.admits(i, &a, HeightLimit::Enforced) || (far - b).norm() > 1e-9 {
                    return Err(MotionProblem::Leg(i));
                }
            }
        }
        let mv = SyncMove::new(
            lead,
            [true; LEG_COUNT],
            MoveKind::Rigid {
                t: m.t,
                yaw_rad: m.yaw_rad,
            },
            &self.cfg.body,
        );
        mv.check(
            &self.ws,
            HeightLimit::Enforced,
            self.cfg.depth_reserve_m,
            false,
        )
        .map_err(MotionProblem::Leg)?;
        // Support: each tripod alone at the footprint, the other tripod's
        // feet anywhere on their swing (worst of trailing and leading).
        for g in 0..2 {
            for other in [trail, lead] {
                let mut feet = f;
                for &i in &self.tripods[1 - g] {
                    feet[i] = other[i];
                }
                let margin = self.margin_of(&feet, |i| self.tripods[g].contains(&i));
                if margin < self.cfg.min_stability_margin_m {
                    return Err(MotionProblem::Unstable(margin));
                }
            }
        }
        Ok(())
    }

    fn margin_of(&self, feet: &[Vec3; LEG_COUNT], supporting: impl Fn(usize) -> bool) -> f64 {
        self.margin_with_com(feet, &self.ws.com_m(feet), supporting)
    }

    fn margin_with_com(
        &self,
        feet: &[Vec3; LEG_COUNT],
        com: &Vec3,
        supporting: impl Fn(usize) -> bool,
    ) -> f64 {
        let mut pts = [[0.0; 2]; LEG_COUNT];
        let mut n = 0;
        for i in (0..LEG_COUNT).filter(|&i| supporting(i)) {
            pts[n] = [feet[i].x, feet[i].z];
            n += 1;
        }
        support_margin_m(&pts, n, [com.x, com.z])
    }

    fn support(&self) -> SupportReport {
        let feet = self.targets();
        let stance = |i: usize| self.legs[i].phase() == LegPhase::Stance;
        let (mut left, mut right) = (0u8, 0u8);
        for i in (0..LEG_COUNT).filter(|&i| stance(i)) {
            match self.sides[i] {
                Side::Left => left += 1,
                Side::Right => right += 1,
            }
        }
        let com = self.ws.com_m(&feet);
        SupportReport {
            legs: left + right,
            left,
            right,
            margin_m: self.margin_with_com(&feet, &com, stance),
            com_m: com,
        }
    }

    fn halt(&mut self, reason: HaltReason) {
        for leg in &mut self.legs {
            leg.hold();
        }
        self.mode = Mode::Halted(reason);
        self.last_fault = Some(reason);
        self.event = Some(GaitEvent::Halted(reason));
    }

    /// Stops the motion in progress because of a fault outside the gait
    /// (every leg holds; from `Halted` only `SitDown` is accepted). A gait
    /// at home or standing still has nothing to stop and stays as it is.
    /// Returns whether it halted.
    pub fn halt_external(&mut self) -> bool {
        match self.state() {
            GaitState::Home | GaitState::Standing | GaitState::Halted => false,
            _ => {
                self.halt(HaltReason::External);
                true
            }
        }
    }

    /// Re-seeds every leg's target with the measured feet `feet_m` (B, m),
    /// for a gait that is not moving (`Home`, `Standing`, `Halted`): after
    /// the drives were re-enabled their positions may differ from the old
    /// targets (held, quick-stopped, put down), and the next motion must
    /// start where the feet are. Refused while moving.
    pub fn reseed(&mut self, feet_m: &[Vec3; LEG_COUNT]) -> Result<(), GaitError> {
        let state = self.state();
        if !matches!(
            state,
            GaitState::Home | GaitState::Standing | GaitState::Halted
        ) {
            return Err(GaitError::WrongState {
                command: "reseed",
                state,
            });
        }
        for (i, f) in feet_m.iter().enumerate() {
            if !f.iter().all(|c| c.is_finite()) {
                return Err(GaitError::NotFinite {
                    command: "reseed",
                    param: "foot",
                    value: f.x + f.y + f.z,
                });
            }
            self.legs[i].set_target(*f);
        }
        Ok(())
    }

    /// Checks the measured feet against the targets; halts on a fault.
    fn check_inputs(&mut self, inputs: &GaitInputs) -> bool {
        if !(inputs.dt_s.is_finite() && inputs.dt_s > 0.0 && inputs.dt_s < 1.0) {
            self.halt(HaltReason::BadTimeStep { dt_s: inputs.dt_s });
            return false;
        }
        for (i, inp) in inputs.legs.iter().enumerate() {
            let leg = i as u8 + 1;
            if !inp.foot_m.iter().all(|c| c.is_finite()) {
                self.halt(HaltReason::NonFiniteInput { leg });
                return false;
            }
            if self.mode == Mode::Home {
                continue;
            }
            let error_m = (inp.foot_m - self.legs[i].target_m()).norm();
            if error_m > self.cfg.max_tracking_error_m {
                self.halt(HaltReason::TrackingError {
                    leg,
                    error_m,
                    limit_m: self.cfg.max_tracking_error_m,
                });
                return false;
            }
        }
        true
    }

    /// One control cycle: reads the measured feet and contact flags, returns
    /// the foot targets. Never allocates.
    pub fn step(&mut self, inputs: &GaitInputs) -> GaitOutputs {
        self.event = None;
        self.leg_events = [None; LEG_COUNT];
        let halted = matches!(self.mode, Mode::Halted(_));
        if !halted && self.check_inputs(inputs) && self.check_support_flags(inputs) {
            self.advance(inputs);
        }
        self.outputs()
    }

    fn outputs(&self) -> GaitOutputs {
        GaitOutputs {
            legs: std::array::from_fn(|i| LegOutput {
                target_m: self.legs[i].target_m(),
                phase: self.legs[i].phase(),
                retries: self.legs[i].retries(),
                swing_dir: self.legs[i].swing_dir(),
                event: self.leg_events[i],
            }),
            state: self.state(),
            support: self.support(),
            event: self.event,
            steps_done: self.steps_done,
            last_fault: self.last_fault,
        }
    }

    /// Halts when a supporting foot has had no touchdown flag for longer
    /// than the detection latency and the feet that still report contact
    /// no longer hold the robot: fewer than three, all on one side, or the
    /// centre of mass within `min_stability_margin_m` of their polygon's
    /// edge (standing and walking only; the flags are meaningless at home
    /// and while standing up or sitting down).
    ///
    /// On six feet the load split is statically indeterminate: a 270 kg
    /// robot can leave one foot with ~100 N (measured in simulation), near
    /// the detector's lift-off threshold, while five others carry it. That
    /// is not a lost support; lifting the other tripod off it would be,
    /// which [`Gait::supporting_tripod_ready`] refuses.
    fn check_support_flags(&mut self, inputs: &GaitInputs) -> bool {
        if !matches!(self.mode, Mode::Standing | Mode::Walk(..)) {
            self.contact_lost_s = [0.0; LEG_COUNT];
            return true;
        }
        let latency = self.cfg.detection_latency_s;
        let mut first_lost = None;
        for i in 0..LEG_COUNT {
            let supporting = self.legs[i].phase() == LegPhase::Stance;
            if supporting && !inputs.legs[i].ground_contact {
                self.contact_lost_s[i] += inputs.dt_s;
            } else {
                self.contact_lost_s[i] = 0.0;
            }
            if self.contact_lost_s[i] > latency && first_lost.is_none() {
                first_lost = Some(i);
            }
        }
        let Some(lost) = first_lost else {
            return true;
        };
        let carrying = |i: usize| {
            self.legs[i].phase() == LegPhase::Stance && self.contact_lost_s[i] <= latency
        };
        let (mut left, mut right) = (0, 0);
        for i in (0..LEG_COUNT).filter(|&i| carrying(i)) {
            match self.sides[i] {
                Side::Left => left += 1,
                Side::Right => right += 1,
            }
        }
        let feet = self.targets();
        let margin = self.margin_of(&feet, carrying);
        if left >= 1 && right >= 1 && left + right >= 3 && margin >= self.cfg.min_stability_margin_m
        {
            return true;
        }
        self.halt(HaltReason::SupportLost {
            leg: lost as u8 + 1,
        });
        false
    }

    /// Before a tripod lifts, every foot of the other one must report
    /// contact: it is about to carry the robot alone. Waits while a flag is
    /// off for less than the detection latency, then halts.
    fn supporting_tripod_ready(&mut self, group: &[usize; 3], inputs: &GaitInputs) -> bool {
        for i in (0..LEG_COUNT).filter(|i| !group.contains(i)) {
            if !inputs.legs[i].ground_contact {
                if self.contact_lost_s[i] > self.cfg.detection_latency_s {
                    self.halt(HaltReason::SupportLost { leg: i as u8 + 1 });
                }
                return false;
            }
        }
        true
    }

    fn advance(&mut self, inputs: &GaitInputs) {
        let dt = inputs.dt_s;
        match self.mode {
            Mode::Home => {
                for (leg, inp) in self.legs.iter_mut().zip(inputs.legs.iter()) {
                    leg.set_target(inp.foot_m);
                }
            }
            Mode::Standing | Mode::Halted(_) => {}
            Mode::Sync(state, mut mv, mut queue) => {
                let s = mv.advance(dt);
                for i in 0..LEG_COUNT {
                    self.legs[i].set_target(mv.at(i, s));
                }
                let next = if mv.is_done() { queue.pop() } else { None };
                if let Some(goal) = next {
                    let mv = SyncMove::new(
                        self.targets(),
                        [true; LEG_COUNT],
                        MoveKind::Linear(goal),
                        &self.cfg.body,
                    );
                    self.mode = Mode::Sync(state, mv, queue);
                } else if mv.is_done() {
                    self.mode = if state == GaitState::SittingDown {
                        for leg in &mut self.legs {
                            leg.reset();
                        }
                        Mode::Home
                    } else {
                        Mode::Standing
                    };
                    self.event = Some(GaitEvent::CommandDone);
                } else {
                    self.mode = Mode::Sync(state, mv, queue);
                }
            }
            Mode::Walk(state, mut w) => {
                self.walk_cycle(&mut w, inputs);
                if let Mode::Walk(..) = self.mode {
                    self.mode = Mode::Walk(state, w);
                }
            }
        }
    }

    fn flags(inputs: &GaitInputs, i: usize) -> ContactFlags {
        ContactFlags {
            ground: inputs.legs[i].ground_contact,
            obstacle: inputs.legs[i].obstacle_contact,
        }
    }

    fn walk_cycle(&mut self, w: &mut Walk, inputs: &GaitInputs) {
        let dt = inputs.dt_s;
        let group = self.tripods[w.group];
        match w.phase {
            WalkPhase::StartSwing => {
                if !self.supporting_tripod_ready(&group, inputs) {
                    return;
                }
                let feet = self.targets();
                let margin = self.margin_of(&feet, |i| !group.contains(&i));
                if margin < self.cfg.min_stability_margin_m {
                    self.halt(HaltReason::Unstable {
                        margin_m: margin,
                        required_m: self.cfg.min_stability_margin_m,
                    });
                    return;
                }
                let r = Rotation3::from_axis_angle(&Vec3::y_axis(), w.motion.yaw_rad);
                for &i in &group {
                    let f = self.cfg.standing_foot_m(i);
                    let goal = if w.closing { f } else { r * f + w.motion.t };
                    self.leg_events[i] = Some(self.legs[i].start_swing(goal, &self.ws, &self.cfg));
                }
                self.event = Some(GaitEvent::SwingStarted { tripod: w.group });
                w.phase = WalkPhase::Swing;
            }
            WalkPhase::Swing => {
                for &i in &group {
                    let ev = self.legs[i].step(dt, Self::flags(inputs, i), &self.ws, &self.cfg);
                    if ev.is_some() {
                        self.leg_events[i] = ev;
                    }
                    if let Some(reason) = self.legs[i].aborting() {
                        w.abort.get_or_insert(reason);
                    }
                    if let Some(reason) = self.legs[i].halt() {
                        self.halt(reason);
                        return;
                    }
                }
                self.maybe_raise(w, &group);
                if !matches!(w.phase, WalkPhase::Swing) {
                    return;
                }
                if group
                    .iter()
                    .all(|&i| self.legs[i].phase() == LegPhase::Stance)
                {
                    self.end_swing(w);
                }
            }
            WalkPhase::Raise(mut mv) => {
                let s = mv.advance(dt);
                for i in (0..LEG_COUNT).filter(|&i| mv.mask()[i]) {
                    self.legs[i].set_target(mv.at(i, s));
                }
                if mv.is_done() {
                    for &i in &group {
                        if self.legs[i].phase() == LegPhase::WaitRaise {
                            self.legs[i].resume_after_raise(&self.ws, &self.cfg);
                        }
                    }
                    w.phase = WalkPhase::Swing;
                } else {
                    w.phase = WalkPhase::Raise(mv);
                }
            }
            WalkPhase::BodyMove(mut mv) => {
                let s = mv.advance(dt);
                for i in 0..LEG_COUNT {
                    self.legs[i].set_target(mv.at(i, s));
                }
                if let (true, Some(reason)) = (mv.is_done(), w.abort) {
                    self.mode = Mode::Standing;
                    self.last_fault = Some(reason);
                    self.event = Some(GaitEvent::Aborted(reason));
                } else if mv.is_done() {
                    self.steps_done += 1;
                    self.event = Some(GaitEvent::StepDone {
                        steps: self.steps_done,
                    });
                    if w.stop || self.steps_done >= w.steps {
                        w.closing = true;
                    }
                    w.group = 1 - w.group;
                    w.phase = WalkPhase::StartSwing;
                } else {
                    w.phase = WalkPhase::BodyMove(mv);
                }
            }
        }
    }

    /// Situation C at the height limit: raise the body on the supporting
    /// legs for the legs that wait, or make them give up when it cannot rise.
    fn maybe_raise(&mut self, w: &mut Walk, group: &[usize; 3]) {
        let mut want: f64 = 0.0;
        for &i in group {
            if self.legs[i].phase() == LegPhase::WaitRaise {
                want = want.max(self.legs[i].raise_request_m());
            }
        }
        if want <= 0.0 {
            return;
        }
        let want = want.min(self.cfg.body_raise_m.max(MIN_RAISE_M));
        let mask: [bool; LEG_COUNT] =
            std::array::from_fn(|i| self.legs[i].phase() == LegPhase::Stance);
        let start = self.targets();
        let make = |a: f64| {
            SyncMove::new(
                start,
                mask,
                MoveKind::Rigid {
                    t: Vec3::new(0.0, a, 0.0),
                    yaw_rad: 0.0,
                },
                &self.cfg.body,
            )
        };
        let ok = |a: f64| {
            make(a)
                .check(
                    &self.ws,
                    HeightLimit::Enforced,
                    self.cfg.depth_reserve_m,
                    false,
                )
                .is_ok()
        };
        let raise = if ok(want) {
            want
        } else {
            let (mut lo, mut hi) = (0.0, want);
            for _ in 0..HEIGHT_BISECTIONS {
                let mid = 0.5 * (lo + hi);
                if ok(mid) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            lo
        };
        if raise >= MIN_RAISE_M {
            self.event = Some(GaitEvent::BodyRaised { raise_m: raise });
            w.phase = WalkPhase::Raise(make(raise));
        } else {
            for &i in group {
                if self.legs[i].phase() == LegPhase::WaitRaise {
                    let ev = self.legs[i].give_up(&self.ws, &self.cfg);
                    self.leg_events[i] = Some(ev);
                    if let LegEvent::GaveUp(reason) = ev {
                        w.abort.get_or_insert(reason);
                    }
                }
            }
        }
    }

    /// Every swinging leg is down: finish the command, or plan the body move.
    fn end_swing(&mut self, w: &mut Walk) {
        if w.abort.is_some() {
            // Settle: no step, only the body height back to standing
            // (it may have been raised for the obstacle).
            w.motion = Motion {
                t: Vec3::zeros(),
                yaw_rad: 0.0,
            };
        }
        if w.closing {
            self.mode = Mode::Standing;
            self.event = Some(GaitEvent::CommandDone);
            return;
        }
        let start = self.targets();
        let highest = start.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
        // Preferred: the highest stance foot back at the standing height. If
        // the workspace does not allow that, the change closest to it, down
        // to the highest foot reaching its height limit (the body lowered).
        let dy_best = highest + self.cfg.standing_height_m;
        let dy_low = highest + self.cfg.min_foot_depth_m;
        let make = |lambda: f64| {
            let dy = dy_best + (dy_low - dy_best) * lambda;
            SyncMove::new(
                start,
                [true; LEG_COUNT],
                MoveKind::Rigid {
                    t: w.motion.t + Vec3::new(0.0, dy, 0.0),
                    yaw_rad: w.motion.yaw_rad,
                },
                &self.cfg.body,
            )
        };
        let check = |lambda: f64| {
            make(lambda).check(
                &self.ws,
                HeightLimit::Enforced,
                self.cfg.depth_reserve_m,
                false,
            )
        };
        let mut found = None;
        let mut first_err = 0;
        for k in 0..=HEIGHT_SAMPLES {
            let lambda = f64::from(k) / f64::from(HEIGHT_SAMPLES);
            match check(lambda) {
                Ok(()) => {
                    found = Some(lambda);
                    break;
                }
                Err(leg) if k == 0 => first_err = leg,
                Err(_) => {}
            }
        }
        let Some(mut hi) = found else {
            // Every foot is down: stand where we are and say why.
            let reason = HaltReason::BodyMoveOutOfWorkspace {
                leg: first_err as u8 + 1,
            };
            self.mode = Mode::Standing;
            self.last_fault = Some(reason);
            self.event = Some(GaitEvent::Aborted(reason));
            return;
        };
        if hi > 0.0 {
            let mut lo = hi - 1.0 / f64::from(HEIGHT_SAMPLES);
            for _ in 0..HEIGHT_BISECTIONS {
                let mid = 0.5 * (lo + hi);
                if check(mid).is_ok() {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
        }
        let lambda = hi;
        w.phase = WalkPhase::BodyMove(make(lambda));
    }
}

/// Why a planned motion fails its check.
enum MotionProblem {
    Leg(usize),
    Unstable(f64),
}

#[cfg(test)]
mod tests;
