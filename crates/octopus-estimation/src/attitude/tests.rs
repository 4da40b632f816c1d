//! Attitude estimator against hand-built rigid-body cases: feet fixed in the
//! world, forces balancing the weight, the body's true rotation known.

use super::*;
use crate::estimator::LegEstimate;

const WEIGHT_N: f64 = 270.0 * 9.81;

/// Standing feet in the world (body level at the origin, 0.85 m above them).
fn feet_world() -> [Vec3; LEG_COUNT] {
    [
        Vec3::new(-0.3, -0.85, -0.65),
        Vec3::new(-0.45, -0.85, 0.0),
        Vec3::new(-0.3, -0.85, 0.65),
        Vec3::new(0.3, -0.85, -0.65),
        Vec3::new(0.45, -0.85, 0.0),
        Vec3::new(0.3, -0.85, 0.65),
    ]
}

/// What the force estimator would give for a body at `att` with the feet at
/// `world`: feet in the body frame, each foot pushing up with `per_foot_n`.
fn estimate_for(att: &Attitude, world: &[Vec3; LEG_COUNT], per_foot_n: f64) -> ForceEstimate {
    let r_bw = att.rotation().transpose();
    let mut e = ForceEstimate::default();
    for (i, leg) in e.legs.iter_mut().enumerate() {
        *leg = LegEstimate {
            foot_body_m: r_bw * world[i],
            force_body_n: r_bw * Vec3::new(0.0, per_foot_n, 0.0),
            valid: true,
            ..LegEstimate::default()
        };
    }
    e
}

fn deg(a: f64) -> f64 {
    a.to_degrees()
}

#[test]
fn up_vector_and_rotation_agree_with_each_other() {
    let a = Attitude {
        roll_rad: 0.2,
        pitch_rad: -0.3,
        yaw_rad: 1.0,
    };
    let up_b = a.rotation().transpose() * Vec3::y();
    let b = Attitude::from_up_body(&up_b, 1.0);
    assert!((b.roll_rad - 0.2).abs() < 1e-12 && (b.pitch_rad + 0.3).abs() < 1e-12);
    // Nose up: the forward axis (−z) of the body points upward in the world.
    let nose_up = Attitude {
        pitch_rad: 0.1,
        ..Attitude::default()
    };
    assert!((nose_up.rotation() * -Vec3::z()).y > 0.0);
    let right_up = Attitude {
        roll_rad: 0.1,
        ..Attitude::default()
    };
    assert!((right_up.rotation() * Vec3::x()).y > 0.0);
}

#[test]
fn a_steadily_tilted_body_is_found_from_the_force_sum() {
    let truth = Attitude {
        roll_rad: 4f64.to_radians(),
        pitch_rad: -6f64.to_radians(),
        yaw_rad: 0.0,
    };
    let mut est = AttitudeEstimator::new(AttitudeConfig::for_mass(270.0));
    let input = estimate_for(&truth, &feet_world(), WEIGHT_N / 6.0);
    // Ten time constants (20 s at 1 kHz): the level start decays by e^-10.
    for _ in 0..20_000 {
        est.update(&input);
    }
    let e = est.estimate();
    assert!(e.force_valid && e.stance_mask == 0b11_1111, "{e:?}");
    assert!((deg(e.attitude.roll_rad) - 4.0).abs() < 0.01, "{e:?}");
    assert!((deg(e.attitude.pitch_rad) + 6.0).abs() < 0.01, "{e:?}");
    assert!((deg(e.from_forces.roll_rad) - 4.0).abs() < 1e-9);
    // The feet's plane is level in the world: no terrain incline, and the
    // body origin is 0.85 m above it (measured along the plane's normal).
    assert!(deg(e.terrain_incline_rad) < 0.01, "{e:?}");
    assert!((e.height_above_support_m - 0.85).abs() < 1e-3);
}

#[test]
fn a_body_turning_on_fixed_feet_is_tracked_by_odometry_when_forces_mislead() {
    // Forces twice the weight: never a valid correction; the feet stay put in
    // the world while the body pitches to 5 deg, rolls to -3 deg and turns
    // 10 deg in yaw over 2 s.
    let mut est = AttitudeEstimator::new(AttitudeConfig::for_mass(270.0));
    let world = feet_world();
    let n = 2000;
    for k in 0..=n {
        let f = k as f64 / n as f64;
        let truth = Attitude {
            roll_rad: -3f64.to_radians() * f,
            pitch_rad: 5f64.to_radians() * f,
            yaw_rad: 10f64.to_radians() * f,
        };
        est.update(&estimate_for(&truth, &world, 2.0 * WEIGHT_N / 6.0));
    }
    let e = est.estimate();
    assert!(!e.force_valid);
    assert!((deg(e.attitude.pitch_rad) - 5.0).abs() < 0.01, "{e:?}");
    assert!((deg(e.attitude.roll_rad) + 3.0).abs() < 0.01, "{e:?}");
    assert!((deg(e.attitude.yaw_rad) - 10.0).abs() < 0.05, "{e:?}");
}

#[test]
fn a_level_body_over_feet_on_a_15_deg_cross_slope_sees_the_terrain_roll() {
    // Feet on a plane rising to the right (+x) at 15 deg, body level.
    let t = 15f64.to_radians().tan();
    let world = feet_world().map(|p| Vec3::new(p.x, p.y + t * p.x, p.z));
    let mut est = AttitudeEstimator::new(AttitudeConfig::for_mass(270.0));
    let e = *est.update(&estimate_for(&Attitude::default(), &world, WEIGHT_N / 6.0));
    assert!(e.support_valid);
    assert!((deg(e.terrain.roll_rad) - 15.0).abs() < 1e-6, "{e:?}");
    assert!(deg(e.terrain.pitch_rad).abs() < 1e-6, "{e:?}");
    assert!((deg(e.terrain_incline_rad) - 15.0).abs() < 1e-6);
    // The plane passes through y = -0.85 under the origin: 0.85·cos 15 deg
    // along its normal.
    assert!((e.height_above_support_m - 0.85 * 15f64.to_radians().cos()).abs() < 1e-9);
}

#[test]
fn two_stance_feet_give_no_plane_and_no_correction() {
    let mut est = AttitudeEstimator::new(AttitudeConfig::for_mass(270.0));
    let mut input = estimate_for(&Attitude::default(), &feet_world(), WEIGHT_N / 2.0);
    for leg in &mut input.legs[2..] {
        leg.force_body_n = Vec3::zeros();
    }
    let e = *est.update(&input);
    assert_eq!(e.stance_mask, 0b11);
    assert!(!e.support_valid && !e.force_valid);
}
