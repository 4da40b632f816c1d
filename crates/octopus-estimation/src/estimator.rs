//! The per-cycle force estimator: motor currents of the 18 drives to the six
//! foot forces (paper Eq. 13–21).
//!
//! Per actuator, with the filtered current I, velocity v and acceleration a:
//!
//! ```text
//! screw force  F_s = η·Kt·I·2π/S                                (Eq. 18–19)
//! contact part f_c = F_s − m_r·a − ⟨F_c·clamp(v/v_band, −1, 1)⟩ − b·v − f_leg − bias
//! foot force   F_L = J_force · f_c,   F_B = R_BL · F_L           (Eq. 13)
//! ```
//!
//! (⟨·⟩: the Coulomb force is computed per raw sample, then filtered like the
//! current, since it is not linear in v.)
//!
//! `f_leg` is what the thigh's weight and inertia ask of the three actuators,
//! by virtual work with v_c = J_c·l̇ (centre of mass) and ω = J_ω·l̇:
//! f_leg = −J_cᵀ·m·(g_L − J_c·l̈) + J_ωᵀ·I_L·J_ω·l̈, with g_L gravity in the
//! leg frame for a level body (no IMU: gravity is body −y) and I_L the thigh
//! inertia turned into the leg frame. Velocity-product terms (centripetal,
//! Coriolis, gyroscopic) are dropped: at the fastest gait move (0.2 m/s, the
//! thigh turning at about 0.2 rad/s) they are about 1 N on the 10 kg thigh.
//! The UPS limbs' own mass is lumped into the body by the description.
//!
//! Positions go through the same filter as the currents (as in the published
//! implementation) so that the pose the Jacobian is taken at is the pose the
//! filtered current belongs to; `filter.positions = false` uses the raw pose.
//! FK runs here, warm-started per leg.

use octopus_bus::BusFeedback;
use octopus_kinematics::{
    FkError, FkSeed, FkSolution, JacobianError, LEG_COUNT, LegJacobians, LegKinematics, Mat3,
    Mounting, Vec3,
};
use octopus_robot::{AXIS_COUNT, AxisId, RobotDescription};

use crate::calibration::{Calibration, CalibrationError, config_id};
use crate::config::{CompensationConfig, ConfigError, EstimationConfig};
use crate::filter::ChannelFilter;

/// One cycle of drive feedback, per axis in [`AxisId`] index order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorInput {
    /// Actuator lengths (m).
    pub position_m: [f64; AXIS_COUNT],
    /// Actuator velocities (m/s), positive extending.
    pub velocity_m_s: [f64; AXIS_COUNT],
    /// Motor currents (A), positive driving the actuator outward.
    pub current_a: [f64; AXIS_COUNT],
}

impl Default for EstimatorInput {
    fn default() -> Self {
        EstimatorInput {
            position_m: [0.0; AXIS_COUNT],
            velocity_m_s: [0.0; AXIS_COUNT],
            current_a: [0.0; AXIS_COUNT],
        }
    }
}

impl EstimatorInput {
    /// The input from a bus exchange's feedback.
    pub fn from_bus(feedback: &BusFeedback) -> Self {
        let mut input = EstimatorInput::default();
        input.fill_from_bus(feedback);
        input
    }

    /// Overwrites this input from a bus exchange's feedback.
    pub fn fill_from_bus(&mut self, feedback: &BusFeedback) {
        for (i, axis) in feedback.axes.iter().enumerate() {
            self.position_m[i] = axis.position_m;
            self.velocity_m_s[i] = axis.velocity_m_s;
            self.current_a[i] = axis.current_a;
        }
    }
}

/// The model terms of one leg's three actuators (N, positive pushing), all
/// computed every cycle; only the enabled ones are subtracted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelTerms {
    /// Screw force from the filtered current, η·Kt·I·2π/S.
    pub screw_n: Vec3,
    /// Reflected actuator inertia × acceleration.
    pub actuator_inertia_n: Vec3,
    /// Coulomb friction: F_c·clamp(v/v_band, −1, 1) of the raw velocity,
    /// then filtered like the current.
    pub coulomb_n: Vec3,
    /// Viscous friction.
    pub viscous_n: Vec3,
    /// Holding the thigh against gravity.
    pub leg_gravity_n: Vec3,
    /// Accelerating the thigh.
    pub leg_inertia_n: Vec3,
    /// Calibration bias.
    pub bias_n: Vec3,
}

/// One leg's estimate for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegEstimate {
    /// Force the environment applies to the foot, leg frame (N).
    pub force_leg_n: Vec3,
    /// The same in the body frame (N): +y is the ground pushing up, +z pushing back.
    pub force_body_n: Vec3,
    /// Contact force at the three actuators after every enabled term (N).
    pub actuator_contact_n: Vec3,
    /// The model terms.
    pub terms: ModelTerms,
    /// Foot tip in the body frame at the pose the force refers to (from the
    /// filtered lengths when `filter.positions`, so delayed like the force) (m).
    pub foot_body_m: Vec3,
    /// Filtered currents (A).
    pub current_a: Vec3,
    /// Filtered velocities (m/s).
    pub velocity_m_s: Vec3,
    /// Accelerations from the filtered velocities (m/s²).
    pub acceleration_m_s2: Vec3,
    /// False when this leg's kinematics failed this cycle; the other fields
    /// then hold the last good values.
    pub valid: bool,
}

impl LegEstimate {
    /// The body-frame foot force along a direction (N), e.g. −y for a load
    /// hanging from the foot, +y for the ground.
    pub fn force_along(&self, direction_body: &Vec3) -> f64 {
        self.force_body_n.dot(&direction_body.normalize())
    }
}

impl Default for LegEstimate {
    fn default() -> Self {
        LegEstimate {
            force_leg_n: Vec3::zeros(),
            force_body_n: Vec3::zeros(),
            actuator_contact_n: Vec3::zeros(),
            terms: ModelTerms::default(),
            foot_body_m: Vec3::zeros(),
            current_a: Vec3::zeros(),
            velocity_m_s: Vec3::zeros(),
            acceleration_m_s2: Vec3::zeros(),
            valid: false,
        }
    }
}

/// The six legs' estimates for one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceEstimate {
    /// Index of the cycle (number of [`ForceEstimator::update`] calls before it).
    pub cycle: u64,
    /// Per leg, index 0–5.
    pub legs: [LegEstimate; LEG_COUNT],
}

impl ForceEstimate {
    /// The six body-frame foot forces (N).
    pub fn forces_body_n(&self) -> [Vec3; LEG_COUNT] {
        self.legs.each_ref().map(|l| l.force_body_n)
    }
}

/// Why a cycle gave no (complete) estimate. Names the axis or leg.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// An input is NaN or infinite; nothing was updated this cycle.
    #[error("{axis}: {quantity} is not finite ({value}); estimate not updated")]
    NonFinite {
        /// The axis.
        axis: AxisId,
        /// `position`, `velocity` or `current`.
        quantity: &'static str,
        /// The value.
        value: f64,
    },
    /// The forward kinematics of a leg failed; that leg keeps its last estimate.
    #[error("leg {leg}: {source}")]
    Kinematics {
        /// Leg number 1–6.
        leg: usize,
        /// The kinematics error.
        source: FkError,
    },
    /// A leg's Jacobian is singular; that leg keeps its last estimate.
    #[error("leg {leg}: {source}")]
    Jacobian {
        /// Leg number 1–6.
        leg: usize,
        /// The Jacobian error.
        source: JacobianError,
    },
}

/// Where a calibration capture stands.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationStatus {
    /// No capture running.
    Idle,
    /// Averaging: `captured` of `target` cycles done.
    Capturing {
        /// Cycles averaged so far.
        captured: u32,
        /// Cycles to average.
        target: u32,
    },
    /// The last capture finished and is applied.
    Complete,
    /// The last capture was aborted.
    Failed(CalibrationError),
}

/// The constants of the actuator and thigh model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LegModel {
    pub force_per_amp_n: f64,
    pub reflected_inertia_kg: f64,
    pub coulomb_n: f64,
    pub viscous_n_s_per_m: f64,
    pub coulomb_band_m_s: f64,
    pub thigh_mass_kg: f64,
    pub thigh_com_t_m: Vec3,
    pub thigh_inertia_kg_m2: Vec3,
}

impl LegModel {
    /// Coulomb friction force at velocity `v` (N), the sign smoothed over the band.
    pub(crate) fn coulomb(&self, v: f64) -> f64 {
        self.coulomb_n * (v / self.coulomb_band_m_s).clamp(-1.0, 1.0)
    }

    fn new(desc: &RobotDescription, comp: &CompensationConfig) -> Self {
        LegModel {
            force_per_amp_n: desc.drive.screw_force_per_amp_n(),
            reflected_inertia_kg: desc.drive.reflected_inertia_kg,
            coulomb_n: desc.drive.coulomb_friction_n,
            viscous_n_s_per_m: desc.drive.viscous_friction_n_s_per_m,
            coulomb_band_m_s: comp.coulomb_velocity_band_m_s,
            thigh_mass_kg: desc.mass.thigh_mass_kg,
            thigh_com_t_m: desc.mass.thigh_com_t_m,
            thigh_inertia_kg_m2: desc.mass.thigh_inertia_kg_m2,
        }
    }
}

/// The thigh's centre of mass and its velocity Jacobians at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ThighJacobians {
    /// Centre of mass in the leg frame (m).
    pub com_m: Vec3,
    /// v_c = `linear` · l̇.
    pub linear: Mat3,
    /// ω = `angular` · l̇ (rad/s per m/s).
    pub angular: Mat3,
    /// Rotation L←T of the thigh.
    pub rotation: Mat3,
}

/// The thigh's Jacobians at the FK solution `sol` with leg Jacobians `jac`:
/// q̇ = (∂p/∂q)⁻¹·fk·l̇ for q = (α, β, l1), then v_c = (∂c/∂q)·q̇ and
/// ω = α̇·ŷ + β̇·a_j.
pub(crate) fn thigh_jacobians(
    com_t_m: &Vec3,
    sol: &FkSolution,
    jac: &LegJacobians,
) -> Result<ThighJacobians, JacobianError> {
    let (alpha, beta, l1) = (sol.pose.alpha_rad, sol.pose.beta_rad, sol.pose.l1_m);
    let r = LegKinematics::rotation(alpha, beta);
    let u: Vec3 = r.column(0).into();
    let com = r * (com_t_m + Vec3::new(l1, 0.0, 0.0));
    let axis_a = Vec3::y();
    let axis_b = Vec3::new(alpha.sin(), 0.0, alpha.cos());
    // ∂p/∂q for the foot and the centre of mass.
    let foot = &sol.foot_m;
    let dp_dq = Mat3::from_columns(&[axis_a.cross(foot), axis_b.cross(foot), u]);
    let dc_dq = Mat3::from_columns(&[axis_a.cross(&com), axis_b.cross(&com), u]);
    let dw_dq = Mat3::from_columns(&[axis_a, axis_b, Vec3::zeros()]);
    let det = dp_dq.determinant();
    let dq_dp = dp_dq
        .try_inverse()
        .filter(|_| det.abs() > 1e-9)
        .ok_or(JacobianError::Singular { det })?;
    let dq_dl = dq_dp * jac.fk;
    Ok(ThighJacobians {
        com_m: com,
        linear: dc_dq * dq_dl,
        angular: dw_dq * dq_dl,
        rotation: r,
    })
}

/// Model terms for one leg. `i`, `v`, `a` are the leg's filtered current,
/// velocity and acceleration, `coulomb` its filtered Coulomb force;
/// `gravity_leg` is g in the leg frame (m/s²).
pub(crate) fn model_terms(
    model: &LegModel,
    thigh: &ThighJacobians,
    gravity_leg: &Vec3,
    i: &Vec3,
    v: &Vec3,
    a: &Vec3,
    coulomb: &Vec3,
) -> ModelTerms {
    let jc = &thigh.linear;
    let jw = &thigh.angular;
    let com_acc = jc * a;
    // Thigh inertia in the leg frame: R·diag(I_T)·Rᵀ.
    let inertia_leg = thigh.rotation
        * Mat3::from_diagonal(&model.thigh_inertia_kg_m2)
        * thigh.rotation.transpose();
    let angular_acc = jw * a;
    ModelTerms {
        screw_n: i * model.force_per_amp_n,
        actuator_inertia_n: a * model.reflected_inertia_kg,
        coulomb_n: *coulomb,
        viscous_n: v * model.viscous_n_s_per_m,
        leg_gravity_n: -(jc.transpose() * gravity_leg) * model.thigh_mass_kg,
        leg_inertia_n: (jc.transpose() * com_acc) * model.thigh_mass_kg
            + jw.transpose() * (inertia_leg * angular_acc),
        bias_n: Vec3::zeros(),
    }
}

/// The contact part of the screw force: screw force minus every enabled term and the bias.
pub(crate) fn contact_force(terms: &ModelTerms, comp: &CompensationConfig) -> Vec3 {
    let mut f = terms.screw_n - terms.bias_n;
    let on = |flag: bool, t: &Vec3| if flag { *t } else { Vec3::zeros() };
    f -= on(comp.actuator_inertia, &terms.actuator_inertia_n);
    f -= on(comp.coulomb_friction, &terms.coulomb_n);
    f -= on(comp.viscous_friction, &terms.viscous_n);
    f -= on(comp.leg_gravity, &terms.leg_gravity_n);
    f -= on(comp.leg_inertia, &terms.leg_inertia_n);
    f
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Capture {
    target: u32,
    captured: u32,
    sum: [Vec3; LEG_COUNT],
}

/// The six-leg force estimator. Build once, call [`ForceEstimator::update`]
/// every cycle; it allocates nothing per cycle.
#[derive(Debug, Clone)]
pub struct ForceEstimator {
    config: EstimationConfig,
    config_id: String,
    legs: [LegKinematics; LEG_COUNT],
    mountings: [Mounting; LEG_COUNT],
    model: LegModel,
    gravity_leg: [Vec3; LEG_COUNT],
    current_filter: ChannelFilter,
    velocity_filter: ChannelFilter,
    position_filter: ChannelFilter,
    coulomb_filter: ChannelFilter,
    seeds: [Option<FkSeed>; LEG_COUNT],
    current_f: [f64; AXIS_COUNT],
    position_f: [f64; AXIS_COUNT],
    coulomb_raw: [f64; AXIS_COUNT],
    coulomb_f: [f64; AXIS_COUNT],
    velocity_f: [f64; AXIS_COUNT],
    acceleration_f: [f64; AXIS_COUNT],
    bias: [Vec3; LEG_COUNT],
    /// Pre-built so completing a capture in the cycle allocates nothing;
    /// meaningful only when `calibrated`.
    calibration: Calibration,
    calibrated: bool,
    capture: Option<Capture>,
    status: CalibrationStatus,
    cycle: u64,
    out: ForceEstimate,
}

fn leg3(a: &[f64; AXIS_COUNT], leg: usize) -> Vec3 {
    Vec3::new(a[3 * leg], a[3 * leg + 1], a[3 * leg + 2])
}

impl ForceEstimator {
    /// An estimator for a robot and a config (validated here).
    pub fn new(desc: &RobotDescription, config: &EstimationConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let mountings = desc.legs.each_ref().map(|l| l.mounting);
        let g_body = Vec3::new(0.0, -config.gravity_m_s2, 0.0);
        Ok(ForceEstimator {
            config: config.clone(),
            config_id: config_id(desc, config),
            legs: desc.legs.each_ref().map(|l| LegKinematics::new(l.geometry)),
            gravity_leg: mountings.map(|m| m.vector_to_leg(&g_body)),
            mountings,
            model: LegModel::new(desc, &config.compensation),
            current_filter: ChannelFilter::new(&config.filter, config.sample_rate_hz),
            velocity_filter: ChannelFilter::new(&config.filter, config.sample_rate_hz),
            position_filter: ChannelFilter::new(&config.filter, config.sample_rate_hz),
            coulomb_filter: ChannelFilter::new(&config.filter, config.sample_rate_hz),
            seeds: [None; LEG_COUNT],
            current_f: [0.0; AXIS_COUNT],
            position_f: [0.0; AXIS_COUNT],
            coulomb_raw: [0.0; AXIS_COUNT],
            coulomb_f: [0.0; AXIS_COUNT],
            velocity_f: [0.0; AXIS_COUNT],
            acceleration_f: [0.0; AXIS_COUNT],
            bias: [Vec3::zeros(); LEG_COUNT],
            calibration: Calibration {
                config_id: config_id(desc, config),
                robot: desc.name.clone(),
                cycles: 0,
                bias_actuator_n: [[0.0; 3]; LEG_COUNT],
            },
            calibrated: false,
            capture: None,
            status: CalibrationStatus::Idle,
            cycle: 0,
            out: ForceEstimate::default(),
        })
    }

    /// The config in use.
    pub fn config(&self) -> &EstimationConfig {
        &self.config
    }

    /// Identifier of (description, estimate settings), as stored in a calibration.
    pub fn config_id(&self) -> &str {
        &self.config_id
    }

    /// Replaces the gravity vector in the body frame (m/s²). Octopus III has
    /// no IMU and the default is the level body's (0, −g, 0); this is for an
    /// attitude source or for tests of a tilted body.
    pub fn set_gravity_body(&mut self, gravity_body_m_s2: Vec3) {
        self.gravity_leg = self.mountings.map(|m| m.vector_to_leg(&gravity_body_m_s2));
    }

    /// Delay of the filtered signals for slowly varying input (samples).
    pub fn filter_delay_samples(&self) -> f64 {
        self.current_filter.ramp_delay_samples()
    }

    /// The last cycle's estimate.
    pub fn estimate(&self) -> &ForceEstimate {
        &self.out
    }

    /// Runs one cycle: filters the 18 axes, solves each leg's FK, subtracts the
    /// model terms and maps the contact forces to the feet.
    ///
    /// A non-finite input is refused before anything changes. A leg whose
    /// kinematics fail is marked invalid (its last values kept) and the first
    /// such leg is reported; the other legs are still estimated.
    pub fn update(&mut self, input: &EstimatorInput) -> Result<&ForceEstimate, EstimateError> {
        let cycle = self.cycle;
        self.cycle += 1;
        for axis in 0..AXIS_COUNT {
            for (quantity, value) in [
                ("position", input.position_m[axis]),
                ("velocity", input.velocity_m_s[axis]),
                ("current", input.current_a[axis]),
            ] {
                if !value.is_finite() {
                    return Err(EstimateError::NonFinite {
                        axis: AxisId::from_index(axis).expect("axis index below AXIS_COUNT"),
                        quantity,
                        value,
                    });
                }
            }
        }
        self.current_filter
            .process(&input.current_a, &mut self.current_f, None);
        self.velocity_filter.process(
            &input.velocity_m_s,
            &mut self.velocity_f,
            Some(&mut self.acceleration_f),
        );
        // Coulomb friction is not linear in v: filtering v and then taking the
        // sign would switch it far sooner than the filtered current does.
        // Computing it per raw sample and filtering the force keeps the two
        // aligned through starts, stops and reversals.
        for (c, &v) in self.coulomb_raw.iter_mut().zip(&input.velocity_m_s) {
            *c = self.model.coulomb(v);
        }
        self.coulomb_filter
            .process(&self.coulomb_raw, &mut self.coulomb_f, None);
        if self.config.filter.positions {
            self.position_filter
                .process(&input.position_m, &mut self.position_f, None);
        } else {
            self.position_f = input.position_m;
        }
        self.out.cycle = cycle;
        let mut first_error = None;
        let mut raw_contact = [Vec3::zeros(); LEG_COUNT];
        for (leg, raw) in raw_contact.iter_mut().enumerate() {
            match self.update_leg(leg, &leg3(&self.position_f, leg)) {
                Ok(r) => *raw = r,
                Err(e) => {
                    self.out.legs[leg].valid = false;
                    first_error.get_or_insert(e);
                }
            }
        }
        if first_error.is_none() {
            self.advance_capture(&raw_contact);
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(&self.out),
        }
    }

    /// One leg; returns its contact force before the bias (for calibration).
    fn update_leg(&mut self, leg: usize, lengths: &Vec3) -> Result<Vec3, EstimateError> {
        let number = leg + 1;
        let kin = &self.legs[leg];
        let sol =
            kin.forward(lengths, self.seeds[leg])
                .map_err(|source| EstimateError::Kinematics {
                    leg: number,
                    source,
                })?;
        self.seeds[leg] = Some(sol.seed);
        let jac = kin
            .jacobians(&sol.pose)
            .map_err(|source| EstimateError::Jacobian {
                leg: number,
                source,
            })?;
        let thigh = thigh_jacobians(&self.model.thigh_com_t_m, &sol, &jac).map_err(|source| {
            EstimateError::Jacobian {
                leg: number,
                source,
            }
        })?;
        let i = leg3(&self.current_f, leg);
        let v = leg3(&self.velocity_f, leg);
        let a = leg3(&self.acceleration_f, leg);
        let c = leg3(&self.coulomb_f, leg);
        let mut terms = model_terms(&self.model, &thigh, &self.gravity_leg[leg], &i, &v, &a, &c);
        let comp = &self.config.compensation;
        let raw = contact_force(&terms, comp);
        terms.bias_n = self.bias[leg];
        let f_act = raw - terms.bias_n;
        let force_leg = jac.force * f_act;
        let m = &self.mountings[leg];
        self.out.legs[leg] = LegEstimate {
            force_leg_n: force_leg,
            force_body_n: m.vector_to_body(&force_leg),
            actuator_contact_n: f_act,
            terms,
            foot_body_m: m.to_body(&sol.foot_m),
            current_a: i,
            velocity_m_s: v,
            acceleration_m_s2: a,
            valid: true,
        };
        Ok(raw)
    }

    fn advance_capture(&mut self, raw: &[Vec3; LEG_COUNT]) {
        let Some(cap) = self.capture.as_mut() else {
            return;
        };
        let limit = self.config.calibration.max_speed_m_s;
        if let Some((axis, &speed)) = self
            .velocity_f
            .iter()
            .enumerate()
            .find(|(_, v)| v.abs() > limit)
        {
            self.capture = None;
            self.status = CalibrationStatus::Failed(CalibrationError::Moved {
                axis: AxisId::from_index(axis).expect("axis index below AXIS_COUNT"),
                speed_m_s: speed.abs(),
                limit_m_s: limit,
            });
            return;
        }
        for (s, r) in cap.sum.iter_mut().zip(raw) {
            *s += r;
        }
        cap.captured += 1;
        if cap.captured < cap.target {
            self.status = CalibrationStatus::Capturing {
                captured: cap.captured,
                target: cap.target,
            };
            return;
        }
        let n = f64::from(cap.captured);
        let bias = cap.sum.map(|s| s / n);
        // Only numbers change: the slot's strings were built with the estimator.
        self.calibration.config_id.clone_from(&self.config_id);
        self.calibration.cycles = cap.captured;
        self.calibration.bias_actuator_n = bias.map(|b| [b.x, b.y, b.z]);
        self.capture = None;
        self.bias = bias;
        self.calibrated = true;
        self.status = CalibrationStatus::Complete;
    }

    /// Starts averaging a reference over `calibration.cycles` cycles; the
    /// robot must be at rest (legs in the air, or standing). The current bias
    /// stays applied until the capture completes.
    pub fn start_calibration(&mut self) {
        let n = self.config.calibration.cycles;
        self.start_calibration_cycles(n)
            .expect("calibration.cycles was validated non-zero");
    }

    /// Starts a capture over `cycles` cycles.
    pub fn start_calibration_cycles(&mut self, cycles: u32) -> Result<(), CalibrationError> {
        if cycles == 0 {
            return Err(CalibrationError::NoCycles);
        }
        self.capture = Some(Capture {
            target: cycles,
            captured: 0,
            sum: [Vec3::zeros(); LEG_COUNT],
        });
        self.status = CalibrationStatus::Capturing {
            captured: 0,
            target: cycles,
        };
        Ok(())
    }

    /// Where the capture stands.
    pub fn calibration_status(&self) -> &CalibrationStatus {
        &self.status
    }

    /// The calibration applied, if any (captured or loaded).
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibrated.then_some(&self.calibration)
    }

    /// Applies a stored calibration, refusing one taken with another config.
    pub fn apply_calibration(&mut self, cal: Calibration) -> Result<(), CalibrationError> {
        if cal.config_id != self.config_id {
            return Err(CalibrationError::ConfigMismatch {
                expected: self.config_id.clone(),
                found: cal.config_id,
            });
        }
        self.bias = cal.bias_actuator_n.map(Vec3::from);
        self.calibration = cal;
        self.calibrated = true;
        Ok(())
    }

    /// Removes the bias.
    pub fn clear_calibration(&mut self) {
        self.bias = [Vec3::zeros(); LEG_COUNT];
        self.calibrated = false;
    }

    /// Forgets the filter history and FK seeds (after a bus outage, say); the
    /// next cycle starts the filters from its own values. The cycle count and
    /// the calibration stay.
    pub fn reset_filters(&mut self) {
        self.current_filter.reset();
        self.velocity_filter.reset();
        self.position_filter.reset();
        self.coulomb_filter.reset();
        self.seeds = [None; LEG_COUNT];
    }
}

#[cfg(test)]
mod tests;
