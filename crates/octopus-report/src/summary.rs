//! The Markdown summary: the run's numbers and the figures embedded.

use std::fmt::Write;
use std::path::Path;

use std::collections::BTreeMap;

use octopus_telemetry::EventMsg;

use crate::analysis::{Latency, RunStats};
use crate::{FigureFile, ReportOptions};

/// Event kinds the controller emits on a fault (see docs/telemetry.md).
const FAULT_EVENTS: &[&str] = &[
    "drive_fault",
    "enable_timeout",
    "bus_fault",
    "forward_kinematics_failed",
    "inverse_kinematics_failed",
    "obstacle_too_high",
    "leg_halted",
    "gait_halted",
    "motion_aborted",
];

fn opt(v: Option<f64>, digits: usize, unit: &str) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}{unit}"),
        _ => "–".to_string(),
    }
}

fn ms(v: Option<f64>) -> String {
    opt(v.map(|s| s * 1e3), 1, "")
}

fn contact_name(c: Option<u32>) -> &'static str {
    match c {
        Some(0) => "none",
        Some(1) => "ground",
        Some(2) => "box top",
        Some(3) => "box side",
        Some(_) => "unknown",
        None => "–",
    }
}

fn latency_row(out: &mut String, leg: u8, l: &Latency) {
    let _ = writeln!(
        out,
        "| {leg} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        l.onsets,
        l.latencies_s.len(),
        l.missed(),
        ms(l.mean_s()),
        ms(l.min_s()),
        ms(l.max_s()),
        l.events_in_contact,
        l.false_events,
        l.in_gaps
    );
}

/// The whole summary text: `metadata` and `events` (all of them, file
/// order) are the log's.
pub fn markdown(
    log: &Path,
    metadata: &BTreeMap<String, String>,
    events: &[EventMsg],
    s: &RunStats,
    figures: &[FigureFile],
    opts: &ReportOptions,
) -> String {
    let mut o = String::new();
    let name = log.file_name().map_or_else(
        || log.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let _ = writeln!(o, "# Run report: {name}\n");
    let _ = writeln!(o, "Log: `{}`\n", log.display());
    if s.dropped > 0 || s.cycle_gaps > 0 {
        let total = s.cycles as u64 + s.cycle_gaps;
        let _ = writeln!(
            o,
            "> **Warning: {} of {total} cycle records are missing ({:.1} %)**: the loop \
             dropped telemetry (ring full). Curves are broken where records are missing, \
             and events of missing cycles are lost.\n",
            s.cycle_gaps,
            100.0 * s.cycle_gaps as f64 / total.max(1) as f64
        );
    }
    if let Some(t) = &s.truncated {
        let _ = writeln!(
            o,
            "> **Warning: the log is truncated or corrupted** ({t}). This report covers \
             the {} cycles that could be read (cycles {}–{}).\n",
            s.cycles, s.cycle_range.0, s.cycle_range.1
        );
    }
    if !metadata.is_empty() {
        let _ = writeln!(o, "| metadata | value |\n|---|---|");
        for (k, v) in metadata {
            let _ = writeln!(o, "| {k} | {} |", v.replace('|', "\\|"));
        }
        o.push('\n');
    }

    let _ = writeln!(o, "## Run\n");
    let _ = writeln!(
        o,
        "- cycles: {} (cycle {}–{})",
        s.cycles, s.cycle_range.0, s.cycle_range.1
    );
    let _ = writeln!(o, "- duration: {:.3} s", s.duration_s);
    match (s.distance_forward_m, s.body_displacement_m, s.path_length_m) {
        (Some(d), Some(b), Some(p)) => {
            let _ = writeln!(
                o,
                "- distance walked forward (simulator truth, −Δz of the body): {d:.3} m"
            );
            let _ = writeln!(
                o,
                "- body displacement (x, y, z world): ({:+.3}, {:+.3}, {:+.3}) m; horizontal path {p:.3} m",
                b[0], b[1], b[2]
            );
        }
        _ => {
            let _ = writeln!(
                o,
                "- distance walked: unknown (no simulator truth; the robot has no body position sensor)"
            );
        }
    }
    let modes: Vec<String> = s
        .mode_time_s
        .iter()
        .map(|(m, t)| format!("{m} {t:.2} s"))
        .collect();
    let _ = writeln!(o, "- time per mode: {}", modes.join(", "));
    let steps = s.event_counts.get("step_done").copied().unwrap_or(0);
    let _ = writeln!(o, "- tripod steps completed: {steps}\n");

    if !s.attitude_error.is_empty() {
        let _ = writeln!(
            o,
            "## Body attitude estimate\n\nEstimate (foot-force gravity fused with stance-feet \
             odometry, no IMU) minus the simulator's true attitude, drives enabled. Yaw has no \
             absolute reference: its row is the drift since the first sample.\n\n\
             | angle | samples | mean (deg) | RMS (deg) | max abs (deg) | max true abs (deg) |\n\
             |---|---|---|---|---|---|"
        );
        for e in &s.attitude_error {
            let _ = writeln!(
                o,
                "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |",
                e.angle, e.samples, e.mean_deg, e.rms_deg, e.max_abs_deg, e.max_true_abs_deg
            );
        }
        let _ = writeln!(o);
    }
    let _ = writeln!(o, "## Obstacles climbed\n");
    if s.has_truth {
        let top: Vec<String> = s
            .legs
            .iter()
            .filter(|l| l.final_true_contact == Some(2))
            .map(|l| l.leg.to_string())
            .collect();
        let _ = writeln!(
            o,
            "Feet ending on a box top: {}.\n",
            if top.is_empty() {
                "none".to_string()
            } else {
                format!("legs {}", top.join(", "))
            }
        );
    }
    let _ = writeln!(
        o,
        "| leg | touchdowns | obstacles | back-off retries | final true contact | climb (m, truth) | touchdown height range (m, body) |\n|---|---|---|---|---|---|---|"
    );
    for l in &s.legs {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} |",
            l.leg,
            l.touchdowns,
            l.obstacles,
            l.retries,
            contact_name(l.final_true_contact),
            opt(l.climb_m, 3, ""),
            opt(l.touchdown_height_range_m, 3, "")
        );
    }
    let _ = writeln!(
        o,
        "\n*climb*: highest true foot height while supported (ground or box top) minus the \
         first supported height. *touchdown height range*: spread of the body-frame foot \
         heights at the gait's touchdowns.\n"
    );

    let _ = writeln!(o, "## Contact detection latency\n");
    if s.has_truth {
        let _ = writeln!(
            o,
            "From the simulator's true contact onset (after ≥ {:.0} ms without that contact) \
             to the detector's event, matched within {:.0} ms. *in contact*: events with no \
             onset of their own while the foot was in that contact (load rising on a foot \
             already down, e.g. at stand-up); *false*: events without that true contact; \
             *not measurable*: onsets with records missing between them and their event \
             (dropped telemetry), left out of the other columns.\n",
            crate::ONSET_SETTLE_S * 1e3,
            crate::MATCH_WINDOW_S * 1e3
        );
        for (title, pick) in [
            (
                "Touchdown (true ground or box-top contact → `touchdown`)",
                0usize,
            ),
            ("Obstacle (true box-side contact → `obstacle`)", 1),
        ] {
            let _ = writeln!(
                o,
                "{title}:\n\n| leg | onsets | detected | missed | mean (ms) | min (ms) | max (ms) | in contact | false | not measurable (log gap) |\n|---|---|---|---|---|---|---|---|---|---|"
            );
            for l in &s.legs {
                let lat = if pick == 0 {
                    &l.touchdown_latency
                } else {
                    &l.obstacle_latency
                };
                latency_row(&mut o, l.leg, lat);
            }
            o.push('\n');
        }
    } else {
        let _ = writeln!(
            o,
            "No simulator truth in this log: latencies cannot be measured.\n"
        );
    }

    let _ = writeln!(o, "## Force estimation error\n");
    if s.force_error.is_empty() {
        let _ = writeln!(
            o,
            "No simulator truth with the drives enabled: the estimate cannot be checked.\n"
        );
    } else {
        let _ = writeln!(
            o,
            "Estimated minus true force on the foot (body frame), all six legs, cycles with \
             the drives enabled. Stance: the foot truly touches something; swing: it does not.\n\n\
             | axis | phase | samples | mean (N) | RMS (N) | median abs (N) | p95 abs (N) | max abs (N) |\n|---|---|---|---|---|---|---|---|"
        );
        for e in &s.force_error {
            let _ = writeln!(
                o,
                "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                e.axis,
                e.phase,
                e.samples,
                e.mean_n,
                e.rms_n,
                e.p50_abs_n,
                e.p95_abs_n,
                e.max_abs_n
            );
        }
        o.push('\n');
    }

    let l = &s.loop_stats;
    let _ = writeln!(o, "## Control loop\n");
    let _ = writeln!(
        o,
        "- period: {:.3} ms (median of the record stamps)",
        l.period_s * 1e3
    );
    let _ = writeln!(
        o,
        "- wake-up latency: mean {:.1} µs, median {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        l.wake_latency_us[0], l.wake_latency_us[1], l.wake_latency_us[2], l.wake_latency_us[3]
    );
    let _ = writeln!(
        o,
        "- compute time: mean {:.1} µs, median {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} cycles longer than the period",
        l.compute_us[0], l.compute_us[1], l.compute_us[2], l.compute_us[3], l.compute_over_period
    );
    let _ = writeln!(o, "- overruns: {}", l.overruns);
    let _ = writeln!(
        o,
        "\n(A simulated run paced as fast as possible has no meaningful wake-up latency.)\n"
    );

    let _ = writeln!(o, "## Faults and drops\n");
    if s.faults.is_empty() {
        let _ = writeln!(o, "- faults: none");
    } else {
        for f in &s.faults {
            let _ = writeln!(
                o,
                "- fault {} ({}) from {:.3} s for {} cycles",
                f.code, f.name, f.from_s, f.cycles
            );
        }
    }
    let fault_events: Vec<String> = events
        .iter()
        .filter(|e| FAULT_EVENTS.contains(&e.kind.as_str()))
        .map(|e| {
            format!(
                "{} at {:.3} s (leg {}, value {})",
                e.kind, e.time_s, e.leg, e.value
            )
        })
        .collect();
    if !fault_events.is_empty() {
        let _ = writeln!(o, "- fault and give-up events: {}", fault_events.join("; "));
    }
    let _ = writeln!(o, "- telemetry records dropped (ring full): {}", s.dropped);
    let _ = writeln!(o, "- missing cycle numbers: {}", s.cycle_gaps);
    let _ = writeln!(
        o,
        "- events lost (more than fit a cycle): {}",
        s.events_lost
    );
    let _ = writeln!(
        o,
        "- log complete: {}\n",
        if s.truncated.is_some() {
            "no (truncated)"
        } else {
            "yes"
        }
    );

    let _ = writeln!(o, "## Events\n\n| kind | count |\n|---|---|");
    for (k, n) in &s.event_counts {
        let _ = writeln!(o, "| {k} | {n} |");
    }
    o.push('\n');

    let _ = writeln!(o, "## Figures\n");
    let _ = writeln!(
        o,
        "Legs {:?}; markers: ● touchdown detected, ▲ obstacle detected (faint vertical \
         line through the plot at each). Accelerations: the measured foot position \
         differentiated twice, a centred {:.0} ms moving average before each \
         differentiation. Dashed: simulator truth.\n",
        opts.legs,
        opts.accel_smoothing_s * 1e3
    );
    for f in figures {
        let file = f
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let _ = writeln!(o, "### {}\n\n![{}]({file})\n", f.title, f.title);
    }
    o
}
