//! Bias calibration (the paper's experiment 5.1): average the actuator-space
//! contact forces over a stretch at rest and subtract them from then on.
//!
//! The bias is kept per actuator (N), not per foot: what it absorbs (current
//! sensor offsets, mass and friction model errors, or the support load when
//! taken standing) lives at the screws, and the Jacobian maps it to the foot
//! at whatever pose the leg is in. A calibration is only valid for the robot
//! description and estimator settings it was taken with, so it carries their
//! identifier and [`crate::ForceEstimator::apply_calibration`] refuses any other.
//!
//! The crate does no I/O: the daemon writes and reads the TOML text.

use std::path::{Path, PathBuf};

use octopus_kinematics::LEG_COUNT;
use octopus_robot::{AxisId, RobotDescription};
use serde::{Deserialize, Serialize};

use crate::config::EstimationConfig;

/// Why a calibration could not be captured, loaded or applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// The text is not valid TOML or does not fit the schema.
    #[error("{file}: {message}")]
    Parse {
        /// Where the text came from.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value breaks a rule.
    #[error("{file}: {key}: {rule}")]
    Invalid {
        /// Where the text came from.
        file: PathBuf,
        /// Key path, e.g. `legs[3].bias_actuator_n`.
        key: String,
        /// The rule broken.
        rule: String,
    },
    /// The calibration was taken with another robot description or other
    /// estimator settings.
    #[error(
        "calibration belongs to config {found}, but this estimator's config is {expected}: recalibrate (robot description or filter/compensation settings changed)"
    )]
    ConfigMismatch {
        /// This estimator's identifier.
        expected: String,
        /// The calibration's.
        found: String,
    },
    /// The robot moved during the capture.
    #[error(
        "{axis} moved at {speed_m_s:.4} m/s during calibration (limit {limit_m_s} m/s): the reference must be taken at rest"
    )]
    Moved {
        /// The axis that moved.
        axis: AxisId,
        /// Its filtered speed (m/s).
        speed_m_s: f64,
        /// `calibration.max_speed_m_s`.
        limit_m_s: f64,
    },
    /// A capture of zero cycles was asked for.
    #[error("a calibration needs at least one cycle")]
    NoCycles,
}

/// A captured bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Identifier of the description and estimator settings it belongs to.
    pub config_id: String,
    /// Robot name, for people reading the file.
    pub robot: String,
    /// Cycles averaged.
    pub cycles: u32,
    /// Per leg (index 0–5), per actuator: the average contact force at the
    /// reference (N), subtracted from every later estimate.
    pub bias_actuator_n: [[f64; 3]; LEG_COUNT],
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    config_id: String,
    robot: String,
    cycles: u32,
    legs: Vec<RawLegBias>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLegBias {
    number: u32,
    bias_actuator_n: [f64; 3],
}

impl Calibration {
    /// The calibration as TOML text.
    pub fn to_toml_string(&self) -> String {
        let raw = RawCalibration {
            config_id: self.config_id.clone(),
            robot: self.robot.clone(),
            cycles: self.cycles,
            legs: self
                .bias_actuator_n
                .iter()
                .enumerate()
                .map(|(i, b)| RawLegBias {
                    number: i as u32 + 1,
                    bias_actuator_n: *b,
                })
                .collect(),
        };
        let body = toml::to_string(&raw).expect("a calibration always serialises");
        format!(
            "# octopus foot-force bias calibration: per-actuator contact force at the\n\
             # reference (N), subtracted from later estimates. Valid only for config_id.\n{body}"
        )
    }

    /// Parses and validates calibration text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self, CalibrationError> {
        let raw: RawCalibration = toml::from_str(text).map_err(|e| CalibrationError::Parse {
            file: file.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let invalid = |key: String, rule: String| CalibrationError::Invalid {
            file: file.to_path_buf(),
            key,
            rule,
        };
        if raw.cycles == 0 {
            return Err(invalid("cycles".into(), "must be at least 1".into()));
        }
        if raw.legs.len() != LEG_COUNT {
            return Err(invalid(
                "legs".into(),
                format!(
                    "exactly {LEG_COUNT} legs are required (got {})",
                    raw.legs.len()
                ),
            ));
        }
        let mut bias = [[0.0; 3]; LEG_COUNT];
        let mut seen = [false; LEG_COUNT];
        for (i, leg) in raw.legs.iter().enumerate() {
            let n = leg.number as usize;
            if !(1..=LEG_COUNT).contains(&n) || seen[n - 1] {
                return Err(invalid(
                    format!("legs[{i}].number"),
                    format!("must be a leg number 1 to {LEG_COUNT}, each once (got {n})"),
                ));
            }
            if !leg.bias_actuator_n.iter().all(|v| v.is_finite()) {
                return Err(invalid(
                    format!("legs[{i}].bias_actuator_n"),
                    "every value must be a finite number".into(),
                ));
            }
            seen[n - 1] = true;
            bias[n - 1] = leg.bias_actuator_n;
        }
        Ok(Calibration {
            config_id: raw.config_id,
            robot: raw.robot,
            cycles: raw.cycles,
            bias_actuator_n: bias,
        })
    }
}

/// FNV-1a, 64 bit: a small, stable, dependency-free hash for identifiers
/// (not for security).
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Every number of the description the estimate depends on, as canonical
/// text (shortest round-trip float formatting). The source path is left out:
/// the same description from another file is the same robot.
fn description_text(desc: &RobotDescription) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let d = &desc.drive;
    let m = &desc.mass;
    let _ = writeln!(
        s,
        "drive {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
        d.counts_per_m,
        d.encoder_counts_per_rev,
        d.screw_lead_m,
        d.gear_ratio,
        d.screw_efficiency,
        d.torque_constant_nm_per_a,
        d.rated_current_a,
        d.peak_current_a,
        d.max_speed_m_s,
        d.coulomb_friction_n,
        d.viscous_friction_n_s_per_m,
        d.reflected_inertia_kg
    );
    let v = |v: &octopus_kinematics::Vec3| format!("{:?} {:?} {:?}", v.x, v.y, v.z);
    let _ = writeln!(
        s,
        "mass {:?} {} {} {:?} {} {}",
        m.body_mass_kg,
        v(&m.body_com_m),
        v(&m.body_inertia_kg_m2),
        m.thigh_mass_kg,
        v(&m.thigh_com_t_m),
        v(&m.thigh_inertia_kg_m2)
    );
    for leg in &desc.legs {
        let g = &leg.geometry;
        let r = leg.mounting.rotation.matrix();
        let _ = write!(
            s,
            "leg {} u {} {} s {} {} foot {:?} strokes",
            leg.number,
            v(&g.u(1)),
            v(&g.u(2)),
            v(&g.s(1)),
            v(&g.s(2)),
            g.foot_offset_m()
        );
        for st in g.strokes() {
            let _ = write!(s, " {:?} {:?}", st.min_m, st.max_m);
        }
        let _ = write!(s, " origin {} rotation", v(&leg.mounting.origin_m));
        for x in r.iter() {
            let _ = write!(s, " {x:?}");
        }
        s.push('\n');
    }
    s
}

/// The identifier of a (description, estimation config) pair: a hash of the
/// description's numbers and of the settings that change the estimate
/// (sample rate, gravity, filter, compensation; not the detection thresholds).
pub fn config_id(desc: &RobotDescription, config: &EstimationConfig) -> String {
    let text = format!(
        "{}---\n{}",
        description_text(desc),
        config.estimate_identity_text()
    );
    format!("fnv1a64:{:016x}", fnv1a64(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Calibration {
        let mut bias = [[0.0; 3]; LEG_COUNT];
        for (i, b) in bias.iter_mut().enumerate() {
            *b = [i as f64 + 0.125, -(i as f64) * 3.5, 1e-3 / 3.0];
        }
        Calibration {
            config_id: "fnv1a64:0123456789abcdef".into(),
            robot: "Octopus III".into(),
            cycles: 500,
            bias_actuator_n: bias,
        }
    }

    #[test]
    fn fnv_matches_the_published_test_vectors() {
        // From the FNV reference (draft-eastlake-fnv): "" and "a".
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let c = sample();
        let text = c.to_toml_string();
        let back = Calibration::from_toml_str(&text, Path::new("cal.toml")).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn malformed_files_name_file_and_key() {
        let text = sample().to_toml_string();
        let e = Calibration::from_toml_str(
            &text.replace("number = 4", "number = 2"),
            Path::new("c.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("c.toml: legs[3].number"), "{e}");
        let e = Calibration::from_toml_str(
            &text.replace("cycles = 500", "cycles = 500\nextra = 1"),
            Path::new("c.toml"),
        )
        .unwrap_err();
        assert!(
            matches!(e, CalibrationError::Parse { .. }) && e.to_string().contains("extra"),
            "{e}"
        );
        let e = Calibration::from_toml_str(
            &text.replace("cycles = 500", "cycles = 0"),
            Path::new("c.toml"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("cycles"), "{e}");
    }

    #[test]
    fn config_id_depends_on_description_and_estimate_settings_only() {
        let desc = RobotDescription::octopus3();
        let cfg = EstimationConfig::default();
        let id = config_id(&desc, &cfg);
        assert!(id.starts_with("fnv1a64:") && id.len() == 8 + 16, "{id}");
        // Stable: the same inputs give the same id, and the file path does not matter.
        let mut moved = desc.clone();
        moved.source = PathBuf::from("/elsewhere/octopus3.toml");
        assert_eq!(config_id(&moved, &cfg), id);
        // Physical changes do.
        let mut heavier = desc.clone();
        heavier.mass.thigh_mass_kg = 10.5;
        assert_ne!(config_id(&heavier, &cfg), id);
        let mut kt = desc.clone();
        kt.drive.torque_constant_nm_per_a = 0.55;
        assert_ne!(config_id(&kt, &cfg), id);
        let mut filt = cfg.clone();
        filt.filter.kind = crate::FilterKind::Butterworth;
        assert_ne!(config_id(&desc, &filt), id);
        let mut thr = cfg.clone();
        thr.contact.obstacle_on_n = 700.0;
        assert_eq!(config_id(&desc, &thr), id);
    }
}
