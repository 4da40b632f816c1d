//! The flight recorder: the last N cycle records in a preallocated ring, and
//! their dump to an MCAP file with the fault's cause and cycle.
//!
//! Hand-over (see `docs/safety.md`): the real-time loop keeps pushing every
//! record into the telemetry channel as today. The telemetry writer thread
//! owns a `FlightRecorder`, pushes each record it pops into it, and feeds it
//! to a [`FaultTrigger`]; when the trigger fires it keeps recording for the
//! post-fault cycles it wants and then calls [`FlightRecorder::write_mcap`].
//! Nothing is copied or written on the real-time thread.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use octopus_telemetry::{CycleRecord, LogWriter, WriteError};

/// The fault a dump is about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultStamp {
    /// Cycle the fault was latched.
    pub cycle: u64,
    /// Fault code (as in `CycleRecord::fault`).
    pub code: u16,
    /// What happened (an event kind, e.g. `"drive_fault"`).
    pub cause: &'static str,
    /// Leg number 1–6, or 0 for the whole robot.
    pub leg: u8,
    /// The value of the fault event.
    pub value: f64,
}

/// Why a dump failed.
#[derive(Debug, thiserror::Error)]
pub enum DumpError {
    /// The MCAP writer failed.
    #[error("flight recorder dump: {0}")]
    Write(#[from] WriteError),
    /// The ring is empty.
    #[error("flight recorder dump to {file}: no cycles recorded")]
    Empty {
        /// The file not written.
        file: PathBuf,
    },
}

/// A fixed-capacity ring of the last cycle records.
pub struct FlightRecorder {
    ring: Box<[CycleRecord]>,
    next: usize,
    len: usize,
}

impl FlightRecorder {
    /// A ring of `capacity` records (≥ 1), allocated here once
    /// (about 2.6 kB per record: 5 s at 1 kHz is about 13 MB).
    pub fn new(capacity: usize) -> Self {
        FlightRecorder {
            ring: vec![CycleRecord::default(); capacity.max(1)].into_boxed_slice(),
            next: 0,
            len: 0,
        }
    }

    /// Records kept at most.
    pub fn capacity(&self) -> usize {
        self.ring.len()
    }

    /// Records kept now.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Keeps `record`, overwriting the oldest when full. Never allocates.
    pub fn push(&mut self, record: &CycleRecord) {
        self.ring[self.next] = *record;
        self.next = (self.next + 1) % self.ring.len();
        self.len = (self.len + 1).min(self.ring.len());
    }

    /// The kept records, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &CycleRecord> {
        let cap = self.ring.len();
        let start = (self.next + cap - self.len) % cap;
        (0..self.len).map(move |k| &self.ring[(start + k) % cap])
    }

    /// Empties the ring (after a dump, so the next fault gets fresh data).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Writes the kept records, oldest first, to `path` as an MCAP log whose
    /// metadata names the fault (`fault_cause`, `fault_cycle`, `fault_code`,
    /// `fault_leg`, `fault_value`) next to `metadata`. Returns the cycles
    /// written. Does file I/O: call it off the real-time thread.
    pub fn write_mcap(
        &self,
        path: &Path,
        fault: &FaultStamp,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u64, DumpError> {
        if self.is_empty() {
            return Err(DumpError::Empty {
                file: path.to_path_buf(),
            });
        }
        let mut meta = metadata.clone();
        meta.insert("flight_recorder".into(), "true".into());
        meta.insert("fault_cause".into(), fault.cause.to_string());
        meta.insert("fault_cycle".into(), fault.cycle.to_string());
        meta.insert("fault_code".into(), fault.code.to_string());
        meta.insert("fault_leg".into(), fault.leg.to_string());
        meta.insert("fault_value".into(), fault.value.to_string());
        let mut w = LogWriter::create(path, &meta)?;
        for r in self.iter() {
            w.write(r)?;
        }
        let n = w.written();
        w.finish()?;
        Ok(n)
    }
}

/// Watches the record stream for the start of a fault (the record's
/// `fault` code going from 0 to non-zero) and stamps it with that record's
/// first event.
#[derive(Debug, Clone, Copy, Default)]
pub struct FaultTrigger {
    last_fault: u16,
}

impl FaultTrigger {
    /// A trigger that has seen no fault.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds one record; `Some` on the record where a fault begins.
    pub fn watch(&mut self, r: &CycleRecord) -> Option<FaultStamp> {
        let began = self.last_fault == 0 && r.fault != 0;
        self.last_fault = r.fault;
        began.then(|| {
            let e = r.events().first().copied().unwrap_or_default();
            FaultStamp {
                cycle: r.cycle,
                code: r.fault,
                cause: if e.kind.is_empty() { "fault" } else { e.kind },
                leg: e.leg,
                value: e.value,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use octopus_telemetry::{EventRecord, read_log};

    fn rec(cycle: u64) -> CycleRecord {
        CycleRecord {
            cycle,
            time_s: cycle as f64 * 0.001,
            ..Default::default()
        }
    }

    #[test]
    fn keeps_the_last_n_in_order() {
        let mut f = FlightRecorder::new(5);
        assert!(f.is_empty());
        for c in 0..3 {
            f.push(&rec(c));
        }
        assert_eq!(f.iter().map(|r| r.cycle).collect::<Vec<_>>(), [0, 1, 2]);
        for c in 3..13 {
            f.push(&rec(c));
        }
        assert_eq!(f.len(), 5);
        assert_eq!(
            f.iter().map(|r| r.cycle).collect::<Vec<_>>(),
            [8, 9, 10, 11, 12]
        );
        f.clear();
        assert_eq!(f.iter().count(), 0);
    }

    #[test]
    fn trigger_fires_once_per_fault_with_its_event() {
        let mut t = FaultTrigger::new();
        assert!(t.watch(&rec(1)).is_none());
        let mut r = rec(2);
        r.fault = 10;
        r.push_event(EventRecord {
            leg: 4,
            kind: "drive_fault",
            value: 10.0,
        });
        let s = t.watch(&r).unwrap();
        assert_eq!((s.cycle, s.code, s.cause, s.leg), (2, 10, "drive_fault", 4));
        let mut r3 = rec(3);
        r3.fault = 10;
        assert!(t.watch(&r3).is_none(), "same fault, no new trigger");
        assert!(t.watch(&rec(4)).is_none());
        r3.cycle = 5;
        assert!(t.watch(&r3).is_some(), "a new fault after a reset");
    }

    #[test]
    fn dump_round_trips_through_the_telemetry_reader() {
        let mut f = FlightRecorder::new(100);
        for c in 0..250 {
            let mut r = rec(c);
            r.target_position_m[7] = c as f64 * 1e-4;
            f.push(&r);
        }
        let dir = std::env::temp_dir().join(format!("octopus-safety-fr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("fault.mcap");
        let stamp = FaultStamp {
            cycle: 249,
            code: 10,
            cause: "drive_fault",
            leg: 3,
            value: 7.0,
        };
        let n = f.write_mcap(&path, &stamp, &BTreeMap::new()).unwrap();
        assert_eq!(n, 100);
        let log = read_log(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        let cycles: Vec<u64> = log.cycles.iter().map(|m| m.cycle).collect();
        assert_eq!(cycles, (150..250).collect::<Vec<_>>());
        assert!((log.cycles[0].target_position_m[7] - 0.015).abs() < 1e-12);
        assert_eq!(log.metadata.get("fault_cause").unwrap(), "drive_fault");
        assert_eq!(log.metadata.get("fault_cycle").unwrap(), "249");
    }

    #[test]
    fn empty_dump_is_an_error_naming_the_file() {
        let f = FlightRecorder::new(3);
        let e = f
            .write_mcap(
                Path::new("/nonexistent/x.mcap"),
                &FaultStamp {
                    cycle: 0,
                    code: 1,
                    cause: "estop",
                    leg: 0,
                    value: 0.0,
                },
                &BTreeMap::new(),
            )
            .unwrap_err();
        assert!(e.to_string().contains("x.mcap"));
    }
}
