//! `octoctl export LOG.mcap --out FILE.csv`: every cycle as one CSV row.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

/// Arguments of `octoctl export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The MCAP log.
    log: PathBuf,
    /// CSV file to write (default: the log's name with .csv).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Writes the CSV and says where.
pub fn run(args: &ExportArgs, out: &mut impl Write) -> Result<()> {
    let log = octopus_telemetry::read_log(&args.log)?;
    let path = args
        .out
        .clone()
        .unwrap_or_else(|| args.log.with_extension("csv"));
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?,
    );
    let mut header = vec![
        "cycle".to_string(),
        "time_s".to_string(),
        "mode".to_string(),
        "fault".to_string(),
        "dropped".to_string(),
        "wake_latency_us".to_string(),
        "compute_us".to_string(),
    ];
    for ax in 0..18 {
        let (l, a) = (ax / 3 + 1, ax % 3 + 1);
        for q in ["target_m", "position_m", "velocity_m_s", "current_a"] {
            header.push(format!("l{l}a{a}_{q}"));
        }
    }
    for leg in 1..=6 {
        for q in [
            "foot_x_m",
            "foot_y_m",
            "foot_z_m",
            "force_x_n",
            "force_y_n",
            "force_z_n",
            "contact",
            "phase",
        ] {
            header.push(format!("leg{leg}_{q}"));
        }
        for q in [
            "true_force_x_n",
            "true_force_y_n",
            "true_force_z_n",
            "true_contact",
        ] {
            header.push(format!("leg{leg}_{q}"));
        }
    }
    for q in ["body_x_m", "body_y_m", "body_z_m"] {
        header.push(q.to_string());
    }
    writeln!(f, "{}", header.join(","))?;
    let g = |v: &Vec<f64>, i: usize| v.get(i).map_or(String::new(), |x| format!("{x}"));
    let gu = |v: &Vec<u32>, i: usize| v.get(i).map_or(String::new(), |x| format!("{x}"));
    for c in &log.cycles {
        let mut row = vec![
            c.cycle.to_string(),
            format!("{}", c.time_s),
            c.mode.to_string(),
            c.fault.to_string(),
            c.dropped.to_string(),
            format!("{}", c.wake_latency_us),
            format!("{}", c.compute_us),
        ];
        for ax in 0..18 {
            row.push(g(&c.target_position_m, ax));
            row.push(g(&c.position_m, ax));
            row.push(g(&c.velocity_m_s, ax));
            row.push(g(&c.current_a, ax));
        }
        for i in 0..6 {
            for v in [
                &c.foot_x_m,
                &c.foot_y_m,
                &c.foot_z_m,
                &c.force_x_n,
                &c.force_y_n,
                &c.force_z_n,
            ] {
                row.push(g(v, i));
            }
            row.push(gu(&c.contact, i));
            row.push(gu(&c.leg_phase, i));
            for v in [&c.true_force_x_n, &c.true_force_y_n, &c.true_force_z_n] {
                row.push(g(v, i));
            }
            row.push(gu(&c.true_contact, i));
        }
        for i in 0..3 {
            row.push(g(&c.body_position_m, i));
        }
        writeln!(f, "{}", row.join(","))?;
    }
    f.flush()?;
    writeln!(
        out,
        "wrote {} ({} cycles)",
        path.display(),
        log.cycles.len()
    )?;
    if let Some(t) = &log.truncated {
        writeln!(out, "warning: the log is truncated: {t}")?;
    }
    Ok(())
}
