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
            FaultEvent::BusFault { .. } => "bus_fault",
            FaultEvent::Overruns { .. } => "loop_overruns",
            FaultEvent::EStop => "estop",
            FaultEvent::LinkLost => "link_lost",
            FaultEvent::Violation(v) => v.rule.name(),
        }
    }

    /// Leg number 1–6 it concerns, or 0 for the whole robot (telemetry).
    pub fn leg_number(&self) -> u8 {
        match self {
            FaultEvent::DriveFault { axis, .. } => axis / 3 + 1,
            FaultEvent::Violation(v) => v.site.leg_index() as u8 + 1,
            _ => 0,
        }
    }

    /// The telemetry event: leg number, name, and a value (axis, bad
    /// cycles, overruns, or the violation's value).
    pub fn event(&self) -> octopus_telemetry::EventRecord {
        let value = match self {
            FaultEvent::DriveFault { axis, .. } => *axis as f64,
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
            FaultEvent::DriveFault { axis, .. } => {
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
                        // a loaded one keeps holding.
                        let d = if phases[leg] == LegPhaseClass::Swing {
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
            FaultEvent::DriveFault { axis, .. } => {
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
/// overrun adds one, every `leak_cycles` clean cycles remove one; more than
/// `budget` in the bucket trips. Isolated late cycles never trip it.
#[derive(Debug, Clone, Copy)]
pub struct OverrunMonitor {
    budget: u32,
    leak_cycles: u32,
    level: u32,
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
        if overran {
            self.level = self.level.saturating_add(1);
            self.clean = 0;
        } else {
            self.clean += 1;
            if self.clean >= self.leak_cycles {
                self.clean = 0;
                self.level = self.level.saturating_sub(1);
            }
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
