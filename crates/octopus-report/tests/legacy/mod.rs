//! The report's analysis as it was before the log was streamed (main at
//! bddb764, `analysis.rs`), over the whole decoded log: the reference the
//! streaming analysis must match number for number. Only the imports are
//! changed (the types are octopus-report's public ones).

use std::collections::BTreeMap;

use octopus_report::{
    ErrorStats, FaultSpan, Latency, LegStats, LoopStats, MATCH_WINDOW_S, MODE_ENABLED,
    ONSET_SETTLE_S, RunStats, fault_name, mode_name,
};
use octopus_telemetry::{CycleMsg, LogContents};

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

/// True onsets of the contact `pred` for leg `i`: indices where it starts
/// after at least [`ONSET_SETTLE_S`] without it.
fn onsets(cycles: &[CycleMsg], i: usize, pred: impl Fn(u32) -> bool) -> Vec<usize> {
    let mut out = Vec::new();
    let mut last_on: Option<f64> = None;
    let mut prev = true; // a contact present in the first record has no onset
    for (k, c) in cycles.iter().enumerate() {
        let Some(tc) = c.has_truth.then(|| at(&c.true_contact, i)).flatten() else {
            continue;
        };
        let on = pred(tc);
        if on && !prev && last_on.is_none_or(|t| c.time_s - t >= ONSET_SETTLE_S) {
            out.push(k);
        }
        if on {
            last_on = Some(c.time_s);
        }
        prev = on;
    }
    out
}

/// Whether records are missing anywhere in `[from_s, to_s]` (a step between
/// consecutive records longer than 1.5 periods).
fn gap_within(cycles: &[CycleMsg], period_s: f64, from_s: f64, to_s: f64) -> bool {
    let k = cycles.partition_point(|c| c.time_s < from_s);
    cycles[k.saturating_sub(1)..]
        .windows(2)
        .take_while(|w| w[0].time_s <= to_s)
        .any(|w| w[1].time_s - w[0].time_s > 1.5 * period_s)
}

fn latency(
    cycles: &[CycleMsg],
    period_s: f64,
    log: &LogContents,
    leg: u8,
    kind: &str,
    pred: impl Fn(u32) -> bool + Copy,
) -> Latency {
    let i = (leg - 1) as usize;
    let on = onsets(cycles, i, pred);
    let events: Vec<&octopus_telemetry::EventMsg> = log
        .events
        .iter()
        .filter(|e| e.leg == leg as u32 && e.kind == kind)
        .collect();
    let mut used = vec![false; events.len()];
    let mut lat = Latency::default();
    for (n, &k) in on.iter().enumerate() {
        let t0 = cycles[k].time_s;
        let t_next = on.get(n + 1).map_or(f64::INFINITY, |&j| cycles[j].time_s);
        let t_prev = cycles[k.saturating_sub(1)].time_s;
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
        let log_ends_early = matched.is_none() && cycles.last().is_some_and(|c| c.time_s < until);
        if log_ends_early || gap_within(cycles, period_s, t_prev, until) {
            lat.in_gaps += 1;
            continue;
        }
        lat.onsets += 1;
        if let Some(j) = matched {
            lat.latencies_s.push(events[j].time_s - t0);
        }
    }
    let by_cycle: BTreeMap<u64, &CycleMsg> = cycles.iter().map(|c| (c.cycle, c)).collect();
    for (j, e) in events.iter().enumerate() {
        if used[j] {
            continue;
        }
        let truly = by_cycle
            .get(&e.cycle)
            .and_then(|c| c.has_truth.then(|| at(&c.true_contact, i)).flatten())
            .is_some_and(pred);
        if truly {
            lat.events_in_contact += 1;
        } else {
            lat.false_events += 1;
        }
    }
    lat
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

/// Computes every summary number from the log's cycles and events.
pub fn analyze(log: &LogContents) -> RunStats {
    let cycles = &log.cycles;
    let mut s = RunStats {
        cycles: cycles.len(),
        truncated: log.truncated.clone(),
        ..Default::default()
    };
    let (Some(first), Some(last)) = (cycles.first(), cycles.last()) else {
        return s;
    };
    s.cycle_range = (first.cycle, last.cycle);
    s.duration_s = last.time_s - first.time_s;
    for e in &log.events {
        *s.event_counts.entry(e.kind.clone()).or_default() += 1;
    }
    // Body motion from the truth.
    let truth: Vec<&CycleMsg> = cycles
        .iter()
        .filter(|c| c.has_truth && c.body_position_m.len() == 3)
        .collect();
    s.has_truth = !truth.is_empty();
    if let (Some(a), Some(b)) = (truth.first(), truth.last()) {
        let d: [f64; 3] = std::array::from_fn(|k| b.body_position_m[k] - a.body_position_m[k]);
        s.body_displacement_m = Some(d);
        s.distance_forward_m = Some(-d[2]);
        s.path_length_m = Some(
            truth
                .windows(2)
                .map(|w| {
                    let dx = w[1].body_position_m[0] - w[0].body_position_m[0];
                    let dz = w[1].body_position_m[2] - w[0].body_position_m[2];
                    dx.hypot(dz)
                })
                .sum(),
        );
    }
    let t: Vec<f64> = cycles.iter().map(|c| c.time_s).collect();
    let period_s = octopus_report::signal::median_step_s(&t).unwrap_or(0.0);
    // Per leg.
    let touch = |c: u32| c == 1 || c == 2;
    let side = |c: u32| c == 3;
    for leg in 1..=6u8 {
        let i = (leg - 1) as usize;
        let count = |k: &str| {
            log.events
                .iter()
                .filter(|e| e.leg == leg as u32 && e.kind == k)
                .count()
        };
        let heights: Vec<f64> = log
            .events
            .iter()
            .filter(|e| e.leg == leg as u32 && e.kind == "gait_touchdown" && e.value.is_finite())
            .map(|e| e.value)
            .collect();
        let supported: Vec<f64> = truth
            .iter()
            .filter(|c| at(&c.true_contact, i).is_some_and(touch))
            .filter_map(|c| at(&c.true_foot_y_m, i))
            .collect();
        s.legs.push(LegStats {
            leg,
            touchdowns: count("touchdown"),
            obstacles: count("obstacle"),
            retries: count("blocked_retry"),
            final_true_contact: truth.last().and_then(|c| at(&c.true_contact, i)),
            climb_m: supported
                .first()
                .map(|y0| supported.iter().map(|y| y - y0).fold(0.0, f64::max)),
            touchdown_height_range_m: (!heights.is_empty()).then(|| {
                heights.iter().copied().fold(f64::MIN, f64::max)
                    - heights.iter().copied().fold(f64::MAX, f64::min)
            }),
            touchdown_latency: latency(cycles, period_s, log, leg, "touchdown", touch),
            obstacle_latency: latency(cycles, period_s, log, leg, "obstacle", side),
        });
    }
    // Estimation error, drives enabled, truth present.
    let mut err: [[Vec<f64>; 2]; 3] = Default::default();
    for c in cycles
        .iter()
        .filter(|c| c.has_truth && c.mode == MODE_ENABLED)
    {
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
                    err[a][phase].push(e - t);
                }
            }
        }
    }
    for (a, name) in ["x", "y", "z"].into_iter().enumerate() {
        for (p, phase) in ["stance", "swing"].into_iter().enumerate() {
            if let Some(e) = error_stats(name, phase, std::mem::take(&mut err[a][p])) {
                s.force_error.push(e);
            }
        }
    }
    // Loop timing.
    s.loop_stats = LoopStats {
        period_s,
        wake_latency_us: four(cycles.iter().map(|c| c.wake_latency_us as f64).collect()),
        compute_us: four(cycles.iter().map(|c| c.compute_us as f64).collect()),
        overruns: cycles.iter().map(|c| c.overruns).max().unwrap_or(0),
        compute_over_period: cycles
            .iter()
            .filter(|c| period_s > 0.0 && c.compute_us as f64 * 1e-6 > period_s)
            .count(),
    };
    // Modes, faults, drops.
    for w in cycles.windows(2) {
        *s.mode_time_s.entry(mode_name(w[0].mode)).or_default() += w[1].time_s - w[0].time_s;
        s.cycle_gaps += w[1].cycle.saturating_sub(w[0].cycle + 1);
    }
    let mut prev = 0;
    for c in cycles {
        if c.fault != 0 {
            if c.fault != prev {
                s.faults.push(FaultSpan {
                    code: c.fault,
                    name: fault_name(c.fault),
                    from_s: c.time_s,
                    cycles: 0,
                });
            }
            if let Some(f) = s.faults.last_mut() {
                f.cycles += 1;
            }
        }
        prev = c.fault;
    }
    s.dropped = cycles.iter().map(|c| c.dropped).max().unwrap_or(0);
    s.events_lost = cycles.iter().map(|c| c.events_lost as u64).sum();
    s
}
