//! The per-cycle supervisor: the last stage before the drives.

use octopus_bus::BusFeedback;
use octopus_bus::cia402::Cia402State;
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;

use crate::config::{ConfigError, SafetyConfig};
use crate::shaping::AxisLimits;
use crate::violation::{Reaction, Rule, Violation, ViolationSite};
use crate::{AXES, LEGS};

/// Violations one cycle reports; more are counted in
/// [`SupervisedTargets::violations_lost`].
pub const MAX_VIOLATIONS: usize = 8;

/// Tolerance on "outside the physical stroke" (m): IK of a pose exactly at a
/// stroke end may round a hair beyond it.
const STROKE_TOLERANCE_M: f64 = 1e-6;

/// Sites with their own rule state: 18 axes then 6 legs.
const SITES: usize = AXES + LEGS;

/// One cycle's input.
#[derive(Debug, Clone, Copy)]
pub struct SupervisorInput<'a> {
    /// What the gait and the inverse kinematics want (m); may hold NaN/inf.
    pub desired_m: &'a [f64; AXES],
    /// The feedback read this cycle.
    pub feedback: &'a BusFeedback,
    /// Estimated force of the environment on each foot, body frame (N); may be NaN.
    pub foot_force_n: &'a [Vec3; LEGS],
    /// Per leg: the inverse kinematics failed for this cycle's foot target.
    pub ik_failed: [bool; LEGS],
}

/// The supervisor's overall verdict for a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The desired targets went through unchanged.
    Pass,
    /// Some targets were shaped to the speed/acceleration/margin limits.
    Limited,
    /// Latched hold (cause in the command path): every axis comes to rest;
    /// or some axes held by [`Supervisor::hold_axes`] (`latched` is `None` then).
    Hold,
    /// Latched stop (cause in the mechanism/feedback): every axis comes to rest.
    Stop,
}

/// What goes to the drives this cycle, and why.
#[derive(Debug, Clone, Copy)]
pub struct SupervisedTargets {
    /// Targets to send (m): inside the stroke window, within the speed and
    /// acceleration limits of the last targets.
    pub targets_m: [f64; AXES],
    /// Their rates (m/s).
    pub rates_m_s: [f64; AXES],
    /// The verdict.
    pub verdict: Verdict,
    /// The violation that latched the current hold/stop, if any.
    pub latched: Option<Violation>,
    violations: [Violation; MAX_VIOLATIONS],
    count: u8,
    /// Violations of this cycle that did not fit.
    pub violations_lost: u8,
}

impl SupervisedTargets {
    /// Violations that started this cycle (each rule and site is reported on
    /// the cycle it begins, not again while it persists).
    pub fn violations(&self) -> &[Violation] {
        &self.violations[..self.count as usize]
    }

    fn push(&mut self, v: Violation) {
        if (self.count as usize) < MAX_VIOLATIONS {
            self.violations[self.count as usize] = v;
            self.count += 1;
        } else {
            self.violations_lost = self.violations_lost.saturating_add(1);
        }
    }
}

/// Why a supervisor could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SupervisorError {
    /// The configuration broke a rule.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The control period is not a positive finite number.
    #[error("control period {dt_s} s: must be a finite number > 0")]
    Period {
        /// The period given.
        dt_s: f64,
    },
}

/// Checks every cycle's targets and feedback; holds or stops on a violation.
///
/// The drive interpolates targets at the fixed bus period, so the limits use
/// the nominal period given at construction, not the measured loop time.
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SafetyConfig,
    limits: [AxisLimits; AXES],
    /// Physical strokes (no margin) (m).
    strokes_m: [(f64, f64); AXES],
    following: [u32; AXES],
    current: [u32; AXES],
    force: [u32; LEGS],
    /// Per axis: the position read last cycle (NaN: none yet) and the
    /// target sent when that reading last changed (frozen-feedback rule).
    seen_position_m: [f64; AXES],
    target_at_change_m: [f64; AXES],
    /// Per site, the rules active last cycle (bit = `Rule as u16`).
    active: [u16; SITES],
    latched: Option<Violation>,
    /// Per axis: the last step was shaped (the target lags the desired one).
    lagging: [bool; AXES],
    /// Per axis: held by request of the fault machine (see [`Supervisor::hold_axes`]).
    axis_hold: [bool; AXES],
    out: SupervisedTargets,
}

impl Supervisor {
    /// Builds the supervisor for `robot` at control period `dt_s`, starting at
    /// rest at `start_m` (normally the measured lengths); allocates nothing.
    pub fn new(
        robot: &RobotDescription,
        config: SafetyConfig,
        dt_s: f64,
        start_m: &[f64; AXES],
    ) -> Result<Self, SupervisorError> {
        config.validate(robot, std::path::Path::new("<safety config>"))?;
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(SupervisorError::Period { dt_s });
        }
        let mut limits = [AxisLimits {
            lo_m: 0.0,
            hi_m: 0.0,
            max_speed_m_s: config.max_speed_m_s,
            max_accel_m_s2: config.max_accel_m_s2,
            dt_s,
        }; AXES];
        let mut strokes_m = [(0.0, 0.0); AXES];
        for (i, leg) in robot.legs.iter().enumerate() {
            for (a, s) in leg.geometry.strokes().iter().enumerate() {
                let ax = i * 3 + a;
                strokes_m[ax] = (s.min_m, s.max_m);
                limits[ax].lo_m = s.min_m + config.stroke_margin_m;
                limits[ax].hi_m = s.max_m - config.stroke_margin_m;
            }
        }
        let mut s = Supervisor {
            config,
            limits,
            strokes_m,
            following: [0; AXES],
            current: [0; AXES],
            force: [0; LEGS],
            seen_position_m: [f64::NAN; AXES],
            target_at_change_m: [0.0; AXES],
            active: [0; SITES],
            latched: None,
            lagging: [false; AXES],
            axis_hold: [false; AXES],
            out: SupervisedTargets {
                targets_m: [0.0; AXES],
                rates_m_s: [0.0; AXES],
                verdict: Verdict::Pass,
                latched: None,
                violations: [Violation {
                    rule: Rule::Stroke,
                    site: ViolationSite::Axis(0),
                    value: 0.0,
                    limit: 0.0,
                }; MAX_VIOLATIONS],
                count: 0,
                violations_lost: 0,
            },
        };
        s.track(start_m);
        Ok(s)
    }

    /// The configuration in force.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The limits of axis `ax`.
    pub fn axis_limits(&self, ax: usize) -> &AxisLimits {
        &self.limits[ax]
    }

    /// The last output.
    pub fn last(&self) -> &SupervisedTargets {
        &self.out
    }

    /// The violation that latched a hold/stop, if any.
    pub fn latched(&self) -> Option<Violation> {
        self.latched
    }

    /// While the drives are off: the targets follow `measured_m` at rest so
    /// that enabling starts without a jump. Non-finite values keep the last
    /// target. Does not clear a latched hold.
    pub fn track(&mut self, measured_m: &[f64; AXES]) {
        for (ax, m) in measured_m.iter().enumerate() {
            if m.is_finite() {
                self.out.targets_m[ax] = *m;
            }
            self.out.rates_m_s[ax] = 0.0;
        }
        self.lagging = [false; AXES];
        self.following = [0; AXES];
        self.current = [0; AXES];
        self.force = [0; LEGS];
        self.seen_position_m = [f64::NAN; AXES];
    }

    /// Clears a latched hold/stop and every axis hold (after the fault
    /// machine accepted a reset). Motion resumes from the held targets: the
    /// gait must start from them.
    pub fn release(&mut self) {
        self.latched = None;
        self.axis_hold = [false; AXES];
        self.active = [0; SITES];
        self.following = [0; AXES];
        self.current = [0; AXES];
        self.force = [0; LEGS];
        self.seen_position_m = [f64::NAN; AXES];
    }

    /// This cycle's feedback is stale (the bus exchange failed and the last
    /// good reading is passed again): the frozen-feedback rule re-references
    /// on the next fresh reading instead of counting the stale ones.
    pub fn feedback_stale(&mut self) {
        self.seen_position_m = [f64::NAN; AXES];
    }

    /// Holds the axes set in `mask` from the next cycle on, until
    /// [`Supervisor::release`]: they come to rest (rate-limited) and stay,
    /// whatever their desired targets; the other axes go on. Feed it
    /// [`crate::Reactions::held_axes`] after every fault event.
    pub fn hold_axes(&mut self, mask: &[bool; AXES]) {
        for (h, m) in self.axis_hold.iter_mut().zip(mask) {
            *h |= *m;
        }
    }

    /// Holds every axis (a fault-machine `Halt`), as [`Supervisor::hold_axes`].
    pub fn hold_all(&mut self) {
        self.axis_hold = [true; AXES];
    }

    /// Which axes are held by [`Supervisor::hold_axes`].
    pub fn held_axes(&self) -> &[bool; AXES] {
        &self.axis_hold
    }

    fn report(
        &mut self,
        rule: Rule,
        site: ViolationSite,
        value: f64,
        limit: f64,
        now: &mut [u16; SITES],
    ) {
        let idx = match site {
            ViolationSite::Axis(a) => a as usize,
            ViolationSite::Leg(l) => AXES + l as usize,
        };
        let bit = 1u16 << (rule as u16);
        now[idx] |= bit;
        let v = Violation {
            rule,
            site,
            value,
            limit,
        };
        if self.active[idx] & bit == 0 {
            self.out.push(v);
        }
        if rule.reaction() != Reaction::Limit && self.latched.is_none() {
            self.latched = Some(v);
        }
    }

    /// One cycle: checks `input` and returns the targets to send.
    pub fn check(&mut self, input: &SupervisorInput<'_>) -> &SupervisedTargets {
        self.out.count = 0;
        self.out.violations_lost = 0;
        let mut now = [0u16; SITES];
        let mut limited = false;
        let cfg = self.config;
        // Feedback and forces first: they can latch a stop before any target moves.
        for ax in 0..AXES {
            let fb = &input.feedback.axes[ax];
            let site = ViolationSite::Axis(ax as u8);
            let bad = [fb.position_m, fb.velocity_m_s, fb.current_a]
                .into_iter()
                .find(|x| !x.is_finite());
            if let Some(x) = bad {
                self.report(Rule::NonFiniteFeedback, site, x, f64::INFINITY, &mut now);
                continue;
            }
            let enabled = fb.status_word.state() == Cia402State::OperationEnabled;
            let err = (self.out.targets_m[ax] - fb.position_m).abs();
            self.following[ax] = if enabled && err > cfg.following_error_m {
                self.following[ax].saturating_add(1)
            } else {
                0
            };
            if self.following[ax] >= cfg.following_error_cycles {
                self.report(
                    Rule::FollowingError,
                    site,
                    err,
                    cfg.following_error_m,
                    &mut now,
                );
            }
            let i = fb.current_a.abs();
            self.current[ax] = if enabled && i > cfg.current_limit_a {
                self.current[ax].saturating_add(1)
            } else {
                0
            };
            if self.current[ax] >= cfg.current_cycles {
                self.report(
                    Rule::OverCurrent,
                    site,
                    fb.current_a,
                    cfg.current_limit_a,
                    &mut now,
                );
            }
            // Frozen feedback: the reading has not changed by a single bit
            // since the target was `target_at_change_m`.
            if !enabled || fb.position_m != self.seen_position_m[ax] {
                self.seen_position_m[ax] = fb.position_m;
                self.target_at_change_m[ax] = self.out.targets_m[ax];
            } else {
                let travel = (self.out.targets_m[ax] - self.target_at_change_m[ax]).abs();
                if travel > cfg.frozen_feedback_m {
                    self.report(
                        Rule::FrozenFeedback,
                        site,
                        travel,
                        cfg.frozen_feedback_m,
                        &mut now,
                    );
                }
            }
        }
        for leg in 0..LEGS {
            let site = ViolationSite::Leg(leg as u8);
            let f = input.foot_force_n[leg];
            let n = f.norm();
            if !n.is_finite() {
                self.force[leg] = 0;
                self.report(Rule::NonFiniteForce, site, n, f64::INFINITY, &mut now);
            } else {
                self.force[leg] = if n > cfg.max_foot_force_n {
                    self.force[leg].saturating_add(1)
                } else {
                    0
                };
                if self.force[leg] >= cfg.foot_force_cycles {
                    self.report(Rule::FootForce, site, n, cfg.max_foot_force_n, &mut now);
                }
            }
            if input.ik_failed[leg] {
                self.report(Rule::IkFailed, site, leg as f64, 0.0, &mut now);
            }
        }
        // The desired targets.
        for ax in 0..AXES {
            let site = ViolationSite::Axis(ax as u8);
            let d = input.desired_m[ax];
            let lim = self.limits[ax];
            let (smin, smax) = self.strokes_m[ax];
            let p = self.out.targets_m[ax];
            let v = self.out.rates_m_s[ax];
            if !d.is_finite() {
                self.report(Rule::NonFiniteTarget, site, d, 0.0, &mut now);
                continue;
            }
            if d < smin - STROKE_TOLERANCE_M {
                self.report(Rule::Stroke, site, d, smin, &mut now);
            } else if d > smax + STROKE_TOLERANCE_M {
                self.report(Rule::Stroke, site, d, smax, &mut now);
            }
            let jump = (d - p).abs();
            if jump > cfg.max_jump_m {
                self.report(Rule::Continuity, site, jump, cfg.max_jump_m, &mut now);
            }
            let want = (d - p) / lim.dt_s;
            if want.abs() > lim.max_speed_m_s {
                self.report(
                    Rule::Velocity,
                    site,
                    want.abs(),
                    lim.max_speed_m_s,
                    &mut now,
                );
            }
            let dv = (want - v).abs() / lim.dt_s;
            if dv > lim.max_accel_m_s2 {
                self.report(Rule::Acceleration, site, dv, lim.max_accel_m_s2, &mut now);
            }
        }
        self.active = now;
        // Shape: toward the desired targets, or to rest when latched.
        let hold = self.latched.is_some();
        for ax in 0..AXES {
            let d = input.desired_m[ax];
            let p = self.out.targets_m[ax];
            let v = self.out.rates_m_s[ax];
            let goal = if hold || self.axis_hold[ax] || !d.is_finite() {
                None
            } else {
                Some(d)
            };
            let (p2, _, shaped) = self.limits[ax].step(p, v, goal, self.lagging[ax]);
            self.lagging[ax] = shaped;
            limited |= shaped;
            self.out.rates_m_s[ax] = (p2 - p) / self.limits[ax].dt_s;
            self.out.targets_m[ax] = p2;
        }
        self.out.latched = self.latched;
        self.out.verdict = match self.latched {
            Some(v) if v.rule.reaction() == Reaction::Stop => Verdict::Stop,
            Some(_) => Verdict::Hold,
            None if self.axis_hold.iter().any(|h| *h) => Verdict::Hold,
            None if limited => Verdict::Limited,
            None => Verdict::Pass,
        };
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use octopus_bus::cia402::StatusWord;

    /// Standing lengths of the left front leg, repeated (well inside the strokes).
    const STAND: [f64; 3] = [0.829115, 0.824391, 0.864024];

    struct Rig {
        sup: Supervisor,
        desired: [f64; AXES],
        fb: BusFeedback,
        force: [Vec3; LEGS],
        ik: [bool; LEGS],
    }

    impl Rig {
        fn new() -> Rig {
            Rig::with(SafetyConfig::for_robot(&RobotDescription::octopus3()))
        }

        /// With the frozen-feedback rule at 0.5 mm (ten times the default),
        /// for the hand-derived ramps below.
        fn frozen_at_half_a_millimetre() -> Rig {
            let robot = RobotDescription::octopus3();
            Rig::with(SafetyConfig {
                frozen_feedback_m: 0.0005,
                ..SafetyConfig::for_robot(&robot)
            })
        }

        fn with(cfg: SafetyConfig) -> Rig {
            let robot = RobotDescription::octopus3();
            let start: [f64; AXES] = std::array::from_fn(|a| STAND[a % 3]);
            let mut fb = BusFeedback::default();
            for (a, f) in fb.axes.iter_mut().enumerate() {
                f.position_m = start[a];
                f.status_word = StatusWord(StatusWord::encode(Cia402State::OperationEnabled));
            }
            Rig {
                sup: Supervisor::new(&robot, cfg, 0.001, &start).unwrap(),
                desired: start,
                fb,
                force: [Vec3::new(0.0, 500.0, 0.0); LEGS],
                ik: [false; LEGS],
            }
        }

        fn run(&mut self) -> SupervisedTargets {
            *self.sup.check(&SupervisorInput {
                desired_m: &self.desired,
                feedback: &self.fb,
                foot_force_n: &self.force,
                ik_failed: self.ik,
            })
        }
    }

    #[test]
    fn a_smooth_motion_passes_unchanged() {
        let mut r = Rig::new();
        // 0.1 m/s on axis 4 starting from rest: 1e-4 m per cycle, Δv = 0.1 m/s
        // in the first cycle would be 100 m/s², so ramp: v_k = k·0.005 m/s.
        let mut v = 0.0;
        for k in 1..=20 {
            v = (k as f64 * 0.005).min(0.1);
            r.desired[4] += v * 0.001;
            // The drive follows, one cycle behind (a reading that never moved
            // while the target travels is frozen feedback).
            r.fb.axes[4].position_m = r.sup.last().targets_m[4];
            let out = r.run();
            assert_eq!(out.verdict, Verdict::Pass, "cycle {k}");
            assert_eq!(out.targets_m[4], r.desired[4]);
            assert!(out.violations().is_empty());
        }
        assert!((r.sup.last().rates_m_s[4] - v).abs() < 1e-9);
    }

    #[test]
    fn an_overspeed_is_shaped_and_reported_once() {
        let mut r = Rig::new();
        r.desired[0] += 0.002; // 2 m/s wanted; not a jump (< 5 mm)
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Limited);
        let rules: Vec<Rule> = out.violations().iter().map(|v| v.rule).collect();
        assert_eq!(rules, [Rule::Velocity, Rule::Acceleration]);
        // The first cycle may only reach a·dt: 13.8 m/s² · 1 ms → 13.8 mm/s.
        let a = r.sup.config().max_accel_m_s2;
        assert!((out.rates_m_s[0] - a * 0.001).abs() < 1e-9);
        let out = r.run();
        assert!(
            out.violations().is_empty(),
            "still shaping, not reported again"
        );
        assert_eq!(out.verdict, Verdict::Limited);
    }

    #[test]
    fn a_jump_holds_and_latches() {
        let mut r = Rig::new();
        r.desired[7] += 0.01;
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Hold);
        let v = out.latched.unwrap();
        assert_eq!(v.rule, Rule::Continuity);
        assert_eq!(v.site, ViolationSite::Axis(7));
        assert!((v.value - 0.01).abs() < 1e-12 && v.limit == 0.005);
        assert_eq!(out.targets_m[7], STAND[1], "nothing moved");
        // Even a good desired target stays held until released.
        r.desired[7] = STAND[1] + 1e-5;
        assert_eq!(r.run().targets_m[7], STAND[1]);
        r.sup.release();
        assert_eq!(r.run().targets_m[7], STAND[1] + 1e-5);
    }

    #[test]
    fn a_hold_decelerates_within_the_limit() {
        let mut r = Rig::new();
        for _ in 0..100 {
            r.desired[0] += 0.0001;
            // An ideal drive: the measured length is the last target.
            r.fb.axes[0].position_m = r.run().targets_m[0];
        }
        let v0 = r.sup.last().rates_m_s[0];
        assert!((v0 - 0.1).abs() < 1e-6, "at speed: {v0}");
        r.desired[0] = f64::NAN;
        let a = r.sup.config().max_accel_m_s2;
        let mut prev = v0;
        let mut n = 0;
        loop {
            let out = r.run();
            assert_eq!(out.verdict, Verdict::Hold);
            let v = out.rates_m_s[0];
            assert!(prev - v <= a * 0.001 + 1e-9 && v <= prev);
            n += 1;
            if v == 0.0 {
                break;
            }
            prev = v;
        }
        // 0.1 m/s at 13.8 m/s² ≈ 7.2 ms.
        assert_eq!(n, (0.1 / (a * 0.001)).ceil() as usize);
        assert_eq!(r.sup.latched().unwrap().rule, Rule::NonFiniteTarget);
    }

    #[test]
    fn outside_the_stroke_holds_inside_the_margin_limits() {
        let mut r = Rig::new();
        // Walk axis 0 slowly to 0.3 mm above its minimum (0.676 + 0.0003).
        r.sup.track(&std::array::from_fn(|a| {
            if a == 0 { 0.6768 } else { STAND[a % 3] }
        }));
        r.desired[0] = 0.6763;
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Limited, "in the margin: shaped");
        assert!(out.targets_m[0] >= 0.677 - 1e-12 || out.targets_m[0] >= 0.6768);
        r.desired[0] = 0.6755;
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Hold);
        let v = out.latched.unwrap();
        assert_eq!((v.rule, v.limit), (Rule::Stroke, 0.676));
    }

    #[test]
    fn following_error_needs_n_cycles_and_stops() {
        let mut r = Rig::new();
        let n = r.sup.config().following_error_cycles;
        r.fb.axes[10].position_m += 0.006;
        for k in 1..n {
            assert_eq!(r.run().verdict, Verdict::Pass, "cycle {k}");
        }
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Stop);
        let v = out.latched.unwrap();
        assert_eq!(
            (v.rule, v.site),
            (Rule::FollowingError, ViolationSite::Axis(10))
        );
        assert!((v.value - 0.006).abs() < 1e-9);
    }

    #[test]
    fn a_frozen_reading_stops_once_the_target_has_moved_half_a_millimetre() {
        // Axis 7's target ramps at 50 mm/s (0.05 mm per cycle) while its
        // reading stays bit-for-bit the same. By hand: the sent target lags
        // the ramp by the acceleration limit's v²/2a = 0.05²/(2·13.8) m
        // ≈ 0.09 mm, so after j cycles it has travelled 0.05·j − 0.09 mm,
        // more than 0.5 mm from j = 12 on; the rule checks the target sent
        // the cycle before, so it trips on cycle 13.
        let mut r = Rig::frozen_at_half_a_millimetre();
        let start = r.desired[7];
        let mut tripped = None;
        for k in 1..=100 {
            r.desired[7] = start + 0.00005 * k as f64;
            let out = r.run();
            if let Some(v) = out
                .violations()
                .iter()
                .find(|v| v.rule == Rule::FrozenFeedback)
            {
                tripped = Some((k, *v));
                break;
            }
        }
        let (k, v) = tripped.expect("frozen feedback reported");
        assert_eq!(v.site, ViolationSite::Axis(7));
        assert_eq!(k, 13, "{v:?}");
        assert!(v.value > 0.0005 && v.value <= 0.0005 + 0.00005, "{v:?}");
        assert_eq!(r.sup.latched().unwrap().rule, Rule::FrozenFeedback);
        assert_eq!(Rule::FrozenFeedback.reaction(), Reaction::Stop);
    }

    #[test]
    fn by_default_a_frozen_reading_stops_after_a_twentieth_of_a_millimetre() {
        // The same ramp with the default 0.05 mm. By hand: from rest the
        // acceleration limit (13.8 m/s², 0.0138 mm per cycle² at 1 kHz)
        // lets the sent target move 0.0138, 0.0276, 0.0414 mm in the first
        // three cycles: 0.0414 mm after two, 0.0828 mm after three. The
        // rule sees the target sent the cycle before, so it trips on
        // cycle 4 with 0.0828 mm.
        let mut r = Rig::new();
        let a_dt2 = r.sup.config().max_accel_m_s2 * 1e-6;
        let start = r.desired[7];
        let tripped = (1..=100).find_map(|k| {
            r.desired[7] = start + 0.00005 * k as f64;
            let out = r.run();
            out.violations()
                .iter()
                .find(|v| v.rule == Rule::FrozenFeedback)
                .map(|v| (k, *v))
        });
        let (k, v) = tripped.expect("frozen feedback reported");
        assert_eq!(k, 4, "{v:?}");
        assert!((v.value - 6.0 * a_dt2).abs() < 1e-9, "{v:?}");
    }

    #[test]
    fn a_reading_that_moves_or_a_still_target_is_not_frozen() {
        // The reading follows the target (one cycle behind, as a drive does).
        let mut r = Rig::new();
        let start = r.desired[7];
        for k in 1..=1000 {
            r.fb.axes[7].position_m = r.sup.last().targets_m[7];
            r.desired[7] = start + 0.00005 * k as f64;
            assert!(
                r.run()
                    .violations()
                    .iter()
                    .all(|v| v.rule != Rule::FrozenFeedback),
                "cycle {k}"
            );
        }
        // Standing under load: the same reading for ever while nothing moves.
        let mut r = Rig::new();
        for _ in 0..5000 {
            assert_eq!(r.run().verdict, Verdict::Pass);
        }
        // A disabled drive's reading is not checked.
        let mut r = Rig::new();
        r.fb.axes[7].status_word = StatusWord(StatusWord::encode(Cia402State::SwitchOnDisabled));
        for k in 1..=200 {
            r.desired[7] = start + 0.00005 * k as f64;
            assert!(
                r.run()
                    .violations()
                    .iter()
                    .all(|v| v.rule != Rule::FrozenFeedback)
            );
        }
    }

    #[test]
    fn stale_feedback_during_a_frame_loss_is_not_frozen_feedback() {
        // Ten lost frames pass the last good reading again while the target
        // moves 0.05 mm per cycle (0.5 mm in all): not frozen. After the
        // loss the count starts from the first fresh reading.
        let mut r = Rig::frozen_at_half_a_millimetre();
        let start = r.desired[7];
        for k in 1..=10 {
            r.sup.feedback_stale();
            r.desired[7] = start + 0.00005 * k as f64;
            assert!(
                r.run()
                    .violations()
                    .iter()
                    .all(|v| v.rule != Rule::FrozenFeedback)
            );
        }
        for k in 11..=19 {
            r.desired[7] = start + 0.00005 * k as f64;
            assert!(
                r.run()
                    .violations()
                    .iter()
                    .all(|v| v.rule != Rule::FrozenFeedback),
                "cycle {k}"
            );
        }
    }

    #[test]
    fn following_error_of_a_disabled_drive_does_not_count() {
        let mut r = Rig::new();
        r.fb.axes[10].position_m += 0.05;
        r.fb.axes[10].status_word = StatusWord(StatusWord::encode(Cia402State::SwitchOnDisabled));
        for _ in 0..200 {
            assert_eq!(r.run().verdict, Verdict::Pass);
        }
    }

    #[test]
    fn a_current_spike_shorter_than_the_window_is_tolerated() {
        let mut r = Rig::new();
        let n = r.sup.config().current_cycles;
        let lim = r.sup.config().current_limit_a;
        r.fb.axes[3].current_a = -(lim + 0.5);
        for _ in 0..n - 1 {
            assert_eq!(r.run().verdict, Verdict::Pass);
        }
        r.fb.axes[3].current_a = 1.0;
        assert_eq!(r.run().verdict, Verdict::Pass, "counter restarts");
        r.fb.axes[3].current_a = -(lim + 0.5);
        for _ in 0..n - 1 {
            assert_eq!(r.run().verdict, Verdict::Pass);
        }
        let out = r.run();
        let v = out.latched.unwrap();
        assert_eq!(
            (v.rule, v.site, v.value),
            (Rule::OverCurrent, ViolationSite::Axis(3), -(lim + 0.5))
        );
        assert_eq!(out.verdict, Verdict::Stop);
    }

    #[test]
    fn foot_force_and_ik_failure_hold_per_leg() {
        let mut r = Rig::new();
        let n = r.sup.config().foot_force_cycles;
        r.force[2] = Vec3::new(0.0, 6000.0, 0.0);
        for _ in 0..n - 1 {
            assert_eq!(r.run().verdict, Verdict::Pass);
        }
        let v = r.run().latched.unwrap();
        assert_eq!((v.rule, v.site), (Rule::FootForce, ViolationSite::Leg(2)));
        let mut r = Rig::new();
        r.ik[5] = true;
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Hold);
        assert_eq!(out.latched.unwrap().site, ViolationSite::Leg(5));
        assert_eq!(out.latched.unwrap().event().leg, 6);
    }

    #[test]
    fn non_finite_feedback_or_force_latch_immediately() {
        let mut r = Rig::new();
        r.fb.axes[17].velocity_m_s = f64::NEG_INFINITY;
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Stop);
        assert_eq!(out.latched.unwrap().rule, Rule::NonFiniteFeedback);
        let mut r = Rig::new();
        r.force[0].z = f64::NAN;
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Hold);
        assert_eq!(out.latched.unwrap().rule, Rule::NonFiniteForce);
    }

    #[test]
    fn more_violations_than_fit_are_counted() {
        let mut r = Rig::new();
        r.desired = [f64::NAN; AXES];
        let out = r.run();
        assert_eq!(out.violations().len(), MAX_VIOLATIONS);
        assert_eq!(out.violations_lost as usize, AXES - MAX_VIOLATIONS);
    }

    #[test]
    fn held_axes_come_to_rest_while_the_others_go_on() {
        let mut r = Rig::new();
        let mut mask = [false; AXES];
        mask[3..6].copy_from_slice(&[true; 3]);
        r.sup.hold_axes(&mask);
        for _ in 0..10 {
            for d in r.desired.iter_mut() {
                *d += 1e-6;
            }
            let out = r.run();
            assert_eq!(out.verdict, Verdict::Hold);
            assert!(out.latched.is_none());
        }
        let out = *r.sup.last();
        for a in 0..AXES {
            let expect = if (3..6).contains(&a) {
                STAND[a % 3]
            } else {
                STAND[a % 3] + 1e-5
            };
            assert!(
                (out.targets_m[a] - expect).abs() < 1e-12,
                "axis {a}: {} vs {expect}",
                out.targets_m[a]
            );
        }
        r.sup.release();
        // 10 µm behind: 0.01 m/s in one cycle is within the limits, so the
        // released axes rejoin the desired targets at once.
        let out = r.run();
        assert_eq!(out.verdict, Verdict::Pass);
        assert_eq!(out.targets_m, r.desired);
    }

    #[test]
    fn bad_period_is_refused() {
        let robot = RobotDescription::octopus3();
        let e = Supervisor::new(&robot, SafetyConfig::for_robot(&robot), 0.0, &[0.8; AXES])
            .unwrap_err();
        assert_eq!(e, SupervisorError::Period { dt_s: 0.0 });
    }
}
