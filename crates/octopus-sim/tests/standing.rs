//! Standing still on flat ground: weight balance, steady height and currents,
//! and one leg's currents checked against a hand-derived statics solution.

mod common;

use common::*;
use nalgebra::{Matrix3, Vector3};
use octopus_bus::cia402::Cia402State;
use octopus_sim::{GRAVITY_M_S2, Scenario, SimRobot};

type Vec3 = Vector3<f64>;

/// 270 kg * g.
const WEIGHT_N: f64 = 270.0 * 9.81;

#[test]
fn standing_robot_carries_its_weight_steadily() {
    let (desc, mut sim) = robot("flat");
    assert!((desc.mass.total_mass_kg() - 270.0).abs() < 1e-9);
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 500);
    assert!(
        h.feedback
            .axes
            .iter()
            .all(|a| a.status_word.state() == Cia402State::OperationEnabled),
        "all drives enabled"
    );
    let mut heights = Vec::new();
    let mut currents = vec![Vec::new(); 18];
    for _ in 0..1000 {
        h.step(&mut sim);
        let t = sim.ground_truth();
        let fy = t.total_vertical_contact_force_n();
        assert!(
            ((fy - WEIGHT_N) / WEIGHT_N).abs() < 0.01,
            "t = {} s: vertical foot forces {fy} N vs m*g {WEIGHT_N} N",
            t.time_s
        );
        heights.push(t.body_pose.position_m.y);
        for (i, c) in currents.iter_mut().enumerate() {
            c.push(h.feedback.axes[i].current_a);
        }
    }
    // Height steady to 10 µm; feet at -0.85 m in B on 0.04 m spheres:
    // the body origin sits at 0.89 m less the contact deflection (~1 mm).
    let (lo, hi) = heights
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &y| (a.min(y), b.max(y)));
    assert!(hi - lo < 1e-5, "height varies by {} m", hi - lo);
    assert!(lo > 0.885 && hi < 0.89, "height {lo}..{hi}");
    // Currents steady: their spread is the configured measurement noise
    // (0.01 A std dev), and their mean matches the true load / (N per A).
    let n_per_a = 0.9 * 0.5 * std::f64::consts::TAU * 350.0; // 989.6 N/A, Eq. 18-19
    let t = sim.ground_truth();
    for (i, c) in currents.iter().enumerate() {
        let mean = c.iter().sum::<f64>() / c.len() as f64;
        let sd = (c.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / c.len() as f64).sqrt();
        assert!(sd < 0.015, "axis {i}: current spread {sd} A");
        let expected = t.actuator_load_n[i] / n_per_a;
        assert!(
            (mean - expected).abs() < 0.003,
            "axis {i}: mean current {mean} A, load/(N per A) {expected} A"
        );
    }
}

/// Ry(a) and Rz(b) written out by hand.
fn ry(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}
fn rz(b: f64) -> Matrix3<f64> {
    let (s, c) = b.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Actuator forces (pushing > 0) that hold one leg in equilibrium, from
/// rigid-body statics of the UP limb (not virtual work): moments about U1
/// balance the foot force, thigh gravity, the two UPS rod forces (two-force
/// members along U→S) and the universal joint's constraint moment about
/// n = y × Ry(α)·z; the prismatic joint passes everything but the axial force,
/// so actuator 1 balances the axial components.
fn statics(
    desc: &octopus_robot::RobotDescription,
    leg: usize,
    foot_b: Vec3,
    force_b: Vec3,
    gravity_b: Vec3,
    l1: f64,
) -> Vec3 {
    let d = &desc.legs[leg];
    let r_bl = *d.mounting.rotation.matrix();
    let p = r_bl.transpose() * (foot_b - d.mounting.origin_m);
    let e = p.normalize();
    let alpha = (-e.z).atan2(e.x);
    let beta = e.y.asin();
    let r = ry(alpha) * rz(beta);
    let shift = Vec3::new(l1, 0.0, 0.0);
    let s2 = r * (d.geometry.s(1) + shift);
    let s3 = r * (d.geometry.s(2) + shift);
    let u2 = (s2 - d.geometry.u(1)).normalize();
    let u3 = (s3 - d.geometry.u(2)).normalize();
    let c = r * (desc.mass.thigh_com_t_m + shift);
    let n = Vec3::y().cross(&(ry(alpha) * Vec3::z()));
    let f = r_bl.transpose() * force_b;
    let g = r_bl.transpose() * gravity_b * desc.mass.thigh_mass_kg;
    let a = Matrix3::from_columns(&[s2.cross(&u2), s3.cross(&u3), n]);
    let x = a.try_inverse().unwrap() * -(p.cross(&f) + c.cross(&g));
    let f1 = -e.dot(&(f + x[0] * u2 + x[1] * u3 + g));
    Vec3::new(f1, x[0], x[1])
}

#[test]
fn currents_of_one_leg_match_hand_derived_statics() {
    let (desc, mut sim) = robot("flat");
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 500);
    let leg = 4; // RM, the middle right leg
    let mut mean = Vec3::zeros();
    let n = 500;
    for _ in 0..n {
        h.step(&mut sim);
        for k in 0..3 {
            mean[k] += h.feedback.axes[3 * leg + k].current_a / n as f64;
        }
    }
    let t = sim.ground_truth();
    let foot = &t.feet[leg];
    let gravity_b = t.body_pose.rotation.inverse() * Vec3::new(0.0, -GRAVITY_M_S2, 0.0);
    let f = statics(
        &desc,
        leg,
        foot.position_body_m,
        foot.total_force_body_n,
        gravity_b,
        t.actuator_length_m[3 * leg],
    );
    let n_per_a = 0.9 * 0.5 * std::f64::consts::TAU * 350.0;
    let measured = mean * n_per_a;
    println!(
        "RM statics {f:?} N, from currents {measured:?} N, foot force {:?}",
        foot.total_force_body_n
    );
    // The foot carries about a sixth of the weight.
    assert!((foot.contact_force_world_n.y - WEIGHT_N / 6.0).abs() < 0.1 * WEIGHT_N / 6.0);
    for k in 0..3 {
        // The plant's virtual-work load agrees with the statics solution to
        // rounding (the robot is at rest, so thigh inertia contributes nothing).
        let load = t.actuator_load_n[3 * leg + k];
        assert!(
            (load - f[k]).abs() < 1e-6 * (1.0 + f[k].abs()),
            "load {load} vs statics {}",
            f[k]
        );
        // Noise averages to ~0.5 N; friction at rest is below 1 N.
        assert!(
            (measured[k] - f[k]).abs() < 3.0 + 0.01 * f[k].abs(),
            "actuator {}: currents say {} N, statics {} N",
            k + 1,
            measured[k],
            f[k]
        );
    }
}

#[test]
fn brakes_hold_the_robot_before_the_drives_are_enabled() {
    let (_, mut sim) = robot("flat");
    let y0 = sim.ground_truth().body_pose.position_m.y;
    let mut fb = octopus_bus::BusFeedback::default();
    let idle = [octopus_bus::DriveCommand::default(); 18];
    use octopus_bus::DriveBus;
    for _ in 0..1000 {
        sim.exchange(&idle, &mut fb).unwrap();
    }
    let t = sim.ground_truth();
    assert!(t.braked.iter().all(|&b| b));
    assert!(
        fb.axes
            .iter()
            .all(|a| a.status_word.state() == Cia402State::SwitchOnDisabled)
    );
    assert!(fb.axes.iter().all(|a| a.current_a.abs() < 0.06));
    assert!((t.body_pose.position_m.y - y0).abs() < 1e-9);
    assert!(((t.total_vertical_contact_force_n() - WEIGHT_N) / WEIGHT_N).abs() < 1e-3);
}

#[test]
fn robot_settles_well_within_the_default_settling_time() {
    // Placed with the feet just touching, at rest, brakes on: how long until
    // the body is still (|v| < 1 mm/s, |w| < 1 mrad/s) and the feet carry m*g
    // within 1 %? The default settle_s (0.5 s) must cover it.
    let desc = octopus_robot::RobotDescription::octopus3();
    let text = octopus_sim::BUILTIN_SCENARIOS[0]
        .1
        .replace("settle_s = 0.5", "settle_s = 0.0");
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("flat-unsettled")).unwrap();
    assert_eq!(sc.initial.settle_s, 0.0);
    let mut sim = SimRobot::new(&desc, &sc).unwrap();
    let idle = [octopus_bus::DriveCommand::default(); 18];
    let mut fb = octopus_bus::BusFeedback::default();
    use octopus_bus::DriveBus;
    let mut settled_at = None;
    for _ in 0..1000 {
        sim.exchange(&idle, &mut fb).unwrap();
        let t = sim.ground_truth();
        let still = t.body_velocity_world_m_s.norm() < 1e-3
            && t.body_angular_velocity_world_rad_s.norm() < 1e-3
            && ((t.total_vertical_contact_force_n() - WEIGHT_N) / WEIGHT_N).abs() < 0.01;
        match (still, settled_at) {
            (true, None) => settled_at = Some(t.time_s),
            (false, _) => settled_at = None,
            _ => {}
        }
    }
    let s = settled_at.expect("settles within 1 s");
    println!("settling time {s:.3} s");
    assert!(s < 0.25, "settling took {s} s");
}

#[test]
fn standing_on_a_slope_friction_holds_the_robot() {
    // 10 degrees, rising forward, under the whole robot: the feet reach down
    // to the slope, the body starts level; friction (mu 0.8 > tan 10 deg)
    // holds it, and the terrain carries exactly the weight (world y) with no
    // net horizontal force.
    let text = octopus_sim::BUILTIN_SCENARIOS[0].1.replace(
        "ground_height_m = 0.0",
        "ground_height_m = 0.0\nslope = { angle_deg = 10.0, start_z_m = 2.0 }",
    );
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("slope")).unwrap();
    let desc = octopus_robot::RobotDescription::octopus3();
    let mut sim = SimRobot::new(&desc, &sc).unwrap();
    let targets: Vec<f64> = sim.ground_truth().actuator_length_m.to_vec();
    let mut h = Holder::new(targets.try_into().unwrap());
    let z0 = sim.ground_truth().body_pose.position_m.z;
    h.run(&mut sim, 1000);
    let t = sim.ground_truth();
    let total: Vec3 = t.feet.iter().map(|f| f.contact_force_world_n).sum();
    assert!(((total.y - WEIGHT_N) / WEIGHT_N).abs() < 0.01, "{total:?}");
    assert!(
        total.x.abs() < 0.01 * WEIGHT_N && total.z.abs() < 0.01 * WEIGHT_N,
        "{total:?}"
    );
    assert!(t.feet.iter().all(|f| f.in_contact && !f.sliding));
    assert!(
        (t.body_pose.position_m.z - z0).abs() < 1e-3,
        "did not slide down"
    );
    assert!(t.body_velocity_world_m_s.norm() < 1e-4);
    // The feet stand at different heights: the front ones higher (forward is -z).
    assert!(t.feet[0].position_world_m.y > t.feet[2].position_world_m.y + 0.2);
}

#[test]
fn a_foot_out_of_reach_is_placed_above_its_block_not_refused() {
    // A 0.4 m block under the right front foot only: that leg cannot shorten
    // enough to stand on it with the body level. The plant places the foot
    // at the nearest reachable length, lifts the body until no foot is below
    // the terrain and lets it settle onto its feet (not refused).
    let text = format!(
        "{}\n[[terrain.boxes]]\nmin_m = [0.2, 0.0, -0.8]\nmax_m = [0.4, 0.4, -0.5]\n",
        octopus_sim::BUILTIN_SCENARIOS[0].1
    );
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("block")).unwrap();
    let mut sim = SimRobot::new(&octopus_robot::RobotDescription::octopus3(), &sc).unwrap();
    let targets = sim.ground_truth().actuator_length_m;
    let mut h = Holder::new(targets);
    h.run(&mut sim, 1000);
    let t = sim.ground_truth();
    // Leg 4 stands on the block; nothing is through the terrain.
    assert_eq!(t.feet[3].surface, Some(octopus_sim::Surface::BoxTop(0)));
    assert!(t.feet.iter().all(|f| f.clearance_m > -0.01), "{:?}", t.feet);
    // With its legs locked, a robot lifted that high by one foot rests on
    // only two or three feet and may rock: getting all six loaded is the
    // controller's stand-up's job, not the placement's.
    let loaded = t.feet.iter().filter(|f| f.is_loaded()).count();
    assert!(loaded >= 2, "{loaded} loaded feet");
}

#[test]
fn a_low_brick_under_one_foot_is_stood_on_from_the_start() {
    let text = format!(
        "{}\n[[terrain.boxes]]\nmin_m = [0.2, 0.0, -0.8]\nmax_m = [0.4, 0.06, -0.5]\n",
        octopus_sim::BUILTIN_SCENARIOS[0].1
    );
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("brick")).unwrap();
    let mut sim = SimRobot::new(&octopus_robot::RobotDescription::octopus3(), &sc).unwrap();
    let targets = sim.ground_truth().actuator_length_m;
    let mut h = Holder::new(targets);
    h.run(&mut sim, 300);
    let t = sim.ground_truth();
    assert_eq!(t.feet[3].surface, Some(octopus_sim::Surface::BoxTop(0)));
    assert!(t.feet.iter().all(|f| f.in_contact));
    assert!(((t.total_vertical_contact_force_n() - WEIGHT_N) / WEIGHT_N).abs() < 0.01);
    let r = t.body_pose.rotation.angle();
    assert!(r < 0.01, "body stays nearly level ({r} rad)");
}
