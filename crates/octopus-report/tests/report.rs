//! End-to-end: logs with known content (written with the telemetry crate's
//! own writer) and a short simulated walk, turned into reports; every number
//! checked against what was put into the log.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use octopus_report::{
    FigureKind, ReportError, ReportOptions, analyze, generate, generate_from, planned_figures,
};
use octopus_telemetry::{CycleRecord, EventRecord, LogWriter, TruthRecord, read_log};

mod legacy;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("octopus-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn small() -> ReportOptions {
    ReportOptions {
        width_px: 640,
        height_px: 360,
        ..ReportOptions::default()
    }
}

/// Decodes a PNG and returns (width, height, share of non-white pixels).
fn decode(path: &Path) -> (u32, u32, f64) {
    let f = std::fs::File::open(path).unwrap();
    let mut r = png::Decoder::new(f).read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    let px = &buf[..info.buffer_size()];
    let ink = px.chunks(3).filter(|p| p != &[255, 255, 255]).count();
    (info.width, info.height, ink as f64 / (px.len() / 3) as f64)
}

const N: u64 = 3000;
const DROPPED: std::ops::Range<u64> = 2500..2505;

/// True contact of leg `leg` (1-6) at cycle `i` in the synthetic run.
fn contact(leg: u8, i: u64) -> u8 {
    match leg {
        5 if (500..1000).contains(&i) => 0,
        4 if (1200..1500).contains(&i) || (1600..1800).contains(&i) => 0,
        4 if (1500..1600).contains(&i) => 3,
        4 if i >= 1800 => 2,
        6 if (600..800).contains(&i) => 0,
        _ => 1,
    }
}

fn synthetic_record(i: u64) -> CycleRecord {
    let t = i as f64 * 1e-3;
    let mut r = CycleRecord {
        cycle: i,
        time_s: t,
        mode: 2,
        wake_latency_us: (i % 100) as f32,
        compute_us: 120.0,
        overruns: if i >= 2000 { 3 } else { 0 },
        dropped: if i >= DROPPED.end { 5 } else { 0 },
        ..Default::default()
    };
    let mut truth = TruthRecord {
        body_position_m: [0.0, 0.85, -0.1 * t],
        ..Default::default()
    };
    for leg in 1..=6u8 {
        let l = (leg - 1) as usize;
        let c = contact(leg, i);
        truth.contact[l] = c;
        truth.foot_force_n[l] = [0.0, if c != 0 { 900.0 } else { 0.0 }, 0.0];
        truth.foot_position_world_m[l] = [0.0, if c == 2 { 0.1 } else { 0.0 }, 0.0];
        let err = if c != 0 {
            10.0
        } else if i % 2 == 0 {
            4.0
        } else {
            -4.0
        };
        r.foot_force_n[l] = [0.0, truth.foot_force_n[l][1] + err, 0.0];
        r.foot_position_m[l] = [0.3, -0.85 + 0.05 * (t * 3.0).sin(), -0.1 * l as f64];
        for a in 0..3 {
            r.current_a[l * 3 + a] = (a as f64 + 1.0) * (t * 2.0).cos();
        }
    }
    r.truth = Some(truth);
    let ev = |leg, kind| EventRecord {
        leg,
        kind,
        value: 0.0,
    };
    match i {
        1030 => r.push_event(ev(5, "touchdown")),
        1545 => r.push_event(ev(4, "obstacle")),
        1860 => r.push_event(ev(4, "touchdown")),
        700 => r.push_event(ev(6, "touchdown")),
        2200 => r.push_event(ev(2, "touchdown")),
        1000 | 2000 => r.push_event(ev(0, "step_done")),
        _ => {}
    }
    if i >= 2990 {
        r.fault = 20;
        if i == 2990 {
            r.push_event(EventRecord {
                leg: 0,
                kind: "bus_fault",
                value: 20.0,
            });
        }
    }
    r
}

fn write_log(path: &Path, records: impl Iterator<Item = CycleRecord>) {
    let mut meta = BTreeMap::new();
    meta.insert("scenario".to_string(), "synthetic".to_string());
    let mut w = LogWriter::create(path, &meta).unwrap();
    for r in records {
        w.write(&r).unwrap();
    }
    w.finish().unwrap();
}

fn synthetic_records() -> Vec<CycleRecord> {
    (0..N)
        .filter(|i| !DROPPED.contains(i))
        .map(synthetic_record)
        .collect()
}

#[test]
fn a_synthetic_log_gives_every_figure_and_the_numbers_put_into_it() {
    let dir = temp_dir("synthetic");
    let log = dir.join("run.mcap");
    let records = synthetic_records();
    write_log(&log, records.iter().copied());
    let out = dir.join("report");
    let opts = small();
    let rep = generate(&log, &out, &opts).unwrap();

    // Every figure, a PNG of the requested size with something drawn.
    let planned = planned_figures(&opts);
    assert_eq!(
        planned.len(),
        7,
        "y and z: position, acceleration, force; leg 5 currents"
    );
    assert_eq!(rep.figures.len(), planned.len());
    let md = std::fs::read_to_string(&rep.summary_path).unwrap();
    for (f, kind) in rep.figures.iter().zip(&planned) {
        assert_eq!(f.kind, *kind);
        let (w, h, ink) = decode(&f.path);
        assert_eq!((w, h), (640, 360), "{}", f.path.display());
        assert!(
            ink > 0.02,
            "{}: only {ink} of the pixels drawn",
            f.path.display()
        );
        let name = kind.file_name();
        assert!(md.contains(&format!("]({name})")), "summary embeds {name}");
    }
    for n in [14, 15, 16, 17, 18, 19, 20] {
        assert!(
            rep.figures.iter().any(|f| f.kind.paper_figure() == Some(n)),
            "paper figure {n}"
        );
    }

    let s = &rep.stats;
    // Duration and distance from the records themselves.
    let (first, last) = (records.first().unwrap(), records.last().unwrap());
    assert_eq!(s.cycles, records.len());
    assert!((s.duration_s - (last.time_s - first.time_s)).abs() < 1e-12);
    let dz = last.truth.unwrap().body_position_m[2] - first.truth.unwrap().body_position_m[2];
    assert!((s.distance_forward_m.unwrap() - (-dz)).abs() < 1e-12);
    assert!((s.distance_forward_m.unwrap() - 0.2999).abs() < 1e-9);
    assert!(md.contains("0.300 m"), "distance in the summary");

    // Event counts per leg as written.
    let count = |leg: u8, kind: &str| {
        records
            .iter()
            .flat_map(|r| r.events())
            .filter(|e| e.leg == leg && e.kind == kind)
            .count()
    };
    for l in &s.legs {
        assert_eq!(l.touchdowns, count(l.leg, "touchdown"), "leg {}", l.leg);
        assert_eq!(l.obstacles, count(l.leg, "obstacle"), "leg {}", l.leg);
    }
    // Latencies: onset at 1000 → event at 1030; side onset 1500 → 1545;
    // box-top onset 1800 → 1860.
    let leg = |n: u8| &s.legs[n as usize - 1];
    let l5 = &leg(5).touchdown_latency;
    assert_eq!((l5.onsets, l5.latencies_s.len(), l5.missed()), (1, 1, 0));
    assert!((l5.latencies_s[0] - 0.030).abs() < 1e-9);
    let l4 = &leg(4).obstacle_latency;
    assert_eq!((l4.onsets, l4.latencies_s.len()), (1, 1));
    assert!((l4.latencies_s[0] - 0.045).abs() < 1e-9);
    let t4 = &leg(4).touchdown_latency;
    assert_eq!((t4.onsets, t4.latencies_s.len()), (1, 1));
    assert!((t4.latencies_s[0] - 0.060).abs() < 1e-9);
    // Leg 6: an event while truly in the air (false), then an onset never reported.
    let l6 = &leg(6).touchdown_latency;
    assert_eq!((l6.onsets, l6.missed(), l6.false_events), (1, 1, 1));
    // Leg 2: an event on a foot that was down all along.
    assert_eq!(leg(2).touchdown_latency.events_in_contact, 1);
    assert_eq!(leg(2).touchdown_latency.onsets, 0);
    assert!(
        md.contains("| 5 | 1 | 1 | 0 | 30.0 | 30.0 | 30.0 | 0 | 0 | 0 |"),
        "{md}"
    );

    // Climbing: leg 4 ends on the box top, 0.1 m up; the others stay on the ground.
    assert_eq!(leg(4).final_true_contact, Some(2));
    assert!((leg(4).climb_m.unwrap() - 0.1).abs() < 1e-12);
    assert_eq!(leg(5).final_true_contact, Some(1));
    assert!(md.contains("Feet ending on a box top: legs 4."));

    // Estimation error: +10 N in stance, ±4 N in swing, on y only.
    let stance_samples: usize = records
        .iter()
        .map(|r| r.truth.unwrap().contact.iter().filter(|c| **c != 0).count())
        .sum();
    let swing_samples = records.len() * 6 - stance_samples;
    let y_stance = s
        .force_error
        .iter()
        .find(|e| e.axis == "y" && e.phase == "stance")
        .unwrap();
    assert_eq!(y_stance.samples, stance_samples);
    for v in [
        y_stance.mean_n,
        y_stance.rms_n,
        y_stance.p50_abs_n,
        y_stance.max_abs_n,
    ] {
        assert!((v - 10.0).abs() < 1e-9, "{y_stance:?}");
    }
    let y_swing = s
        .force_error
        .iter()
        .find(|e| e.axis == "y" && e.phase == "swing")
        .unwrap();
    assert_eq!(y_swing.samples, swing_samples);
    assert!((y_swing.rms_n - 4.0).abs() < 1e-9 && (y_swing.max_abs_n - 4.0).abs() < 1e-9);
    let x_stance = s.force_error.iter().find(|e| e.axis == "x").unwrap();
    assert_eq!(x_stance.rms_n, 0.0);

    // Loop statistics, faults and drops as written.
    let mean_wake = records
        .iter()
        .map(|r| r.wake_latency_us as f64)
        .sum::<f64>()
        / records.len() as f64;
    assert!((s.loop_stats.wake_latency_us[0] - mean_wake).abs() < 1e-9);
    assert_eq!(s.loop_stats.wake_latency_us[3], 99.0);
    assert_eq!(s.loop_stats.compute_us[3], 120.0);
    assert_eq!(s.loop_stats.overruns, 3);
    assert!((s.loop_stats.period_s - 1e-3).abs() < 1e-12);
    assert_eq!(s.faults.len(), 1);
    assert_eq!((s.faults[0].code, s.faults[0].cycles), (20, 10));
    assert_eq!(s.faults[0].name, "bus_fault");
    assert!((s.faults[0].from_s - 2.990).abs() < 1e-12);
    assert_eq!((s.dropped, s.cycle_gaps), (5, 5));
    assert!(md.contains("telemetry records dropped (ring full): 5"));
    assert!(md.contains("fault 20 (bus_fault) from 2.990 s for 10 cycles"));
    assert!(s.truncated.is_none());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn legs_and_axes_are_selectable() {
    let dir = temp_dir("select");
    let log = dir.join("run.mcap");
    write_log(&log, (0..400).map(synthetic_record));
    let opts = ReportOptions {
        legs: vec![1, 2],
        axes: vec![octopus_report::Axis::X],
        current_legs: vec![1, 3],
        ..small()
    };
    let rep = generate(&log, &dir.join("r"), &opts).unwrap();
    let names: Vec<String> = rep.figures.iter().map(|f| f.kind.file_name()).collect();
    assert_eq!(
        names,
        [
            "foot-position-x.png",
            "foot-acceleration-x.png",
            "foot-force-x.png",
            "motor-currents-leg1.png",
            "motor-currents-leg3.png"
        ]
    );
    assert!(rep.figures.iter().all(|f| f.path.exists()));
    assert!(matches!(rep.figures[3].kind, FigureKind::MotorCurrents(1)));
    let e = generate(
        &log,
        &dir.join("r2"),
        &ReportOptions {
            legs: vec![0],
            ..small()
        },
    )
    .unwrap_err();
    assert!(
        matches!(e, ReportError::InvalidOption { option: "legs", .. }),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn corrupted_logs_give_clear_errors_and_a_cut_log_reports_what_it_holds() {
    let dir = temp_dir("broken");
    let full = dir.join("full.mcap");
    // Several 1 MiB chunks, so a cut leaves complete chunks before it.
    write_log(
        &full,
        (0..6000)
            .map(|i| synthetic_record(i % N))
            .enumerate()
            .map(|(k, mut r)| {
                r.cycle = k as u64;
                r.time_s = k as f64 * 1e-3;
                r.dropped = 0;
                r
            }),
    );
    let bytes = std::fs::read(&full).unwrap();

    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let rep = generate(&cut, &dir.join("cut-report"), &small()).unwrap();
    let s = &rep.stats;
    assert!(s.truncated.is_some(), "a cut log says so");
    assert!(s.cycles > 0 && s.cycles < 6000, "{}", s.cycles);
    assert_eq!(
        s.cycle_range,
        (0, s.cycles as u64 - 1),
        "contiguous from the start"
    );
    assert_eq!(rep.figures.len(), 7);
    for f in &rep.figures {
        assert_eq!(decode(&f.path).0, 640);
    }
    let md = std::fs::read_to_string(&rep.summary_path).unwrap();
    assert!(md.contains("the log is truncated"), "{md}");
    assert!(md.contains(&format!("covers the {} cycles", s.cycles)));

    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"definitely not an MCAP file").unwrap();
    let e = generate(&junk, &dir.join("j"), &small())
        .unwrap_err()
        .to_string();
    assert!(e.contains("junk.mcap") && e.contains("magic"), "{e}");

    let head = dir.join("head.mcap");
    std::fs::write(&head, &bytes[..64]).unwrap();
    let e = generate(&head, &dir.join("h"), &small())
        .unwrap_err()
        .to_string();
    assert!(e.contains("head.mcap"), "{e}");

    let empty = dir.join("empty.mcap");
    write_log(&empty, std::iter::empty());
    let e = generate(&empty, &dir.join("e"), &small()).unwrap_err();
    assert!(matches!(e, ReportError::Empty { .. }), "{e}");
    assert!(e.to_string().contains("empty.mcap") && e.to_string().contains("no control cycle"));

    let e = generate(&dir.join("missing.mcap"), &dir.join("m"), &small())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing.mcap") && e.contains("cannot read"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_log_without_truth_reports_what_the_robot_knows_and_says_what_it_cannot() {
    let dir = temp_dir("notruth");
    let log = dir.join("robot.mcap");
    let records: Vec<CycleRecord> = (0..1500)
        .map(|i| {
            let mut r = synthetic_record(i);
            r.truth = None;
            r
        })
        .collect();
    write_log(&log, records.iter().copied());
    let rep = generate(&log, &dir.join("r"), &small()).unwrap();
    let s = &rep.stats;
    assert!(!s.has_truth);
    assert_eq!(s.distance_forward_m, None);
    assert!(s.force_error.is_empty());
    assert!(
        s.legs
            .iter()
            .all(|l| l.final_true_contact.is_none() && l.climb_m.is_none())
    );
    // The detector's own events are still counted.
    assert_eq!(s.legs[4].touchdowns, 1);
    assert_eq!(s.legs[4].touchdown_latency.onsets, 0);
    assert_eq!(rep.figures.len(), 7);
    let md = std::fs::read_to_string(&rep.summary_path).unwrap();
    assert!(md.contains("distance walked: unknown (no simulator truth"));
    assert!(md.contains("latencies cannot be measured"));
    assert!(md.contains("the estimate cannot be checked"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The streamed report states the numbers the analysis of the whole decoded
/// log did before streaming ([`legacy::analyze`]), and writes the same
/// summary and figures as [`generate_from`] over the decoded log: on the
/// synthetic run (truth, drops, a fault), a cut copy of a longer one, a run
/// without truth, and with a plotted time window.
#[test]
fn streaming_the_log_changes_no_number_summary_or_figure() {
    let dir = temp_dir("streaming");
    let full = dir.join("run.mcap");
    write_log(&full, synthetic_records().into_iter());
    let long = dir.join("long.mcap");
    write_log(
        &long,
        (0..6000)
            .map(|i| synthetic_record(i % N))
            .enumerate()
            .map(|(k, mut r)| {
                r.cycle = k as u64;
                r.time_s = k as f64 * 1e-3;
                r
            }),
    );
    let bytes = std::fs::read(&long).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let no_truth = dir.join("robot.mcap");
    write_log(
        &no_truth,
        (0..1500).map(|i| {
            let mut r = synthetic_record(i);
            r.truth = None;
            r
        }),
    );
    let window = ReportOptions {
        time_window_s: Some((0.9, 2.1)),
        ..small()
    };
    for (log, opts) in [
        (&full, small()),
        (&cut, small()),
        (&no_truth, small()),
        (&full, window),
    ] {
        let contents = read_log(log).unwrap();
        let reference = legacy::analyze(&contents);
        assert!(reference.cycles > 0);
        // The legacy analyser predates the attitude estimate (issue 14):
        // compare everything else.
        let without_attitude = |mut s: octopus_report::RunStats| {
            s.attitude_error.clear();
            s
        };
        assert_eq!(
            without_attitude(analyze(&contents)),
            reference,
            "{}",
            log.display()
        );
        let streamed = generate(log, &dir.join("streamed"), &opts).unwrap();
        assert_eq!(
            without_attitude(streamed.stats),
            reference,
            "{}",
            log.display()
        );
        let whole = generate_from(&contents, log, &dir.join("whole"), &opts).unwrap();
        let read = |p: &Path| std::fs::read(p).unwrap();
        assert_eq!(read(&streamed.summary_path), read(&whole.summary_path));
        assert_eq!(streamed.figures.len(), whole.figures.len());
        for (a, b) in streamed.figures.iter().zip(&whole.figures) {
            assert_eq!(a.title, b.title);
            assert!(
                read(&a.path) == read(&b.path),
                "{} differs",
                a.path.display()
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
