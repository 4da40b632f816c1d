//! Per-leg and six-leg kinematics costs (see docs/benchmarks.md).

use divan::{Bencher, black_box};
use octopus_kinematics::{LegGeometry, LegKinematics, Mounting, Vec3};

fn main() {
    divan::main();
}

fn leg() -> LegKinematics {
    LegKinematics::new(LegGeometry::octopus3())
}

/// RM's standing foot in its leg frame.
fn standing_foot() -> Vec3 {
    Mounting::from_ry_rz_deg(Vec3::new(0.1234141, 0.0, 0.0), 0.0, -70.0)
        .to_leg(&Vec3::new(0.45, -0.85, 0.0))
}

#[divan::bench]
fn inverse(b: Bencher) {
    let k = leg();
    let p = standing_foot();
    b.bench(|| k.inverse(black_box(&p)).unwrap());
}

#[divan::bench]
fn forward_cold(b: Bencher) {
    let k = leg();
    let l = k.inverse(&standing_foot()).unwrap().lengths_m;
    b.bench(|| k.forward(black_box(&l), None).unwrap());
}

#[divan::bench]
fn forward_warm(b: Bencher) {
    let k = leg();
    let l = k.inverse(&standing_foot()).unwrap().lengths_m;
    let seed = k
        .forward(
            &k.inverse(&(standing_foot() + Vec3::new(5e-4, 0.0, 0.0)))
                .unwrap()
                .lengths_m,
            None,
        )
        .unwrap()
        .seed;
    b.bench(|| k.forward(black_box(&l), Some(seed)).unwrap());
}

#[divan::bench]
fn jacobians(b: Bencher) {
    let k = leg();
    let pose = k.inverse(&standing_foot()).unwrap().pose;
    b.bench(|| k.jacobians(black_box(&pose)).unwrap());
}

/// The six mountings of `robot-iii.md` and the standing feet in the body frame.
fn body_and_feet() -> (octopus_kinematics::BodyKinematics, [Vec3; 6]) {
    let (xf, zf, zr, xm) = (0.0679295, -0.3552145, 0.3532904, 0.1234141);
    let m = [
        Mounting::from_ry_rz_deg(Vec3::new(-xf, 0.0, zf), 150.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(-xm, 0.0, 0.0), 180.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(-xf, 0.0, zr), 210.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(xf, 0.0, zf), 30.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(xm, 0.0, 0.0), 0.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(xf, 0.0, zr), 330.0, -70.0),
    ];
    let feet = [
        Vec3::new(-0.3, -0.85, -0.65),
        Vec3::new(-0.45, -0.85, 0.0),
        Vec3::new(-0.3, -0.85, 0.65),
        Vec3::new(0.3, -0.85, -0.65),
        Vec3::new(0.45, -0.85, 0.0),
        Vec3::new(0.3, -0.85, 0.65),
    ];
    (octopus_kinematics::BodyKinematics::new([leg(); 6], m), feet)
}

/// One control cycle's kinematics: 6 × warm FK, 6 × Jacobians, 6 × IK.
#[divan::bench]
fn six_leg_cycle(b: Bencher) {
    let (body, feet) = body_and_feet();
    let lengths = body.inverse(&feet).unwrap().map(|s| s.lengths_m);
    let (sols, _) = body.forward(&lengths, None).unwrap();
    let seeds = sols.map(|s| s.seed);
    b.bench(|| {
        let (sols, feet_now) = body.forward(black_box(&lengths), Some(&seeds)).unwrap();
        let mut acc = 0.0;
        for (i, s) in sols.iter().enumerate() {
            acc += body.leg(i).jacobians(&s.pose).unwrap().force[(0, 0)];
        }
        let targets = body.inverse(black_box(&feet_now)).unwrap();
        (acc, targets)
    });
}
