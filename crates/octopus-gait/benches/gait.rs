//! Cost of one gait cycle in each kind of cycle (see docs/benchmarks.md).
//!
//! Snapshots of the gait are taken on the perfect plant of the tests just
//! before a cycle of the wanted kind; every iteration steps a fresh clone.
#![allow(missing_docs, dead_code, clippy::needless_range_loop)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::{Brick, Sim, Terrain};
use divan::{Bencher, black_box};
use octopus_gait::{Gait, GaitCommand, GaitEvent, GaitInputs, GaitOutputs, LegEvent, LegPhase};
use octopus_kinematics::{LegGeometry, LegKinematics, Vec3};

fn main() {
    divan::main();
}

/// Runs a walk on `terrain` and returns the gait and inputs just before the
/// first cycle whose output satisfies `pick`.
fn snapshot(terrain: Terrain, pick: impl Fn(&GaitOutputs) -> bool) -> (Gait, GaitInputs) {
    snapshot_after(terrain, pick, 0)
}

/// As [`snapshot`], but `skip` cycles after `pick` first held (a steady cycle
/// of that kind rather than the transition into it).
fn snapshot_after(
    terrain: Terrain,
    pick: impl Fn(&GaitOutputs) -> bool,
    skip: u32,
) -> (Gait, GaitInputs) {
    let mut seen = None;
    let mut sim = Sim::new(terrain, 20);
    sim.stand_up();
    sim.gait
        .command(GaitCommand::Walk {
            steps: 6,
            step_m: 0.1,
            heading_rad: 0.0,
        })
        .unwrap();
    for _ in 0..2_000_000 {
        let before = (sim.gait.clone(), sim.plant.inputs());
        let out = sim.cycle();
        if seen.is_none() && pick(&out) {
            seen = Some(0);
        }
        if let Some(n) = seen.as_mut() {
            if *n == skip {
                return before;
            }
            *n += 1;
        }
    }
    panic!("cycle kind never happened");
}

fn bench_cycle(b: Bencher, (gait, inputs): (Gait, GaitInputs)) {
    b.with_inputs(|| gait.clone())
        .bench_local_refs(|g| black_box(g.step(black_box(&inputs))));
}

fn brick() -> Terrain {
    Terrain {
        bricks: vec![Brick::new(0.15, 0.7, -0.85, -3.0, 0.2)],
        ..Terrain::default()
    }
}

/// Baseline: one leg's inverse kinematics (the unit of the workspace checks).
#[divan::bench]
fn baseline_leg_inverse(b: Bencher) {
    let k = LegKinematics::new(LegGeometry::octopus3());
    let p = Vec3::new(0.9, -0.1, 0.05);
    b.bench(|| k.inverse(black_box(&p)).unwrap());
}

#[divan::bench]
fn standing(b: Bencher) {
    let mut sim = Sim::new(Terrain::default(), 20);
    sim.stand_up();
    bench_cycle(b, (sim.gait.clone(), sim.plant.inputs()));
}

/// A steady swing cycle: three legs moving forward.
#[divan::bench]
fn swing_forward(b: Bencher) {
    let s = snapshot_after(
        Terrain::default(),
        |o| o.legs.iter().any(|l| l.phase == LegPhase::Forward),
        500,
    );
    bench_cycle(b, s);
}

/// A steady body-move cycle: six stance feet moving together.
#[divan::bench]
fn body_move(b: Bencher) {
    let s = snapshot_after(
        Terrain::default(),
        |o| o.legs.iter().all(|l| l.phase == LegPhase::Stance) && o.steps_done == 1,
        500,
    );
    bench_cycle(b, s);
}

/// The cycle where the last foot touches down and the body move is planned,
/// on flat ground (the preferred body height is admissible at once).
#[divan::bench]
fn plan_body_move_flat(b: Bencher) {
    let s = snapshot(Terrain::default(), |o| {
        o.steps_done == 1
            && o.legs.iter().all(|l| l.phase == LegPhase::Stance)
            && o.legs
                .iter()
                .any(|l| matches!(l.event, Some(LegEvent::Touchdown { .. })))
    });
    bench_cycle(b, s);
}

/// The cycle that plans the swing of a tripod (lift heights, workspace search).
#[divan::bench]
fn plan_swing(b: Bencher) {
    let s = snapshot(Terrain::default(), |o| {
        matches!(o.event, Some(GaitEvent::SwingStarted { .. })) && o.steps_done == 1
    });
    bench_cycle(b, s);
}

/// The cycle where the last foot touches down on a 0.2 m brick and the body
/// move is planned (the body height searched against every leg's workspace).
#[divan::bench]
fn plan_body_move_brick(b: Bencher) {
    let s = snapshot(brick(), |o| {
        o.steps_done == 2
            && o.legs.iter().all(|l| l.phase == LegPhase::Stance)
            && o.legs
                .iter()
                .any(|l| matches!(l.event, Some(LegEvent::Touchdown { .. })))
    });
    bench_cycle(b, s);
}

/// The cycle where a foot is blocked and its back-off is planned.
#[divan::bench]
fn plan_back_off(b: Bencher) {
    let s = snapshot(brick(), |o| {
        o.legs
            .iter()
            .any(|l| matches!(l.event, Some(LegEvent::Blocked { .. })))
    });
    bench_cycle(b, s);
}

/// The cycle where a body raise is planned for a foot at its height limit.
#[divan::bench]
fn plan_body_raise(b: Bencher) {
    let s = snapshot(brick(), |o| {
        matches!(o.event, Some(GaitEvent::BodyRaised { .. }))
    });
    bench_cycle(b, s);
}
