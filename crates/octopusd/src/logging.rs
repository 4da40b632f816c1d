//! The telemetry writer thread: drains the ring into the MCAP log, off the
//! real-time path. It never blocks the loop; if the disk is slow the ring
//! fills and the loop counts drops, which the log and `status` report.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::Duration;

use octopus_telemetry::{LogWriter, TelemetryConsumer};

/// Cycles of history the flight recorder keeps (5 s at 1 kHz).
pub const FLIGHT_RECORDER_CYCLES: usize = 5000;
/// Cycles recorded after a fault before the flight recorder is written (1 s).
pub const FLIGHT_RECORDER_AFTER_CYCLES: u64 = 1000;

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
    /// Flight-recorder dumps written (one per fault).
    pub flight_dumps: Vec<PathBuf>,
}

/// Starts the writer; it ends when the loop drops its producer and the ring is empty.
pub fn spawn(
    path: PathBuf,
    metadata: BTreeMap<String, String>,
    consumer: TelemetryConsumer,
) -> anyhow::Result<JoinHandle<anyhow::Result<LogSummary>>> {
    spawn_with_live(path, metadata, consumer, None)
}

/// [`spawn`], also handing every record to the web console's live view.
pub fn spawn_with_live(
    path: PathBuf,
    metadata: BTreeMap<String, String>,
    mut consumer: TelemetryConsumer,
    live: Option<std::sync::Arc<crate::live::Live>>,
) -> anyhow::Result<JoinHandle<anyhow::Result<LogSummary>>> {
    let mut writer = LogWriter::create(&path, &metadata)?;
    let dump_dir = path.parent().map(PathBuf::from).unwrap_or_default();
    Ok(std::thread::Builder::new()
        .name("octopus-log".into())
        .spawn(move || {
            let mut first_last: Option<(u64, u64)> = None;
            let mut gaps = 0;
            // The flight recorder: the last seconds of full-rate records, written
            // to their own file with the fault's cause and cycle when one begins
            // (plus a second after it, so the reaction is in the file too).
            let mut recorder = octopus_safety::FlightRecorder::new(FLIGHT_RECORDER_CYCLES);
            let mut trigger = octopus_safety::FaultTrigger::new();
            let mut pending: Option<(octopus_safety::FaultStamp, u64)> = None;
            let mut flight_dumps = Vec::new();
            let dump = |recorder: &octopus_safety::FlightRecorder,
                        stamp: &octopus_safety::FaultStamp,
                        dumps: &mut Vec<PathBuf>| {
                let file = dump_dir.join(format!("flight-{}-{}.mcap", stamp.cycle, stamp.cause));
                match recorder.write_mcap(&file, stamp, &metadata) {
                    Ok(n) => {
                        eprintln!(
                            "octopusd: fault {} at cycle {}: flight recorder ({n} cycles) in {}",
                            stamp.cause,
                            stamp.cycle,
                            file.display()
                        );
                        dumps.push(file);
                    }
                    Err(e) => eprintln!("octopusd: flight recorder not written: {e}"),
                }
            };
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
                    if let Some(live) = &live {
                        live.record(&r);
                    }
                    writer.write(&r)?;
                    recorder.push(&r);
                    if let Some(stamp) = trigger.watch(&r)
                        && pending.is_none()
                    {
                        pending = Some((stamp, r.cycle + FLIGHT_RECORDER_AFTER_CYCLES));
                    }
                    if let Some((stamp, due)) = pending
                        && r.cycle >= due
                    {
                        dump(&recorder, &stamp, &mut flight_dumps);
                        pending = None;
                    }
                }
                if !any {
                    if consumer.is_abandoned() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            if let Some((stamp, _)) = pending {
                dump(&recorder, &stamp, &mut flight_dumps);
            }
            let cycles = writer.written();
            writer.finish()?;
            Ok(LogSummary {
                path,
                cycles,
                dropped: consumer.dropped(),
                first_last,
                gaps,
                flight_dumps,
            })
        })?)
}
