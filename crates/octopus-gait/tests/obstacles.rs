//! Obstacles on the perfect plant: situations B and C, stepping onto one and
//! two layers of bricks, an obstacle too high, no ground, random obstacles.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{Brick, Sim, Terrain};
use octopus_gait::{GaitCommand, GaitEvent, GaitState, HaltReason, LegEvent, LegPhase};
use rand::{Rng, SeedableRng, rngs::SmallRng};

const RF: usize = 3;
const RM: usize = 4;

fn walk(sim: &mut Sim, steps: u32) -> octopus_gait::GaitOutputs {
    sim.run(
        GaitCommand::Walk {
            steps,
            step_m: 0.1,
            heading_rad: 0.0,
        },
        3000.0,
    )
}

/// Flat ground with `bricks`, the robot standing (feedback `delay` cycles late).
fn standing_on(bricks: Vec<Brick>, delay: usize) -> Sim {
    let mut sim = Sim::new(
        Terrain {
            bricks,
            ..Terrain::default()
        },
        delay,
    );
    sim.stand_up();
    sim
}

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
        m.min_true_margin_m > 0.0,
        "true margin {}",
        m.min_true_margin_m
    );
    assert!(m.min_reported_margin_m > 0.0);
    // Foot pushed into a brick side by at most the 20-cycle detection lag at
    // the swing speed (1 mm) plus rounding.
    assert!(
        m.max_penetration_m < 2e-3,
        "penetration {} at {:?}",
        m.max_penetration_m,
        m.max_penetration_at
    );
    assert!(
        sim.plant.max_slip_m < 1e-3,
        "slip {} leg {} cycle {}",
        sim.plant.max_slip_m,
        sim.plant.max_slip_leg,
        sim.plant.max_slip_step
    );
}

/// Foot `leg` stands on the top face of `b` (ground truth).
fn on_top(sim: &Sim, leg: usize, b: &Brick) -> bool {
    let w = sim.plant.feet_w_m[leg];
    sim.plant.pinned[leg]
        && (w.y - (b.max.y + sim.plant.foot_radius_m)).abs() < 4e-3
        && w.x > b.min.x
        && w.x < b.max.x
        && w.z > b.min.z
        && w.z < b.max.z
}

/// A brick under the right legs' track, its front face at world `z_front`.
fn right_brick(z_front: f64, length_m: f64, height_m: f64) -> Brick {
    Brick::new(0.15, 0.7, z_front, z_front - length_m, height_m)
}

#[test]
fn brick_10cm_in_front_of_the_right_front_leg_situation_b() {
    for delay in [0, 20] {
        brick_10cm(delay);
    }
}

fn brick_10cm(delay: usize) {
    let b = right_brick(-0.85, 2.0, 0.1);
    let mut sim = standing_on(vec![b], delay);
    let out = walk(&mut sim, 6);
    assert_eq!(out.state, GaitState::Standing, "{:?}", out.last_fault);
    assert_eq!(out.last_fault, None);
    assert!(sim.blocked_count(RF) >= 1, "RF never blocked");
    assert!(on_top(&sim, RF, &b), "RF at {:?}", sim.plant.feet_w_m[RF]);
    assert!(sim.all_feet_on_something());
    // The body rose with the feet on the brick: the highest stance foot is
    // back at the standing height.
    assert!(
        sim.plant.body_pos_m.y > 0.89 + 0.09,
        "body y {}",
        sim.plant.body_pos_m.y
    );
    assert_safe(&sim);
}

#[test]
fn two_layers_right_legs_step_onto_10_then_20_cm_situation_c() {
    for delay in [0, 20] {
        two_layers(delay);
    }
}

fn two_layers(delay: usize) {
    // The paper's experiment: one layer, then two (Fig. 13-20).
    let low = right_brick(-0.85, 0.5, 0.1);
    let high = right_brick(-1.35, 1.5, 0.2);
    let mut sim = standing_on(vec![low, high], delay);
    let out = walk(&mut sim, 10);
    assert_eq!(out.state, GaitState::Standing, "{:?}", out.last_fault);
    assert_eq!(out.steps_done, 10);
    assert!(
        on_top(&sim, RF, &high),
        "RF at {:?}",
        sim.plant.feet_w_m[RF]
    );
    assert!(on_top(&sim, RM, &low), "RM at {:?}", sim.plant.feet_w_m[RM]);
    assert!(sim.blocked_count(RF) >= 2);
    assert!(sim.blocked_count(RM) >= 1);
    assert!(sim.all_feet_on_something());
    assert_safe(&sim);
}

#[test]
fn single_20cm_brick_from_flat_ground_needs_repeated_back_offs_and_a_body_raise() {
    let b = right_brick(-0.85, 2.0, 0.2);
    let mut sim = standing_on(vec![b], 20);
    let out = walk(&mut sim, 10);
    assert_eq!(out.state, GaitState::Standing, "{:?}", out.last_fault);
    // Situation C: more than one back-off in one swing of RF.
    let max_retry = sim
        .metrics
        .leg_events
        .iter()
        .filter_map(|(_, i, e)| match e {
            LegEvent::Blocked { retry, .. } if *i == RF => Some(*retry),
            _ => None,
        })
        .max()
        .unwrap();
    assert!(max_retry >= 2, "max retry {max_retry}");
    assert!(
        sim.metrics
            .gait_events
            .iter()
            .any(|(_, e)| matches!(e, GaitEvent::BodyRaised { .. }))
    );
    assert!(on_top(&sim, RF, &b));
    assert!(on_top(&sim, RM, &b));
    assert_safe(&sim);
}

#[test]
fn obstacle_too_high_stops_the_leg_safely_and_reports_it() {
    let wall = right_brick(-0.85, 0.5, 0.6);
    let mut sim = standing_on(vec![wall], 20);
    let out = walk(&mut sim, 6);
    assert_eq!(out.state, GaitState::Standing);
    let Some(HaltReason::ObstacleTooHigh { leg, .. }) = out.last_fault else {
        panic!("fault {:?}", out.last_fault);
    };
    assert_eq!(leg as usize, RF + 1);
    assert!(
        sim.metrics
            .gait_events
            .iter()
            .any(|(_, e)| matches!(e, GaitEvent::Aborted(HaltReason::ObstacleTooHigh { .. })))
    );
    // The robot stands on all six legs, the leg landed in front of the wall.
    assert!(sim.all_feet_on_something());
    assert!(sim.phases().iter().all(|p| *p == LegPhase::Stance));
    assert!(sim.plant.feet_w_m[RF].z > wall.max.z);
    assert_safe(&sim);
    // And it can still walk away from it.
    let out = sim.run(
        GaitCommand::Walk {
            steps: 2,
            step_m: 0.1,
            heading_rad: std::f64::consts::PI,
        },
        300.0,
    );
    assert_eq!(out.state, GaitState::Standing, "{:?}", out.last_fault);
    assert_eq!(out.last_fault, None);
}

#[test]
fn no_ground_is_reported_and_the_leg_holds() {
    let mut sim = Sim::new(
        Terrain {
            cliff_z: Some(-0.8),
            ..Terrain::default()
        },
        20,
    );
    sim.stand_up();
    let out = walk(&mut sim, 6);
    assert_eq!(out.state, GaitState::Halted);
    let Some(HaltReason::NoGround { leg, foot_y_m }) = out.last_fault else {
        panic!("fault {:?}", out.last_fault);
    };
    assert!(leg == 1 || leg == 4, "front leg expected, got {leg}");
    assert!(foot_y_m < -1.0);
    // The held leg is in the air, every other leg stands: still stable.
    let held = leg as usize - 1;
    assert_eq!(sim.phases()[held], LegPhase::Held);
    let m = &sim.metrics;
    assert!(m.min_true_support >= 3 && m.one_sided_cycles == 0);
    assert!(m.min_true_margin_m > 0.0);
    // Halted: a walk is refused, sitting down is the way out.
    assert!(sim.gait.command(GaitCommand::Stop).is_err());
    assert!(
        sim.gait
            .command(GaitCommand::Walk {
                steps: 1,
                step_m: 0.1,
                heading_rad: 0.0
            })
            .is_err()
    );
}

#[test]
fn random_obstacles_up_to_20cm_on_20_seeds() {
    let mut worst_margin = f64::INFINITY;
    let mut blocks = 0;
    let mut max_height: f64 = 0.0;
    for seed in 0..24u64 {
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut bricks = Vec::new();
        for side in [-1.0, 1.0] {
            if rng.random_bool(0.8) {
                let h = rng.random_range(0.0..0.2);
                let z0 = rng.random_range(-1.5..-0.8);
                let len = rng.random_range(0.3..1.2);
                bricks.push(Brick::new(side * 0.15, side * 0.7, z0, z0 - len, h));
            }
        }
        let mut sim = standing_on(bricks.clone(), 20);
        let start = sim.plant.body_pos_m;
        let out = walk(&mut sim, 8);
        assert_eq!(
            (out.state, out.last_fault, out.steps_done),
            (GaitState::Standing, None, 8),
            "seed {seed}: {bricks:?}"
        );
        let d = sim.plant.body_pos_m - start;
        assert!((-d.z - 0.8).abs() < 0.04, "seed {seed}: advance {}", -d.z);
        assert!(
            sim.all_feet_on_something(),
            "seed {seed}: {bricks:?} pinned {:?} feet {:?} touch {:?} body {:?}",
            sim.plant.pinned,
            sim.plant.feet_w_m,
            sim.plant.touch,
            sim.plant.body_pos_m
        );
        assert_safe(&sim);
        worst_margin = worst_margin.min(sim.metrics.min_true_margin_m);
        blocks += (0..6).map(|i| sim.blocked_count(i)).sum::<usize>();
        max_height = bricks
            .iter()
            .filter(|b| (0..6).any(|i| on_top(&sim, i, b)))
            .map(|b| b.max.y)
            .fold(max_height, f64::max);
    }
    eprintln!(
        "random: worst true margin {worst_margin:.3} m, {blocks} back-offs, highest brick stood on {max_height:.3} m"
    );
    assert!(max_height > 0.15);
    assert!(blocks > 20, "the obstacles must actually be hit");
}

/// Reports the highest single brick (from flat ground, under the right
/// legs) the right front leg steps onto. Run with `--ignored --nocapture`.
#[test]
#[ignore]
fn report_highest_brick() {
    let mut best = 0.0;
    for cm in (20..=40).step_by(2) {
        let h = f64::from(cm) / 100.0;
        let b = right_brick(-0.85, 2.0, h);
        let mut sim = standing_on(vec![b], 20);
        let out = walk(&mut sim, 4);
        let ok = out.last_fault.is_none() && on_top(&sim, RF, &b);
        eprintln!(
            "brick {h:.2} m: {:?} {:?}, RF on top {ok}, body y {:.3}",
            out.state, out.last_fault, sim.plant.body_pos_m.y
        );
        if ok {
            best = h;
        }
    }
    eprintln!("highest brick stepped onto: {best:.2} m");
}
