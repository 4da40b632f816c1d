//! Measurements for docs/gait-results.md, not pass/fail checks: run with
//! `cargo test --release -p octopus-scenarios --test measurements -- --ignored --nocapture`.

use octopus_control::ControlCommand;
use octopus_kinematics::Vec3;
use octopus_scenarios::{Run, default_estimation, default_gait};
use octopus_sim::{Scenario, Surface, TerrainBox};

/// A single brick under the right legs, from z = -0.90 on, of each height:
/// does the walk step onto it?
#[test]
#[ignore]
fn highest_brick_stepped_onto() {
    for h in [0.20, 0.22, 0.24, 0.26, 0.28, 0.30, 0.32, 0.34] {
        let mut sc = Scenario::builtin("flat").unwrap();
        sc.terrain.boxes.push(TerrainBox {
            min_m: Vec3::new(0.15, 0.0, -3.0),
            max_m: Vec3::new(0.75, h, -0.9),
        });
        let mut r = Run::new(&sc, &default_estimation(), default_gait());
        r.enable_and_stand();
        r.monitored(
            ControlCommand::Walk {
                steps: 10,
                stride_m: Some(0.1),
                heading_rad: 0.0,
            },
            1_000_000,
        );
        let on_top: Vec<usize> = (3..6)
            .filter(|&i| matches!(r.truth().feet[i].surface, Some(Surface::BoxTop(_))))
            .map(|i| i + 1)
            .collect();
        eprintln!(
            "brick {h:.2} m: right feet on top {on_top:?}, steps {}, halt {:?}, retries {}, raises {}, fault {:?}, margin {:.3} m, roll {:.2}° pitch {:.2}°",
            r.ctl.snapshot(None).steps_done,
            r.halt_reason(),
            r.events_of("blocked_retry").count(),
            r.events_of("body_raised").count(),
            r.ctl.fault(),
            r.stats.min_margin_m,
            r.stats.max_roll_rad.to_degrees(),
            r.stats.max_pitch_rad.to_degrees(),
        );
    }
}

/// Flat-ground speed with the paper's speeds at several strides.
#[test]
#[ignore]
fn flat_speed() {
    for stride in [0.1, 0.15, 0.2] {
        let mut r = Run::builtin("flat");
        r.enable_and_stand();
        let (a, b) = r.monitored(
            ControlCommand::Walk {
                steps: 10,
                stride_m: Some(stride),
                heading_rad: 0.0,
            },
            1_000_000,
        );
        let d = -(b.position_m.z - a.position_m.z);
        let t = r.stats.cycles as f64 * 1e-3;
        eprintln!(
            "flat stride {stride} m: {d:.3} m in {t:.1} s = {:.4} m/s, halt {:?}, margin {:.3} m",
            d / t,
            r.halt_reason(),
            r.stats.min_margin_m
        );
    }
}

/// Touchdown detection latency: true first contact of a landing foot to
/// the controller's touchdown event, and true brick-side contact to the
/// obstacle event, on bricks-20cm.
#[test]
#[ignore]
fn detection_latencies() {
    let mut r = Run::builtin("bricks-20cm");
    r.enable_and_stand();
    r.monitor = true;
    r.command(ControlCommand::Walk {
        steps: 18,
        stride_m: None,
        heading_rad: 0.0,
    });
    let mut first_contact: [Option<u64>; 6] = [None; 6];
    let mut first_side: [Option<u64>; 6] = [None; 6];
    let mut was_air = [false; 6];
    let (mut td, mut ob) = (Vec::new(), Vec::new());
    let mut n = 0;
    loop {
        r.step();
        n += 1;
        let c = r.truth().cycle;
        for i in 0..6 {
            let f = r.truth().feet[i];
            if !f.in_contact {
                was_air[i] = true;
                first_contact[i] = None;
                first_side[i] = None;
            } else if was_air[i] && first_contact[i].is_none() {
                first_contact[i] = Some(c);
            }
            if f.on_box_side && first_side[i].is_none() {
                first_side[i] = Some(c);
            }
        }
        for e in r.last.events() {
            let i = e.leg as usize;
            if i == 0 {
                continue;
            }
            if e.kind == "touchdown" {
                if let Some(c0) = first_contact[i - 1] {
                    td.push(c - c0);
                }
                was_air[i - 1] = false;
            }
            if e.kind == "obstacle" {
                if let Some(c0) = first_side[i - 1] {
                    ob.push(c - c0);
                }
            }
        }
        if (n > 100 && r.ctl.at_rest()) || n > 1_000_000 {
            break;
        }
    }
    td.sort();
    ob.sort();
    eprintln!(
        "touchdown latency (ms, true contact -> event): n {}, min {:?}, median {:?}, max {:?}",
        td.len(),
        td.first(),
        td.get(td.len() / 2),
        td.last()
    );
    eprintln!(
        "obstacle latency (ms, true side contact -> event): n {}, values {:?}",
        ob.len(),
        ob
    );
}
