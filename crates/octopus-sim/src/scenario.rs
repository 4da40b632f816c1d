//! Scenarios: terrain, initial pose, noise seed, plant tuning, injected faults
//! and external foot forces, loaded from TOML (`config/scenarios/*.toml`) and
//! validated. Every rule a file can break gives a [`ScenarioError`] naming the
//! file, the key path and the rule; unknown keys are rejected.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use octopus_robot::AxisId;
use serde::Deserialize;

use crate::drive::{DriveConfig, ERROR_INJECTED_DEFAULT, InjectedFault, PowerOffBehaviour};
use crate::terrain::{
    ContactParameters, FrictionRegion, HeightMap, RotatedBox, Slope, SlopePatch, Terrain,
    TerrainBox,
};

type Vec3 = Vector3<f64>;

/// The built-in scenarios, by name: `(name, TOML text)`.
pub const BUILTIN_SCENARIOS: [(&str, &str); 3] = [
    ("flat", include_str!("../../../config/scenarios/flat.toml")),
    (
        "brick-10cm",
        include_str!("../../../config/scenarios/brick-10cm.toml"),
    ),
    (
        "bricks-20cm",
        include_str!("../../../config/scenarios/bricks-20cm.toml"),
    ),
];

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not valid TOML, or does not fit the schema (unknown or missing key,
    /// wrong type); the message carries line, column and key.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value breaks a rule.
    #[error("{file}: {key}: {rule}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Key path, e.g. `faults[0].actuator`.
        key: String,
        /// The rule broken.
        rule: String,
    },
    /// No built-in scenario has this name.
    #[error("no built-in scenario {name:?} (have: flat, brick-10cm, bricks-20cm)")]
    UnknownBuiltin {
        /// The name asked for.
        name: String,
    },
}

impl ScenarioError {
    /// The key path of an [`ScenarioError::Invalid`] error.
    pub fn key(&self) -> Option<&str> {
        match self {
            ScenarioError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

/// Where the robot starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitialPose {
    /// The standing pose of `robot-iii.md`: feet at (∓0.3, −0.85, −0.65),
    /// (∓0.45, −0.85, 0), (∓0.3, −0.85, 0.65) in B, on the ground, body level.
    Standing,
    /// All actuators at minimum stroke, feet on the ground, body level.
    Home,
}

/// Initial state of the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialState {
    /// The leg pose.
    pub pose: InitialPose,
    /// Body origin's world x and z (m); its height follows from the pose.
    pub position_xz_m: [f64; 2],
    /// Body yaw at the start (rad, about +y, CCW from above; 0 faces −z).
    pub yaw_rad: f64,
    /// Simulated time the plant runs, brakes applied, before t = 0 so that the
    /// robot starts at rest on its feet (s).
    pub settle_s: f64,
}

/// When a scenario fault fires once its `at_s` has come (TOML key `when`).
///
/// The phase conditions are judged on the simulator's own ground truth (the
/// truth of the last completed cycle), never on the controller's gait state,
/// so the referee stays independent of what it judges. See
/// [`crate::GroundTruth::leg_swinging`] and
/// [`crate::GroundTruth::leg_in_stance`] for the exact rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FaultWhen {
    /// At `at_s` exactly (the first cycle starting at or after it); `"time"`,
    /// the default.
    #[default]
    Time,
    /// The first cycle from `at_s` on in which the watched leg's foot is in
    /// the air: no contact force and at least
    /// [`crate::SWING_CLEARANCE_M`] clear of the terrain; `"swing"`.
    Swing,
    /// The first cycle from `at_s` on in which the watched leg's foot carries
    /// load (at least [`crate::STANCE_LOAD_N`] upward) while at least one
    /// other foot is in the air, i.e. mid-step, not merely standing;
    /// `"stance"`.
    Stance,
}

/// What a scenario fault does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScenarioFault {
    /// A fault of one drive (drive fault, current spike, stuck encoder).
    Drive {
        /// Which drive.
        axis: AxisId,
        /// What happens to it.
        fault: InjectedFault,
    },
    /// A burst of lost bus frames (`kind = "frame-loss"`): for `cycles`
    /// consecutive cycles `exchange` returns [`octopus_bus::BusError::Timeout`],
    /// the drives get no new commands (they keep following their last target)
    /// and the feedback is not updated, while the physics runs on. See
    /// [`crate::SimRobot::lose_frames`].
    FrameLoss {
        /// How many consecutive cycles lose their frame (≥ 1).
        cycles: u32,
        /// The leg (1–6) whose phase `when` watches; frames are lost for the
        /// whole bus, so it is given only with `when = "swing"`/`"stance"`.
        leg: Option<u8>,
    },
}

/// A fault injected into the simulated robot: from `at_s` on, as soon as
/// `when` holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultEvent {
    /// Earliest time it may fire (s, simulated time from t = 0).
    pub at_s: f64,
    /// The condition it waits for from `at_s` on.
    pub when: FaultWhen,
    /// What happens.
    pub fault: ScenarioFault,
}

impl FaultEvent {
    /// The leg (1–6) whose phase [`FaultEvent::when`] watches: the faulted
    /// drive's leg, or the leg a frame loss names (none for a frame loss at
    /// a time).
    pub fn watched_leg(&self) -> Option<u8> {
        match self.fault {
            ScenarioFault::Drive { axis, .. } => Some(axis.leg),
            ScenarioFault::FrameLoss { leg, .. } => leg,
        }
    }
}

/// Longest frame-loss burst a scenario may ask for (cycles): 60 s at 1 kHz.
pub const MAX_FRAME_LOSS_CYCLES: u32 = 60_000;

/// A known external force on a foot over a time window (e.g. a hanging load).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalForceEvent {
    /// Leg index 0–5.
    pub leg: usize,
    /// Start (s).
    pub from_s: f64,
    /// End (s); infinite if the file gives none.
    pub until_s: f64,
    /// Force applied to the foot centre (N, world frame).
    pub force_world_n: Vec3,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Where it came from (a path or `<built-in NAME>`).
    pub source: PathBuf,
    /// Name.
    pub name: String,
    /// Seed of the current-noise generator.
    pub seed: u64,
    /// Physics sub-steps per 1 ms control cycle.
    pub substeps: u32,
    /// Terrain.
    pub terrain: Terrain,
    /// Start.
    pub initial: InitialState,
    /// Foot contact model.
    pub contact: ContactParameters,
    /// Servo tuning and limits.
    pub drives: DriveConfig,
    /// Injected faults, ordered by `at_s` (ties keep the file's order); the
    /// simulator reports each one's firing at the same index in
    /// [`crate::GroundTruth::fault_firings`].
    pub faults: Vec<FaultEvent>,
    /// External foot forces.
    pub external_forces: Vec<ExternalForceEvent>,
    /// External forces on the body (a push, a towed load).
    pub body_forces: Vec<BodyForceEvent>,
}

/// A known external force on the body over a time window (a push, a rope).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyForceEvent {
    /// Start (s).
    pub from_s: f64,
    /// End (s); infinite if the file gives none.
    pub until_s: f64,
    /// Force (N, world frame).
    pub force_world_n: Vec3,
    /// Where it acts, in the body frame (m).
    pub point_body_m: Vec3,
}

/// Most entries of any one terrain list (`patches`, `ramps`, `boxes`,
/// `rotated_boxes`, `friction`) and of `body_forces`: the contact loop visits
/// every primitive each physics step.
pub const MAX_TERRAIN_ITEMS: usize = 256;

/// Most grid points along either side of `[terrain.height_map]`.
pub const MAX_HEIGHT_MAP_SIDE: usize = 1024;

// ---- the file schema -------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    seed: u64,
    #[serde(default)]
    simulation: RawSimulation,
    #[serde(default)]
    initial: RawInitial,
    #[serde(default)]
    terrain: RawTerrain,
    #[serde(default)]
    contact: RawContact,
    #[serde(default)]
    drives: RawDrives,
    #[serde(default)]
    faults: Vec<RawFault>,
    #[serde(default)]
    external_forces: Vec<RawExternalForce>,
    #[serde(default)]
    body_forces: Vec<RawBodyForce>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBodyForce {
    from_s: f64,
    until_s: Option<f64>,
    force_n: [f64; 3],
    point_body_m: Option<[f64; 3]>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSimulation {
    substeps: Option<i64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawInitial {
    pose: Option<String>,
    position_xz_m: Option<[f64; 2]>,
    yaw_deg: Option<f64>,
    settle_s: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawTerrain {
    ground_height_m: Option<f64>,
    slope: Option<RawSlope>,
    #[serde(default)]
    boxes: Vec<RawBox>,
    #[serde(default)]
    patches: Vec<RawPatch>,
    #[serde(default)]
    ramps: Vec<RawRamp>,
    height_map: Option<RawHeightMap>,
    #[serde(default)]
    rotated_boxes: Vec<RawRotatedBox>,
    #[serde(default)]
    friction: Vec<RawFriction>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPatch {
    centre_xz_m: [f64; 2],
    height_m: Option<f64>,
    rise_heading_deg: Option<f64>,
    angle_deg: f64,
    length_m: f64,
    width_m: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRamp {
    start_xz_m: [f64; 2],
    base_height_m: Option<f64>,
    rise_heading_deg: Option<f64>,
    angle_deg: f64,
    length_m: f64,
    width_m: f64,
    top_length_m: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHeightMap {
    origin_xz_m: [f64; 2],
    cell_m: f64,
    heights_m: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotatedBox {
    centre_xz_m: [f64; 2],
    base_y_m: Option<f64>,
    size_m: [f64; 3],
    yaw_deg: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFriction {
    min_xz_m: [f64; 2],
    max_xz_m: [f64; 2],
    friction_coefficient: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSlope {
    angle_deg: f64,
    start_z_m: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    min_m: [f64; 3],
    max_m: [f64; 3],
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawContact {
    stiffness_n_per_m: Option<f64>,
    damping_n_s_per_m: Option<f64>,
    tangential_stiffness_n_per_m: Option<f64>,
    tangential_damping_n_s_per_m: Option<f64>,
    friction_coefficient: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDrives {
    position_bandwidth_hz: Option<f64>,
    velocity_bandwidth_hz: Option<f64>,
    following_error_window_m: Option<f64>,
    following_error_timeout_s: Option<f64>,
    current_noise_a: Option<f64>,
    current_quantum_a: Option<f64>,
    power_off: Option<String>,
    brake_holding_force_n: Option<f64>,
    end_stop_stiffness_n_per_m: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFault {
    kind: String,
    at_s: f64,
    when: Option<String>,
    leg: Option<i64>,
    actuator: Option<i64>,
    cycles: Option<i64>,
    error_code: Option<i64>,
    amplitude_a: Option<f64>,
    duration_s: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExternalForce {
    leg: i64,
    from_s: f64,
    until_s: Option<f64>,
    force_n: [f64; 3],
}

// ---- loading ---------------------------------------------------------------

impl Scenario {
    /// Loads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// A built-in scenario by name (`flat`, `brick-10cm`, `bricks-20cm`);
    /// works from any directory.
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        let (n, text) = BUILTIN_SCENARIOS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ScenarioError::UnknownBuiltin {
                name: name.to_string(),
            })?;
        Self::from_toml_str(text, Path::new(&format!("<built-in {n}.toml>")))
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        Validator { file }.scenario(raw)
    }
}

struct Validator<'a> {
    file: &'a Path,
}

impl Validator<'_> {
    fn err(&self, key: impl Into<String>, rule: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_path_buf(),
            key: key.into(),
            rule: rule.into(),
        }
    }

    fn finite(&self, key: &str, v: &[f64]) -> Result<(), ScenarioError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(self.err(key, "must be a finite number (no nan or inf)"))
        }
    }

    fn positive(&self, key: &str, v: Option<f64>, default: f64) -> Result<f64, ScenarioError> {
        let v = v.unwrap_or(default);
        self.finite(key, &[v])?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be greater than zero (got {v})")))
        }
    }

    fn non_negative(&self, key: &str, v: Option<f64>, default: f64) -> Result<f64, ScenarioError> {
        let v = v.unwrap_or(default);
        self.finite(key, &[v])?;
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must not be negative (got {v})")))
        }
    }

    fn axis(&self, key: &str, leg: i64, actuator: i64) -> Result<AxisId, ScenarioError> {
        if !(1..=6).contains(&leg) {
            return Err(self.err(
                format!("{key}.leg"),
                format!("leg numbers run from 1 to 6 (got {leg})"),
            ));
        }
        if !(1..=3).contains(&actuator) {
            return Err(self.err(
                format!("{key}.actuator"),
                format!("actuator numbers run from 1 to 3 (got {actuator})"),
            ));
        }
        Ok(AxisId {
            leg: leg as u8,
            actuator: actuator as u8,
        })
    }

    fn scenario(&self, raw: RawScenario) -> Result<Scenario, ScenarioError> {
        if raw.name.trim().is_empty() {
            return Err(self.err("name", "must not be empty"));
        }
        let substeps = raw.simulation.substeps.unwrap_or(2);
        if !(1..=100).contains(&substeps) {
            return Err(self.err(
                "simulation.substeps",
                format!("must be between 1 and 100 physics steps per 1 ms cycle (got {substeps})"),
            ));
        }
        let initial = self.initial(&raw.initial)?;
        let terrain = self.terrain(&raw.terrain)?;
        let contact = self.contact(&raw.contact)?;
        let drives = self.drives(&raw.drives)?;
        let mut faults = raw
            .faults
            .iter()
            .enumerate()
            .map(|(i, f)| self.fault(&format!("faults[{i}]"), f))
            .collect::<Result<Vec<_>, _>>()?;
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let external_forces = raw
            .external_forces
            .iter()
            .enumerate()
            .map(|(i, f)| self.external(&format!("external_forces[{i}]"), f))
            .collect::<Result<Vec<_>, _>>()?;
        self.at_most("body_forces", raw.body_forces.len())?;
        let body_forces = raw
            .body_forces
            .iter()
            .enumerate()
            .map(|(i, f)| self.body_force(&format!("body_forces[{i}]"), f))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Scenario {
            source: self.file.to_path_buf(),
            name: raw.name,
            seed: raw.seed,
            substeps: substeps as u32,
            terrain,
            initial,
            contact,
            drives,
            faults,
            external_forces,
            body_forces,
        })
    }

    fn initial(&self, r: &RawInitial) -> Result<InitialState, ScenarioError> {
        let pose = match r.pose.as_deref().unwrap_or("standing") {
            "standing" => InitialPose::Standing,
            "home" => InitialPose::Home,
            other => {
                return Err(self.err(
                    "initial.pose",
                    format!("must be \"standing\" or \"home\" (got {other:?})"),
                ));
            }
        };
        let position_xz_m = r.position_xz_m.unwrap_or([0.0, 0.0]);
        self.finite("initial.position_xz_m", &position_xz_m)?;
        let yaw_deg = r.yaw_deg.unwrap_or(0.0);
        self.finite("initial.yaw_deg", &[yaw_deg])?;
        if !(-180.0..=180.0).contains(&yaw_deg) {
            return Err(self.err(
                "initial.yaw_deg",
                format!("must be in [-180, 180] degrees (got {yaw_deg})"),
            ));
        }
        let settle_s = self.non_negative("initial.settle_s", r.settle_s, 0.5)?;
        if settle_s > 10.0 {
            return Err(self.err(
                "initial.settle_s",
                format!("must be at most 10 s (got {settle_s})"),
            ));
        }
        Ok(InitialState {
            pose,
            position_xz_m,
            yaw_rad: yaw_deg.to_radians(),
            settle_s,
        })
    }

    fn terrain(&self, r: &RawTerrain) -> Result<Terrain, ScenarioError> {
        let ground_height_m = r.ground_height_m.unwrap_or(0.0);
        self.finite("terrain.ground_height_m", &[ground_height_m])?;
        let slope = match &r.slope {
            None => None,
            Some(s) => {
                self.finite("terrain.slope.angle_deg", &[s.angle_deg])?;
                self.finite("terrain.slope.start_z_m", &[s.start_z_m])?;
                if !(0.0..45.0).contains(&s.angle_deg) {
                    return Err(self.err(
                        "terrain.slope.angle_deg",
                        format!("must be in [0, 45) degrees (got {})", s.angle_deg),
                    ));
                }
                Some(Slope {
                    angle_rad: s.angle_deg.to_radians(),
                    start_z_m: s.start_z_m,
                })
            }
        };
        let mut boxes = Vec::with_capacity(r.boxes.len());
        for (i, b) in r.boxes.iter().enumerate() {
            let key = format!("terrain.boxes[{i}]");
            self.finite(&format!("{key}.min_m"), &b.min_m)?;
            self.finite(&format!("{key}.max_m"), &b.max_m)?;
            for (axis, name) in ["x", "y", "z"].iter().enumerate() {
                if b.min_m[axis] >= b.max_m[axis] {
                    return Err(self.err(
                        format!("{key}.max_m"),
                        format!(
                            "must exceed min_m in every coordinate ({name}: min {} >= max {})",
                            b.min_m[axis], b.max_m[axis]
                        ),
                    ));
                }
            }
            boxes.push(TerrainBox {
                min_m: Vec3::from(b.min_m),
                max_m: Vec3::from(b.max_m),
            });
        }
        self.at_most("terrain.boxes", r.boxes.len())?;
        self.at_most("terrain.patches", r.patches.len())?;
        self.at_most("terrain.ramps", r.ramps.len())?;
        self.at_most("terrain.rotated_boxes", r.rotated_boxes.len())?;
        self.at_most("terrain.friction", r.friction.len())?;
        let mut patches = Vec::with_capacity(r.patches.len() + 2 * r.ramps.len());
        for (i, p) in r.patches.iter().enumerate() {
            let key = format!("terrain.patches[{i}]");
            self.finite(&format!("{key}.centre_xz_m"), &p.centre_xz_m)?;
            let height_m = p.height_m.unwrap_or(ground_height_m);
            self.finite(&format!("{key}.height_m"), &[height_m])?;
            patches.push(SlopePatch {
                centre_xz_m: p.centre_xz_m,
                height_m,
                rise_heading_rad: self.heading(&key, p.rise_heading_deg)?,
                angle_rad: self.incline(&key, p.angle_deg)?,
                length_m: self.extent(&format!("{key}.length_m"), p.length_m)?,
                width_m: self.extent(&format!("{key}.width_m"), p.width_m)?,
            });
        }
        for (i, p) in r.ramps.iter().enumerate() {
            // A ramp: a slope patch from its start line, then an optional
            // level top at the height it reached.
            let key = format!("terrain.ramps[{i}]");
            self.finite(&format!("{key}.start_xz_m"), &p.start_xz_m)?;
            let base = p.base_height_m.unwrap_or(ground_height_m);
            self.finite(&format!("{key}.base_height_m"), &[base])?;
            let heading = self.heading(&key, p.rise_heading_deg)?;
            let angle = self.incline(&key, p.angle_deg)?;
            let length = self.extent(&format!("{key}.length_m"), p.length_m)?;
            let width = self.extent(&format!("{key}.width_m"), p.width_m)?;
            let top = p.top_length_m.unwrap_or(0.0);
            self.finite(&format!("{key}.top_length_m"), &[top])?;
            if !(0.0..=1000.0).contains(&top) {
                return Err(self.err(
                    format!("{key}.top_length_m"),
                    format!("must be in [0, 1000] m (got {top})"),
                ));
            }
            let (dx, dz) = (-heading.sin(), -heading.cos());
            let at = |d: f64| [p.start_xz_m[0] + d * dx, p.start_xz_m[1] + d * dz];
            let rise = length * angle.tan();
            patches.push(SlopePatch {
                centre_xz_m: at(0.5 * length),
                height_m: base + 0.5 * rise,
                rise_heading_rad: heading,
                angle_rad: angle,
                length_m: length,
                width_m: width,
            });
            if top > 0.0 {
                patches.push(SlopePatch {
                    centre_xz_m: at(length + 0.5 * top),
                    height_m: base + rise,
                    rise_heading_rad: heading,
                    angle_rad: 0.0,
                    length_m: top,
                    width_m: width,
                });
            }
        }
        let height_map = match &r.height_map {
            None => None,
            Some(m) => Some(self.height_map(m)?),
        };
        let mut rotated_boxes = Vec::with_capacity(r.rotated_boxes.len());
        for (i, b) in r.rotated_boxes.iter().enumerate() {
            let key = format!("terrain.rotated_boxes[{i}]");
            self.finite(&format!("{key}.centre_xz_m"), &b.centre_xz_m)?;
            let base = b.base_y_m.unwrap_or(ground_height_m);
            self.finite(&format!("{key}.base_y_m"), &[base])?;
            for (k, name) in ["x", "y", "z"].iter().enumerate() {
                self.extent(&format!("{key}.size_m ({name})"), b.size_m[k])?;
            }
            self.finite(&format!("{key}.yaw_deg"), &[b.yaw_deg])?;
            rotated_boxes.push(RotatedBox {
                centre_m: Vec3::new(b.centre_xz_m[0], base + 0.5 * b.size_m[1], b.centre_xz_m[1]),
                half_extents_m: Vec3::from(b.size_m) * 0.5,
                yaw_rad: b.yaw_deg.to_radians(),
            });
        }
        let mut friction_regions = Vec::with_capacity(r.friction.len());
        for (i, f) in r.friction.iter().enumerate() {
            let key = format!("terrain.friction[{i}]");
            self.finite(&format!("{key}.min_xz_m"), &f.min_xz_m)?;
            self.finite(&format!("{key}.max_xz_m"), &f.max_xz_m)?;
            if f.min_xz_m[0] >= f.max_xz_m[0] || f.min_xz_m[1] >= f.max_xz_m[1] {
                return Err(self.err(
                    format!("{key}.max_xz_m"),
                    "must exceed min_xz_m in x and in z",
                ));
            }
            self.finite(
                &format!("{key}.friction_coefficient"),
                &[f.friction_coefficient],
            )?;
            if !(0.0..=3.0).contains(&f.friction_coefficient) {
                return Err(self.err(
                    format!("{key}.friction_coefficient"),
                    format!("must be in [0, 3] (got {})", f.friction_coefficient),
                ));
            }
            friction_regions.push(FrictionRegion {
                min_xz_m: f.min_xz_m,
                max_xz_m: f.max_xz_m,
                friction_coefficient: f.friction_coefficient,
            });
        }
        Ok(Terrain {
            ground_height_m,
            slope,
            boxes,
            patches,
            height_map,
            rotated_boxes,
            friction_regions,
        })
    }

    fn at_most(&self, key: &str, n: usize) -> Result<(), ScenarioError> {
        if n > MAX_TERRAIN_ITEMS {
            return Err(self.err(
                key,
                format!("at most {MAX_TERRAIN_ITEMS} entries (got {n})"),
            ));
        }
        Ok(())
    }

    fn heading(&self, key: &str, deg: Option<f64>) -> Result<f64, ScenarioError> {
        let d = deg.unwrap_or(0.0);
        let key = format!("{key}.rise_heading_deg");
        self.finite(&key, &[d])?;
        if !(-360.0..=360.0).contains(&d) {
            return Err(self.err(key, format!("must be in [-360, 360] degrees (got {d})")));
        }
        Ok(d.to_radians())
    }

    fn incline(&self, key: &str, deg: f64) -> Result<f64, ScenarioError> {
        let key = format!("{key}.angle_deg");
        self.finite(&key, &[deg])?;
        if deg.abs() >= 45.0 {
            return Err(self.err(key, format!("must be in (-45, 45) degrees (got {deg})")));
        }
        Ok(deg.to_radians())
    }

    fn extent(&self, key: &str, v: f64) -> Result<f64, ScenarioError> {
        self.finite(key, &[v])?;
        if !(v > 0.0 && v <= 1000.0) {
            return Err(self.err(key, format!("must be in (0, 1000] m (got {v})")));
        }
        Ok(v)
    }

    fn height_map(&self, m: &RawHeightMap) -> Result<HeightMap, ScenarioError> {
        let key = "terrain.height_map";
        self.finite(&format!("{key}.origin_xz_m"), &m.origin_xz_m)?;
        let cell_m = self.extent(&format!("{key}.cell_m"), m.cell_m)?;
        let rows = m.heights_m.len();
        let cols = m.heights_m.first().map_or(0, Vec::len);
        if !(2..=MAX_HEIGHT_MAP_SIDE).contains(&rows) || !(2..=MAX_HEIGHT_MAP_SIDE).contains(&cols)
        {
            return Err(self.err(
                format!("{key}.heights_m"),
                format!(
                    "must have 2 to {MAX_HEIGHT_MAP_SIDE} rows of 2 to {MAX_HEIGHT_MAP_SIDE} heights (got {rows} x {cols})"
                ),
            ));
        }
        for (r, row) in m.heights_m.iter().enumerate() {
            let k = format!("{key}.heights_m[{r}]");
            if row.len() != cols {
                return Err(self.err(
                    k,
                    format!(
                        "every row must have {cols} heights like row 0 (got {})",
                        row.len()
                    ),
                ));
            }
            self.finite(&k, row)?;
            if row.iter().any(|h| h.abs() > 100.0) {
                return Err(self.err(k, "heights must be within ±100 m"));
            }
        }
        Ok(HeightMap {
            origin_xz_m: m.origin_xz_m,
            cell_m,
            heights_m: m.heights_m.clone(),
        })
    }

    fn contact(&self, r: &RawContact) -> Result<ContactParameters, ScenarioError> {
        let d = ContactParameters::default();
        let friction = self.non_negative(
            "contact.friction_coefficient",
            r.friction_coefficient,
            d.friction_coefficient,
        )?;
        if friction > 3.0 {
            return Err(self.err(
                "contact.friction_coefficient",
                format!("must be at most 3 (got {friction})"),
            ));
        }
        Ok(ContactParameters {
            stiffness_n_per_m: self.positive(
                "contact.stiffness_n_per_m",
                r.stiffness_n_per_m,
                d.stiffness_n_per_m,
            )?,
            damping_n_s_per_m: self.non_negative(
                "contact.damping_n_s_per_m",
                r.damping_n_s_per_m,
                d.damping_n_s_per_m,
            )?,
            tangential_stiffness_n_per_m: self.positive(
                "contact.tangential_stiffness_n_per_m",
                r.tangential_stiffness_n_per_m,
                d.tangential_stiffness_n_per_m,
            )?,
            tangential_damping_n_s_per_m: self.non_negative(
                "contact.tangential_damping_n_s_per_m",
                r.tangential_damping_n_s_per_m,
                d.tangential_damping_n_s_per_m,
            )?,
            friction_coefficient: friction,
        })
    }

    fn drives(&self, r: &RawDrives) -> Result<DriveConfig, ScenarioError> {
        let d = DriveConfig::default();
        let power_off = match r.power_off.as_deref() {
            None | Some("brake") => PowerOffBehaviour::Brake,
            Some("free-wheel") => PowerOffBehaviour::FreeWheel,
            Some(other) => {
                return Err(self.err(
                    "drives.power_off",
                    format!("must be \"brake\" or \"free-wheel\" (got {other:?})"),
                ));
            }
        };
        let cfg = DriveConfig {
            position_bandwidth_hz: self.positive(
                "drives.position_bandwidth_hz",
                r.position_bandwidth_hz,
                d.position_bandwidth_hz,
            )?,
            velocity_bandwidth_hz: self.positive(
                "drives.velocity_bandwidth_hz",
                r.velocity_bandwidth_hz,
                d.velocity_bandwidth_hz,
            )?,
            following_error_window_m: self.positive(
                "drives.following_error_window_m",
                r.following_error_window_m,
                d.following_error_window_m,
            )?,
            following_error_timeout_s: self.non_negative(
                "drives.following_error_timeout_s",
                r.following_error_timeout_s,
                d.following_error_timeout_s,
            )?,
            current_noise_a: self.non_negative(
                "drives.current_noise_a",
                r.current_noise_a,
                d.current_noise_a,
            )?,
            current_quantum_a: self.non_negative(
                "drives.current_quantum_a",
                r.current_quantum_a,
                d.current_quantum_a,
            )?,
            power_off,
            brake_holding_force_n: self.positive(
                "drives.brake_holding_force_n",
                r.brake_holding_force_n,
                d.brake_holding_force_n,
            )?,
            end_stop_stiffness_n_per_m: self.positive(
                "drives.end_stop_stiffness_n_per_m",
                r.end_stop_stiffness_n_per_m,
                d.end_stop_stiffness_n_per_m,
            )?,
        };
        if cfg.velocity_bandwidth_hz < 2.0 * cfg.position_bandwidth_hz {
            return Err(self.err(
                "drives.velocity_bandwidth_hz",
                format!(
                    "must be at least twice drives.position_bandwidth_hz ({} Hz) for a stable cascade (got {} Hz)",
                    cfg.position_bandwidth_hz, cfg.velocity_bandwidth_hz
                ),
            ));
        }
        if cfg.velocity_bandwidth_hz > 200.0 {
            return Err(self.err(
                "drives.velocity_bandwidth_hz",
                format!(
                    "must be at most 200 Hz (the simulated loop runs at the physics rate; got {} Hz)",
                    cfg.velocity_bandwidth_hz
                ),
            ));
        }
        Ok(cfg)
    }

    fn fault(&self, key: &str, f: &RawFault) -> Result<FaultEvent, ScenarioError> {
        self.finite(&format!("{key}.at_s"), &[f.at_s])?;
        if f.at_s < 0.0 {
            return Err(self.err(
                format!("{key}.at_s"),
                format!("must not be negative (got {})", f.at_s),
            ));
        }
        let when = match f.when.as_deref() {
            None | Some("time") => FaultWhen::Time,
            Some("swing") => FaultWhen::Swing,
            Some("stance") => FaultWhen::Stance,
            Some(other) => {
                return Err(self.err(
                    format!("{key}.when"),
                    format!("must be \"time\", \"swing\" or \"stance\" (got {other:?})"),
                ));
            }
        };
        let only = |field: &str, present: bool, kinds: &str| {
            if present {
                Err(self.err(
                    format!("{key}.{field}"),
                    format!("only allowed for kind {kinds} (this fault is {:?})", f.kind),
                ))
            } else {
                Ok(())
            }
        };
        let required = |field: &str, v: Option<i64>| {
            v.ok_or_else(|| {
                self.err(
                    format!("{key}.{field}"),
                    format!("is required for kind {:?}", f.kind),
                )
            })
        };
        let duration = |required: bool| -> Result<f64, ScenarioError> {
            match f.duration_s {
                None if required => Err(self.err(
                    format!("{key}.duration_s"),
                    format!("is required for kind {:?}", f.kind),
                )),
                None => Ok(f64::INFINITY),
                Some(d) => {
                    self.finite(&format!("{key}.duration_s"), &[d])?;
                    if d > 0.0 {
                        Ok(d)
                    } else {
                        Err(self.err(
                            format!("{key}.duration_s"),
                            format!("must be greater than zero (got {d})"),
                        ))
                    }
                }
            }
        };
        let drive_kinds = "\"drive-fault\", \"current-spike\" or \"stuck-encoder\"";
        let drive = |fault: InjectedFault| -> Result<ScenarioFault, ScenarioError> {
            let axis = self.axis(
                key,
                required("leg", f.leg)?,
                required("actuator", f.actuator)?,
            )?;
            Ok(ScenarioFault::Drive { axis, fault })
        };
        if f.kind != "frame-loss" {
            only("cycles", f.cycles.is_some(), "\"frame-loss\"")?;
        }
        let fault = match f.kind.as_str() {
            "drive-fault" => {
                only("amplitude_a", f.amplitude_a.is_some(), "\"current-spike\"")?;
                only(
                    "duration_s",
                    f.duration_s.is_some(),
                    "\"current-spike\" or \"stuck-encoder\"",
                )?;
                let code = f.error_code.unwrap_or(ERROR_INJECTED_DEFAULT as i64);
                if !(1..=0xFFFF).contains(&code) {
                    return Err(self.err(
                        format!("{key}.error_code"),
                        format!("must be a 16-bit CiA 402 error code 0x0001-0xFFFF (got {code})"),
                    ));
                }
                drive(InjectedFault::DriveFault {
                    error_code: code as u16,
                })?
            }
            "current-spike" => {
                only("error_code", f.error_code.is_some(), "\"drive-fault\"")?;
                let a = f.amplitude_a.ok_or_else(|| {
                    self.err(
                        format!("{key}.amplitude_a"),
                        "is required for kind \"current-spike\"",
                    )
                })?;
                self.finite(&format!("{key}.amplitude_a"), &[a])?;
                drive(InjectedFault::CurrentSpike {
                    amplitude_a: a,
                    duration_s: duration(true)?,
                })?
            }
            "stuck-encoder" => {
                only("error_code", f.error_code.is_some(), "\"drive-fault\"")?;
                only("amplitude_a", f.amplitude_a.is_some(), "\"current-spike\"")?;
                drive(InjectedFault::StuckEncoder {
                    duration_s: duration(false)?,
                })?
            }
            "frame-loss" => {
                only("error_code", f.error_code.is_some(), "\"drive-fault\"")?;
                only("amplitude_a", f.amplitude_a.is_some(), "\"current-spike\"")?;
                only(
                    "duration_s",
                    f.duration_s.is_some(),
                    "\"current-spike\" or \"stuck-encoder\" (a frame loss lasts `cycles`)",
                )?;
                only(
                    "actuator",
                    f.actuator.is_some(),
                    &format!("{drive_kinds} (frames are lost for the whole bus)"),
                )?;
                let cycles = required("cycles", f.cycles)?;
                if !(1..=MAX_FRAME_LOSS_CYCLES as i64).contains(&cycles) {
                    return Err(self.err(
                        format!("{key}.cycles"),
                        format!(
                            "must be between 1 and {MAX_FRAME_LOSS_CYCLES} lost cycles (got {cycles})"
                        ),
                    ));
                }
                let leg = match (when, f.leg) {
                    (FaultWhen::Time, Some(_)) => {
                        return Err(self.err(
                            format!("{key}.leg"),
                            "a frame loss hits the whole bus: leg only names the leg whose \
                             phase when = \"swing\" or \"stance\" watches",
                        ));
                    }
                    (FaultWhen::Time, None) => None,
                    (_, None) => {
                        return Err(self.err(
                            format!("{key}.leg"),
                            format!(
                                "is required with when = {:?}: the leg whose phase triggers the frame loss",
                                f.when.as_deref().unwrap_or_default()
                            ),
                        ));
                    }
                    (_, Some(leg)) => Some(self.axis(key, leg, 1)?.leg),
                };
                ScenarioFault::FrameLoss {
                    cycles: cycles as u32,
                    leg,
                }
            }
            other => {
                return Err(self.err(
                    format!("{key}.kind"),
                    format!("must be {drive_kinds} or \"frame-loss\" (got {other:?})"),
                ));
            }
        };
        Ok(FaultEvent {
            at_s: f.at_s,
            when,
            fault,
        })
    }

    fn body_force(&self, key: &str, f: &RawBodyForce) -> Result<BodyForceEvent, ScenarioError> {
        self.finite(&format!("{key}.from_s"), &[f.from_s])?;
        self.finite(&format!("{key}.force_n"), &f.force_n)?;
        let point = f.point_body_m.unwrap_or([0.0; 3]);
        self.finite(&format!("{key}.point_body_m"), &point)?;
        if point.iter().any(|p| p.abs() > 5.0) {
            return Err(self.err(
                format!("{key}.point_body_m"),
                "must be within 5 m of the body origin",
            ));
        }
        let until_s = match f.until_s {
            None => f64::INFINITY,
            Some(u) => {
                self.finite(&format!("{key}.until_s"), &[u])?;
                if u <= f.from_s {
                    return Err(self.err(
                        format!("{key}.until_s"),
                        format!("must be later than from_s ({} s), got {u} s", f.from_s),
                    ));
                }
                u
            }
        };
        Ok(BodyForceEvent {
            from_s: f.from_s,
            until_s,
            force_world_n: Vec3::from(f.force_n),
            point_body_m: Vec3::from(point),
        })
    }

    fn external(
        &self,
        key: &str,
        f: &RawExternalForce,
    ) -> Result<ExternalForceEvent, ScenarioError> {
        if !(1..=6).contains(&f.leg) {
            return Err(self.err(
                format!("{key}.leg"),
                format!("leg numbers run from 1 to 6 (got {})", f.leg),
            ));
        }
        self.finite(&format!("{key}.from_s"), &[f.from_s])?;
        self.finite(&format!("{key}.force_n"), &f.force_n)?;
        let until_s = match f.until_s {
            None => f64::INFINITY,
            Some(u) => {
                self.finite(&format!("{key}.until_s"), &[u])?;
                if u <= f.from_s {
                    return Err(self.err(
                        format!("{key}.until_s"),
                        format!("must be later than from_s ({} s), got {u} s", f.from_s),
                    ));
                }
                u
            }
        };
        Ok(ExternalForceEvent {
            leg: f.leg as usize - 1,
            from_s: f.from_s,
            until_s,
            force_world_n: Vec3::from(f.force_n),
        })
    }
}

#[cfg(test)]
mod tests;
