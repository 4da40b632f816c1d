//! Flat ground on the perfect plant: stand up, walk, turn, walk sideways, sit.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{Sim, Terrain};
use octopus_gait::{GaitCommand, GaitEvent, GaitState, LegEvent};

fn assert_safe(sim: &Sim) {
    let m = &sim.metrics;
    assert!(
        m.max_target_violation.is_none(),
        "{:?}",
        m.max_target_violation
    );
    assert!(m.min_true_support >= 3, "support {}", m.min_true_support);
    assert_eq!(m.one_sided_cycles, 0);
    assert!(
        m.min_true_margin_m > 0.05,
        "true margin {}",
        m.min_true_margin_m
    );
    assert!(
        m.min_reported_margin_m > 0.05,
        "reported margin {}",
        m.min_reported_margin_m
    );
    assert!(sim.plant.max_slip_m < 1e-3, "slip {}", sim.plant.max_slip_m);
}

fn walk_flat(delay: usize) -> Sim {
    let mut sim = Sim::new(Terrain::default(), delay);
    sim.stand_up();
    let y0 = sim.plant.body_pos_m.y;
    assert!(
        (y0 - (0.85 + 0.04)).abs() < 2e-3,
        "standing body height {y0}"
    );
    let start = sim.plant.body_pos_m;
    let out = sim.run(
        GaitCommand::Walk {
            steps: 10,
            step_m: 0.1,
            heading_rad: 0.0,
        },
        300.0,
    );
    assert_eq!(out.state, GaitState::Standing);
    assert_eq!(out.steps_done, 10);
    assert_eq!(out.last_fault, None);
    let d = sim.plant.body_pos_m - start;
    // Forward is -z: 10 steps of 0.1 m.
    assert!((-d.z - 1.0).abs() < 0.05, "advance {}", -d.z);
    assert!(d.x.abs() < 0.01 && sim.plant.body_yaw_rad.abs() < 1e-3);
    assert!(sim.all_feet_on_something());
    // The body height is regulated back to the standing height.
    assert!(
        (sim.plant.body_pos_m.y - y0).abs() < 3e-3,
        "body y {}",
        sim.plant.body_pos_m.y
    );
    assert!(sim.metrics.lowest_body_y_m > y0 - 3e-3);
    // Every swing ended in a touchdown: 11 swings of 3 legs (10 + closing).
    let touchdowns = sim
        .metrics
        .leg_events
        .iter()
        .filter(|(_, _, e)| matches!(e, LegEvent::Touchdown { .. }))
        .count();
    assert_eq!(touchdowns, 33);
    assert_safe(&sim);
    sim
}

#[test]
fn ten_steps_forward_on_flat_ground() {
    let sim = walk_flat(0);
    assert!(
        sim.metrics.max_penetration_m < 1e-3,
        "{:?} {:?}",
        sim.metrics.max_penetration_m,
        sim.metrics.max_penetration_at
    );
    let secs = sim.metrics.cycles as f64 * common::DT_S;
    eprintln!(
        "flat: {} cycles, margin {:.3} m, {:.4} m/s",
        sim.metrics.cycles,
        sim.metrics.min_true_margin_m,
        1.0 / secs
    );
}

#[test]
fn ten_steps_with_20_cycles_of_detection_delay() {
    let sim = walk_flat(20);
    // 20 ms at 0.05 m/s: the foot goes at most about 1 mm past contact.
    assert!(
        sim.metrics.max_penetration_m < 1.5e-3,
        "penetration {}",
        sim.metrics.max_penetration_m
    );
}

#[test]
fn turn_90_degrees_in_place() {
    let mut sim = Sim::new(Terrain::default(), 20);
    sim.stand_up();
    let start = sim.plant.body_pos_m;
    let out = sim.run(
        GaitCommand::Turn {
            angle_rad: 90f64.to_radians(),
        },
        400.0,
    );
    assert_eq!(out.state, GaitState::Standing);
    assert_eq!(out.steps_done, 9);
    let yaw = sim.plant.body_yaw_rad.to_degrees();
    assert!((yaw - 90.0).abs() < 4.5, "yaw {yaw}");
    assert!((sim.plant.body_pos_m - start).xz().norm() < 0.02);
    assert_safe(&sim);
    // Turn right back.
    let out = sim.run(
        GaitCommand::Turn {
            angle_rad: -90f64.to_radians(),
        },
        400.0,
    );
    assert_eq!(out.state, GaitState::Standing);
    assert!(sim.plant.body_yaw_rad.to_degrees().abs() < 4.5);
}

#[test]
fn walk_sideways_left_and_backward() {
    let mut sim = Sim::new(Terrain::default(), 20);
    sim.stand_up();
    let start = sim.plant.body_pos_m;
    let out = sim.run(
        GaitCommand::Walk {
            steps: 4,
            step_m: 0.05,
            heading_rad: std::f64::consts::FRAC_PI_2,
        },
        200.0,
    );
    assert_eq!(out.state, GaitState::Standing);
    let d = sim.plant.body_pos_m - start;
    // Left is -x.
    assert!((-d.x - 0.2).abs() < 0.01 && d.z.abs() < 0.005, "{d:?}");
    let start = sim.plant.body_pos_m;
    let out = sim.run(
        GaitCommand::Walk {
            steps: 3,
            step_m: 0.1,
            heading_rad: std::f64::consts::PI,
        },
        200.0,
    );
    assert_eq!(out.state, GaitState::Standing);
    let d = sim.plant.body_pos_m - start;
    assert!((d.z - 0.3).abs() < 0.015, "{d:?}");
    assert_safe(&sim);
}

#[test]
fn stop_finishes_the_step_and_stands_on_six_legs() {
    let mut sim = Sim::new(Terrain::default(), 20);
    sim.stand_up();
    sim.gait
        .command(GaitCommand::Walk {
            steps: 10,
            step_m: 0.1,
            heading_rad: 0.0,
        })
        .unwrap();
    for _ in 0..3000 {
        sim.cycle();
    }
    sim.gait.command(GaitCommand::Stop).unwrap();
    let mut out = sim.cycle();
    while out.state == GaitState::Walking {
        out = sim.cycle();
    }
    assert_eq!(out.state, GaitState::Standing);
    assert_eq!(out.steps_done, 1);
    assert!(sim.all_feet_on_something());
    assert!(
        sim.metrics
            .gait_events
            .iter()
            .any(|(_, e)| *e == GaitEvent::CommandDone)
    );
    assert_safe(&sim);
}

#[test]
fn sit_down_returns_home() {
    let mut sim = Sim::new(Terrain::default(), 0);
    let home = sim.plant.feet_b_m;
    sim.stand_up();
    let out = sim.run(GaitCommand::SitDown, 30.0);
    assert_eq!(out.state, GaitState::Home);
    for i in 0..6 {
        assert!((sim.plant.feet_b_m[i] - home[i]).norm() < 0.01);
    }
    assert!(sim.metrics.max_target_violation.is_none());
}

/// Walking speed on flat ground for a few settings. Run with
/// `--ignored --nocapture`; the numbers go in the report.
#[test]
#[ignore]
fn report_walking_speed() {
    use octopus_gait::{GaitConfig, MotionLimits};
    let fast = MotionLimits {
        speed_m_s: 0.2,
        accel_m_s2: 1.0,
        decel_m_s2: 1.0,
    };
    let cases = [
        ("paper speeds, 0.10 m steps", GaitConfig::default(), 0.1),
        ("paper speeds, 0.15 m steps", GaitConfig::default(), 0.15),
        (
            "0.2 m/s swing (up, forward) and body, 0.05 m/s descent, 0.15 m steps",
            GaitConfig {
                swing: fast,
                body: fast,
                ..GaitConfig::default()
            },
            0.15,
        ),
    ];
    for (name, cfg, step) in cases {
        let mut sim = Sim::with_config(Terrain::default(), 20, cfg);
        sim.stand_up();
        let (c0, z0) = (sim.metrics.cycles, sim.plant.body_pos_m.z);
        let out = sim.run(
            GaitCommand::Walk {
                steps: 10,
                step_m: step,
                heading_rad: 0.0,
            },
            600.0,
        );
        let t = (sim.metrics.cycles - c0) as f64 * common::DT_S;
        let d = z0 - sim.plant.body_pos_m.z;
        eprintln!(
            "{name}: {:?}, {d:.3} m in {t:.1} s = {:.4} m/s, min margin {:.3} m",
            out.state,
            d / t,
            sim.metrics.min_true_margin_m
        );
    }
}
