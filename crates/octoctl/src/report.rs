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
    /// Render a load-experiment CSV (applied_n, estimated_n; paper Fig. 10)
    /// into the report directory instead of a log.
    #[arg(long)]
    load_csv: bool,
}

/// Writes the report and says where it is.
pub fn run(args: &ReportArgs, out: &mut impl Write) -> Result<()> {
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
    if args.load_csv {
        let files = octopus_report::load::load_experiment_from_csv(&args.log, &dir, w, h)?;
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
        ..ReportOptions::default()
    };
    let rep = octopus_report::generate(&args.log, &dir, &opts)?;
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
