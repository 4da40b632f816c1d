//! The telemetry writer thread: drains the ring into the MCAP log, off the
//! real-time path. It never blocks the loop; if the disk is slow the ring
//! fills and the loop counts drops, which the log and `status` report.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::Duration;

use octopus_telemetry::{LogWriter, TelemetryConsumer};

/// What the writer did, returned when it finishes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogSummary {
    /// The log file.
    pub path: PathBuf,
    /// Cycles written.
    pub cycles: u64,
    /// Records the loop dropped (ring full).
    pub dropped: u64,
    /// First and last cycle numbers written.
    pub first_last: Option<(u64, u64)>,
    /// Cycle-number gaps seen (should equal drops).
    pub gaps: u64,
}

/// Starts the writer; it ends when the loop drops its producer and the ring is empty.
pub fn spawn(
    path: PathBuf,
    metadata: BTreeMap<String, String>,
    mut consumer: TelemetryConsumer,
) -> anyhow::Result<JoinHandle<anyhow::Result<LogSummary>>> {
    let mut writer = LogWriter::create(&path, &metadata)?;
    Ok(std::thread::Builder::new()
        .name("octopus-log".into())
        .spawn(move || {
            let mut first_last: Option<(u64, u64)> = None;
            let mut gaps = 0;
            loop {
                let mut any = false;
                while let Some(r) = consumer.pop() {
                    any = true;
                    if let Some((_, last)) = first_last
                        && r.cycle != last + 1
                    {
                        gaps += r.cycle.saturating_sub(last + 1);
                    }
                    first_last = Some((first_last.map_or(r.cycle, |f| f.0), r.cycle));
                    writer.write(&r)?;
                }
                if !any {
                    if consumer.is_abandoned() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            let cycles = writer.written();
            writer.finish()?;
            Ok(LogSummary {
                path,
                cycles,
                dropped: consumer.dropped(),
                first_last,
                gaps,
            })
        })?)
}
