//! The six legs together: leg-frame ↔ body-frame transforms from the mountings,
//! 18 lengths ↔ six feet, and body-frame force Jacobians.

use nalgebra::{Rotation3, Unit};

use crate::leg::{FkError, FkSeed, FkSolution, IkError, IkSolution, JacobianError, LegKinematics};
use crate::{Mat3, Vec3};

/// Number of legs on the robot.
pub const LEG_COUNT: usize = 6;

/// Where a leg frame sits on the body: p_B = rotation · p_L + origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mounting {
    /// Rotation B←L.
    pub rotation: Rotation3<f64>,
    /// U1's centre in the body frame (m).
    pub origin_m: Vec3,
}

impl Mounting {
    /// A mounting written as in `robot-iii.md`: rotation Ry(θy)·Rz(θz), angles in degrees.
    pub fn from_ry_rz_deg(origin_m: Vec3, ry_deg: f64, rz_deg: f64) -> Self {
        let ry = Rotation3::from_axis_angle(&Vec3::y_axis(), ry_deg.to_radians());
        let rz = Rotation3::from_axis_angle(&Unit::new_unchecked(Vec3::z()), rz_deg.to_radians());
        Mounting {
            rotation: ry * rz,
            origin_m,
        }
    }

    /// A point from the leg frame into the body frame.
    pub fn to_body(&self, p_leg: &Vec3) -> Vec3 {
        self.rotation * p_leg + self.origin_m
    }

    /// A point from the body frame into the leg frame.
    pub fn to_leg(&self, p_body: &Vec3) -> Vec3 {
        self.rotation
            .inverse_transform_vector(&(p_body - self.origin_m))
    }

    /// A free vector (force, velocity) from the leg frame into the body frame.
    pub fn vector_to_body(&self, v_leg: &Vec3) -> Vec3 {
        self.rotation * v_leg
    }

    /// A free vector (force, velocity) from the body frame into the leg frame.
    pub fn vector_to_leg(&self, v_body: &Vec3) -> Vec3 {
        self.rotation.inverse_transform_vector(v_body)
    }
}

/// The body's pose in the world: p_W = rotation · p_B + position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Rotation W←B.
    pub rotation: Rotation3<f64>,
    /// Body-frame origin in the world (m).
    pub position_m: Vec3,
}

impl BodyPose {
    /// The body level, its origin at `position_m`.
    pub fn level(position_m: Vec3) -> Self {
        BodyPose {
            rotation: Rotation3::identity(),
            position_m,
        }
    }

    /// A world point into the body frame.
    pub fn to_body(&self, p_world: &Vec3) -> Vec3 {
        self.rotation
            .inverse_transform_vector(&(p_world - self.position_m))
    }

    /// A body point into the world.
    pub fn to_world(&self, p_body: &Vec3) -> Vec3 {
        self.rotation * p_body + self.position_m
    }
}

/// Which kinematic step failed, for which leg.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum BodyKinematicsError {
    /// Inverse kinematics failed.
    #[error("leg {leg}: {source}")]
    Inverse {
        /// Leg number 1–6.
        leg: usize,
        /// The leg's error.
        source: IkError,
    },
    /// Forward kinematics failed.
    #[error("leg {leg}: {source}")]
    Forward {
        /// Leg number 1–6.
        leg: usize,
        /// The leg's error.
        source: FkError,
    },
    /// A Jacobian could not be formed.
    #[error("leg {leg}: {source}")]
    Jacobian {
        /// Leg number 1–6.
        leg: usize,
        /// The leg's error.
        source: JacobianError,
    },
}

/// The six legs and where they are mounted. Index i is leg number i + 1.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyKinematics {
    legs: [LegKinematics; LEG_COUNT],
    mountings: [Mounting; LEG_COUNT],
}

impl BodyKinematics {
    /// Six legs with their mountings, in leg-number order.
    pub fn new(legs: [LegKinematics; LEG_COUNT], mountings: [Mounting; LEG_COUNT]) -> Self {
        BodyKinematics { legs, mountings }
    }

    /// Leg `index` (0–5).
    pub fn leg(&self, index: usize) -> &LegKinematics {
        &self.legs[index]
    }

    /// Mounting of leg `index` (0–5).
    pub fn mounting(&self, index: usize) -> &Mounting {
        &self.mountings[index]
    }

    /// Inverse kinematics of every leg from feet in the body frame.
    pub fn inverse(
        &self,
        feet_body_m: &[Vec3; LEG_COUNT],
    ) -> Result<[IkSolution; LEG_COUNT], BodyKinematicsError> {
        let mut out = [IkSolution {
            lengths_m: Vec3::zeros(),
            pose: crate::leg::LegPose {
                alpha_rad: 0.0,
                beta_rad: 0.0,
                l1_m: 0.0,
            },
        }; LEG_COUNT];
        for (i, slot) in out.iter_mut().enumerate() {
            let p_leg = self.mountings[i].to_leg(&feet_body_m[i]);
            *slot = self.legs[i]
                .inverse(&p_leg)
                .map_err(|source| BodyKinematicsError::Inverse { leg: i + 1, source })?;
        }
        Ok(out)
    }

    /// Inverse kinematics from feet in the world, for a body pose.
    pub fn inverse_world(
        &self,
        body: &BodyPose,
        feet_world_m: &[Vec3; LEG_COUNT],
    ) -> Result<[IkSolution; LEG_COUNT], BodyKinematicsError> {
        self.inverse(&feet_world_m.map(|p| body.to_body(&p)))
    }

    /// Forward kinematics of every leg; returns the solutions (feet in each
    /// leg frame, seeds for next cycle) and the feet in the body frame.
    pub fn forward(
        &self,
        lengths_m: &[Vec3; LEG_COUNT],
        seeds: Option<&[FkSeed; LEG_COUNT]>,
    ) -> Result<([FkSolution; LEG_COUNT], [Vec3; LEG_COUNT]), BodyKinematicsError> {
        let mut sols = [None; LEG_COUNT];
        let mut feet = [Vec3::zeros(); LEG_COUNT];
        for i in 0..LEG_COUNT {
            let sol = self.legs[i]
                .forward(&lengths_m[i], seeds.map(|s| s[i]))
                .map_err(|source| BodyKinematicsError::Forward { leg: i + 1, source })?;
            feet[i] = self.mountings[i].to_body(&sol.foot_m);
            sols[i] = Some(sol);
        }
        Ok((sols.map(|s| s.expect("every leg solved above")), feet))
    }

    /// Forward kinematics to feet in the world, for a body pose.
    pub fn forward_world(
        &self,
        body: &BodyPose,
        lengths_m: &[Vec3; LEG_COUNT],
    ) -> Result<[Vec3; LEG_COUNT], BodyKinematicsError> {
        let (_, feet) = self.forward(lengths_m, None)?;
        Ok(feet.map(|p| body.to_world(&p)))
    }

    /// Body-frame force Jacobian of leg `index` at `pose`: F_foot,B = J · f_act.
    ///
    /// Also returns its inverse (f_act = J⁻¹ · F_foot,B).
    pub fn body_force_jacobian(
        &self,
        index: usize,
        pose: &crate::leg::LegPose,
    ) -> Result<(Mat3, Mat3), BodyKinematicsError> {
        let j =
            self.legs[index]
                .jacobians(pose)
                .map_err(|source| BodyKinematicsError::Jacobian {
                    leg: index + 1,
                    source,
                })?;
        let r = *self.mountings[index].rotation.matrix();
        Ok((r * j.force, j.force_inv * r.transpose()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LegGeometry;

    /// The six mountings of `robot-iii.md`.
    pub(crate) fn octopus3() -> BodyKinematics {
        let (xf, zf, zr, xm) = (0.0679295, -0.3552145, 0.3532904, 0.1234141);
        let m = [
            Mounting::from_ry_rz_deg(Vec3::new(-xf, 0.0, zf), 150.0, -70.0),
            Mounting::from_ry_rz_deg(Vec3::new(-xm, 0.0, 0.0), 180.0, -70.0),
            Mounting::from_ry_rz_deg(Vec3::new(-xf, 0.0, zr), 210.0, -70.0),
            Mounting::from_ry_rz_deg(Vec3::new(xf, 0.0, zf), 30.0, -70.0),
            Mounting::from_ry_rz_deg(Vec3::new(xm, 0.0, 0.0), 0.0, -70.0),
            Mounting::from_ry_rz_deg(Vec3::new(xf, 0.0, zr), 330.0, -70.0),
        ];
        let leg = LegKinematics::new(LegGeometry::octopus3());
        BodyKinematics::new([leg; LEG_COUNT], m)
    }

    fn standing_feet() -> [Vec3; LEG_COUNT] {
        [
            Vec3::new(-0.3, -0.85, -0.65),
            Vec3::new(-0.45, -0.85, 0.0),
            Vec3::new(-0.3, -0.85, 0.65),
            Vec3::new(0.3, -0.85, -0.65),
            Vec3::new(0.45, -0.85, 0.0),
            Vec3::new(0.3, -0.85, 0.65),
        ]
    }

    #[test]
    fn standing_pose_reproduces_published_lengths() {
        let body = octopus3();
        let sols = body.inverse(&standing_feet()).unwrap();
        // robot-iii.md: LF (0.829115, 0.824391, 0.864024), LM (0.810581, 0.831345, 0.831345).
        let lf = Vec3::new(0.829115, 0.824391, 0.864024);
        let lm = Vec3::new(0.810581, 0.831345, 0.831345);
        assert!(
            (sols[0].lengths_m - lf).amax() < 1e-6,
            "LF {:?}",
            sols[0].lengths_m
        );
        assert!(
            (sols[1].lengths_m - lm).amax() < 1e-6,
            "LM {:?}",
            sols[1].lengths_m
        );
        // The robot is symmetric in x and the front/rear mountings are mirror
        // images in z up to 1.9 mm: RF equals LF with actuators 2 and 3 swapped
        // (leg frames are rotated, not mirrored), RM equals LM.
        let swap = |v: Vec3| Vec3::new(v.x, v.z, v.y);
        assert!(
            (sols[3].lengths_m - swap(lf)).amax() < 1e-6,
            "RF {:?}",
            sols[3].lengths_m
        );
        assert!(
            (sols[4].lengths_m - swap(lm)).amax() < 1e-6,
            "RM {:?}",
            sols[4].lengths_m
        );
        // The mirrored rear legs are off by the 1.9 mm mounting difference only.
        assert!((sols[2].lengths_m - swap(lf)).amax() < 3e-3);
        assert!((sols[5].lengths_m - lf).amax() < 3e-3);
    }

    #[test]
    fn body_forward_inverse_round_trip() {
        let body = octopus3();
        let feet = standing_feet();
        let ik = body.inverse(&feet).unwrap();
        let (_, back) = body.forward(&ik.map(|s| s.lengths_m), None).unwrap();
        for i in 0..LEG_COUNT {
            assert!((back[i] - feet[i]).norm() < 1e-9, "leg {}", i + 1);
        }
    }

    #[test]
    fn world_pose_round_trip_with_tilted_body() {
        let body = octopus3();
        let pose = BodyPose {
            rotation: Rotation3::from_euler_angles(0.03, -0.02, 0.05),
            position_m: Vec3::new(0.2, 0.9, -1.0),
        };
        let feet_w =
            standing_feet().map(|p| BodyPose::level(Vec3::new(0.2, 0.9, -1.0)).to_world(&p));
        let ik = body.inverse_world(&pose, &feet_w).unwrap();
        let back = body.forward_world(&pose, &ik.map(|s| s.lengths_m)).unwrap();
        for i in 0..LEG_COUNT {
            assert!((back[i] - feet_w[i]).norm() < 1e-9);
        }
    }

    #[test]
    fn body_force_jacobian_balances_weight_by_virtual_work() {
        // Independent check in the body frame: the power of the foot force along
        // a body-frame foot velocity equals minus the actuator power.
        let body = octopus3();
        let sols = body.inverse(&standing_feet()).unwrap();
        for (i, sol) in sols.iter().enumerate() {
            let (j, j_inv) = body.body_force_jacobian(i, &sol.pose).unwrap();
            let f_body = Vec3::new(10.0, 450.0, -30.0);
            let f_act = j_inv * f_body;
            assert!((j * f_act - f_body).norm() < 1e-9);
            let jac = body.leg(i).jacobians(&sol.pose).unwrap();
            let ldot = Vec3::new(0.01, -0.02, 0.015);
            let v_body = body.mounting(i).vector_to_body(&(jac.fk * ldot));
            assert!((f_body.dot(&v_body) + f_act.dot(&ldot)).abs() < 1e-9);
        }
    }
}
