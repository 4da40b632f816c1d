//! Per-cycle cost of the six-leg force estimate (filters, FK, Jacobians,
//! model terms) and of the estimate plus contact detection, per filter kind.

use divan::{Bencher, black_box};
use octopus_estimation::{
    ContactEstimation, EstimationConfig, EstimatorInput, FilterKind, ForceEstimator,
};
use octopus_kinematics::Vec3;
use octopus_robot::RobotDescription;

fn main() {
    divan::main();
}

/// The standing robot with slightly varying currents, so the filters work on
/// changing data.
fn inputs() -> (RobotDescription, Vec<EstimatorInput>) {
    let d = RobotDescription::octopus3();
    let feet = [
        Vec3::new(-0.3, -0.85, -0.65),
        Vec3::new(-0.45, -0.85, 0.0),
        Vec3::new(-0.3, -0.85, 0.65),
        Vec3::new(0.3, -0.85, -0.65),
        Vec3::new(0.45, -0.85, 0.0),
        Vec3::new(0.3, -0.85, 0.65),
    ];
    let lengths = d.body_kinematics().inverse(&feet).unwrap();
    let mut out = Vec::new();
    for k in 0..64 {
        let mut input = EstimatorInput::default();
        for (leg, sol) in lengths.iter().enumerate() {
            for a in 0..3 {
                let ax = 3 * leg + a;
                input.position_m[ax] = sol.lengths_m[a] + 1e-5 * (k as f64);
                input.velocity_m_s[ax] = 0.01;
                input.current_a[ax] = 0.5 + 0.01 * ((k * 7 + ax) % 13) as f64;
            }
        }
        out.push(input);
    }
    (d, out)
}

fn config(kind: FilterKind) -> EstimationConfig {
    let mut c = EstimationConfig::default();
    c.filter.kind = kind;
    c
}

const KINDS: [FilterKind; 3] = [FilterKind::Fir, FilterKind::Butterworth, FilterKind::None];

#[divan::bench(args = KINDS)]
fn estimate_six_legs(b: Bencher, kind: FilterKind) {
    let (d, inputs) = inputs();
    let mut est = ForceEstimator::new(&d, &config(kind)).unwrap();
    let mut k = 0;
    b.bench_local(|| {
        k = (k + 1) % inputs.len();
        est.update(black_box(&inputs[k])).unwrap().legs[4].force_body_n
    });
}

#[divan::bench(args = KINDS)]
fn estimate_and_detect_six_legs(b: Bencher, kind: FilterKind) {
    let (d, inputs) = inputs();
    let mut pipe = ContactEstimation::new(&d, &config(kind)).unwrap();
    let mut k = 0;
    b.bench_local(|| {
        k = (k + 1) % inputs.len();
        pipe.update(black_box(&inputs[k])).unwrap().1.len()
    });
}

/// Baseline: what any Jacobian-based estimate must do anyway, six warm FK
/// solves and six Jacobians, on the same inputs.
#[divan::bench]
fn baseline_fk_and_jacobians_six_legs(b: Bencher) {
    let (d, inputs) = inputs();
    let kin = d.body_kinematics();
    let mut seeds = [None; 6];
    let mut k = 0;
    b.bench_local(|| {
        k = (k + 1) % inputs.len();
        let input = black_box(&inputs[k]);
        let mut acc = 0.0;
        for (leg, seed) in seeds.iter_mut().enumerate() {
            let l = Vec3::new(
                input.position_m[3 * leg],
                input.position_m[3 * leg + 1],
                input.position_m[3 * leg + 2],
            );
            let sol = kin.leg(leg).forward(&l, *seed).unwrap();
            *seed = Some(sol.seed);
            acc += kin.leg(leg).jacobians(&sol.pose).unwrap().force[(0, 0)];
        }
        acc
    });
}
