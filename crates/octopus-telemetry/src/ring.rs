//! The wait-free hand-off from the real-time loop to the writer thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::record::CycleRecord;

/// Real-time side: pushes records, never blocks, counts drops.
pub struct TelemetryProducer {
    inner: rtrb::Producer<CycleRecord>,
    dropped: Arc<AtomicU64>,
    dropped_local: u64,
}

/// Writer side: pops records in order.
pub struct TelemetryConsumer {
    inner: rtrb::Consumer<CycleRecord>,
    dropped: Arc<AtomicU64>,
}

/// A preallocated ring of `capacity` records (allocates once, here).
pub fn channel(capacity: usize) -> (TelemetryProducer, TelemetryConsumer) {
    let (p, c) = rtrb::RingBuffer::new(capacity);
    let dropped = Arc::new(AtomicU64::new(0));
    (
        TelemetryProducer {
            inner: p,
            dropped: dropped.clone(),
            dropped_local: 0,
        },
        TelemetryConsumer { inner: c, dropped },
    )
}

impl TelemetryProducer {
    /// Pushes a record; if the ring is full the record is dropped and
    /// counted. The count so far is stamped into the record (`dropped`).
    /// Wait-free, no allocation.
    pub fn push(&mut self, mut record: CycleRecord) -> bool {
        record.dropped = self.dropped_local;
        match self.inner.push(record) {
            Ok(()) => true,
            Err(_) => {
                self.dropped_local += 1;
                self.dropped.store(self.dropped_local, Ordering::Relaxed);
                false
            }
        }
    }

    /// Pushes a record if there is room, without counting a drop when there
    /// is not (for callers that can wait, e.g. a simulation running faster
    /// than real time). Returns the record back when the ring is full.
    // The record comes back by value: boxing it would allocate on the loop.
    #[allow(clippy::result_large_err)]
    pub fn try_push(&mut self, mut record: CycleRecord) -> Result<(), CycleRecord> {
        record.dropped = self.dropped_local;
        self.inner
            .push(record)
            .map_err(|rtrb::PushError::Full(r)| r)
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped_local
    }

    /// Whether the writer side is gone (it stopped, e.g. on a write error).
    pub fn is_abandoned(&self) -> bool {
        self.inner.is_abandoned()
    }
}

impl TelemetryConsumer {
    /// The next record, if any.
    pub fn pop(&mut self) -> Option<CycleRecord> {
        self.inner.pop().ok()
    }

    /// Records dropped so far by the producer.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The shared drop counter (for status reports from other threads).
    pub fn dropped_counter(&self) -> Arc<AtomicU64> {
        self.dropped.clone()
    }

    /// Whether the producer is gone (the loop ended).
    pub fn is_abandoned(&self) -> bool {
        self.inner.is_abandoned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_ring_drops_and_counts() {
        let (mut p, mut c) = channel(4);
        for i in 0..6 {
            let r = CycleRecord {
                cycle: i,
                ..Default::default()
            };
            assert_eq!(p.push(r), i < 4);
        }
        assert_eq!(p.dropped(), 2);
        assert_eq!(c.dropped(), 2);
        let got: Vec<u64> = std::iter::from_fn(|| c.pop()).map(|r| r.cycle).collect();
        assert_eq!(got, [0, 1, 2, 3]);
        // The next record that gets through carries the drop count.
        assert!(p.push(CycleRecord {
            cycle: 6,
            ..Default::default()
        }));
        assert_eq!(c.pop().unwrap().dropped, 2);
    }

    #[test]
    fn try_push_hands_the_record_back_without_counting_a_drop() {
        let (mut p, mut c) = channel(1);
        assert!(
            p.try_push(CycleRecord {
                cycle: 1,
                ..Default::default()
            })
            .is_ok()
        );
        let back = p
            .try_push(CycleRecord {
                cycle: 2,
                ..Default::default()
            })
            .unwrap_err();
        assert_eq!(back.cycle, 2);
        assert_eq!(p.dropped(), 0);
        assert_eq!(c.pop().unwrap().cycle, 1);
        assert!(p.try_push(back).is_ok());
        assert!(!p.is_abandoned());
        drop(c);
        assert!(p.is_abandoned());
    }
}
