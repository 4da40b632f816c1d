//! Checks of the leg kinematics against hand-derived numbers, round trips,
//! finite differences, virtual work and an independent equilibrium solve.

use super::*;
use crate::body::Mounting;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn leg() -> LegKinematics {
    LegKinematics::new(LegGeometry::octopus3())
}

/// The six mountings' rotations, to sample the walking workspace in the body frame.
fn mountings() -> Vec<Mounting> {
    let (xf, zf, zr, xm) = (0.0679295, -0.3552145, 0.3532904, 0.1234141);
    vec![
        Mounting::from_ry_rz_deg(Vec3::new(-xf, 0.0, zf), 150.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(-xm, 0.0, 0.0), 180.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(-xf, 0.0, zr), 210.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(xf, 0.0, zf), 30.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(xm, 0.0, 0.0), 0.0, -70.0),
        Mounting::from_ry_rz_deg(Vec3::new(xf, 0.0, zr), 330.0, -70.0),
    ]
}

/// Seeded random foot targets (leg frame) of the walking workspace: foot
/// between 0.45 m and 1.20 m below the body plane, anywhere around the leg,
/// kept where every actuator is inside its stroke.
fn walking_workspace(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let legk = leg();
    let ms = mountings();
    let mut out = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n {
        tries += 1;
        assert!(tries < 50 * n, "walking workspace sampling stalled");
        let m = &ms[rng.random_range(0..6)];
        let side = m.origin_m.x.signum();
        let p_body = Vec3::new(
            m.origin_m.x + side * rng.random_range(-0.2..0.9),
            rng.random_range(-1.20..-0.45),
            m.origin_m.z + rng.random_range(-0.8..0.8),
        );
        let p_leg = m.to_leg(&p_body);
        if legk.inverse(&p_leg).is_ok() {
            out.push(p_leg);
        }
    }
    out
}

fn random_lengths(rng: &mut SmallRng) -> Vec3 {
    let st = LegGeometry::octopus3().strokes;
    Vec3::new(
        rng.random_range(st[0].min_m..st[0].max_m),
        rng.random_range(st[1].min_m..st[1].max_m),
        rng.random_range(st[2].min_m..st[2].max_m),
    )
}

#[test]
fn home_and_full_stroke_match_published_feet() {
    let k = leg();
    let home = k.forward(&Vec3::new(0.676, 0.698, 0.698), None).unwrap();
    assert!(
        (home.foot_m - Vec3::new(0.775563, 0.026033, 0.0)).amax() < 1e-6,
        "{:?}",
        home.foot_m
    );
    let max = k.forward(&Vec3::new(1.091, 1.112, 1.112), None).unwrap();
    assert!(
        (max.foot_m - Vec3::new(1.190933, -0.012679, 0.0)).amax() < 1e-6,
        "{:?}",
        max.foot_m
    );
}

#[test]
fn home_by_hand() {
    // At home α = 0 by symmetry; l2² = (l1)² + (h−a)² + (d−b)² at β = 0 gives
    // the hand check that S2 lies where the stroke says: solve β from
    // foot_y = (l1 + 0.1)·sin β with the published foot (0.775563, 0.026033).
    let beta = (0.026033f64 / 0.776).asin();
    let pose = LegPose {
        alpha_rad: 0.0,
        beta_rad: beta,
        l1_m: 0.676,
    };
    let [s2, _] = leg().spherical_joints(&pose);
    let l2 = (s2 - Vec3::new(0.0, 0.234, 0.135)).norm();
    assert!((l2 - 0.698).abs() < 2e-5, "l2 at home {l2}");
}

#[test]
fn ik_fk_round_trip_cold_and_warm() {
    let k = leg();
    let targets = walking_workspace(12_000, 7);
    let mut max_err_cold: f64 = 0.0;
    let mut max_err_warm: f64 = 0.0;
    let mut max_iter_cold = 0;
    let mut max_iter_warm = 0;
    for p in &targets {
        let ik = k.inverse(p).unwrap();
        let cold = k.forward(&ik.lengths_m, None).unwrap();
        // Warm: seed from the solution one millimetre away, like the previous cycle.
        let prev = k.inverse(&(p + Vec3::new(0.0007, -0.0005, 0.0005))).ok();
        let seed = prev.map(|s| k.forward(&s.lengths_m, None).unwrap().seed);
        let warm = k.forward(&ik.lengths_m, seed).unwrap();
        max_err_cold = max_err_cold.max((cold.foot_m - p).norm());
        max_err_warm = max_err_warm.max((warm.foot_m - p).norm());
        max_iter_cold = max_iter_cold.max(cold.iterations);
        max_iter_warm = max_iter_warm.max(warm.iterations);
    }
    assert!(max_err_cold <= 1e-9, "cold error {max_err_cold:e}");
    assert!(max_err_warm <= 1e-9, "warm error {max_err_warm:e}");
    assert!(max_iter_cold <= 8, "cold iterations {max_iter_cold}");
    assert!(max_iter_warm <= 8, "warm iterations {max_iter_warm}");
}

#[test]
fn fk_ik_round_trip_from_random_lengths() {
    let k = leg();
    let mut rng = SmallRng::seed_from_u64(11);
    let mut solved = 0;
    for _ in 0..20_000 {
        let l = random_lengths(&mut rng);
        match k.forward(&l, None) {
            Ok(fk) => {
                solved += 1;
                let ik = k.inverse(&fk.foot_m).unwrap();
                assert!(
                    (ik.lengths_m - l).amax() <= 1e-9,
                    "{l:?} -> {:?}",
                    ik.lengths_m
                );
                // Independent check: the assembled S points really are at the lengths.
                let [s2, s3] = k.spherical_joints(&fk.pose);
                assert!(((s2 - k.geometry().u(1)).norm() - l.y).abs() < 1e-9);
                assert!(((s3 - k.geometry().u(2)).norm() - l.z).abs() < 1e-9);
            }
            Err(FkError::NoAssembly(..)) => {
                // Inconsistent triples exist (e.g. l2 at max, l3 at min with l1
                // short); they must not be in the walking workspace, which the
                // cold/warm round trip covers.
            }
            Err(e) => panic!("unexpected {e} for {l:?}"),
        }
    }
    assert!(
        solved > 10_000,
        "only {solved} of 20000 random in-stroke triples assembled"
    );
}

#[test]
fn forward_rejects_bad_lengths_with_typed_errors() {
    let k = leg();
    assert!(matches!(
        k.forward(&Vec3::new(f64::NAN, 0.8, 0.8), None),
        Err(FkError::NonFinite(..))
    ));
    match k.forward(&Vec3::new(0.8, 1.2, 0.8), None) {
        Err(FkError::OutOfStroke { actuator, .. }) => assert_eq!(actuator, Actuator::L2),
        other => panic!("{other:?}"),
    }
    // Extreme mismatch: UP limb at maximum, both UPS limbs at minimum cannot close.
    assert!(matches!(
        k.forward(&Vec3::new(1.091, 0.698, 0.698), None),
        Err(FkError::NoAssembly(..))
    ));
}

#[test]
fn inverse_rejects_bad_targets_with_typed_errors() {
    let k = leg();
    assert!(matches!(
        k.inverse(&Vec3::new(f64::INFINITY, 0.0, 0.0)),
        Err(IkError::NonFinite(..))
    ));
    assert!(matches!(
        k.inverse(&Vec3::new(0.0, 0.9, 0.0)),
        Err(IkError::OnAxis)
    ));
    match k.inverse(&Vec3::new(1.4, 0.0, 0.0)) {
        Err(IkError::OutOfStroke {
            actuator, length_m, ..
        }) => {
            assert_eq!(actuator, Actuator::L1);
            assert!((length_m - 1.3).abs() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        k.inverse(&Vec3::new(0.3, 0.0, -0.8)),
        Err(IkError::JointRange { .. })
    ));
}

#[test]
fn jacobians_match_central_differences() {
    let k = leg();
    let eps = 1e-6;
    for p in walking_workspace(300, 3) {
        let sol = k.inverse(&p).unwrap();
        let j = k.jacobians(&sol.pose).unwrap();
        let mut fd_ik = Mat3::zeros();
        let mut fd_fk = Mat3::zeros();
        for c in 0..3 {
            let mut dp = Vec3::zeros();
            dp[c] = eps;
            let lp = k.inverse(&(p + dp)).unwrap().lengths_m;
            let lm = k.inverse(&(p - dp)).unwrap().lengths_m;
            fd_ik.set_column(c, &((lp - lm) / (2.0 * eps)));
            let mut dl = Vec3::zeros();
            dl[c] = eps;
            let fp = k.forward(&(sol.lengths_m + dl), None).unwrap().foot_m;
            let fm = k.forward(&(sol.lengths_m - dl), None).unwrap().foot_m;
            fd_fk.set_column(c, &((fp - fm) / (2.0 * eps)));
        }
        let rel_ik = (j.ik - fd_ik).norm() / j.ik.norm();
        let rel_fk = (j.fk - fd_fk).norm() / j.fk.norm();
        assert!(rel_ik <= 1e-6, "ik jacobian rel error {rel_ik:e} at {p:?}");
        assert!(rel_fk <= 1e-6, "fk jacobian rel error {rel_fk:e} at {p:?}");
    }
}

#[test]
fn virtual_work_holds_for_random_pairs() {
    let k = leg();
    let mut rng = SmallRng::seed_from_u64(5);
    for p in walking_workspace(2_000, 9) {
        let sol = k.inverse(&p).unwrap();
        let j = k.jacobians(&sol.pose).unwrap();
        let f_act = Vec3::new(
            rng.random_range(-3000.0..3000.0),
            rng.random_range(-3000.0..3000.0),
            rng.random_range(-3000.0..3000.0),
        );
        let ldot = Vec3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
        );
        let f_foot = j.force * f_act;
        let v_foot = j.fk * ldot;
        // The environment's power on the foot equals minus the actuators' power.
        let residual = f_foot.dot(&v_foot) + f_act.dot(&ldot);
        assert!(
            residual.abs() <= 1e-9 * (1.0 + f_act.norm() * ldot.norm()),
            "{residual:e}"
        );
    }
}

/// Actuator forces that hold a foot force, from the paper's Eq. 14–15 directly:
/// the thigh's force balance along the UP limb and the moment balance of the
/// whole UP limb about U1's two axes. Shares no code with `jacobians`.
fn equilibrium_solve(k: &LegKinematics, pose: &LegPose, f_foot: &Vec3) -> Vec3 {
    let r = LegKinematics::rotation(pose.alpha_rad, pose.beta_rad);
    let u = r * Vec3::x();
    let foot = k.foot_of_pose(pose);
    let axes = [Vec3::y(), r * Vec3::z()]; // U1's axes: body-fixed y, and z after Ry(α)·Rz(β) (Rz keeps z).
    let [s2, s3] = k.spherical_joints(pose);
    let n2 = (s2 - k.geometry().u(1)).normalize();
    let n3 = (s3 - k.geometry().u(2)).normalize();
    // Unknown f = (f1, f2, f3); UPS limb i pushes the thigh with f_i·n_i at S_i,
    // the UP actuator pushes the thigh with f1·u, the ground with f_foot at the foot.
    // Along u (thigh alone): f1 + u·(f2 n2 + f3 n3) + u·F = 0.
    // About each U1 axis (thigh + UP limb): A·(S2×f2 n2 + S3×f3 n3 + p×F) = 0.
    let m = Mat3::new(
        1.0,
        u.dot(&n2),
        u.dot(&n3),
        0.0,
        axes[0].dot(&s2.cross(&n2)),
        axes[0].dot(&s3.cross(&n3)),
        0.0,
        axes[1].dot(&s2.cross(&n2)),
        axes[1].dot(&s3.cross(&n3)),
    );
    let rhs = -Vec3::new(
        u.dot(f_foot),
        axes[0].dot(&foot.cross(f_foot)),
        axes[1].dot(&foot.cross(f_foot)),
    );
    m.try_inverse().unwrap() * rhs
}

#[test]
fn force_jacobian_agrees_with_equilibrium_and_round_trips() {
    let k = leg();
    let mut rng = SmallRng::seed_from_u64(13);
    for p in walking_workspace(500, 21) {
        let sol = k.inverse(&p).unwrap();
        let j = k.jacobians(&sol.pose).unwrap();
        let f_foot = Vec3::new(
            rng.random_range(-800.0..800.0),
            rng.random_range(-800.0..800.0),
            rng.random_range(-800.0..800.0),
        );
        let f_act = j.force_inv * f_foot;
        let f_eq = equilibrium_solve(&k, &sol.pose, &f_foot);
        assert!(
            (f_act - f_eq).norm() <= 1e-7 * (1.0 + f_eq.norm()),
            "{f_act:?} vs {f_eq:?}"
        );
        assert!((j.force * f_act - f_foot).norm() <= 1e-9 * (1.0 + f_foot.norm()));
    }
}

#[test]
fn force_along_the_up_limb_is_carried_by_actuator_1_alone() {
    // Hand derivation: at α = 0 the leg is symmetric about its x-y plane.
    // A foot force along the UP limb axis u has no moment about U1, so the
    // moment balance about U1's two axes forces f2 = f3 = 0, and the force
    // balance along u leaves f1 = −u·F: pulling the foot outward by 500 N
    // puts actuator 1 in 500 N tension (negative, since positive pushes).
    let k = leg();
    let pose = LegPose {
        alpha_rad: 0.0,
        beta_rad: 0.02,
        l1_m: 0.85,
    };
    let j = k.jacobians(&pose).unwrap();
    let u = LegKinematics::rotation(0.0, 0.02) * Vec3::x();
    let f_act = j.force_inv * (500.0 * u);
    assert!(
        (f_act - Vec3::new(-500.0, 0.0, 0.0)).amax() < 1e-9,
        "{f_act:?}"
    );
}

#[test]
fn standing_load_is_held_by_ups_thrust_and_up_tension() {
    // Standing on RM's standing foot under a vertical ground reaction of 900 N:
    // the UPS limbs push (they carry the moment about U1 through a short lever)
    // while the UP limb is pulled; actuators 2 and 3 share equally only if the
    // pose is symmetric (RM's standing foot is, z = 0).
    let k = leg();
    let m = &mountings()[4]; // RM
    let p_leg = m.to_leg(&Vec3::new(0.45, -0.85, 0.0));
    let sol = k.inverse(&p_leg).unwrap();
    let j = k.jacobians(&sol.pose).unwrap();
    let f_leg = m.vector_to_leg(&Vec3::new(0.0, 900.0, 0.0));
    let f_act = j.force_inv * f_leg;
    assert!(f_act.x < 0.0 && f_act.y > 0.0 && f_act.z > 0.0, "{f_act:?}");
    assert!((f_act.y - f_act.z).abs() < 1e-9, "{f_act:?}");
}
