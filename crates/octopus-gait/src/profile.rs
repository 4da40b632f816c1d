//! Trajectory primitives: a 1-D trapezoidal (or triangular) velocity profile
//! and a straight foot segment in the body frame that follows it.
//!
//! Both are plain values evaluated per cycle from their elapsed time: no
//! allocation, and the end point is reached exactly (not by integration).

use octopus_kinematics::Vec3;

/// Speed and acceleration limits of one kind of move (m/s, m/s²).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionLimits {
    /// Cruise speed (m/s).
    pub speed_m_s: f64,
    /// Acceleration from rest (m/s²).
    pub accel_m_s2: f64,
    /// Deceleration to rest (m/s², positive).
    pub decel_m_s2: f64,
}

/// Limits of a move that never happens (placeholder segments of zero length).
pub(crate) const STILL: MotionLimits = MotionLimits {
    speed_m_s: 1.0,
    accel_m_s2: 1.0,
    decel_m_s2: 1.0,
};

/// A rest-to-rest move over `length_m` with a trapezoidal velocity profile,
/// triangular when the move is too short to reach the cruise speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    length_m: f64,
    peak_m_s: f64,
    accel_m_s2: f64,
    decel_m_s2: f64,
    t_accel_s: f64,
    t_cruise_s: f64,
    t_decel_s: f64,
}

impl Profile {
    /// Plans a move of `length_m` (≥ 0) under `limits` (all > 0; the config
    /// validates them). A zero-length move takes zero time.
    pub fn new(length_m: f64, limits: &MotionLimits) -> Self {
        let (v, a, d) = (limits.speed_m_s, limits.accel_m_s2, limits.decel_m_s2);
        let length_m = length_m.max(0.0);
        // Distance needed to reach v and stop again.
        let ramp_m = 0.5 * v * v / a + 0.5 * v * v / d;
        let peak = if length_m >= ramp_m {
            v
        } else {
            (2.0 * length_m * a * d / (a + d)).sqrt()
        };
        let (t_accel, t_decel) = if peak > 0.0 {
            (peak / a, peak / d)
        } else {
            (0.0, 0.0)
        };
        let cruise_m = length_m - 0.5 * peak * t_accel - 0.5 * peak * t_decel;
        let t_cruise = if peak > 0.0 {
            (cruise_m / peak).max(0.0)
        } else {
            0.0
        };
        Profile {
            length_m,
            peak_m_s: peak,
            accel_m_s2: a,
            decel_m_s2: d,
            t_accel_s: t_accel,
            t_cruise_s: t_cruise,
            t_decel_s: t_decel,
        }
    }

    /// Total length (m).
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Highest speed reached (m/s): the cruise speed, or less when triangular.
    pub fn peak_speed_m_s(&self) -> f64 {
        self.peak_m_s
    }

    /// Total duration (s).
    pub fn duration_s(&self) -> f64 {
        self.t_accel_s + self.t_cruise_s + self.t_decel_s
    }

    /// Distance travelled at time `t_s` after the start; exactly the length at
    /// and after the end.
    pub fn distance_m(&self, t_s: f64) -> f64 {
        if t_s <= 0.0 {
            return 0.0;
        }
        if t_s >= self.duration_s() {
            return self.length_m;
        }
        let v = self.peak_m_s;
        if t_s < self.t_accel_s {
            return 0.5 * self.accel_m_s2 * t_s * t_s;
        }
        let s1 = 0.5 * v * self.t_accel_s;
        let t = t_s - self.t_accel_s;
        if t < self.t_cruise_s {
            return s1 + v * t;
        }
        let t = t - self.t_cruise_s;
        let s = s1 + v * self.t_cruise_s + v * t - 0.5 * self.decel_m_s2 * t * t;
        s.min(self.length_m)
    }

    /// Speed at time `t_s` after the start (m/s).
    pub fn speed_m_s(&self, t_s: f64) -> f64 {
        if t_s <= 0.0 || t_s >= self.duration_s() {
            return 0.0;
        }
        if t_s < self.t_accel_s {
            return self.accel_m_s2 * t_s;
        }
        let t = t_s - self.t_accel_s;
        if t < self.t_cruise_s {
            return self.peak_m_s;
        }
        (self.peak_m_s - self.decel_m_s2 * (t - self.t_cruise_s)).max(0.0)
    }
}

/// A straight foot move in the body frame, from rest to rest, on a [`Profile`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    start_m: Vec3,
    end_m: Vec3,
    profile: Profile,
    elapsed_s: f64,
}

impl Segment {
    /// A move from `start_m` to `end_m` under `limits`.
    pub fn new(start_m: Vec3, end_m: Vec3, limits: &MotionLimits) -> Self {
        Segment {
            start_m,
            end_m,
            profile: Profile::new((end_m - start_m).norm(), limits),
            elapsed_s: 0.0,
        }
    }

    /// Advances by `dt_s` and returns the new point; exactly `end` once done.
    pub fn advance(&mut self, dt_s: f64) -> Vec3 {
        self.elapsed_s += dt_s.max(0.0);
        self.point()
    }

    /// The point at the current elapsed time.
    pub fn point(&self) -> Vec3 {
        let len = self.profile.length_m();
        if self.is_done() || len <= 0.0 {
            return if self.is_done() {
                self.end_m
            } else {
                self.start_m
            };
        }
        let s = self.profile.distance_m(self.elapsed_s) / len;
        self.start_m + (self.end_m - self.start_m) * s
    }

    /// Whether the end has been reached.
    pub fn is_done(&self) -> bool {
        self.elapsed_s >= self.profile.duration_s()
    }

    /// Start point.
    pub fn start_m(&self) -> Vec3 {
        self.start_m
    }

    /// End point.
    pub fn end_m(&self) -> Vec3 {
        self.end_m
    }

    /// The velocity profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: MotionLimits = MotionLimits {
        speed_m_s: 0.05,
        accel_m_s2: 0.25,
        decel_m_s2: 0.5,
    };

    #[test]
    fn trapezoid_matches_hand_computed_times() {
        // 0.1 m at 0.05 m/s: accel 0.2 s (5 mm), decel 0.1 s (2.5 mm),
        // cruise (0.1 - 0.0075) / 0.05 = 1.85 s.
        let p = Profile::new(0.1, &LIM);
        assert!((p.duration_s() - 2.15).abs() < 1e-12);
        assert!((p.distance_m(0.2) - 0.005).abs() < 1e-12);
        assert!((p.distance_m(2.05) - (0.1 - 0.0025)).abs() < 1e-12);
        assert_eq!(p.distance_m(2.15), 0.1);
        assert_eq!(p.distance_m(10.0), 0.1);
        assert!((p.speed_m_s(1.0) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn short_move_is_triangular_and_respects_limits() {
        // 2 mm < 7.5 mm ramp: v_peak = sqrt(2 L a d / (a + d)).
        let p = Profile::new(0.002, &LIM);
        let v = (2.0 * 0.002 * 0.25 * 0.5 / 0.75f64).sqrt();
        assert!((p.peak_speed_m_s() - v).abs() < 1e-12);
        assert!(v < 0.05);
        assert!((p.duration_s() - (v / 0.25 + v / 0.5)).abs() < 1e-12);
    }

    #[test]
    fn integrated_speed_equals_distance_and_never_exceeds_limits() {
        for len in [0.0, 1e-4, 0.003, 0.0075, 0.08, 0.3] {
            let p = Profile::new(len, &LIM);
            let dt = 1e-4;
            let (mut t, mut s, mut v_prev) = (0.0, 0.0, 0.0);
            while t < p.duration_s() + 2.0 * dt {
                let v = p.speed_m_s(t + 0.5 * dt);
                assert!(v <= 0.05 + 1e-12);
                assert!((v - v_prev) / dt <= 0.25 + 1e-6 && (v_prev - v) / dt <= 0.5 + 1e-6);
                s += v * dt;
                v_prev = v;
                t += dt;
            }
            assert!((s - len).abs() < 1e-5, "len {len}: integrated {s}");
        }
    }

    #[test]
    fn segment_reaches_end_exactly_and_stays_on_the_line() {
        let a = Vec3::new(0.3, -0.85, -0.65);
        let b = Vec3::new(0.3, -0.79, -0.75);
        let mut seg = Segment::new(a, b, &LIM);
        let mut n: usize = 0;
        while !seg.is_done() {
            let p = seg.advance(0.001);
            let along = (p - a).dot(&(b - a)) / (b - a).norm_squared();
            let off = (p - a - (b - a) * along).norm();
            assert!(off < 1e-12 && (-1e-12..=1.0 + 1e-12).contains(&along));
            n += 1;
        }
        assert_eq!(seg.point(), b);
        assert!(n.abs_diff((seg.profile().duration_s() / 0.001).ceil() as usize) <= 1);
    }
}
