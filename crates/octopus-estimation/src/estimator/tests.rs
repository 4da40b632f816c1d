//! The estimator against synthetic, physically consistent drive data: a
//! chosen foot force mapped to actuator forces with the kinematics, plus the
//! actuator and thigh model terms computed independently (thigh weight by
//! virtual work with a finite-difference centre-of-mass Jacobian), turned
//! into currents with the drive constants.

#![allow(clippy::needless_range_loop)] // legs and axes are indexed as numbered

use super::*;
use crate::config::{FilterConfig, FilterKind};

const G: f64 = 9.81;

fn desc() -> RobotDescription {
    RobotDescription::octopus3()
}

fn config(kind: FilterKind) -> EstimationConfig {
    let mut c = EstimationConfig::default();
    c.filter.kind = kind;
    c
}

/// The standing feet of robot-iii.md in the body frame.
fn standing_feet() -> [Vec3; LEG_COUNT] {
    [
        Vec3::new(-0.3, -0.85, -0.65),
        Vec3::new(-0.45, -0.85, 0.0),
        Vec3::new(-0.3, -0.85, 0.65),
        Vec3::new(0.3, -0.85, -0.65),
        Vec3::new(0.45, -0.85, 0.0),
        Vec3::new(0.3, -0.85, 0.65),
    ]
}

fn standing_lengths(d: &RobotDescription) -> [Vec3; LEG_COUNT] {
    d.body_kinematics()
        .inverse(&standing_feet())
        .unwrap()
        .map(|s| s.lengths_m)
}

/// The thigh's centre of mass in the leg frame for actuator lengths, via FK.
fn thigh_com(d: &RobotDescription, leg: usize, l: &Vec3) -> Vec3 {
    let kin = LegKinematics::new(d.legs[leg].geometry);
    let sol = kin.forward(l, None).unwrap();
    let r = LegKinematics::rotation(sol.pose.alpha_rad, sol.pose.beta_rad);
    r * (d.mass.thigh_com_t_m + Vec3::new(sol.pose.l1_m, 0.0, 0.0))
}

/// ∂c/∂l by central differences (independent of the analytic J_c).
fn numeric_com_jacobian(d: &RobotDescription, leg: usize, l: &Vec3) -> Mat3 {
    let h = 1e-6;
    let mut j = Mat3::zeros();
    for k in 0..3 {
        let mut lp = *l;
        let mut lm = *l;
        lp[k] += h;
        lm[k] -= h;
        j.set_column(
            k,
            &((thigh_com(d, leg, &lp) - thigh_com(d, leg, &lm)) / (2.0 * h)),
        );
    }
    j
}

/// The thigh's rotation L←T for actuator lengths, via FK.
fn thigh_rotation(d: &RobotDescription, leg: usize, l: &Vec3) -> Mat3 {
    let kin = LegKinematics::new(d.legs[leg].geometry);
    let sol = kin.forward(l, None).unwrap();
    LegKinematics::rotation(sol.pose.alpha_rad, sol.pose.beta_rad)
}

/// ∂ω/∂l by central differences of the rotation: [ω]× = Ṙ·Rᵀ.
fn numeric_angular_jacobian(d: &RobotDescription, leg: usize, l: &Vec3) -> Mat3 {
    let h = 1e-6;
    let r = thigh_rotation(d, leg, l);
    let mut j = Mat3::zeros();
    for k in 0..3 {
        let mut lp = *l;
        let mut lm = *l;
        lp[k] += h;
        lm[k] -= h;
        let dr = (thigh_rotation(d, leg, &lp) - thigh_rotation(d, leg, &lm)) / (2.0 * h);
        let w = dr * r.transpose();
        j.set_column(k, &Vec3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]));
    }
    j
}

/// The plant: motor currents for leg `leg` at lengths `l`, rates `v`, `a`,
/// with the environment applying `force_body` to the foot. Coulomb friction
/// is the full F_c·sign(v) (callers keep |v| above the smoothing band, or 0).
fn plant_currents(
    d: &RobotDescription,
    leg: usize,
    l: &Vec3,
    v: &Vec3,
    a: &Vec3,
    force_body: &Vec3,
) -> Vec3 {
    plant_currents_with(d, leg, l, v, a, force_body, None)
}

/// The plant with its Coulomb sign smoothed over `coulomb_band_m_s` (as the
/// estimator's model) instead of the sharp sign.
fn plant_currents_with(
    d: &RobotDescription,
    leg: usize,
    l: &Vec3,
    v: &Vec3,
    a: &Vec3,
    force_body: &Vec3,
    coulomb_band_m_s: Option<f64>,
) -> Vec3 {
    let kin = LegKinematics::new(d.legs[leg].geometry);
    let m = &d.legs[leg].mounting;
    let sol = kin.forward(l, None).unwrap();
    let jac = kin.jacobians(&sol.pose).unwrap();
    // Actuator forces balancing the foot force (virtual work, kinematics crate).
    let f_contact = jac.force_inv * m.vector_to_leg(force_body);
    // Thigh weight and inertia by virtual work: f = −J_cᵀ·m·(g − a_c) + J_ωᵀ·I·ω̇
    // (accelerations from l̈ only: the plant moves with small velocities).
    let jc = numeric_com_jacobian(d, leg, l);
    let jw = numeric_angular_jacobian(d, leg, l);
    let r = thigh_rotation(d, leg, l);
    let inertia = r * Mat3::from_diagonal(&d.mass.thigh_inertia_kg_m2) * r.transpose();
    let g_leg = m.vector_to_leg(&Vec3::new(0.0, -G, 0.0));
    let f_leg = -(jc.transpose() * (g_leg - jc * a)) * d.mass.thigh_mass_kg
        + jw.transpose() * (inertia * (jw * a));
    let dr = &d.drive;
    let sign = |x: f64| match coulomb_band_m_s {
        Some(band) => (x / band).clamp(-1.0, 1.0),
        None if x == 0.0 => 0.0,
        None => x.signum(),
    };
    let friction = v.map(|x| dr.coulomb_friction_n * sign(x) + dr.viscous_friction_n_s_per_m * x);
    let motor = f_contact + f_leg + a * dr.reflected_inertia_kg + friction;
    // Current from force: I = F·S / (η·Kt·2π), written out from the drive constants.
    let s = dr.screw_lead_m / dr.gear_ratio;
    motor * s / (dr.screw_efficiency * dr.torque_constant_nm_per_a * std::f64::consts::TAU)
}

/// A whole-robot input: every leg at `lengths`, at rest unless overridden,
/// with foot forces `forces`.
fn static_input(
    d: &RobotDescription,
    lengths: &[Vec3; LEG_COUNT],
    forces: &[Vec3; LEG_COUNT],
) -> EstimatorInput {
    let mut input = EstimatorInput::default();
    for leg in 0..LEG_COUNT {
        let i = plant_currents(
            d,
            leg,
            &lengths[leg],
            &Vec3::zeros(),
            &Vec3::zeros(),
            &forces[leg],
        );
        set_leg(&mut input, leg, &lengths[leg], &Vec3::zeros(), &i);
    }
    input
}

fn set_leg(input: &mut EstimatorInput, leg: usize, l: &Vec3, v: &Vec3, i: &Vec3) {
    for k in 0..3 {
        input.position_m[3 * leg + k] = l[k];
        input.velocity_m_s[3 * leg + k] = v[k];
        input.current_a[3 * leg + k] = i[k];
    }
}

/// Support forces of a standing robot: 270 kg on a tripod-ish spread, plus
/// sideways components, different per leg.
fn test_forces() -> [Vec3; LEG_COUNT] {
    [
        Vec3::new(40.0, 900.0, -30.0),
        Vec3::new(-25.0, 450.0, 60.0),
        Vec3::new(0.0, 1300.0, 0.0),
        Vec3::new(10.0, 0.0, 0.0),
        Vec3::new(-80.0, 700.0, -120.0),
        Vec3::new(0.0, -200.0, 350.0),
    ]
}

#[test]
fn thigh_jacobians_match_finite_differences() {
    let d = desc();
    let lengths = standing_lengths(&d);
    for leg in 0..LEG_COUNT {
        let kin = LegKinematics::new(d.legs[leg].geometry);
        for delta in [Vec3::zeros(), Vec3::new(0.08, -0.05, 0.1)] {
            let l = lengths[leg] + delta;
            let sol = kin.forward(&l, None).unwrap();
            let jac = kin.jacobians(&sol.pose).unwrap();
            let t = thigh_jacobians(&d.mass.thigh_com_t_m, &sol, &jac).unwrap();
            assert!((t.com_m - thigh_com(&d, leg, &l)).norm() < 1e-12);
            assert!((t.rotation - thigh_rotation(&d, leg, &l)).amax() < 1e-12);
            let num = numeric_com_jacobian(&d, leg, &l);
            assert!(
                (t.linear - num).amax() < 1e-7,
                "leg {leg}: {} vs {num}",
                t.linear
            );
            let num = numeric_angular_jacobian(&d, leg, &l);
            assert!(
                (t.angular - num).amax() < 1e-7,
                "leg {leg}: {} vs {num}",
                t.angular
            );
        }
    }
}

#[test]
fn static_foot_forces_are_recovered_on_every_leg() {
    let d = desc();
    let lengths = standing_lengths(&d);
    let forces = test_forces();
    for kind in [FilterKind::Fir, FilterKind::Butterworth, FilterKind::None] {
        let mut est = ForceEstimator::new(&d, &config(kind)).unwrap();
        let input = static_input(&d, &lengths, &forces);
        for cycle in 0..60 {
            let out = est.update(&input).unwrap();
            assert_eq!(out.cycle, cycle);
            for leg in 0..LEG_COUNT {
                let e = &out.legs[leg];
                assert!(e.valid);
                assert!(
                    (e.force_body_n - forces[leg]).norm() < 1e-6,
                    "{kind:?} cycle {cycle} leg {leg}: {} vs {}",
                    e.force_body_n,
                    forces[leg]
                );
                let m = &d.legs[leg].mounting;
                assert!((m.vector_to_body(&e.force_leg_n) - e.force_body_n).norm() < 1e-9);
                assert!((e.foot_body_m - standing_feet()[leg]).norm() < 1e-9);
            }
        }
    }
}

#[test]
fn leg_weight_is_a_real_term_and_its_compensation_removes_it() {
    // With the thigh weight not compensated the estimate is off by exactly
    // the weight mapped to the foot; for a 10 kg thigh the foot sees tens of N.
    let d = desc();
    let lengths = standing_lengths(&d);
    let forces = [Vec3::zeros(); LEG_COUNT];
    let input = static_input(&d, &lengths, &forces);
    let mut cfg = config(FilterKind::None);
    cfg.compensation.leg_gravity = false;
    let mut est = ForceEstimator::new(&d, &cfg).unwrap();
    let out = est.update(&input).unwrap();
    for leg in 0..LEG_COUNT {
        let e = out.legs[leg].force_body_n;
        // Independent expectation: the foot force that the actuators' thigh
        // holding forces look like, via the numeric centre-of-mass Jacobian.
        let kin = LegKinematics::new(d.legs[leg].geometry);
        let sol = kin.forward(&lengths[leg], None).unwrap();
        let jac = kin.jacobians(&sol.pose).unwrap();
        let jc = numeric_com_jacobian(&d, leg, &lengths[leg]);
        let m = &d.legs[leg].mounting;
        let g_leg = m.vector_to_leg(&Vec3::new(0.0, -G, 0.0));
        let f_leg = -(jc.transpose() * g_leg) * d.mass.thigh_mass_kg;
        let expected = m.vector_to_body(&(jac.force * f_leg));
        assert!((e - expected).norm() < 1e-5, "leg {leg}: {e} vs {expected}");
        // Uncompensated, the thigh's weight reads as the foot pulled down by
        // about that weight (98.1 N): its centre of mass sits 0.11 m beyond
        // the thigh origin along the limb, the foot 0.10 m, so a bit more.
        assert!(e.y < -95.0 && e.y > -110.0, "leg {leg}: {e}");
    }
}

/// A leg moving with constant acceleration `acc` from speed `v0` (both per
/// actuator), every other leg standing; returns (estimated body force of the
/// moving leg per cycle).
fn moving_leg_run(cfg: &EstimationConfig, leg: usize, force: Vec3, cycles: usize) -> Vec<Vec3> {
    moving_leg_run_from(cfg, leg, force, cycles, Vec3::new(0.012, -0.010, 0.015))
}

fn moving_leg_run_from(
    cfg: &EstimationConfig,
    leg: usize,
    force: Vec3,
    cycles: usize,
    v0: Vec3,
) -> Vec<Vec3> {
    let d = desc();
    let lengths = standing_lengths(&d);
    let forces = test_forces();
    let mut est = ForceEstimator::new(&d, cfg).unwrap();
    let mut base = static_input(&d, &lengths, &forces);
    let acc = Vec3::new(0.30, -0.20, 0.25);
    let dt = 1.0 / cfg.sample_rate_hz;
    let mut out = Vec::new();
    for k in 0..cycles {
        let t = k as f64 * dt;
        let l = lengths[leg] + v0 * t + acc * (0.5 * t * t);
        let v = v0 + acc * t;
        let i = plant_currents(&d, leg, &l, &v, &acc, &force);
        set_leg(&mut base, leg, &l, &v, &i);
        out.push(est.update(&base).unwrap().legs[leg].force_body_n);
    }
    out
}

#[test]
fn moving_leg_force_is_recovered_with_every_filter() {
    let force = Vec3::new(30.0, 250.0, -400.0);
    for kind in [FilterKind::None, FilterKind::Fir, FilterKind::Butterworth] {
        let cfg = config(kind);
        let est = moving_leg_run(&cfg, 4, force, 120);
        // From cycle 1 on (the first acceleration of an unfiltered start is 0)
        // the unfiltered recovery is exact. The FIR is exact once its window
        // holds only real samples (cycle 40), up to the curvature of the
        // kinematics over its 20-cycle delay; the Butterworth once the
        // transient of its constant-input start has died out.
        let (from, tol) = match kind {
            FilterKind::None => (1, 1e-6),
            FilterKind::Fir => (41, 1e-3),
            FilterKind::Butterworth => (100, 0.02),
        };
        for (k, f) in est.iter().enumerate().skip(from) {
            assert!((f - force).norm() < tol, "{kind:?} cycle {k}: {f}");
        }
    }
}

#[test]
fn disabling_a_compensation_term_adds_exactly_that_term() {
    // Same motion, each term off in turn: the actuator-space error is the
    // term itself, so the foot error is its Jacobian image (and non-zero).
    let force = Vec3::new(0.0, 300.0, 0.0);
    let full = moving_leg_run(&config(FilterKind::None), 4, force, 30);
    let mut sizes = Vec::new();
    for term in 0..5 {
        let mut cfg = config(FilterKind::None);
        let c = &mut cfg.compensation;
        let flags = [
            &mut c.actuator_inertia,
            &mut c.coulomb_friction,
            &mut c.viscous_friction,
            &mut c.leg_gravity,
            &mut c.leg_inertia,
        ];
        *flags[term] = false;
        let off = moving_leg_run(&cfg, 4, force, 30);
        let err = (off[29] - full[29]).norm();
        sizes.push(err);
    }
    // Hand magnitudes in actuator space: inertia 560 kg × 0.3 m/s² = 168 N,
    // Coulomb 20 N, viscous 30 N·s/m × ~0.02 m/s ≈ 0.6 N, thigh weight about
    // 100 N; the thigh's inertia is 10 kg at accelerations the short UPS
    // levers (0.24 m vs 0.9 m to the foot) amplify about fourfold. The foot
    // sees them scaled by the Jacobian (order one).
    let [inertia, coulomb, viscous, gravity, leg_inertia] = sizes[..] else {
        unreachable!()
    };
    assert!(inertia > 100.0, "{sizes:?}");
    assert!(coulomb > 10.0 && coulomb < 100.0, "{sizes:?}");
    assert!(viscous > 0.1 && viscous < 5.0, "{sizes:?}");
    assert!(gravity > 20.0 && gravity < 200.0, "{sizes:?}");
    assert!(leg_inertia > 0.05 && leg_inertia < 50.0, "{sizes:?}");
    // And the full model recovers the force (checked exactly elsewhere).
    assert!((full[29] - force).norm() < 1e-6);
}

#[test]
fn coulomb_term_is_smoothed_inside_the_band() {
    let d = desc();
    let mut cfg = config(FilterKind::None);
    cfg.compensation.coulomb_velocity_band_m_s = 0.004;
    let model = LegModel::new(&d, &cfg.compensation);
    let z = Vec3::zeros();
    let thigh = ThighJacobians {
        com_m: z,
        linear: Mat3::identity(),
        angular: Mat3::identity(),
        rotation: Mat3::identity(),
    };
    let v = Vec3::new(0.001, -0.002, 0.01);
    let c = v.map(|x| model.coulomb(x));
    // 20 N × (0.25, −0.5, 1).
    assert!((c - Vec3::new(5.0, -10.0, 20.0)).norm() < 1e-12);
    let t = model_terms(&model, &thigh, &z, &z, &v, &z, &c);
    assert_eq!(t.coulomb_n, c);
    assert!((t.viscous_n - Vec3::new(0.03, -0.06, 0.3)).norm() < 1e-12);
}

#[test]
fn screw_force_per_amp_follows_eq_19() {
    // η·Kt·2π/S = 0.9 × 0.5 × 2π × 350 = 989.6 N/A.
    let d = desc();
    let model = LegModel::new(&d, &CompensationConfig::default());
    assert!((model.force_per_amp_n - 0.9 * 0.5 * std::f64::consts::TAU * 350.0).abs() < 1e-9);
    assert!((model.force_per_amp_n - 989.6).abs() < 0.1);
}

#[test]
fn calibration_removes_a_bias_and_survives_a_round_trip() {
    let d = desc();
    let lengths = standing_lengths(&d);
    let standing = test_forces();
    let mut input = static_input(&d, &lengths, &standing);
    // Current-sensor offsets the model knows nothing about.
    for (ax, i) in input.current_a.iter_mut().enumerate() {
        *i += 0.01 * (ax as f64 - 8.0);
    }
    let cfg = config(FilterKind::Fir);
    let mut est = ForceEstimator::new(&d, &cfg).unwrap();
    est.start_calibration_cycles(100).unwrap();
    for k in 0..100 {
        est.update(&input).unwrap();
        let expect = if k < 99 {
            CalibrationStatus::Capturing {
                captured: k + 1,
                target: 100,
            }
        } else {
            CalibrationStatus::Complete
        };
        assert_eq!(est.calibration_status(), &expect);
    }
    let cal = est.calibration().unwrap().clone();
    assert_eq!(cal.config_id, est.config_id());
    assert_eq!(cal.cycles, 100);
    // After calibration the standing estimate reads zero.
    let out = est.update(&input).unwrap();
    for leg in 0..LEG_COUNT {
        assert!(out.legs[leg].force_body_n.norm() < 1e-6, "leg {leg}");
        assert_eq!(
            out.legs[leg].terms.bias_n,
            Vec3::from(cal.bias_actuator_n[leg])
        );
    }

    // A fresh estimator with the stored text gives the same estimate for a
    // load hung from leg 3 (experiment 5.1: the load's pull, straight down).
    let text = cal.to_toml_string();
    let loaded = Calibration::from_toml_str(&text, std::path::Path::new("cal.toml")).unwrap();
    let mut fresh = ForceEstimator::new(&d, &cfg).unwrap();
    fresh.apply_calibration(loaded).unwrap();
    let mut loaded_forces = standing;
    loaded_forces[2] += Vec3::new(0.0, -300.0, 0.0);
    let mut loaded_input = static_input(&d, &lengths, &loaded_forces);
    loaded_input.current_a = {
        let mut c = loaded_input.current_a;
        for (ax, i) in c.iter_mut().enumerate() {
            *i += 0.01 * (ax as f64 - 8.0);
        }
        c
    };
    let out = fresh.update(&loaded_input).unwrap();
    assert!((out.legs[2].force_body_n - Vec3::new(0.0, -300.0, 0.0)).norm() < 1e-6);
    assert!(out.legs[0].force_body_n.norm() < 1e-6);

    // Another config refuses it, naming both identifiers.
    let other = ForceEstimator::new(&d, &config(FilterKind::Butterworth)).unwrap();
    let mut other = other;
    let e = other.apply_calibration(cal.clone()).unwrap_err();
    assert!(matches!(e, CalibrationError::ConfigMismatch { .. }));
    assert!(e.to_string().contains(&cal.config_id) && e.to_string().contains(other.config_id()));
    assert!(other.calibration().is_none());
    fresh.clear_calibration();
    assert!(
        fresh.update(&loaded_input).unwrap().legs[0]
            .force_body_n
            .norm()
            > 1.0
    );
}

#[test]
fn calibration_fails_if_the_robot_moves() {
    let d = desc();
    let lengths = standing_lengths(&d);
    let mut input = static_input(&d, &lengths, &test_forces());
    let mut est = ForceEstimator::new(&d, &config(FilterKind::None)).unwrap();
    est.start_calibration();
    est.update(&input).unwrap();
    input.velocity_m_s[7] = 0.01;
    est.update(&input).unwrap();
    match est.calibration_status() {
        CalibrationStatus::Failed(CalibrationError::Moved {
            axis, speed_m_s, ..
        }) => {
            assert_eq!((axis.leg, axis.actuator), (3, 2));
            assert!((speed_m_s - 0.01).abs() < 1e-12);
        }
        s => panic!("{s:?}"),
    }
    assert!(est.calibration().is_none());
    assert_eq!(
        est.start_calibration_cycles(0),
        Err(CalibrationError::NoCycles)
    );
}

#[test]
fn non_finite_input_is_refused_without_touching_the_state() {
    let d = desc();
    let lengths = standing_lengths(&d);
    let input = static_input(&d, &lengths, &test_forces());
    let mut a = ForceEstimator::new(&d, &config(FilterKind::Butterworth)).unwrap();
    let mut b = a.clone();
    a.update(&input).unwrap();
    b.update(&input).unwrap();
    let mut bad = input;
    bad.current_a[13] = f64::NAN;
    let e = a.update(&bad).unwrap_err();
    assert_eq!(
        e.to_string(),
        "leg 5 actuator 2: current is not finite (NaN); estimate not updated"
    );
    let mut changed = input;
    changed.current_a[4] += 0.5;
    // The refused cycle still counts as a cycle but changed no filter.
    let fa = *a.update(&changed).unwrap();
    b.update(&bad).unwrap_err();
    let fb = *b.update(&changed).unwrap();
    assert_eq!(fa, fb);
    assert_eq!(fa.cycle, 2);
}

#[test]
fn a_leg_whose_kinematics_fail_is_reported_and_the_others_go_on() {
    let d = desc();
    let lengths = standing_lengths(&d);
    let forces = test_forces();
    let mut input = static_input(&d, &lengths, &forces);
    let mut est = ForceEstimator::new(&d, &config(FilterKind::None)).unwrap();
    est.update(&input).unwrap();
    input.position_m[6] = 2.0; // leg 3 actuator 1, far outside its stroke
    let e = est.update(&input).unwrap_err();
    assert!(matches!(e, EstimateError::Kinematics { leg: 3, .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with("leg 3: actuator 1 length 2.000000 m is outside"),
        "{e}"
    );
    let out = est.estimate();
    assert!(!out.legs[2].valid);
    assert!(
        (out.legs[2].force_body_n - forces[2]).norm() < 1e-6,
        "last good value kept"
    );
    for leg in [0, 1, 3, 4, 5] {
        assert!(out.legs[leg].valid);
        assert!((out.legs[leg].force_body_n - forces[leg]).norm() < 1e-6);
    }
}

#[test]
fn touchdown_fires_at_the_hand_derived_cycle_through_the_fir() {
    // Leg 1's vertical force is 5 N at cycle 50 and rises 10 N per cycle. The
    // FIR delays a ramp by exactly 20 cycles, so the filtered force is 995 N
    // at cycle 50 + 99 + 20 = 169 and 1005 N at 170: the threshold is crossed
    // at 170, and with a 2-cycle debounce the event fires at 171.
    let d = desc();
    let lengths = standing_lengths(&d);
    let mut cfg = config(FilterKind::Fir);
    cfg.contact.debounce_cycles = 2;
    let mut pipe = crate::ContactEstimation::new(&d, &cfg).unwrap();
    let mut events = Vec::new();
    for k in 0..300u64 {
        let mut forces = [Vec3::zeros(); LEG_COUNT];
        if k >= 50 {
            forces[0] = Vec3::new(0.0, 10.0 * (k - 50) as f64 + 5.0, 0.0);
        }
        let input = static_input(&d, &lengths, &forces);
        let (_, ev) = pipe.update(&input).unwrap();
        events.extend(ev.iter().copied());
    }
    assert_eq!(events.len(), 1, "{events:?}");
    let e = events[0];
    assert_eq!((e.leg, e.kind), (0, crate::ContactEventKind::Touchdown));
    assert_eq!((e.crossed_cycle, e.cycle), (170, 171));
}

#[test]
fn filtering_the_positions_keeps_pose_and_current_aligned() {
    // With the raw pose, the filtered current (≈20 cycles old) is mapped
    // through today's Jacobian: the error grows with speed (here to ~3 N at
    // 0.07 m/s). With the positions filtered alike it all but vanishes.
    let force = Vec3::new(30.0, 250.0, -400.0);
    for kind in [FilterKind::Fir, FilterKind::Butterworth] {
        let mut cfg = config(kind);
        let aligned = moving_leg_run(&cfg, 4, force, 200);
        cfg.filter.positions = false;
        let raw = moving_leg_run(&cfg, 4, force, 200);
        let (a, r) = ((aligned[199] - force).norm(), (raw[199] - force).norm());
        assert!(
            a < 0.01 && r > 1.0,
            "{kind:?}: aligned {a} N, raw pose {r} N"
        );
    }
}

#[test]
fn bus_feedback_maps_axis_by_axis() {
    let mut fb = BusFeedback::default();
    for (i, ax) in fb.axes.iter_mut().enumerate() {
        ax.position_m = 0.7 + i as f64 * 1e-3;
        ax.velocity_m_s = -(i as f64);
        ax.current_a = 0.5 * i as f64;
    }
    let input = EstimatorInput::from_bus(&fb);
    for i in 0..AXIS_COUNT {
        assert_eq!(input.position_m[i], 0.7 + i as f64 * 1e-3);
        assert_eq!(input.velocity_m_s[i], -(i as f64));
        assert_eq!(input.current_a[i], 0.5 * i as f64);
    }
}

#[test]
fn all_compensation_off_gives_the_bare_jacobian_image() {
    let d = desc();
    let lengths = standing_lengths(&d);
    let mut cfg = config(FilterKind::None);
    cfg.compensation = CompensationConfig::disabled();
    let mut est = ForceEstimator::new(&d, &cfg).unwrap();
    let mut input = static_input(&d, &lengths, &[Vec3::zeros(); LEG_COUNT]);
    input.current_a = [1.0; AXIS_COUNT];
    let out = est.update(&input).unwrap();
    for leg in 0..LEG_COUNT {
        let kin = LegKinematics::new(d.legs[leg].geometry);
        let sol = kin.forward(&lengths[leg], None).unwrap();
        let jac = kin.jacobians(&sol.pose).unwrap();
        // 1 A on each motor: 989.6 N on each screw, mapped by J.
        let f = jac.force * Vec3::repeat(d.drive.screw_force_per_amp_n());
        assert!((out.legs[leg].force_leg_n - f).norm() < 1e-9);
        let along = out.legs[leg].force_along(&Vec3::new(0.0, -2.0, 0.0));
        assert!((along + out.legs[leg].force_body_n.y).abs() < 1e-9);
    }
}

#[test]
fn current_noise_is_attenuated_as_the_filter_predicts() {
    // White current noise (σ = 0.02 A ≈ 20 N per screw). The estimate is
    // linear in the currents, so the force noise scales with the filter's
    // white-noise gain √Σh²: for the 41-tap FIR that is computed from its
    // taps, for the Butterworth from its impulse response.
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};
    let d = desc();
    let lengths = standing_lengths(&d);
    let base = static_input(&d, &lengths, &test_forces());
    let run = |kind: FilterKind| -> f64 {
        let mut rng = SmallRng::seed_from_u64(7);
        let mut est = ForceEstimator::new(&d, &config(kind)).unwrap();
        let (mut sum, mut sum_sq, mut n) = (0.0, 0.0, 0.0);
        for k in 0..20_000 {
            let mut input = base;
            for i in input.current_a.iter_mut() {
                // Box-Muller.
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
                *i += 0.02 * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            }
            let e = est.update(&input).unwrap().legs[4].force_body_n.y - test_forces()[4].y;
            if k >= 1000 {
                sum += e;
                sum_sq += e * e;
                n += 1.0;
            }
        }
        (sum_sq / n - (sum / n).powi(2)).sqrt()
    };
    let raw = run(FilterKind::None);
    let fir = run(FilterKind::Fir);
    let bw = run(FilterKind::Butterworth);
    let f = FilterConfig::default();
    let h = crate::filter::fir_lowpass_taps(f.fir_taps, f.fir_cutoff_hz, 1000.0);
    let fir_gain = h.iter().map(|c| c * c).sum::<f64>().sqrt();
    let mut bq = crate::filter::ChannelFilter::new(
        &FilterConfig {
            kind: FilterKind::Butterworth,
            ..f
        },
        1000.0,
    );
    let (mut out, mut energy) = ([0.0; AXIS_COUNT], 0.0);
    bq.process(&[0.0; AXIS_COUNT], &mut out, None);
    for k in 0..2000 {
        let mut x = [0.0; AXIS_COUNT];
        x[0] = if k == 0 { 1.0 } else { 0.0 };
        bq.process(&x, &mut out, None);
        energy += out[0] * out[0];
    }
    let bw_gain = energy.sqrt();
    // Raw noise: tens of newtons at the foot.
    assert!(raw > 10.0, "raw σ {raw} N");
    assert!(
        (fir / raw - fir_gain).abs() < 0.05 * fir_gain,
        "FIR {} vs {fir_gain}",
        fir / raw
    );
    assert!(
        (bw / raw - bw_gain).abs() < 0.05 * bw_gain,
        "BW {} vs {bw_gain}",
        bw / raw
    );
    // Both cut the noise at least threefold.
    assert!(fir_gain < 0.33 && bw_gain < 0.33, "{fir_gain} {bw_gain}");
}

/// Distance along a straight move of `dist` m with a trapezoidal speed
/// profile (`v_max`, `a_max`) at time `t`.
fn trapezoid(dist: f64, v_max: f64, a_max: f64, t: f64) -> f64 {
    let t_acc = v_max / a_max;
    let d_acc = 0.5 * a_max * t_acc * t_acc;
    let t_flat = (dist - 2.0 * d_acc) / v_max;
    let total = 2.0 * t_acc + t_flat;
    let t = t.clamp(0.0, total);
    if t < t_acc {
        0.5 * a_max * t * t
    } else if t < t_acc + t_flat {
        d_acc + v_max * (t - t_acc)
    } else {
        let r = total - t;
        dist - 0.5 * a_max * r * r
    }
}

/// Peak |estimated force| of leg 4 (RF) swinging free in the air: up 0.1 m,
/// then forward 0.15 m, trapezoidal speed (0.05 m/s, 0.5 m/s²) as the gait
/// does, for `cfg`; the plant's Coulomb sign sharp or smoothed.
fn free_swing_peak(cfg: &EstimationConfig, plant_band: Option<f64>) -> f64 {
    let d = desc();

    let body = d.body_kinematics();
    let lengths = standing_lengths(&d);
    let forces = test_forces();
    let mut input = static_input(&d, &lengths, &forces);
    let mut est = ForceEstimator::new(&d, cfg).unwrap();
    let leg = 3;
    let start = standing_feet()[leg];
    let foot_at = |t: f64| {
        start
            + Vec3::new(0.0, trapezoid(0.1, 0.05, 0.5, t), 0.0)
            + Vec3::new(0.0, 0.0, -trapezoid(0.15, 0.05, 0.5, t - 2.2))
    };
    let lengths_at = |t: f64| {
        let p = body.mounting(leg).to_leg(&foot_at(t));
        body.leg(leg).inverse(&p).unwrap().lengths_m
    };
    let h = 1e-4;
    let mut peak: f64 = 0.0;
    for k in 0..5500 {
        let t = k as f64 * 1e-3;
        let l = lengths_at(t);
        let (lp, lm) = (lengths_at(t + h), lengths_at(t - h));
        let v = (lp - lm) / (2.0 * h);
        let a = (lp - 2.0 * l + lm) / (h * h);
        let i = plant_currents_with(&d, leg, &l, &v, &a, &Vec3::zeros(), plant_band);
        set_leg(&mut input, leg, &l, &v, &i);
        let f = est.update(&input).unwrap().legs[leg].force_body_n;
        if k > 100 {
            peak = peak.max(f.norm());
        }
    }
    peak
}

#[test]
fn free_swing_reads_near_zero_and_far_below_the_thresholds() {
    // Every term is filtered alike, so with a plant that matches the model
    // the swing's 560 kg reflected inertia cancels to a fraction of a newton
    // through the FIR (exact alignment) and to a few newtons through the
    // Butterworth (aligned to first order). Against a plant with the sharp
    // Coulomb sign what remains is the smoothing band at starts and stops.
    let band = CompensationConfig::default().coulomb_velocity_band_m_s;
    let fir = config(FilterKind::Fir);
    let bw = config(FilterKind::Butterworth);
    let fir_matched = free_swing_peak(&fir, Some(band));
    let bw_matched = free_swing_peak(&bw, Some(band));
    let fir_sharp = free_swing_peak(&fir, None);
    let bw_sharp = free_swing_peak(&bw, None);
    assert!(fir_matched < 0.5, "FIR {fir_matched} N");
    assert!(bw_matched < 5.0, "Butterworth {bw_matched} N");
    assert!(
        fir_sharp < 10.0 && bw_sharp < 10.0,
        "sharp Coulomb: {fir_sharp} N, {bw_sharp} N"
    );
    // Without the actuator terms the swing alone reads hundreds of newtons,
    // a quarter of the way to the 800 N obstacle threshold.
    let mut off = fir.clone();
    off.compensation.actuator_inertia = false;
    off.compensation.coulomb_friction = false;
    off.compensation.viscous_friction = false;
    let uncompensated = free_swing_peak(&off, None);
    assert!(
        uncompensated > 200.0,
        "uncompensated peak {uncompensated} N"
    );
}

#[test]
fn gravity_can_be_turned_for_a_tilted_body() {
    // Gravity along body −z instead of −y: the uncompensated estimate of the
    // thigh's weight turns with it (now along −z), and with compensation on a
    // plant with that gravity is recovered exactly.
    let d = desc();
    let lengths = standing_lengths(&d);
    let g_body = Vec3::new(0.0, 0.0, -G);
    let mut cfg = config(FilterKind::None);
    cfg.compensation.leg_gravity = false;
    let mut est = ForceEstimator::new(&d, &cfg).unwrap();
    est.set_gravity_body(g_body);
    let mut input = static_input(&d, &lengths, &[Vec3::zeros(); LEG_COUNT]);
    // The plant of static_input has gravity along −y; rebuild leg 2's
    // currents with gravity along −z via the thigh's numeric Jacobian.
    let leg = 1;
    let jc = numeric_com_jacobian(&d, leg, &lengths[leg]);
    let m = &d.legs[leg].mounting;
    let f_leg = -(jc.transpose() * m.vector_to_leg(&g_body)) * d.mass.thigh_mass_kg;
    let i = f_leg / d.drive.screw_force_per_amp_n();
    set_leg(&mut input, leg, &lengths[leg], &Vec3::zeros(), &i);
    let uncompensated = est.update(&input).unwrap().legs[leg].force_body_n;
    assert!(
        uncompensated.z < -90.0 && uncompensated.y.abs() < 0.3 * uncompensated.z.abs(),
        "{uncompensated}"
    );
    cfg.compensation.leg_gravity = true;
    let mut est = ForceEstimator::new(&d, &cfg).unwrap();
    est.set_gravity_body(g_body);
    let f = est.update(&input).unwrap().legs[leg].force_body_n;
    assert!(f.norm() < 1e-6, "{f}");
}

#[test]
fn obstacle_push_from_the_front_fires_through_the_pipeline() {
    // Leg 4 (RF) swinging forward meets a brick: the brick pushes the foot
    // backward, +z in the body frame, 4 N at cycle 50 rising 8 N per cycle.
    // Raw crossing of 800 N at cycle 150, through the FIR at 170, fired at
    // 171 (debounce 2). A forward pull of the same size fires nothing. Then
    // the push is removed at once: the filtered force falls below 100 N
    // within the FIR's window, and ObstacleCleared follows.
    let d = desc();
    let lengths = standing_lengths(&d);
    let cfg = config(FilterKind::Fir);
    for sign in [1.0, -1.0] {
        let mut pipe = crate::ContactEstimation::new(&d, &cfg).unwrap();
        let mut events = Vec::new();
        for k in 0..400u64 {
            let mut forces = [Vec3::zeros(); LEG_COUNT];
            if (50..250).contains(&k) {
                forces[3] = Vec3::new(0.0, 0.0, sign * (8.0 * (k - 50) as f64 + 4.0));
            }
            let input = static_input(&d, &lengths, &forces);
            let (_, ev) = pipe.update(&input).unwrap();
            events.extend(ev.iter().map(|e| (e.leg, e.kind, e.crossed_cycle, e.cycle)));
        }
        if sign < 0.0 {
            assert!(events.is_empty(), "{events:?}");
            continue;
        }
        use crate::ContactEventKind::*;
        assert_eq!(events.len(), 2, "{events:?}");
        assert_eq!(events[0], (3, Obstacle, 170, 171));
        let (leg, kind, _, cleared) = events[1];
        assert_eq!((leg, kind), (3, ObstacleCleared));
        // The 1596 N push ends after cycle 249; the FIR's output is below
        // 100 N once fewer than ~1/16 of its weight still sees it.
        assert!(cleared > 250 && cleared < 250 + 41, "{cleared}");
    }
}
