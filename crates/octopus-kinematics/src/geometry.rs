//! The joint geometry of one UP-2UPS leg and the rules it must obey for the
//! closed-form kinematics to hold.

use crate::Vec3;

/// Points closer than this to a required plane or mirror image count as on it (m).
const ON_PLANE_TOLERANCE_M: f64 = 1e-9;

/// Allowed travel of one actuator, centre to centre (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    /// Shortest length (m).
    pub min_m: f64,
    /// Longest length (m).
    pub max_m: f64,
}

impl Stroke {
    /// Whether `length_m` lies inside the stroke (inclusive).
    pub fn contains(&self, length_m: f64) -> bool {
        length_m >= self.min_m && length_m <= self.max_m
    }

    /// The stroke shrunk by `margin_m` at both ends.
    pub fn shrunk(&self, margin_m: f64) -> Stroke {
        Stroke {
            min_m: self.min_m + margin_m,
            max_m: self.max_m - margin_m,
        }
    }
}

/// A rule of the leg geometry that a description broke.
///
/// [`GeometryError::field`] names the offending point, so a loader can turn it
/// into a key path (`legs[2].u2_m`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A coordinate is NaN or infinite.
    #[error("{field}: every coordinate must be a finite number")]
    NonFinite {
        /// The point or stroke that holds it.
        field: &'static str,
    },
    /// U1 is not the leg frame's origin.
    #[error("u1: U1 is the leg frame's origin and must be (0, 0, 0)")]
    U1NotAtOrigin,
    /// U2 or U3 is off the leg frame's x = 0 plane.
    #[error("{field}: {name} must lie in the leg frame's x = 0 plane")]
    UNotInPlane {
        /// `u2` or `u3`.
        field: &'static str,
        /// `U2` or `U3`.
        name: &'static str,
    },
    /// U3 is not U2 mirrored in the leg's x–y plane.
    #[error("u3: U3 must be U2 mirrored in the leg's x-y plane (same y, opposite z)")]
    UNotMirrored,
    /// U2 lies on the leg's y axis or on its z axis, which leaves the mechanism unconstrained.
    #[error("u2: U2 must have non-zero y and z (off both axes of U1)")]
    UDegenerate,
    /// S3 is not S2 mirrored in the thigh's x–y plane.
    #[error("s3: S3 must be S2 mirrored in the thigh's x-y plane (same x and y, opposite z)")]
    SNotMirrored,
    /// S2 lies on the thigh's x–y plane, which leaves the thigh free to roll.
    #[error("s2: S2 must have non-zero y and z (off the UP limb's axis)")]
    SDegenerate,
    /// The foot tip is off the UP limb's axis.
    #[error("foot: the foot tip must lie on the thigh's x axis (y = z = 0) at x > 0")]
    FootOffAxis,
    /// A stroke is empty or not positive.
    #[error("{field}: stroke must satisfy 0 < min < max (got min {min_m} m, max {max_m} m)")]
    BadStroke {
        /// `stroke_l1`, `stroke_l2` or `stroke_l3`.
        field: &'static str,
        /// The minimum given.
        min_m: f64,
        /// The maximum given.
        max_m: f64,
    },
}

impl GeometryError {
    /// The name of the field that broke the rule (`u2`, `s3`, `stroke_l1`, …).
    pub fn field(&self) -> &'static str {
        match self {
            GeometryError::NonFinite { field }
            | GeometryError::UNotInPlane { field, .. }
            | GeometryError::BadStroke { field, .. } => field,
            GeometryError::U1NotAtOrigin => "u1",
            GeometryError::UNotMirrored => "u3",
            GeometryError::UDegenerate => "u2",
            GeometryError::SNotMirrored => "s3",
            GeometryError::SDegenerate => "s2",
            GeometryError::FootOffAxis => "foot",
        }
    }
}

/// The validated joint geometry of one leg.
///
/// Built only through [`LegGeometry::new`], which enforces the symmetry the
/// closed-form forward kinematics relies on: U2 = (0, a, b), U3 = (0, a, −b)
/// in L; S2 = (sx, h, d), S3 = (sx, h, −d) in T; the foot tip at (f, 0, 0) in T.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeometry {
    pub(crate) u2: Vec3,
    pub(crate) u3: Vec3,
    pub(crate) s2: Vec3,
    pub(crate) s3: Vec3,
    pub(crate) foot_x_m: f64,
    pub(crate) strokes: [Stroke; 3],
}

impl LegGeometry {
    /// Checks the geometry rules and builds the leg.
    ///
    /// `u1`, `u2`, `u3` are in the leg frame, `s2`, `s3`, `foot` in the thigh
    /// frame; `strokes` are for actuators 1 (UP limb), 2 and 3.
    pub fn new(
        u1: Vec3,
        u2: Vec3,
        u3: Vec3,
        s2: Vec3,
        s3: Vec3,
        foot: Vec3,
        strokes: [Stroke; 3],
    ) -> Result<Self, GeometryError> {
        for (field, p) in [
            ("u1", u1),
            ("u2", u2),
            ("u3", u3),
            ("s2", s2),
            ("s3", s3),
            ("foot", foot),
        ] {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(GeometryError::NonFinite { field });
            }
        }
        const STROKE_FIELDS: [&str; 3] = ["stroke_l1", "stroke_l2", "stroke_l3"];
        for (field, s) in STROKE_FIELDS.iter().zip(strokes.iter()) {
            if !(s.min_m.is_finite() && s.max_m.is_finite()) {
                return Err(GeometryError::NonFinite { field });
            }
            if !(s.min_m > 0.0 && s.min_m < s.max_m) {
                return Err(GeometryError::BadStroke {
                    field,
                    min_m: s.min_m,
                    max_m: s.max_m,
                });
            }
        }
        let tol = ON_PLANE_TOLERANCE_M;
        if u1.norm() > tol {
            return Err(GeometryError::U1NotAtOrigin);
        }
        for (field, name, p) in [("u2", "U2", u2), ("u3", "U3", u3)] {
            if p.x.abs() > tol {
                return Err(GeometryError::UNotInPlane { field, name });
            }
        }
        if (u2.y - u3.y).abs() > tol || (u2.z + u3.z).abs() > tol {
            return Err(GeometryError::UNotMirrored);
        }
        if u2.y.abs() <= tol || u2.z.abs() <= tol {
            return Err(GeometryError::UDegenerate);
        }
        if (s2.x - s3.x).abs() > tol || (s2.y - s3.y).abs() > tol || (s2.z + s3.z).abs() > tol {
            return Err(GeometryError::SNotMirrored);
        }
        if s2.z.abs() <= tol {
            return Err(GeometryError::SDegenerate);
        }
        if foot.y.abs() > tol || foot.z.abs() > tol || foot.x <= 0.0 {
            return Err(GeometryError::FootOffAxis);
        }
        Ok(LegGeometry {
            u2,
            u3,
            s2,
            s3,
            foot_x_m: foot.x,
            strokes,
        })
    }

    /// The geometry of `shared/robot-iii.md` (all six legs of Octopus III are identical).
    pub fn octopus3() -> Self {
        LegGeometry::new(
            Vec3::zeros(),
            Vec3::new(0.0, 0.234, 0.135),
            Vec3::new(0.0, 0.234, -0.135),
            Vec3::new(0.0, 0.059, 0.034),
            Vec3::new(0.0, 0.059, -0.034),
            Vec3::new(0.1, 0.0, 0.0),
            [
                Stroke {
                    min_m: 0.676,
                    max_m: 1.091,
                },
                Stroke {
                    min_m: 0.698,
                    max_m: 1.112,
                },
                Stroke {
                    min_m: 0.698,
                    max_m: 1.112,
                },
            ],
        )
        .expect("the built-in Octopus III geometry obeys the geometry rules")
    }

    /// U2 or U3 (index 1 or 2) in the leg frame.
    pub fn u(&self, index: usize) -> Vec3 {
        if index == 1 { self.u2 } else { self.u3 }
    }

    /// S2 or S3 (index 1 or 2) in the thigh frame.
    pub fn s(&self, index: usize) -> Vec3 {
        if index == 1 { self.s2 } else { self.s3 }
    }

    /// Distance from the thigh-frame origin to the foot tip along the UP limb (m).
    pub fn foot_offset_m(&self) -> f64 {
        self.foot_x_m
    }

    /// The strokes of actuators 1, 2, 3.
    pub fn strokes(&self) -> &[Stroke; 3] {
        &self.strokes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts() -> (Vec3, Vec3, Vec3, Vec3, Vec3, Vec3, [Stroke; 3]) {
        let g = LegGeometry::octopus3();
        (
            Vec3::zeros(),
            g.u2,
            g.u3,
            g.s2,
            g.s3,
            Vec3::new(g.foot_x_m, 0.0, 0.0),
            g.strokes,
        )
    }

    #[test]
    fn each_rule_is_enforced() {
        let (u1, u2, u3, s2, s3, f, st) = parts();
        let e = |r: Result<LegGeometry, GeometryError>| r.unwrap_err();
        assert_eq!(
            e(LegGeometry::new(
                Vec3::new(0.0, 0.01, 0.0),
                u2,
                u3,
                s2,
                s3,
                f,
                st
            )),
            GeometryError::U1NotAtOrigin
        );
        let mut bad = u2;
        bad.x = 0.01;
        assert_eq!(
            e(LegGeometry::new(u1, bad, u3, s2, s3, f, st)).field(),
            "u2"
        );
        let mut bad = u3;
        bad.z = -0.2;
        assert_eq!(
            e(LegGeometry::new(u1, u2, bad, s2, s3, f, st)),
            GeometryError::UNotMirrored
        );
        let mut bad = s3;
        bad.y = 0.07;
        assert_eq!(
            e(LegGeometry::new(u1, u2, u3, s2, bad, f, st)),
            GeometryError::SNotMirrored
        );
        assert_eq!(
            e(LegGeometry::new(
                u1,
                u2,
                u3,
                s2,
                s3,
                Vec3::new(0.1, 0.01, 0.0),
                st
            )),
            GeometryError::FootOffAxis
        );
        let mut bad_st = st;
        bad_st[1] = Stroke {
            min_m: 1.2,
            max_m: 1.1,
        };
        assert_eq!(
            e(LegGeometry::new(u1, u2, u3, s2, s3, f, bad_st)).field(),
            "stroke_l2"
        );
        assert_eq!(
            e(LegGeometry::new(
                u1,
                u2,
                u3,
                Vec3::new(0.0, f64::NAN, 0.0),
                s3,
                f,
                st
            )),
            GeometryError::NonFinite { field: "s2" }
        );
    }
}
