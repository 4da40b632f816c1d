//! The simulated robot: body, six legs, 18 drives and the terrain, stepped
//! one 1 ms control cycle per [`DriveBus::exchange`].
//!
//! # Model
//!
//! State: body pose and twist (6-DoF rigid body) and the 18 actuator lengths
//! and velocities. The leg linkages are massless except the thigh, a lumped
//! mass at its centre of mass. Each sub-step:
//!
//! 1. every leg's configuration follows from its actuator lengths by the
//!    plant's own forward map ([`crate::linkage`]);
//! 2. the terrain pushes on each foot sphere (spring–damper, stick/slip);
//! 3. the body (with the thighs riding on it) accelerates under foot forces,
//!    gravity and the thighs' motion relative to the body, through its 6×6
//!    spatial inertia about the body origin;
//! 4. each actuator feels the load the linkage needs to balance the foot
//!    force, thigh gravity and thigh inertia — by virtual work,
//!    `load = −J_footᵀ·F_foot − J_comᵀ·m_t·(g − a_com)`, with `J = ∂p/∂l` of
//!    the plant's own linkage model (plus the universal-joint range stops,
//!    through `(∂l/∂q)⁻ᵀ`) — and the leg's three actuators move by
//!    `(m_r·I + m_t·J_comᵀ·J_com)·l̈ = F_motor − friction − load′ (+ end
//!    stops, brakes)`, where `load′` is the load without the thigh's `J_com·l̈`
//!    part (taken implicitly: seen through J_com the thigh can weigh as much
//!    as the 560 kg reflected inertia);
//! 5. semi-implicit Euler integration of body and actuators.
//!
//! The thigh's rotational inertia enters the actuators for its rotation
//! relative to the body (J_ω = ∂ω/∂l of the plant's own linkage).
//!
//! The body feels the thighs' relative translation and rotation one sub-step
//! late (the thighs are 60 of 270 kg, so the lagged coupling is stable).
//!
//! Simplifications: the actuators do not feel the thigh's rotational inertia
//! from the body's own angular acceleration; the foot's spin is ignored at the
//! contact point; the current loop is ideal; the motor force law
//! F = η·Kt·I·2π/S holds in both directions; the universal joint's range
//! (60°) is assumed; body–terrain contact is not modelled (end stops and
//! joint stops keep the body above the feet).

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};
use octopus_bus::cia402::Cia402State;
use octopus_bus::{BusError, BusFeedback, DriveBus, DriveCommand};
use octopus_kinematics::BodyPose;
use octopus_robot::{AXIS_COUNT, AxisId, RobotDescription};

use crate::drive::{AxisConstants, DriveConfig, InjectedFault, SimDrive};
use crate::linkage::LinkagePoints;
use crate::scenario::{FaultEvent, FaultWhen, InitialPose, Scenario, ScenarioFault};
use crate::terrain::{Anchor, ContactParameters, Terrain, foot_contact};
use crate::truth::{FaultFiring, GroundTruth};

type Vec3 = Vector3<f64>;
type Mat3 = Matrix3<f64>;

/// Gravity (m/s², world).
pub const GRAVITY_M_S2: f64 = 9.81;
/// The control period every exchange advances (s).
pub const CYCLE_PERIOD_S: f64 = 0.001;
/// Velocity below which Coulomb friction is regularised (m/s).
const COULOMB_SMOOTHING_M_S: f64 = 1e-3;
/// Mechanical range of the universal joint U1 in α and β (rad). Assumed
/// (not published): 60°, the range the controller's kinematics guarantees.
/// Beyond it a stiff stop acts on the thigh, so that a runaway actuator
/// (stuck encoder, free-wheeling drive) cannot drive the linkage into its
/// singularity (β ≈ 80°).
pub const UJOINT_LIMIT_RAD: f64 = 60.0 * std::f64::consts::PI / 180.0;
/// Stiffness (N·m/rad) and damping (N·m·s/rad) of the universal-joint stops.
const UJOINT_STOP_STIFFNESS: f64 = 2.0e4;
const UJOINT_STOP_DAMPING: f64 = 300.0;
/// Feet of the standing pose in B (`robot-iii.md`), legs 1–6.
pub const STANDING_FEET_BODY_M: [[f64; 3]; 6] = [
    [-0.3, -0.85, -0.65],
    [-0.45, -0.85, 0.0],
    [-0.3, -0.85, 0.65],
    [0.3, -0.85, -0.65],
    [0.45, -0.85, 0.0],
    [0.3, -0.85, 0.65],
];

/// Why a simulated robot could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The initial pose needs a length outside an actuator's stroke.
    #[error(
        "scenario {scenario}: initial pose puts {axis} at {length_m:.4} m, outside its stroke [{min_m}, {max_m}] m"
    )]
    InitialPoseOutOfStroke {
        /// Scenario name.
        scenario: String,
        /// The axis.
        axis: AxisId,
        /// Length needed (m).
        length_m: f64,
        /// Stroke minimum (m).
        min_m: f64,
        /// Stroke maximum (m).
        max_m: f64,
    },
    /// The plant's forward map did not converge for a leg's initial lengths.
    #[error(
        "scenario {scenario}: leg {leg}: initial actuator lengths have no linkage configuration"
    )]
    InitialPoseUnreachable {
        /// Scenario name.
        scenario: String,
        /// Leg number 1–6.
        leg: usize,
    },
    /// A leg index passed to the API is not 0–5.
    #[error("leg index {0} does not exist (0 to 5)")]
    NoSuchLeg(usize),
    /// A phase-conditioned fault names no leg whose phase it could watch (a
    /// frame loss with `when` swing or stance but no leg; the scenario loader
    /// never produces one, only code building a [`Scenario`] can).
    #[error("scenario {scenario}: faults[{index}]: when = {when:?} needs a leg to watch")]
    PhaseFaultWithoutLeg {
        /// Scenario name.
        scenario: String,
        /// Index in [`Scenario::faults`].
        index: usize,
        /// The condition.
        when: FaultWhen,
    },
}

/// One leg of the plant: its linkage, where it sits, its limits.
#[derive(Debug, Clone)]
struct LegPlant {
    points: LinkagePoints,
    rotation_bl: Mat3,
    origin_b: Vec3,
    foot_radius_m: f64,
    strokes: [(f64, f64); 3],
}

/// Per-leg quantities of the current sub-step.
#[derive(Debug, Clone, Copy, Default)]
struct LegWork {
    q: Vec3,
    dq_dl: Mat3,
    foot_b: Vec3,
    com_b: Vec3,
    j_foot_b: Mat3,
    j_com_b: Mat3,
    rotation_bt: Mat3,
    force_w: Vec3,
    /// J̇_com·l̇ (m/s², body frame).
    jdot_ldot: Vec3,
    /// Thigh rotational inertia seen by the actuators: J_ωᵀ·I·J_ω (kg).
    rot_mass: Mat3,
    /// Its velocity-product load: J_ωᵀ·(I·J̇_ω·l̇ + ω×I·ω) (N).
    rot_bias: Vec3,
    /// J_ω (body frame) and J̇_ω·l̇, for the thigh's relative angular acceleration.
    j_omega_b: Mat3,
    jdot_omega: Vec3,
    /// Torque the body must supply to the thigh's relative rotation,
    /// I·α_rel (last sub-step's α_rel) + ω_rel × I·ω_rel (N·m, body frame).
    rel_torque_b: Vec3,
}

/// The simulated Octopus III behind [`DriveBus`].
#[derive(Debug, Clone)]
pub struct SimRobot {
    scenario_name: String,
    substeps: u32,
    legs: [LegPlant; 6],
    axis: AxisConstants,
    drive_cfg: DriveConfig,
    coulomb_n: f64,
    viscous_n_s_per_m: f64,
    body_mass_kg: f64,
    body_com_b: Vec3,
    body_inertia_b: Mat3,
    thigh_mass_kg: f64,
    thigh_inertia_t: Mat3,
    terrain: Terrain,
    contact: ContactParameters,
    // State.
    time_s: f64,
    cycle: u64,
    position_m: Vec3,
    rotation: UnitQuaternion<f64>,
    velocity_m_s: Vec3,
    angular_velocity_rad_s: Vec3,
    length_m: [f64; AXIS_COUNT],
    speed_m_s: [f64; AXIS_COUNT],
    drives: [SimDrive; AXIS_COUNT],
    warm_q: [Vec3; 6],
    anchors: Vec<Anchor>,
    thigh_rel_velocity_b: [Vec3; 6],
    thigh_rel_accel_b: [Vec3; 6],
    thigh_rel_ang_accel_b: [Vec3; 6],
    /// J_com and J_ω of the last two sub-steps, for J̇ (second-order backward
    /// difference; the first-order one pumped energy into a swinging thigh).
    j_com_prev: [[Mat3; 2]; 6],
    j_omega_prev: [[Mat3; 2]; 6],
    thigh_history: u8,
    api_force_w: [Vec3; 6],
    /// The scenario's faults; whether each has fired is in
    /// `truth.fault_firings` (same index).
    faults: Vec<FaultEvent>,
    /// The commands of the last delivered frame (targets in whole counts):
    /// what the drives keep working on while frames are lost.
    last_command: [DriveCommand; AXIS_COUNT],
    /// Cycles of the current frame-loss burst still to come.
    frame_loss_left: u32,
    external: Vec<crate::scenario::ExternalForceEvent>,
    body_forces: Vec<crate::scenario::BodyForceEvent>,
    rng: SplitMix64,
    truth: GroundTruth,
}

/// d/dt of a matrix from its value now and at the last `history` (0–2)
/// sub-steps: second-order backward difference when two are known.
fn time_derivative(now: &Mat3, prev: &[Mat3; 2], history: u8, dt: f64) -> Mat3 {
    match history {
        0 => Mat3::zeros(),
        1 => (now - prev[0]) / dt,
        _ => (now * 3.0 - prev[0] * 4.0 + prev[1]) / (2.0 * dt),
    }
}

fn skew(v: &Vec3) -> Mat3 {
    Mat3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl SimRobot {
    /// Builds the robot of `desc` in `scenario`'s world, places it in the
    /// initial pose with its feet on the terrain, brakes applied, and lets it
    /// settle for `scenario.initial.settle_s` before t = 0. The drives come up
    /// in "switch on disabled" and must be enabled by the controller.
    pub fn new(desc: &RobotDescription, scenario: &Scenario) -> Result<Self, SimError> {
        let legs = desc.legs.each_ref().map(|l| {
            let g = &l.geometry;
            let st = g.strokes();
            LegPlant {
                points: LinkagePoints {
                    u: [g.u(1), g.u(2)],
                    s: [g.s(1), g.s(2)],
                    foot_t: Vec3::new(g.foot_offset_m(), 0.0, 0.0),
                    com_t: desc.mass.thigh_com_t_m,
                },
                rotation_bl: *l.mounting.rotation.matrix(),
                origin_b: l.mounting.origin_m,
                foot_radius_m: l.foot_radius_m,
                strokes: [
                    (st[0].min_m, st[0].max_m),
                    (st[1].min_m, st[1].max_m),
                    (st[2].min_m, st[2].max_m),
                ],
            }
        });
        let d = &desc.drive;
        let axis = AxisConstants {
            force_per_amp_n: d.screw_efficiency
                * d.torque_constant_nm_per_a
                * std::f64::consts::TAU
                * d.gear_ratio
                / d.screw_lead_m,
            peak_current_a: d.peak_current_a,
            max_speed_m_s: d.max_speed_m_s,
            reflected_inertia_kg: d.reflected_inertia_kg.max(1e-3),
            counts_per_m: d.counts_per_m,
        };
        for (index, f) in scenario.faults.iter().enumerate() {
            if f.when != FaultWhen::Time && f.watched_leg().is_none() {
                return Err(SimError::PhaseFaultWithoutLeg {
                    scenario: scenario.name.clone(),
                    index,
                    when: f.when,
                });
            }
        }
        let m = &desc.mass;
        let primitives = scenario.terrain.primitive_count();
        let mut robot = SimRobot {
            scenario_name: scenario.name.clone(),
            substeps: scenario.substeps,
            legs,
            axis,
            drive_cfg: scenario.drives,
            coulomb_n: d.coulomb_friction_n,
            viscous_n_s_per_m: d.viscous_friction_n_s_per_m,
            body_mass_kg: m.body_mass_kg,
            body_com_b: m.body_com_m,
            body_inertia_b: Mat3::from_diagonal(&m.body_inertia_kg_m2),
            thigh_mass_kg: m.thigh_mass_kg,
            thigh_inertia_t: Mat3::from_diagonal(&m.thigh_inertia_kg_m2),
            terrain: scenario.terrain.clone(),
            contact: scenario.contact,
            time_s: 0.0,
            cycle: 0,
            position_m: Vec3::zeros(),
            rotation: UnitQuaternion::identity(),
            velocity_m_s: Vec3::zeros(),
            angular_velocity_rad_s: Vec3::zeros(),
            length_m: [0.0; AXIS_COUNT],
            speed_m_s: [0.0; AXIS_COUNT],
            drives: std::array::from_fn(|_| SimDrive::new()),
            warm_q: [Vec3::zeros(); 6],
            anchors: vec![Anchor::default(); 6 * primitives],
            thigh_rel_velocity_b: [Vec3::zeros(); 6],
            thigh_rel_accel_b: [Vec3::zeros(); 6],
            thigh_rel_ang_accel_b: [Vec3::zeros(); 6],
            j_com_prev: [[Mat3::zeros(); 2]; 6],
            j_omega_prev: [[Mat3::zeros(); 2]; 6],
            thigh_history: 0,
            api_force_w: [Vec3::zeros(); 6],
            faults: scenario.faults.clone(),
            last_command: [DriveCommand::default(); AXIS_COUNT],
            frame_loss_left: 0,
            external: scenario.external_forces.clone(),
            body_forces: scenario.body_forces.clone(),
            rng: SplitMix64(scenario.seed ^ 0x6F63_746F_7075_7333),
            truth: GroundTruth::default(),
        };
        robot.place(scenario)?;
        // Settle with the brakes applied (drives not enabled) before t = 0.
        let idle = [DriveCommand::default(); AXIS_COUNT];
        let mut fb = BusFeedback::default();
        let settle_cycles = (scenario.initial.settle_s / CYCLE_PERIOD_S).round() as u64;
        // Settling places the robot: brakes hold even if the scenario's
        // drives free-wheel when unpowered (that applies from t = 0 on), and
        // neither faults nor external forces act yet.
        let faults = std::mem::take(&mut robot.faults);
        let external = std::mem::take(&mut robot.external);
        let body_forces = std::mem::take(&mut robot.body_forces);
        let power_off = robot.drive_cfg.power_off;
        robot.drive_cfg.power_off = crate::drive::PowerOffBehaviour::Brake;
        for _ in 0..settle_cycles {
            robot.cycle_once(&idle, &mut fb);
        }
        robot.drive_cfg.power_off = power_off;
        robot.faults = faults;
        robot.external = external;
        robot.body_forces = body_forces;
        robot.time_s = 0.0;
        robot.cycle = 0;
        robot.truth.actuator_work_j = [0.0; AXIS_COUNT];
        robot.truth.time_s = 0.0;
        robot.truth.cycle = 0;
        robot.truth.fault_firings = vec![None; robot.faults.len()];
        Ok(robot)
    }

    /// Puts the legs in the initial pose and the body above the terrain,
    /// level, turned by the start yaw and at rest. "standing": the feet keep
    /// their x and z in B and reach down to the surface below each of them
    /// (by the plant's own inverse map), the body 0.85 m above their mean
    /// support height; a foot whose surface is out of its leg's reach stops at
    /// the nearest length in stroke. On flat ground exactly the pose of
    /// `robot-iii.md`. "home": minimum strokes. Either way the body is then
    /// raised until no foot is below the terrain, and the settling (brakes on)
    /// lets it come down onto whatever feet reach: on uneven ground it may end
    /// tilted, on fewer than six feet.
    fn place(&mut self, scenario: &Scenario) -> Result<(), SimError> {
        let [x, z] = scenario.initial.position_xz_m;
        let yaw = UnitQuaternion::from_axis_angle(&Vec3::y_axis(), scenario.initial.yaw_rad);
        let r_wb = *yaw.to_rotation_matrix().matrix();
        let world_xz = |foot_b: &Vec3| {
            let d = r_wb * Vec3::new(foot_b.x, 0.0, foot_b.z);
            (x + d.x, z + d.z)
        };
        let nominal = STANDING_FEET_BODY_M.map(Vec3::from);
        // Foot-centre heights the terrain supports under each standing foot.
        let rest = std::array::from_fn::<f64, 6, _>(|i| {
            let (wx, wz) = world_xz(&nominal[i]);
            let (h, per_radius) = self.terrain.support_below(wx, wz);
            h + self.legs[i].foot_radius_m * per_radius
        });
        let mean_rest = rest.iter().sum::<f64>() / 6.0;
        let body_y_standing = mean_rest - nominal[0].y;
        let mut body_y = f64::NEG_INFINITY;
        for (i, leg) in self.legs.iter().enumerate() {
            let in_stroke = |l: &Vec3| {
                (0..3).all(|k| l[k] >= leg.strokes[k].0 - 1e-9 && l[k] <= leg.strokes[k].1 + 1e-9)
            };
            let lengths_at = |y: f64| {
                let mut foot_b = nominal[i];
                foot_b.y = y;
                let foot_l = leg.rotation_bl.transpose() * (foot_b - leg.origin_b);
                leg.points.lengths_of(&leg.points.q_for_foot(&foot_l))
            };
            let lengths = match scenario.initial.pose {
                InitialPose::Standing => {
                    let want = rest[i] - body_y_standing;
                    let l = lengths_at(want);
                    if in_stroke(&l) {
                        l
                    } else {
                        // Bisect towards the nominal standing height (in
                        // stroke) for the reachable foot height nearest `want`.
                        let (mut ok, mut bad) = (nominal[i].y, want);
                        for _ in 0..60 {
                            let mid = 0.5 * (ok + bad);
                            if in_stroke(&lengths_at(mid)) {
                                ok = mid;
                            } else {
                                bad = mid;
                            }
                        }
                        lengths_at(ok)
                    }
                }
                InitialPose::Home => {
                    Vec3::new(leg.strokes[0].0, leg.strokes[1].0, leg.strokes[2].0)
                }
            };
            for k in 0..3 {
                let (min_m, max_m) = leg.strokes[k];
                if !(lengths[k] >= min_m - 1e-9 && lengths[k] <= max_m + 1e-9) {
                    return Err(SimError::InitialPoseOutOfStroke {
                        scenario: scenario.name.clone(),
                        axis: AxisId::from_index(3 * i + k).expect("index < 18"),
                        length_m: lengths[k],
                        min_m,
                        max_m,
                    });
                }
                self.length_m[3 * i + k] = lengths[k].clamp(min_m, max_m);
            }
            let guess = leg.points.q_for_foot(&Vec3::new(0.8, 0.0, 0.0));
            let st = leg.points.solve(&lengths, &guess).ok_or_else(|| {
                SimError::InitialPoseUnreachable {
                    scenario: scenario.name.clone(),
                    leg: i + 1,
                }
            })?;
            self.warm_q[i] = st.q;
            let foot_b = leg.rotation_bl * st.foot_l + leg.origin_b;
            let (wx, wz) = world_xz(&foot_b);
            let (h, per_radius) = self.terrain.support_below(wx, wz);
            body_y = body_y.max(h + leg.foot_radius_m * per_radius - foot_b.y);
        }
        self.position_m = Vec3::new(x, body_y, z);
        self.rotation = yaw;
        Ok(())
    }

    /// Simulated time since t = 0 (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Control cycles exchanged since t = 0.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// The scenario's name.
    pub fn scenario_name(&self) -> &str {
        &self.scenario_name
    }

    /// What really happened in the last cycle.
    pub fn ground_truth(&self) -> &GroundTruth {
        &self.truth
    }

    /// The terrain the robot walks on.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The CiA 402 state of one drive (as its status word also reports).
    pub fn drive_state(&self, axis: AxisId) -> Cia402State {
        self.drives[axis.index()].state()
    }

    /// Applies a constant force (N, world) to the centre of foot `leg_index`
    /// (0–5) from the next cycle on, e.g. a hanging load; zero removes it.
    /// Adds to any force the scenario applies.
    pub fn set_foot_external_force(
        &mut self,
        leg_index: usize,
        force_world_n: Vec3,
    ) -> Result<(), SimError> {
        let slot = self
            .api_force_w
            .get_mut(leg_index)
            .ok_or(SimError::NoSuchLeg(leg_index))?;
        *slot = force_world_n;
        Ok(())
    }

    /// Injects a fault into one drive now (takes effect in the next cycle).
    pub fn inject_fault(&mut self, axis: AxisId, fault: InjectedFault) {
        let i = axis.index();
        self.drives[i].inject(&fault, self.time_s, self.length_m[i]);
    }

    /// Loses the bus frames of the next `cycles` exchanges (a frame-loss
    /// burst; 0 does nothing, a burst already running is extended if this
    /// one ends later). During a lost cycle:
    ///
    /// - `exchange` returns [`BusError::Timeout`] (no reply within the cycle)
    ///   and leaves the feedback untouched (the last known values, as the
    ///   [`DriveBus`] contract says);
    /// - the drives receive nothing new: each keeps the control word, mode
    ///   and target of the last delivered frame, so a following drive holds
    ///   its last target (no interpolation, no feed-forward), as a CSP drive
    ///   does while its sync frames are missing. The simulated drives have no
    ///   sync-manager watchdog: they hold for a burst of any length, where a
    ///   real drive would fault after its watchdog time (typically 100 ms);
    /// - physics, time and the cycle count run on, and the ground truth is
    ///   recorded as usual ([`GroundTruth::frame_lost`] is set).
    ///
    /// The first delivered frame afterwards is taken as usual: a target that
    /// moved during the burst arrives as one jump.
    pub fn lose_frames(&mut self, cycles: u32) {
        self.frame_loss_left = self.frame_loss_left.max(cycles);
    }

    /// Fires every scenario fault whose time has come and whose condition
    /// holds on the truth of the last completed cycle (no allocation: the
    /// firing slots exist from construction).
    fn fire_due_faults(&mut self) {
        for k in 0..self.faults.len() {
            let f = self.faults[k];
            if self.truth.fault_firings[k].is_some() || f.at_s > self.time_s + 1e-12 {
                continue;
            }
            let leg = f.watched_leg().map(|l| usize::from(l) - 1);
            let ready = match f.when {
                FaultWhen::Time => true,
                FaultWhen::Swing => leg.is_some_and(|l| self.truth.leg_swinging(l)),
                FaultWhen::Stance => leg.is_some_and(|l| self.truth.leg_in_stance(l)),
            };
            if !ready {
                continue;
            }
            self.truth.fault_firings[k] = Some(FaultFiring {
                time_s: self.time_s,
                cycle: self.cycle,
            });
            match f.fault {
                ScenarioFault::Drive { axis, fault } => self.inject_fault(axis, fault),
                ScenarioFault::FrameLoss { cycles, .. } => self.lose_frames(cycles),
            }
        }
    }

    fn external_force(&self, leg: usize, t_s: f64) -> Vec3 {
        let mut f = self.api_force_w[leg];
        for e in &self.external {
            if e.leg == leg && t_s >= e.from_s && t_s < e.until_s {
                f += e.force_world_n;
            }
        }
        f
    }

    /// One control cycle with valid commands; returns whether its frame was
    /// delivered (false: lost in a frame-loss burst, see
    /// [`SimRobot::lose_frames`]; `fb` is then left untouched).
    fn cycle_once(&mut self, commands: &[DriveCommand; AXIS_COUNT], fb: &mut BusFeedback) -> bool {
        self.fire_due_faults();
        let lost = self.frame_loss_left > 0;
        if lost {
            self.frame_loss_left -= 1;
        } else {
            for (last, cmd) in self.last_command.iter_mut().zip(commands) {
                *last = *cmd;
                // The drive receives integer counts.
                last.target_position_m = (cmd.target_position_m * self.axis.counts_per_m).round()
                    / self.axis.counts_per_m;
            }
        }
        for i in 0..AXIS_COUNT {
            // Lost frame: the drive works on with the last command it got.
            let c = self.last_command[i];
            self.drives[i].begin_cycle(
                &c,
                self.time_s,
                self.length_m[i],
                CYCLE_PERIOD_S,
                &self.axis,
            );
        }
        let n = self.substeps;
        let dt = CYCLE_PERIOD_S / n as f64;
        for k in 1..=n {
            let last = k == n;
            self.substep(dt, k as f64 / n as f64, last);
        }
        self.time_s += CYCLE_PERIOD_S;
        self.cycle += 1;
        for i in 0..AXIS_COUNT {
            let noise = self.rng.normal() * self.drive_cfg.current_noise_a;
            // The drives supervise and report every cycle; a lost frame's
            // report never reaches the controller.
            let drive_fb = self.drives[i].end_cycle(
                &self.drive_cfg,
                &self.axis,
                self.time_s,
                CYCLE_PERIOD_S,
                self.length_m[i],
                self.speed_m_s[i],
                noise,
            );
            if !lost {
                fb.axes[i] = drive_fb;
            }
        }
        self.truth.time_s = self.time_s;
        self.truth.cycle = self.cycle;
        self.truth.frame_lost = lost;
        self.truth.frame_loss_cycles_left = self.frame_loss_left;
        !lost
    }

    /// One physics sub-step of `dt` ending at fraction `frac` of the cycle.
    fn substep(&mut self, dt: f64, frac: f64, record: bool) {
        let r_wb = *self.rotation.to_rotation_matrix().matrix();
        let r_bw = r_wb.transpose();
        let w = self.angular_velocity_rad_s;
        let g_w = Vec3::new(0.0, -GRAVITY_M_S2, 0.0);
        let t_s = self.time_s + frac * CYCLE_PERIOD_S;
        let primitives = self.terrain.primitive_count();

        // 1–2. Legs and contacts.
        let mut work = [LegWork::default(); 6];
        for (i, slot) in work.iter_mut().enumerate() {
            let leg = &self.legs[i];
            let lengths = Vec3::new(
                self.length_m[3 * i],
                self.length_m[3 * i + 1],
                self.length_m[3 * i + 2],
            );
            let state = match leg.points.solve(&lengths, &self.warm_q[i]) {
                Some(s) => s,
                // Cannot happen inside the strokes; keep the last configuration.
                None => leg.points.evaluate(&self.warm_q[i]),
            };
            self.warm_q[i] = state.q;
            let j_foot_l = state.foot_per_length();
            let j_com_l = state.com_per_length();
            let foot_b = leg.rotation_bl * state.foot_l + leg.origin_b;
            let com_b = leg.rotation_bl * state.com_l + leg.origin_b;
            let j_foot_b = leg.rotation_bl * j_foot_l;
            let j_com_b = leg.rotation_bl * j_com_l;
            let ldot = Vec3::new(
                self.speed_m_s[3 * i],
                self.speed_m_s[3 * i + 1],
                self.speed_m_s[3 * i + 2],
            );
            let r_foot = r_wb * foot_b;
            let foot_w = self.position_m + r_foot;
            let foot_v = self.velocity_m_s + w.cross(&r_foot) + r_wb * (j_foot_b * ldot);
            let contact = foot_contact(
                &self.terrain,
                &self.contact,
                &foot_w,
                &foot_v,
                leg.foot_radius_m,
                &mut self.anchors[i * primitives..(i + 1) * primitives],
            );
            let ext = self.external_force(i, t_s);
            let force_w = contact.force_n + ext;
            // Thigh motion relative to the body (for its inertia):
            // v = J_c·l̇, a = J_c·l̈ + J̇_c·l̇ (J̇_c by difference over the sub-step).
            self.thigh_rel_velocity_b[i] = j_com_b * ldot;
            let jdot_ldot =
                time_derivative(&j_com_b, &self.j_com_prev[i], self.thigh_history, dt) * ldot;
            self.j_com_prev[i] = [j_com_b, self.j_com_prev[i][0]];
            // The thigh's rotation relative to the body: ω = α̇·y + β̇·Ry(α)·z
            // (in L), so J_ω = R_BL·[y, Ry(α)·z, 0]·∂q/∂l.
            let (sa, ca) = state.q.x.sin_cos();
            let w_q = Mat3::new(0.0, sa, 0.0, 1.0, 0.0, 0.0, 0.0, ca, 0.0);
            let j_omega_b = leg.rotation_bl * w_q * state.dq_dl;
            let rotation_bt = leg.rotation_bl * state.rotation;
            let inertia_b = rotation_bt * self.thigh_inertia_t * rotation_bt.transpose();
            let omega_rel = j_omega_b * ldot;
            let jdot_omega =
                time_derivative(&j_omega_b, &self.j_omega_prev[i], self.thigh_history, dt) * ldot;
            self.j_omega_prev[i] = [j_omega_b, self.j_omega_prev[i][0]];
            let rot_mass = j_omega_b.transpose() * inertia_b * j_omega_b;
            let rot_bias = j_omega_b.transpose()
                * (inertia_b * jdot_omega + omega_rel.cross(&(inertia_b * omega_rel)));
            if record {
                let f = &mut self.truth.feet[i];
                f.position_world_m = foot_w;
                f.position_body_m = foot_b;
                f.contact_force_world_n = contact.force_n;
                f.contact_force_body_n = r_bw * contact.force_n;
                f.external_force_world_n = ext;
                f.total_force_world_n = force_w;
                f.total_force_body_n = r_bw * force_w;
                f.in_contact = contact.main_surface.is_some();
                f.surface = contact.main_surface;
                f.on_ground = contact.ground;
                f.on_box_top = contact.box_top;
                f.on_box_side = contact.box_side;
                f.sliding = contact.sliding;
                f.clearance_m = self.terrain.clearance(&foot_w, leg.foot_radius_m);
            }
            *slot = LegWork {
                q: state.q,
                dq_dl: state.dq_dl,
                foot_b,
                com_b,
                j_foot_b,
                j_com_b,
                rotation_bt,
                force_w,
                jdot_ldot,
                rot_mass,
                rot_bias,
                j_omega_b,
                jdot_omega,
                rel_torque_b: inertia_b * self.thigh_rel_ang_accel_b[i]
                    + omega_rel.cross(&(inertia_b * omega_rel)),
            };
        }
        self.thigh_history = (self.thigh_history + 1).min(2);

        // 3. Body: 6×6 spatial inertia about the body origin (world axes).
        let mut m6 = Matrix6::<f64>::zeros();
        let mut rhs = Vector6::<f64>::zeros();
        let add_mass = |m6: &mut Matrix6<f64>,
                        rhs: &mut Vector6<f64>,
                        mass: f64,
                        r: &Vec3,
                        inertia_w: &Mat3,
                        extra_accel: &Vec3| {
            let s = skew(r);
            let mut blk = m6.fixed_view_mut::<3, 3>(0, 0);
            blk += Mat3::identity() * mass;
            let mut blk = m6.fixed_view_mut::<3, 3>(0, 3);
            blk -= s * mass;
            let mut blk = m6.fixed_view_mut::<3, 3>(3, 0);
            blk += s * mass;
            let mut blk = m6.fixed_view_mut::<3, 3>(3, 3);
            blk += inertia_w - s * s * mass;
            // Gravity, minus velocity-product and relative-motion terms.
            let lin = mass * (g_w - w.cross(&w.cross(r)) - extra_accel);
            let ang = r.cross(&lin) - w.cross(&(inertia_w * w));
            let mut top = rhs.fixed_rows_mut::<3>(0);
            top += lin;
            let mut bot = rhs.fixed_rows_mut::<3>(3);
            bot += ang;
        };
        let r_body = r_wb * self.body_com_b;
        let i_body = r_wb * self.body_inertia_b * r_bw;
        add_mass(
            &mut m6,
            &mut rhs,
            self.body_mass_kg,
            &r_body,
            &i_body,
            &Vec3::zeros(),
        );
        let mut thigh_extra = [Vec3::zeros(); 6];
        for (i, lw) in work.iter().enumerate() {
            let r_c = r_wb * lw.com_b;
            let r_wt = r_wb * lw.rotation_bt;
            let i_t = r_wt * self.thigh_inertia_t * r_wt.transpose();
            // The thigh's motion relative to the body: Coriolis now, and the
            // relative acceleration of the previous sub-step (a one-step lag;
            // the thighs are 60 of 270 kg, so the lagged coupling is stable).
            thigh_extra[i] = 2.0 * w.cross(&(r_wb * self.thigh_rel_velocity_b[i]))
                + r_wb * self.thigh_rel_accel_b[i];
            add_mass(
                &mut m6,
                &mut rhs,
                self.thigh_mass_kg,
                &r_c,
                &i_t,
                &thigh_extra[i],
            );
            let r_f = r_wb * lw.foot_b;
            let mut top = rhs.fixed_rows_mut::<3>(0);
            top += lw.force_w;
            let mut bot = rhs.fixed_rows_mut::<3>(3);
            bot += r_f.cross(&lw.force_w) - r_wb * lw.rel_torque_b;
        }
        for e in &self.body_forces {
            if t_s >= e.from_s && t_s < e.until_s {
                let r_p = r_wb * e.point_body_m;
                let mut top = rhs.fixed_rows_mut::<3>(0);
                top += e.force_world_n;
                let mut bot = rhs.fixed_rows_mut::<3>(3);
                bot += r_p.cross(&e.force_world_n);
            }
        }
        let acc = m6
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(Vector6::zeros);
        let a_o = Vec3::new(acc[0], acc[1], acc[2]);
        let alpha = Vec3::new(acc[3], acc[4], acc[5]);

        // 4. Actuator loads by virtual work, then the actuators.
        let g_b = r_bw * g_w;
        for (i, lw) in work.iter().enumerate() {
            let r_c = r_wb * lw.com_b;
            // Thigh CoM acceleration without the J_c·l̈ part, which is
            // treated implicitly in the actuators' mass matrix below.
            let a_known_w = a_o
                + alpha.cross(&r_c)
                + w.cross(&w.cross(&r_c))
                + 2.0 * w.cross(&(r_wb * self.thigh_rel_velocity_b[i]));
            let f_b = r_bw * lw.force_w;
            let thigh_b = self.thigh_mass_kg * (g_b - r_bw * a_known_w - lw.jdot_ldot);
            let mut load = -(lw.j_foot_b.transpose() * f_b) - lw.j_com_b.transpose() * thigh_b;
            // Universal-joint stops: a generalised force on (α, β), carried by
            // the actuators through (∂l/∂q)⁻ᵀ.
            let q = lw.q;
            if q.x.abs() > UJOINT_LIMIT_RAD || q.y.abs() > UJOINT_LIMIT_RAD {
                {
                    let inv = lw.dq_dl;
                    let ldot = Vec3::new(
                        self.speed_m_s[3 * i],
                        self.speed_m_s[3 * i + 1],
                        self.speed_m_s[3 * i + 2],
                    );
                    let qdot = inv * ldot;
                    let mut tau = Vec3::zeros();
                    for k in 0..2 {
                        let over = q[k].abs() - UJOINT_LIMIT_RAD;
                        if over > 0.0 {
                            tau[k] = -q[k].signum() * UJOINT_STOP_STIFFNESS * over
                                - UJOINT_STOP_DAMPING * qdot[k];
                        }
                    }
                    load -= inv.transpose() * tau;
                }
            }
            load += lw.rot_bias;
            let thigh_mass = lw.j_com_b.transpose() * lw.j_com_b * self.thigh_mass_kg + lw.rot_mass;
            let ldd = self.leg_actuators(i, &load, &thigh_mass, dt, frac, record);
            self.thigh_rel_accel_b[i] = lw.j_com_b * ldd + lw.jdot_ldot;
            self.thigh_rel_ang_accel_b[i] = lw.j_omega_b * ldd + lw.jdot_omega;
        }

        // 5. Body integration (semi-implicit Euler).
        self.velocity_m_s += a_o * dt;
        self.angular_velocity_rad_s += alpha * dt;
        self.position_m += self.velocity_m_s * dt;
        self.rotation =
            UnitQuaternion::from_scaled_axis(self.angular_velocity_rad_s * dt) * self.rotation;
        self.rotation.renormalize_fast();

        if record {
            self.truth.body_pose = BodyPose {
                rotation: self.rotation.to_rotation_matrix(),
                position_m: self.position_m,
            };
            self.truth.body_velocity_world_m_s = self.velocity_m_s;
            self.truth.body_angular_velocity_world_rad_s = self.angular_velocity_rad_s;
            self.truth.actuator_length_m = self.length_m;
            self.truth.actuator_velocity_m_s = self.speed_m_s;
        }
    }

    /// Advances leg `leg`'s three actuators by one sub-step under the
    /// mechanism load `load_n` (everything but the thigh's l̈-proportional
    /// inertia `thigh_mass`·l̈, which enters the leg's 3×3 mass matrix
    /// m_r·I + m_t·J_cᵀ·J_c + J_ωᵀ·I·J_ω: the thigh can weigh as much as the
    /// reflected inertia once seen through J_c, too much to lag explicitly).
    /// Returns l̈.
    fn leg_actuators(
        &mut self,
        leg: usize,
        load_n: &Vec3,
        thigh_mass: &Mat3,
        dt: f64,
        frac: f64,
        record: bool,
    ) -> Vec3 {
        let m_r = self.axis.reflected_inertia_kg;
        let k_s = self.drive_cfg.end_stop_stiffness_n_per_m;
        let c_s = (k_s * m_r).sqrt();
        let hold = self.drive_cfg.brake_holding_force_n;
        let mut rhs = Vec3::zeros();
        let mut locked = [false; 3];
        let mut slip_dir = [0.0; 3];
        let mut motor = [0.0; 3];
        let mut braked = [false; 3];
        for k in 0..3 {
            let ax = 3 * leg + k;
            let x = self.length_m[ax];
            let v = self.speed_m_s[ax];
            let out = self.drives[ax].substep(&self.drive_cfg, &self.axis, frac, dt, x, v);
            motor[k] = out.motor_force_n;
            braked[k] = out.braked;
            let (min_m, max_m) = self.legs[leg].strokes[k];
            let stop = if x < min_m {
                (k_s * (min_m - x) - c_s * v).max(0.0)
            } else if x > max_m {
                (-k_s * (x - max_m) - c_s * v).min(0.0)
            } else {
                0.0
            };
            let friction =
                self.coulomb_n * (v / COULOMB_SMOOTHING_M_S).tanh() + self.viscous_n_s_per_m * v;
            let needed = out.motor_force_n - load_n[k] + stop;
            rhs[k] = needed - friction;
            if out.braked {
                // The brake is a clutch that grips up to its holding force.
                if v == 0.0 && needed.abs() <= hold {
                    locked[k] = true;
                } else {
                    let dir = if v != 0.0 {
                        v.signum()
                    } else {
                        needed.signum()
                    };
                    slip_dir[k] = dir;
                    rhs[k] -= hold * dir;
                }
            }
        }
        let mut mass = Mat3::identity() * m_r + thigh_mass;
        for k in 0..3 {
            if locked[k] {
                for j in 0..3 {
                    mass[(k, j)] = 0.0;
                    mass[(j, k)] = 0.0;
                }
                mass[(k, k)] = 1.0;
                rhs[k] = 0.0;
            }
        }
        let ldd = mass
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(|| rhs / m_r);
        let inertial = thigh_mass * ldd;
        for k in 0..3 {
            let ax = 3 * leg + k;
            let v = self.speed_m_s[ax];
            let mut v_new = if locked[k] { 0.0 } else { v + ldd[k] * dt };
            if slip_dir[k] != 0.0 && v_new * slip_dir[k] < 0.0 {
                // The slipping brake stopped the actuator: it grips again.
                v_new = 0.0;
            }
            self.speed_m_s[ax] = v_new;
            self.length_m[ax] += v_new * dt;
            // Trapezoidal in velocity: F·v_new·dt would over-count the
            // inertial work by F·a·dt²/2 every sub-step.
            self.truth.actuator_work_j[ax] += (load_n[k] + inertial[k]) * 0.5 * (v + v_new) * dt;
            if record {
                self.truth.actuator_load_n[ax] = load_n[k] + inertial[k];
                self.truth.motor_force_n[ax] = motor[k];
                self.truth.motor_current_a[ax] = self.drives[ax].current_a();
                self.truth.braked[ax] = braked[k];
            }
        }
        ldd
    }
}

impl DriveBus for SimRobot {
    /// Advances the simulation by exactly one control period (1 ms).
    ///
    /// During a frame-loss burst ([`SimRobot::lose_frames`], scenario kind
    /// `frame-loss`) the cycle still runs but its frame is lost: returns
    /// [`BusError::Timeout`], the drives keep their last commands and
    /// `feedback` keeps its last values.
    ///
    /// Rejects the whole cycle, without moving anything, if a target is not
    /// finite or does not fit the drives' 32-bit position counts.
    fn exchange(
        &mut self,
        commands: &[DriveCommand; AXIS_COUNT],
        feedback: &mut BusFeedback,
    ) -> Result<(), BusError> {
        for (i, c) in commands.iter().enumerate() {
            let counts = c.target_position_m * self.axis.counts_per_m;
            if !counts.is_finite() || counts.abs() > i32::MAX as f64 {
                let axis = AxisId::from_index(i).expect("index < 18");
                return Err(BusError::Backend(format!(
                    "{axis}: target position {} m is not a finite value within the drive's 32-bit counts; cycle not executed",
                    c.target_position_m
                )
                .into()));
            }
        }
        if self.cycle_once(commands, feedback) {
            Ok(())
        } else {
            Err(BusError::Timeout {
                timeout_us: (CYCLE_PERIOD_S * 1e6).round() as u64,
            })
        }
    }

    fn cycle_period_s(&self) -> f64 {
        CYCLE_PERIOD_S
    }
}

/// SplitMix64: a tiny, portable, seeded generator (bit-identical everywhere).
#[derive(Debug, Clone)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
