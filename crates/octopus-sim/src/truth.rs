//! Ground truth the simulator exposes to tests: what really happened in the
//! last control cycle (values at the end of its last physics sub-step).

use nalgebra::Vector3;
use octopus_kinematics::BodyPose;
use octopus_robot::AXIS_COUNT;

use crate::terrain::Surface;

type Vec3 = Vector3<f64>;

/// A foot counts as in the air (swinging) when the terrain applies no force
/// to it and its sphere is at least this far from every terrain surface (m).
/// 10 mm: well above the contact spring's static compression under a leg's
/// share of the weight (≈ 1 mm), so a foot just unloading or brushing the
/// ground is not taken for a swing.
pub const SWING_CLEARANCE_M: f64 = 0.010;

/// A foot counts as loaded (in stance) when the terrain pushes it up (world
/// +y) with at least this force (N): well above contact noise, well below a
/// leg's share of the robot's weight (≈ 440 N).
pub const STANCE_LOAD_N: f64 = 50.0;

/// When a scenario fault fired (see [`crate::FaultEvent`]).
///
/// The simulator judges a fault's condition on the truth of the last
/// completed cycle and, when it holds, applies the fault before the next
/// cycle runs: `cycle` and `time_s` are that last completed cycle's
/// [`GroundTruth::cycle`] and [`GroundTruth::time_s`] (the truth the
/// decision was made on), and the fault acts from cycle `cycle + 1` on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultFiring {
    /// Simulated time the fault was applied at (s): the end of cycle `cycle`,
    /// the start of the first cycle it acts in.
    pub time_s: f64,
    /// The cycle whose ground truth met the condition.
    pub cycle: u64,
}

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
    /// Gap between the foot sphere and the nearest terrain surface (ground,
    /// slope or any box face) (m); negative while the sphere presses in.
    pub clearance_m: f64,
}

impl FootTruth {
    /// The foot is in the air: no contact force at all and at least
    /// [`SWING_CLEARANCE_M`] clear of the terrain.
    pub fn is_airborne(&self) -> bool {
        !self.in_contact && self.clearance_m >= SWING_CLEARANCE_M
    }

    /// The foot carries load: the terrain pushes it up with at least
    /// [`STANCE_LOAD_N`].
    pub fn is_loaded(&self) -> bool {
        self.contact_force_world_n.y >= STANCE_LOAD_N
    }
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
            clearance_m: 0.0,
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
    /// When each scenario fault fired, at the index it has in
    /// [`crate::Scenario::faults`]; `None` while it has not (yet).
    pub fault_firings: Vec<Option<FaultFiring>>,
    /// This cycle's bus frame was lost (an injected frame-loss burst): the
    /// drives got no new commands and `exchange` returned an error.
    pub frame_lost: bool,
    /// Cycles of the current frame-loss burst still to come after this one.
    pub frame_loss_cycles_left: u32,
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
            fault_firings: Vec::new(),
            frame_lost: false,
            frame_loss_cycles_left: 0,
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

    /// Leg `leg_index` (0–5) is swinging by ground truth: its foot is in the
    /// air ([`FootTruth::is_airborne`]). The condition of
    /// [`crate::FaultWhen::Swing`].
    pub fn leg_swinging(&self, leg_index: usize) -> bool {
        self.feet.get(leg_index).is_some_and(FootTruth::is_airborne)
    }

    /// Leg `leg_index` (0–5) is in stance mid-step by ground truth: its foot
    /// is loaded ([`FootTruth::is_loaded`]) and at least one other foot is in
    /// the air, so the robot is walking, not merely standing. The condition
    /// of [`crate::FaultWhen::Stance`].
    pub fn leg_in_stance(&self, leg_index: usize) -> bool {
        self.feet.get(leg_index).is_some_and(FootTruth::is_loaded)
            && self
                .feet
                .iter()
                .enumerate()
                .any(|(j, f)| j != leg_index && f.is_airborne())
    }

    /// Body attitude `[roll, pitch, yaw]` (rad) from the true rotation W←B,
    /// decomposed as R = Ry(yaw)·Rx(pitch)·Rz(roll): yaw about the world
    /// vertical (CCW from above, 0 = facing −z), pitch about the body's x
    /// (positive = nose up, the front rises), roll about its z (positive =
    /// the right side rises). The convention of the attitude estimate and of
    /// `octoctl export`'s `body_roll_deg`, `body_pitch_deg`, `body_yaw_deg`.
    pub fn body_attitude_rad(&self) -> [f64; 3] {
        let r = self.body_pose.rotation.matrix();
        let pitch = (-r[(1, 2)]).clamp(-1.0, 1.0).asin();
        let roll = r[(1, 0)].atan2(r[(1, 1)]);
        let yaw = r[(0, 2)].atan2(r[(2, 2)]);
        [roll, pitch, yaw]
    }

    /// Sum of the vertical (world y) contact forces on all feet (N).
    pub fn total_vertical_contact_force_n(&self) -> f64 {
        self.feet.iter().map(|f| f.contact_force_world_n.y).sum()
    }
}
