//! Ground truth the simulator exposes to tests: what really happened in the
//! last control cycle (values at the end of its last physics sub-step).

use nalgebra::Vector3;
use octopus_kinematics::BodyPose;
use octopus_robot::AXIS_COUNT;

use crate::terrain::Surface;

type Vec3 = Vector3<f64>;

/// The truth about one foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootTruth {
    /// Foot sphere centre in the world (m).
    pub position_world_m: Vec3,
    /// Foot sphere centre in the body frame (m).
    pub position_body_m: Vec3,
    /// Force the terrain applies to the foot (N, world).
    pub contact_force_world_n: Vec3,
    /// The same in the body frame (N).
    pub contact_force_body_n: Vec3,
    /// External force applied to the foot by the API or the scenario (N, world).
    pub external_force_world_n: Vec3,
    /// Everything the environment applies to the foot: contact + external (N, world).
    pub total_force_world_n: Vec3,
    /// The same in the body frame (N).
    pub total_force_body_n: Vec3,
    /// Whether the terrain pushes on the foot.
    pub in_contact: bool,
    /// The surface carrying the largest normal force, if any.
    pub surface: Option<Surface>,
    /// The ground pushes on the foot.
    pub on_ground: bool,
    /// A box top pushes on the foot.
    pub on_box_top: bool,
    /// A box side pushes on the foot.
    pub on_box_side: bool,
    /// Some touching pair slides (friction at its Coulomb limit).
    pub sliding: bool,
}

impl Default for FootTruth {
    fn default() -> Self {
        FootTruth {
            position_world_m: Vec3::zeros(),
            position_body_m: Vec3::zeros(),
            contact_force_world_n: Vec3::zeros(),
            contact_force_body_n: Vec3::zeros(),
            external_force_world_n: Vec3::zeros(),
            total_force_world_n: Vec3::zeros(),
            total_force_body_n: Vec3::zeros(),
            in_contact: false,
            surface: None,
            on_ground: false,
            on_box_top: false,
            on_box_side: false,
            sliding: false,
        }
    }
}

/// The truth about the whole robot after one cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// Simulated time at the end of the cycle (s).
    pub time_s: f64,
    /// Cycles exchanged so far.
    pub cycle: u64,
    /// Body pose in the world (W←B).
    pub body_pose: BodyPose,
    /// Body-origin velocity (m/s, world).
    pub body_velocity_world_m_s: Vec3,
    /// Body angular velocity (rad/s, world).
    pub body_angular_velocity_world_rad_s: Vec3,
    /// Per leg (index 0–5 = leg 1–6).
    pub feet: [FootTruth; 6],
    /// True actuator lengths (m).
    pub actuator_length_m: [f64; AXIS_COUNT],
    /// True actuator velocities (m/s).
    pub actuator_velocity_m_s: [f64; AXIS_COUNT],
    /// Force the mechanism needs from each actuator (N, positive = the
    /// actuator must push outward): from foot forces, thigh gravity and thigh
    /// inertia, by virtual work on the plant's own linkage model.
    pub actuator_load_n: [f64; AXIS_COUNT],
    /// Work each actuator has done on the linkage since t = 0 (J): the sum
    /// of load × travel over every physics sub-step (energy bookkeeping).
    pub actuator_work_j: [f64; AXIS_COUNT],
    /// Force the motor delivers at the screw (N, positive outward).
    pub motor_force_n: [f64; AXIS_COUNT],
    /// True motor current (A), before measurement noise and quantisation.
    pub motor_current_a: [f64; AXIS_COUNT],
    /// Whether each actuator's brake grips.
    pub braked: [bool; AXIS_COUNT],
}

impl Default for GroundTruth {
    fn default() -> Self {
        GroundTruth {
            time_s: 0.0,
            cycle: 0,
            body_pose: BodyPose::level(Vec3::zeros()),
            body_velocity_world_m_s: Vec3::zeros(),
            body_angular_velocity_world_rad_s: Vec3::zeros(),
            feet: [FootTruth::default(); 6],
            actuator_length_m: [0.0; AXIS_COUNT],
            actuator_velocity_m_s: [0.0; AXIS_COUNT],
            actuator_load_n: [0.0; AXIS_COUNT],
            actuator_work_j: [0.0; AXIS_COUNT],
            motor_force_n: [0.0; AXIS_COUNT],
            motor_current_a: [0.0; AXIS_COUNT],
            braked: [false; AXIS_COUNT],
        }
    }
}

impl GroundTruth {
    /// Body-origin velocity in the body frame (m/s).
    pub fn body_velocity_body_m_s(&self) -> Vec3 {
        self.body_pose
            .rotation
            .inverse_transform_vector(&self.body_velocity_world_m_s)
    }

    /// Body angular velocity in the body frame (rad/s).
    pub fn body_angular_velocity_body_rad_s(&self) -> Vec3 {
        self.body_pose
            .rotation
            .inverse_transform_vector(&self.body_angular_velocity_world_rad_s)
    }

    /// Sum of the vertical (world y) contact forces on all feet (N).
    pub fn total_vertical_contact_force_n(&self) -> f64 {
        self.feet.iter().map(|f| f.contact_force_world_n.y).sum()
    }
}
