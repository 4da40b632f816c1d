//! The validated robot description and the rules a file must obey.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3};
use octopus_kinematics::{
    BodyKinematics, LEG_COUNT, LegGeometry, LegKinematics, Mounting, Stroke, Vec3,
};

use crate::error::DescriptionError;
use crate::raw::{RawDescription, RawDrive, RawLeg, RawMass, RawRotation, RawSide};

/// Which side of the body a leg is on (body x < 0 is left).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// Body x < 0.
    Left,
    /// Body x > 0.
    Right,
}

/// One leg: its number, name, side, mechanism and where it is mounted.
#[derive(Debug, Clone, PartialEq)]
pub struct LegDescription {
    /// Leg number 1–6 (the paper's numbering).
    pub number: u8,
    /// Short name, e.g. `LF`.
    pub name: String,
    /// Side of the body.
    pub side: Side,
    /// Joint geometry and strokes.
    pub geometry: LegGeometry,
    /// Leg frame in the body frame.
    pub mounting: Mounting,
    /// Radius of the half-sphere foot (m).
    pub foot_radius_m: f64,
}

/// Drive, screw and motor constants (the same for all 18 axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParameters {
    /// Encoder counts per metre of actuator travel.
    pub counts_per_m: f64,
    /// Encoder counts per motor revolution.
    pub encoder_counts_per_rev: f64,
    /// Ball-screw lead (m per screw revolution).
    pub screw_lead_m: f64,
    /// Gear ratio motor : screw.
    pub gear_ratio: f64,
    /// Ball-screw efficiency η.
    pub screw_efficiency: f64,
    /// Motor torque constant Kt (N·m/A).
    pub torque_constant_nm_per_a: f64,
    /// Rated (continuous) motor current (A).
    pub rated_current_a: f64,
    /// Peak motor current (A).
    pub peak_current_a: f64,
    /// Maximum actuator speed (m/s).
    pub max_speed_m_s: f64,
    /// Coulomb friction of the actuator (N).
    pub coulomb_friction_n: f64,
    /// Viscous friction of the actuator (N·s/m).
    pub viscous_friction_n_s_per_m: f64,
    /// Rotor, gear and screw inertia seen at the screw (kg).
    pub reflected_inertia_kg: f64,
}

impl DriveParameters {
    /// Actuator travel per motor revolution S (m) = lead / gear.
    pub fn travel_per_rev_m(&self) -> f64 {
        self.screw_lead_m / self.gear_ratio
    }

    /// Screw force per ampere of motor current (paper Eq. 18–19):
    /// F = η · Kt · I · 2π / S.
    pub fn screw_force_per_amp_n(&self) -> f64 {
        self.screw_efficiency * self.torque_constant_nm_per_a * std::f64::consts::TAU
            / self.travel_per_rev_m()
    }
}

/// Masses, centres of mass and inertias.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Body mass, everything but the six thighs (kg).
    pub body_mass_kg: f64,
    /// Body centre of mass in B (m).
    pub body_com_m: Vec3,
    /// Principal body inertia about B's x, y, z through the centre of mass (kg·m²).
    pub body_inertia_kg_m2: Vec3,
    /// Mass of one thigh (kg).
    pub thigh_mass_kg: f64,
    /// Thigh centre of mass in its thigh frame T (m).
    pub thigh_com_t_m: Vec3,
    /// Principal thigh inertia about T's axes through its centre of mass (kg·m²).
    pub thigh_inertia_kg_m2: Vec3,
}

impl MassProperties {
    /// Whole robot mass (kg).
    pub fn total_mass_kg(&self) -> f64 {
        self.body_mass_kg + LEG_COUNT as f64 * self.thigh_mass_kg
    }
}

/// A validated robot description.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotDescription {
    /// Where it came from (a path, or `<built-in octopus3.toml>`).
    pub source: PathBuf,
    /// Robot name.
    pub name: String,
    /// Legs in number order: `legs[i].number == i + 1`.
    pub legs: [LegDescription; LEG_COUNT],
    /// The two tripods, as leg indices 0–5.
    pub tripods: [[usize; 3]; 2],
    /// Drive constants.
    pub drive: DriveParameters,
    /// Mass properties.
    pub mass: MassProperties,
}

impl RobotDescription {
    /// Loads and validates a description file.
    pub fn load(path: &Path) -> Result<Self, DescriptionError> {
        let text = std::fs::read_to_string(path).map_err(|source| DescriptionError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates description text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self, DescriptionError> {
        let raw: RawDescription = toml::from_str(text).map_err(|e| DescriptionError::Parse {
            file: file.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        Validator { file }.description(raw)
    }

    /// The real robot (`config/octopus3.toml`, built in).
    pub fn octopus3() -> Self {
        Self::from_toml_str(
            crate::OCTOPUS3_TOML,
            Path::new("<built-in config/octopus3.toml>"),
        )
        .expect("the built-in robot description is valid")
    }

    /// Kinematics of the six legs as mounted.
    pub fn body_kinematics(&self) -> BodyKinematics {
        BodyKinematics::new(
            self.legs.each_ref().map(|l| LegKinematics::new(l.geometry)),
            self.legs.each_ref().map(|l| l.mounting),
        )
    }

    /// The leg with this name (`LF`) or number (`1`), case-insensitive.
    pub fn find_leg(&self, name_or_number: &str) -> Option<&LegDescription> {
        let s = name_or_number.trim();
        self.legs
            .iter()
            .find(|l| l.name.eq_ignore_ascii_case(s) || s.parse::<u8>() == Ok(l.number))
    }

    /// The tripod (0 or 1) that leg index `leg` belongs to.
    pub fn tripod_of(&self, leg: usize) -> usize {
        if self.tripods[0].contains(&leg) { 0 } else { 1 }
    }
}

/// Rotation matrices closer than this to orthonormal are accepted.
const ROTATION_TOLERANCE: f64 = 1e-6;

struct Validator<'a> {
    file: &'a Path,
}

impl Validator<'_> {
    fn err(&self, key: impl Into<String>, rule: impl Into<String>) -> DescriptionError {
        DescriptionError::Invalid {
            file: self.file.to_path_buf(),
            key: key.into(),
            rule: rule.into(),
        }
    }

    fn finite(&self, key: &str, values: &[f64]) -> Result<(), DescriptionError> {
        if values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(self.err(key, "must be a finite number (no nan or inf)"))
        }
    }

    fn positive(&self, key: &str, value: f64) -> Result<f64, DescriptionError> {
        self.finite(key, &[value])?;
        if value > 0.0 {
            Ok(value)
        } else {
            Err(self.err(key, format!("must be greater than zero (got {value})")))
        }
    }

    fn non_negative(&self, key: &str, value: f64) -> Result<f64, DescriptionError> {
        self.finite(key, &[value])?;
        if value >= 0.0 {
            Ok(value)
        } else {
            Err(self.err(key, format!("must not be negative (got {value})")))
        }
    }

    fn vec3(&self, key: &str, v: [f64; 3]) -> Result<Vec3, DescriptionError> {
        self.finite(key, &v)?;
        Ok(Vec3::from(v))
    }

    fn description(&self, raw: RawDescription) -> Result<RobotDescription, DescriptionError> {
        if raw.name.trim().is_empty() {
            return Err(self.err("name", "must not be empty"));
        }
        let drive = self.drive(&raw.drive)?;
        let mass = self.mass(&raw.mass)?;
        if raw.legs.len() != LEG_COUNT {
            return Err(self.err(
                "legs",
                format!(
                    "exactly {LEG_COUNT} legs are required (got {})",
                    raw.legs.len()
                ),
            ));
        }
        let mut slots: [Option<LegDescription>; LEG_COUNT] = Default::default();
        for (i, leg) in raw.legs.iter().enumerate() {
            let key = format!("legs[{i}]");
            let desc = self.leg(&key, leg)?;
            let n = desc.number as usize;
            if slots[n - 1].is_some() {
                return Err(self.err(
                    format!("{key}.number"),
                    format!("leg number {n} is used twice"),
                ));
            }
            if let Some(other) = slots.iter().flatten().find(|l| l.name == desc.name) {
                return Err(self.err(
                    format!("{key}.name"),
                    format!(
                        "leg name {:?} is already used by leg {}",
                        desc.name, other.number
                    ),
                ));
            }
            slots[n - 1] = Some(desc);
        }
        // Six distinct numbers in 1..=6 fill every slot.
        let legs = slots.map(|s| s.expect("six distinct leg numbers 1-6 fill all slots"));
        let tripods = self.tripods(&raw.tripods, &legs)?;
        Ok(RobotDescription {
            source: self.file.to_path_buf(),
            name: raw.name,
            legs,
            tripods,
            drive,
            mass,
        })
    }

    fn drive(&self, d: &RawDrive) -> Result<DriveParameters, DescriptionError> {
        let p = DriveParameters {
            counts_per_m: self.positive("drive.counts_per_m", d.counts_per_m)?,
            encoder_counts_per_rev: self
                .positive("drive.encoder_counts_per_rev", d.encoder_counts_per_rev)?,
            screw_lead_m: self.positive("drive.screw_lead_m", d.screw_lead_m)?,
            gear_ratio: self.positive("drive.gear_ratio", d.gear_ratio)?,
            screw_efficiency: self.positive("drive.screw_efficiency", d.screw_efficiency)?,
            torque_constant_nm_per_a: self
                .positive("drive.torque_constant_nm_per_a", d.torque_constant_nm_per_a)?,
            rated_current_a: self.positive("drive.rated_current_a", d.rated_current_a)?,
            peak_current_a: self.positive("drive.peak_current_a", d.peak_current_a)?,
            max_speed_m_s: self.positive("drive.max_speed_m_s", d.max_speed_m_s)?,
            coulomb_friction_n: self
                .non_negative("drive.coulomb_friction_n", d.coulomb_friction_n)?,
            viscous_friction_n_s_per_m: self.non_negative(
                "drive.viscous_friction_n_s_per_m",
                d.viscous_friction_n_s_per_m,
            )?,
            reflected_inertia_kg: self
                .non_negative("drive.reflected_inertia_kg", d.reflected_inertia_kg)?,
        };
        if p.screw_efficiency > 1.0 {
            return Err(self.err(
                "drive.screw_efficiency",
                format!("must be at most 1 (got {})", p.screw_efficiency),
            ));
        }
        if p.peak_current_a < p.rated_current_a {
            return Err(self.err(
                "drive.peak_current_a",
                format!(
                    "must be at least drive.rated_current_a ({} A), got {} A",
                    p.rated_current_a, p.peak_current_a
                ),
            ));
        }
        let implied = p.encoder_counts_per_rev / p.travel_per_rev_m();
        if ((p.counts_per_m - implied) / implied).abs() > 1e-6 {
            return Err(self.err(
                "drive.counts_per_m",
                format!(
                    "must equal encoder_counts_per_rev * gear_ratio / screw_lead_m = {implied} (got {})",
                    p.counts_per_m
                ),
            ));
        }
        Ok(p)
    }

    fn mass(&self, m: &RawMass) -> Result<MassProperties, DescriptionError> {
        let positive3 = |key: &str, v: [f64; 3]| -> Result<Vec3, DescriptionError> {
            let v = self.vec3(key, v)?;
            if v.iter().all(|&c| c > 0.0) {
                Ok(v)
            } else {
                Err(self.err(key, "every principal inertia must be greater than zero"))
            }
        };
        Ok(MassProperties {
            body_mass_kg: self.positive("mass.body_mass_kg", m.body_mass_kg)?,
            body_com_m: self.vec3("mass.body_com_m", m.body_com_m)?,
            body_inertia_kg_m2: positive3("mass.body_inertia_kg_m2", m.body_inertia_kg_m2)?,
            thigh_mass_kg: self.positive("mass.thigh_mass_kg", m.thigh_mass_kg)?,
            thigh_com_t_m: self.vec3("mass.thigh_com_t_m", m.thigh_com_t_m)?,
            thigh_inertia_kg_m2: positive3("mass.thigh_inertia_kg_m2", m.thigh_inertia_kg_m2)?,
        })
    }

    fn rotation(&self, key: &str, r: &RawRotation) -> Result<Rotation3<f64>, DescriptionError> {
        match (r.ry_deg, r.rz_deg, r.matrix) {
            (Some(ry), Some(rz), None) => {
                self.finite(&format!("{key}.ry_deg"), &[ry])?;
                self.finite(&format!("{key}.rz_deg"), &[rz])?;
                Ok(Mounting::from_ry_rz_deg(Vec3::zeros(), ry, rz).rotation)
            }
            (None, None, Some(rows)) => {
                let key = format!("{key}.matrix");
                self.finite(&key, rows.as_flattened())?;
                let m = Matrix3::from_row_slice(rows.as_flattened());
                let off = (m.transpose() * m - Matrix3::identity()).amax();
                if off > ROTATION_TOLERANCE || m.determinant() < 0.0 {
                    return Err(self.err(
                        key,
                        "must be a rotation: orthonormal rows and determinant +1",
                    ));
                }
                Ok(Rotation3::from_matrix_unchecked(m))
            }
            _ => Err(self.err(
                key,
                "give either both ry_deg and rz_deg (B <- L = Ry(ry)*Rz(rz)) or matrix, not a mix",
            )),
        }
    }

    fn leg(&self, key: &str, l: &RawLeg) -> Result<LegDescription, DescriptionError> {
        if !(1..=LEG_COUNT as i64).contains(&l.number) {
            return Err(self.err(
                format!("{key}.number"),
                format!("leg numbers run from 1 to {LEG_COUNT} (got {})", l.number),
            ));
        }
        let name = l.name.trim();
        if name.is_empty() || name.contains(char::is_whitespace) {
            return Err(self.err(
                format!("{key}.name"),
                "must be a non-empty word, e.g. \"LF\"",
            ));
        }
        let origin = self.vec3(&format!("{key}.origin_m"), l.origin_m)?;
        let rotation = self.rotation(&format!("{key}.rotation"), &l.rotation)?;
        let side = match l.side {
            RawSide::Left => Side::Left,
            RawSide::Right => Side::Right,
        };
        let outward = match side {
            Side::Left => -1.0,
            Side::Right => 1.0,
        };
        if origin.x * outward <= 0.0 {
            return Err(self.err(
                format!("{key}.origin_m"),
                format!(
                    "a {} leg's origin must have x {} 0 (body x points right)",
                    if outward < 0.0 { "left" } else { "right" },
                    if outward < 0.0 { "<" } else { ">" }
                ),
            ));
        }
        if (rotation * Vec3::x()).x * outward <= 0.0 {
            return Err(self.err(
                format!("{key}.rotation"),
                "the leg frame's x axis must point outward, away from the body's sagittal plane",
            ));
        }
        let stroke = |field: &str, s: [f64; 2]| -> Result<Stroke, DescriptionError> {
            self.finite(&format!("{key}.{field}"), &s)?;
            Ok(Stroke {
                min_m: s[0],
                max_m: s[1],
            })
        };
        let geometry = LegGeometry::new(
            Vec3::from(l.u1_m),
            Vec3::from(l.u2_m),
            Vec3::from(l.u3_m),
            Vec3::from(l.s2_m),
            Vec3::from(l.s3_m),
            Vec3::from(l.foot_m),
            [
                stroke("stroke_l1_m", l.stroke_l1_m)?,
                stroke("stroke_l2_m", l.stroke_l2_m)?,
                stroke("stroke_l3_m", l.stroke_l3_m)?,
            ],
        )
        .map_err(|e| {
            let field = e.field();
            let rule = e.to_string();
            // The geometry error starts with its own field name; keep the rule only.
            let rule = rule
                .strip_prefix(&format!("{field}: "))
                .unwrap_or(&rule)
                .to_string();
            self.err(format!("{key}.{field}_m"), rule)
        })?;
        let foot_radius_m = self.positive(&format!("{key}.foot_radius_m"), l.foot_radius_m)?;
        if foot_radius_m >= geometry.foot_offset_m() {
            return Err(self.err(
                format!("{key}.foot_radius_m"),
                format!(
                    "must be smaller than the foot tip's distance from the thigh origin ({} m)",
                    geometry.foot_offset_m()
                ),
            ));
        }
        Ok(LegDescription {
            number: l.number as u8,
            name: name.to_string(),
            side,
            geometry,
            mounting: Mounting {
                rotation,
                origin_m: origin,
            },
            foot_radius_m,
        })
    }

    fn tripods(
        &self,
        raw: &[Vec<i64>],
        legs: &[LegDescription; LEG_COUNT],
    ) -> Result<[[usize; 3]; 2], DescriptionError> {
        if raw.len() != 2 || raw.iter().any(|g| g.len() != 3) {
            return Err(self.err(
                "tripods",
                "must be two groups of three leg numbers, e.g. [[1, 3, 5], [2, 4, 6]]",
            ));
        }
        let mut seen = [false; LEG_COUNT];
        let mut out = [[0usize; 3]; 2];
        for (g, group) in raw.iter().enumerate() {
            for (j, &n) in group.iter().enumerate() {
                if !(1..=LEG_COUNT as i64).contains(&n) {
                    return Err(self.err(
                        format!("tripods[{g}][{j}]"),
                        format!("leg number {n} does not exist (1 to {LEG_COUNT})"),
                    ));
                }
                let idx = n as usize - 1;
                if seen[idx] {
                    return Err(self.err(
                        format!("tripods[{g}][{j}]"),
                        format!("leg {n} is in a tripod twice; each leg belongs to exactly one"),
                    ));
                }
                seen[idx] = true;
                out[g][j] = idx;
            }
            let left = out[g]
                .iter()
                .filter(|&&i| legs[i].side == Side::Left)
                .count();
            if left == 0 || left == 3 {
                return Err(self.err(
                    format!("tripods[{g}]"),
                    "a tripod must hold legs of both sides, or it cannot support the body alone",
                ));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests;
