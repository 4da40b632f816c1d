//! The supervisor's limits: a TOML section, validated, with defaults derived
//! from the robot description.

use std::path::{Path, PathBuf};

use octopus_robot::RobotDescription;
use serde::{Deserialize, Serialize};

/// Limits the [`crate::Supervisor`] enforces. All SI.
///
/// [`SafetyConfig::for_robot`] derives the defaults from the robot; a TOML
/// file may override any key (unknown keys are refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Distance kept inside each stroke end (m).
    pub stroke_margin_m: f64,
    /// Largest target rate sent to a drive (m/s); at most the drive's maximum speed.
    pub max_speed_m_s: f64,
    /// Largest change of the target rate (m/s²).
    pub max_accel_m_s2: f64,
    /// A desired target farther than this from the last sent target is a
    /// discontinuity (m): the gait jumped, the supervisor holds.
    pub max_jump_m: f64,
    /// |last target − measured position| above this is a following error (m).
    pub following_error_m: f64,
    /// Consecutive cycles of following error before it counts.
    pub following_error_cycles: u32,
    /// |motor current| above this is an over-current (A).
    pub current_limit_a: f64,
    /// Consecutive cycles of over-current before it counts.
    pub current_cycles: u32,
    /// |estimated foot force| above this is an over-force (N).
    pub max_foot_force_n: f64,
    /// Consecutive cycles of over-force before it counts.
    pub foot_force_cycles: u32,
    /// Target travel (m) over which a bit-identical position reading counts
    /// as frozen feedback.
    pub frozen_feedback_m: f64,
}

/// Fewest encoder counts of target travel the frozen-feedback rule may
/// watch for: below that a healthy but slow axis can read the same count.
pub const MIN_FROZEN_FEEDBACK_COUNTS: f64 = 100.0;

/// Why a safety configuration was refused. Names the file, the key and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The TOML did not parse or had an unknown key.
    #[error("{file}: {message}")]
    Parse {
        /// The file (or a description of the text's origin).
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value broke a rule.
    #[error("{file}: safety.{key} = {value}: {rule}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The key.
        key: &'static str,
        /// The value given.
        value: f64,
        /// The rule it broke.
        rule: &'static str,
    },
}

impl SafetyConfig {
    /// Defaults for `robot`: speed = the drive's maximum speed, acceleration =
    /// what the peak current gives the reflected inertia, current limit = 95 %
    /// of the peak current, foot force limit = twice the robot's weight.
    pub fn for_robot(robot: &RobotDescription) -> Self {
        let d = &robot.drive;
        let peak_force_n = d.peak_current_a * d.screw_force_per_amp_n();
        let accel = if d.reflected_inertia_kg > 0.0 {
            peak_force_n / d.reflected_inertia_kg
        } else {
            10.0
        };
        SafetyConfig {
            stroke_margin_m: 0.001,
            max_speed_m_s: d.max_speed_m_s,
            max_accel_m_s2: accel,
            max_jump_m: 0.005,
            following_error_m: 0.005,
            following_error_cycles: 50,
            current_limit_a: 0.95 * d.peak_current_a,
            current_cycles: 100,
            max_foot_force_n: 2.0 * robot.mass.total_mass_kg() * 9.81,
            foot_force_cycles: 20,
            // 0.05 mm is 1147 counts of the real encoder (22.9 M counts/m):
            // an axis that follows cannot read the same value over it. The
            // smaller the better: a drive that closes its loops on a frozen
            // reading runs the actuator away until this trips (measured on
            // the simulated robot: 13 mm in stance at 0.05 mm, 121 mm at
            // 0.5 mm; docs/fault-matrix.md).
            frozen_feedback_m: 0.00005,
        }
    }

    /// Parses a TOML table of overrides on top of [`SafetyConfig::for_robot`]
    /// and validates the result; `file` names the text in errors.
    pub fn from_toml_str(
        text: &str,
        robot: &RobotDescription,
        file: &Path,
    ) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let mut c = Self::for_robot(robot);
        macro_rules! take {
            ($($k:ident),*) => { $( if let Some(v) = raw.$k { c.$k = v; } )* };
        }
        take!(
            stroke_margin_m,
            max_speed_m_s,
            max_accel_m_s2,
            max_jump_m,
            following_error_m,
            following_error_cycles,
            current_limit_a,
            current_cycles,
            max_foot_force_n,
            foot_force_cycles,
            frozen_feedback_m
        );
        c.validate(robot, file)?;
        Ok(c)
    }

    /// Checks every rule against `robot`; the first broken one is returned.
    pub fn validate(&self, robot: &RobotDescription, file: &Path) -> Result<(), ConfigError> {
        let bad = |key, value: f64, rule| ConfigError::Invalid {
            file: file.to_path_buf(),
            key,
            value,
            rule,
        };
        let positive = [
            ("max_speed_m_s", self.max_speed_m_s),
            ("max_accel_m_s2", self.max_accel_m_s2),
            ("max_jump_m", self.max_jump_m),
            ("following_error_m", self.following_error_m),
            ("current_limit_a", self.current_limit_a),
            ("max_foot_force_n", self.max_foot_force_n),
            ("frozen_feedback_m", self.frozen_feedback_m),
        ];
        if !(self.stroke_margin_m.is_finite() && self.stroke_margin_m >= 0.0) {
            return Err(bad(
                "stroke_margin_m",
                self.stroke_margin_m,
                "must be a finite number >= 0",
            ));
        }
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, v, "must be a finite number > 0"));
            }
        }
        for (k, v) in [
            ("following_error_cycles", self.following_error_cycles),
            ("current_cycles", self.current_cycles),
            ("foot_force_cycles", self.foot_force_cycles),
        ] {
            if v == 0 {
                return Err(bad(k, 0.0, "must be at least 1 cycle"));
            }
        }
        let min_frozen_m = MIN_FROZEN_FEEDBACK_COUNTS / robot.drive.counts_per_m;
        if self.frozen_feedback_m < min_frozen_m {
            return Err(bad(
                "frozen_feedback_m",
                self.frozen_feedback_m,
                "must be at least 100 encoder counts (100 / drive.counts_per_m): an axis that \
                 moves less may keep its reading",
            ));
        }
        if self.max_speed_m_s > robot.drive.max_speed_m_s {
            return Err(bad(
                "max_speed_m_s",
                self.max_speed_m_s,
                "must not exceed the drive's maximum speed (drive.max_speed_m_s)",
            ));
        }
        if self.current_limit_a > robot.drive.peak_current_a {
            return Err(bad(
                "current_limit_a",
                self.current_limit_a,
                "must not exceed the drive's peak current (drive.peak_current_a)",
            ));
        }
        let narrowest = robot
            .legs
            .iter()
            .flat_map(|l| l.geometry.strokes())
            .map(|s| s.max_m - s.min_m)
            .fold(f64::INFINITY, f64::min);
        if 2.0 * self.stroke_margin_m >= narrowest {
            return Err(bad(
                "stroke_margin_m",
                self.stroke_margin_m,
                "twice the margin must be less than the shortest stroke",
            ));
        }
        Ok(())
    }
}

/// The TOML form: every key optional (defaults come from the robot).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    stroke_margin_m: Option<f64>,
    max_speed_m_s: Option<f64>,
    max_accel_m_s2: Option<f64>,
    max_jump_m: Option<f64>,
    following_error_m: Option<f64>,
    following_error_cycles: Option<u32>,
    current_limit_a: Option<f64>,
    current_cycles: Option<u32>,
    max_foot_force_n: Option<f64>,
    foot_force_cycles: Option<u32>,
    frozen_feedback_m: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> RobotDescription {
        RobotDescription::octopus3()
    }

    #[test]
    fn defaults_come_from_the_robot_and_validate() {
        let r = robot();
        let c = SafetyConfig::for_robot(&r);
        assert_eq!(c.max_speed_m_s, r.drive.max_speed_m_s);
        // Peak force / reflected inertia, by hand: 7.8 A · 989.6 N/A / 560 kg ≈ 13.8 m/s².
        let by_hand = r.drive.peak_current_a * 0.9 * 0.5 * 2.0 * std::f64::consts::PI * 350.0
            / r.drive.reflected_inertia_kg;
        assert!((c.max_accel_m_s2 - by_hand).abs() < 1e-6 * by_hand);
        assert!((c.max_foot_force_n - 2.0 * 270.0 * 9.81).abs() < 1.0);
        c.validate(&r, Path::new("x")).unwrap();
        // Frozen feedback: 0.05 mm of travel, over 1000 real counts.
        assert!(c.frozen_feedback_m * r.drive.counts_per_m > 1000.0);
        let mut just = c;
        just.frozen_feedback_m = 100.0 / r.drive.counts_per_m;
        just.validate(&r, Path::new("x")).unwrap();
    }

    #[test]
    fn empty_text_gives_the_defaults() {
        let r = robot();
        let c = SafetyConfig::from_toml_str("", &r, Path::new("s.toml")).unwrap();
        assert_eq!(c, SafetyConfig::for_robot(&r));
    }

    #[test]
    fn overrides_are_taken() {
        let r = robot();
        let c = SafetyConfig::from_toml_str(
            "max_jump_m = 0.002\ncurrent_cycles = 7",
            &r,
            Path::new("s.toml"),
        )
        .unwrap();
        assert_eq!(c.max_jump_m, 0.002);
        assert_eq!(c.current_cycles, 7);
    }

    #[test]
    fn unknown_key_is_refused_with_file_and_key() {
        let e = SafetyConfig::from_toml_str("max_sped_m_s = 0.1", &robot(), Path::new("s.toml"))
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("s.toml") && msg.contains("max_sped_m_s"),
            "{msg}"
        );
    }

    #[test]
    fn each_rule_names_its_key() {
        let r = robot();
        for (text, key) in [
            ("max_speed_m_s = 0.3", "max_speed_m_s"),
            ("max_speed_m_s = -0.1", "max_speed_m_s"),
            ("max_accel_m_s2 = nan", "max_accel_m_s2"),
            ("max_jump_m = inf", "max_jump_m"),
            ("stroke_margin_m = -0.001", "stroke_margin_m"),
            ("stroke_margin_m = 0.3", "stroke_margin_m"),
            ("current_limit_a = 100.0", "current_limit_a"),
            ("following_error_cycles = 0", "following_error_cycles"),
            ("max_foot_force_n = 0.0", "max_foot_force_n"),
            // 100 counts of the real encoder are 4.36 µm.
            ("frozen_feedback_m = 0.000004", "frozen_feedback_m"),
        ] {
            match SafetyConfig::from_toml_str(text, &r, Path::new("s.toml")) {
                Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }
}
