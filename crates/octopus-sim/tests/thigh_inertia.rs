//! Thigh inertia in the actuator loads: a lifted leg swung quickly. Energy
//! balance, independent of how the plant computes the loads: the work the
//! actuators do on the linkage (true load integrated over the true travel)
//! equals the change of the thigh's kinetic + potential energy, the energy
//! finite-differenced along the true trajectory (no foot force acts).

mod common;

use common::*;
use nalgebra::{Matrix3, Rotation3, Vector3};
use octopus_sim::{GRAVITY_M_S2, LinkagePoints};

type Vec3 = Vector3<f64>;

#[test]
fn actuator_work_equals_the_swinging_thighs_energy_change() {
    let (desc, mut sim) = robot("flat");
    let leg = 1; // LM
    let kin = desc.body_kinematics();
    let mut h = Holder::new(standing_targets(&desc));
    // Lift the foot 0.07 m, then swing the three actuators sinusoidally
    // (2.5 Hz, 10-12 mm: up to 0.19 m/s and 3 m/s^2, inside the drives'
    // speed and current limits) so the thigh accelerates at up to ~10 m/s^2.
    let lifted = {
        let mut feet = STANDING.map(Vec3::from);
        feet[leg].y += 0.07;
        kin.inverse(&feet).unwrap()[leg].lengths_m
    };
    let foot_at = |t: f64| {
        let mut feet = STANDING.map(Vec3::from);
        feet[leg].y += 0.07 * (t / 0.5).min(1.0);
        let base = if t < 0.5 {
            kin.inverse(&feet).unwrap()[leg].lengths_m
        } else {
            lifted
        };
        let s = ((t - 0.8).max(0.0) / 0.5).min(1.0);
        let w = std::f64::consts::TAU * 2.5;
        base + s * Vec3::new(
            0.012 * (w * t).sin(),
            0.010 * (w * t + 2.0).sin(),
            0.010 * (w * t + 4.0).sin(),
        )
    };
    let d = &desc.legs[leg];
    let g = &d.geometry;
    let lk = LinkagePoints {
        u: [g.u(1), g.u(2)],
        s: [g.s(1), g.s(2)],
        foot_t: Vec3::new(g.foot_offset_m(), 0.0, 0.0),
        com_t: desc.mass.thigh_com_t_m,
    };
    let r_bl = *d.mounting.rotation.matrix();
    let m_t = desc.mass.thigh_mass_kg;
    let i_t = Matrix3::from_diagonal(&desc.mass.thigh_inertia_kg_m2);
    let mut q = lk.q_for_foot(&Vec3::new(0.8, 0.0, 0.0));
    // Per cycle: thigh CoM (world), thigh rotation (world), actuator power.
    let mut com = Vec::new();
    let mut rot = Vec::new();
    let mut power = Vec::new(); // cumulative actuator work (J)
    for c in 0..2600 {
        let t = c as f64 * 1e-3;
        let l = foot_at(t);
        for k in 0..3 {
            h.targets[3 * leg + k] = l[k];
        }
        h.step(&mut sim);
        if c < 1400 {
            continue; // lift, then ramp up the swing
        }
        let truth = sim.ground_truth();
        assert!(!truth.feet[leg].in_contact);
        for k in 0..3 {
            // Inside the limits: no saturation, no voltage limit.
            let st = h.feedback.axes[3 * leg + k].status_word;
            assert!(!st.has(octopus_bus::cia402::StatusWord::INTERNAL_LIMIT));
            assert!(truth.actuator_velocity_m_s[3 * leg + k].abs() < 0.2362);
        }
        let lengths = Vec3::new(
            truth.actuator_length_m[3 * leg],
            truth.actuator_length_m[3 * leg + 1],
            truth.actuator_length_m[3 * leg + 2],
        );
        let st = lk.solve(&lengths, &q).unwrap();
        q = st.q;
        let pose = &truth.body_pose;
        com.push(pose.to_world(&(r_bl * st.com_l + d.mounting.origin_m)));
        rot.push(*pose.rotation.matrix() * r_bl * st.rotation);
        power.push(
            (0..3)
                .map(|k| truth.actuator_work_j[3 * leg + k])
                .sum::<f64>(),
        );
    }
    let dt = 1e-3;
    let energy = |k: usize| {
        let v = (com[k + 1] - com[k - 1]) / (2.0 * dt);
        let dr = Rotation3::from_matrix_unchecked(rot[k + 1] * rot[k - 1].transpose());
        let w = dr.scaled_axis() / (2.0 * dt);
        let i_w = rot[k] * i_t * rot[k].transpose();
        let kinetic = 0.5 * m_t * v.norm_squared() + 0.5 * w.dot(&(i_w * w));
        (kinetic, m_t * GRAVITY_M_S2 * com[k].y)
    };
    // Work done by the actuators since the first sample vs the thigh's
    // energy change: they must track each other all along (no dissipation
    // acts inside the linkage; friction is on the actuators' side).
    let work = |k: usize| power[k] - power[1];
    let (k0, p0) = energy(1);
    let (mut worst, mut throughput, mut kin_swing) = (0.0f64, 0.0f64, 0.0f64);
    let (mut kmin, mut kmax) = (f64::MAX, f64::MIN);
    for k in 2..com.len() - 1 {
        let (kk, pk) = energy(k);
        let de = (kk - k0) + (pk - p0);
        worst = worst.max((work(k) - de).abs());
        throughput += (power[k] - power[k - 1]).abs();
        kmin = kmin.min(kk);
        kmax = kmax.max(kk);
        if k % 100 == 0 {
            println!(
                "k={k} work {:.3} J, energy change {:.3} J (kinetic {:.3})",
                work(k),
                de,
                kk - k0
            );
        }
    }
    kin_swing = kin_swing.max(kmax - kmin);
    println!(
        "worst mismatch {worst:.3} J, |work| throughput {throughput:.2} J, kinetic swing {kin_swing:.3} J"
    );
    // Measured: mismatch 0.12 J of 25.8 J throughput, kinetic swing 1.9 J. The
    // residual is the body's sway (~3 mm/s): the body does a little work on
    // the thigh through its joints, which this balance leaves out.
    // The inertia matters: the kinetic energy swings by much more than the mismatch.
    assert!(
        kin_swing > 10.0 * worst,
        "kinetic swing {kin_swing} J vs mismatch {worst} J"
    );
    assert!(
        worst < 0.01 * throughput,
        "mismatch {worst} J of {throughput} J"
    );
}

const STANDING: [[f64; 3]; 6] = octopus_sim::STANDING_FEET_BODY_M;
