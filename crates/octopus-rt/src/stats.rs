//! Cycle statistics kept with atomics: the loop writes, anyone reads, no lock.

use std::sync::atomic::{AtomicU64, Ordering};

/// Upper bounds (µs, exclusive) of the wake-up latency histogram buckets;
/// the last bucket holds everything above.
pub const LATENCY_BUCKETS_US: [u64; 12] =
    [5, 10, 20, 30, 50, 75, 100, 200, 500, 1000, 2000, u64::MAX];

/// Loop statistics (share via `Arc`).
#[derive(Debug, Default)]
pub struct CycleStats {
    cycles: AtomicU64,
    overruns: AtomicU64,
    latency_max_ns: AtomicU64,
    latency_sum_ns: AtomicU64,
    compute_max_ns: AtomicU64,
    compute_sum_ns: AtomicU64,
    buckets: [AtomicU64; 12],
}

/// A copy of the statistics at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatsSnapshot {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that missed their deadline.
    pub overruns: u64,
    /// Largest wake-up latency (ns).
    pub latency_max_ns: u64,
    /// Mean wake-up latency (ns).
    pub latency_mean_ns: u64,
    /// Largest compute time (ns).
    pub compute_max_ns: u64,
    /// Mean compute time (ns).
    pub compute_mean_ns: u64,
    /// Histogram counts per [`LATENCY_BUCKETS_US`] bucket.
    pub buckets: [u64; 12],
}

impl StatsSnapshot {
    /// The latency (µs, a bucket's upper bound) below which `q` (0–1) of cycles woke.
    pub fn latency_quantile_us(&self, q: f64) -> u64 {
        let total: u64 = self.buckets.iter().sum();
        let want = (q * total as f64).ceil() as u64;
        let mut acc = 0;
        for (i, &n) in self.buckets.iter().enumerate() {
            acc += n;
            if acc >= want && n > 0 {
                return LATENCY_BUCKETS_US[i];
            }
        }
        0
    }
}

impl CycleStats {
    /// Records one cycle (wait-free: relaxed atomics only).
    pub fn record(&self, latency_ns: u64, compute_ns: u64, missed: u64) {
        self.cycles.fetch_add(1, Ordering::Relaxed);
        if missed > 0 {
            self.overruns.fetch_add(missed, Ordering::Relaxed);
        }
        self.latency_max_ns.fetch_max(latency_ns, Ordering::Relaxed);
        self.latency_sum_ns.fetch_add(latency_ns, Ordering::Relaxed);
        self.compute_max_ns.fetch_max(compute_ns, Ordering::Relaxed);
        self.compute_sum_ns.fetch_add(compute_ns, Ordering::Relaxed);
        let us = latency_ns / 1000;
        let idx = LATENCY_BUCKETS_US
            .iter()
            .position(|&b| us < b)
            .unwrap_or(LATENCY_BUCKETS_US.len() - 1);
        self.buckets[idx].fetch_add(1, Ordering::Relaxed);
    }

    /// Overruns so far (one atomic load, for the per-cycle record).
    pub fn snapshot_overruns(&self) -> u32 {
        self.overruns.load(Ordering::Relaxed).min(u32::MAX as u64) as u32
    }

    /// Reads the statistics.
    pub fn snapshot(&self) -> StatsSnapshot {
        let cycles = self.cycles.load(Ordering::Relaxed);
        let n = cycles.max(1);
        StatsSnapshot {
            cycles,
            overruns: self.overruns.load(Ordering::Relaxed),
            latency_max_ns: self.latency_max_ns.load(Ordering::Relaxed),
            latency_mean_ns: self.latency_sum_ns.load(Ordering::Relaxed) / n,
            compute_max_ns: self.compute_max_ns.load(Ordering::Relaxed),
            compute_mean_ns: self.compute_sum_ns.load(Ordering::Relaxed) / n,
            buckets: std::array::from_fn(|i| self.buckets[i].load(Ordering::Relaxed)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_and_quantiles_follow_hand_counts() {
        let s = CycleStats::default();
        for _ in 0..90 {
            s.record(3_000, 10_000, 0); // 3 µs -> bucket < 5
        }
        for _ in 0..9 {
            s.record(40_000, 20_000, 0); // 40 µs -> bucket < 50
        }
        s.record(1_500_000, 30_000, 1); // 1.5 ms -> bucket < 2000, one overrun
        let snap = s.snapshot();
        assert_eq!(snap.cycles, 100);
        assert_eq!(snap.overruns, 1);
        assert_eq!(snap.buckets[0], 90);
        assert_eq!(snap.buckets[4], 9);
        assert_eq!(snap.buckets[10], 1);
        assert_eq!(snap.latency_quantile_us(0.5), 5);
        assert_eq!(snap.latency_quantile_us(0.99), 50);
        assert_eq!(snap.latency_quantile_us(1.0), 2000);
        assert_eq!(snap.latency_max_ns, 1_500_000);
        assert_eq!(
            snap.compute_mean_ns,
            (90 * 10_000 + 9 * 20_000 + 30_000) / 100
        );
    }
}
