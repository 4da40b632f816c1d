//! The plant's own model of one UP-2UPS leg linkage, independent of the
//! controller's kinematics (`octopus_kinematics`): it only reads the joint
//! points from the robot description.
//!
//! The thigh configuration is q = (α, β, l1): U1 turns the thigh by
//! R = Ry(α)·Rz(β), the UP limb moves it by l1 along its own x axis, so a
//! thigh point p_T sits at R·(p_T + l1·x̂) in the leg frame. Actuator lengths
//! are plain distances between joint centres (`lengths_of`); the forward map
//! (lengths → q) is a generic warm-started 3-D Newton solve of those distance
//! equations with the derivative of the plant's own length map. Nothing here
//! relies on the mirror symmetry the controller's closed form uses.

use nalgebra::{Matrix3, Vector3};

type Vec3 = Vector3<f64>;
type Mat3 = Matrix3<f64>;

/// Newton stops when every length residual is below this (m): a nanometre,
/// 0.4 mN of contact force at 4e5 N/m.
const NEWTON_TOLERANCE_M: f64 = 1e-9;
/// Newton gives up after this many iterations (the warm start needs 1–2).
const NEWTON_MAX_ITERATIONS: u32 = 30;

/// Joint points of one leg (leg frame for U, thigh frame for S, foot, CoM).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkagePoints {
    /// U2, U3 centres in L (U1 is L's origin).
    pub u: [Vec3; 2],
    /// S2, S3 centres in T.
    pub s: [Vec3; 2],
    /// Foot sphere centre in T.
    pub foot_t: Vec3,
    /// Thigh centre of mass in T.
    pub com_t: Vec3,
}

/// The state of the linkage at one configuration, with first derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkageState {
    /// (α, β, l1).
    pub q: Vec3,
    /// Actuator lengths at q (m).
    pub lengths_m: Vec3,
    /// d lengths / d q.
    pub dl_dq: Mat3,
    /// Foot centre in L (m).
    pub foot_l: Vec3,
    /// d foot / d q (in L).
    pub dfoot_dq: Mat3,
    /// Thigh centre of mass in L (m).
    pub com_l: Vec3,
    /// d com / d q (in L).
    pub dcom_dq: Mat3,
    /// Thigh rotation L←T.
    pub rotation: Mat3,
    /// (d lengths / d q)⁻¹ = d q / d lengths; zero at a singular configuration.
    pub dq_dl: Mat3,
}

fn ry(a: f64) -> (Mat3, Mat3) {
    let (s, c) = a.sin_cos();
    let r = Mat3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
    let d = Mat3::new(-s, 0.0, c, 0.0, 0.0, 0.0, -c, 0.0, -s);
    (r, d)
}

fn rz(b: f64) -> (Mat3, Mat3) {
    let (s, c) = b.sin_cos();
    let r = Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    let d = Mat3::new(-s, -c, 0.0, c, -s, 0.0, 0.0, 0.0, 0.0);
    (r, d)
}

/// A thigh point's position in L and its derivative columns w.r.t. q.
fn point(r: &Mat3, dr_da: &Mat3, dr_db: &Mat3, p_t: &Vec3, l1: f64) -> (Vec3, Mat3) {
    let v = p_t + Vec3::new(l1, 0.0, 0.0);
    let p = r * v;
    let d = Mat3::from_columns(&[dr_da * v, dr_db * v, r.column(0).into_owned()]);
    (p, d)
}

impl LinkagePoints {
    /// Evaluates lengths, foot and CoM with their derivatives at q.
    pub fn evaluate(&self, q: &Vec3) -> LinkageState {
        let (ra, dra) = ry(q.x);
        let (rb, drb) = rz(q.y);
        let r = ra * rb;
        let dr_da = dra * rb;
        let dr_db = ra * drb;
        let l1 = q.z;
        let mut lengths = Vec3::new(l1, 0.0, 0.0);
        let mut dl = Mat3::zeros();
        dl[(0, 2)] = 1.0;
        for k in 0..2 {
            let (p, dp) = point(&r, &dr_da, &dr_db, &self.s[k], l1);
            let w = p - self.u[k];
            let n = w.norm();
            lengths[k + 1] = n;
            let row = (w.transpose() * dp) / n;
            dl.set_row(k + 1, &row);
        }
        let (foot, dfoot) = point(&r, &dr_da, &dr_db, &self.foot_t, l1);
        let (com, dcom) = point(&r, &dr_da, &dr_db, &self.com_t, l1);
        LinkageState {
            q: *q,
            lengths_m: lengths,
            dl_dq: dl,
            foot_l: foot,
            dfoot_dq: dfoot,
            com_l: com,
            dcom_dq: dcom,
            rotation: r,
            dq_dl: dl.try_inverse().unwrap_or_else(Mat3::zeros),
        }
    }

    /// Actuator lengths at q (no derivatives).
    pub fn lengths_of(&self, q: &Vec3) -> Vec3 {
        self.evaluate(q).lengths_m
    }

    /// Foot centre in L at q.
    pub fn foot_of(&self, q: &Vec3) -> Vec3 {
        let (ra, _) = ry(q.x);
        let (rb, _) = rz(q.y);
        ra * rb * (self.foot_t + Vec3::new(q.z, 0.0, 0.0))
    }

    /// The plant's own inverse map: the q that puts the foot centre at
    /// `foot_l` (the foot lies on the thigh's x axis, so its direction gives
    /// α and β and its distance gives l1).
    pub fn q_for_foot(&self, foot_l: &Vec3) -> Vec3 {
        let n = foot_l.norm();
        let d = foot_l / n;
        let beta = d.y.clamp(-1.0, 1.0).asin();
        let alpha = (-d.z).atan2(d.x);
        // foot_t is on the x axis: |foot| = foot_t.x + l1.
        Vec3::new(alpha, beta, n - self.foot_t.x)
    }

    /// Forward map: the configuration with actuator lengths `lengths_m`,
    /// by Newton iteration from `start`. Returns `None` if it does not
    /// converge (unreachable lengths).
    pub fn solve(&self, lengths_m: &Vec3, start: &Vec3) -> Option<LinkageState> {
        let mut q = *start;
        for _ in 0..NEWTON_MAX_ITERATIONS {
            let st = self.evaluate(&q);
            let res = lengths_m - st.lengths_m;
            if res.amax() < NEWTON_TOLERANCE_M {
                return Some(st);
            }
            if st.dq_dl == Mat3::zeros() {
                return None;
            }
            let step = st.dq_dl * res;
            // Limit the step so a bad start cannot throw the angles around.
            let scale = (0.3 / step.amax()).min(1.0);
            q += step * scale;
            if !q.iter().all(|v| v.is_finite()) {
                return None;
            }
        }
        None
    }
}

impl LinkageState {
    /// d foot / d lengths (in L): how the foot moves per actuator length.
    pub fn foot_per_length(&self) -> Mat3 {
        self.dfoot_dq * self.dq_dl
    }

    /// d com / d lengths (in L).
    pub fn com_per_length(&self) -> Mat3 {
        self.dcom_dq * self.dq_dl
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octopus3() -> LinkagePoints {
        LinkagePoints {
            u: [Vec3::new(0.0, 0.234, 0.135), Vec3::new(0.0, 0.234, -0.135)],
            s: [Vec3::new(0.0, 0.059, 0.034), Vec3::new(0.0, 0.059, -0.034)],
            foot_t: Vec3::new(0.1, 0.0, 0.0),
            com_t: Vec3::new(0.11, 0.05, 0.0),
        }
    }

    #[test]
    fn home_lengths_put_the_foot_where_robot_iii_says() {
        // robot-iii.md: all strokes at minimum => foot at L (0.775563, 0.026033, 0).
        let lk = octopus3();
        let st = lk
            .solve(&Vec3::new(0.676, 0.698, 0.698), &Vec3::new(0.0, 0.0, 0.7))
            .unwrap();
        assert!(
            (st.foot_l - Vec3::new(0.775563, 0.026033, 0.0)).amax() < 1e-6,
            "{:?}",
            st.foot_l
        );
        let st = lk
            .solve(&Vec3::new(1.091, 1.112, 1.112), &Vec3::new(0.0, 0.0, 0.7))
            .unwrap();
        assert!(
            (st.foot_l - Vec3::new(1.190933, -0.012679, 0.0)).amax() < 1e-6,
            "{:?}",
            st.foot_l
        );
    }

    #[test]
    fn derivatives_match_central_differences() {
        let lk = octopus3();
        let q = Vec3::new(0.2, -0.1, 0.85);
        let st = lk.evaluate(&q);
        let h = 1e-6;
        for j in 0..3 {
            let mut dq = Vec3::zeros();
            dq[j] = h;
            let lp = lk.evaluate(&(q + dq));
            let lm = lk.evaluate(&(q - dq));
            let dl = (lp.lengths_m - lm.lengths_m) / (2.0 * h);
            let df = (lp.foot_l - lm.foot_l) / (2.0 * h);
            assert!((dl - st.dl_dq.column(j)).amax() < 1e-8);
            assert!((df - st.dfoot_dq.column(j)).amax() < 1e-8);
        }
    }

    #[test]
    fn inverse_then_forward_round_trips() {
        let lk = octopus3();
        let foot = Vec3::new(0.9, -0.1, 0.15);
        let q = lk.q_for_foot(&foot);
        assert!((lk.foot_of(&q) - foot).norm() < 1e-12);
        let l = lk.lengths_of(&q);
        let st = lk.solve(&l, &Vec3::new(0.0, 0.0, 0.8)).unwrap();
        assert!((st.foot_l - foot).norm() < 1e-9);
    }
}
