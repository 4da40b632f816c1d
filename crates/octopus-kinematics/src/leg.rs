//! Inverse and forward kinematics, velocity and force Jacobians of one
//! UP-2UPS leg, all in the leg frame L.
//!
//! The thigh's pose is (α, β, l1): U1 turns it by Ry(α)·Rz(β), the UP limb
//! slides it by l1 along its own x axis. The foot tip sits on that axis.

use crate::geometry::{LegGeometry, Stroke};
use crate::{Mat3, Vec3};

/// Largest |α| (rotation about the leg's y axis) the solver will report.
///
/// Inside |α|, |θ| ≤ 60° the reduced forward equation is provably monotonic for
/// every in-stroke length triple (checked per solve, and over 200 000 random
/// triples: never ambiguous); at 75° it already is not for about 2 % of them.
/// See `docs/kinematics.md`.
pub const ALPHA_LIMIT_RAD: f64 = 60.0 * std::f64::consts::PI / 180.0;
/// Largest |θ| = |β + γ| (rotation about the thigh's z axis plus the S-point
/// offset angle γ = atan2(h, l1)) the solver will report.
pub const THETA_LIMIT_RAD: f64 = 60.0 * std::f64::consts::PI / 180.0;
/// Newton iterations after which the forward solver gives up (it normally needs 2–4).
const MAX_ITERATIONS: u32 = 60;
/// Lengths this far outside a stroke still count as inside (m); absorbs rounding only.
const STROKE_TOLERANCE_M: f64 = 1e-9;
/// Smallest |det| (relative to the typical scale) for a Jacobian to be invertible.
const SINGULAR_DET: f64 = 1e-9;

/// One of the three actuators of a leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Actuator {
    /// Actuator 1, the UP limb (U1 to the thigh origin).
    L1,
    /// Actuator 2, the UPS limb from U2 to S2.
    L2,
    /// Actuator 3, the UPS limb from U3 to S3.
    L3,
}

impl Actuator {
    /// All three, in order.
    pub const ALL: [Actuator; 3] = [Actuator::L1, Actuator::L2, Actuator::L3];

    /// Index 0, 1 or 2.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Actuator number as printed on the robot: 1, 2 or 3.
    pub fn number(self) -> usize {
        self.index() + 1
    }
}

impl std::fmt::Display for Actuator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "actuator {}", self.number())
    }
}

/// The pose of the thigh: the two universal-joint angles and the UP limb length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegPose {
    /// Rotation about the leg frame's y axis (rad).
    pub alpha_rad: f64,
    /// Rotation about the once-rotated z axis (rad).
    pub beta_rad: f64,
    /// Length of actuator 1, U1 to the thigh origin (m).
    pub l1_m: f64,
}

/// Result of the inverse kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Actuator lengths (l1, l2, l3) (m).
    pub lengths_m: Vec3,
    /// The thigh pose that puts the foot there.
    pub pose: LegPose,
}

/// Why a foot position has no admissible actuator lengths.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The target has a NaN or infinite coordinate.
    #[error("foot target must be finite, got ({0}, {1}, {2})")]
    NonFinite(f64, f64, f64),
    /// The target lies on U1's first axis, where α is undefined.
    #[error("foot target lies on U1's first rotation axis (the leg's y axis): singular")]
    OnAxis,
    /// The target is outside the universal joint's range the solver guarantees.
    #[error(
        "foot target needs alpha {alpha_deg:.1} deg / theta {theta_deg:.1} deg, outside the joint range (|alpha|, |theta| <= 60 deg)"
    )]
    JointRange {
        /// α needed (degrees).
        alpha_deg: f64,
        /// θ = β + γ needed (degrees).
        theta_deg: f64,
    },
    /// The target needs an actuator longer or shorter than its stroke.
    #[error("{actuator} would need {length_m:.6} m, outside its stroke [{min_m:.3}, {max_m:.3}] m")]
    OutOfStroke {
        /// The actuator.
        actuator: Actuator,
        /// The length it would need (m).
        length_m: f64,
        /// Stroke minimum (m).
        min_m: f64,
        /// Stroke maximum (m).
        max_m: f64,
    },
}

/// The start the forward solver may reuse from the previous cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FkSeed {
    /// sin θ of the previous solution.
    pub(crate) sin_theta: f64,
}

/// Result of the forward kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkSolution {
    /// Foot tip in the leg frame (m).
    pub foot_m: Vec3,
    /// The thigh pose.
    pub pose: LegPose,
    /// Newton steps taken.
    pub iterations: u32,
    /// Seed for a warm start next cycle.
    pub seed: FkSeed,
}

/// Why actuator lengths give no foot position the solver can vouch for.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FkError {
    /// A length is NaN or infinite.
    #[error("actuator lengths must be finite, got ({0}, {1}, {2})")]
    NonFinite(f64, f64, f64),
    /// A length is outside its stroke.
    #[error("{actuator} length {length_m:.6} m is outside its stroke [{min_m:.3}, {max_m:.3}] m")]
    OutOfStroke {
        /// The actuator.
        actuator: Actuator,
        /// The length given (m).
        length_m: f64,
        /// Stroke minimum (m).
        min_m: f64,
        /// Stroke maximum (m).
        max_m: f64,
    },
    /// No assembly of the leg with these lengths lies in the guaranteed region
    /// (|α|, |θ| ≤ 60°, cos α > 0): the lengths are inconsistent or the leg is
    /// outside the range where the root is known to be unique.
    #[error(
        "lengths ({0:.6}, {1:.6}, {2:.6}) m have no assembly inside the guaranteed joint range"
    )]
    NoAssembly(f64, f64, f64),
    /// The reduced equation is not monotonic over the guaranteed region, so a
    /// unique root cannot be vouched for.
    #[error("lengths ({0:.6}, {1:.6}, {2:.6}) m: solution branch cannot be guaranteed")]
    Ambiguous(f64, f64, f64),
}

/// Why the Jacobians could not be formed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum JacobianError {
    /// The pose is singular: the actuators cannot resist some foot force.
    #[error("leg pose is singular (|det| = {det:.3e}): the Jacobian has no inverse")]
    Singular {
        /// The determinant found.
        det: f64,
    },
}

/// Velocity and force Jacobians at one pose.
///
/// Sign conventions: an actuator force is positive when the actuator pushes
/// (tends to extend); the foot force is the force the environment (ground,
/// obstacle, load) applies **to the foot**, so a robot standing on it sees a
/// foot force pointing up. Power balance: `foot · v_foot = −f_act · l̇`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegJacobians {
    /// l̇ = `ik` · ṗ: actuator rates from foot velocity (∂l/∂p).
    pub ik: Mat3,
    /// ṗ = `fk` · l̇: foot velocity from actuator rates (∂p/∂l).
    pub fk: Mat3,
    /// F_foot = `force` · f_act (the paper's Eq. 13 J, here −ikᵀ).
    pub force: Mat3,
    /// f_act = `force_inv` · F_foot (−fkᵀ): actuator forces that balance a foot force.
    pub force_inv: Mat3,
}

/// Kinematics of one leg, with the constants the solvers need precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegKinematics {
    geom: LegGeometry,
    /// U2 = (0, a, b).
    a: f64,
    b: f64,
    /// S2 = (sx, h, d) in T.
    sx: f64,
    h: f64,
    d: f64,
    /// |U2|².
    u_sq: f64,
    sin_alpha_limit: f64,
    sin_theta_limit: f64,
}

impl LegKinematics {
    /// Kinematics for a validated geometry.
    pub fn new(geom: LegGeometry) -> Self {
        LegKinematics {
            geom,
            a: geom.u2.y,
            b: geom.u2.z,
            sx: geom.s2.x,
            h: geom.s2.y,
            d: geom.s2.z,
            u_sq: geom.u2.norm_squared(),
            sin_alpha_limit: ALPHA_LIMIT_RAD.sin(),
            sin_theta_limit: THETA_LIMIT_RAD.sin(),
        }
    }

    /// The geometry this was built from.
    pub fn geometry(&self) -> &LegGeometry {
        &self.geom
    }

    /// Rotation L←T for the universal-joint angles: Ry(α)·Rz(β).
    pub fn rotation(alpha_rad: f64, beta_rad: f64) -> Mat3 {
        let (sa, ca) = alpha_rad.sin_cos();
        let (sb, cb) = beta_rad.sin_cos();
        Mat3::new(ca * cb, -ca * sb, sa, sb, cb, 0.0, -sa * cb, sa * sb, ca)
    }

    /// Where S2 and S3 are in the leg frame for a thigh pose.
    pub fn spherical_joints(&self, pose: &LegPose) -> [Vec3; 2] {
        let r = Self::rotation(pose.alpha_rad, pose.beta_rad);
        let shift = Vec3::new(pose.l1_m, 0.0, 0.0);
        [r * (self.geom.s2 + shift), r * (self.geom.s3 + shift)]
    }

    /// Foot tip in the leg frame for a thigh pose.
    pub fn foot_of_pose(&self, pose: &LegPose) -> Vec3 {
        let r = Self::rotation(pose.alpha_rad, pose.beta_rad);
        r.column(0) * (pose.l1_m + self.geom.foot_x_m)
    }

    /// Inverse kinematics: foot tip in L → actuator lengths, closed form.
    pub fn inverse(&self, foot_m: &Vec3) -> Result<IkSolution, IkError> {
        if !foot_m.iter().all(|c| c.is_finite()) {
            return Err(IkError::NonFinite(foot_m.x, foot_m.y, foot_m.z));
        }
        let r = foot_m.norm();
        let l1 = r - self.geom.foot_x_m;
        let cb = foot_m.x.hypot(foot_m.z) / r;
        if r <= 0.0 || cb < 1e-9 {
            return Err(IkError::OnAxis);
        }
        let beta = (foot_m.y / r).clamp(-1.0, 1.0).asin();
        let alpha = (-foot_m.z).atan2(foot_m.x);
        let gamma = self.h.atan2(l1 + self.sx);
        if l1 + self.sx <= 0.0
            || alpha.abs() > ALPHA_LIMIT_RAD
            || (beta + gamma).abs() > THETA_LIMIT_RAD
        {
            return Err(IkError::JointRange {
                alpha_deg: alpha.to_degrees(),
                theta_deg: (beta + gamma).to_degrees(),
            });
        }
        let pose = LegPose {
            alpha_rad: alpha,
            beta_rad: beta,
            l1_m: l1,
        };
        let [s2, s3] = self.spherical_joints(&pose);
        let lengths = Vec3::new(l1, (s2 - self.geom.u2).norm(), (s3 - self.geom.u3).norm());
        for act in Actuator::ALL {
            let st = &self.geom.strokes[act.index()];
            let len = lengths[act.index()];
            if !within(st, len) {
                return Err(IkError::OutOfStroke {
                    actuator: act,
                    length_m: len,
                    min_m: st.min_m,
                    max_m: st.max_m,
                });
            }
        }
        Ok(IkSolution {
            lengths_m: lengths,
            pose,
        })
    }

    /// Forward kinematics: actuator lengths → foot tip in L.
    ///
    /// `seed` is the previous cycle's [`FkSolution::seed`] (warm start) or
    /// `None` (cold start); both give the same root, the seed only saves steps.
    pub fn forward(&self, lengths_m: &Vec3, seed: Option<FkSeed>) -> Result<FkSolution, FkError> {
        let (l1, l2, l3) = (lengths_m.x, lengths_m.y, lengths_m.z);
        if !lengths_m.iter().all(|c| c.is_finite()) {
            return Err(FkError::NonFinite(l1, l2, l3));
        }
        for act in Actuator::ALL {
            let st = &self.geom.strokes[act.index()];
            let len = lengths_m[act.index()];
            if !within(st, len) {
                return Err(FkError::OutOfStroke {
                    actuator: act,
                    length_m: len,
                    min_m: st.min_m,
                    max_m: st.max_m,
                });
            }
        }
        let (a, b, h, d) = (self.a, self.b, self.h, self.d);
        let big_l = l1 + self.sx;
        let rho = big_l.hypot(h);
        let gamma = h.atan2(big_l);
        // |U_i|² + |S_i + l1·x|² − l_i² = 2 U_i·R(S_i + l1·x)
        let s_sq = big_l * big_l + h * h + d * d;
        let c2 = 0.5 * (s_sq + self.u_sq - l2 * l2);
        let c3 = 0.5 * (s_sq + self.u_sq - l3 * l3);
        // Sum and difference: a·ρ·sinθ + b·d·cosα = Σ, b·ρ·sinα·cosθ = Δ.
        let sigma = 0.5 * (c2 + c3);
        let delta = 0.5 * (c3 - c2);
        let k = (delta / (b * rho)).powi(2);
        let eq = Reduced {
            a_rho: a * rho,
            bd: b * d,
            k,
            sigma,
        };
        // Guaranteed region: |θ| ≤ limit and |α| ≤ limit (cos α = √(1 − k/(1−x²))).
        let alpha_room = 1.0 - k / (self.sin_alpha_limit * self.sin_alpha_limit);
        if alpha_room <= 0.0 {
            return Err(FkError::NoAssembly(l1, l2, l3));
        }
        let x_max = self.sin_theta_limit.min(alpha_room.sqrt());
        let (mut lo, mut hi) = (-x_max, x_max);
        // g' is monotonic in x (cos α is concave in x), so its sign on the whole
        // interval is fixed by its two end values: same sign ⇒ g monotonic ⇒ one root.
        let (dlo, dhi) = (eq.slope(lo), eq.slope(hi));
        // Written so that a NaN also fails the check.
        let same_sign = dlo * dhi > 0.0;
        if !same_sign {
            return Err(FkError::Ambiguous(l1, l2, l3));
        }
        let rising = dlo > 0.0;
        let (glo, ghi) = (eq.value(lo), eq.value(hi));
        let brackets = glo * ghi <= 0.0;
        if !brackets {
            return Err(FkError::NoAssembly(l1, l2, l3));
        }
        if !rising {
            std::mem::swap(&mut lo, &mut hi);
        }
        // Now g(lo) ≤ 0 ≤ g(hi) (lo may be the larger number when g falls).
        let start = match seed {
            Some(s) => s.sin_theta,
            None => (sigma - eq.bd * (1.0 - k).max(0.0).sqrt()) / eq.a_rho,
        };
        let mut x = if inside(start, lo, hi) {
            start
        } else {
            0.5 * (lo + hi)
        };
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            let gx = eq.value(x);
            if gx == 0.0 {
                break;
            }
            if gx < 0.0 {
                lo = x;
            } else {
                hi = x;
            }
            let step = gx / eq.slope(x);
            if step.abs() < 1e-15 {
                // Converged: the step is below the resolution of x near 1.
                x -= step;
                break;
            }
            let next = x - step;
            x = if inside(next, lo, hi) {
                next
            } else {
                // Newton left the bracket: bisect instead (guaranteed progress).
                0.5 * (lo + hi)
            };
            if (hi - lo).abs() < 1e-16 {
                break;
            }
        }
        let cos_theta = (1.0 - x * x).sqrt();
        let theta = x.atan2(cos_theta);
        let sin_alpha = (delta / (b * rho * cos_theta)).clamp(-1.0, 1.0);
        let alpha = sin_alpha.atan2((1.0 - sin_alpha * sin_alpha).sqrt());
        let pose = LegPose {
            alpha_rad: alpha,
            beta_rad: theta - gamma,
            l1_m: l1,
        };
        Ok(FkSolution {
            foot_m: self.foot_of_pose(&pose),
            pose,
            iterations,
            seed: FkSeed { sin_theta: x },
        })
    }

    /// Velocity and force Jacobians at a thigh pose.
    pub fn jacobians(&self, pose: &LegPose) -> Result<LegJacobians, JacobianError> {
        let r = Self::rotation(pose.alpha_rad, pose.beta_rad);
        let u: Vec3 = r.column(0).into();
        let foot = u * (pose.l1_m + self.geom.foot_x_m);
        let (sa, ca) = pose.alpha_rad.sin_cos();
        // Axes of the universal joint U1: the body-fixed y axis and the rotated z axis.
        let axis_a = Vec3::y();
        let axis_b = Vec3::new(sa, 0.0, ca);
        // ∂p/∂q for q = (α, β, l1).
        let dp_dq = Mat3::from_columns(&[axis_a.cross(&foot), axis_b.cross(&foot), u]);
        // ∂l/∂q: l1 directly; l2, l3 via the unit vector along each UPS limb.
        let mut dl_dq = Mat3::zeros();
        dl_dq[(0, 2)] = 1.0;
        for (row, s) in self.spherical_joints(pose).iter().enumerate() {
            let limb = s - self.geom.u(row + 1);
            let n = limb / limb.norm();
            dl_dq[(row + 1, 0)] = n.dot(&axis_a.cross(s));
            dl_dq[(row + 1, 1)] = n.dot(&axis_b.cross(s));
            dl_dq[(row + 1, 2)] = n.dot(&u);
        }
        let det_p = dp_dq.determinant();
        let dq_dp = dp_dq
            .try_inverse()
            .filter(|_| det_p.abs() > SINGULAR_DET)
            .ok_or(JacobianError::Singular { det: det_p })?;
        let ik = dl_dq * dq_dp;
        let det = ik.determinant();
        let fk = ik
            .try_inverse()
            .filter(|_| det.abs() > SINGULAR_DET)
            .ok_or(JacobianError::Singular { det })?;
        Ok(LegJacobians {
            ik,
            fk,
            force: -ik.transpose(),
            force_inv: -fk.transpose(),
        })
    }
}

/// The forward problem reduced to one unknown x = sin θ:
/// g(x) = a·ρ·x + b·d·√(1 − k/(1 − x²)) − Σ, where the root is the pose.
struct Reduced {
    a_rho: f64,
    bd: f64,
    k: f64,
    sigma: f64,
}

impl Reduced {
    /// cos α as a function of x (clamped at 0 outside the domain).
    fn cos_alpha(&self, x: f64) -> f64 {
        (1.0 - self.k / (1.0 - x * x)).max(0.0).sqrt()
    }

    fn value(&self, x: f64) -> f64 {
        self.a_rho * x + self.bd * self.cos_alpha(x) - self.sigma
    }

    fn slope(&self, x: f64) -> f64 {
        let one_m = 1.0 - x * x;
        let ca = self.cos_alpha(x);
        self.a_rho - self.bd * self.k * x / (one_m * one_m * ca)
    }
}

fn within(st: &Stroke, len: f64) -> bool {
    len >= st.min_m - STROKE_TOLERANCE_M && len <= st.max_m + STROKE_TOLERANCE_M
}

/// Whether `x` lies strictly between `a` and `b` (in either order).
fn inside(x: f64, a: f64, b: f64) -> bool {
    x.is_finite() && x > a.min(b) && x < a.max(b)
}

#[cfg(test)]
mod tests;
