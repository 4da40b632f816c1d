//! The live view of the telemetry for the web console: the latest cycle
//! record, a short history of the feet's vertical forces (the paper's
//! Fig. 17, live) and of the loop's events, and the motion last asked for.
//!
//! Fed by the log writer thread ([`crate::logging`]) with every record it
//! drains, read by the console's connection threads: the real-time loop
//! never sees it. Every buffer is preallocated and bounded.

use std::collections::VecDeque;
use std::sync::{Mutex, MutexGuard};

use octopus_telemetry::CycleRecord;

/// Force samples kept (at [`FORCE_EVERY_CYCLES`]: 10 s at 1 kHz).
pub const FORCE_HISTORY: usize = 1000;
/// One force sample every this many cycles (100 Hz at 1 kHz).
pub const FORCE_EVERY_CYCLES: u64 = 10;
/// Events kept for late-joining consoles.
pub const EVENT_HISTORY: usize = 256;

/// The vertical (body y) force on each foot at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceSample {
    /// Control time (s).
    pub time_s: f64,
    /// Estimated vertical force of the ground on each foot, legs 1–6 (N).
    pub force_y_n: [f32; 6],
    /// The simulator's true vertical force, when simulated (N).
    pub truth_y_n: Option<[f32; 6]>,
}

/// One event of the loop, with when it happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveEvent {
    /// Cycle it happened in.
    pub cycle: u64,
    /// Control time (s).
    pub time_s: f64,
    /// Leg 1–6, or 0 for the whole robot.
    pub leg: u8,
    /// What happened (the log's event kind).
    pub kind: &'static str,
    /// The number that goes with it.
    pub value: f64,
}

/// A walk or turn the daemon accepted (from any operator connection).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionAsk {
    /// `walk` or `turn`.
    pub what: &'static str,
    /// Steps asked (walks only).
    pub steps: Option<u32>,
    /// Stride asked (m), `None` for the gait's default.
    pub stride_m: Option<f64>,
    /// Heading (walk) or angle (turn) asked (degrees).
    pub angle_deg: f64,
    /// The body's true position when it was accepted (simulation only).
    pub start_m: Option<[f64; 3]>,
}

struct Inner {
    latest: Option<CycleRecord>,
    forces: VecDeque<ForceSample>,
    /// Sequence number of the next force sample.
    force_seq: u64,
    events: VecDeque<LiveEvent>,
    /// Sequence number of the next event.
    event_seq: u64,
    /// Events the loop could not fit in its records.
    events_lost: u64,
    ask: Option<MotionAsk>,
}

/// What the console reads; see the module documentation.
pub struct Live {
    inner: Mutex<Inner>,
}

impl Default for Live {
    fn default() -> Self {
        Self::new()
    }
}

impl Live {
    /// Empty, with every buffer allocated.
    pub fn new() -> Self {
        Live {
            inner: Mutex::new(Inner {
                latest: None,
                forces: VecDeque::with_capacity(FORCE_HISTORY),
                force_seq: 0,
                events: VecDeque::with_capacity(EVENT_HISTORY),
                event_seq: 0,
                events_lost: 0,
                ask: None,
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panicked reader must not blind every other console.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Takes in one cycle's record (the log writer calls this for every record).
    pub fn record(&self, r: &CycleRecord) {
        let mut g = self.lock();
        g.latest = Some(*r);
        if r.cycle % FORCE_EVERY_CYCLES == 0 {
            if g.forces.len() == FORCE_HISTORY {
                g.forces.pop_front();
            }
            let fy = |f: &[[f64; 3]; 6]| f.map(|v| v[1] as f32);
            g.forces.push_back(ForceSample {
                time_s: r.time_s,
                force_y_n: fy(&r.foot_force_n),
                truth_y_n: r.truth.map(|t| fy(&t.foot_force_n)),
            });
            g.force_seq += 1;
        }
        for e in r.events() {
            if g.events.len() == EVENT_HISTORY {
                g.events.pop_front();
            }
            g.events.push_back(LiveEvent {
                cycle: r.cycle,
                time_s: r.time_s,
                leg: e.leg,
                kind: e.kind,
                value: e.value,
            });
            g.event_seq += 1;
        }
        g.events_lost += r.events_lost as u64;
    }

    /// The latest record, if any arrived yet.
    pub fn latest(&self) -> Option<CycleRecord> {
        self.lock().latest
    }

    /// Appends to `out` the force samples after sequence number `since`
    /// (those still kept) and returns the sequence number to ask from next.
    pub fn forces_since(&self, since: u64, out: &mut Vec<ForceSample>) -> u64 {
        let g = self.lock();
        let first = g.force_seq - g.forces.len() as u64;
        let skip = since.saturating_sub(first) as usize;
        out.extend(g.forces.iter().skip(skip).copied());
        g.force_seq
    }

    /// Like [`Live::forces_since`] for events; also returns the count of
    /// events the loop could not record.
    pub fn events_since(&self, since: u64, out: &mut Vec<LiveEvent>) -> (u64, u64) {
        let g = self.lock();
        let first = g.event_seq - g.events.len() as u64;
        let skip = since.saturating_sub(first) as usize;
        out.extend(g.events.iter().skip(skip).copied());
        (g.event_seq, g.events_lost)
    }

    /// Notes a walk or turn the loop accepted.
    pub fn asked(&self, ask: MotionAsk) {
        self.lock().ask = Some(ask);
    }

    /// The walk or turn last accepted.
    pub fn ask(&self) -> Option<MotionAsk> {
        self.lock().ask
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use octopus_telemetry::EventRecord;

    fn rec(cycle: u64, fy: f64, events: usize) -> CycleRecord {
        let mut r = CycleRecord {
            cycle,
            time_s: cycle as f64 * 1e-3,
            ..Default::default()
        };
        for f in r.foot_force_n.iter_mut() {
            f[1] = fy;
        }
        for i in 0..events {
            r.push_event(EventRecord {
                leg: 1,
                kind: "touchdown",
                value: i as f64,
            });
        }
        r
    }

    #[test]
    fn readers_get_each_sample_once_and_history_is_bounded() {
        let live = Live::new();
        for c in 0..100 {
            live.record(&rec(c, c as f64, 0));
        }
        let mut out = Vec::new();
        let next = live.forces_since(0, &mut out);
        // Cycles 0, 10, …, 90: one sample every FORCE_EVERY_CYCLES.
        assert_eq!(next, 10);
        assert_eq!(
            out.iter().map(|s| s.force_y_n[3]).collect::<Vec<_>>(),
            (0..10).map(|i| (i * 10) as f32).collect::<Vec<_>>()
        );
        out.clear();
        assert_eq!(live.forces_since(next, &mut out), 10);
        assert!(out.is_empty());
        // Far more than the history: only the newest FORCE_HISTORY remain,
        // and a reader that fell behind resumes at the oldest kept.
        for c in 100..(100 + 3 * FORCE_HISTORY as u64 * FORCE_EVERY_CYCLES) {
            live.record(&rec(c, 1.0, 0));
        }
        out.clear();
        let n = live.forces_since(next, &mut out);
        assert_eq!(out.len(), FORCE_HISTORY);
        assert_eq!(n, 10 + 3 * FORCE_HISTORY as u64);
        assert_eq!(live.latest().unwrap().cycle, 99 + 3 * 10_000);
    }

    #[test]
    fn events_keep_order_and_count_losses() {
        let live = Live::new();
        let mut r = rec(5, 0.0, octopus_telemetry::MAX_EVENTS + 2);
        r.cycle = 5;
        live.record(&r);
        let mut out = Vec::new();
        let (next, lost) = live.events_since(0, &mut out);
        assert_eq!(next, octopus_telemetry::MAX_EVENTS as u64);
        assert_eq!(lost, 2);
        assert_eq!(out[3].value, 3.0);
        assert!(out.iter().all(|e| e.cycle == 5 && e.leg == 1));
        for c in 0..EVENT_HISTORY as u64 {
            live.record(&rec(c + 10, 0.0, 1));
        }
        out.clear();
        live.events_since(0, &mut out);
        assert_eq!(out.len(), EVENT_HISTORY);
        // The first record's events were the oldest: all pushed out.
        assert_eq!(out[0].cycle, 10);
    }
}
