//! Cost of a report for a 60 s log (60 000 cycles at 1 kHz, truth present):
//! reading the log whole and streaming it (the baseline every report
//! pays), the analysis, the
//! acceleration filter, one figure, and the whole report.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use octopus_report::{ReportOptions, analyze, generate, signal};
use octopus_telemetry::{CycleRecord, EventRecord, LogWriter, TruthRecord};

fn main() {
    divan::main();
    if let Some(p) = LOG.get().and_then(|p| p.parent()) {
        let _ = std::fs::remove_dir_all(p);
    }
}

static LOG: OnceLock<PathBuf> = OnceLock::new();

const CYCLES: u64 = 60_000;

fn log_path() -> &'static PathBuf {
    LOG.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("octopus-report-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bench.mcap");
        let mut w = LogWriter::create(&path, &BTreeMap::new()).unwrap();
        for i in 0..CYCLES {
            let t = i as f64 * 1e-3;
            let mut r = CycleRecord {
                cycle: i,
                time_s: t,
                mode: 2,
                compute_us: 15.0,
                ..Default::default()
            };
            let mut truth = TruthRecord {
                body_position_m: [0.0, 0.85, -0.05 * t],
                ..Default::default()
            };
            for l in 0..6 {
                let phase = (t * 0.5 + l as f64 * 0.5).sin();
                truth.contact[l] = u8::from(phase > -0.5);
                truth.foot_force_n[l] = [0.0, 450.0 * f64::from(truth.contact[l]), 0.0];
                r.foot_force_n[l] = [3.0, truth.foot_force_n[l][1] + 5.0 * phase, -2.0];
                r.foot_position_m[l] = [0.3, -0.85 + 0.05 * phase.max(0.0), 0.1 * phase];
                for a in 0..3 {
                    r.current_a[l * 3 + a] = phase * (a as f64 + 1.0);
                }
            }
            if i % 2000 == 1000 {
                r.push_event(EventRecord {
                    leg: (i / 2000 % 6) as u8 + 1,
                    kind: "touchdown",
                    value: 0.0,
                });
            }
            r.truth = Some(truth);
            w.write(&r).unwrap();
        }
        w.finish().unwrap();
        path
    })
}

#[divan::bench]
fn read_log_baseline(b: divan::Bencher) {
    let p = log_path();
    b.bench(|| octopus_telemetry::read_log(p).unwrap().cycles.len());
}

/// The streaming reader the report now uses: every message decoded, none kept.
#[divan::bench]
fn stream_log_baseline(b: divan::Bencher) {
    let p = log_path();
    b.bench(|| {
        octopus_telemetry::LogReader::open(p)
            .unwrap()
            .filter(|item| matches!(item, octopus_telemetry::LogItem::Cycle(_)))
            .count()
    });
}

#[divan::bench]
fn analyze_60s(b: divan::Bencher) {
    let log = octopus_telemetry::read_log(log_path()).unwrap();
    b.bench(|| analyze(divan::black_box(&log)).cycles);
}

#[divan::bench]
fn acceleration_60s(b: divan::Bencher) {
    let t: Vec<f64> = (0..CYCLES).map(|i| i as f64 * 1e-3).collect();
    let x: Vec<f64> = t.iter().map(|t| (t * 3.0).sin()).collect();
    b.bench(|| signal::acceleration(divan::black_box(&t), divan::black_box(&x), 0.02).len());
}

#[divan::bench(sample_count = 10)]
fn generate_60s_report(b: divan::Bencher) {
    let p = log_path();
    let out = p.with_file_name("out");
    let opts = ReportOptions::default();
    b.bench(|| generate(p, &out, &opts).unwrap().figures.len());
}
