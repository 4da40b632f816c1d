//! Reading a log back (reports, export, tests).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use prost::Message;

use crate::schema::{CycleMsg, EventMsg};
use crate::writer::{CYCLE_TOPIC, EVENT_TOPIC};

/// What a log holds. A truncated log yields what was readable and says why
/// the rest was not.
#[derive(Debug, Default)]
pub struct LogContents {
    /// Cycle messages in file order.
    pub cycles: Vec<CycleMsg>,
    /// Event messages in file order.
    pub events: Vec<EventMsg>,
    /// The metadata written at start (robot, scenario, …).
    pub metadata: BTreeMap<String, String>,
    /// Why reading stopped early, if it did (truncated or corrupted tail).
    pub truncated: Option<String>,
}

/// Why a log could not be read at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The log file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not an MCAP file, or nothing readable in it.
    #[error("{file}: not a readable octopus MCAP log: {reason}")]
    Format {
        /// The log file.
        file: PathBuf,
        /// What was wrong.
        reason: String,
    },
}

/// Reads the octopus channels of an MCAP log.
pub fn read_log(path: &Path) -> Result<LogContents, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    let format = |reason: String| ReadError::Format {
        file: path.to_path_buf(),
        reason,
    };
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(format("missing the MCAP magic bytes".into()));
    }
    let mut out = LogContents::default();
    for rec in mcap::read::LinearReader::new_with_options(
        &bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| format(e.to_string()))?
    {
        match rec {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "octopus" => {
                out.metadata = m.metadata;
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| format(e.to_string()))?;
    for msg in stream {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                out.truncated = Some(e.to_string());
                break;
            }
        };
        match msg.channel.topic.as_str() {
            CYCLE_TOPIC => match CycleMsg::decode(msg.data.as_ref()) {
                Ok(c) => out.cycles.push(c),
                Err(e) => {
                    out.truncated = Some(format!("cycle message {}: {e}", msg.sequence));
                    break;
                }
            },
            EVENT_TOPIC => match EventMsg::decode(msg.data.as_ref()) {
                Ok(ev) => out.events.push(ev),
                Err(e) => {
                    out.truncated = Some(format!("event message {}: {e}", msg.sequence));
                    break;
                }
            },
            _ => {}
        }
    }
    if out.cycles.is_empty() && out.truncated.is_some() {
        return Err(format(format!(
            "no cycle could be read: {}",
            out.truncated.unwrap_or_default()
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{CycleRecord, EventRecord, TruthRecord};
    use crate::writer::LogWriter;

    fn record(i: u64) -> CycleRecord {
        let mut r = CycleRecord {
            cycle: i,
            time_s: i as f64 * 1e-3,
            ..Default::default()
        };
        r.position_m[4] = 0.8 + i as f64 * 1e-6;
        r.foot_force_n[4] = [1.0, 900.0 + i as f64, -3.0];
        if i % 100 == 0 {
            r.push_event(EventRecord {
                leg: 5,
                kind: "touchdown",
                value: 1000.0,
            });
        }
        r.truth = Some(TruthRecord {
            body_position_m: [0.0, 0.85, -(i as f64) * 1e-5],
            ..Default::default()
        });
        r
    }

    fn write(path: &Path, n: u64) {
        let mut meta = BTreeMap::new();
        meta.insert("scenario".to_string(), "flat".to_string());
        let mut w = LogWriter::create(path, &meta).unwrap();
        for i in 0..n {
            w.write(&record(i)).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn round_trip_keeps_every_cycle_and_event() {
        let dir = std::env::temp_dir().join(format!("octopus-tel-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rt.mcap");
        write(&path, 1000);
        let log = read_log(&path).unwrap();
        assert!(log.truncated.is_none());
        assert_eq!(log.cycles.len(), 1000);
        assert_eq!(
            log.metadata.get("scenario").map(String::as_str),
            Some("flat")
        );
        for (i, c) in log.cycles.iter().enumerate() {
            assert_eq!(c.cycle, i as u64);
            assert_eq!(c.position_m[4], 0.8 + i as f64 * 1e-6);
            assert_eq!(c.force_y_n[4], 900.0 + i as f64);
            assert!(c.has_truth);
            assert_eq!(c.body_position_m[2], -(i as f64) * 1e-5);
        }
        assert_eq!(log.events.len(), 10);
        assert!(
            log.events
                .iter()
                .all(|e| e.kind == "touchdown" && e.leg == 5)
        );
        assert_eq!(log.events[3].cycle, 300);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn truncated_log_reports_what_it_holds_and_garbage_is_refused() {
        let dir = std::env::temp_dir().join(format!("octopus-tel-t-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("full.mcap");
        // Small chunks would be nicer, but 5000 cycles span several 1 MiB chunks.
        write(&path, 5000);
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        match read_log(&cut) {
            Ok(log) => {
                assert!(
                    log.truncated.is_some(),
                    "a cut file must say it is truncated"
                );
                assert!(!log.cycles.is_empty() && log.cycles.len() < 5000);
                // What it holds is contiguous from the start.
                assert!(
                    log.cycles
                        .iter()
                        .enumerate()
                        .all(|(i, c)| c.cycle == i as u64)
                );
            }
            Err(e) => assert!(e.to_string().contains("cut.mcap"), "{e}"),
        }
        let junk = dir.join("junk.mcap");
        std::fs::write(&junk, b"this is not a log").unwrap();
        let e = read_log(&junk).unwrap_err().to_string();
        assert!(e.contains("junk.mcap") && e.contains("magic"), "{e}");
        let e = read_log(&dir.join("missing.mcap")).unwrap_err().to_string();
        assert!(e.contains("cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
