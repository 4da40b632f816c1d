//! Time-series figures drawn with plotters into an RGB buffer and encoded
//! as PNG. Text uses DejaVu Sans embedded at build time (no system fonts).
//! Offline only: allocates freely.

use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &str = "sans-serif";

/// Colour of each leg's curves (legs 1–6), distinct and print-friendly.
pub const LEG_COLORS: [RGBColor; 6] = [
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(127, 127, 127),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

/// Colours of the three actuators' currents.
pub const ACTUATOR_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
];

/// One curve.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend label.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Dashed (used for simulator truth).
    pub dashed: bool,
    /// (time s, value) points; NaN values break the curve.
    pub points: Vec<(f64, f64)>,
}

/// What an event marker stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerKind {
    /// The detector reported a touchdown.
    Touchdown,
    /// The detector reported an obstacle.
    Obstacle,
}

/// An event mark: a faint vertical line through the plot and a symbol on
/// the curve of the leg it concerns.
#[derive(Debug, Clone, Copy)]
pub struct Marker {
    /// Time (s).
    pub t: f64,
    /// Value of the curve at that time (where the symbol sits).
    pub y: f64,
    /// The leg's colour.
    pub color: RGBColor,
    /// Which event.
    pub kind: MarkerKind,
}

/// A figure: title, axis label, curves and event marks.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Caption.
    pub title: String,
    /// Y axis label with unit.
    pub y_desc: String,
    /// Curves.
    pub lines: Vec<Line>,
    /// Event marks.
    pub markers: Vec<Marker>,
}

fn register_font() -> Result<(), String> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| "embedded DejaVu Sans did not load".to_string());
    });
    result
}

/// Keeps the shape of a dense curve for a plot `buckets` pixels wide: the
/// minimum and maximum of each bucket, in time order (peaks survive).
/// NaN points are kept as breaks.
pub fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    if points.len() <= buckets * 2 || buckets == 0 {
        return points.to_vec();
    }
    let per = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(buckets * 2 + 2);
    for chunk in points.chunks(per) {
        let mut lo: Option<(f64, f64)> = None;
        let mut hi: Option<(f64, f64)> = None;
        let mut gap = false;
        for &p in chunk {
            if !p.1.is_finite() {
                gap = true;
                continue;
            }
            if lo.is_none_or(|l| p.1 < l.1) {
                lo = Some(p);
            }
            if hi.is_none_or(|h| p.1 > h.1) {
                hi = Some(p);
            }
        }
        if gap {
            out.push((chunk[0].0, f64::NAN));
        }
        match (lo, hi) {
            (Some(l), Some(h)) if l.0 <= h.0 => out.extend([l, h]),
            (Some(l), Some(h)) => out.extend([h, l]),
            _ => {}
        }
    }
    out
}

/// Splits a curve at its NaN points.
fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|p| !p.1.is_finite() || !p.0.is_finite())
        .filter(|s| !s.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    (lo <= hi).then_some((lo, hi))
}

/// Pixel rows of the plot area that are not plotting area: caption,
/// margins, the x label area (see [`render`]).
const NON_PLOT_PX: u32 = 20 + 2 * 12 + 42 + 8;
/// Height of one legend entry, and the legend box's padding (px).
const LEGEND_ENTRY_PX: f64 = 20.0;
const LEGEND_PAD_PX: f64 = 24.0;

/// Widens `y0..y1` upwards so that the top `entries` legend rows of a
/// figure `height_px` high lie above every data point: the data keeps the
/// lower part of the plot, the legend (upper right) the headroom.
fn with_legend_room(y0: f64, y1: f64, entries: usize, height_px: u32) -> (f64, f64) {
    let plot_px = f64::from(height_px.saturating_sub(NON_PLOT_PX).max(100));
    let legend_px = LEGEND_ENTRY_PX * entries as f64 + LEGEND_PAD_PX;
    let frac = (legend_px / plot_px).min(0.6);
    (y0, y1 + (y1 - y0) * frac / (1.0 - frac))
}

/// Tick labels with as many decimals as the tick spacing needs (about
/// ten ticks over `lo..hi`), no more: 0.2 not 0.200000, 1200 not 1200.0.
fn tick_formatter(lo: f64, hi: f64) -> impl Fn(f64) -> String {
    let step = ((hi - lo) / 10.0).abs();
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    } else {
        0
    };
    move |v| {
        let t = format!("{v:.decimals$}");
        // No "-0".
        if t.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            t.trim_start_matches('-').to_string()
        } else {
            t
        }
    }
}

/// Draws `fig` at `width` × `height` and returns the PNG bytes.
pub fn render(fig: &Figure, width: u32, height: u32) -> Result<Vec<u8>, String> {
    register_font()?;
    let buckets = width as usize;
    type Segments = Vec<Vec<(f64, f64)>>;
    let lines: Vec<(&Line, Segments)> = fig
        .lines
        .iter()
        .map(|l| (l, segments(&decimate(&l.points, buckets))))
        .collect();
    let all = || lines.iter().flat_map(|(_, s)| s.iter().flatten());
    let (x0, x1) = range(all().map(|p| p.0)).unwrap_or((0.0, 1.0));
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0, x0 + 1.0) };
    let (y0, y1) = range(all().map(|p| p.1)).unwrap_or((-1.0, 1.0));
    let pad = if y1 > y0 {
        0.06 * (y1 - y0)
    } else {
        y0.abs().max(1.0) * 0.1
    };
    let (y0, y1) = (y0 - pad, y1 + pad);
    // Room above the data for the legend, so that it never covers a curve.
    let entries = fig.lines.len()
        + [MarkerKind::Touchdown, MarkerKind::Obstacle]
            .iter()
            .filter(|k| fig.markers.iter().any(|m| m.kind == **k && m.y.is_finite()))
            .count();
    let (y0, y1) = with_legend_room(y0, y1, entries, height);
    let (fx, fy) = (tick_formatter(x0, x1), tick_formatter(y0, y1));
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&fig.title, (FONT, 20))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(72)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(fig.y_desc.as_str())
            .label_style((FONT, 14))
            .x_labels(10)
            .y_labels(8)
            .x_label_formatter(&|v| fx(*v))
            .y_label_formatter(&|v| fy(*v))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| e.to_string())?;
        for m in &fig.markers {
            let c = m.color.mix(0.25);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(m.t, y0), (m.t, y1)],
                    c.stroke_width(1),
                )))
                .map_err(|e| e.to_string())?;
        }
        for (l, segs) in &lines {
            for (k, seg) in segs.iter().enumerate() {
                let color = l.color;
                let anno = if l.dashed {
                    chart
                        .draw_series(DashedLineSeries::new(
                            seg.iter().copied(),
                            6,
                            4,
                            color.stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?
                } else {
                    // One pixel wide on purpose: plotters joins wider strokes
                    // with mitres, and the sharp reversals of a min/max
                    // decimated curve then shoot far outside the plot.
                    chart
                        .draw_series(LineSeries::new(seg.iter().copied(), color.stroke_width(1)))
                        .map_err(|e| e.to_string())?
                };
                if k == 0 {
                    let dashed = l.dashed;
                    anno.label(l.label.as_str()).legend(move |(x, y)| {
                        if dashed {
                            PathElement::new(vec![(x, y), (x + 8, y)], color.stroke_width(1))
                        } else {
                            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                        }
                    });
                }
            }
        }
        let kinds = [MarkerKind::Touchdown, MarkerKind::Obstacle];
        for kind in kinds {
            let ms: Vec<&Marker> = fig
                .markers
                .iter()
                .filter(|m| m.kind == kind && m.y.is_finite())
                .collect();
            if ms.is_empty() {
                continue;
            }
            let anno =
                match kind {
                    MarkerKind::Touchdown => chart
                        .draw_series(
                            ms.iter()
                                .map(|m| Circle::new((m.t, m.y), 5, m.color.filled()).into_dyn()),
                        )
                        .map_err(|e| e.to_string())?,
                    MarkerKind::Obstacle => chart
                        .draw_series(ms.iter().map(|m| {
                            TriangleMarker::new((m.t, m.y), 8, m.color.filled()).into_dyn()
                        }))
                        .map_err(|e| e.to_string())?,
                };
            match kind {
                MarkerKind::Touchdown => anno
                    .label("touchdown detected")
                    .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.filled())),
                MarkerKind::Obstacle => anno
                    .label("obstacle detected")
                    .legend(|(x, y)| TriangleMarker::new((x + 10, y), 7, BLACK.filled())),
            };
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    octopus_estimation::report::encode_png(&rgb, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The legend's rows (upper right, from the top of the plotting area)
    /// end above the highest data point: the mapping of the widened range
    /// onto the plot's pixels puts y1 below the legend box.
    #[test]
    fn the_legend_gets_room_above_the_data() {
        for (entries, height) in [(1, 600), (5, 600), (8, 400), (3, 1200)] {
            let (y0, y1) = (-20.0, 1500.0);
            let (a, b) = with_legend_room(y0, y1, entries, height);
            assert_eq!(a, y0);
            let plot_px = f64::from(height - NON_PLOT_PX);
            // Row of the data's top, counted from the plotting area's top.
            let top_row = (b - y1) / (b - a) * plot_px;
            let legend_bottom = LEGEND_ENTRY_PX * entries as f64 + LEGEND_PAD_PX;
            assert!(
                top_row >= legend_bottom - 0.5,
                "{entries} entries, {height} px: data top at row {top_row}, legend to {legend_bottom}"
            );
        }
    }

    #[test]
    fn tick_labels_have_the_decimals_their_spacing_needs() {
        let f = tick_formatter(0.0, 2000.0);
        assert_eq!(f(1200.0), "1200");
        let f = tick_formatter(0.0, 2.5);
        assert_eq!(f(0.2), "0.2");
        assert_eq!(f(1.0), "1.0");
        let f = tick_formatter(-0.9, -0.8);
        assert_eq!(f(-0.85), "-0.85");
        assert_eq!(tick_formatter(-1.0, 1.0)(-0.0001), "0.0");
    }

    #[test]
    fn decimation_keeps_peaks_and_time_order() {
        let mut pts: Vec<(f64, f64)> = (0..10_000).map(|i| (i as f64, 0.0)).collect();
        pts[4321].1 = 7.0;
        pts[8000].1 = -3.0;
        let d = decimate(&pts, 100);
        assert!(d.len() <= 202, "{}", d.len());
        assert!(d.contains(&(4321.0, 7.0)));
        assert!(d.contains(&(8000.0, -3.0)));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
    }

    #[test]
    fn nan_breaks_a_curve_into_segments() {
        let pts = [(0.0, 1.0), (1.0, 2.0), (2.0, f64::NAN), (3.0, 1.0)];
        let s = segments(&pts);
        assert_eq!(s.len(), 2);
        assert_eq!(s[1], vec![(3.0, 1.0)]);
    }

    #[test]
    fn a_figure_renders_to_a_png_of_the_requested_size_with_ink() {
        let fig = Figure {
            title: "test".into(),
            y_desc: "y (m)".into(),
            lines: vec![Line {
                label: "leg 5".into(),
                color: LEG_COLORS[4],
                dashed: false,
                points: (0..2000)
                    .map(|i| (i as f64 * 1e-3, (i as f64 * 0.01).sin()))
                    .collect(),
            }],
            markers: vec![Marker {
                t: 1.0,
                y: (100.0f64).sin(),
                color: LEG_COLORS[4],
                kind: MarkerKind::Touchdown,
            }],
        };
        let png = render(&fig, 640, 360).unwrap();
        let mut r = png::Decoder::new(png.as_slice()).read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (640, 360));
        // The leg-5 red appears (the curve was drawn).
        let red = buf[..info.buffer_size()]
            .chunks(3)
            .filter(|p| p == &[214, 39, 40])
            .count();
        assert!(red > 500, "red pixels {red}");
    }

    #[test]
    fn sharp_spikes_stay_inside_the_plot_area() {
        // A dense curve with isolated one-sample spikes: after min/max
        // decimation the path reverses sharply, which wide mitred strokes
        // once drew far past the plot, into the caption and margins.
        let points = (0..30_000)
            .map(|i| {
                let y = if i % 5000 == 2500 {
                    -8.0
                } else {
                    (i as f64 * 1e-3).sin() * 0.3
                };
                (i as f64 * 1e-3, y)
            })
            .collect();
        let fig = Figure {
            title: "spikes".into(),
            y_desc: "current (A)".into(),
            lines: vec![Line {
                label: "I3".into(),
                color: LEG_COLORS[4],
                dashed: false,
                points,
            }],
            markers: vec![],
        };
        let png = render(&fig, 800, 400).unwrap();
        let mut r = png::Decoder::new(png.as_slice()).read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        let row = |y: usize| &buf[y * 800 * 3..(y + 1) * 800 * 3];
        let red_in = |rows: std::ops::Range<usize>| {
            rows.map(|y| row(y).chunks(3).filter(|p| p == &[214, 39, 40]).count())
                .sum::<usize>()
        };
        assert!(red_in(0..info.height as usize) > 300, "the curve is drawn");
        // The top margin and caption strip, and the bottom margin, stay clean.
        assert_eq!(red_in(0..30), 0, "curve pixels above the plot");
        assert_eq!(red_in(392..400), 0, "curve pixels below the plot");
    }
}
