//! What a report shows: legs, axes, image size, smoothing.

use crate::ReportError;

/// A Cartesian axis of the body frame (x right, y up, z backward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Axis {
    /// Body x (to the right).
    X,
    /// Body y (up).
    Y,
    /// Body z (backward; forward is −z).
    Z,
}

impl Axis {
    /// Index into `[x, y, z]`.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// Lower-case name (`x`, `y`, `z`).
    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
            Axis::Z => "z",
        }
    }

    /// Parses `x`, `y` or `z` (either case).
    pub fn parse(s: &str) -> Option<Axis> {
        match s.trim() {
            "x" | "X" => Some(Axis::X),
            "y" | "Y" => Some(Axis::Y),
            "z" | "Z" => Some(Axis::Z),
            _ => None,
        }
    }
}

/// Options of [`crate::generate`]. The default reproduces the paper's
/// figures 14–20: legs 4, 5, 6, axes y and z, motor currents of leg 5.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// Legs (1–6) whose feet are plotted.
    pub legs: Vec<u8>,
    /// Body axes plotted (position, acceleration, force figure per axis).
    pub axes: Vec<Axis>,
    /// Legs (1–6) whose three motor currents get a figure each.
    pub current_legs: Vec<u8>,
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
    /// Width of the centred moving average applied before each of the two
    /// differentiations of the foot position (s).
    pub accel_smoothing_s: f64,
    /// Only plot this time window of the log (s), all of it when `None`.
    /// The summary's numbers always cover the whole log.
    pub time_window_s: Option<(f64, f64)>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            legs: vec![4, 5, 6],
            axes: vec![Axis::Y, Axis::Z],
            current_legs: vec![5],
            width_px: 1200,
            height_px: 600,
            accel_smoothing_s: 0.02,
            time_window_s: None,
        }
    }
}

impl ReportOptions {
    /// Checks every option; the error names it and the rule.
    pub fn validate(&self) -> Result<(), ReportError> {
        let bad = |option, rule: String| Err(ReportError::InvalidOption { option, rule });
        for (name, legs) in [("legs", &self.legs), ("current_legs", &self.current_legs)] {
            if let Some(l) = legs.iter().find(|l| !(1..=6).contains(*l)) {
                return bad(name, format!("leg {l} is not a leg number 1-6"));
            }
            let mut s = legs.clone();
            s.sort_unstable();
            s.dedup();
            if s.len() != legs.len() {
                return bad(name, format!("{legs:?} names a leg twice"));
            }
        }
        if self.legs.is_empty() {
            return bad("legs", "at least one leg is needed".into());
        }
        if self.axes.is_empty() {
            return bad("axes", "at least one axis is needed".into());
        }
        let mut a = self.axes.clone();
        a.sort_unstable();
        a.dedup();
        if a.len() != self.axes.len() {
            return bad("axes", format!("{:?} names an axis twice", self.axes));
        }
        if !(200..=8000).contains(&self.width_px) || !(150..=8000).contains(&self.height_px) {
            return bad(
                "size",
                format!(
                    "{}x{} px is outside 200-8000 x 150-8000",
                    self.width_px, self.height_px
                ),
            );
        }
        if !self.accel_smoothing_s.is_finite() || !(0.0..=1.0).contains(&self.accel_smoothing_s) {
            return bad(
                "accel_smoothing_s",
                format!("{} s is outside 0-1 s", self.accel_smoothing_s),
            );
        }
        if let Some((a, b)) = self.time_window_s
            && !(a.is_finite() && b.is_finite() && a < b)
        {
            return bad(
                "time_window_s",
                format!("({a}, {b}) is not an increasing pair of finite times"),
            );
        }
        Ok(())
    }
}

/// Parses a comma-separated leg list such as `4,5,6`.
pub fn parse_legs(s: &str) -> Result<Vec<u8>, ReportError> {
    s.split(',')
        .map(|p| {
            p.trim()
                .parse::<u8>()
                .ok()
                .filter(|l| (1..=6).contains(l))
                .ok_or_else(|| ReportError::InvalidOption {
                    option: "legs",
                    rule: format!("{p:?} is not a leg number 1-6"),
                })
        })
        .collect()
}

/// Parses a comma-separated axis list such as `y,z`.
pub fn parse_axes(s: &str) -> Result<Vec<Axis>, ReportError> {
    s.split(',')
        .map(|p| {
            Axis::parse(p).ok_or_else(|| ReportError::InvalidOption {
                option: "axes",
                rule: format!("{p:?} is not an axis (x, y or z)"),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_figures_and_valid() {
        let o = ReportOptions::default();
        assert_eq!(o.legs, [4, 5, 6]);
        assert_eq!(o.axes, [Axis::Y, Axis::Z]);
        assert_eq!(o.current_legs, [5]);
        o.validate().unwrap();
    }

    #[test]
    fn bad_options_name_the_option_and_the_rule() {
        let o = ReportOptions {
            legs: vec![4, 7],
            ..Default::default()
        };
        let e = o.validate().unwrap_err().to_string();
        assert_eq!(e, "report option legs: leg 7 is not a leg number 1-6");
        let o = ReportOptions {
            axes: vec![Axis::Y, Axis::Y],
            ..Default::default()
        };
        assert!(o.validate().unwrap_err().to_string().contains("twice"));
        let o = ReportOptions {
            accel_smoothing_s: f64::NAN,
            ..Default::default()
        };
        assert!(o.validate().is_err());
        assert_eq!(parse_legs("4, 5,6").unwrap(), [4, 5, 6]);
        assert!(
            parse_legs("4,x")
                .unwrap_err()
                .to_string()
                .contains("\"x\" is not a leg")
        );
        assert_eq!(parse_axes("y,Z").unwrap(), [Axis::Y, Axis::Z]);
        assert!(parse_axes("w").is_err());
    }
}
