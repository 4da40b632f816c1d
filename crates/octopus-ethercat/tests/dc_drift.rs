//! Per-cycle DC drift compensation against an emulated segment whose
//! clocks run 100 ppm fast, with time driven explicitly: the segment sees
//! every frame at a host time the test sets (a [`ManualClock`]), and the
//! test plays the control loop's pacer (next deadline = last + 1 ms + the
//! bus's correction) and its wake-up latency (a fixed pseudo-random
//! sequence: 0–20 µs, and 400 µs every 97th cycle). Nothing depends on how
//! long a cycle really takes. (Only the initial SYNC0 phase depends on when
//! start-up ran: ethercrab sets the DC offsets from the host's clock.) The
//! one real-time limit left, the frame timeout, is set far out of reach: a
//! frame that timed out would ride through without a DC reading and leave
//! one cycle uncorrected (seen once in CI with the 50 ms of the other tests).
//!
//! The lead of each process-data frame before the next SYNC0 is measured by
//! the segment itself from its SYNC0 registers (start time 0x0990, cycle
//! 0x09A0) when the LRW passes the reference clock.
//!
//! Hand-derived expectations: without compensation the frame slides
//! 100 ppm × 1 ms = 100 ns per cycle towards SYNC0, 100 ns × (N − 1) over N
//! cycles; with it the schedule's lead settles at `dc_sync0_lead_us` (each
//! frame then comes exactly its wake-up latency later) and the controller's
//! integral learns −100 ns per cycle.

mod common;

use common::*;
use octopus_bus::cia402::ControlWord;
use octopus_bus::{BusFeedback, DriveBus};
use octopus_ecat_emu::Segment;
use octopus_ethercat::{EmulatedLink, EthercatBus, EthercatConfig, LinkFaults, ManualClock};
use octopus_robot::RobotDescription;
use std::sync::{Arc, Mutex};

const PERIOD_NS: i64 = 1_000_000;
/// Segment clocks 100 ppm fast.
const DRIFT_PPB: i64 = 100_000;
/// From the control thread's wake-up to the frame passing the reference.
const TRANSIT_NS: u64 = 30_000;
const SETTLE: usize = 1000;
const MEASURED: usize = 5000;

struct Run {
    /// Lead of each frame before the next SYNC0, as the segment saw it (ns).
    leads_ns: Vec<i64>,
    /// The wake-up latency played in each cycle (ns).
    latencies_ns: Vec<u64>,
    bus: EthercatBus,
}

/// Wake-up latency of cycle `k` (ns): a fixed pseudo-random sequence.
fn latency_ns(k: usize, state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    if k % 97 == 96 {
        400_000
    } else {
        (*state >> 33) % 20_000
    }
}

/// The shared test timing with a frame timeout no stall of the shared
/// machine reaches (frames here are answered in-process at once).
fn dc_config() -> EthercatConfig {
    EthercatConfig {
        pdu_timeout_us: 5_000_000,
        startup_pdu_timeout_us: 5_000_000,
        ..test_config()
    }
}

fn run(config: EthercatConfig, cycles: usize, jitter: bool) -> Run {
    let desc = RobotDescription::octopus3();
    let (segment, _faults): (Arc<Mutex<Segment>>, _) = segment(&desc);
    segment.lock().unwrap().set_clock_rate_offset_ppb(DRIFT_PPB);
    let clock = Arc::new(ManualClock::new(10_000_000_000));
    let link = EmulatedLink::with_manual_clock(
        segment.clone(),
        Arc::new(LinkFaults::default()),
        clock.clone(),
    );
    let mut bus = EthercatBus::start(config, &desc, Box::new(link)).expect("start-up");
    let mut fb = BusFeedback::default();
    let cmds = bus.hold(ControlWord::DISABLE_VOLTAGE, &fb);
    // Whatever start-up left for the loop is not ours to apply.
    let _ = bus.cycle_correction_ns(0);
    let mut deadline_ns = clock.ns() + PERIOD_NS as u64;
    let mut leads_ns = Vec::with_capacity(cycles);
    let mut latencies_ns = Vec::with_capacity(cycles);
    let mut rng = 0x0C70_9005u64;
    for k in 0..cycles {
        let late_ns = if jitter { latency_ns(k, &mut rng) } else { 0 };
        latencies_ns.push(late_ns);
        clock.set_ns(deadline_ns + late_ns + TRANSIT_NS);
        bus.exchange(&cmds, &mut fb)
            .unwrap_or_else(|e| panic!("cycle {k}: {e}"));
        assert_eq!(
            bus.stats().ridden_through,
            0,
            "cycle {k}: a frame timed out (machine stalled > {} us?)",
            bus.config().pdu_timeout_us
        );
        let phase = segment
            .lock()
            .unwrap()
            .last_pdi_sync0_phase_ns()
            .expect("SYNC0 configured");
        let lead = PERIOD_NS - phase as i64;
        let correction_ns = bus.cycle_correction_ns(late_ns);
        if let Some(c) = bus.dc_cycle() {
            // ethercrab's view (FRMW time mod period) is the segment's.
            assert_eq!(c.lead_ns, lead, "cycle {k}");
        }
        leads_ns.push(lead);
        deadline_ns = (deadline_ns as i64 + PERIOD_NS + correction_ns) as u64;
    }
    Run {
        leads_ns,
        latencies_ns,
        bus,
    }
}

/// `d` wrapped into [−P/2, P/2): leads are only known modulo the period.
fn wrap_ns(d: i64) -> i64 {
    (d + PERIOD_NS / 2).rem_euclid(PERIOD_NS) - PERIOD_NS / 2
}

/// Total change of the lead, unwrapping jumps across SYNC0.
fn unwrapped_drift_ns(leads: &[i64]) -> i64 {
    leads.windows(2).map(|w| wrap_ns(w[1] - w[0])).sum()
}

#[test]
fn with_compensation_the_frame_stays_at_its_lead_before_sync0() {
    let _serial = serial();
    let config = dc_config();
    let want_ns = config.dc_sync0_lead_us as i64 * 1000;
    let r = run(config, SETTLE + MEASURED, true);
    assert!(r.bus.dc_compensating());
    // The schedule's lead: the frame's plus how late the thread woke.
    let worst = r.leads_ns[SETTLE..]
        .iter()
        .zip(&r.latencies_ns[SETTLE..])
        .map(|(l, late)| wrap_ns(l + *late as i64 - want_ns).abs())
        .max()
        .unwrap();
    eprintln!(
        "with compensation: lead {} ns at the start, worst schedule error {worst} ns over {MEASURED} cycles after {SETTLE}",
        r.leads_ns[0]
    );
    // Steady state of the PI loop is exact and the wake-up jitter is not
    // fed back. Left: the controller's integer dead band (< 5 ns) and the
    // latency itself, measured on the host clock but elapsing on the
    // segment's 100 ppm faster one: 400 µs × 100 ppm = 40 ns.
    assert!(worst <= 50, "schedule lead error up to {worst} ns");
    let c = r.bus.dc_cycle().expect("DC measurement");
    // The integral learned the rate: 100 ppm of 1 ms, earlier each cycle.
    assert!(
        (c.rate_correction_ns + 100).abs() <= 2,
        "learned {} ns/cycle",
        c.rate_correction_ns
    );
}

#[test]
fn without_compensation_the_frame_drifts_100_ns_per_cycle() {
    let _serial = serial();
    let config = EthercatConfig {
        dc_drift_compensation: false,
        ..dc_config()
    };
    let r = run(config, MEASURED, false);
    assert!(!r.bus.dc_compensating());
    assert_eq!(r.bus.dc_cycle(), None);
    let drift = unwrapped_drift_ns(&r.leads_ns);
    let expected = -100 * (MEASURED as i64 - 1);
    eprintln!(
        "without compensation: lead changed by {drift} ns over {MEASURED} cycles (expected {expected})"
    );
    // 100 ppm × 1 ms per cycle, to the rounding of the emulated clock.
    assert!((drift - expected).abs() <= 5, "drift {drift} ns");
}
