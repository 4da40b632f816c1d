//! `octoctl export LOG.mcap --out FILE.csv`: every cycle as one CSV row.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use octopus_telemetry::{LogItem, LogReader};

/// Arguments of `octoctl export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The MCAP log.
    log: PathBuf,
    /// CSV file to write (default: the log's name with .csv).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Writes the CSV and says where. The log is streamed, one cycle at a
/// time ([`LogReader`]), so a long log does not have to fit in memory.
pub fn run(args: &ExportArgs, out: &mut impl Write) -> Result<()> {
    let mut log = LogReader::open(&args.log)?;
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
    for q in [
        "body_x_m",
        "body_y_m",
        "body_z_m",
        "body_roll_deg",
        "body_pitch_deg",
        "body_yaw_deg",
        "est_roll_deg",
        "est_pitch_deg",
        "est_yaw_deg",
        "est_terrain_roll_deg",
        "est_terrain_pitch_deg",
        "est_height_m",
        "est_stance_mask",
    ] {
        header.push(q.to_string());
    }
    writeln!(f, "{}", header.join(","))?;
    let g = |v: &Vec<f64>, i: usize| v.get(i).map_or(String::new(), |x| format!("{x}"));
    let gu = |v: &Vec<u32>, i: usize| v.get(i).map_or(String::new(), |x| format!("{x}"));
    for item in log.by_ref() {
        let LogItem::Cycle(c) = item else {
            continue;
        };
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
        let d = |v: &Vec<f64>, i: usize| {
            v.get(i)
                .map_or(String::new(), |x| format!("{}", x.to_degrees()))
        };
        for i in 0..3 {
            row.push(d(&c.body_rpy_rad, i));
        }
        for i in 0..3 {
            row.push(d(&c.est_rpy_rad, i));
        }
        for i in 0..2 {
            row.push(d(&c.est_terrain_rp_rad, i));
        }
        row.push(format!("{}", c.est_height_m));
        row.push(c.est_stance_mask.to_string());
        writeln!(f, "{}", row.join(","))?;
    }
    f.flush()?;
    drop(f);
    let cycles = log.cycles_read();
    let truncated = match log.finish() {
        Ok(t) => t,
        Err(e) => {
            // Not one cycle was readable: leave no CSV holding only a header.
            let _ = std::fs::remove_file(&path);
            return Err(e.into());
        }
    };
    writeln!(out, "wrote {} ({cycles} cycles)", path.display())?;
    if let Some(t) = &truncated {
        writeln!(out, "warning: the log is truncated: {t}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use octopus_telemetry::{CycleRecord, LogWriter};

    use super::*;

    fn write_log(path: &std::path::Path, n: u64) {
        let mut w = LogWriter::create(path, &BTreeMap::new()).unwrap();
        for i in 0..n {
            let mut r = CycleRecord {
                cycle: i,
                time_s: i as f64 * 1e-3,
                ..Default::default()
            };
            r.position_m[0] = i as f64;
            w.write(&r).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn every_cycle_becomes_a_row_and_a_cut_log_says_so() {
        let dir = std::env::temp_dir().join(format!("octoctl-export-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("run.mcap");
        write_log(&log, 5000);
        let csv = dir.join("run.csv");
        let args = ExportArgs {
            log: log.clone(),
            out: Some(csv.clone()),
        };
        let mut said = Vec::new();
        run(&args, &mut said).unwrap();
        let said = String::from_utf8(said).unwrap();
        assert!(
            said.contains("(5000 cycles)") && !said.contains("truncated"),
            "{said}"
        );
        let text = std::fs::read_to_string(&csv).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(rows.len(), 5001, "a header and one row per cycle");
        assert!(rows[0].starts_with("cycle,time_s,"));
        assert!(rows[4321].starts_with("4320,4.32,"), "{}", rows[4321]);

        let bytes = std::fs::read(&log).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let args = ExportArgs {
            log: cut,
            out: Some(csv.clone()),
        };
        let mut said = Vec::new();
        run(&args, &mut said).unwrap();
        let said = String::from_utf8(said).unwrap();
        assert!(said.contains("warning: the log is truncated"), "{said}");
        let rows = std::fs::read_to_string(&csv).unwrap().lines().count();
        assert!(rows > 1 && rows < 5001, "{rows}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn attitude_columns_carry_the_truth_and_the_estimate_in_degrees() {
        let dir = std::env::temp_dir().join(format!("octoctl-export-att-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("att.mcap");
        let mut w = LogWriter::create(&log, &BTreeMap::new()).unwrap();
        let r = CycleRecord {
            truth: Some(octopus_telemetry::TruthRecord {
                body_rpy_rad: [0.01, -0.02, 0.5],
                ..Default::default()
            }),
            attitude: octopus_telemetry::AttitudeRecord {
                rpy_rad: [0.011, -0.019, 0.49],
                terrain_rp_rad: [0.2, 0.0],
                height_above_support_m: 0.85,
                stance_mask: 63,
                flags: 3,
            },
            ..Default::default()
        };
        w.write(&r).unwrap();
        w.finish().unwrap();
        let csv = dir.join("att.csv");
        let args = ExportArgs {
            log,
            out: Some(csv.clone()),
        };
        run(&args, &mut Vec::new()).unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| -> f64 {
            let i = header
                .iter()
                .position(|h| *h == name)
                .unwrap_or_else(|| panic!("{name}"));
            row[i].parse().unwrap()
        };
        assert!((col("body_roll_deg") - 0.01f64.to_degrees()).abs() < 1e-9);
        assert!((col("body_pitch_deg") + 0.02f64.to_degrees()).abs() < 1e-9);
        assert!((col("body_yaw_deg") - 0.5f64.to_degrees()).abs() < 1e-9);
        assert!((col("est_roll_deg") - 0.011f64.to_degrees()).abs() < 1e-9);
        assert!((col("est_pitch_deg") + 0.019f64.to_degrees()).abs() < 1e-9);
        assert!((col("est_yaw_deg") - 0.49f64.to_degrees()).abs() < 1e-9);
        assert!((col("est_terrain_roll_deg") - 0.2f64.to_degrees()).abs() < 1e-9);
        assert_eq!(col("est_height_m"), 0.85);
        assert_eq!(col("est_stance_mask"), 63.0);
        std::fs::remove_dir_all(&dir).ok();
    }
}
