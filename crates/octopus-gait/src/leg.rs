//! One leg's adaptive swing (paper section 4.2, Fig. 7): a state machine
//! stepped once per cycle that turns contact flags into straight foot moves.
//!
//! - Situation A: up, forward, down until touchdown, then stance.
//! - Situation B: blocked while moving forward: stop, move back and up, try
//!   forward again.
//! - Situation C: B as often as needed, up to the height limit; there the
//!   leg asks the tripod to raise the body, and gives up (lands and reports)
//!   when neither is possible.
//!
//! Contact flags may lag the real contact by the detector's filter delay. A
//! flag is acted on only after it has been seen clear since the move began
//! (or has stayed set longer than the detection latency), so a stale flag
//! from the previous move never ends the next one; on
//! touchdown the target freezes where it is (at most speed × delay past the
//! real contact: 1 mm at 0.05 m/s and 20 ms), which preloads the foot.

use octopus_kinematics::Vec3;

use crate::config::GaitConfig;
use crate::profile::Segment;
use crate::workspace::{HeightLimit, Workspace};

/// Deepest point a descent searches for ground (m below the body plane);
/// the workspace bottom is well above it.
const SEARCH_DEPTH_M: f64 = 2.0;
/// A height gain below this counts as none (m).
const MIN_GAIN_M: f64 = 1e-3;
/// Height step of the search for a forward path's ceiling (m).
const CEILING_STEP_M: f64 = 0.005;
/// Bisections refining that ceiling.
const CEILING_BISECTIONS: u32 = 10;

/// The highest foot height in `[floor_y, from.y]` from which the horizontal
/// move from `from` to `goal` (x, z) stays inside the workspace all the way.
/// Near the top of a leg's workspace (the actuators close to their minimum
/// strokes) the admissible region narrows: a foot lifted to the height limit
/// may not be able to move forward at all, and a swing planned there would
/// come down short of its foothold. `None` when no such height exists.
fn forward_ceiling_y(
    ws: &Workspace,
    leg: usize,
    from: &Vec3,
    goal: &Vec3,
    floor_y: f64,
) -> Option<f64> {
    let ok = |y: f64| {
        let a = Vec3::new(from.x, y, from.z);
        let b = Vec3::new(goal.x, y, goal.z);
        ws.admits(leg, &a, HeightLimit::Enforced)
            && ws.farthest_along(leg, &a, &b, HeightLimit::Enforced) == b
    };
    if ok(from.y) {
        return Some(from.y);
    }
    let mut bad = from.y;
    let mut good = None;
    let mut y = from.y - CEILING_STEP_M;
    while y >= floor_y - 1e-12 {
        if ok(y) {
            good = Some(y);
            break;
        }
        bad = y;
        y -= CEILING_STEP_M;
    }
    let mut good = good?;
    for _ in 0..CEILING_BISECTIONS {
        let mid = 0.5 * (good + bad);
        if ok(mid) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    Some(good)
}

/// What a leg is doing this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LegPhase {
    /// On the ground, carrying the body; its target moves only with the body.
    Stance,
    /// Swing: moving up from the lift-off point.
    Lift,
    /// Swing: moving forward (in the step's direction) at lift height.
    Forward,
    /// Swing: moving down until touchdown.
    Down,
    /// Recovery: moving back and up after being blocked.
    BackOff,
    /// Blocked at its height limit, holding while the tripod raises the body.
    WaitRaise,
    /// Stopped safely after a fault; holds its target.
    Held,
}

impl LegPhase {
    /// Whether the leg is in the air (any swing or recovery phase).
    pub fn is_swinging(self) -> bool {
        !matches!(self, LegPhase::Stance | LegPhase::Held)
    }
}

/// Why the gait stopped a leg or a motion.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum HaltReason {
    /// The obstacle in front of the leg is higher than its workspace and the
    /// body raise allow; the leg landed behind it.
    #[error(
        "leg {leg}: obstacle too high: still blocked after {retries} back-offs with the foot at y = {foot_y_m:.3} m and no body raise left"
    )]
    ObstacleTooHigh {
        /// Leg number 1–6.
        leg: u8,
        /// Back-offs tried.
        retries: u8,
        /// Foot height in B when it gave up (m).
        foot_y_m: f64,
    },
    /// The foot reached the bottom of its workspace without touchdown.
    #[error("leg {leg}: no ground found down to the bottom of the workspace (y = {foot_y_m:.3} m)")]
    NoGround {
        /// Leg number 1–6.
        leg: u8,
        /// Foot height in B where it stopped (m).
        foot_y_m: f64,
    },
    /// A body move would take this stance foot out of its workspace.
    #[error("leg {leg}: the body move would take this stance foot out of its workspace")]
    BodyMoveOutOfWorkspace {
        /// Leg number 1–6.
        leg: u8,
    },
    /// The supporting legs would not hold the centre of mass with the
    /// required margin.
    #[error("support margin {margin_m:.3} m is below the required {required_m:.3} m")]
    Unstable {
        /// Margin found (m).
        margin_m: f64,
        /// Margin required (m).
        required_m: f64,
    },
    /// The measured foot is too far from its target (blocked, slipped, or a
    /// drive is not following).
    #[error("leg {leg}: measured foot is {error_m:.3} m from its target (limit {limit_m:.3} m)")]
    TrackingError {
        /// Leg number 1–6.
        leg: u8,
        /// Distance (m).
        error_m: f64,
        /// Limit (m).
        limit_m: f64,
    },
    /// A supporting foot's touchdown flag stayed off longer than the
    /// detection latency: the ground under it gave way or the foot slipped off.
    #[error("leg {leg}: supporting foot lost ground contact")]
    SupportLost {
        /// Leg number 1–6.
        leg: u8,
    },
    /// A measured foot position was NaN or infinite.
    #[error("leg {leg}: measured foot position is not finite")]
    NonFiniteInput {
        /// Leg number 1–6.
        leg: u8,
    },
    /// The cycle time was not a finite positive number below one second.
    #[error("cycle time {dt_s} s is not in (0, 1) s")]
    BadTimeStep {
        /// The value given (s).
        dt_s: f64,
    },
    /// A fault outside the gait (drive, bus, safety supervisor, e-stop)
    /// stopped the motion; the controller's fault names the cause.
    #[error("stopped by a controller fault")]
    External,
}

/// Something that happened to a leg this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LegEvent {
    /// A swing began.
    LiftOff,
    /// Touchdown detected; the leg is in stance at this target.
    Touchdown {
        /// Target where the foot stopped (B, m).
        foot_m: Vec3,
    },
    /// Blocked while moving (situation B; `retry` ≥ 2 is situation C).
    Blocked {
        /// Back-off number in this swing (1 = first).
        retry: u8,
        /// Where the foot was stopped (B, m).
        foot_m: Vec3,
    },
    /// At the height limit: the leg asks for the body to be raised.
    RaiseRequested {
        /// Height still missing (m).
        raise_m: f64,
    },
    /// The leg gave up on the obstacle and is landing behind it.
    GaveUp(HaltReason),
    /// The leg stopped: no ground below it.
    Halted(HaltReason),
}

/// The contact flags of one leg for one cycle (from the estimator's detector).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactFlags {
    /// Force along body y over the touchdown threshold.
    pub ground: bool,
    /// Force along body z (the walking direction) over the obstacle threshold.
    pub obstacle: bool,
}

/// Decides whether a contact flag describes the current move. A flag that
/// was already set when the move began may be the detector's delayed echo of
/// the previous move: it is believed once it has been seen clear (and set
/// again), or once it has stayed set longer than the detection latency.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct FlagGate {
    seen_clear: bool,
    set_s: f64,
}

impl FlagGate {
    fn trusted(&mut self, flag: bool, dt_s: f64, latency_s: f64) -> bool {
        if flag {
            self.set_s += dt_s;
        } else {
            self.seen_clear = true;
            self.set_s = 0.0;
        }
        flag && (self.seen_clear || self.set_s >= latency_s)
    }
}

/// One leg's swing state machine.
#[derive(Debug, Clone)]
pub(crate) struct LegMachine {
    index: usize,
    phase: LegPhase,
    target_m: Vec3,
    seg: Segment,
    /// Planned foothold (x, z used).
    goal_m: Vec3,
    /// Unit horizontal direction of the swing (zero for an in-place swing).
    dir: Vec3,
    retries: u8,
    ground_gate: FlagGate,
    obstacle_gate: FlagGate,
    wait_s: f64,
    blocked_at_m: Vec3,
    /// Second stage of a back-off (the move up, after the move back).
    back_off_up_to: Option<Vec3>,
    raise_m: f64,
    aborting: Option<HaltReason>,
    halt: Option<HaltReason>,
}

impl LegMachine {
    pub(crate) fn new(index: usize, target_m: Vec3) -> Self {
        LegMachine {
            index,
            phase: LegPhase::Stance,
            target_m,
            seg: Segment::new(target_m, target_m, &crate::profile::STILL),
            goal_m: target_m,
            dir: Vec3::zeros(),
            retries: 0,
            ground_gate: FlagGate::default(),
            obstacle_gate: FlagGate::default(),
            wait_s: 0.0,
            blocked_at_m: target_m,
            back_off_up_to: None,
            raise_m: 0.0,
            aborting: None,
            halt: None,
        }
    }

    pub(crate) fn phase(&self) -> LegPhase {
        self.phase
    }

    pub(crate) fn target_m(&self) -> Vec3 {
        self.target_m
    }

    /// Unit horizontal direction of the current swing; zero when not swinging.
    pub(crate) fn swing_dir(&self) -> Vec3 {
        if self.phase.is_swinging() {
            self.dir
        } else {
            Vec3::zeros()
        }
    }

    pub(crate) fn retries(&self) -> u8 {
        self.retries
    }

    pub(crate) fn raise_request_m(&self) -> f64 {
        self.raise_m
    }

    pub(crate) fn halt(&self) -> Option<HaltReason> {
        self.halt
    }

    pub(crate) fn aborting(&self) -> Option<HaltReason> {
        self.aborting
    }

    fn number(&self) -> u8 {
        self.index as u8 + 1
    }

    /// Sets the target of a leg that is not swinging (stance moves, stand up).
    pub(crate) fn set_target(&mut self, p: Vec3) {
        self.target_m = p;
    }

    /// Forgets any swing or fault: the leg stands (after sitting down or
    /// before standing up, when every foot moves together).
    pub(crate) fn reset(&mut self) {
        self.phase = LegPhase::Stance;
        self.retries = 0;
        self.raise_m = 0.0;
        self.aborting = None;
        self.halt = None;
    }

    /// Stops the leg where it is (fault elsewhere).
    pub(crate) fn hold(&mut self) {
        if self.phase.is_swinging() {
            self.phase = LegPhase::Held;
        }
    }

    /// Begins a swing to the foothold `goal_m` (x, z) from the current target.
    /// The lift height is planned from the current foot position and the
    /// workspace: `step_lift_m` above it, capped by the height limit and the
    /// top of the workspace over the lift-off point.
    pub(crate) fn start_swing(
        &mut self,
        goal_m: Vec3,
        ws: &Workspace,
        cfg: &GaitConfig,
    ) -> LegEvent {
        let start = self.target_m;
        let mut d = goal_m - start;
        d.y = 0.0;
        self.dir = if d.norm() > 1e-9 {
            d / d.norm()
        } else {
            Vec3::zeros()
        };
        self.goal_m = goal_m;
        self.retries = 0;
        self.aborting = None;
        self.halt = None;
        self.raise_m = 0.0;
        let up = Vec3::new(start.x, start.y + cfg.step_lift_m, start.z);
        let mut top = ws.farthest_along(self.index, &start, &up, HeightLimit::Enforced);
        // Not so high that the foot cannot move forward from there.
        if let Some(y) = forward_ceiling_y(ws, self.index, &top, &goal_m, start.y) {
            top.y = y;
        }
        self.back_off_up_to = None;
        self.seg = Segment::new(start, top, &cfg.swing);
        self.phase = LegPhase::Lift;
        LegEvent::LiftOff
    }

    /// A forward move from the current target to `goal` (x, z) at the
    /// current height, clamped to the workspace.
    fn start_forward(&mut self, goal: Vec3, ws: &Workspace, cfg: &GaitConfig) {
        let from = self.target_m;
        let to = Vec3::new(goal.x, from.y, goal.z);
        let end = ws.farthest_along(self.index, &from, &to, HeightLimit::Enforced);
        self.seg = Segment::new(from, end, &cfg.swing);
        self.ground_gate = FlagGate::default();
        self.obstacle_gate = FlagGate::default();
        self.phase = LegPhase::Forward;
    }

    fn start_down(&mut self, ws: &Workspace, cfg: &GaitConfig) {
        let from = self.target_m;
        let to = Vec3::new(from.x, -SEARCH_DEPTH_M, from.z);
        let end = ws.farthest_along(self.index, &from, &to, HeightLimit::Enforced);
        self.seg = Segment::new(from, end, &cfg.descent);
        self.ground_gate = FlagGate::default();
        self.obstacle_gate = FlagGate::default();
        self.wait_s = 0.0;
        self.phase = LegPhase::Down;
    }

    /// The retry after a back-off: forward to the planned foothold, but at
    /// least `retry_forward_m` past the point where the foot was blocked.
    fn start_retry(&mut self, ws: &Workspace, cfg: &GaitConfig) {
        let goal = self.retry_goal(cfg);
        self.start_forward(goal, ws, cfg);
    }

    /// Where a retry aims: the planned foothold, but at least
    /// `retry_forward_m` past the point where the foot was blocked.
    fn retry_goal(&self, cfg: &GaitConfig) -> Vec3 {
        let b = self.blocked_at_m;
        let along = (self.goal_m - b).dot(&self.dir);
        b + self.dir * along.max(cfg.retry_forward_m)
    }

    /// Gives up on the obstacle: back off without rising, then land.
    pub(crate) fn give_up(&mut self, ws: &Workspace, cfg: &GaitConfig) -> LegEvent {
        let reason = HaltReason::ObstacleTooHigh {
            leg: self.number(),
            retries: self.retries,
            foot_y_m: self.target_m.y,
        };
        self.aborting = Some(reason);
        self.raise_m = 0.0;
        self.back_off_up_to = None;
        let from = self.target_m;
        let to = from - self.dir * cfg.back_off_back_m;
        let end = ws.farthest_along(self.index, &from, &to, HeightLimit::Enforced);
        self.seg = Segment::new(from, end, &cfg.recovery);
        self.phase = LegPhase::BackOff;
        LegEvent::GaveUp(reason)
    }

    /// Continues after the tripod raised the body.
    pub(crate) fn resume_after_raise(&mut self, ws: &Workspace, cfg: &GaitConfig) {
        self.raise_m = 0.0;
        self.start_retry(ws, cfg);
    }

    fn on_blocked(&mut self, ws: &Workspace, cfg: &GaitConfig) -> LegEvent {
        let foot = self.target_m;
        if self.retries >= cfg.max_retries {
            return self.give_up(ws, cfg);
        }
        self.retries += 1;
        self.blocked_at_m = foot;
        // Straight back first, clear of the obstacle's face, then up: moving
        // up while still pressed against the face would drag the foot (and
        // the body) down by the face's friction.
        let back = ws.farthest_along(
            self.index,
            &foot,
            &(foot - self.dir * cfg.back_off_back_m),
            HeightLimit::Enforced,
        );
        let up = Vec3::new(back.x, foot.y + cfg.back_off_up_m, back.z);
        let mut top = ws.farthest_along(self.index, &back, &up, HeightLimit::Enforced);
        // Only as high as the retry can still move forward from.
        let retry_goal = self.retry_goal(cfg);
        match forward_ceiling_y(ws, self.index, &top, &retry_goal, back.y) {
            Some(y) => top.y = y,
            None => top.y = back.y,
        }
        let gained = top.y - foot.y;
        self.raise_m = (cfg.back_off_up_m - gained).max(0.0);
        if self.raise_m < MIN_GAIN_M {
            self.raise_m = 0.0;
        }
        self.back_off_up_to = Some(top);
        let end = back;
        self.seg = Segment::new(foot, end, &cfg.recovery);
        self.phase = LegPhase::BackOff;
        LegEvent::Blocked {
            retry: self.retries,
            foot_m: foot,
        }
    }

    /// One cycle of the swing. Stance, held and waiting legs keep their target.
    pub(crate) fn step(
        &mut self,
        dt_s: f64,
        flags: ContactFlags,
        ws: &Workspace,
        cfg: &GaitConfig,
    ) -> Option<LegEvent> {
        let latency = cfg.detection_latency_s;
        let grounded = self.ground_gate.trusted(flags.ground, dt_s, latency);
        let obstructed = self.obstacle_gate.trusted(flags.obstacle, dt_s, latency);
        match self.phase {
            LegPhase::Stance | LegPhase::Held | LegPhase::WaitRaise => None,
            LegPhase::Lift => {
                self.target_m = self.seg.advance(dt_s);
                if self.seg.is_done() {
                    self.start_forward(self.goal_m, ws, cfg);
                }
                None
            }
            LegPhase::Forward => {
                if grounded || obstructed {
                    return Some(self.on_blocked(ws, cfg));
                }
                self.target_m = self.seg.advance(dt_s);
                if self.seg.is_done() {
                    self.start_down(ws, cfg);
                }
                None
            }
            LegPhase::Down => {
                if grounded {
                    self.phase = LegPhase::Stance;
                    return Some(match self.aborting {
                        Some(reason) => LegEvent::GaveUp(reason),
                        None => LegEvent::Touchdown {
                            foot_m: self.target_m,
                        },
                    });
                }
                if obstructed && self.aborting.is_none() {
                    return Some(self.on_blocked(ws, cfg));
                }
                if self.seg.is_done() {
                    self.wait_s += dt_s;
                    if self.wait_s >= cfg.detection_latency_s {
                        let reason = HaltReason::NoGround {
                            leg: self.number(),
                            foot_y_m: self.target_m.y,
                        };
                        self.halt = Some(reason);
                        self.phase = LegPhase::Held;
                        return Some(LegEvent::Halted(reason));
                    }
                } else {
                    self.target_m = self.seg.advance(dt_s);
                }
                None
            }
            LegPhase::BackOff => {
                self.target_m = self.seg.advance(dt_s);
                if !self.seg.is_done() {
                    return None;
                }
                if let Some(top) = self.back_off_up_to.take() {
                    self.seg = Segment::new(self.target_m, top, &cfg.recovery);
                    return None;
                }
                if self.aborting.is_some() {
                    self.start_down(ws, cfg);
                    None
                } else if self.raise_m > 0.0 {
                    self.phase = LegPhase::WaitRaise;
                    Some(LegEvent::RaiseRequested {
                        raise_m: self.raise_m,
                    })
                } else {
                    self.start_retry(ws, cfg);
                    None
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
