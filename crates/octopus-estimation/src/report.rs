//! Experiment 5.1 report (the paper's Fig. 10): estimated against applied
//! foot force per load step, as CSV text and a PNG image, both in memory.
//!
//! Offline only (feature `report`, on by default): it allocates freely and
//! is never called from the control cycle. The caller writes the bytes out.
//! Text is drawn with DejaVu Sans embedded at build time, so no system font
//! is needed.

use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// One series of load steps, e.g. one leg.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadSeries {
    /// Legend label, e.g. `leg 5 (RM)`.
    pub label: String,
    /// (applied, estimated) force along the load, per step (N).
    pub steps: Vec<(f64, f64)>,
}

/// The rendered report.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadReport {
    /// `series,step,applied_n,estimated_n,error_n,tolerance_n` rows.
    pub csv: String,
    /// PNG image of estimated vs applied, with the ideal line and the
    /// acceptance band.
    pub png: Vec<u8>,
}

/// Why a report could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReportError {
    /// Nothing to plot.
    #[error("no load steps to report")]
    Empty,
    /// A value is NaN or infinite.
    #[error("series {series:?} step {step}: force is not finite")]
    NonFinite {
        /// Series label.
        series: String,
        /// Step index.
        step: usize,
    },
    /// Drawing or encoding failed.
    #[error("cannot render the plot: {0}")]
    Render(String),
}

/// The acceptance band the issue sets for experiment 5.1: 5 % of the applied
/// load plus 20 N.
pub fn load_tolerance_n(applied_n: f64) -> f64 {
    0.05 * applied_n.abs() + 20.0
}

const FONT: &str = "sans-serif";

fn register_font() -> Result<(), ReportError> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| ReportError::Render("embedded DejaVu Sans did not load".into()));
    });
    result
}

/// Builds the CSV and the PNG (`width` × `height` pixels) for `series`.
pub fn load_report(
    title: &str,
    series: &[LoadSeries],
    width: u32,
    height: u32,
) -> Result<LoadReport, ReportError> {
    if series.iter().all(|s| s.steps.is_empty()) {
        return Err(ReportError::Empty);
    }
    for s in series {
        if let Some(step) = s
            .steps
            .iter()
            .position(|(a, e)| !a.is_finite() || !e.is_finite())
        {
            return Err(ReportError::NonFinite {
                series: s.label.clone(),
                step,
            });
        }
    }
    let mut csv = String::from("series,step,applied_n,estimated_n,error_n,tolerance_n\n");
    for s in series {
        for (i, (a, e)) in s.steps.iter().enumerate() {
            csv.push_str(&format!(
                "{},{i},{a:.3},{e:.3},{:.3},{:.3}\n",
                s.label.replace(',', ";"),
                e - a,
                load_tolerance_n(*a)
            ));
        }
    }
    register_font()?;
    let png = render(title, series, width, height).map_err(ReportError::Render)?;
    Ok(LoadReport { csv, png })
}

fn render(title: &str, series: &[LoadSeries], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let all = series.iter().flat_map(|s| s.steps.iter());
    let hi = all
        .clone()
        .flat_map(|(a, e)| [*a, *e])
        .fold(1.0f64, f64::max)
        * 1.1;
    let lo = all.flat_map(|(a, e)| [*a, *e]).fold(0.0f64, f64::min) * 1.1;
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, lo..hi)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("applied load (N)")
            .y_desc("estimated force (N)")
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| e.to_string())?;
        // Ideal line and the 5 % + 20 N band.
        let band = 200;
        let xs: Vec<f64> = (0..=band)
            .map(|i| lo + (hi - lo) * i as f64 / band as f64)
            .collect();
        let grey = RGBColor(150, 150, 150);
        chart
            .draw_series(LineSeries::new(
                xs.iter().map(|&x| (x, x)),
                grey.stroke_width(1),
            ))
            .map_err(|e| e.to_string())?
            .label("ideal")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
        let light = RGBColor(200, 200, 200);
        for sign in [1.0, -1.0] {
            let band = chart
                .draw_series(LineSeries::new(
                    xs.iter().map(|&x| (x, x + sign * load_tolerance_n(x))),
                    light.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
            if sign > 0.0 {
                band.label("ideal ± (5 % + 20 N)")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], light));
            }
        }
        for (i, s) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    s.steps.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                });
            chart
                .draw_series(s.steps.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    encode_png(&rgb, width, height)
}

/// Encodes an 8-bit RGB buffer (as plotters' bitmap backend draws it) as PNG.
/// Shared with the run reports, so every plot of the project is written alike.
pub fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let mut png = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // Fast is png 0.17's default; said here so both callers get it alike.
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        w.write_image_data(rgb).map_err(|e| e.to_string())?;
    }
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series() -> Vec<LoadSeries> {
        vec![LoadSeries {
            label: "leg 5 (RM)".into(),
            steps: (0..7)
                .map(|i| (100.0 * i as f64, 100.0 * i as f64 * 0.97 + 3.0))
                .collect(),
        }]
    }

    #[test]
    fn csv_has_one_row_per_step_with_errors_and_tolerances() {
        let r = load_report("Experiment 5.1", &series(), 640, 480).unwrap();
        let rows: Vec<&str> = r.csv.lines().collect();
        assert_eq!(rows.len(), 8);
        assert_eq!(
            rows[0],
            "series,step,applied_n,estimated_n,error_n,tolerance_n"
        );
        // 600 N applied, 585 estimated: error −15, tolerance 0.05·600 + 20 = 50.
        assert_eq!(rows[7], "leg 5 (RM),6,600.000,585.000,-15.000,50.000");
    }

    #[test]
    fn png_decodes_to_the_requested_size_and_has_drawn_text_and_lines() {
        let r = load_report("Experiment 5.1", &series(), 640, 480).unwrap();
        let dec = png::Decoder::new(r.png.as_slice());
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (640, 480));
        let pixels = &buf[..info.buffer_size()];
        // Not a blank canvas: a fair share of non-white pixels (axes, labels,
        // lines), and some in the caption strip (the title text rendered).
        let non_white = pixels.chunks(3).filter(|p| p != &[255, 255, 255]).count();
        assert!(non_white > 2000, "{non_white}");
        let caption = pixels[..640 * 3 * 30]
            .chunks(3)
            .filter(|p| p != &[255, 255, 255])
            .count();
        assert!(caption > 100, "caption pixels {caption}");
    }

    #[test]
    fn empty_and_non_finite_inputs_are_refused() {
        assert_eq!(load_report("x", &[], 100, 100), Err(ReportError::Empty));
        let mut s = series();
        s[0].steps[3].1 = f64::NAN;
        let e = load_report("x", &s, 100, 100).unwrap_err();
        assert_eq!(
            e.to_string(),
            "series \"leg 5 (RM)\" step 3: force is not finite"
        );
    }
}
