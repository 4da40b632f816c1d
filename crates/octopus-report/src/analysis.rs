//! The numbers of the summary, computed from a log: what the run did, how
//! fast and how well contact was detected, how close the force estimate was
//! to the simulator's truth, how the loop kept time, what went wrong.

use std::collections::BTreeMap;

use octopus_telemetry::{CycleMsg, EventMsg, LogContents};

/// Daemon mode code of "drives enabled, the gait runs" (see docs/telemetry.md).
pub const MODE_ENABLED: u32 = 2;
/// Contact onsets closer than this to a previous contact are chatter, not a
/// new contact (s).
pub const ONSET_SETTLE_S: f64 = 0.02;
/// A detector event later than this after a true onset is not its detection (s).
pub const MATCH_WINDOW_S: f64 = 0.5;

/// Name of a daemon mode code.
pub fn mode_name(code: u32) -> &'static str {
    match code {
        0 => "disabled",
        1 => "enabling",
        2 => "enabled",
        3 => "disabling",
        4 => "fault",
        5 => "estop",
        _ => "unknown",
    }
}

/// Name of a fault code (the controller's table; see docs/telemetry.md).
pub fn fault_name(code: u32) -> &'static str {
    match code {
        0 => "none",
        1 => "emergency stop by the operator",
        10 => "drive_fault",
        11 => "enable_timeout",
        20 => "bus_fault",
        30 => "forward_kinematics_failed",
        31 => "inverse_kinematics_failed",
        _ => "unknown fault code",
    }
}

/// Name of a gait phase code.
pub fn phase_name(code: u32) -> &'static str {
    match code {
        0 => "stance",
        1 => "lift",
        2 => "forward",
        3 => "down",
        4 => "back-off",
        5 => "wait-raise",
        6 => "held",
        _ => "unknown",
    }
}

/// Detection latency of one kind of contact for one leg.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Latency {
    /// True contact onsets seen in the truth (and measurable, see `in_gaps`).
    pub onsets: usize,
    /// Onsets not measurable because records are missing around them
    /// (dropped telemetry: the onset time or the event may be lost).
    pub in_gaps: usize,
    /// Latencies of the onsets the detector reported within the window (s).
    pub latencies_s: Vec<f64>,
    /// Detector events with no true onset before them, while the foot truly
    /// was in that contact (e.g. the load rising during stand-up).
    pub events_in_contact: usize,
    /// Detector events with no true contact of that kind at all.
    pub false_events: usize,
}

impl Latency {
    /// Onsets the detector missed.
    pub fn missed(&self) -> usize {
        self.onsets - self.latencies_s.len()
    }
    /// Mean latency (s).
    pub fn mean_s(&self) -> Option<f64> {
        (!self.latencies_s.is_empty())
            .then(|| self.latencies_s.iter().sum::<f64>() / self.latencies_s.len() as f64)
    }
    /// Largest latency (s).
    pub fn max_s(&self) -> Option<f64> {
        self.latencies_s.iter().copied().reduce(f64::max)
    }
    /// Smallest latency (s).
    pub fn min_s(&self) -> Option<f64> {
        self.latencies_s.iter().copied().reduce(f64::min)
    }
}

/// Per-leg results.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LegStats {
    /// Leg number 1–6.
    pub leg: u8,
    /// Detector `touchdown` events.
    pub touchdowns: usize,
    /// Detector `obstacle` events.
    pub obstacles: usize,
    /// Gait `blocked_retry` events (back off and try again).
    pub retries: usize,
    /// True contact at the end (0 none, 1 ground, 2 box top, 3 box side).
    pub final_true_contact: Option<u32>,
    /// Highest supported true foot height above its first supported height (m).
    pub climb_m: Option<f64>,
    /// Range of the foot heights (body frame) at the gait's touchdowns (m).
    pub touchdown_height_range_m: Option<f64>,
    /// True ground/box-top contact onset → detector `touchdown`.
    pub touchdown_latency: Latency,
    /// True box-side contact onset → detector `obstacle`.
    pub obstacle_latency: Latency,
}

/// Error statistics of estimated minus true force on one axis in one phase.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorStats {
    /// Body axis name.
    pub axis: &'static str,
    /// `stance` (true contact) or `swing` (no true contact).
    pub phase: &'static str,
    /// Samples (legs × cycles).
    pub samples: usize,
    /// Mean error (bias) (N).
    pub mean_n: f64,
    /// Root mean square error (N).
    pub rms_n: f64,
    /// Median of |error| (N).
    pub p50_abs_n: f64,
    /// 95th percentile of |error| (N).
    pub p95_abs_n: f64,
    /// Largest |error| (N).
    pub max_abs_n: f64,
}

/// Error of the body attitude estimate against the simulator's truth on one
/// angle (drives enabled). Yaw has no absolute reference: its error is the
/// estimate's change since the first sample minus the truth's.
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeErrorStats {
    /// `roll`, `pitch` or `yaw (drift)`.
    pub angle: &'static str,
    /// Cycles.
    pub samples: usize,
    /// Mean error (deg).
    pub mean_deg: f64,
    /// Root mean square error (deg).
    pub rms_deg: f64,
    /// Largest |error| (deg).
    pub max_abs_deg: f64,
    /// Largest true |angle| seen (deg), for scale.
    pub max_true_abs_deg: f64,
}

/// Loop timing from the records.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoopStats {
    /// Median control period (s).
    pub period_s: f64,
    /// Wake latency mean, median, 99th percentile, max (µs).
    pub wake_latency_us: [f64; 4],
    /// Compute time mean, median, 99th percentile, max (µs).
    pub compute_us: [f64; 4],
    /// Overruns counted by the loop by the last record.
    pub overruns: u32,
    /// Cycles whose compute time exceeded the period.
    pub compute_over_period: usize,
}

/// A stretch of cycles with the same active fault code.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpan {
    /// Fault code.
    pub code: u32,
    /// Its name.
    pub name: &'static str,
    /// Time it became active (s).
    pub from_s: f64,
    /// Cycles it stayed active.
    pub cycles: usize,
}

/// Everything the summary states.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStats {
    /// Cycles in the log.
    pub cycles: usize,
    /// First and last cycle numbers.
    pub cycle_range: (u64, u64),
    /// Last minus first control time (s).
    pub duration_s: f64,
    /// Whether simulator truth is present.
    pub has_truth: bool,
    /// True body displacement, last minus first (world, m).
    pub body_displacement_m: Option<[f64; 3]>,
    /// Distance walked forward (−Δz of the true body position, m).
    pub distance_forward_m: Option<f64>,
    /// Length of the true body path in the horizontal x–z plane (m).
    pub path_length_m: Option<f64>,
    /// Per leg, legs 1–6.
    pub legs: Vec<LegStats>,
    /// Count of every event kind.
    pub event_counts: BTreeMap<String, usize>,
    /// Force estimation error against truth (drives enabled only).
    pub force_error: Vec<ErrorStats>,
    /// Body attitude estimation error against truth (drives enabled only).
    pub attitude_error: Vec<AttitudeErrorStats>,
    /// Loop timing.
    pub loop_stats: LoopStats,
    /// Time per daemon mode (s).
    pub mode_time_s: BTreeMap<&'static str, f64>,
    /// Active-fault stretches.
    pub faults: Vec<FaultSpan>,
    /// Telemetry records the loop dropped (ring full), per the last record.
    pub dropped: u64,
    /// Cycle numbers missing between consecutive records.
    pub cycle_gaps: u64,
    /// Events that did not fit their cycle record.
    pub events_lost: u64,
    /// Why the log ended early, if it did.
    pub truncated: Option<String>,
}

fn at<T: Copy>(v: &[T], i: usize) -> Option<T> {
    v.get(i).copied()
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[k - 1]
}

fn four(mut v: Vec<f64>) -> [f64; 4] {
    if v.is_empty() {
        return [f64::NAN; 4];
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    v.sort_by(f64::total_cmp);
    [mean, quantile(&v, 0.5), quantile(&v, 0.99), v[v.len() - 1]]
}

fn error_stats(axis: &'static str, phase: &'static str, mut e: Vec<f64>) -> Option<ErrorStats> {
    if e.is_empty() {
        return None;
    }
    let n = e.len() as f64;
    let mean_n = e.iter().sum::<f64>() / n;
    let rms_n = (e.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    for v in &mut e {
        *v = v.abs();
    }
    e.sort_by(f64::total_cmp);
    Some(ErrorStats {
        axis,
        phase,
        samples: e.len(),
        mean_n,
        rms_n,
        p50_abs_n: quantile(&e, 0.5),
        p95_abs_n: quantile(&e, 0.95),
        max_abs_n: e[e.len() - 1],
    })
}

/// [`Analyzer::contact`] code of a cycle without truth for that leg.
const NO_CONTACT: u8 = u8::MAX;
/// [`Analyzer::contact`] code of a true contact value that does not fit a
/// byte (never written by the simulator; none of the codes 1–3 tested).
const OTHER_CONTACT: u8 = u8::MAX - 1;

/// The true contact of leg `i` in `c` as a one-byte code (see [`NO_CONTACT`]).
fn contact_code(c: &CycleMsg, i: usize) -> u8 {
    match c.has_truth.then(|| at(&c.true_contact, i)).flatten() {
        None => NO_CONTACT,
        Some(v) => u8::try_from(v)
            .ok()
            .filter(|&b| b < OTHER_CONTACT)
            .unwrap_or(OTHER_CONTACT),
    }
}

/// True onsets of the contact `pred` for leg `i`: indices where it starts
/// after at least [`ONSET_SETTLE_S`] without it.
fn onsets(t: &[f64], contact: &[[u8; 6]], i: usize, pred: impl Fn(u32) -> bool) -> Vec<usize> {
    let mut out = Vec::new();
    let mut last_on: Option<f64> = None;
    let mut prev = true; // a contact present in the first record has no onset
    for (k, (&tk, codes)) in t.iter().zip(contact).enumerate() {
        if codes[i] == NO_CONTACT {
            continue;
        }
        let on = pred(u32::from(codes[i]));
        if on && !prev && last_on.is_none_or(|t0| tk - t0 >= ONSET_SETTLE_S) {
            out.push(k);
        }
        if on {
            last_on = Some(tk);
        }
        prev = on;
    }
    out
}

/// Whether records are missing anywhere in `[from_s, to_s]` (a step between
/// consecutive records longer than 1.5 periods).
fn gap_within(t: &[f64], period_s: f64, from_s: f64, to_s: f64) -> bool {
    let k = t.partition_point(|&tk| tk < from_s);
    t[k.saturating_sub(1)..]
        .windows(2)
        .take_while(|w| w[0] <= to_s)
        .any(|w| w[1] - w[0] > 1.5 * period_s)
}

/// Per leg: the first supported true foot height and the highest rise above it.
#[derive(Debug, Clone, Copy, Default)]
struct Climb {
    first_m: Option<f64>,
    rise_m: f64,
}

/// Computes [`RunStats`] while the log streams by, one cycle at a time.
///
/// It keeps per cycle only what cannot be summed up on the way: the time
/// stamp, the cycle number and the true contacts (for the detection
/// latencies, one byte per leg), the wake-up and compute times (medians
/// and percentiles) and the force estimation errors (exact percentiles),
/// about 180 bytes per cycle with truth instead of the 3.7 KB of a decoded
/// cycle. Everything else is a running sum, extreme or last value.
#[derive(Debug)]
pub(crate) struct Analyzer {
    t: Vec<f64>,
    cycle: Vec<u64>,
    contact: Vec<[u8; 6]>,
    wake_latency_us: Vec<f32>,
    compute_us: Vec<f32>,
    /// Estimated minus true force per axis, stance and swing (N).
    force_error_n: [[Vec<f64>; 2]; 3],
    /// Per angle (roll, pitch, yaw): (estimate − truth, truth) in degrees.
    attitude_error_deg: [Vec<(f64, f64)>; 3],
    /// First (estimated, true) yaw (rad), for the yaw drift.
    yaw0: Option<(f64, f64)>,
    /// The previous cycle's mode, time and number.
    prev: Option<(u32, f64, u64)>,
    first: Option<(u64, f64)>,
    /// Body position of the first and the previous cycle with truth (m).
    first_body_m: Option<[f64; 3]>,
    last_body_m: Option<[f64; 3]>,
    path_length_m: f64,
    final_true_contact: [Option<u32>; 6],
    climb: [Climb; 6],
    mode_time_s: BTreeMap<&'static str, f64>,
    cycle_gaps: u64,
    prev_fault: u32,
    faults: Vec<FaultSpan>,
    overruns: u32,
    dropped: u64,
    events_lost: u64,
}

impl Default for Analyzer {
    fn default() -> Self {
        Analyzer {
            t: Vec::new(),
            cycle: Vec::new(),
            contact: Vec::new(),
            wake_latency_us: Vec::new(),
            compute_us: Vec::new(),
            force_error_n: Default::default(),
            attitude_error_deg: Default::default(),
            yaw0: None,
            prev: None,
            first: None,
            first_body_m: None,
            last_body_m: None,
            // An empty f64 sum is −0.0, as the summed path always was.
            path_length_m: -0.0,
            final_true_contact: [None; 6],
            climb: [Climb::default(); 6],
            mode_time_s: BTreeMap::new(),
            cycle_gaps: 0,
            prev_fault: 0,
            faults: Vec::new(),
            overruns: 0,
            dropped: 0,
            events_lost: 0,
        }
    }
}

impl Analyzer {
    /// Takes in the next cycle of the log (file order).
    pub(crate) fn push(&mut self, c: &CycleMsg) {
        self.t.push(c.time_s);
        self.cycle.push(c.cycle);
        self.contact
            .push(std::array::from_fn(|i| contact_code(c, i)));
        self.wake_latency_us.push(c.wake_latency_us);
        self.compute_us.push(c.compute_us);
        self.first.get_or_insert((c.cycle, c.time_s));
        // Body motion and final contacts from the truth.
        if c.has_truth && c.body_position_m.len() == 3 {
            let b: [f64; 3] = std::array::from_fn(|k| c.body_position_m[k]);
            if let Some(a) = self.last_body_m {
                let dx = b[0] - a[0];
                let dz = b[2] - a[2];
                self.path_length_m += dx.hypot(dz);
            }
            self.first_body_m.get_or_insert(b);
            self.last_body_m = Some(b);
            let touch = |c: u32| c == 1 || c == 2;
            for i in 0..6 {
                self.final_true_contact[i] = at(&c.true_contact, i);
                if at(&c.true_contact, i).is_some_and(touch)
                    && let Some(y) = at(&c.true_foot_y_m, i)
                {
                    let climb = &mut self.climb[i];
                    let y0 = *climb.first_m.get_or_insert(y);
                    climb.rise_m = f64::max(climb.rise_m, y - y0);
                }
            }
        }
        // Estimation error, drives enabled, truth present.
        if c.has_truth && c.mode == MODE_ENABLED {
            for i in 0..6 {
                let Some(tc) = at(&c.true_contact, i) else {
                    continue;
                };
                let phase = usize::from(tc == 0);
                for (a, (est, tru)) in [
                    (&c.force_x_n, &c.true_force_x_n),
                    (&c.force_y_n, &c.true_force_y_n),
                    (&c.force_z_n, &c.true_force_z_n),
                ]
                .into_iter()
                .enumerate()
                {
                    if let (Some(e), Some(t)) = (at(est, i), at(tru, i))
                        && e.is_finite()
                        && t.is_finite()
                    {
                        self.force_error_n[a][phase].push(e - t);
                    }
                }
            }
        }
        // Attitude estimate error, drives enabled, truth present.
        if c.has_truth
            && c.mode == MODE_ENABLED
            && c.body_rpy_rad.len() == 3
            && c.est_rpy_rad.len() == 3
        {
            let (e, t) = (&c.est_rpy_rad, &c.body_rpy_rad);
            let (e0, t0) = *self.yaw0.get_or_insert((e[2], t[2]));
            let wrap = |a: f64| {
                (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
            };
            let pairs = [
                (e[0] - t[0], t[0]),
                (e[1] - t[1], t[1]),
                (wrap((e[2] - e0) - (t[2] - t0)), wrap(t[2] - t0)),
            ];
            for (k, (err, tru)) in pairs.into_iter().enumerate() {
                if err.is_finite() && tru.is_finite() {
                    self.attitude_error_deg[k].push((err.to_degrees(), tru.to_degrees()));
                }
            }
        }
        // Modes, gaps, faults, drops.
        if let Some((mode, t0, cycle)) = self.prev {
            *self.mode_time_s.entry(mode_name(mode)).or_default() += c.time_s - t0;
            self.cycle_gaps += c.cycle.saturating_sub(cycle + 1);
        }
        self.prev = Some((c.mode, c.time_s, c.cycle));
        if c.fault != 0 {
            if c.fault != self.prev_fault {
                self.faults.push(FaultSpan {
                    code: c.fault,
                    name: fault_name(c.fault),
                    from_s: c.time_s,
                    cycles: 0,
                });
            }
            if let Some(f) = self.faults.last_mut() {
                f.cycles += 1;
            }
        }
        self.prev_fault = c.fault;
        self.overruns = self.overruns.max(c.overruns);
        self.dropped = self.dropped.max(c.dropped);
        self.events_lost += u64::from(c.events_lost);
    }

    /// Cycles taken in so far.
    pub(crate) fn cycles(&self) -> usize {
        self.t.len()
    }

    /// Every summary number, from the cycles taken in and the log's
    /// `events` (all of them, file order).
    pub(crate) fn finish(mut self, events: &[EventMsg], truncated: Option<String>) -> RunStats {
        let mut s = RunStats {
            cycles: self.t.len(),
            truncated,
            ..Default::default()
        };
        let (Some((first_cycle, first_t)), Some((_, last_t, last_cycle))) = (self.first, self.prev)
        else {
            return s;
        };
        s.cycle_range = (first_cycle, last_cycle);
        s.duration_s = last_t - first_t;
        for e in events {
            *s.event_counts.entry(e.kind.clone()).or_default() += 1;
        }
        s.has_truth = self.first_body_m.is_some();
        if let (Some(a), Some(b)) = (self.first_body_m, self.last_body_m) {
            let d: [f64; 3] = std::array::from_fn(|k| b[k] - a[k]);
            s.body_displacement_m = Some(d);
            s.distance_forward_m = Some(-d[2]);
            s.path_length_m = Some(self.path_length_m);
        }
        let period_s = crate::signal::median_step_s(&self.t).unwrap_or(0.0);
        // The cycle records the events point at (the last record of that
        // number, should a number repeat), for the latencies.
        let wanted: std::collections::HashSet<u64> = events.iter().map(|e| e.cycle).collect();
        let mut by_cycle: std::collections::HashMap<u64, usize> = Default::default();
        for (k, c) in self.cycle.iter().enumerate() {
            if wanted.contains(c) {
                by_cycle.insert(*c, k);
            }
        }
        let cols = Columns {
            t: &self.t,
            contact: &self.contact,
            by_cycle: &by_cycle,
            period_s,
            events,
        };
        // Per leg.
        let touch = |c: u32| c == 1 || c == 2;
        let side = |c: u32| c == 3;
        for leg in 1..=6u8 {
            let i = (leg - 1) as usize;
            let count = |k: &str| {
                events
                    .iter()
                    .filter(|e| e.leg == leg as u32 && e.kind == k)
                    .count()
            };
            let heights: Vec<f64> = events
                .iter()
                .filter(|e| {
                    e.leg == leg as u32 && e.kind == "gait_touchdown" && e.value.is_finite()
                })
                .map(|e| e.value)
                .collect();
            let climb = self.climb[i];
            s.legs.push(LegStats {
                leg,
                touchdowns: count("touchdown"),
                obstacles: count("obstacle"),
                retries: count("blocked_retry"),
                final_true_contact: self.final_true_contact[i],
                climb_m: climb.first_m.map(|_| climb.rise_m),
                touchdown_height_range_m: (!heights.is_empty()).then(|| {
                    heights.iter().copied().fold(f64::MIN, f64::max)
                        - heights.iter().copied().fold(f64::MAX, f64::min)
                }),
                touchdown_latency: cols.latency(leg, "touchdown", touch),
                obstacle_latency: cols.latency(leg, "obstacle", side),
            });
        }
        for (a, name) in ["x", "y", "z"].into_iter().enumerate() {
            for (p, phase) in ["stance", "swing"].into_iter().enumerate() {
                if let Some(e) =
                    error_stats(name, phase, std::mem::take(&mut self.force_error_n[a][p]))
                {
                    s.force_error.push(e);
                }
            }
        }
        for (k, angle) in ["roll", "pitch", "yaw (drift)"].into_iter().enumerate() {
            let v = std::mem::take(&mut self.attitude_error_deg[k]);
            if v.is_empty() {
                continue;
            }
            let n = v.len() as f64;
            s.attitude_error.push(AttitudeErrorStats {
                angle,
                samples: v.len(),
                mean_deg: v.iter().map(|p| p.0).sum::<f64>() / n,
                rms_deg: (v.iter().map(|p| p.0 * p.0).sum::<f64>() / n).sqrt(),
                max_abs_deg: v.iter().map(|p| p.0.abs()).fold(0.0, f64::max),
                max_true_abs_deg: v.iter().map(|p| p.1.abs()).fold(0.0, f64::max),
            });
        }
        s.loop_stats = LoopStats {
            period_s,
            wake_latency_us: four(self.wake_latency_us.iter().map(|&v| v as f64).collect()),
            compute_us: four(self.compute_us.iter().map(|&v| v as f64).collect()),
            overruns: self.overruns,
            compute_over_period: self
                .compute_us
                .iter()
                .filter(|&&c| period_s > 0.0 && c as f64 * 1e-6 > period_s)
                .count(),
        };
        s.mode_time_s = self.mode_time_s;
        s.faults = self.faults;
        s.dropped = self.dropped;
        s.cycle_gaps = self.cycle_gaps;
        s.events_lost = self.events_lost;
        s
    }
}

/// The per-cycle columns the detection latencies are measured on.
struct Columns<'a> {
    t: &'a [f64],
    contact: &'a [[u8; 6]],
    /// Cycle number → index, for the cycles events name.
    by_cycle: &'a std::collections::HashMap<u64, usize>,
    period_s: f64,
    events: &'a [EventMsg],
}

impl Columns<'_> {
    fn latency(&self, leg: u8, kind: &str, pred: impl Fn(u32) -> bool + Copy) -> Latency {
        let t = self.t;
        let i = (leg - 1) as usize;
        let on = onsets(t, self.contact, i, pred);
        let events: Vec<&EventMsg> = self
            .events
            .iter()
            .filter(|e| e.leg == leg as u32 && e.kind == kind)
            .collect();
        let mut used = vec![false; events.len()];
        let mut lat = Latency::default();
        for (n, &k) in on.iter().enumerate() {
            let t0 = t[k];
            let t_next = on.get(n + 1).map_or(f64::INFINITY, |&j| t[j]);
            let t_prev = t[k.saturating_sub(1)];
            let matched = (0..events.len()).find(|&j| {
                !used[j]
                    && events[j].time_s >= t0
                    && events[j].time_s < t_next
                    && events[j].time_s - t0 <= MATCH_WINDOW_S
            });
            // Until the event, or through the whole window when there is none.
            let until = match matched {
                Some(j) => events[j].time_s,
                None => (t0 + MATCH_WINDOW_S).min(t_next),
            };
            if let Some(j) = matched {
                used[j] = true;
            }
            let log_ends_early = matched.is_none() && t.last().is_some_and(|&tl| tl < until);
            if log_ends_early || gap_within(t, self.period_s, t_prev, until) {
                lat.in_gaps += 1;
                continue;
            }
            lat.onsets += 1;
            if let Some(j) = matched {
                lat.latencies_s.push(events[j].time_s - t0);
            }
        }
        for (j, e) in events.iter().enumerate() {
            if used[j] {
                continue;
            }
            let truly = self
                .by_cycle
                .get(&e.cycle)
                .map(|&k| self.contact[k][i])
                .filter(|&code| code != NO_CONTACT)
                .is_some_and(|code| pred(u32::from(code)));
            if truly {
                lat.events_in_contact += 1;
            } else {
                lat.false_events += 1;
            }
        }
        lat
    }
}

/// Computes every summary number from the log's cycles and events (a log
/// read whole; [`crate::generate`] computes the same while streaming).
pub fn analyze(log: &LogContents) -> RunStats {
    let mut a = Analyzer::default();
    for c in &log.cycles {
        a.push(c);
    }
    a.finish(&log.events, log.truncated.clone())
}
