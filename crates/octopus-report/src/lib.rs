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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use octopus_telemetry::{CycleMsg, EventMsg, LogContents, LogItem, LogReader};

pub use analysis::{
    AttitudeErrorStats, ErrorStats, FaultSpan, Latency, LegStats, LoopStats, MATCH_WINDOW_S,
    MODE_ENABLED, ONSET_SETTLE_S, RunStats, analyze, fault_name, mode_name, phase_name,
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
///
/// The log is streamed ([`LogReader`]): of each cycle only what the summary
/// and the figures need is kept, in compact columns (the exact medians and
/// percentiles' inputs and one `f64` per plotted curve), so memory grows by
/// a few hundred bytes per cycle, not by the 3.7 KB of a decoded cycle.
pub fn generate(
    log: &Path,
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportSummary, ReportError> {
    opts.validate()?;
    let mut reader = LogReader::open(log)?;
    let mut collector = Collector::new(opts);
    for item in reader.by_ref() {
        match item {
            LogItem::Cycle(c) => collector.push_cycle(&c),
            LogItem::Event(e) => collector.push_event(e),
        }
    }
    let metadata = reader.metadata().clone();
    let truncated = reader.finish()?;
    collector.write(log, &metadata, truncated, out_dir)
}

/// [`generate`] for a log already read (`log` names it in the summary).
pub fn generate_from(
    contents: &LogContents,
    log: &Path,
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportSummary, ReportError> {
    opts.validate()?;
    let mut collector = Collector::new(opts);
    for c in &contents.cycles {
        collector.push_cycle(c);
    }
    for e in &contents.events {
        collector.push_event(e.clone());
    }
    collector.write(log, &contents.metadata, contents.truncated.clone(), out_dir)
}

/// A step between records longer than this many periods breaks the curves.
const GAP_PERIODS: f64 = 5.0;

/// A plotted per-leg quantity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Quantity {
    /// Measured foot position on an axis (m).
    Foot(Axis),
    /// Estimated foot force on an axis (N).
    Force(Axis),
    /// True foot force on an axis (N).
    TrueForce(Axis),
    /// Motor current of an actuator (A); the index is the actuator's,
    /// 0–17, not a leg's.
    Current,
}

impl Quantity {
    fn of(self, c: &CycleMsg) -> &Vec<f64> {
        match self {
            Quantity::Foot(Axis::X) => &c.foot_x_m,
            Quantity::Foot(Axis::Y) => &c.foot_y_m,
            Quantity::Foot(Axis::Z) => &c.foot_z_m,
            Quantity::Force(Axis::X) => &c.force_x_n,
            Quantity::Force(Axis::Y) => &c.force_y_n,
            Quantity::Force(Axis::Z) => &c.force_z_n,
            Quantity::TrueForce(Axis::X) => &c.true_force_x_n,
            Quantity::TrueForce(Axis::Y) => &c.true_force_y_n,
            Quantity::TrueForce(Axis::Z) => &c.true_force_z_n,
            Quantity::Current => &c.current_a,
        }
    }
}

/// What a report keeps of a log while it streams by: the summary's
/// [`analysis::Analyzer`], the events, and, for the cycles in the plotted
/// time window, the time stamp and one `f64` column per plotted curve
/// (22 columns, 176 bytes per cycle, with the default options; a column
/// that is NaN throughout, as the true forces of a log without simulator
/// truth, is never allocated).
///
/// The columns stay at full rate and in `f64`: the acceleration figures
/// smooth and differentiate every sample, and [`plot::render`] decimates
/// each curve to the image width only once its length (which sets the
/// buckets) is known, so the figures come out exactly as from the whole
/// decoded log.
struct Collector<'o> {
    opts: &'o ReportOptions,
    analyzer: analysis::Analyzer,
    events: Vec<EventMsg>,
    /// Time stamps of the plotted cycles (s).
    t: Vec<f64>,
    /// The plotted columns, by quantity and leg or actuator index.
    columns: BTreeMap<(Quantity, usize), Vec<f64>>,
}

impl<'o> Collector<'o> {
    fn new(opts: &'o ReportOptions) -> Self {
        let mut columns = BTreeMap::new();
        for &a in &opts.axes {
            for &leg in &opts.legs {
                let i = (leg - 1) as usize;
                for q in [
                    Quantity::Foot(a),
                    Quantity::Force(a),
                    Quantity::TrueForce(a),
                ] {
                    columns.insert((q, i), Vec::new());
                }
            }
        }
        for &leg in &opts.current_legs {
            for k in 0..3 {
                columns.insert((Quantity::Current, (leg as usize - 1) * 3 + k), Vec::new());
            }
        }
        Collector {
            opts,
            analyzer: analysis::Analyzer::default(),
            events: Vec::new(),
            t: Vec::new(),
            columns,
        }
    }

    fn in_window(&self, t_s: f64) -> bool {
        self.opts
            .time_window_s
            .is_none_or(|(a, b)| t_s >= a && t_s <= b)
    }

    fn push_cycle(&mut self, c: &CycleMsg) {
        self.analyzer.push(c);
        if !self.in_window(c.time_s) {
            return;
        }
        for (&(q, i), col) in &mut self.columns {
            let v = q.of(c).get(i).copied().unwrap_or(f64::NAN);
            // A column that has been all NaN so far stays unallocated: the
            // true forces of a robot's log (no simulator) cost nothing.
            if col.is_empty() {
                if v.is_nan() {
                    continue;
                }
                col.resize(self.t.len(), f64::NAN);
            }
            col.push(v);
        }
        self.t.push(c.time_s);
    }

    fn push_event(&mut self, e: EventMsg) {
        self.events.push(e);
    }

    /// Analyses what was collected and writes the figures and the summary.
    fn write(
        self,
        log: &Path,
        metadata: &BTreeMap<String, String>,
        truncated: Option<String>,
        out_dir: &Path,
    ) -> Result<ReportSummary, ReportError> {
        let opts = self.opts;
        if self.analyzer.cycles() == 0 {
            return Err(ReportError::Empty {
                file: log.to_path_buf(),
            });
        }
        let stats = self.analyzer.finish(&self.events, truncated);
        std::fs::create_dir_all(out_dir).map_err(|source| ReportError::Io {
            path: out_dir.to_path_buf(),
            source,
        })?;
        let events: Vec<&EventMsg> = self
            .events
            .iter()
            .filter(|e| {
                opts.time_window_s
                    .is_none_or(|(a, b)| e.time_s >= a && e.time_s <= b)
            })
            .collect();
        let t = self.t;
        let mut columns = self.columns;
        for col in columns.values_mut() {
            col.resize(t.len(), f64::NAN);
        }
        let period = signal::median_step_s(&t).unwrap_or(0.0);
        let data = Data {
            breaks: t
                .iter()
                .enumerate()
                .map(|(k, &tk)| k > 0 && tk - t[k - 1] > GAP_PERIODS * period)
                .collect(),
            t,
            columns,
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
        let md = summary::markdown(log, metadata, &self.events, &stats, &figures, opts);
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
}

struct Data<'a> {
    /// Records missing before this one: curves break here.
    breaks: Vec<bool>,
    events: Vec<&'a EventMsg>,
    t: Vec<f64>,
    columns: BTreeMap<(Quantity, usize), Vec<f64>>,
    has_truth: bool,
}

impl Data<'_> {
    /// One per-leg (or per-actuator) value of every plotted cycle, NaN
    /// where absent.
    fn column(&self, q: Quantity, i: usize) -> &[f64] {
        self.columns
            .get(&(q, i))
            .map(Vec::as_slice)
            .expect("Collector::new makes a column for every plotted curve")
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
                let y = d.column(Quantity::Foot(a), i);
                let acc;
                let y = if matches!(kind, FigureKind::FootAcceleration(_)) {
                    acc = signal::acceleration(&d.t, y, opts.accel_smoothing_s);
                    &acc[..]
                } else {
                    y
                };
                markers.extend(d.markers(leg, y, color));
                lines.push(Line {
                    label: format!("leg {leg}"),
                    color,
                    dashed: false,
                    points: pts(y),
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
                let y = d.column(Quantity::Force(a), i);
                markers.extend(d.markers(leg, y, color));
                lines.push(Line {
                    label: format!("leg {leg} estimated"),
                    color,
                    dashed: false,
                    points: pts(y),
                });
                if d.has_truth {
                    lines.push(Line {
                        label: format!("leg {leg} true (simulator)"),
                        color,
                        dashed: true,
                        points: pts(d.column(Quantity::TrueForce(a), i)),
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
            for (k, &color) in ACTUATOR_COLORS.iter().enumerate() {
                let y = d.column(Quantity::Current, base + k);
                lines.push(Line {
                    label: format!("I{} (actuator {})", k + 1, k + 1),
                    color,
                    dashed: false,
                    points: pts(y),
                });
            }
            let first = d.column(Quantity::Current, base);
            markers.extend(d.markers(leg, first, plotters::style::RGBColor(0, 0, 0)));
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
