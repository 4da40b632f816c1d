//! The estimation experiment (paper section 5.1, Fig. 10): estimated against
//! applied foot force per load step. The drawing is the estimation crate's
//! own ([`octopus_estimation::report::load_report`], same embedded font and
//! acceptance band); this module only reads the CSV and writes the files.

use std::path::{Path, PathBuf};

use octopus_estimation::report::{LoadSeries, load_report};

use crate::ReportError;

/// File name of the rendered figure.
pub const LOAD_PNG: &str = "estimation-experiment.png";
/// File name of the CSV written beside it (with errors and tolerances).
pub const LOAD_CSV: &str = "estimation-experiment.csv";

/// The files written for a load experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadFiles {
    /// The PNG (estimated vs applied, ideal line, 5 % + 20 N band).
    pub png: PathBuf,
    /// The CSV `series,step,applied_n,estimated_n,error_n,tolerance_n`.
    pub csv: PathBuf,
    /// Load steps rendered.
    pub steps: usize,
}

/// Renders `series` into `out_dir` (created if needed).
pub fn write_load_experiment(
    title: &str,
    series: &[LoadSeries],
    out_dir: &Path,
    width_px: u32,
    height_px: u32,
) -> Result<LoadFiles, ReportError> {
    let rep = load_report(title, series, width_px, height_px).map_err(|source| {
        ReportError::LoadReport {
            file: out_dir.join(LOAD_PNG),
            source,
        }
    })?;
    std::fs::create_dir_all(out_dir).map_err(|source| ReportError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let png = out_dir.join(LOAD_PNG);
    let csv = out_dir.join(LOAD_CSV);
    for (p, bytes) in [(&png, rep.png.as_slice()), (&csv, rep.csv.as_bytes())] {
        std::fs::write(p, bytes).map_err(|source| ReportError::Io {
            path: p.clone(),
            source,
        })?;
    }
    Ok(LoadFiles {
        png,
        csv,
        steps: series.iter().map(|s| s.steps.len()).sum(),
    })
}

/// Reads a load-experiment CSV: a header naming `applied_n` and
/// `estimated_n` columns, and optionally `series` (one curve per distinct
/// label, in order of appearance). The estimation crate's own CSV qualifies.
pub fn read_load_csv(path: &Path) -> Result<Vec<LoadSeries>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let err = |line: usize, reason: String| ReportError::Csv {
        file: path.to_path_buf(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(err(
            1,
            "empty file (expected a header with applied_n,estimated_n)".into(),
        ));
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| cols.iter().position(|c| *c == name);
    let (Some(ia), Some(ie)) = (find("applied_n"), find("estimated_n")) else {
        return Err(err(
            1,
            format!("header {header:?} lacks an applied_n or estimated_n column"),
        ));
    };
    let is = find("series");
    let mut out: Vec<LoadSeries> = Vec::new();
    for (n, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize, what: &str| -> Result<f64, ReportError> {
            let s = f
                .get(i)
                .ok_or_else(|| err(n + 1, format!("missing the {what} column")))?;
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(n + 1, format!("{what} {s:?} is not a finite number")))
        };
        let (a, e) = (num(ia, "applied_n")?, num(ie, "estimated_n")?);
        let label = is.and_then(|i| f.get(i)).copied().unwrap_or("load");
        match out.iter_mut().find(|s| s.label == label) {
            Some(s) => s.steps.push((a, e)),
            None => out.push(LoadSeries {
                label: label.to_string(),
                steps: vec![(a, e)],
            }),
        }
    }
    if out.is_empty() {
        return Err(err(2, "no load steps after the header".into()));
    }
    Ok(out)
}

/// Renders a load-experiment CSV into `out_dir` (Fig. 10 style).
pub fn load_experiment_from_csv(
    csv: &Path,
    out_dir: &Path,
    width_px: u32,
    height_px: u32,
) -> Result<LoadFiles, ReportError> {
    let series = read_load_csv(csv)?;
    write_load_experiment(
        "Estimated external force against applied load (paper Fig. 10)",
        &series,
        out_dir,
        width_px,
        height_px,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("octopus-report-load-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_csv_round_trips_through_the_estimation_renderer() {
        let d = dir("rt");
        let csv = d.join("in.csv");
        std::fs::write(
            &csv,
            "series,step,applied_n,estimated_n\nleg 3,0,0,2\nleg 3,1,100,96\nleg 5,0,0,-1\nleg 5,1,200,205\n",
        )
        .unwrap();
        let series = read_load_csv(&csv).unwrap();
        assert_eq!(series.len(), 2);
        assert_eq!(series[1].label, "leg 5");
        assert_eq!(series[1].steps, vec![(0.0, -1.0), (200.0, 205.0)]);
        let files = load_experiment_from_csv(&csv, &d.join("out"), 640, 480).unwrap();
        assert_eq!(files.steps, 4);
        let mut r = png::Decoder::new(std::fs::File::open(&files.png).unwrap())
            .read_info()
            .unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (640, 480));
        // The written CSV is the estimation crate's: 200 N applied, 205
        // estimated → error 5, tolerance 0.05·200 + 20 = 30.
        let out = std::fs::read_to_string(&files.csv).unwrap();
        assert!(
            out.contains("leg 5,1,200.000,205.000,5.000,30.000"),
            "{out}"
        );
        // And it reads back to the same series.
        assert_eq!(read_load_csv(&files.csv).unwrap(), series);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn malformed_csvs_name_the_file_line_and_problem() {
        let d = dir("bad");
        let csv = d.join("bad.csv");
        std::fs::write(&csv, "applied,estimated\n1,2\n").unwrap();
        let e = read_load_csv(&csv).unwrap_err().to_string();
        assert!(
            e.contains("bad.csv: line 1") && e.contains("applied_n"),
            "{e}"
        );
        std::fs::write(&csv, "applied_n,estimated_n\n1,2\n3,abc\n").unwrap();
        let e = read_load_csv(&csv).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("\"abc\""), "{e}");
        std::fs::write(&csv, "applied_n,estimated_n\n").unwrap();
        assert!(
            read_load_csv(&csv)
                .unwrap_err()
                .to_string()
                .contains("no load steps")
        );
        std::fs::remove_dir_all(&d).ok();
    }
}
