//! Gait parameters: serde, unknown keys rejected, validated; the defaults are
//! the paper's numbers (`shared/robot-iii.md`) where it gives them.

use crate::profile::MotionLimits;

/// Every gait parameter. Lengths in metres, times in seconds, heights are
/// distances *below* the body plane (y = 0 of B), so positive.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaitConfig {
    /// Swing moves (up, forward, down): paper 0.05 m/s. Accelerations are
    /// not published; 0.25 m/s² reaches the speed in 0.2 s over 5 mm.
    pub swing: MotionLimits,
    /// The down move of a swing, which ends at touchdown: paper 0.05 m/s.
    /// Kept separate from `swing` because the foot keeps moving for the
    /// detector's delay after real contact: 20 ms at 0.05 m/s is 1 mm of
    /// preload; the deceleration does not matter (touchdown freezes the target).
    pub descent: MotionLimits,
    /// Recovery moves (back-off on an obstacle): paper 0.2 m/s; assumed
    /// 1.0 m/s² (0.2 s, 20 mm to full speed).
    pub recovery: MotionLimits,
    /// Body moves (stance feet together), stand up and sit down: assumed the
    /// swing speed, 0.05 m/s at 0.25 m/s², since all six legs carry 270 kg.
    pub body: MotionLimits,
    /// Standing height: foot centres this far below the body plane (0.85 m).
    pub standing_height_m: f64,
    /// The foot never rises above this depth below the body plane (0.73 m).
    pub min_foot_depth_m: f64,
    /// Standing footprint: (x, z) in B of each foot, legs 1-6.
    pub footprint_xz_m: [[f64; 2]; 6],
    /// Lift of a normal step above the foot's lift-off point (assumed 0.06 m,
    /// half the 0.12 m the height limit leaves at standing height).
    pub step_lift_m: f64,
    /// On an obstacle the foot moves up this much (0.08 m).
    pub back_off_up_m: f64,
    /// ... and back this much at the same time (assumed 0.02 m: "a little").
    pub back_off_back_m: f64,
    /// The retry moves at least this far past the blocked point before it
    /// goes down (0.05 m); normally it continues to the planned foothold.
    pub retry_forward_m: f64,
    /// Back-offs allowed per swing before the obstacle counts as too high.
    pub max_retries: u8,
    /// When a blocked foot is at its height limit the stance legs raise the
    /// body by this much per retry (0.08 m, the back-off height).
    pub body_raise_m: f64,
    /// Stance feet keep this reserve above the bottom of their workspace so
    /// that a step down can still be found (0.03 m).
    pub depth_reserve_m: f64,
    /// Every foot stays at least this far out on its own side of the body
    /// (|x| in B; assumed 0.15 m, so left and right feet never cross).
    pub min_foot_lateral_m: f64,
    /// Every actuator stays this far inside its stroke (0.005 m).
    pub stroke_margin_m: f64,
    /// Body advance per step an operator client uses when none is given
    /// (0.1 m; a swinging foot moves up to twice that). Not used by the gait.
    pub default_step_m: f64,
    /// In-place turns are split into steps of at most this (10°, in radians).
    pub max_turn_step_rad: f64,
    /// How late a contact flag may be (0.1 s; the detector's FIR filter lags
    /// about 20 ms). A descent that reaches the bottom of the workspace waits
    /// this long before reporting "no ground", and a flag still set from the
    /// previous move is believed after this long.
    pub detection_latency_s: f64,
    /// The centre of mass must stay this far inside the support polygon
    /// before a group may lift (0.05 m).
    pub min_stability_margin_m: f64,
    /// Standing up and sitting down move the feet across in the air this far
    /// below the home height (0.03 m; the workspace's top is concave at home).
    pub transit_drop_m: f64,
    /// Measured foot farther than this from its target halts the gait (0.05 m).
    pub max_tracking_error_m: f64,
}

impl Default for GaitConfig {
    fn default() -> Self {
        GaitConfig {
            swing: MotionLimits {
                speed_m_s: 0.05,
                accel_m_s2: 0.25,
                decel_m_s2: 0.25,
            },
            descent: MotionLimits {
                speed_m_s: 0.05,
                accel_m_s2: 0.25,
                decel_m_s2: 0.25,
            },
            recovery: MotionLimits {
                speed_m_s: 0.2,
                accel_m_s2: 1.0,
                decel_m_s2: 1.0,
            },
            body: MotionLimits {
                speed_m_s: 0.05,
                accel_m_s2: 0.25,
                decel_m_s2: 0.25,
            },
            standing_height_m: 0.85,
            min_foot_depth_m: 0.73,
            footprint_xz_m: [
                [-0.3, -0.65],
                [-0.45, 0.0],
                [-0.3, 0.65],
                [0.3, -0.65],
                [0.45, 0.0],
                [0.3, 0.65],
            ],
            step_lift_m: 0.06,
            back_off_up_m: 0.08,
            back_off_back_m: 0.02,
            retry_forward_m: 0.05,
            max_retries: 6,
            body_raise_m: 0.08,
            depth_reserve_m: 0.03,
            min_foot_lateral_m: 0.15,
            stroke_margin_m: 0.005,
            default_step_m: 0.1,
            max_turn_step_rad: 10f64.to_radians(),
            detection_latency_s: 0.1,
            min_stability_margin_m: 0.05,
            transit_drop_m: 0.03,
            max_tracking_error_m: 0.05,
        }
    }
}

/// A gait parameter that breaks a rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("gait config: {key}: {rule}")]
pub struct ConfigError {
    /// Key path, e.g. `swing.speed_m_s`.
    pub key: String,
    /// The rule broken.
    pub rule: String,
}

fn err(key: &str, rule: impl Into<String>) -> ConfigError {
    ConfigError {
        key: key.to_string(),
        rule: rule.into(),
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(key, format!("must be a finite number > 0 (got {v})")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(err(key, format!("must be a finite number >= 0 (got {v})")))
    }
}

impl GaitConfig {
    /// Parses TOML text (every key optional, unknown keys rejected) and
    /// validates it. A parse error has key `<toml>` and the parser's message
    /// (which names the key and position).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let c: GaitConfig = toml::from_str(text)
            .map_err(|e| err("<toml>", e.to_string().trim_end().to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every rule; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (name, l) in [
            ("swing", &self.swing),
            ("descent", &self.descent),
            ("recovery", &self.recovery),
            ("body", &self.body),
        ] {
            positive(&format!("{name}.speed_m_s"), l.speed_m_s)?;
            positive(&format!("{name}.accel_m_s2"), l.accel_m_s2)?;
            positive(&format!("{name}.decel_m_s2"), l.decel_m_s2)?;
        }
        positive("standing_height_m", self.standing_height_m)?;
        positive("min_foot_depth_m", self.min_foot_depth_m)?;
        if self.min_foot_depth_m >= self.standing_height_m {
            return Err(err(
                "min_foot_depth_m",
                format!(
                    "must be less than standing_height_m ({} m), or a foot could not lift",
                    self.standing_height_m
                ),
            ));
        }
        for (i, xz) in self.footprint_xz_m.iter().enumerate() {
            if !xz.iter().all(|c| c.is_finite()) {
                return Err(err(
                    &format!("footprint_xz_m[{i}]"),
                    "must be finite numbers",
                ));
            }
        }
        positive("step_lift_m", self.step_lift_m)?;
        positive("back_off_up_m", self.back_off_up_m)?;
        non_negative("back_off_back_m", self.back_off_back_m)?;
        non_negative("retry_forward_m", self.retry_forward_m)?;
        if self.max_retries == 0 {
            return Err(err("max_retries", "must be at least 1"));
        }
        non_negative("body_raise_m", self.body_raise_m)?;
        non_negative("depth_reserve_m", self.depth_reserve_m)?;
        non_negative("stroke_margin_m", self.stroke_margin_m)?;
        non_negative("min_foot_lateral_m", self.min_foot_lateral_m)?;
        positive("default_step_m", self.default_step_m)?;
        positive("max_turn_step_rad", self.max_turn_step_rad)?;
        positive("detection_latency_s", self.detection_latency_s)?;
        non_negative("min_stability_margin_m", self.min_stability_margin_m)?;
        positive("transit_drop_m", self.transit_drop_m)?;
        positive("max_tracking_error_m", self.max_tracking_error_m)?;
        Ok(())
    }

    /// Standing foot of leg index `i` in B.
    pub fn standing_foot_m(&self, i: usize) -> octopus_kinematics::Vec3 {
        let [x, z] = self.footprint_xz_m[i];
        octopus_kinematics::Vec3::new(x, -self.standing_height_m, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_partial_files_fill_from_defaults() {
        GaitConfig::default().validate().unwrap();
        let c = GaitConfig::from_toml_str("step_lift_m = 0.05").unwrap();
        assert_eq!(c.step_lift_m, 0.05);
        assert_eq!(c.swing.speed_m_s, 0.05);
        assert_eq!(c.recovery.speed_m_s, 0.2);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_rejected_with_the_key() {
        let e = GaitConfig::from_toml_str("stepp_lift_m = 0.05").unwrap_err();
        assert!(e.rule.contains("stepp_lift_m"), "{e}");
        let mut c = GaitConfig::default();
        c.swing.speed_m_s = f64::NAN;
        assert_eq!(c.validate().unwrap_err().key, "swing.speed_m_s");
        let c = GaitConfig {
            min_foot_depth_m: 0.9,
            ..GaitConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "min_foot_depth_m");
        let c = GaitConfig {
            max_retries: 0,
            ..GaitConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "max_retries");
    }
}
