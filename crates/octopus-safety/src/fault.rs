//! The fault reaction state machine: latches fault events, says what each
//! drive and leg does and whether the gait halts, and allows recovery only by
//! an explicit reset once every cause is gone. The table is in `docs/safety.md`.

use crate::violation::{Reaction, Violation};
use crate::{AXES, LEGS};

/// Whether a leg carries load (stance) or not (swing), as far as fault
/// reactions care. Lift, forward, down, back-off count as swing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegPhaseClass {
    /// The foot is (or should be) on the ground carrying the body.
    Stance,
    /// The foot is in the air.
    Swing,
}

/// Something that went wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultEvent {
    /// A drive reports CiA 402 fault (or fault reaction active).
    DriveFault {
        /// Axis index 0–17.
        axis: u8,
        /// Its error code (0x603F).
        error_code: u16,
    },
    /// A drive that should be following left Operation Enabled without a
    /// fault (switched off or quick-stopped by itself, or re-initialised
    /// by the bus): it no longer follows its targets.
    DriveDisabled {
        /// Axis index 0–17.
        axis: u8,
    },
    /// More consecutive bad bus cycles than the budget ([`BusMonitor`]).
    BusFault {
        /// Consecutive bad cycles when it tripped.
        bad_cycles: u32,
    },
    /// The loop overran more than its budget ([`crate::FaultMachine`] callers
    /// count overruns; see `docs/safety.md`).
    Overruns {
        /// Overruns counted in the budget window.
        count: u32,
    },
    /// Emergency stop (operator command or input).
    EStop,
    /// The operator's lease expired without heartbeat.
    LinkLost,
    /// The supervisor found a hold- or stop-class violation.
    Violation(Violation),
}

impl FaultEvent {
    /// Short name for the telemetry event kind.
    pub fn name(&self) -> &'static str {
        match self {
            FaultEvent::DriveFault { .. } => "drive_fault",
            FaultEvent::DriveDisabled { .. } => "drive_disabled",
            FaultEvent::BusFault { .. } => "bus_fault",
            FaultEvent::Overruns { .. } => "loop_overruns",
            FaultEvent::EStop => "estop",
            FaultEvent::LinkLost => "link_lost",
            FaultEvent::Violation(v) => v.rule.name(),
        }
    }

    /// Numeric code for `CycleRecord::fault`, compatible with the daemon's
    /// existing ones: 1 e-stop, 10 drive fault, 11 drive disabled, 20 bus
    /// fault, 21 overruns,
    /// 40 link lost, 100 + rule index for a supervisor violation.
    pub fn code(&self) -> u16 {
        match self {
            FaultEvent::EStop => 1,
            FaultEvent::DriveFault { .. } => 10,
            FaultEvent::DriveDisabled { .. } => 11,
            FaultEvent::BusFault { .. } => 20,
            FaultEvent::Overruns { .. } => 21,
            FaultEvent::LinkLost => 40,
            FaultEvent::Violation(v) => 100 + v.rule as u16,
        }
    }

    /// Leg number 1–6 it concerns, or 0 for the whole robot (telemetry).
    pub fn leg_number(&self) -> u8 {
        match self {
            FaultEvent::DriveFault { axis, .. } | FaultEvent::DriveDisabled { axis } => {
                axis / 3 + 1
            }
            FaultEvent::Violation(v) => v.site.leg_index() as u8 + 1,
            _ => 0,
        }
    }

    /// The telemetry event: leg number, name, and a value (axis, bad
    /// cycles, overruns, or the violation's value).
    pub fn event(&self) -> octopus_telemetry::EventRecord {
        let value = match self {
            FaultEvent::DriveFault { axis, .. } | FaultEvent::DriveDisabled { axis } => {
                *axis as f64
            }
            FaultEvent::BusFault { bad_cycles } => *bad_cycles as f64,
            FaultEvent::Overruns { count } => *count as f64,
            FaultEvent::EStop | FaultEvent::LinkLost => 0.0,
            FaultEvent::Violation(v) => v.value,
        };
        octopus_telemetry::EventRecord {
            leg: self.leg_number(),
            kind: self.name(),
            value,
        }
    }
}

/// The first fault of a latched episode and the cycle it happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultCause {
    /// The event.
    pub event: FaultEvent,
    /// Control cycle number.
    pub cycle: u64,
}

/// The machine's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultState {
    /// No fault.
    Normal,
    /// The operator link is gone: the gait finishes its step into full
    /// stance and stops; motion commands wait for a reset with a new lease.
    LinkLost,
    /// A fault is latched.
    Fault,
    /// An e-stop is latched (over any fault).
    EStop,
}

/// What one drive does. Ordered by how much motion authority is withdrawn
/// (combining reactions takes the maximum).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum DriveReaction {
    /// Normal operation: follow the supervised targets.
    Run,
    /// Stay enabled, hold the last target (the supervisor brings it to rest).
    Hold,
    /// CiA 402 quick stop (control word 0x0002): the drive decelerates on
    /// its own ramp and holds.
    QuickStop,
    /// Disable voltage: the brake engages (a faulted drive is there anyway).
    Disable,
}

/// What one leg does. Ordered like [`DriveReaction`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LegReaction {
    /// The gait drives it.
    Normal,
    /// A swing leg is lowered straight down until ground contact, then
    /// holds: more legs on the ground while a stance leg has failed.
    PlaceDown,
    /// Hold the current targets.
    Hold,
}

/// What the gait does. Ordered like [`DriveReaction`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum GaitReaction {
    /// Go on.
    Continue,
    /// Finish the current step into full stance, then stop (link lost).
    FinishStepThenStop,
    /// Stop generating motion now (legs react as in [`Reactions::legs`]).
    Halt,
}

/// The combined reaction to every latched event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reactions {
    /// Per axis.
    pub drives: [DriveReaction; AXES],
    /// Per leg.
    pub legs: [LegReaction; LEGS],
    /// The gait.
    pub gait: GaitReaction,
}

impl Reactions {
    /// Nothing to do.
    pub const NORMAL: Reactions = Reactions {
        drives: [DriveReaction::Run; AXES],
        legs: [LegReaction::Normal; LEGS],
        gait: GaitReaction::Continue,
    };

    /// Axes whose targets must be held (every reaction but `Run`): feed
    /// this to [`crate::Supervisor::hold_axes`].
    pub fn held_axes(&self) -> [bool; AXES] {
        self.drives.map(|d| d != DriveReaction::Run)
    }

    fn merge(&mut self, o: &Reactions) {
        for (a, b) in self.drives.iter_mut().zip(o.drives) {
            *a = (*a).max(b);
        }
        for (a, b) in self.legs.iter_mut().zip(o.legs) {
            *a = (*a).max(b);
        }
        self.gait = self.gait.max(o.gait);
    }

    /// The reaction to one event with the legs in `phases`.
    pub fn for_event(event: &FaultEvent, phases: &[LegPhaseClass; LEGS]) -> Reactions {
        use DriveReaction as D;
        use LegReaction as L;
        let all = |d: D, l: L, g: GaitReaction| Reactions {
            drives: [d; AXES],
            legs: [l; LEGS],
            gait: g,
        };
        // A problem in one leg's mechanism: that leg holds, the other stance
        // legs hold, the other swing legs are put down when `place_down`.
        let one_leg = |axis: usize, faulted: D, place_down: bool| {
            let leg = axis / 3;
            let mut r = all(D::Hold, L::Hold, GaitReaction::Halt);
            r.drives[axis] = faulted;
            for (i, l) in r.legs.iter_mut().enumerate() {
                if i != leg && place_down && phases[i] == LegPhaseClass::Swing {
                    *l = L::PlaceDown;
                    for a in 0..3 {
                        r.drives[i * 3 + a] = D::Run;
                    }
                }
            }
            r
        };
        match *event {
            // A drive that dropped out cannot hold either: the same as a fault.
            FaultEvent::DriveFault { axis, .. } | FaultEvent::DriveDisabled { axis } => {
                let leg = axis as usize / 3;
                // If the failed leg was carrying load, get the swing legs down.
                one_leg(
                    axis as usize,
                    D::Disable,
                    phases[leg] == LegPhaseClass::Stance,
                )
            }
            FaultEvent::BusFault { .. } | FaultEvent::EStop => {
                all(D::QuickStop, L::Hold, GaitReaction::Halt)
            }
            FaultEvent::Overruns { .. } => all(D::Hold, L::Hold, GaitReaction::Halt),
            FaultEvent::LinkLost => Reactions {
                gait: GaitReaction::FinishStepThenStop,
                ..Reactions::NORMAL
            },
            FaultEvent::Violation(v) => match v.rule.reaction() {
                Reaction::Limit => Reactions::NORMAL,
                Reaction::Hold => all(D::Hold, L::Hold, GaitReaction::Halt),
                Reaction::Stop => match v.site {
                    crate::ViolationSite::Axis(a) => {
                        let leg = a as usize / 3;
                        // An unloaded (swing) actuator that is stuck, pushing
                        // or blind is switched off (its brake holds the leg);
                        // a loaded one keeps holding. A drive whose position
                        // reading is frozen cannot hold: its loops run it away
                        // whatever the target, so its brake must, loaded or not.
                        let d = if phases[leg] == LegPhaseClass::Swing
                            || v.rule == crate::Rule::FrozenFeedback
                        {
                            D::Disable
                        } else {
                            D::Hold
                        };
                        one_leg(a as usize, d, false)
                    }
                    crate::ViolationSite::Leg(_) => all(D::Hold, L::Hold, GaitReaction::Halt),
                },
            },
        }
    }
}

/// What still stands in the way of a reset, as the controller sees it now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conditions {
    /// Per axis: the drive still reports fault after a fault-reset pulse.
    pub drive_fault: [bool; AXES],
    /// The bus exchanged cleanly on the latest cycle.
    pub bus_ok: bool,
    /// The loop is within its overrun budget again.
    pub timing_ok: bool,
    /// No e-stop input is engaged (a software e-stop has no input: true).
    pub estop_released: bool,
    /// A client holds the motion lease and sends heartbeats.
    pub operator_present: bool,
}

impl Conditions {
    /// Every cause gone.
    pub const CLEAR: Conditions = Conditions {
        drive_fault: [false; AXES],
        bus_ok: true,
        timing_ok: true,
        estop_released: true,
        operator_present: true,
    };
}

/// Why a reset was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ResetRefused {
    /// A drive still reports a fault.
    #[error("drive {axis} (leg {}, actuator {}) still reports a fault", axis / 3 + 1, axis % 3 + 1)]
    DriveStillFaulted {
        /// Axis index 0–17.
        axis: u8,
    },
    /// The bus is still failing.
    #[error("the drive bus is still failing")]
    BusStillFailing,
    /// The loop still overruns.
    #[error("the control loop still overruns its budget")]
    TimingStillBad,
    /// The e-stop input is still engaged.
    #[error("the emergency stop is still engaged")]
    EStopEngaged,
    /// No operator holds the lease.
    #[error("no operator holds the motion lease")]
    NoOperator,
}

/// The latched fault state and its reactions. Pure: the caller passes the
/// cycle number and the legs' phases.
#[derive(Debug, Clone)]
pub struct FaultMachine {
    reactions: Reactions,
    first: Option<FaultCause>,
    estop: bool,
    fault: bool,
    link_lost: bool,
    drive_faulted: [bool; AXES],
    bus: bool,
    overruns: bool,
}

impl Default for FaultMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl FaultMachine {
    /// No fault latched.
    pub fn new() -> Self {
        FaultMachine {
            reactions: Reactions::NORMAL,
            first: None,
            estop: false,
            fault: false,
            link_lost: false,
            drive_faulted: [false; AXES],
            bus: false,
            overruns: false,
        }
    }

    /// The state.
    pub fn state(&self) -> FaultState {
        if self.estop {
            FaultState::EStop
        } else if self.fault {
            FaultState::Fault
        } else if self.link_lost {
            FaultState::LinkLost
        } else {
            FaultState::Normal
        }
    }

    /// The first event of the latched episode.
    pub fn cause(&self) -> Option<FaultCause> {
        self.first
    }

    /// The combined reactions to all latched events.
    pub fn reactions(&self) -> &Reactions {
        &self.reactions
    }

    /// Whether motion commands must be refused now.
    pub fn motion_blocked(&self) -> bool {
        self.state() != FaultState::Normal
    }

    /// Latches `event` (with the legs in `phases` at `cycle`) and returns the
    /// combined reactions. Limit-class violations change nothing. Returns
    /// whether this event started a new episode (the flight recorder dumps then).
    pub fn on_event(
        &mut self,
        event: FaultEvent,
        phases: &[LegPhaseClass; LEGS],
        cycle: u64,
    ) -> bool {
        if let FaultEvent::Violation(v) = event
            && v.rule.reaction() == Reaction::Limit
        {
            return false;
        }
        let r = Reactions::for_event(&event, phases);
        // A later reaction may only withdraw more authority, never give it
        // back: PlaceDown of one event does not undo Hold of another.
        // (The orderings make Hold win over PlaceDown and Run.)
        self.reactions.merge(&r);
        match event {
            FaultEvent::DriveFault { axis, .. } | FaultEvent::DriveDisabled { axis } => {
                self.drive_faulted[axis as usize % AXES] = true;
                self.fault = true;
            }
            FaultEvent::BusFault { .. } => {
                self.bus = true;
                self.fault = true;
            }
            FaultEvent::Overruns { .. } => {
                self.overruns = true;
                self.fault = true;
            }
            FaultEvent::EStop => self.estop = true,
            FaultEvent::LinkLost => self.link_lost = true,
            FaultEvent::Violation(_) => self.fault = true,
        }
        let new = self.first.is_none();
        if new {
            self.first = Some(FaultCause { event, cycle });
        }
        new
    }

    /// The operator's `reset-fault`: clears everything if every cause is
    /// gone in `now`, else refuses naming the first cause still present.
    /// A reset with nothing latched succeeds and changes nothing.
    pub fn reset(&mut self, now: &Conditions) -> Result<(), ResetRefused> {
        if self.estop && !now.estop_released {
            return Err(ResetRefused::EStopEngaged);
        }
        for ax in 0..AXES {
            if (self.drive_faulted[ax] || self.fault) && now.drive_fault[ax] {
                return Err(ResetRefused::DriveStillFaulted { axis: ax as u8 });
            }
        }
        if (self.bus || self.fault) && !now.bus_ok {
            return Err(ResetRefused::BusStillFailing);
        }
        if self.overruns && !now.timing_ok {
            return Err(ResetRefused::TimingStillBad);
        }
        if self.link_lost && !now.operator_present {
            return Err(ResetRefused::NoOperator);
        }
        *self = FaultMachine::new();
        Ok(())
    }
}

/// Turns per-cycle bus results into a [`FaultEvent::BusFault`] once more
/// than `budget` consecutive cycles failed.
#[derive(Debug, Clone, Copy)]
pub struct BusMonitor {
    budget: u32,
    bad: u32,
}

impl BusMonitor {
    /// Tolerates `budget` consecutive bad cycles.
    pub fn new(budget: u32) -> Self {
        BusMonitor { budget, bad: 0 }
    }

    /// One cycle's bus outcome; `Some` on the cycle the budget is exceeded.
    pub fn cycle(&mut self, ok: bool) -> Option<FaultEvent> {
        if ok {
            self.bad = 0;
            return None;
        }
        self.bad = self.bad.saturating_add(1);
        (self.bad == self.budget + 1).then_some(FaultEvent::BusFault {
            bad_cycles: self.bad,
        })
    }

    /// Consecutive bad cycles now.
    pub fn bad_cycles(&self) -> u32 {
        self.bad
    }
}

/// Turns overruns into a [`FaultEvent::Overruns`] with a leaky bucket: each
/// overrun adds one, every `leak_cycles` cycles remove one; more than
/// `budget` in the bucket trips. Overruns rarer than one per `leak_cycles`
/// never trip it; a burst of `budget + 1` does.
#[derive(Debug, Clone, Copy)]
pub struct OverrunMonitor {
    budget: u32,
    leak_cycles: u32,
    level: u32,
    /// Cycles since the last leak.
    clean: u32,
    tripped: bool,
}

impl OverrunMonitor {
    /// A bucket of `budget` overruns leaking one every `leak_cycles` cycles.
    pub fn new(budget: u32, leak_cycles: u32) -> Self {
        OverrunMonitor {
            budget,
            leak_cycles: leak_cycles.max(1),
            level: 0,
            clean: 0,
            tripped: false,
        }
    }

    /// One cycle: whether it overran. `Some` on the cycle the budget is exceeded.
    pub fn cycle(&mut self, overran: bool) -> Option<FaultEvent> {
        self.cycle_missed(overran as u32)
    }

    /// One cycle that came `missed` whole periods late (0 normally): a loop
    /// stalled for 100 ms adds 100 at once, not 1. `Some` on the cycle the
    /// budget is exceeded.
    pub fn cycle_missed(&mut self, missed: u32) -> Option<FaultEvent> {
        self.level = self.level.saturating_add(missed);
        self.clean += 1;
        if self.clean >= self.leak_cycles {
            self.clean = 0;
            self.level = self.level.saturating_sub(1);
        }
        if self.level > self.budget {
            if !self.tripped {
                self.tripped = true;
                return Some(FaultEvent::Overruns { count: self.level });
            }
        } else if self.level == 0 {
            self.tripped = false;
        }
        None
    }

    /// Whether the loop is within budget (for [`Conditions::timing_ok`]).
    pub fn within_budget(&self) -> bool {
        self.level <= self.budget
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Rule, ViolationSite};
    use DriveReaction as D;
    use LegPhaseClass::{Stance, Swing};
    use LegReaction as L;

    /// Tripod 1 = legs 1, 3, 5 (indices 0, 2, 4) swinging, the other tripod in stance.
    const T1_SWING: [LegPhaseClass; LEGS] = [Swing, Stance, Swing, Stance, Swing, Stance];
    const ALL_STANCE: [LegPhaseClass; LEGS] = [Stance; LEGS];

    fn viol(rule: Rule, site: ViolationSite) -> FaultEvent {
        FaultEvent::Violation(Violation {
            rule,
            site,
            value: 1.0,
            limit: 0.5,
        })
    }

    fn leg_drives(r: &Reactions, leg: usize) -> [D; 3] {
        [
            r.drives[leg * 3],
            r.drives[leg * 3 + 1],
            r.drives[leg * 3 + 2],
        ]
    }

    #[test]
    fn drive_fault_in_a_swing_leg_holds_everything_else() {
        let mut m = FaultMachine::new();
        // Leg 3 (index 2) swinging, its actuator 2 (axis 7) faults.
        assert!(m.on_event(
            FaultEvent::DriveFault {
                axis: 7,
                error_code: 0x7500
            },
            &T1_SWING,
            42
        ));
        assert_eq!(m.state(), FaultState::Fault);
        let r = m.reactions();
        assert_eq!(leg_drives(r, 2), [D::Hold, D::Disable, D::Hold]);
        assert_eq!(r.gait, GaitReaction::Halt);
        // The failed leg was unloaded: the stance tripod holds and nothing
        // else moves.
        assert_eq!(r.legs, [L::Hold; LEGS]);
        assert!(
            r.drives
                .iter()
                .enumerate()
                .all(|(a, d)| a == 7 || *d == D::Hold)
        );
        assert_eq!(m.cause().unwrap().cycle, 42);
    }

    #[test]
    fn drive_fault_in_a_stance_leg_puts_the_swing_legs_down() {
        let mut m = FaultMachine::new();
        // Leg 4 (index 3, stance) actuator 1 (axis 9).
        m.on_event(
            FaultEvent::DriveFault {
                axis: 9,
                error_code: 1,
            },
            &T1_SWING,
            5,
        );
        let r = m.reactions();
        assert_eq!(leg_drives(r, 3), [D::Disable, D::Hold, D::Hold]);
        assert_eq!(
            r.legs,
            [
                L::PlaceDown,
                L::Hold,
                L::PlaceDown,
                L::Hold,
                L::PlaceDown,
                L::Hold
            ]
        );
        for leg in [0, 2, 4] {
            assert_eq!(
                leg_drives(r, leg),
                [D::Run; 3],
                "leg {} is lowered",
                leg + 1
            );
        }
        assert_eq!(r.gait, GaitReaction::Halt);
    }

    #[test]
    fn a_drive_that_drops_out_of_operation_is_treated_like_a_faulted_one() {
        // Leg 4 (stance) actuator 1 switches itself off: the same reactions
        // as a fault there, and a cause that is gone once it can be enabled
        // again (it reports no fault).
        let mut a = FaultMachine::new();
        a.on_event(FaultEvent::DriveDisabled { axis: 9 }, &T1_SWING, 5);
        let mut b = FaultMachine::new();
        b.on_event(
            FaultEvent::DriveFault {
                axis: 9,
                error_code: 1,
            },
            &T1_SWING,
            5,
        );
        assert_eq!(a.reactions(), b.reactions());
        assert_eq!(a.state(), FaultState::Fault);
        let e = FaultEvent::DriveDisabled { axis: 9 };
        assert_eq!(
            (e.name(), e.code(), e.leg_number()),
            ("drive_disabled", 11, 4)
        );
        assert!(a.reset(&Conditions::CLEAR).is_ok());
    }

    #[test]
    fn drive_fault_while_all_stand_holds_all() {
        let mut m = FaultMachine::new();
        m.on_event(
            FaultEvent::DriveFault {
                axis: 0,
                error_code: 1,
            },
            &ALL_STANCE,
            5,
        );
        assert_eq!(m.reactions().legs, [L::Hold; LEGS]);
        assert_eq!(m.reactions().drives[0], D::Disable);
    }

    #[test]
    fn bus_fault_and_estop_quick_stop_every_drive_in_swing_and_stance() {
        for phases in [T1_SWING, ALL_STANCE] {
            for (ev, state) in [
                (FaultEvent::BusFault { bad_cycles: 11 }, FaultState::Fault),
                (FaultEvent::EStop, FaultState::EStop),
            ] {
                let mut m = FaultMachine::new();
                m.on_event(ev, &phases, 1);
                assert_eq!(m.state(), state);
                assert_eq!(m.reactions().drives, [D::QuickStop; AXES]);
                assert_eq!(m.reactions().legs, [L::Hold; LEGS]);
                assert_eq!(m.reactions().gait, GaitReaction::Halt);
                assert!(m.motion_blocked());
            }
        }
    }

    #[test]
    fn overruns_hold_every_drive() {
        for phases in [T1_SWING, ALL_STANCE] {
            let mut m = FaultMachine::new();
            m.on_event(FaultEvent::Overruns { count: 6 }, &phases, 1);
            assert_eq!(m.reactions().drives, [D::Hold; AXES]);
            assert_eq!(m.reactions().gait, GaitReaction::Halt);
        }
    }

    #[test]
    fn link_lost_finishes_the_step_and_needs_an_operator_to_reset() {
        for phases in [T1_SWING, ALL_STANCE] {
            let mut m = FaultMachine::new();
            m.on_event(FaultEvent::LinkLost, &phases, 1);
            assert_eq!(m.state(), FaultState::LinkLost);
            let r = m.reactions();
            assert_eq!(r.gait, GaitReaction::FinishStepThenStop);
            assert_eq!(r.drives, [D::Run; AXES]);
            assert_eq!(r.legs, [L::Normal; LEGS]);
            assert!(m.motion_blocked());
            let mut now = Conditions::CLEAR;
            now.operator_present = false;
            assert_eq!(m.reset(&now), Err(ResetRefused::NoOperator));
            m.reset(&Conditions::CLEAR).unwrap();
            assert_eq!(m.state(), FaultState::Normal);
        }
    }

    #[test]
    fn hold_class_violation_holds_all_in_swing_and_stance() {
        for phases in [T1_SWING, ALL_STANCE] {
            let mut m = FaultMachine::new();
            m.on_event(viol(Rule::Continuity, ViolationSite::Axis(4)), &phases, 1);
            assert_eq!(m.reactions().drives, [D::Hold; AXES]);
            assert_eq!(m.reactions().legs, [L::Hold; LEGS]);
        }
    }

    #[test]
    fn stop_class_violation_switches_off_only_an_unloaded_actuator() {
        // Axis 4 is leg 2 (index 1): stance in T1_SWING.
        let mut m = FaultMachine::new();
        m.on_event(
            viol(Rule::OverCurrent, ViolationSite::Axis(4)),
            &T1_SWING,
            1,
        );
        assert_eq!(
            m.reactions().drives,
            [D::Hold; AXES],
            "loaded: keep holding"
        );
        // Axis 1 is leg 1 (index 0): swing.
        let mut m = FaultMachine::new();
        m.on_event(
            viol(Rule::FollowingError, ViolationSite::Axis(1)),
            &T1_SWING,
            1,
        );
        let r = m.reactions();
        assert_eq!(leg_drives(r, 0), [D::Hold, D::Disable, D::Hold]);
        assert_eq!(r.legs, [L::Hold; LEGS]);
    }

    #[test]
    fn limit_class_violation_changes_nothing() {
        let mut m = FaultMachine::new();
        assert!(!m.on_event(viol(Rule::Velocity, ViolationSite::Axis(0)), &T1_SWING, 1));
        assert_eq!(m.state(), FaultState::Normal);
        assert_eq!(*m.reactions(), Reactions::NORMAL);
    }

    #[test]
    fn later_events_only_withdraw_more_and_keep_the_first_cause() {
        let mut m = FaultMachine::new();
        m.on_event(
            FaultEvent::DriveFault {
                axis: 9,
                error_code: 1,
            },
            &T1_SWING,
            10,
        );
        assert!(!m.on_event(FaultEvent::EStop, &T1_SWING, 11));
        let r = m.reactions();
        assert_eq!(r.drives[9], D::Disable);
        assert!(
            r.drives
                .iter()
                .enumerate()
                .all(|(a, d)| a == 9 || *d == D::QuickStop)
        );
        assert_eq!(r.legs, [L::Hold; LEGS], "e-stop overrides place-down");
        assert_eq!(m.state(), FaultState::EStop);
        assert_eq!(
            m.cause().unwrap().event,
            FaultEvent::DriveFault {
                axis: 9,
                error_code: 1
            }
        );
    }

    #[test]
    fn reset_is_refused_while_a_cause_remains() {
        let mut m = FaultMachine::new();
        m.on_event(
            FaultEvent::DriveFault {
                axis: 13,
                error_code: 1,
            },
            &ALL_STANCE,
            1,
        );
        m.on_event(FaultEvent::BusFault { bad_cycles: 11 }, &ALL_STANCE, 2);
        let mut now = Conditions::CLEAR;
        now.drive_fault[13] = true;
        now.bus_ok = false;
        assert_eq!(
            m.reset(&now),
            Err(ResetRefused::DriveStillFaulted { axis: 13 })
        );
        assert_eq!(
            m.reset(&now).unwrap_err().to_string(),
            "drive 13 (leg 5, actuator 2) still reports a fault"
        );
        now.drive_fault[13] = false;
        assert_eq!(m.reset(&now), Err(ResetRefused::BusStillFailing));
        assert_eq!(m.state(), FaultState::Fault, "refusal changes nothing");
        now.bus_ok = true;
        m.reset(&now).unwrap();
        assert_eq!(m.state(), FaultState::Normal);
        assert_eq!(*m.reactions(), Reactions::NORMAL);
        assert!(m.cause().is_none());
    }

    #[test]
    fn estop_reset_needs_the_input_released() {
        let mut m = FaultMachine::new();
        m.on_event(FaultEvent::EStop, &ALL_STANCE, 1);
        let mut now = Conditions::CLEAR;
        now.estop_released = false;
        assert_eq!(m.reset(&now), Err(ResetRefused::EStopEngaged));
        m.reset(&Conditions::CLEAR).unwrap();
        m.reset(&Conditions::CLEAR).unwrap();
    }

    #[test]
    fn overrun_reset_needs_timing_back_in_budget() {
        let mut m = FaultMachine::new();
        let mut o = OverrunMonitor::new(3, 100);
        let mut ev = None;
        for _ in 0..4 {
            ev = ev.or(o.cycle(true));
        }
        let ev = ev.expect("4 overruns exceed a budget of 3");
        m.on_event(ev, &ALL_STANCE, 1);
        let now = Conditions {
            timing_ok: o.within_budget(),
            ..Conditions::CLEAR
        };
        assert_eq!(m.reset(&now), Err(ResetRefused::TimingStillBad));
        for _ in 0..100 {
            assert!(o.cycle(false).is_none());
        }
        assert!(o.within_budget());
        m.reset(&Conditions::CLEAR).unwrap();
    }

    #[test]
    fn bus_monitor_trips_once_after_the_budget() {
        let mut b = BusMonitor::new(10);
        for _ in 0..10 {
            assert!(b.cycle(false).is_none());
        }
        assert_eq!(
            b.cycle(false),
            Some(FaultEvent::BusFault { bad_cycles: 11 })
        );
        assert!(b.cycle(false).is_none());
        assert!(b.cycle(true).is_none());
        assert_eq!(b.bad_cycles(), 0);
    }

    #[test]
    fn overrun_monitor_ignores_isolated_overruns() {
        let mut o = OverrunMonitor::new(3, 100);
        // One overrun every 150 cycles for 10 000 cycles: the bucket leaks faster.
        for k in 0..10_000 {
            assert!(o.cycle(k % 150 == 0).is_none(), "cycle {k}");
        }
        // One every 50: net +1 per 100 cycles, so it trips once the bucket
        // holds 4, i.e. at about 400 cycles.
        let mut o = OverrunMonitor::new(3, 100);
        let trip = (0..10_000)
            .find(|k| o.cycle(k % 50 == 0).is_some())
            .unwrap();
        assert!((250..=450).contains(&trip), "{trip}");
    }

    #[test]
    fn frozen_feedback_brakes_the_drive_even_in_stance() {
        let v = Violation {
            rule: Rule::FrozenFeedback,
            site: ViolationSite::Axis(13),
            value: 0.0006,
            limit: 0.0005,
        };
        for phases in [ALL_STANCE, T1_SWING] {
            let r = Reactions::for_event(&FaultEvent::Violation(v), &phases);
            assert_eq!(r.drives[13], D::Disable, "{phases:?}");
            assert!(
                (0..AXES)
                    .filter(|&a| a != 13)
                    .all(|a| r.drives[a] == D::Hold),
                "{r:?}"
            );
            assert_eq!(r.gait, GaitReaction::Halt);
        }
        // A following error of the same loaded axis only holds it.
        let fe = Violation {
            rule: Rule::FollowingError,
            ..v
        };
        let r = Reactions::for_event(&FaultEvent::Violation(fe), &ALL_STANCE);
        assert_eq!(r.drives[13], D::Hold);
    }

    #[test]
    fn a_stall_counts_every_missed_period() {
        // One cycle 100 periods late trips a budget of 99 at once; 99 does
        // not, and it leaks away one per 10 cycles (990 cycles).
        let mut o = OverrunMonitor::new(99, 10);
        assert!(o.cycle_missed(99).is_none());
        assert!(o.within_budget());
        for _ in 0..989 {
            assert!(o.cycle_missed(0).is_none());
        }
        assert!(o.within_budget());
        let mut o = OverrunMonitor::new(99, 10);
        assert_eq!(
            o.cycle_missed(100),
            Some(FaultEvent::Overruns { count: 100 })
        );
        assert!(!o.within_budget());
    }

    #[test]
    fn events_name_their_leg() {
        let e = FaultEvent::DriveFault {
            axis: 16,
            error_code: 0,
        }
        .event();
        assert_eq!((e.leg, e.kind, e.value), (6, "drive_fault", 16.0));
        assert_eq!(FaultEvent::EStop.event().leg, 0);
        assert_eq!(FaultEvent::EStop.code(), 1);
        assert_eq!(viol(Rule::Stroke, ViolationSite::Axis(0)).code(), 103);
    }
}
