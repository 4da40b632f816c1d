//! Per-leg contact detection on the body-frame foot force: touchdown along
//! body +y (the ground pushes the foot up), obstacle along a horizontal
//! direction opposite to the walking direction (the obstacle pushes the foot
//! back). Each is a threshold with hysteresis and a debounce.

use octopus_kinematics::{LEG_COUNT, Vec3};

use crate::config::ContactConfig;

/// What happened to one leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContactEventKind {
    /// Vertical force rose above `touchdown_on_n` (debounced).
    Touchdown,
    /// Vertical force fell below `touchdown_off_n` after a touchdown.
    LiftOff,
    /// Force along the obstacle direction rose above `obstacle_on_n`.
    Obstacle,
    /// It fell below `obstacle_off_n` after an obstacle.
    ObstacleCleared,
}

/// One detection event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEvent {
    /// Leg index 0–5 (leg number − 1).
    pub leg: usize,
    /// What happened.
    pub kind: ContactEventKind,
    /// Cycle at which the event fired (the debounce was satisfied).
    pub cycle: u64,
    /// First cycle of the run of samples past the threshold that fired it
    /// (`cycle − debounce_cycles + 1`).
    pub crossed_cycle: u64,
    /// The force along the channel's axis at `cycle` (N): body +y for
    /// touchdown and lift-off, the obstacle direction for the others.
    pub force_n: f64,
}

impl std::fmt::Display for ContactEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "leg {}: {:?} at cycle {} (threshold crossed at {}), {:.0} N",
            self.leg + 1,
            self.kind,
            self.cycle,
            self.crossed_cycle,
            self.force_n
        )
    }
}

/// Most events one cycle can produce: two channels per leg, one event each.
pub const MAX_EVENTS_PER_CYCLE: usize = 2 * LEG_COUNT;

/// The events of one cycle, fixed capacity (no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEvents {
    items: [ContactEvent; MAX_EVENTS_PER_CYCLE],
    len: usize,
}

impl Default for ContactEvents {
    fn default() -> Self {
        ContactEvents {
            items: [ContactEvent {
                leg: 0,
                kind: ContactEventKind::Touchdown,
                cycle: 0,
                crossed_cycle: 0,
                force_n: 0.0,
            }; MAX_EVENTS_PER_CYCLE],
            len: 0,
        }
    }
}

impl ContactEvents {
    /// The events, in leg order, touchdown channel before obstacle channel.
    pub fn as_slice(&self) -> &[ContactEvent] {
        &self.items[..self.len]
    }

    /// Iterates over the events.
    pub fn iter(&self) -> impl Iterator<Item = &ContactEvent> {
        self.as_slice().iter()
    }

    /// Number of events.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there were none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn clear(&mut self) {
        self.len = 0;
    }

    fn push(&mut self, e: ContactEvent) {
        // Capacity is exactly two channels × six legs, one event each per cycle.
        self.items[self.len] = e;
        self.len += 1;
    }
}

/// A threshold with hysteresis and debounce.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Hysteresis {
    on_n: f64,
    off_n: f64,
    active: bool,
    /// Consecutive samples past the threshold that would change the state.
    run: u32,
    run_start: u64,
}

impl Hysteresis {
    fn new(on_n: f64, off_n: f64) -> Self {
        Hysteresis {
            on_n,
            off_n,
            active: false,
            run: 0,
            run_start: 0,
        }
    }

    /// Feeds one sample; `Some(true)` when it switched on, `Some(false)` off.
    /// NaN never counts towards a change (it compares false both ways).
    fn update(&mut self, value: f64, cycle: u64, debounce: u32) -> Option<(bool, u64)> {
        let pushing = if self.active {
            value < self.off_n
        } else {
            value > self.on_n
        };
        if !pushing {
            self.run = 0;
            return None;
        }
        if self.run == 0 {
            self.run_start = cycle;
        }
        self.run += 1;
        if self.run < debounce {
            return None;
        }
        self.active = !self.active;
        self.run = 0;
        Some((self.active, self.run_start))
    }

    fn reset(&mut self) {
        self.active = false;
        self.run = 0;
    }
}

/// The contact state of one leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LegContact {
    /// On the ground (touchdown seen, no lift-off since).
    pub touchdown: bool,
    /// Blocked by an obstacle (obstacle seen, not cleared since).
    pub obstacle: bool,
}

/// Checks that a direction is finite, non-zero and horizontal (no body-y
/// part), and returns it normalised.
pub(crate) fn horizontal_unit(d: [f64; 3]) -> Result<Vec3, String> {
    let v = Vec3::from(d);
    let n = v.norm();
    if !n.is_finite() || n < 1e-9 {
        return Err(format!(
            "must be a finite, non-zero vector (got [{}, {}, {}])",
            d[0], d[1], d[2]
        ));
    }
    if (v.y / n).abs() > 1e-6 {
        return Err(format!(
            "must be horizontal in the body frame (y = 0), since body y is the touchdown axis (got [{}, {}, {}])",
            d[0], d[1], d[2]
        ));
    }
    Ok(v / n)
}

/// Why a detector setting was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContactError {
    /// No such leg.
    #[error("leg index {0} does not exist (0 to 5)")]
    NoSuchLeg(usize),
    /// The obstacle direction is unusable.
    #[error("leg {leg}: obstacle direction {rule}")]
    Direction {
        /// Leg number 1–6 (0: all legs, from the walking direction).
        leg: usize,
        /// The rule broken.
        rule: String,
    },
}

/// Contact detection for the six legs.
#[derive(Debug, Clone)]
pub struct ContactDetector {
    debounce: u32,
    touchdown: [Hysteresis; LEG_COUNT],
    obstacle: [Hysteresis; LEG_COUNT],
    direction: [Vec3; LEG_COUNT],
    events: ContactEvents,
}

impl ContactDetector {
    /// A detector for a validated config; every leg starts in the air and unblocked.
    pub fn new(config: &ContactConfig) -> Self {
        let dir = horizontal_unit(config.obstacle_direction)
            .expect("contact.obstacle_direction was validated");
        ContactDetector {
            debounce: config.debounce_cycles,
            touchdown: [Hysteresis::new(config.touchdown_on_n, config.touchdown_off_n); LEG_COUNT],
            obstacle: [Hysteresis::new(config.obstacle_on_n, config.obstacle_off_n); LEG_COUNT],
            direction: [dir; LEG_COUNT],
            events: ContactEvents::default(),
        }
    }

    /// Sets leg `leg`'s obstacle direction (body frame, horizontal, opposite
    /// to where that foot is moving); normalised.
    pub fn set_obstacle_direction(
        &mut self,
        leg: usize,
        direction: Vec3,
    ) -> Result<(), ContactError> {
        if leg >= LEG_COUNT {
            return Err(ContactError::NoSuchLeg(leg));
        }
        self.direction[leg] = horizontal_unit(direction.into())
            .map_err(|rule| ContactError::Direction { leg: leg + 1, rule })?;
        Ok(())
    }

    /// Leg `leg`'s obstacle direction.
    pub fn obstacle_direction(&self, leg: usize) -> Vec3 {
        self.direction[leg]
    }

    /// Sets every leg's obstacle direction from the body's horizontal walking
    /// direction: an obstacle pushes the foot the opposite way.
    pub fn set_walking_direction(&mut self, walking_body: Vec3) -> Result<(), ContactError> {
        let back = horizontal_unit((-walking_body).into())
            .map_err(|rule| ContactError::Direction { leg: 0, rule })?;
        self.direction = [back; LEG_COUNT];
        Ok(())
    }

    /// Forgets leg `leg`'s state (in the air, unblocked, no debounce run), e.g.
    /// when the gait knows better.
    pub fn reset_leg(&mut self, leg: usize) {
        self.touchdown[leg].reset();
        self.obstacle[leg].reset();
    }

    /// Sets leg `leg`'s state without an event (e.g. standing at start-up,
    /// so the loaded feet do not report a touchdown), and clears its debounce runs.
    pub fn set_state(&mut self, leg: usize, state: LegContact) {
        self.reset_leg(leg);
        self.touchdown[leg].active = state.touchdown;
        self.obstacle[leg].active = state.obstacle;
    }

    /// The current state of leg `leg`.
    pub fn state(&self, leg: usize) -> LegContact {
        LegContact {
            touchdown: self.touchdown[leg].active,
            obstacle: self.obstacle[leg].active,
        }
    }

    /// Feeds one cycle of body-frame foot forces (the force the environment
    /// applies to each foot); returns the events this cycle produced.
    pub fn update(&mut self, cycle: u64, forces_body_n: &[Vec3; LEG_COUNT]) -> &ContactEvents {
        self.events.clear();
        for (leg, f) in forces_body_n.iter().enumerate() {
            let channels = [
                (
                    &mut self.touchdown[leg],
                    f.y,
                    ContactEventKind::Touchdown,
                    ContactEventKind::LiftOff,
                ),
                (
                    &mut self.obstacle[leg],
                    f.dot(&self.direction[leg]),
                    ContactEventKind::Obstacle,
                    ContactEventKind::ObstacleCleared,
                ),
            ];
            for (h, value, on, off) in channels {
                if let Some((active, start)) = h.update(value, cycle, self.debounce) {
                    self.events.push(ContactEvent {
                        leg,
                        kind: if active { on } else { off },
                        cycle,
                        crossed_cycle: start,
                        force_n: value,
                    });
                }
            }
        }
        &self.events
    }

    /// The events of the last [`Self::update`].
    pub fn events(&self) -> &ContactEvents {
        &self.events
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ContactEventKind::*;

    fn detector(debounce: u32) -> ContactDetector {
        ContactDetector::new(&ContactConfig {
            debounce_cycles: debounce,
            ..ContactConfig::default()
        })
    }

    /// Feeds leg 2 (index 1) a sequence of (fy, fz); returns (cycle, kind) of all events.
    fn run(d: &mut ContactDetector, seq: &[(f64, f64)]) -> Vec<(u64, u64, ContactEventKind)> {
        let mut out = Vec::new();
        for (k, &(fy, fz)) in seq.iter().enumerate() {
            let mut f = [Vec3::zeros(); LEG_COUNT];
            f[1] = Vec3::new(0.0, fy, fz);
            for e in d.update(k as u64, &f).iter() {
                assert_eq!(e.leg, 1);
                out.push((e.cycle, e.crossed_cycle, e.kind));
            }
        }
        out
    }

    #[test]
    fn touchdown_and_lift_off_with_hysteresis_and_debounce() {
        let mut d = detector(3);
        let fy = [
            0.0, 1200.0, 1200.0, 900.0, // 2 above, then a dip: run broken
            1100.0, 1100.0, 1100.0, // cycles 4, 5, 6: fires at 6, crossed at 4
            500.0, 150.0, 90.0,  // in the hysteresis band, then one below
            120.0, // run broken (above off)
            50.0, 0.0, -20.0, // cycles 11, 12, 13: lift-off at 13
            1000.0, 1000.0, 1000.0, // exactly on the threshold: not above
        ];
        let seq: Vec<_> = fy.iter().map(|&y| (y, 0.0)).collect();
        let ev = run(&mut d, &seq);
        assert_eq!(ev, vec![(6, 4, Touchdown), (13, 11, LiftOff)]);
        assert!(!d.state(1).touchdown);
        // The event carries the force at the firing cycle.
        let mut f = [Vec3::zeros(); LEG_COUNT];
        f[2] = Vec3::new(0.0, 1234.0, 0.0);
        let mut d = detector(1);
        let e = d.update(41, &f).as_slice()[0];
        assert_eq!(e.force_n, 1234.0);
        assert_eq!(
            e.to_string(),
            "leg 3: Touchdown at cycle 41 (threshold crossed at 41), 1234 N"
        );
    }

    #[test]
    fn debounce_one_fires_on_the_first_sample() {
        let mut d = detector(1);
        let ev = run(&mut d, &[(0.0, 0.0), (1000.5, 0.0), (99.0, 0.0)]);
        assert_eq!(ev, vec![(1, 1, Touchdown), (2, 2, LiftOff)]);
    }

    #[test]
    fn obstacle_uses_the_direction_opposite_to_walking() {
        let mut d = detector(2);
        // Default direction +z: a backward push of 850 N is an obstacle,
        // a forward pull of 850 N (−z) is not.
        let ev = run(
            &mut d,
            &[
                (0.0, -850.0),
                (0.0, -850.0),
                (0.0, 850.0),
                (0.0, 850.0),
                (0.0, 300.0),
                (0.0, 99.0),
                (0.0, 99.0),
            ],
        );
        assert_eq!(ev, vec![(3, 2, Obstacle), (6, 5, ObstacleCleared)]);

        // Walking to the right (+x): the obstacle pushes towards −x.
        let mut d = detector(1);
        d.set_obstacle_direction(1, Vec3::new(-2.0, 0.0, 0.0))
            .unwrap();
        assert_eq!(d.obstacle_direction(1), Vec3::new(-1.0, 0.0, 0.0));
        let mut f = [Vec3::zeros(); LEG_COUNT];
        f[1] = Vec3::new(0.0, 0.0, 900.0);
        assert!(d.update(0, &f).is_empty());
        f[1] = Vec3::new(-600.0, 0.0, -600.0);
        assert!(d.update(1, &f).is_empty(), "600 N along −x is below 800 N");
        f[1] = Vec3::new(-810.0, 0.0, 0.0);
        assert_eq!(d.update(2, &f).as_slice()[0].kind, Obstacle);
        assert!(d.state(1).obstacle);
    }

    #[test]
    fn touchdown_and_obstacle_are_independent_and_legs_too() {
        let mut d = detector(1);
        let mut f = [Vec3::zeros(); LEG_COUNT];
        f[0] = Vec3::new(0.0, 1500.0, 900.0);
        f[5] = Vec3::new(0.0, 1500.0, 0.0);
        let ev: Vec<_> = d.update(7, &f).iter().map(|e| (e.leg, e.kind)).collect();
        assert_eq!(ev, vec![(0, Touchdown), (0, Obstacle), (5, Touchdown)]);
        assert_eq!(
            d.state(0),
            LegContact {
                touchdown: true,
                obstacle: true
            }
        );
        assert_eq!(d.state(3), LegContact::default());
        // Every leg, both channels at once: the fixed capacity is exactly enough.
        let mut d = detector(1);
        let all = [Vec3::new(0.0, 2000.0, 2000.0); LEG_COUNT];
        assert_eq!(d.update(0, &all).len(), MAX_EVENTS_PER_CYCLE);
        assert_eq!(d.update(1, &all).len(), 0);
        assert_eq!(
            d.update(2, &[Vec3::zeros(); LEG_COUNT]).len(),
            MAX_EVENTS_PER_CYCLE
        );
        d.reset_leg(0);
        assert_eq!(d.state(0), LegContact::default());
    }

    #[test]
    fn walking_direction_sets_every_leg_and_state_can_be_preset() {
        let mut d = detector(1);
        // Walking diagonally forward-left: obstacles push back-right.
        d.set_walking_direction(Vec3::new(-1.0, 0.0, -1.0)).unwrap();
        let back = Vec3::new(1.0, 0.0, 1.0) / 2f64.sqrt();
        for leg in 0..LEG_COUNT {
            assert!((d.obstacle_direction(leg) - back).norm() < 1e-15);
        }
        assert!(d.set_walking_direction(Vec3::zeros()).is_err());
        // Standing at start-up: preset touchdown, so no event for loaded feet,
        // and unloading gives a lift-off.
        let standing = LegContact {
            touchdown: true,
            obstacle: false,
        };
        for leg in 0..LEG_COUNT {
            d.set_state(leg, standing);
        }
        let loaded = [Vec3::new(0.0, 1500.0, 0.0); LEG_COUNT];
        assert!(d.update(0, &loaded).is_empty());
        let mut f = loaded;
        f[3] = Vec3::zeros();
        let ev = d.update(1, &f);
        assert_eq!(ev.len(), 1);
        assert_eq!((ev.as_slice()[0].leg, ev.as_slice()[0].kind), (3, LiftOff));
    }

    #[test]
    fn bad_directions_and_legs_are_refused() {
        let mut d = detector(1);
        assert_eq!(
            d.set_obstacle_direction(6, Vec3::z()),
            Err(ContactError::NoSuchLeg(6))
        );
        let e = d
            .set_obstacle_direction(2, Vec3::new(0.0, 1.0, 0.0))
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("leg 3: obstacle direction must be horizontal"),
            "{e}"
        );
        assert!(
            d.set_obstacle_direction(2, Vec3::new(f64::NAN, 0.0, 1.0))
                .is_err()
        );
        // The old direction is kept after a refusal.
        assert_eq!(d.obstacle_direction(2), Vec3::z());
    }

    #[test]
    fn non_finite_force_never_changes_state() {
        let mut d = detector(1);
        let ev = run(&mut d, &[(f64::NAN, f64::NAN), (f64::INFINITY, 0.0)]);
        // +inf is a (huge) force above the threshold; NaN is nothing.
        assert_eq!(ev, vec![(1, 1, Touchdown)]);
        let ev = run(&mut d, &[(f64::NAN, 0.0)]);
        assert!(ev.is_empty(), "NaN does not lift the foot off");
    }
}
