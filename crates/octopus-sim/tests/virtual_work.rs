//! A foot pushed with a known force: the actuator loads the plant reports
//! satisfy virtual work against the plant's own kinematics (central finite
//! differences of its forward map, a different route from the analytic
//! derivative it uses inside).

mod common;

use common::*;
use nalgebra::{Matrix3, Vector3};
use octopus_sim::{GRAVITY_M_S2, LinkagePoints};

type Vec3 = Vector3<f64>;

#[test]
fn known_force_on_a_lifted_foot_gives_virtual_work_loads() {
    let (desc, mut sim) = robot("flat");
    let leg = 1; // LM: lift it and hang a load on it, the other five stand.
    let stand = STANDING;
    let mut h = Holder::new(standing_targets(&desc));
    h.run(&mut sim, 200);
    // Raise the foot 0.08 m over 1 s, then hold.
    let kin = desc.body_kinematics();
    for c in 0..1500 {
        let s = (c as f64 / 1000.0).min(1.0);
        let mut feet = stand.map(Vec3::from);
        feet[leg].y += 0.08 * s;
        let ik = kin.inverse(&feet).unwrap();
        for k in 0..3 {
            h.targets[3 * leg + k] = ik[leg].lengths_m[k];
        }
        h.step(&mut sim);
    }
    assert!(!sim.ground_truth().feet[leg].in_contact, "foot lifted");
    let force_w = Vec3::new(60.0, -250.0, 40.0);
    sim.set_foot_external_force(leg, force_w).unwrap();
    h.run(&mut sim, 1000);
    let t = sim.ground_truth();
    let foot = &t.feet[leg];
    assert!(!foot.in_contact);
    assert_eq!(foot.external_force_world_n, force_w);
    assert_eq!(foot.total_force_world_n, force_w);
    // At rest again?
    assert!(
        t.actuator_velocity_m_s[3 * leg..3 * leg + 3]
            .iter()
            .all(|v| v.abs() < 1e-5)
    );

    // The plant's own linkage, finite-differenced in the lengths.
    let d = &desc.legs[leg];
    let g = &d.geometry;
    let lk = LinkagePoints {
        u: [g.u(1), g.u(2)],
        s: [g.s(1), g.s(2)],
        foot_t: Vec3::new(g.foot_offset_m(), 0.0, 0.0),
        com_t: desc.mass.thigh_com_t_m,
    };
    let l = Vec3::new(
        t.actuator_length_m[3 * leg],
        t.actuator_length_m[3 * leg + 1],
        t.actuator_length_m[3 * leg + 2],
    );
    let start = lk.q_for_foot(&Vec3::new(0.8, 0.0, 0.0));
    let at = |l: Vec3| lk.solve(&l, &start).expect("reachable");
    let h_m = 1e-6;
    let mut j_foot = Matrix3::zeros();
    let mut j_com = Matrix3::zeros();
    for k in 0..3 {
        let mut dl = Vec3::zeros();
        dl[k] = h_m;
        let (p, m) = (at(l + dl), at(l - dl));
        j_foot.set_column(k, &((p.foot_l - m.foot_l) / (2.0 * h_m)));
        j_com.set_column(k, &((p.com_l - m.com_l) / (2.0 * h_m)));
    }
    let r_bl = *d.mounting.rotation.matrix();
    let r_wb = *t.body_pose.rotation.matrix();
    let f_l = r_bl.transpose() * r_wb.transpose() * force_w;
    let g_l = r_bl.transpose()
        * r_wb.transpose()
        * Vec3::new(0.0, -GRAVITY_M_S2, 0.0)
        * desc.mass.thigh_mass_kg;
    // Virtual work: for any dl, f_act . dl + F . dp_foot + G . dp_com = 0.
    let expected = -(j_foot.transpose() * f_l) - j_com.transpose() * g_l;
    // Tolerance 0.01 N: what is left of the motion (thigh inertia, 10 kg at
    // ~1e-4 m/s^2) after the lift; the formula itself agrees to rounding.
    for k in 0..3 {
        let got = t.actuator_load_n[3 * leg + k];
        assert!(
            (got - expected[k]).abs() < 1e-2,
            "actuator {}: load {got} N, virtual work {} N",
            k + 1,
            expected[k]
        );
    }
    // The loads really come from the force: they differ from thigh gravity alone.
    let gravity_only = -(j_com.transpose() * g_l);
    assert!((expected - gravity_only).amax() > 100.0);
    // And the drives deliver it: currents match within noise and friction.
    let n_per_a = 0.9 * 0.5 * std::f64::consts::TAU * 350.0;
    for k in 0..3 {
        let i = h.feedback.axes[3 * leg + k].current_a;
        assert!((i * n_per_a - expected[k]).abs() < 60.0, "current {i} A");
    }
}

const STANDING: [[f64; 3]; 6] = octopus_sim::STANDING_FEET_BODY_M;

#[test]
fn scenario_external_force_acts_in_its_window_and_the_ground_takes_it() {
    // A 500 N downward push on foot 2 between 0.2 and 0.4 s: while it acts the
    // ground carries m*g + 500 N; before and after, m*g.
    let text = format!(
        "{}\n[[external_forces]]\nleg = 2\nfrom_s = 0.2\nuntil_s = 0.4\nforce_n = [0.0, -500.0, 0.0]\n",
        octopus_sim::BUILTIN_SCENARIOS[0].1
    );
    let desc = octopus_robot::RobotDescription::octopus3();
    let sc = octopus_sim::Scenario::from_toml_str(&text, std::path::Path::new("push")).unwrap();
    let mut sim = octopus_sim::SimRobot::new(&desc, &sc).unwrap();
    let mut h = Holder::new(standing_targets(&desc));
    let weight = 270.0 * 9.81;
    let mut check = |sim: &mut octopus_sim::SimRobot, until_s: f64, extra: f64| {
        while sim.time_s() < until_s - 1e-9 {
            h.step(sim);
        }
        let t = sim.ground_truth();
        let f = &t.feet[1];
        assert_eq!(f.external_force_world_n, Vec3::new(0.0, -extra, 0.0));
        let fy = t.total_vertical_contact_force_n();
        assert!(
            (fy - weight - extra).abs() < 0.01 * weight,
            "t {} s: {fy} N",
            t.time_s
        );
    };
    check(&mut sim, 0.19, 0.0);
    check(&mut sim, 0.39, 500.0);
    check(&mut sim, 0.7, 0.0);
}
