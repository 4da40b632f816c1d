//! Body attitude and height without an IMU: gravity from the foot forces,
//! body rotation from the stance feet, the support plane under the robot.
//!
//! The robot has no IMU. In a static gait the feet carry the weight, so the
//! sum of the estimated foot forces in the body frame points up along
//! gravity: its direction gives roll and pitch. That measurement is noisy
//! (current noise, swing-leg dynamics, the thigh model), so it only corrects,
//! with a time constant of seconds, a prediction made every cycle from the
//! stance feet: feet that stay put in the world move in the body frame
//! exactly opposite to the body, so the best rotation between their
//! body-frame positions in two successive cycles (Kabsch, from forward
//! kinematics) is the body's rotation increment. This is a complementary
//! filter with leg odometry in the role of the gyroscope. Yaw has no gravity
//! reference: it is the integrated rotation alone and drifts.
//!
//! The support plane is the least-squares plane through the stance feet
//! (body frame); with the attitude it gives the terrain's inclination under
//! the robot and the body height above it.
//!
//! Angles follow [`Attitude`]: R_WB = Ry(yaw)·Rx(pitch)·Rz(roll), pitch
//! positive nose up (the front, −z, rises), roll positive right side (+x) up.

use nalgebra::{Rotation3, UnitQuaternion};
use octopus_kinematics::{LEG_COUNT, Mat3, Vec3};

use crate::estimator::ForceEstimate;

/// Roll, pitch and yaw of the body (rad); see the module documentation for
/// the convention.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Attitude {
    /// About the body's z (positive: right side up).
    pub roll_rad: f64,
    /// About the body's x (positive: nose up).
    pub pitch_rad: f64,
    /// About the world vertical (CCW from above; 0 = the start heading).
    pub yaw_rad: f64,
}

impl Attitude {
    /// Roll and pitch of a body whose world "up" seen in the body frame is
    /// `up_body` (any length): up_B = R_WBᵀ·ŷ = (cos p·sin r, cos p·cos r, −sin p).
    pub fn from_up_body(up_body: &Vec3, yaw_rad: f64) -> Self {
        let u = up_body.normalize();
        Attitude {
            roll_rad: u.x.atan2(u.y),
            pitch_rad: (-u.z).atan2(u.x.hypot(u.y)),
            yaw_rad,
        }
    }

    /// The rotation W←B.
    pub fn rotation(&self) -> Mat3 {
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        let (sr, cr) = self.roll_rad.sin_cos();
        let ry = Mat3::new(cy, 0.0, sy, 0.0, 1.0, 0.0, -sy, 0.0, cy);
        let rx = Mat3::new(1.0, 0.0, 0.0, 0.0, cp, -sp, 0.0, sp, cp);
        let rz = Mat3::new(cr, -sr, 0.0, sr, cr, 0.0, 0.0, 0.0, 1.0);
        ry * rx * rz
    }

    /// Tilt from level (rad): the angle between the body's y and the vertical.
    pub fn tilt_rad(&self) -> f64 {
        (self.pitch_rad.cos() * self.roll_rad.cos())
            .clamp(-1.0, 1.0)
            .acos()
    }
}

/// Tuning of the attitude estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeConfig {
    /// Time constant with which the force-derived gravity corrects the
    /// odometry prediction (s): long against the gait's force transients
    /// (a step, ~1 s), short against odometry drift.
    pub correction_time_constant_s: f64,
    /// A foot counts as a stance foot when its estimated force along the
    /// estimated "up" is at least this (N).
    pub stance_force_n: f64,
    /// The force sum corrects only while its magnitude is within this
    /// fraction of the robot's weight (a hard push or a fall does not).
    pub weight_tolerance: f64,
    /// Robot weight m·g (N).
    pub weight_n: f64,
    /// Control period (s).
    pub period_s: f64,
}

impl AttitudeConfig {
    /// Defaults for a robot of `mass_kg` at a 1 kHz cycle.
    pub fn for_mass(mass_kg: f64) -> Self {
        AttitudeConfig {
            correction_time_constant_s: 2.0,
            stance_force_n: 300.0,
            weight_tolerance: 0.25,
            weight_n: mass_kg * 9.81,
            period_s: 0.001,
        }
    }
}

/// One cycle's attitude and support estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeEstimate {
    /// The fused body attitude (complementary filter).
    pub attitude: Attitude,
    /// Roll and pitch from this cycle's force sum alone (yaw: the fused one);
    /// meaningful only when `force_valid`.
    pub from_forces: Attitude,
    /// Whether this cycle's force sum was plausible enough to correct with.
    pub force_valid: bool,
    /// Stance feet this cycle (bit i = leg i + 1).
    pub stance_mask: u8,
    /// Upward unit normal of the stance feet's plane, body frame; zero
    /// without three stance feet.
    pub support_normal_body: Vec3,
    /// Inclination of that plane from horizontal (rad), using the attitude.
    pub terrain_incline_rad: f64,
    /// Roll and pitch of the terrain plane in the yaw-aligned level frame
    /// (same sign conventions as the body's: positive pitch rises forward).
    pub terrain: Attitude,
    /// Height of the body origin above the support plane, along its normal (m).
    pub height_above_support_m: f64,
    /// Whether the support-plane fields are valid (≥ 3 stance feet, not
    /// collinear).
    pub support_valid: bool,
}

/// The attitude estimator: call [`AttitudeEstimator::update`] once per cycle
/// after the force estimate. No allocation.
#[derive(Debug, Clone)]
pub struct AttitudeEstimator {
    config: AttitudeConfig,
    /// The estimated rotation W←B (yaw from the start heading).
    rotation: UnitQuaternion<f64>,
    prev_feet_body: [Vec3; LEG_COUNT],
    prev_stance: u8,
    estimate: AttitudeEstimate,
}

impl AttitudeEstimator {
    /// Starts level (the robot-iii.md assumption at start-up).
    pub fn new(config: AttitudeConfig) -> Self {
        AttitudeEstimator {
            config,
            rotation: UnitQuaternion::identity(),
            prev_feet_body: [Vec3::zeros(); LEG_COUNT],
            prev_stance: 0,
            estimate: AttitudeEstimate::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &AttitudeConfig {
        &self.config
    }

    /// The last estimate.
    pub fn estimate(&self) -> &AttitudeEstimate {
        &self.estimate
    }

    /// Sets the attitude (e.g. when the force sum is trusted at once after
    /// a stand-up); the filter continues from it.
    pub fn reset_to(&mut self, attitude: &Attitude) {
        self.rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            attitude.rotation(),
        ));
    }

    /// Yaw of the estimated rotation: R = Ry(yaw)·Rx·Rz, so R·ẑ = (sin y·cos p, ·, cos y·cos p).
    fn yaw_rad(&self) -> f64 {
        let z = self.rotation * Vec3::z();
        z.x.atan2(z.z)
    }

    /// World "up" in the body frame.
    fn up_body(&self) -> Vec3 {
        self.rotation.inverse_transform_vector(&Vec3::y())
    }

    /// One cycle.
    pub fn update(&mut self, forces: &ForceEstimate) -> &AttitudeEstimate {
        let c = self.config;
        let mut sum = Vec3::zeros();
        let mut stance = 0u8;
        let mut feet = [Vec3::zeros(); LEG_COUNT];
        let up = self.up_body();
        for (i, leg) in forces.legs.iter().enumerate() {
            feet[i] = leg.foot_body_m;
            if !leg.valid {
                continue;
            }
            sum += leg.force_body_n;
            if leg.force_body_n.dot(&up) >= c.stance_force_n {
                stance |= 1 << i;
            }
        }
        // 1. Predict: the body's rotation from the feet in stance both cycles.
        let both = stance & self.prev_stance;
        if both.count_ones() >= 3
            && let Some(r) = rotation_between(&self.prev_feet_body, &feet, both)
        {
            // Feet fixed in the world: p_new = R_newᵀ·R_old·p_old + t, so
            // Kabsch's map old → new is R_newᵀ·R_old and the body's rotation
            // increment (old body frame) its transpose.
            let step = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                r.transpose(),
            ));
            self.rotation *= step;
            self.rotation.renormalize_fast();
        }
        // 2. Correct towards the force sum's direction.
        let magnitude = sum.norm();
        let force_valid = (magnitude - c.weight_n).abs() <= c.weight_tolerance * c.weight_n
            && stance.count_ones() >= 3;
        let yaw = self.yaw_rad();
        let from_forces = if magnitude > 0.0 {
            Attitude::from_up_body(&sum, yaw)
        } else {
            Attitude::default()
        };
        if force_valid {
            // Tilt the estimate by the smallest body-frame rotation that moves
            // "up" a fraction k of the way to the measured direction.
            let k = (c.period_s / c.correction_time_constant_s).min(1.0);
            let up = self.up_body();
            let target = (up + k * (sum / magnitude - up)).normalize();
            // The rotation taking `target` to `up` (angle by atan2: acos of a
            // dot product a rounding above 1 would be NaN).
            let axis = target.cross(&up);
            let sin = axis.norm();
            if sin > 1e-15 {
                let angle = sin.atan2(target.dot(&up));
                self.rotation *= UnitQuaternion::from_scaled_axis(axis * (angle / sin));
                self.rotation.renormalize_fast();
            }
        }
        self.prev_feet_body = feet;
        self.prev_stance = stance;
        let yaw = self.yaw_rad();
        let attitude = Attitude::from_up_body(&self.up_body(), yaw);
        // 3. The support plane.
        let mut est = AttitudeEstimate {
            attitude,
            from_forces,
            force_valid,
            stance_mask: stance,
            ..AttitudeEstimate::default()
        };
        if let Some((n, d)) = support_plane(&feet, stance) {
            // Level frame (yaw removed): R = Rx(p)·Rz(r).
            let level = Attitude {
                yaw_rad: 0.0,
                ..attitude
            }
            .rotation();
            let n_level = level * n;
            est.support_normal_body = n;
            est.terrain_incline_rad = n_level.y.clamp(-1.0, 1.0).acos();
            // A plane rising forward (pitch > 0) has its normal leaning back (+z).
            est.terrain = Attitude {
                roll_rad: (-n_level.x).atan2(n_level.y),
                pitch_rad: n_level.z.atan2(n_level.x.hypot(n_level.y)),
                yaw_rad: 0.0,
            };
            est.height_above_support_m = d;
            est.support_valid = true;
        }
        self.estimate = est;
        &self.estimate
    }
}

/// The rotation R minimising Σ|R·(a_i − ā) − (b_i − b̄)|² over the legs in
/// `mask` (Kabsch); `None` if degenerate.
fn rotation_between(a: &[Vec3; LEG_COUNT], b: &[Vec3; LEG_COUNT], mask: u8) -> Option<Mat3> {
    let n = mask.count_ones() as f64;
    let (mut ca, mut cb) = (Vec3::zeros(), Vec3::zeros());
    for i in 0..LEG_COUNT {
        if mask & (1 << i) != 0 {
            ca += a[i];
            cb += b[i];
        }
    }
    ca /= n;
    cb /= n;
    let mut h = Mat3::zeros();
    for i in 0..LEG_COUNT {
        if mask & (1 << i) != 0 {
            h += (a[i] - ca) * (b[i] - cb).transpose();
        }
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut r = v_t.transpose() * u.transpose();
    if r.determinant() < 0.0 {
        let mut v = v_t.transpose();
        v.column_mut(2).neg_mut();
        r = v * u.transpose();
    }
    r.iter().all(|x| x.is_finite()).then_some(r)
}

/// Least-squares plane through the feet in `mask` (≥ 3): its upward unit
/// normal (body frame) and the body origin's height above it.
fn support_plane(feet: &[Vec3; LEG_COUNT], mask: u8) -> Option<(Vec3, f64)> {
    if mask.count_ones() < 3 {
        return None;
    }
    let n = mask.count_ones() as f64;
    let mut c = Vec3::zeros();
    for (i, f) in feet.iter().enumerate() {
        if mask & (1 << i) != 0 {
            c += f;
        }
    }
    c /= n;
    let mut cov = Mat3::zeros();
    for (i, f) in feet.iter().enumerate() {
        if mask & (1 << i) != 0 {
            cov += (f - c) * (f - c).transpose();
        }
    }
    let eig = cov.symmetric_eigen();
    let mut sorted = [0usize, 1, 2];
    sorted.sort_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]));
    let (k_min, k_mid) = (sorted[0], sorted[1]);
    // Collinear feet: the two smallest spreads are both ~0.
    if eig.eigenvalues[k_mid] < 1e-4 {
        return None;
    }
    let mut normal: Vec3 = eig.eigenvectors.column(k_min).into();
    if normal.y < 0.0 {
        normal = -normal;
    }
    // Height of the origin above the plane through c.
    Some((normal, -c.dot(&normal)))
}

#[cfg(test)]
mod tests;
