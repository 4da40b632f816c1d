//! Reading a log back (reports, export, tests).
//!
//! [`LogReader`] streams a log: it reads the file through a small buffer
//! and decodes one message at a time, so its memory does not grow with the
//! log's length (a 30-minute field log has 1.8 million cycles of about
//! 3.7 KB each once decoded). [`read_log`] collects everything into a
//! [`LogContents`] on top of it, for short logs and tests.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use mcap::read::ChannelAccumulator;
use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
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

/// One decoded message of a log, in file order.
#[derive(Debug, Clone, PartialEq)]
#[expect(
    clippy::large_enum_variant,
    reason = "nearly every item is a cycle: boxing it would only add an allocation per cycle"
)]
pub enum LogItem {
    /// A control cycle (topic [`CYCLE_TOPIC`]).
    Cycle(CycleMsg),
    /// An event (topic [`EVENT_TOPIC`]); the writer puts a cycle's events
    /// right after its cycle message.
    Event(EventMsg),
}

/// Bytes read from the file at a time. The MCAP reader itself buffers at
/// most one compressed chunk (1 MiB as the writer makes them) and its
/// decompressed records, so the reader's memory is bounded by the chunk
/// size, not by the log's length.
const READ_BUFFER_BYTES: usize = 256 * 1024;

/// Streams the octopus channels of an MCAP log: metadata up front, then
/// cycles and events one at a time in file order ([`Iterator`] of
/// [`LogItem`]).
///
/// A truncated or corrupted tail ends the iteration early; [`Self::truncated`]
/// then says why, exactly as [`LogContents::truncated`] does for
/// [`read_log`]. Call [`Self::finish`] after the iteration to get the same
/// verdict as [`read_log`] (an error when not a single cycle was readable).
///
/// ```no_run
/// # fn main() -> Result<(), octopus_telemetry::ReadError> {
/// use octopus_telemetry::{LogItem, LogReader};
/// let mut log = LogReader::open(std::path::Path::new("run.mcap"))?;
/// println!("scenario {:?}", log.metadata().get("scenario"));
/// let mut force_sum_n = 0.0;
/// for item in log.by_ref() {
///     if let LogItem::Cycle(c) = item {
///         force_sum_n += c.force_y_n.get(4).copied().unwrap_or(0.0);
///     }
/// }
/// if let Some(why) = log.finish()? {
///     eprintln!("truncated: {why}");
/// }
/// # Ok(()) }
/// ```
pub struct LogReader {
    file: PathBuf,
    source: BufReader<File>,
    mcap: LinearReader,
    channels: ChannelAccumulator<'static>,
    metadata: BTreeMap<String, String>,
    /// The first message, read by [`Self::open`] to have the metadata
    /// before it (the writer puts the metadata record before any message).
    pending: Option<LogItem>,
    truncated: Option<String>,
    done: bool,
    cycles_read: u64,
    events_read: u64,
}

/// What one step through the MCAP records gave.
#[expect(
    clippy::large_enum_variant,
    reason = "moved once per message, never stored"
)]
enum Step {
    Item(LogItem),
    /// A record that is not an octopus message (schema, channel, …).
    Skip,
    /// The end of the data section or of the file.
    End,
    /// Reading stopped here: why.
    Stop(String),
}

impl std::fmt::Debug for LogReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogReader")
            .field("file", &self.file)
            .field("cycles_read", &self.cycles_read)
            .field("events_read", &self.events_read)
            .field("truncated", &self.truncated)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl LogReader {
    /// Opens `path` and reads up to its first message, so that
    /// [`Self::metadata`] is known before any cycle is consumed.
    ///
    /// Fails when the file cannot be opened, is not MCAP, or breaks off
    /// before its first message (then nothing at all is readable).
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            file: path.to_path_buf(),
            source,
        };
        let mut source = BufReader::with_capacity(READ_BUFFER_BYTES, File::open(path).map_err(io)?);
        if !source.fill_buf().map_err(io)?.starts_with(mcap::MAGIC) {
            return Err(format_error(path, "missing the MCAP magic bytes".into()));
        }
        let mut r = LogReader {
            file: path.to_path_buf(),
            source,
            // The end magic is not required: a log cut off by a crash or a
            // power loss is read up to where it breaks off.
            mcap: LinearReader::new_with_options(
                LinearReaderOptions::default().with_skip_end_magic(true),
            ),
            channels: ChannelAccumulator::default(),
            metadata: BTreeMap::new(),
            pending: None,
            truncated: None,
            done: false,
            cycles_read: 0,
            events_read: 0,
        };
        r.pending = r.advance();
        if r.pending.is_none()
            && let Some(why) = &r.truncated
        {
            return Err(format_error(path, format!("no cycle could be read: {why}")));
        }
        Ok(r)
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.file
    }

    /// The metadata written at start (robot, scenario, …); empty if the
    /// log has none.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Why reading stopped early (truncated or corrupted tail), once it has.
    pub fn truncated(&self) -> Option<&str> {
        self.truncated.as_deref()
    }

    /// Cycle messages yielded so far.
    pub fn cycles_read(&self) -> u64 {
        self.cycles_read
    }

    /// Event messages yielded so far.
    pub fn events_read(&self) -> u64 {
        self.events_read
    }

    /// The verdict on the whole log after iterating it: `Ok(None)` when it
    /// was read to its end, `Ok(Some(why))` when its tail was unreadable,
    /// and the same error as [`read_log`] when not a single cycle was
    /// readable before the damage. Called before the iteration ended, it
    /// judges what was read so far.
    pub fn finish(self) -> Result<Option<String>, ReadError> {
        match self.truncated {
            Some(why) if self.cycles_read == 0 => Err(format_error(
                &self.file,
                format!("no cycle could be read: {why}"),
            )),
            t => Ok(t),
        }
    }

    /// Reads on to the next octopus message, or records why it cannot.
    fn advance(&mut self) -> Option<LogItem> {
        while !self.done {
            match self.step() {
                Step::Item(item) => {
                    match item {
                        LogItem::Cycle(_) => self.cycles_read += 1,
                        LogItem::Event(_) => self.events_read += 1,
                    }
                    return Some(item);
                }
                Step::Skip => {}
                Step::End => self.done = true,
                Step::Stop(why) => {
                    self.truncated = Some(why);
                    self.done = true;
                }
            }
        }
        None
    }

    /// One event of the MCAP reader: more bytes fed, or one record handled.
    /// Schemas and channels go through mcap's own accumulator, so a log is
    /// validated as `mcap::MessageStream` validates it.
    fn step(&mut self) -> Step {
        let event = match self.mcap.next_event() {
            None => return Step::End,
            Some(Err(e)) => return Step::Stop(e.to_string()),
            Some(Ok(event)) => event,
        };
        let (opcode, data) = match event {
            LinearReadEvent::ReadRequest(need) => {
                let buf = self.mcap.insert(need);
                let n = loop {
                    match self.source.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(e) => return Step::Stop(format!("cannot read: {e}")),
                    }
                };
                // Zero bytes tells the reader the file ended.
                self.mcap.notify_read(n);
                return Step::Skip;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        // Without the end magic the summary section after the data end
        // repeats schemas and channels only: stop here.
        if opcode == op::DATA_END {
            return Step::End;
        }
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => return Step::Stop(e.to_string()),
        };
        match record {
            Record::Schema { header, data } => {
                match self
                    .channels
                    .add_schema(header, Cow::Owned(data.into_owned()))
                {
                    Ok(()) => Step::Skip,
                    Err(e) => Step::Stop(e.to_string()),
                }
            }
            Record::Channel(c) => match self.channels.add_channel(c) {
                Ok(()) => Step::Skip,
                Err(e) => Step::Stop(e.to_string()),
            },
            Record::Metadata(m) if m.name == "octopus" => {
                self.metadata = m.metadata;
                Step::Skip
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(header.channel_id) else {
                    return Step::Stop(
                        mcap::McapError::UnknownChannel(header.sequence, header.channel_id)
                            .to_string(),
                    );
                };
                match channel.topic.as_str() {
                    CYCLE_TOPIC => match CycleMsg::decode(data.as_ref()) {
                        Ok(c) => Step::Item(LogItem::Cycle(c)),
                        Err(e) => Step::Stop(format!("cycle message {}: {e}", header.sequence)),
                    },
                    EVENT_TOPIC => match EventMsg::decode(data.as_ref()) {
                        Ok(ev) => Step::Item(LogItem::Event(ev)),
                        Err(e) => Step::Stop(format!("event message {}: {e}", header.sequence)),
                    },
                    _ => Step::Skip,
                }
            }
            _ => Step::Skip,
        }
    }
}

impl Iterator for LogReader {
    type Item = LogItem;

    /// The next cycle or event; `None` at the end of the log or where it
    /// breaks off (see [`LogReader::truncated`]).
    fn next(&mut self) -> Option<LogItem> {
        self.pending.take().or_else(|| self.advance())
    }
}

fn format_error(file: &Path, reason: String) -> ReadError {
    ReadError::Format {
        file: file.to_path_buf(),
        reason,
    }
}

/// Reads the octopus channels of an MCAP log into memory: every decoded
/// cycle (about 3.7 KB each) is kept, so this is for short logs and tests;
/// stream long logs with [`LogReader`].
pub fn read_log(path: &Path) -> Result<LogContents, ReadError> {
    let mut reader = LogReader::open(path)?;
    let mut out = LogContents::default();
    for item in reader.by_ref() {
        match item {
            LogItem::Cycle(c) => out.cycles.push(c),
            LogItem::Event(e) => out.events.push(e),
        }
    }
    out.metadata = std::mem::take(&mut reader.metadata);
    out.truncated = reader.finish()?;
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

    /// The reader `read_log` was before [`LogReader`]: the whole file in
    /// memory, mcap's slice-based `MessageStream`. Kept as the reference the
    /// streaming reader is checked against.
    fn read_log_in_memory(path: &Path) -> LogContents {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.starts_with(mcap::MAGIC));
        let mut out = LogContents::default();
        for rec in mcap::read::LinearReader::new_with_options(
            &bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .unwrap()
        {
            match rec {
                Ok(mcap::records::Record::Metadata(m)) if m.name == "octopus" => {
                    out.metadata = m.metadata;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
        let stream = mcap::MessageStream::new_with_options(
            &bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .unwrap();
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
        out
    }

    /// Streams `path` and checks it yields, in order, exactly what the
    /// in-memory reference reads; returns how many items it streamed.
    fn assert_stream_matches_reference(path: &Path) -> (usize, Option<String>) {
        let reference = read_log_in_memory(path);
        let mut reader = LogReader::open(path).unwrap();
        assert_eq!(reader.metadata(), &reference.metadata);
        let mut expected_cycles = reference.cycles.iter();
        let mut expected_events = reference.events.iter();
        let mut n = 0;
        for item in reader.by_ref() {
            match item {
                LogItem::Cycle(c) => assert_eq!(Some(&c), expected_cycles.next()),
                LogItem::Event(e) => assert_eq!(Some(&e), expected_events.next()),
            }
            n += 1;
        }
        assert!(expected_cycles.next().is_none(), "cycles left unstreamed");
        assert!(expected_events.next().is_none(), "events left unstreamed");
        assert_eq!(reader.cycles_read(), reference.cycles.len() as u64);
        assert_eq!(reader.events_read(), reference.events.len() as u64);
        let truncated = reader.truncated().map(str::to_string);
        // Same reason, word for word: both run mcap's reader over the same bytes.
        assert_eq!(truncated, reference.truncated);
        // And read_log, now built on the stream, collects the same.
        let log = read_log(path).unwrap();
        assert_eq!(log.cycles, reference.cycles);
        assert_eq!(log.events, reference.events);
        assert_eq!(log.metadata, reference.metadata);
        assert_eq!(log.truncated, truncated);
        (n, truncated)
    }

    #[test]
    fn streaming_yields_exactly_what_the_in_memory_reader_reads() {
        let dir = std::env::temp_dir().join(format!("octopus-tel-s-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("full.mcap");
        write(&path, 5000);
        let (n, truncated) = assert_stream_matches_reference(&path);
        assert_eq!(n, 5000 + 50);
        assert!(truncated.is_none());
        let bytes = std::fs::read(&path).unwrap();
        // Cut inside the summary (after the data end): every message is
        // there, and like the reference the stream does not call it truncated.
        let tail = dir.join("no-end.mcap");
        std::fs::write(&tail, &bytes[..bytes.len() - 20]).unwrap();
        assert_eq!(assert_stream_matches_reference(&tail), (5050, None));
        // Cut inside the data: each prefix streams the same cycles and
        // events as the reference and says it is truncated.
        for (k, frac) in [0.8, 2.0 / 3.0, 0.4].into_iter().enumerate() {
            let cut = dir.join(format!("cut{k}.mcap"));
            std::fs::write(&cut, &bytes[..(bytes.len() as f64 * frac) as usize]).unwrap();
            if read_log(&cut).is_err() {
                // Not even one cycle before the cut: both readers refuse it.
                assert!(
                    LogReader::open(&cut)
                        .and_then(|mut r| {
                            r.by_ref().count();
                            r.finish()
                        })
                        .is_err()
                );
                continue;
            }
            let (n, truncated) = assert_stream_matches_reference(&cut);
            assert!(n > 0 && n < 5050, "cut at {frac}: {n} items");
            assert!(
                truncated.is_some(),
                "cut at {frac} must say it is truncated"
            );
        }
        // A corrupted byte in the middle of the data (not just a short file).
        let mut bad = bytes.clone();
        let mid = bad.len() / 2;
        for b in &mut bad[mid..mid + 64] {
            *b ^= 0x5a;
        }
        let corrupt = dir.join("corrupt.mcap");
        std::fs::write(&corrupt, &bad).unwrap();
        if read_log(&corrupt).is_ok() {
            assert_stream_matches_reference(&corrupt);
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn metadata_is_known_before_the_first_cycle_is_consumed() {
        let dir = std::env::temp_dir().join(format!("octopus-tel-m-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.mcap");
        write(&path, 3);
        let mut r = LogReader::open(&path).unwrap();
        assert_eq!(
            r.metadata().get("scenario").map(String::as_str),
            Some("flat")
        );
        assert_eq!(r.cycles_read(), 1, "open reads exactly the first message");
        let items: Vec<LogItem> = r.by_ref().collect();
        // Cycle 0 and its touchdown event, then cycles 1 and 2.
        assert_eq!(items.len(), 4);
        assert!(matches!(&items[0], LogItem::Cycle(c) if c.cycle == 0));
        assert!(matches!(&items[1], LogItem::Event(e) if e.cycle == 0 && e.kind == "touchdown"));
        assert!(matches!(&items[3], LogItem::Cycle(c) if c.cycle == 2));
        assert_eq!(r.finish().unwrap(), None);
        std::fs::remove_dir_all(&dir).ok();
    }
}
