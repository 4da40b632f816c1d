//! What a 1 kHz control thread needs from Linux, and nothing else:
//! [`setup`] (SCHED_FIFO, CPU affinity, `mlockall`, pre-faulted stack,
//! `/dev/cpu_dma_latency`), [`Pacer`] (absolute-time sleeps on
//! CLOCK_MONOTONIC) and [`CycleStats`] (wake-up latency histogram, compute
//! time, overruns; atomics only, readable from other threads without locks).
#![deny(missing_docs)]

mod pacer;
mod setup;
mod stats;

pub use pacer::{Pacer, Pacing, Wake, monotonic_ns};
pub use setup::{DmaLatencyGuard, RtConfig, RtReport, enter_realtime};
pub use stats::{CycleStats, LATENCY_BUCKETS_US, StatsSnapshot};
