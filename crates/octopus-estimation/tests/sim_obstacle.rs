//! A swinging foot hitting a brick's side, against the simulator's ground
//! truth. One brick stands 0.04 m in front of each foot (0.15 m high); the
//! robot stands on five legs, lifts the sixth 0.08 m (foot centre below the
//! brick top) and swings it forward at the paper's 0.05 m/s until the
//! detector reports an obstacle (the leg then stops, as the paper's gait
//! does). Requirement (issue 4): the obstacle event within 20 ms of the first
//! cycle of true side contact, and no obstacle event in free swing.

#[path = "sim_support.rs"]
mod support;

use std::path::Path;

use octopus_estimation::{ContactEventKind, EstimationConfig, FilterKind};
use octopus_kinematics::Vec3;
use octopus_sim::{STANDING_FEET_BODY_M, Scenario};
use support::*;

const LIFT_M: f64 = 0.08;
const GAP_M: f64 = 0.04;
const SWING_M: f64 = 0.15;
const FOOT_RADIUS_M: f64 = 0.04;
const BRICK_HEIGHT_M: f64 = 0.15;

/// Flat ground with one brick in front of every foot of the standing pose
/// (the body starts level above the world origin, so world x, z = body x, z).
fn bricks_in_front() -> Scenario {
    let mut text = String::from("name = \"brick-in-front-of-each-foot\"\nseed = 7\n");
    for f in STANDING_FEET_BODY_M {
        let face_z = f[2] - FOOT_RADIUS_M - GAP_M;
        // 0.18 m wide, clear of the neighbouring feet.
        let (x0, x1) = (f[0] - 0.07, f[0] + 0.07);
        text.push_str(&format!(
            "[[terrain.boxes]]\nmin_m = [{x0}, 0.0, {}]\nmax_m = [{x1}, {BRICK_HEIGHT_M}, {face_z}]\n",
            face_z - 0.2
        ));
    }
    Scenario::from_toml_str(&text, Path::new("sim_obstacle.rs")).expect("valid scenario")
}

#[derive(Debug)]
struct Hit {
    leg: usize,
    /// First cycle of true side contact.
    contact_cycle: Option<u64>,
    /// The obstacle event.
    event_cycle: Option<u64>,
    /// Obstacle events before the true contact.
    early_events: usize,
    /// Largest |estimated force along the obstacle direction| in free swing (N).
    max_free_n: f64,
}

fn swing_into_brick(scenario: &Scenario, config: &EstimationConfig, leg: usize) -> Hit {
    let mut rig = Rig::new(scenario, config, &[]);
    let direction = rig.sensing.detector.obstacle_direction(leg);
    let mut hit = Hit {
        leg,
        contact_cycle: None,
        event_cycle: None,
        early_events: 0,
        max_free_n: 0.0,
    };
    let mut air_since = None;
    let mut observe = |s: &Sample| {
        let foot = &s.truth.feet[leg];
        if foot.on_box_side && hit.contact_cycle.is_none() {
            hit.contact_cycle = Some(s.cycle);
        }
        if foot.in_contact {
            air_since = None;
        } else if air_since.is_none() {
            air_since = Some(s.cycle);
        }
        // Free swing: in the air for 50 ms (the filters have forgotten the
        // support) and before the brick.
        if hit.contact_cycle.is_none() && air_since.is_some_and(|c| s.cycle > c + 50) {
            hit.max_free_n = hit
                .max_free_n
                .max(s.estimate.legs[leg].force_body_n.dot(&direction).abs());
        }
        for e in s
            .events
            .iter()
            .filter(|e| e.kind == ContactEventKind::Obstacle)
        {
            assert_eq!(e.leg, leg, "obstacle reported on a standing leg: {e}");
            if hit.contact_cycle.is_none() {
                hit.early_events += 1;
            } else {
                hit.event_cycle.get_or_insert(e.cycle);
            }
        }
    };
    rig.move_feet(
        &[leg],
        Vec3::new(0.0, LIFT_M, 0.0),
        SWING_SPEED_M_S,
        &mut |_, _| false,
        &mut observe,
    );
    rig.hold(300, &mut observe);
    rig.move_feet(
        &[leg],
        Vec3::new(0.0, 0.0, -SWING_M),
        SWING_SPEED_M_S,
        &mut |s, l| {
            s.events
                .iter()
                .any(|e| e.leg == l && e.kind == ContactEventKind::Obstacle)
        },
        &mut observe,
    );
    rig.hold(100, &mut observe);
    hit
}

fn run(name: &str, config: &EstimationConfig) -> Vec<Hit> {
    let scenario = bricks_in_front();
    let hits: Vec<Hit> = (0..6)
        .map(|leg| swing_into_brick(&scenario, config, leg))
        .collect();
    for h in &hits {
        println!(
            "{name}: leg {} ({}): side contact at {:?}, obstacle event {:?} ms later, {:.1} N max in free swing, {} early events",
            h.leg + 1,
            LEG_NAMES[h.leg],
            h.contact_cycle,
            h.event_cycle.zip(h.contact_cycle).map(|(e, c)| e - c),
            h.max_free_n,
            h.early_events
        );
    }
    for h in &hits {
        assert!(
            h.contact_cycle.is_some(),
            "leg {}: the foot reached the brick's side",
            h.leg + 1
        );
        assert_eq!(
            h.early_events,
            0,
            "leg {}: obstacle event in free swing",
            h.leg + 1
        );
        assert!(
            h.event_cycle.is_some(),
            "leg {}: obstacle never detected",
            h.leg + 1
        );
    }
    hits
}

fn latency_ms(h: &Hit) -> u64 {
    h.event_cycle.unwrap() - h.contact_cycle.unwrap()
}

/// With the paper's settings (41-tap FIR, 800 N) every hit is detected but
/// late: the FIR alone delays 20 ms and the side force takes about 50 ms to
/// reach 800 N at 0.05 m/s. Measured and bounded, not required.
#[test]
fn default_config_detects_every_brick_side_late() {
    for h in run("default (FIR 41, 800 N)", &EstimationConfig::default()) {
        let latency = latency_ms(&h);
        assert!(latency >= 20, "leg {}: {latency} ms", h.leg + 1);
        assert!(latency < 200, "leg {}: {latency} ms", h.leg + 1);
    }
}

/// The config that meets 20 ms: the 2nd-order Butterworth at 30 Hz, a 200 N
/// obstacle threshold (eight times the largest free-swing force along
/// the obstacle direction, 25 N measured) and no debounce — the same filter and debounce
/// as the touchdown test's. Measured: 300 N gives 18–20 ms (no margin), 400 N
/// 24–27 ms.
fn fast_obstacle_config() -> EstimationConfig {
    let mut config = EstimationConfig::default();
    config.filter.kind = FilterKind::Butterworth;
    config.filter.butterworth_cutoff_hz = 30.0;
    config.contact.obstacle_on_n = 200.0;
    config.contact.debounce_cycles = 1;
    config
}

#[test]
fn brick_side_detected_within_20_ms_with_butterworth_30_hz_200_n() {
    let config = fast_obstacle_config();
    for h in run("butterworth 30 Hz, 200 N", &config) {
        let latency = latency_ms(&h);
        assert!(
            latency <= 20,
            "leg {} ({}): obstacle detected {latency} ms after true side contact",
            h.leg + 1,
            LEG_NAMES[h.leg]
        );
        assert!(h.max_free_n < 0.5 * config.contact.obstacle_on_n);
    }
}

/// The same lift and swing on flat ground, nothing in the way: no obstacle
/// event on any leg, with either config.
#[test]
fn free_swing_reports_no_obstacle() {
    let scenario = Scenario::builtin("flat").unwrap();
    for config in [EstimationConfig::default(), fast_obstacle_config()] {
        for leg in 0..6 {
            let h = swing_into_brick(&scenario, &config, leg);
            assert!(h.contact_cycle.is_none());
            assert_eq!(h.early_events, 0, "leg {}: obstacle in free swing", leg + 1);
            assert!(h.max_free_n < 0.5 * config.contact.obstacle_on_n);
            println!(
                "free swing, {:?} filter: leg {} max {:.1} N along the obstacle direction",
                config.filter.kind,
                leg + 1,
                h.max_free_n
            );
        }
    }
}
