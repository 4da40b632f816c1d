//! Recovery off the real-time thread: while the segment is down or being
//! re-initialised the control loop keeps calling `exchange` at 1 kHz and
//! every call returns at once with the cause; the recovery thread brings
//! the segment back. Also the soak: repeated kill/restart and link-down
//! cycles, each followed by recovery and motion (`SOAK_CYCLES`, default 6
//! here; the documented full run is 100, docs/ethercat-soak.md).

mod common;

use common::*;
use octopus_bus::{AXIS_COUNT, BusError, BusFeedback, DriveBus, FaultKind};
use octopus_ethercat::{BusState, EthercatBus, EthercatConfig};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// What one paced run through an outage saw.
#[derive(Debug, Default)]
struct Record {
    cycles: u64,
    /// Exchanges that took longer than one period.
    over_period: u64,
    /// Longest exchange (µs).
    longest_us: u64,
    errors: Vec<BusError>,
}

/// Calls `exchange` every millisecond (absolute deadlines) until it
/// succeeds in OP, at most `limit`; returns the record, or None if the bus
/// did not come back.
fn paced_until_running(
    bus: &mut EthercatBus,
    fb: &mut BusFeedback,
    limit: Duration,
) -> Option<Record> {
    let period = Duration::from_millis(1);
    let start = Instant::now();
    let mut next = start;
    let mut rec = Record::default();
    loop {
        let t0 = Instant::now();
        let r = bus.exchange(&csp([fb.axes[0].position_m; AXIS_COUNT]), fb);
        let took = t0.elapsed();
        rec.cycles += 1;
        rec.longest_us = rec.longest_us.max(took.as_micros() as u64);
        if took > period {
            rec.over_period += 1;
        }
        match r {
            Ok(()) if bus.state() == BusState::Running => return Some(rec),
            Ok(()) => {}
            Err(e) => {
                if rec.errors.len() < 64 {
                    rec.errors.push(e);
                }
            }
        }
        if start.elapsed() > limit {
            eprintln!("not back after {limit:?}: {:?}", rec.errors.last());
            return None;
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

/// Re-enable, then a few hundred cycles of motion that must be followed.
fn move_a_little(bus: &mut EthercatBus, fb: &mut BusFeedback, target_m: f64) {
    bus.enable().expect("re-enable");
    let res = run(bus, target_m, 250, fb);
    assert!(
        res.iter().all(|x| x.is_ok()),
        "{:?}",
        res.iter().find(|x| x.is_err())
    );
    for (i, a) in fb.axes.iter().enumerate() {
        assert!(
            (a.position_m - target_m).abs() < 1e-4,
            "axis {i} at {}",
            a.position_m
        );
    }
}

/// With the production DC set-up (10 000 static sync frames) a
/// re-initialisation takes hundreds of milliseconds; before, it ran inside
/// `exchange` and stalled the loop for all of it.
fn heavy_reinit_config() -> EthercatConfig {
    EthercatConfig {
        dc_static_sync_iterations: 10_000,
        ..test_config()
    }
}

#[test]
fn a_segment_restart_never_stalls_the_control_loop() {
    let mut r = rig(heavy_reinit_config());
    r.bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    let _ = run(&mut r.bus, START_M, 20, &mut fb);
    let frames_before = r.bus.stats().max_frames_per_exchange;
    // Kill and restart: every drive back in INIT, mapping and DC lost.
    r.segment.lock().unwrap().power_cycle(|_| true);
    let back = Instant::now();
    let rec = paced_until_running(&mut r.bus, &mut fb, Duration::from_secs(30)).expect("recovered");
    let took = back.elapsed();
    let s = r.bus.stats();
    eprintln!(
        "restart: back in OP after {took:?} ({} cycles, {} over 1 ms, longest exchange {} us; \
         link back -> OP {:?} ms), {s:?}",
        rec.cycles,
        rec.over_period,
        rec.longest_us,
        r.bus.last_recovery_ms()
    );
    // The re-initialisation happened, on the recovery thread: no exchange
    // sent more than a probe and its cyclic frame (start-up sends
    // thousands).
    assert!(s.reinits >= 1, "{s:?}");
    assert_eq!(frames_before, 1);
    assert!(s.max_frames_per_exchange <= 2, "{s:?}");
    // Every outage cycle was answered with a cause (the AL state the
    // drives came back in, the step of start-up that failed), never a
    // bare "not running".
    assert!(
        rec.errors.iter().all(|e| !matches!(
            e,
            BusError::Backend(_)
                | BusError::Fault(octopus_bus::BusFault {
                    kind: FaultKind::Other(_),
                    ..
                })
        )),
        "an outage error without its cause: {:?}",
        rec.errors
    );
    move_a_little(&mut r.bus, &mut fb, START_M + 0.002);
}

#[test]
fn a_drive_missing_after_a_restart_is_named_until_it_is_back() {
    let mut r = rig(test_config());
    r.bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    let _ = run(&mut r.bus, START_M, 20, &mut fb);
    // The segment restarts without its 10th drive: 17 answer.
    r.segment.lock().unwrap().power_cycle(|i| i != 9);
    let start = Instant::now();
    let mut missing = None;
    while start.elapsed() < Duration::from_secs(20) {
        if let Err(BusError::Fault(f)) = r.bus.exchange(&csp([START_M; AXIS_COUNT]), &mut fb) {
            if let FaultKind::MissingDrive { found } = f.kind {
                missing = Some((f, found));
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (f, found) = missing.expect("the missing drive was never named");
    assert_eq!(found, 17);
    // By position: the line is one shorter, so the last position is empty.
    assert_eq!(f.position, Some(17));
    assert!(f.to_string().contains("only 17 SubDevices answer"), "{f}");
    assert!(r.bus.stats().failed_recoveries >= 1);
    let status = r.bus.bus_status().expect("status");
    assert_eq!(status.last_fault, Some(f));
    // The drive is back (replaced): the next attempt succeeds.
    {
        let desc = octopus_robot::RobotDescription::octopus3();
        let (fresh, _) = segment(&desc);
        let fresh = std::sync::Arc::try_unwrap(fresh)
            .ok()
            .unwrap()
            .into_inner()
            .unwrap();
        *r.segment.lock().unwrap() = fresh;
    }
    paced_until_running(&mut r.bus, &mut fb, Duration::from_secs(20)).expect("recovered");
    move_a_little(&mut r.bus, &mut fb, START_M + 0.002);
}

fn soak_cycles() -> usize {
    std::env::var("SOAK_CYCLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(6)
}

/// Each cycle does one of three things in turn: restarts the segment
/// (power cycle: every drive back in INIT, mapping and DC lost), takes the
/// link down for 300 ms (shorter than the drives' 500 ms watchdog: they
/// keep OP and the bus resumes), or for 800 ms (the watchdog drops every
/// drive to SAFE-OP + error 0x001B: acknowledged). Then it waits for
/// recovery (at most 20 s), re-enables and moves 2 mm. All must recover.
#[test]
fn soak_kill_restart_and_link_down_cycles_all_recover() {
    let n = soak_cycles();
    let mut r = rig(test_config());
    r.bus.enable().expect("enable");
    let mut fb = BusFeedback::default();
    let _ = run(&mut r.bus, START_M, 20, &mut fb);
    let bound = Duration::from_secs(20);
    let mut results: [Vec<(f64, f64)>; 3] = Default::default();
    let mut failed = Vec::new();
    let mut max_frames = 0;
    for i in 0..n {
        let kind = i % 3;
        if kind == 0 {
            r.segment.lock().unwrap().power_cycle(|_| true);
        } else {
            let outage = Duration::from_millis(if kind == 1 { 300 } else { 800 });
            r.link.down.store(true, Ordering::SeqCst);
            let down = Instant::now();
            while down.elapsed() < outage {
                let _ = r
                    .bus
                    .exchange(&csp([fb.axes[0].position_m; AXIS_COUNT]), &mut fb);
                std::thread::sleep(Duration::from_millis(1));
            }
            r.link.down.store(false, Ordering::SeqCst);
        }
        let t_back = Instant::now();
        match paced_until_running(&mut r.bus, &mut fb, bound) {
            Some(_) => {
                let to_op = t_back.elapsed().as_secs_f64() * 1e3;
                // Motion possible: drives enabled again.
                r.bus.enable().expect("re-enable");
                let to_motion = t_back.elapsed().as_secs_f64() * 1e3;
                results[kind].push((to_op, to_motion));
                let target = START_M + if i % 2 == 0 { 0.002 } else { -0.002 };
                move_a_little(&mut r.bus, &mut fb, target);
            }
            None => failed.push(i),
        }
        max_frames = max_frames.max(r.bus.stats().max_frames_per_exchange);
    }
    let summary = |v: &[(f64, f64)]| {
        let max_op = v.iter().map(|x| x.0).fold(0.0, f64::max);
        let max_motion = v.iter().map(|x| x.1).fold(0.0, f64::max);
        let mean_motion = v.iter().map(|x| x.1).sum::<f64>() / v.len().max(1) as f64;
        format!(
            "{} recovered, back -> OP max {max_op:.0} ms, back -> enabled mean {mean_motion:.0} ms max {max_motion:.0} ms",
            v.len()
        )
    };
    eprintln!(
        "SOAK {n} cycles | restart: {} | link down 300 ms: {} | link down 800 ms: {} | failed: {failed:?} | {:?}",
        summary(&results[0]),
        summary(&results[1]),
        summary(&results[2]),
        r.bus.stats()
    );
    assert!(
        failed.is_empty(),
        "cycles {failed:?} did not recover within {bound:?}"
    );
    assert_eq!(results.iter().map(Vec::len).sum::<usize>(), n);
    assert!(max_frames <= 2);
}
