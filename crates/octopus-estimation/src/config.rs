//! The estimation config: filters, compensation terms, contact detection and
//! calibration, loadable from TOML and validated. Defaults are the paper's
//! values where it gives one (41-tap FIR, 1000 N / 800 N on, 100 N off).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Largest FIR length accepted (taps).
pub const MAX_FIR_TAPS: usize = 401;
/// Largest debounce accepted (cycles).
pub const MAX_DEBOUNCE_CYCLES: u32 = 1000;

/// Why an estimation config was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Not valid TOML, or a key that does not exist / has the wrong type.
    #[error("{file}: {message}")]
    Parse {
        /// Where the text came from.
        file: PathBuf,
        /// The parser's message with line, column and key.
        message: String,
    },
    /// A value breaks a rule.
    #[error("{key}: {rule}")]
    Invalid {
        /// Key path, e.g. `contact.touchdown_off_n`.
        key: &'static str,
        /// The rule broken, with the value found.
        rule: String,
    },
}

impl ConfigError {
    /// The key path of an [`ConfigError::Invalid`] error.
    pub fn key(&self) -> Option<&'static str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::Parse { .. } => None,
        }
    }
}

/// Which low-pass filters the currents and velocities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterKind {
    /// Linear-phase FIR (the published implementation), delay (taps − 1)/2.
    Fir,
    /// 2nd-order Butterworth, lower delay, not linear phase.
    Butterworth,
    /// No filtering (for tests and comparisons).
    None,
}

/// `[filter]`: the low-pass applied to the 18 currents and velocities (the
/// acceleration is the derivative of the filtered velocity).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterConfig {
    /// `fir`, `butterworth` or `none`. Default `fir`.
    pub kind: FilterKind,
    /// FIR length, odd, 3 to [`MAX_FIR_TAPS`]. Default 41 (20 ms at 1 kHz).
    pub fir_taps: usize,
    /// FIR design cutoff of the windowed sinc (Hz). Default 20; at 41 taps the
    /// window dominates: −3 dB at 22.6 Hz, below −70 dB from 100 Hz.
    pub fir_cutoff_hz: f64,
    /// Filter the actuator positions too (as the published implementation
    /// did), so the Jacobian is taken at the pose the filtered current belongs
    /// to. Default true.
    pub positions: bool,
    /// Butterworth −3 dB cutoff (Hz). Default 20 (ramp delay 11.7 ms at 1 kHz
    /// with the aligning half sample, −41 dB at 200 Hz).
    pub butterworth_cutoff_hz: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            kind: FilterKind::Fir,
            fir_taps: 41,
            fir_cutoff_hz: 20.0,
            positions: true,
            butterworth_cutoff_hz: 20.0,
        }
    }
}

/// `[compensation]`: which non-contact model terms are subtracted from the
/// screw force. Each can be switched off to show what it contributes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompensationConfig {
    /// Reflected actuator inertia × acceleration (`drive.reflected_inertia_kg`).
    pub actuator_inertia: bool,
    /// Coulomb friction (`drive.coulomb_friction_n`), smoothed near standstill.
    pub coulomb_friction: bool,
    /// Viscous friction (`drive.viscous_friction_n_s_per_m` × velocity).
    pub viscous_friction: bool,
    /// The thigh's weight, mapped to the actuators through the kinematics.
    pub leg_gravity: bool,
    /// The thigh's translational inertia (mass × centre-of-mass acceleration).
    pub leg_inertia: bool,
    /// Below this speed (m/s) the Coulomb term is scaled linearly to zero
    /// (sign(v) replaced by clamp(v / band, −1, 1)): at standstill the static
    /// friction can be anything in ±F_c, and 0 is the unbiased guess. The
    /// force is filtered afterwards, so chatter from velocity noise averages
    /// out; a wide band costs accuracy at every start and stop. Default 0.0002.
    pub coulomb_velocity_band_m_s: f64,
}

impl CompensationConfig {
    /// Every model term off (the raw Jacobian image of the screw forces),
    /// the band kept at its default: for comparisons.
    pub fn disabled() -> Self {
        CompensationConfig {
            actuator_inertia: false,
            coulomb_friction: false,
            viscous_friction: false,
            leg_gravity: false,
            leg_inertia: false,
            ..CompensationConfig::default()
        }
    }
}

impl Default for CompensationConfig {
    fn default() -> Self {
        CompensationConfig {
            actuator_inertia: true,
            coulomb_friction: true,
            viscous_friction: true,
            leg_gravity: true,
            leg_inertia: true,
            coulomb_velocity_band_m_s: 0.0002,
        }
    }
}

/// `[contact]`: per-leg contact detection on the body-frame foot force.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactConfig {
    /// Touchdown when the force along body +y exceeds this (N). Default 1000.
    pub touchdown_on_n: f64,
    /// Lift-off when it falls below this again (N). Default 100.
    pub touchdown_off_n: f64,
    /// Obstacle when the force along `obstacle_direction` exceeds this (N). Default 800.
    pub obstacle_on_n: f64,
    /// Obstacle cleared when it falls below this again (N). Default 100.
    pub obstacle_off_n: f64,
    /// A threshold must be passed this many consecutive cycles before the
    /// event fires (1 = at once). Default 2.
    pub debounce_cycles: u32,
    /// Body-frame horizontal direction the obstacle pushes the foot in: opposite
    /// to the walking direction. Default [0, 0, 1] (walking forward, −z).
    /// Normalised on load; changeable per leg at run time.
    pub obstacle_direction: [f64; 3],
}

impl Default for ContactConfig {
    fn default() -> Self {
        ContactConfig {
            touchdown_on_n: 1000.0,
            touchdown_off_n: 100.0,
            obstacle_on_n: 800.0,
            obstacle_off_n: 100.0,
            debounce_cycles: 2,
            obstacle_direction: [0.0, 0.0, 1.0],
        }
    }
}

/// `[calibration]`: bias capture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Cycles averaged for a reference. Default 500 (0.5 s at 1 kHz).
    pub cycles: u32,
    /// The capture fails if any filtered actuator speed exceeds this (m/s):
    /// the reference must be taken at rest. Default 0.002.
    pub max_speed_m_s: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            cycles: 500,
            max_speed_m_s: 0.002,
        }
    }
}

/// The whole estimation config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimationConfig {
    /// Control cycle rate (Hz); must match the bus. Default 1000.
    pub sample_rate_hz: f64,
    /// Gravity (m/s²), along body −y (the body is assumed level: no IMU). Default 9.81.
    pub gravity_m_s2: f64,
    /// Filters.
    pub filter: FilterConfig,
    /// Model terms subtracted.
    pub compensation: CompensationConfig,
    /// Contact detection.
    pub contact: ContactConfig,
    /// Bias calibration.
    pub calibration: CalibrationConfig,
}

impl Default for EstimationConfig {
    fn default() -> Self {
        EstimationConfig {
            sample_rate_hz: 1000.0,
            gravity_m_s2: 9.81,
            filter: FilterConfig::default(),
            compensation: CompensationConfig::default(),
            contact: ContactConfig::default(),
            calibration: CalibrationConfig::default(),
        }
    }
}

fn invalid(key: &'static str, rule: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        rule: rule.into(),
    }
}

fn positive(key: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be a finite number greater than zero (got {v})"),
        ))
    }
}

fn non_negative(key: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be a finite number, zero or more (got {v})"),
        ))
    }
}

fn below_nyquist(key: &'static str, v: f64, fs: f64) -> Result<(), ConfigError> {
    positive(key, v)?;
    if v < 0.45 * fs {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!(
                "must be below 0.45 x sample_rate_hz = {} Hz (got {v})",
                0.45 * fs
            ),
        ))
    }
}

fn threshold_pair(
    on_key: &'static str,
    on: f64,
    off_key: &'static str,
    off: f64,
) -> Result<(), ConfigError> {
    positive(on_key, on)?;
    non_negative(off_key, off)?;
    if off < on {
        Ok(())
    } else {
        Err(invalid(
            off_key,
            format!("must be below {on_key} ({on} N) for hysteresis (got {off} N)"),
        ))
    }
}

impl EstimationConfig {
    /// Parses TOML text (every key optional, defaults as documented) and
    /// validates it; `file` names the text in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let cfg: EstimationConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config as TOML text (round-trips through [`Self::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("the estimation config always serialises")
    }

    /// Checks every rule; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let fs = self.sample_rate_hz;
        positive("sample_rate_hz", fs)?;
        non_negative("gravity_m_s2", self.gravity_m_s2)?;

        let f = &self.filter;
        if f.fir_taps < 3 || f.fir_taps > MAX_FIR_TAPS || f.fir_taps % 2 == 0 {
            return Err(invalid(
                "filter.fir_taps",
                format!(
                    "must be odd, from 3 to {MAX_FIR_TAPS}, for a whole-sample delay (got {})",
                    f.fir_taps
                ),
            ));
        }
        below_nyquist("filter.fir_cutoff_hz", f.fir_cutoff_hz, fs)?;
        below_nyquist("filter.butterworth_cutoff_hz", f.butterworth_cutoff_hz, fs)?;

        positive(
            "compensation.coulomb_velocity_band_m_s",
            self.compensation.coulomb_velocity_band_m_s,
        )?;

        let c = &self.contact;
        threshold_pair(
            "contact.touchdown_on_n",
            c.touchdown_on_n,
            "contact.touchdown_off_n",
            c.touchdown_off_n,
        )?;
        threshold_pair(
            "contact.obstacle_on_n",
            c.obstacle_on_n,
            "contact.obstacle_off_n",
            c.obstacle_off_n,
        )?;
        if c.debounce_cycles == 0 || c.debounce_cycles > MAX_DEBOUNCE_CYCLES {
            return Err(invalid(
                "contact.debounce_cycles",
                format!(
                    "must be from 1 (fire at once) to {MAX_DEBOUNCE_CYCLES} (got {})",
                    c.debounce_cycles
                ),
            ));
        }
        crate::contact::horizontal_unit(c.obstacle_direction)
            .map_err(|rule| invalid("contact.obstacle_direction", rule))?;

        if self.calibration.cycles == 0 {
            return Err(invalid("calibration.cycles", "must be at least 1 (got 0)"));
        }
        positive("calibration.max_speed_m_s", self.calibration.max_speed_m_s)?;
        Ok(())
    }

    /// The parts that change the estimated force (sample rate, gravity,
    /// filter, compensation) as canonical text: what a calibration depends
    /// on. Detection thresholds are left out, so tuning them keeps a
    /// calibration valid.
    pub(crate) fn estimate_identity_text(&self) -> String {
        #[derive(Serialize)]
        struct Identity<'a> {
            sample_rate_hz: f64,
            gravity_m_s2: f64,
            filter: &'a FilterConfig,
            compensation: &'a CompensationConfig,
        }
        toml::to_string(&Identity {
            sample_rate_hz: self.sample_rate_hz,
            gravity_m_s2: self.gravity_m_s2,
            filter: &self.filter,
            compensation: &self.compensation,
        })
        .expect("the estimation config always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<EstimationConfig, ConfigError> {
        EstimationConfig::from_toml_str(text, Path::new("test.toml"))
    }

    #[test]
    fn empty_text_gives_the_paper_defaults() {
        let c = load("").unwrap();
        assert_eq!(c, EstimationConfig::default());
        assert_eq!(c.filter.kind, FilterKind::Fir);
        assert_eq!(c.filter.fir_taps, 41);
        assert_eq!(c.contact.touchdown_on_n, 1000.0);
        assert_eq!(c.contact.obstacle_on_n, 800.0);
        assert_eq!(c.contact.touchdown_off_n, 100.0);
        assert_eq!(c.contact.obstacle_off_n, 100.0);
        c.validate().unwrap();
    }

    #[test]
    fn partial_text_overrides_only_its_keys_and_round_trips() {
        let c = load(
            "[filter]\nkind = \"butterworth\"\nbutterworth_cutoff_hz = 30.0\n\
             [compensation]\ncoulomb_friction = false\n[contact]\ndebounce_cycles = 5\n",
        )
        .unwrap();
        assert_eq!(c.filter.kind, FilterKind::Butterworth);
        assert_eq!(c.filter.butterworth_cutoff_hz, 30.0);
        assert_eq!(c.filter.fir_taps, 41);
        assert!(!c.compensation.coulomb_friction && c.compensation.viscous_friction);
        assert_eq!(c.contact.debounce_cycles, 5);
        assert_eq!(load(&c.to_toml_string()).unwrap(), c);
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_parse_errors_naming_the_key() {
        let e = load("[filter]\ntaps = 41\n").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ConfigError::Parse { .. }));
        assert!(msg.contains("test.toml") && msg.contains("taps"), "{msg}");
        let e = load("[filter]\nkind = \"median\"\n").unwrap_err();
        assert!(e.to_string().contains("median"), "{e}");
        let e = load("[contact]\ndebounce_cycles = \"two\"\n").unwrap_err();
        assert!(e.to_string().contains("debounce_cycles"), "{e}");
    }

    #[test]
    fn each_rule_names_its_key() {
        let cases: &[(&str, &str)] = &[
            ("sample_rate_hz = 0.0", "sample_rate_hz"),
            ("gravity_m_s2 = -9.81", "gravity_m_s2"),
            ("[filter]\nfir_taps = 40", "filter.fir_taps"),
            ("[filter]\nfir_taps = 1", "filter.fir_taps"),
            ("[filter]\nfir_taps = 403", "filter.fir_taps"),
            ("[filter]\nfir_cutoff_hz = 450.0", "filter.fir_cutoff_hz"),
            (
                "[filter]\nbutterworth_cutoff_hz = -1.0",
                "filter.butterworth_cutoff_hz",
            ),
            (
                "[filter]\nbutterworth_cutoff_hz = nan",
                "filter.butterworth_cutoff_hz",
            ),
            (
                "[compensation]\ncoulomb_velocity_band_m_s = 0.0",
                "compensation.coulomb_velocity_band_m_s",
            ),
            ("[contact]\ntouchdown_on_n = 0.0", "contact.touchdown_on_n"),
            (
                "[contact]\ntouchdown_off_n = 1000.0",
                "contact.touchdown_off_n",
            ),
            (
                "[contact]\nobstacle_off_n = 900.0",
                "contact.obstacle_off_n",
            ),
            ("[contact]\nobstacle_off_n = -1.0", "contact.obstacle_off_n"),
            ("[contact]\ndebounce_cycles = 0", "contact.debounce_cycles"),
            (
                "[contact]\nobstacle_direction = [0.0, 0.0, 0.0]",
                "contact.obstacle_direction",
            ),
            (
                "[contact]\nobstacle_direction = [0.0, 1.0, 1.0]",
                "contact.obstacle_direction",
            ),
            ("[calibration]\ncycles = 0", "calibration.cycles"),
            (
                "[calibration]\nmax_speed_m_s = inf",
                "calibration.max_speed_m_s",
            ),
        ];
        for (text, key) in cases {
            let e = load(text).unwrap_err();
            assert_eq!(e.key(), Some(*key), "{text}: {e}");
            assert!(e.to_string().starts_with(key), "{e}");
        }
    }

    #[test]
    fn identity_ignores_detection_thresholds_but_not_filters() {
        let base = EstimationConfig::default();
        let mut thresholds = base.clone();
        thresholds.contact.touchdown_on_n = 1200.0;
        assert_eq!(
            base.estimate_identity_text(),
            thresholds.estimate_identity_text()
        );
        let mut filter = base.clone();
        filter.filter.fir_taps = 21;
        assert_ne!(
            base.estimate_identity_text(),
            filter.estimate_identity_text()
        );
        let mut comp = base.clone();
        comp.compensation.leg_gravity = false;
        assert_ne!(base.estimate_identity_text(), comp.estimate_identity_text());
    }
}
