//! Rate- and acceleration-limited motion of one axis inside its stroke
//! window, with a braking guarantee: from every state it produces, the axis
//! can still come to rest inside the window without breaking a limit.

/// The limits of one axis for one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    /// Lowest allowed target (stroke minimum + margin) (m).
    pub lo_m: f64,
    /// Highest allowed target (stroke maximum − margin) (m).
    pub hi_m: f64,
    /// Largest |target rate| (m/s).
    pub max_speed_m_s: f64,
    /// Largest |change of the target rate| per second (m/s²).
    pub max_accel_m_s2: f64,
    /// Control period (s).
    pub dt_s: f64,
}

/// Distance (m) an axis moving at `speed_m_s` (≥ 0) covers before it is at
/// rest when it slows by `accel·dt` every period `dt`:
/// `dt · Σ_{k≥1} max(v − k·a·dt, 0)`.
pub fn braking_distance_m(speed_m_s: f64, accel_m_s2: f64, dt_s: f64) -> f64 {
    let dv = accel_m_s2 * dt_s;
    let v = speed_m_s.max(0.0);
    let n = (v / dv).floor();
    dt_s * (n * v - dv * n * (n + 1.0) / 2.0)
}

impl AxisLimits {
    /// Largest speed (≥ 0) at which the axis may move this period towards a
    /// bound `room_m` ahead and still stop before it: the largest `v` with
    /// `v·dt + braking_distance(v) ≤ room`.
    fn approach_speed_m_s(&self, room_m: f64) -> f64 {
        if room_m <= 0.0 {
            return 0.0;
        }
        let dv = self.max_accel_m_s2 * self.dt_s;
        // v·dt + D(v) = dt·Σ_{k≥0}(v − k·dv)⁺; at v = n·dv it equals dt·dv·n(n+1)/2.
        let s = room_m / self.dt_s;
        let n = ((-1.0 + (1.0 + 8.0 * s / dv).sqrt()) / 2.0)
            .floor()
            .max(0.0);
        let v = (s + dv * n * (n + 1.0) / 2.0) / (n + 1.0);
        // Rounding may put v a hair above the true bound: shave it.
        (v * (1.0 - 1e-12)).min((n + 1.0) * dv)
    }

    /// One period: from the last sent target `p_m` moving at `v_m_s`, the
    /// next target, its rate, and whether it was shaped (differs from the
    /// desired target). `desired_m = None` means "come to rest".
    ///
    /// `catching_up` (the previous step was shaped): the desired target is
    /// approached with the braking bound too, so a shaped catch-up stops at
    /// the target instead of overshooting it.
    ///
    /// The window is widened to include `p_m` when the axis starts outside it
    /// (e.g. at the home stop below the margin): the target then only moves
    /// back in, never further out.
    pub fn step(
        &self,
        p_m: f64,
        v_m_s: f64,
        desired_m: Option<f64>,
        catching_up: bool,
    ) -> (f64, f64, bool) {
        let dt = self.dt_s;
        let dv = self.max_accel_m_s2 * dt;
        let lo = self.lo_m.min(p_m);
        let hi = self.hi_m.max(p_m);
        let want = match desired_m {
            Some(d) => (d - p_m) / dt,
            None => 0.0,
        };
        let mut up = (v_m_s + dv)
            .min(self.max_speed_m_s)
            .min(self.approach_speed_m_s(hi - p_m));
        let mut down = (v_m_s - dv)
            .max(-self.max_speed_m_s)
            .max(-self.approach_speed_m_s(p_m - lo));
        if let (Some(d), true) = (desired_m, catching_up) {
            // Never below the fastest deceleration: if the target cannot be
            // reached without overshoot, brake as hard as allowed.
            if d > p_m {
                up = up.min(self.approach_speed_m_s(d - p_m)).max(down.min(up));
            } else {
                down = down
                    .max(-self.approach_speed_m_s(p_m - d))
                    .min(up.max(down));
            }
        }
        // `down ≤ up` whenever the previous state came from this function:
        // slowing by dv keeps the braking room (see docs/safety.md). If a
        // caller hands in an inconsistent state, come to rest as fast as allowed.
        let v_new = if down <= up {
            want.clamp(down, up)
        } else if v_m_s > 0.0 {
            (v_m_s - dv).max(0.0)
        } else {
            (v_m_s + dv).min(0.0)
        };
        let p_next = p_m + v_new * dt;
        match desired_m {
            // Passed through, or arrived within rounding: send the target itself.
            Some(d) if v_new == want || (d - p_next).abs() < 1e-12 => {
                let p_new = d.clamp(lo, hi);
                (p_new, (p_new - p_m) / dt, false)
            }
            _ => (p_next.clamp(lo, hi), v_new, desired_m.is_some()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lim() -> AxisLimits {
        AxisLimits {
            lo_m: 0.7,
            hi_m: 1.0,
            max_speed_m_s: 0.2,
            max_accel_m_s2: 10.0,
            dt_s: 0.001,
        }
    }

    #[test]
    fn braking_distance_by_hand() {
        // v = 0.05, dv = 0.01: 0.04+0.03+0.02+0.01 = 0.10 m/s·period → 1e-4 m.
        assert!((braking_distance_m(0.05, 10.0, 0.001) - 1e-4).abs() < 1e-15);
        assert_eq!(braking_distance_m(0.0, 10.0, 0.001), 0.0);
        // Continuous limit v²/2a for fine steps.
        let d = braking_distance_m(0.2, 10.0, 1e-6);
        assert!((d - 0.002).abs() < 1e-6, "{d}");
    }

    #[test]
    fn approach_speed_is_the_largest_safe_speed() {
        let l = lim();
        for room in [0.0, 1e-6, 1e-5, 1e-4, 3.3e-4, 1e-3, 0.01] {
            let v = l.approach_speed_m_s(room);
            let used = v * l.dt_s + braking_distance_m(v, l.max_accel_m_s2, l.dt_s);
            assert!(used <= room + 1e-15, "room {room}: v {v} uses {used}");
            let v2 = v + 1e-6;
            let used2 = v2 * l.dt_s + braking_distance_m(v2, l.max_accel_m_s2, l.dt_s);
            assert!(used2 > room, "room {room}: {v} is not the largest");
        }
    }

    #[test]
    fn a_reachable_target_is_passed_through_exactly() {
        let (p, v, shaped) = lim().step(0.8, 0.0, Some(0.800005), false);
        assert_eq!(p, 0.800005);
        assert!((v - 0.005).abs() < 1e-9);
        assert!(!shaped);
    }

    #[test]
    fn a_far_target_is_approached_at_the_acceleration_then_speed_limit() {
        let l = lim();
        let (mut p, mut v) = (0.8, 0.0);
        for k in 1..=40 {
            let (p2, v2, shaped) = l.step(p, v, Some(0.95), false);
            assert!(shaped);
            let expect_v = (k as f64 * 0.01).min(0.2);
            assert!((v2 - expect_v).abs() < 1e-9, "cycle {k}: {v2}");
            (p, v) = (p2, v2);
        }
    }

    #[test]
    fn a_shaped_catch_up_stops_at_the_target_without_overshoot() {
        let l = lim();
        let (mut p, mut v, mut shaped) = (0.8, 0.0, false);
        for _ in 0..300 {
            let r = l.step(p, v, Some(0.81), shaped);
            assert!(r.0 <= 0.81, "overshoot: {}", r.0);
            assert!((r.1 - v).abs() <= 0.01 + 1e-12);
            (p, v, shaped) = r;
        }
        assert_eq!(p, 0.81);
        assert_eq!(v, 0.0);
        assert!(!shaped);
    }

    #[test]
    fn running_at_the_stroke_end_stops_inside_it() {
        let l = lim();
        let (mut p, mut v) = (0.9, 0.2);
        for _ in 0..2000 {
            let (p2, v2, _) = l.step(p, v, Some(5.0), true);
            assert!(p2 <= l.hi_m);
            assert!((v2 - v).abs() <= 0.01 + 1e-12);
            (p, v) = (p2, v2);
        }
        assert!(v.abs() < 1e-9);
        assert!(l.hi_m - p < 1e-4, "stops close to the end: {p}");
    }

    #[test]
    fn starting_below_the_margin_only_moves_in() {
        let l = lim();
        let (p, v, _) = l.step(0.699, 0.0, Some(0.6), false);
        assert_eq!((p, v), (0.699, 0.0));
        let (p, _, _) = l.step(0.699, 0.0, Some(0.75), false);
        assert!(p > 0.699 && p - 0.699 <= 0.01 * 0.001 + 1e-15);
    }
}
