//! Kinematics of the Octopus III leg (a UP-2UPS spatial parallel mechanism) and
//! of the six legs mounted on the body.
//!
//! Pure: no clock, no I/O, no allocation. Every function takes the geometry and
//! the state it needs and returns a value or a typed error, never NaN.
//!
//! Frames follow `shared/robot-iii.md`: the leg frame L has its origin at the
//! UP limb's universal joint U1, U1–U3 lie in its x = 0 plane and y is U1's
//! first rotation axis; the thigh frame T is L rotated by Ry(α)·Rz(β) and moved
//! by l1 along its own x axis. See `docs/kinematics.md` for the derivation,
//! the branch handling of the forward solution and the sign conventions.
#![deny(missing_docs)]

mod body;
mod geometry;
mod leg;

pub use body::{BodyKinematics, BodyKinematicsError, BodyPose, LEG_COUNT, Mounting};
pub use geometry::{GeometryError, LegGeometry, Stroke};
pub use leg::{
    Actuator, FkError, FkSeed, FkSolution, IkError, IkSolution, JacobianError, LegJacobians,
    LegKinematics, LegPose,
};

/// A 3-vector of `f64` (metres, newtons or metres per second, as named).
pub type Vec3 = nalgebra::Vector3<f64>;
/// A 3×3 matrix of `f64`.
pub type Mat3 = nalgebra::Matrix3<f64>;
