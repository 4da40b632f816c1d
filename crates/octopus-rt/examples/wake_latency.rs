//! Wake-up latency of the octopus loop pacing, for comparison with
//! `cyclictest` at the same priority (scripts/latency-vs-cyclictest.sh).
//!
//! Usage: wake_latency [PRIORITY] [CYCLES] — prints one line:
//! `octopus p50_us=… p99_us=… max_us=… mean_us=… cycles=… fifo=…`.

use octopus_rt::{Pacer, Pacing, RtConfig, enter_realtime};

fn percentile(sorted: &[u64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i] as f64 / 1e3
}

fn main() {
    let mut args = std::env::args().skip(1);
    let prio: u8 = args.next().and_then(|a| a.parse().ok()).unwrap_or(80);
    let cycles: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(30_000);
    let report = enter_realtime(&RtConfig {
        fifo_priority: Some(prio),
        ..RtConfig::default()
    });
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    let mut lat = vec![0u64; cycles];
    let mut pacer = Pacer::new(1_000_000, Pacing::RealTime);
    for slot in lat.iter_mut() {
        *slot = pacer.wait().latency_ns;
    }
    let mean = lat.iter().sum::<u64>() as f64 / cycles as f64 / 1e3;
    lat.sort_unstable();
    println!(
        "octopus p50_us={:.1} p99_us={:.1} max_us={:.1} mean_us={:.1} cycles={} fifo={}",
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        *lat.last().unwrap() as f64 / 1e3,
        mean,
        cycles,
        report.fifo
    );
}
