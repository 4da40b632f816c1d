//! `octoctl report LOG.mcap --out DIR`: the paper's figures and a summary
//! of a run log (no daemon needed).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use octopus_report::{ReportOptions, parse_axes, parse_legs};

/// Arguments of `octoctl report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The MCAP log.
    log: PathBuf,
    /// Report directory (default: beside the log, `<log name>-report/`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Legs whose feet are plotted, e.g. 4,5,6.
    #[arg(long, default_value = "4,5,6")]
    legs: String,
    /// Body axes plotted, e.g. y,z.
    #[arg(long, default_value = "y,z")]
    axes: String,
    /// Legs whose motor currents are plotted.
    #[arg(long, default_value = "5")]
    currents: String,
    /// Image size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "1200x600")]
    size: String,
    /// Only plot this time window of the log, in seconds of log time:
    /// START..END (e.g. 10..25; either side may be left out: 10.. or ..25).
    /// The summary's numbers still cover the whole log.
    #[arg(long, value_name = "START..END")]
    window: Option<String>,
    /// Render a load-experiment CSV (applied_n, estimated_n; paper Fig. 10)
    /// into the report directory instead of a log.
    #[arg(long)]
    load_csv: bool,
}

/// Parses `START..END` (seconds; an empty side is the log's start or end).
fn parse_window(w: &str) -> Result<(f64, f64)> {
    let bad = || {
        anyhow::anyhow!("--window {w:?}: expected START..END in seconds, e.g. 10..25, 10.. or ..25")
    };
    let (a, b) = w.split_once("..").ok_or_else(bad)?;
    let side = |t: &str, empty: f64| -> Result<f64> {
        let t = t.trim();
        if t.is_empty() {
            return Ok(empty);
        }
        t.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(bad)
    };
    let (a, b) = (side(a, 0.0)?, side(b, f64::MAX)?);
    if a >= b || a < 0.0 {
        anyhow::bail!("--window {w:?}: START must be >= 0 and less than END");
    }
    Ok((a, b))
}

/// Writes the report and says where it is (one JSON object with `json`).
pub fn run(args: &ReportArgs, json: bool, out: &mut impl Write) -> Result<()> {
    let (w, h) = args
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--size {:?}: expected WIDTHxHEIGHT, e.g. 1200x600",
                args.size
            )
        })?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| octopus_report::report_dir_for(&args.log));
    let window = args.window.as_deref().map(parse_window).transpose()?;
    if args.load_csv {
        let files = octopus_report::load::load_experiment_from_csv(&args.log, &dir, w, h)?;
        if json {
            let v = serde_json::json!({
                "load_steps": files.steps,
                "png": files.png,
                "csv": files.csv,
            });
            writeln!(out, "{v}")?;
            return Ok(());
        }
        writeln!(
            out,
            "estimation experiment ({} load steps): {} (data {})",
            files.steps,
            files.png.display(),
            files.csv.display()
        )?;
        return Ok(());
    }
    let opts = ReportOptions {
        legs: parse_legs(&args.legs)?,
        axes: parse_axes(&args.axes)?,
        current_legs: parse_legs(&args.currents)?,
        width_px: w,
        height_px: h,
        time_window_s: window,
        ..ReportOptions::default()
    };
    let rep = octopus_report::generate(&args.log, &dir, &opts)?;
    if json {
        let v = serde_json::json!({
            "summary": rep.summary_path,
            "out_dir": rep.out_dir,
            "figures": rep.figures.iter().map(|f| &f.path).collect::<Vec<_>>(),
            "cycles": rep.stats.cycles,
            "duration_s": rep.stats.duration_s,
            "window_s": window,
            "truncated": rep.stats.truncated.as_ref().map(|t| t.to_string()),
        });
        writeln!(out, "{v}")?;
        return Ok(());
    }
    writeln!(
        out,
        "report: {} ({} figures, {} cycles, {:.1} s)",
        rep.summary_path.display(),
        rep.figures.len(),
        rep.stats.cycles,
        rep.stats.duration_s
    )?;
    if let Some(t) = &rep.stats.truncated {
        writeln!(
            out,
            "warning: the log is truncated ({t}); the report covers what it holds"
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_parse_and_bad_ones_say_the_form() {
        assert_eq!(parse_window("10..25").unwrap(), (10.0, 25.0));
        assert_eq!(parse_window("2.5..").unwrap(), (2.5, f64::MAX));
        assert_eq!(parse_window("..8").unwrap(), (0.0, 8.0));
        for bad in ["10", "25..10", "a..b", "-1..3", "NaN..3", "3..3"] {
            let e = parse_window(bad).unwrap_err().to_string();
            assert!(e.contains("--window") && e.contains("START"), "{bad}: {e}");
        }
    }
}
