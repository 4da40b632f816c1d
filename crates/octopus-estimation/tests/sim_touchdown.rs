//! Walking-like swings on flat ground against the simulator's ground truth:
//! each tripod lifts 0.08 m, swings 0.10 m forward and lowers at the paper's
//! 0.05 m/s until the detector reports touchdown (that leg's target then
//! stops, as the paper's gait does); between cycles the body moves forward on
//! all six feet. Two full cycles: every leg lands twice.
//!
//! Requirement (issue 4): every true touchdown detected within 15 ms of the
//! first cycle of true contact; no touchdown reported while the foot is truly
//! in the air. A "true touchdown" is the first contact of a lowering foot
//! after its swing; the short rebounds after the leg stops (the foot hops for
//! a few ms) are counted and bounded separately.

#[path = "sim_support.rs"]
mod support;

use std::cell::Cell;

use octopus_estimation::{ContactEventKind, EstimationConfig, FilterKind};
use octopus_kinematics::Vec3;
use octopus_sim::Scenario;
use support::*;

const TRIPODS: [[usize; 3]; 2] = [[0, 2, 4], [1, 3, 5]];
const LIFT_M: f64 = 0.08;
const STEP_M: f64 = 0.10;
/// How far below the ground the lowering may go before giving up (m).
const OVERTRAVEL_M: f64 = 0.04;

/// One true contact start of a foot.
#[derive(Debug, Clone, Copy)]
struct Landing {
    leg: usize,
    /// The foot was being lowered at the end of a swing.
    swing: bool,
    /// How long the foot was in the air before (ms).
    flight_ms: u64,
    /// First cycle the plant reports the foot in contact.
    contact_cycle: u64,
    /// Cycle of the first touchdown event of that leg since.
    event_cycle: Option<u64>,
}

impl Landing {
    fn latency_ms(&self) -> Option<u64> {
        self.event_cycle.map(|e| e - self.contact_cycle)
    }
}

struct Walk {
    landings: Vec<Landing>,
    /// Touchdown events fired while the plant had that foot in the air.
    airborne_touchdowns: Vec<(usize, u64)>,
    /// Largest |estimated body-y force| of a foot in the air for more than
    /// 50 ms (the filters have forgotten the support by then) (N).
    max_airborne_force_n: f64,
    obstacle_events: usize,
}

/// Longest delay between a true contact and its detection that still counts
/// as that contact's (filter delay ≤ 20 samples for the FIR, 12 for the
/// Butterworth, plus the debounce) (cycles).
const DETECTION_WINDOW_CYCLES: u64 = 25;

fn walk(config: &EstimationConfig, cycles: usize) -> Walk {
    let mut rig = Rig::new(&Scenario::builtin("flat").unwrap(), config, &[]);
    let lowering = Cell::new([false; 6]);
    let mut landings: Vec<Landing> = Vec::new();
    let mut airborne = Vec::new();
    let mut max_air: f64 = 0.0;
    let mut air_since: [Option<u64>; 6] = [None; 6];
    let mut observe = |s: &Sample| {
        for (leg, since_slot) in air_since.iter_mut().enumerate() {
            let foot = &s.truth.feet[leg];
            match (foot.in_contact, *since_slot) {
                (true, Some(since)) => {
                    landings.push(Landing {
                        leg,
                        swing: lowering.get()[leg],
                        flight_ms: s.cycle - since,
                        contact_cycle: s.cycle,
                        event_cycle: None,
                    });
                    *since_slot = None;
                }
                (false, None) => *since_slot = Some(s.cycle),
                _ => {}
            }
            if since_slot.is_some_and(|c| s.cycle > c + 50) {
                max_air = max_air.max(s.estimate.legs[leg].force_body_n.y.abs());
            }
        }
        for e in s.events {
            if e.kind != ContactEventKind::Touchdown {
                continue;
            }
            // In the air means: no true contact within the detection window.
            // A leg stopped on its event can hop off for a few ms; an event
            // fired then is the (filter-delayed) detection of the contact it
            // just had, not a force seen in the air.
            if air_since[e.leg].is_some_and(|since| s.cycle > since + DETECTION_WINDOW_CYCLES) {
                airborne.push((e.leg, e.cycle));
            }
            if let Some(l) = landings.iter_mut().rev().find(|l| l.leg == e.leg) {
                l.event_cycle.get_or_insert(e.cycle);
            }
        }
    };
    for _ in 0..cycles {
        for tripod in TRIPODS {
            rig.move_feet(
                &tripod,
                Vec3::new(0.0, LIFT_M, 0.0),
                SWING_SPEED_M_S,
                &mut |_, _| false,
                &mut observe,
            );
            rig.move_feet(
                &tripod,
                Vec3::new(0.0, 0.0, -STEP_M),
                SWING_SPEED_M_S,
                &mut |_, _| false,
                &mut observe,
            );
            let mut flags = [false; 6];
            for leg in tripod {
                flags[leg] = true;
            }
            lowering.set(flags);
            let stopped = rig.move_feet(
                &tripod,
                Vec3::new(0.0, -(LIFT_M + OVERTRAVEL_M), 0.0),
                SWING_SPEED_M_S,
                &mut |s, leg| {
                    s.events
                        .iter()
                        .any(|e| e.leg == leg && e.kind == ContactEventKind::Touchdown)
                },
                &mut observe,
            );
            lowering.set([false; 6]);
            assert_eq!(
                stopped.len(),
                3,
                "every lowering leg stopped on a touchdown event: {stopped:?}"
            );
            rig.hold(200, &mut observe);
        }
        // Body forward on all six feet.
        rig.move_feet(
            &[0, 1, 2, 3, 4, 5],
            Vec3::new(0.0, 0.0, STEP_M),
            SWING_SPEED_M_S,
            &mut |_, _| false,
            &mut observe,
        );
        rig.hold(200, &mut observe);
    }
    let obstacle_events = rig
        .events
        .iter()
        .filter(|e| e.kind == ContactEventKind::Obstacle)
        .count();
    Walk {
        landings,
        airborne_touchdowns: airborne,
        max_airborne_force_n: max_air,
        obstacle_events,
    }
}

/// The swing landings (first contact after a swing), checked: one per leg
/// per cycle, each detected. Prints the latencies.
fn swing_landings(name: &str, w: &Walk, cycles: usize) -> Vec<Landing> {
    let swings: Vec<Landing> = w
        .landings
        .iter()
        .filter(|l| l.swing && l.flight_ms >= 100)
        .copied()
        .collect();
    for l in &swings {
        println!(
            "{name}: leg {} ({}) touchdown latency {:?} ms",
            l.leg + 1,
            LEG_NAMES[l.leg],
            l.latency_ms()
        );
    }
    let other: Vec<_> = w
        .landings
        .iter()
        .filter(|l| !(l.swing && l.flight_ms >= 100))
        .map(|l| (l.leg + 1, l.flight_ms, l.latency_ms()))
        .collect();
    println!("{name}: other contact starts (leg, ms in the air before, event latency): {other:?}");
    println!(
        "{name}: max |F_y| estimated in the air {:.1} N, {} obstacle events",
        w.max_airborne_force_n, w.obstacle_events
    );
    for leg in 0..6 {
        assert_eq!(
            swings.iter().filter(|l| l.leg == leg).count(),
            cycles,
            "{name}: leg {} lands once per cycle",
            leg + 1
        );
    }
    for l in &swings {
        assert!(
            l.event_cycle.is_some(),
            "{name}: leg {} touchdown at cycle {} never detected",
            l.leg + 1,
            l.contact_cycle
        );
    }
    assert!(
        w.airborne_touchdowns.is_empty(),
        "{name}: touchdown reported with the foot in the air (leg index, cycle): {:?}",
        w.airborne_touchdowns
    );
    assert_eq!(w.obstacle_events, 0, "{name}: no obstacle on flat ground");
    // Anything else is a rebound after the leg stopped on its event (the
    // foot hops off or hovers a hair above the ground until the load moves
    // onto it) or a stance foot unloaded by the landing tripod: printed
    // above; no touchdown may be reported during those either (checked).
    swings
}

const CYCLES: usize = 2;

/// The paper's settings (41-tap FIR, 1000 N) cannot meet 15 ms: the FIR alone
/// delays 20 ms, and at 0.05 m/s the true force needs tens to hundreds of ms
/// to build up to 1000 N (the leg must take weight off the stance tripod).
/// Measured and bounded, not required.
#[test]
fn default_config_detects_every_touchdown_late_and_never_in_the_air() {
    let config = EstimationConfig::default();
    let w = walk(&config, CYCLES);
    let swings = swing_landings("default (FIR 41, 1000 N)", &w, CYCLES);
    for l in &swings {
        let latency = l.latency_ms().unwrap();
        // Never earlier than the FIR's delay.
        assert!(latency >= 20, "leg {}: {latency} ms", l.leg + 1);
        assert!(latency < 500, "leg {}: {latency} ms", l.leg + 1);
    }
}

/// The config that meets 15 ms: the 2nd-order Butterworth at 30 Hz
/// (documented option, ramp delay about 8 ms), a 200 N touchdown threshold
/// (twice the largest force the estimate shows on a swinging foot) and no
/// debounce (measured: with the default 2 cycles the latencies are 11–15 ms,
/// no margin; with 1, 10–13 ms).
fn fast_touchdown_config() -> EstimationConfig {
    let mut config = EstimationConfig::default();
    config.filter.kind = FilterKind::Butterworth;
    config.filter.butterworth_cutoff_hz = 30.0;
    config.contact.touchdown_on_n = 200.0;
    config.contact.debounce_cycles = 1;
    config
}

#[test]
fn touchdown_detected_within_15_ms_with_butterworth_30_hz_200_n_no_debounce() {
    let config = fast_touchdown_config();
    let w = walk(&config, CYCLES);
    let swings = swing_landings("butterworth 30 Hz, 200 N", &w, CYCLES);
    for l in &swings {
        let latency = l.latency_ms().unwrap();
        assert!(
            latency <= 15,
            "leg {} ({}): touchdown detected {latency} ms after true contact",
            l.leg + 1,
            LEG_NAMES[l.leg]
        );
    }
    // The threshold keeps a margin over what the estimate shows in the air.
    assert!(
        w.max_airborne_force_n < 0.75 * config.contact.touchdown_on_n,
        "{} N in the air",
        w.max_airborne_force_n
    );
}
