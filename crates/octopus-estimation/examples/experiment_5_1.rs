//! Experiment 5.1 of the paper in the simulator: the robot stands on five
//! legs, a known load hangs from the sixth (lifted) foot in steps of
//! 0–600 N, and the estimated force along the load is compared with the
//! applied one after a reference taken at 0 N. Every leg in turn; writes
//! `experiment-5.1.csv` and `experiment-5.1.png` (like the paper's Fig. 10).
//!
//! ```text
//! cargo run --release -p octopus-estimation --example experiment_5_1 [-- OUT_DIR]
//! ```
//!
//! `OUT_DIR` defaults to `runs/experiment-5.1/`. The estimator runs with its
//! default config (41-tap FIR, all compensation terms).

#[path = "../tests/sim_support.rs"]
mod support;

use std::path::PathBuf;
use std::process::ExitCode;

use octopus_estimation::EstimationConfig;
use octopus_estimation::report::{LoadSeries, load_report, load_tolerance_n};
use support::{LEG_NAMES, LOADS_N, experiment_5_1};

fn main() -> ExitCode {
    let mut args = std::env::args_os().skip(1);
    let dir = args
        .next()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("runs/experiment-5.1"));
    if args.next().is_some() {
        eprintln!("usage: experiment_5_1 [OUT_DIR]");
        return ExitCode::from(2);
    }
    let config = EstimationConfig::default();
    let mut series = Vec::new();
    let mut worst: f64 = 0.0;
    for (leg, name) in LEG_NAMES.iter().enumerate() {
        let steps = experiment_5_1(leg, &LOADS_N, &config);
        for s in &steps {
            let err = s.estimated_n - s.applied_n;
            worst = worst.max(err.abs() / load_tolerance_n(s.applied_n));
            println!(
                "leg {} ({name}): applied {:5.0} N, true {:6.1} N, estimated {:6.1} N, error {:+5.1} N",
                leg + 1,
                s.applied_n,
                s.truth_n,
                s.estimated_n,
                err
            );
        }
        series.push(LoadSeries {
            label: format!("leg {} ({name})", leg + 1),
            steps: steps.iter().map(|s| (s.applied_n, s.estimated_n)).collect(),
        });
    }
    let report = match load_report(
        "Experiment 5.1 (simulated): estimated vs applied foot load",
        &series,
        1000,
        700,
    ) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("experiment 5.1: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("experiment 5.1: cannot create {}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    for (file, bytes) in [
        ("experiment-5.1.csv", report.csv.as_bytes()),
        ("experiment-5.1.png", report.png.as_slice()),
    ] {
        let path = dir.join(file);
        if let Err(e) = std::fs::write(&path, bytes) {
            eprintln!("experiment 5.1: cannot write {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
        println!("wrote {}", path.display());
    }
    println!(
        "largest error: {:.0} % of the 5 % + 20 N tolerance",
        100.0 * worst
    );
    ExitCode::SUCCESS
}
