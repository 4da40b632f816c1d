//! Experiment reports from octopus run logs.
//!
//! [`generate`] reads an MCAP log written by `octopusd` and writes the
//! paper's figures as PNG (foot position, foot acceleration and estimated
//! foot force per body axis for the chosen legs, Figs. 14/15/17/18/19/20;
//! motor currents of a leg, Fig. 16), with the detector's touchdown and
//! obstacle events marked and, for simulated runs, the true contact forces
//! dashed beside the estimates; then `summary.md` with the run's numbers
//! (see [`RunStats`]) and the figures embedded. [`load`] renders the force
//! estimation experiment (Fig. 10) with the estimation crate's renderer.
//!
//! Offline tooling: allocates freely, never runs in the control loop. Fonts
//! are embedded (DejaVu Sans), so no system font is needed.
#![deny(missing_docs)]

mod analysis;
mod error;
pub mod load;
mod options;
pub mod plot;
pub mod signal;
mod summary;

use std::path::{Path, PathBuf};

use octopus_telemetry::{CycleMsg, EventMsg, LogContents};

pub use analysis::{
    ErrorStats, FaultSpan, Latency, LegStats, LoopStats, MATCH_WINDOW_S, MODE_ENABLED,
    ONSET_SETTLE_S, RunStats, analyze, fault_name, mode_name, phase_name,
};
pub use error::ReportError;
pub use options::{Axis, ReportOptions, parse_axes, parse_legs};

use plot::{ACTUATOR_COLORS, Figure, LEG_COLORS, Line, Marker, MarkerKind};

/// Name of the Markdown summary inside the report directory.
pub const SUMMARY_FILE: &str = "summary.md";

/// What a figure shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FigureKind {
    /// Measured foot position along a body axis (Figs. 14, 18).
    FootPosition(Axis),
    /// Foot acceleration along a body axis (Figs. 15, 19).
    FootAcceleration(Axis),
    /// Estimated (and true) foot force along a body axis (Figs. 17, 20).
    FootForce(Axis),
    /// The three motor currents of a leg (Fig. 16).
    MotorCurrents(u8),
}

impl FigureKind {
    /// The PNG's file name, e.g. `foot-position-y.png`.
    pub fn file_name(self) -> String {
        match self {
            FigureKind::FootPosition(a) => format!("foot-position-{}.png", a.name()),
            FigureKind::FootAcceleration(a) => format!("foot-acceleration-{}.png", a.name()),
            FigureKind::FootForce(a) => format!("foot-force-{}.png", a.name()),
            FigureKind::MotorCurrents(l) => format!("motor-currents-leg{l}.png"),
        }
    }

    /// The paper's figure number, where there is one.
    pub fn paper_figure(self) -> Option<u8> {
        match self {
            FigureKind::FootPosition(Axis::Y) => Some(14),
            FigureKind::FootAcceleration(Axis::Y) => Some(15),
            FigureKind::MotorCurrents(5) => Some(16),
            FigureKind::FootForce(Axis::Y) => Some(17),
            FigureKind::FootPosition(Axis::Z) => Some(18),
            FigureKind::FootAcceleration(Axis::Z) => Some(19),
            FigureKind::FootForce(Axis::Z) => Some(20),
            _ => None,
        }
    }
}

/// One written figure.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureFile {
    /// What it shows.
    pub kind: FigureKind,
    /// Its caption.
    pub title: String,
    /// Where it is.
    pub path: PathBuf,
}

/// What [`generate`] wrote and found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// The log reported on.
    pub log: PathBuf,
    /// The report directory.
    pub out_dir: PathBuf,
    /// The Markdown summary.
    pub summary_path: PathBuf,
    /// Every figure, in the order of the summary.
    pub figures: Vec<FigureFile>,
    /// The numbers of the summary.
    pub stats: RunStats,
}

/// The figures [`generate`] draws for `opts`, in order.
pub fn planned_figures(opts: &ReportOptions) -> Vec<FigureKind> {
    let mut v = Vec::new();
    for &a in &opts.axes {
        v.push(FigureKind::FootPosition(a));
        v.push(FigureKind::FootAcceleration(a));
        v.push(FigureKind::FootForce(a));
    }
    v.extend(
        opts.current_legs
            .iter()
            .map(|&l| FigureKind::MotorCurrents(l)),
    );
    v
}

/// The default report directory for a log: beside it, named after it
/// (`runs/demo-x.mcap` → `runs/demo-x-report/`).
pub fn report_dir_for(log: &Path) -> PathBuf {
    let stem = log
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    log.with_file_name(format!("{stem}-report"))
}

/// Writes the report of `log` into `out_dir` (created if needed): every
/// figure of [`planned_figures`] and [`SUMMARY_FILE`]. A truncated log is
/// reported up to where it could be read, and the summary says so.
pub fn generate(
    log: &Path,
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportSummary, ReportError> {
    opts.validate()?;
    let contents = octopus_telemetry::read_log(log)?;
    generate_from(&contents, log, out_dir, opts)
}

/// [`generate`] for a log already read (`log` names it in the summary).
pub fn generate_from(
    contents: &LogContents,
    log: &Path,
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportSummary, ReportError> {
    opts.validate()?;
    if contents.cycles.is_empty() {
        return Err(ReportError::Empty {
            file: log.to_path_buf(),
        });
    }
    let stats = analyze(contents);
    std::fs::create_dir_all(out_dir).map_err(|source| ReportError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let cycles: Vec<&CycleMsg> = contents
        .cycles
        .iter()
        .filter(|c| {
            opts.time_window_s
                .is_none_or(|(a, b)| c.time_s >= a && c.time_s <= b)
        })
        .collect();
    let events: Vec<&EventMsg> = contents
        .events
        .iter()
        .filter(|e| {
            opts.time_window_s
                .is_none_or(|(a, b)| e.time_s >= a && e.time_s <= b)
        })
        .collect();
    let t: Vec<f64> = cycles.iter().map(|c| c.time_s).collect();
    let period = signal::median_step_s(&t).unwrap_or(0.0);
    let data = Data {
        breaks: t
            .iter()
            .enumerate()
            .map(|(k, &tk)| k > 0 && tk - t[k - 1] > GAP_PERIODS * period)
            .collect(),
        t,
        cycles,
        events,
        has_truth: stats.has_truth,
    };
    let mut figures = Vec::new();
    for kind in planned_figures(opts) {
        let fig = build_figure(&data, kind, opts);
        let path = out_dir.join(kind.file_name());
        let png = plot::render(&fig, opts.width_px, opts.height_px).map_err(|reason| {
            ReportError::Render {
                figure: kind.file_name(),
                reason,
            }
        })?;
        std::fs::write(&path, png).map_err(|source| ReportError::Io {
            path: path.clone(),
            source,
        })?;
        figures.push(FigureFile {
            kind,
            title: fig.title,
            path,
        });
    }
    let summary_path = out_dir.join(SUMMARY_FILE);
    let md = summary::markdown(log, contents, &stats, &figures, opts);
    std::fs::write(&summary_path, md).map_err(|source| ReportError::Io {
        path: summary_path.clone(),
        source,
    })?;
    Ok(ReportSummary {
        log: log.to_path_buf(),
        out_dir: out_dir.to_path_buf(),
        summary_path,
        figures,
        stats,
    })
}

/// A step between records longer than this many periods breaks the curves.
const GAP_PERIODS: f64 = 5.0;

struct Data<'a> {
    cycles: Vec<&'a CycleMsg>,
    /// Records missing before this one: curves break here.
    breaks: Vec<bool>,
    events: Vec<&'a EventMsg>,
    t: Vec<f64>,
    has_truth: bool,
}

impl Data<'_> {
    /// One per-leg (or per-axis) value of every cycle, NaN where absent.
    fn column(&self, f: impl Fn(&CycleMsg) -> &Vec<f64>, i: usize) -> Vec<f64> {
        self.cycles
            .iter()
            .map(|c| f(c).get(i).copied().unwrap_or(f64::NAN))
            .collect()
    }

    /// Detector marks for `leg` placed on the curve `y` (sampled at `self.t`).
    fn markers(&self, leg: u8, y: &[f64], color: plotters::style::RGBColor) -> Vec<Marker> {
        self.events
            .iter()
            .filter(|e| e.leg == leg as u32)
            .filter_map(|e| {
                let kind = match e.kind.as_str() {
                    "touchdown" => MarkerKind::Touchdown,
                    "obstacle" => MarkerKind::Obstacle,
                    _ => return None,
                };
                let k = self.t.partition_point(|t| *t < e.time_s);
                let y = y.get(k.min(y.len().saturating_sub(1))).copied()?;
                Some(Marker {
                    t: e.time_s,
                    y,
                    color,
                    kind,
                })
            })
            .collect()
    }
}

fn foot(a: Axis) -> fn(&CycleMsg) -> &Vec<f64> {
    match a {
        Axis::X => |c| &c.foot_x_m,
        Axis::Y => |c| &c.foot_y_m,
        Axis::Z => |c| &c.foot_z_m,
    }
}

fn force(a: Axis) -> fn(&CycleMsg) -> &Vec<f64> {
    match a {
        Axis::X => |c| &c.force_x_n,
        Axis::Y => |c| &c.force_y_n,
        Axis::Z => |c| &c.force_z_n,
    }
}

fn true_force(a: Axis) -> fn(&CycleMsg) -> &Vec<f64> {
    match a {
        Axis::X => |c| &c.true_force_x_n,
        Axis::Y => |c| &c.true_force_y_n,
        Axis::Z => |c| &c.true_force_z_n,
    }
}

fn caption(kind: FigureKind, what: String) -> String {
    match kind.paper_figure() {
        Some(n) => format!("{what} (paper Fig. {n})"),
        None => what,
    }
}

fn build_figure(d: &Data, kind: FigureKind, opts: &ReportOptions) -> Figure {
    let pts = |y: &[f64]| -> Vec<(f64, f64)> {
        let mut v = Vec::with_capacity(y.len() + 16);
        for (k, (&t, &y)) in d.t.iter().zip(y).enumerate() {
            if d.breaks[k] {
                v.push((t, f64::NAN));
            }
            v.push((t, y));
        }
        v
    };
    let legs_text = opts
        .legs
        .iter()
        .map(u8::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    let mut lines = Vec::new();
    let mut markers = Vec::new();
    let (what, y_desc) = match kind {
        FigureKind::FootPosition(a) | FigureKind::FootAcceleration(a) => {
            for &leg in &opts.legs {
                let i = (leg - 1) as usize;
                let color = LEG_COLORS[i];
                let mut y = d.column(foot(a), i);
                if matches!(kind, FigureKind::FootAcceleration(_)) {
                    y = signal::acceleration(&d.t, &y, opts.accel_smoothing_s);
                }
                markers.extend(d.markers(leg, &y, color));
                lines.push(Line {
                    label: format!("leg {leg}"),
                    color,
                    dashed: false,
                    points: pts(&y),
                });
            }
            if matches!(kind, FigureKind::FootPosition(_)) {
                (
                    format!(
                        "Foot tip {} position, body frame, legs {legs_text}",
                        a.name()
                    ),
                    format!("foot {} (m)", a.name()),
                )
            } else {
                (
                    format!(
                        "Foot tip {} acceleration, body frame, legs {legs_text} ({} ms smoothing)",
                        a.name(),
                        (opts.accel_smoothing_s * 1e3).round()
                    ),
                    format!("acceleration {} (m/s²)", a.name()),
                )
            }
        }
        FigureKind::FootForce(a) => {
            for &leg in &opts.legs {
                let i = (leg - 1) as usize;
                let color = LEG_COLORS[i];
                let y = d.column(force(a), i);
                markers.extend(d.markers(leg, &y, color));
                lines.push(Line {
                    label: format!("leg {leg} estimated"),
                    color,
                    dashed: false,
                    points: pts(&y),
                });
                if d.has_truth {
                    lines.push(Line {
                        label: format!("leg {leg} true (simulator)"),
                        color,
                        dashed: true,
                        points: pts(&d.column(true_force(a), i)),
                    });
                }
            }
            (
                format!(
                    "Foot tip force {} (environment on foot), body frame, legs {legs_text}",
                    a.name()
                ),
                format!("force {} (N)", a.name()),
            )
        }
        FigureKind::MotorCurrents(leg) => {
            let base = (leg as usize - 1) * 3;
            let mut first = Vec::new();
            for (k, &color) in ACTUATOR_COLORS.iter().enumerate() {
                let y = d.column(|c| &c.current_a, base + k);
                if k == 0 {
                    first = y.clone();
                }
                lines.push(Line {
                    label: format!("I{} (actuator {})", k + 1, k + 1),
                    color,
                    dashed: false,
                    points: pts(&y),
                });
            }
            markers.extend(d.markers(leg, &first, plotters::style::RGBColor(0, 0, 0)));
            (
                format!("Motor currents of leg {leg}"),
                "current (A)".to_string(),
            )
        }
    };
    Figure {
        title: caption(kind, what),
        y_desc,
        lines,
        markers,
    }
}
