//! What the supervisor found wrong, as plain `Copy` data for the log.

/// The rule a value broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rule {
    /// A desired target was NaN or infinite.
    NonFiniteTarget,
    /// A feedback value (position, velocity, current) was NaN or infinite.
    NonFiniteFeedback,
    /// An estimated foot force was NaN or infinite.
    NonFiniteForce,
    /// A desired target lay outside the stroke window (stroke − margin).
    Stroke,
    /// The desired target rate exceeded the speed limit (shaped, not held).
    Velocity,
    /// The desired change of rate exceeded the acceleration limit (shaped).
    Acceleration,
    /// The desired target jumped farther than `max_jump_m` from the last target.
    Continuity,
    /// |target − measured| stayed above the bound for the configured cycles.
    FollowingError,
    /// |current| stayed above the limit for the configured cycles.
    OverCurrent,
    /// |estimated foot force| stayed above the limit for the configured cycles.
    FootForce,
    /// Inverse kinematics found no solution for a leg's foot target.
    IkFailed,
    /// The reported position stayed bit-for-bit the same while the target
    /// moved farther than `frozen_feedback_m`: a frozen encoder or a jammed
    /// actuator (a real axis that follows shows at least a count of motion).
    FrozenFeedback,
}

/// What the supervisor does about a rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Reaction {
    /// The target is shaped to the limit; motion goes on.
    Limit,
    /// The robot holds: every axis comes to rest (rate-limited) and stays;
    /// the cause lies in the command path (gait, kinematics, estimator).
    Hold,
    /// Like `Hold` for the targets, but the cause is in the mechanism or the
    /// feedback (stuck, collision, broken encoder): the fault machine also
    /// stops the offending drive where that is safe.
    Stop,
}

impl Rule {
    /// The documented reaction to this rule (see `docs/safety.md`).
    pub fn reaction(self) -> Reaction {
        match self {
            Rule::Velocity | Rule::Acceleration => Reaction::Limit,
            Rule::NonFiniteTarget
            | Rule::NonFiniteForce
            | Rule::Stroke
            | Rule::Continuity
            | Rule::FootForce
            | Rule::IkFailed => Reaction::Hold,
            Rule::NonFiniteFeedback
            | Rule::FollowingError
            | Rule::OverCurrent
            | Rule::FrozenFeedback => Reaction::Stop,
        }
    }

    /// Short name for the telemetry event kind (`EventRecord::kind`).
    pub fn name(self) -> &'static str {
        match self {
            Rule::NonFiniteTarget => "non_finite_target",
            Rule::NonFiniteFeedback => "non_finite_feedback",
            Rule::NonFiniteForce => "non_finite_force",
            Rule::Stroke => "stroke_limit",
            Rule::Velocity => "velocity_limit",
            Rule::Acceleration => "acceleration_limit",
            Rule::Continuity => "target_jump",
            Rule::FollowingError => "following_error",
            Rule::OverCurrent => "over_current",
            Rule::FootForce => "foot_force_limit",
            Rule::IkFailed => "ik_failed",
            Rule::FrozenFeedback => "frozen_feedback",
        }
    }
}

/// Where a violation happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ViolationSite {
    /// Axis index 0–17 (`(leg−1)·3 + (actuator−1)`).
    Axis(u8),
    /// Leg index 0–5.
    Leg(u8),
}

impl ViolationSite {
    /// Leg index 0–5 of the site.
    pub fn leg_index(self) -> usize {
        match self {
            ViolationSite::Axis(a) => a as usize / 3,
            ViolationSite::Leg(l) => l as usize,
        }
    }
}

/// One broken rule: where, the offending value and the limit (SI units of
/// the rule: m, m/s, m/s², A or N; NaN stays NaN).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Violation {
    /// The rule.
    pub rule: Rule,
    /// The axis or leg.
    pub site: ViolationSite,
    /// The value that broke it.
    pub value: f64,
    /// The limit it broke.
    pub limit: f64,
}

impl Violation {
    /// The telemetry event for this violation: leg number 1–6, the rule's
    /// name, and the offending value.
    pub fn event(&self) -> octopus_telemetry::EventRecord {
        octopus_telemetry::EventRecord {
            leg: self.site.leg_index() as u8 + 1,
            kind: self.rule.name(),
            value: self.value,
        }
    }
}
