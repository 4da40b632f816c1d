//! The richer terrain in the whole plant: a start yaw, a slope patch across
//! the robot, a height map, rotated boxes, a friction region and a push on
//! the body, each judged by statics (weight balance, force balance) and by
//! the true pose.

mod common;

use common::*;
use nalgebra::Vector3;
use octopus_robot::RobotDescription;
use octopus_sim::{Scenario, SimRobot};

type Vec3 = Vector3<f64>;

/// 270 kg * g.
const WEIGHT_N: f64 = 270.0 * 9.81;

fn settled(extra: &str, cycles: usize) -> SimRobot {
    let text = format!("{}\n{extra}\n", octopus_sim::BUILTIN_SCENARIOS[0].1);
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("terrain-test")).unwrap();
    let mut sim = SimRobot::new(&RobotDescription::octopus3(), &sc).unwrap();
    let mut h = Holder::new(sim.ground_truth().actuator_length_m);
    h.run(&mut sim, cycles);
    sim
}

fn sum_forces(sim: &SimRobot) -> Vec3 {
    sim.ground_truth()
        .feet
        .iter()
        .map(|f| f.contact_force_world_n)
        .sum()
}

#[test]
fn a_start_yaw_turns_the_body_and_the_feet_with_it() {
    let flat = octopus_sim::BUILTIN_SCENARIOS[0].1;
    assert!(
        flat.contains("\nyaw_deg = 0.0"),
        "flat scenario states its start yaw"
    );
    let text = flat.replace("\nyaw_deg = 0.0", "\nyaw_deg = 30.0");
    let sc = Scenario::from_toml_str(&text, std::path::Path::new("yaw")).unwrap();
    let mut sim = SimRobot::new(&RobotDescription::octopus3(), &sc).unwrap();
    let mut h = Holder::new(sim.ground_truth().actuator_length_m);
    h.run(&mut sim, 300);
    let t = sim.ground_truth();
    let [roll, pitch, yaw] = t.body_attitude_rad();
    assert!((yaw - 30f64.to_radians()).abs() < 1e-3, "yaw {yaw}");
    assert!(roll.abs() < 1e-3 && pitch.abs() < 1e-3, "{roll} {pitch}");
    // The right front foot (B (0.3, -0.85, -0.65)) turned 30 deg CCW about +y.
    let a = 30f64.to_radians();
    let expect = Vec3::new(
        0.3 * a.cos() - 0.65 * a.sin(),
        0.0,
        -0.3 * a.sin() - 0.65 * a.cos(),
    );
    let p = t.feet[3].position_world_m;
    assert!(
        (p.x - expect.x).abs() < 0.01 && (p.z - expect.z).abs() < 0.01,
        "{p:?} vs {expect:?}"
    );
}

#[test]
fn across_a_15_deg_patch_the_robot_stands_level_and_the_feet_carry_the_weight() {
    // The ground rises to the left (heading 90 deg) at 15 deg under the robot.
    let sim = settled(
        "[[terrain.patches]]\ncentre_xz_m = [0.0, 0.0]\nrise_heading_deg = 90.0\n\
         angle_deg = 15.0\nlength_m = 4.0\nwidth_m = 4.0\n",
        1000,
    );
    let t = sim.ground_truth();
    let total = sum_forces(&sim);
    assert!(((total.y - WEIGHT_N) / WEIGHT_N).abs() < 0.01, "{total:?}");
    assert!(
        total.x.abs() < 0.01 * WEIGHT_N,
        "no net sideways push {total:?}"
    );
    assert!(t.feet.iter().all(|f| f.in_contact && !f.sliding));
    // Left feet higher than right ones by about 0.6 m * tan 15 deg.
    let dy = t.feet[0].position_world_m.y - t.feet[3].position_world_m.y;
    assert!((dy - 0.6 * 15f64.to_radians().tan()).abs() < 0.02, "{dy}");
    let [roll, pitch, _] = t.body_attitude_rad();
    assert!(roll.abs() < 0.01 && pitch.abs() < 0.01, "{roll} {pitch}");
}

#[test]
fn on_a_rough_height_map_nothing_goes_through_and_the_weight_is_carried() {
    // A 5 x 5 grid of bumps up to 6 cm under the robot; the start places the
    // body above it and the plant settles it (some feet may hang).
    let rows: Vec<String> = (0..5)
        .map(|r| {
            let h: Vec<String> = (0..5)
                .map(|c| {
                    format!(
                        "{:.3}",
                        0.03 * (1.0 + ((r * 7 + c * 3) % 5) as f64 / 2.5 - 1.0)
                    )
                })
                .collect();
            format!("[{}]", h.join(", "))
        })
        .collect();
    let sim = settled(
        &format!(
            "[terrain.height_map]\norigin_xz_m = [-1.0, -1.0]\ncell_m = 0.5\nheights_m = [{}]\n",
            rows.join(", ")
        ),
        1000,
    );
    let t = sim.ground_truth();
    assert!(t.feet.iter().all(|f| f.clearance_m > -0.01), "{:?}", t.feet);
    assert!(((sum_forces(&sim).y - WEIGHT_N) / WEIGHT_N).abs() < 0.01);
    assert!(t.body_velocity_world_m_s.norm() < 1e-3);
}

#[test]
fn a_turned_box_under_one_foot_carries_it() {
    // A 0.3 m square, 5 cm high block turned 45 deg under the right middle foot.
    let sim = settled(
        "[[terrain.rotated_boxes]]\ncentre_xz_m = [0.45, 0.0]\nsize_m = [0.3, 0.05, 0.3]\nyaw_deg = 45.0\n",
        500,
    );
    let t = sim.ground_truth();
    assert_eq!(t.feet[4].surface, Some(octopus_sim::Surface::BoxTop(0)));
    assert!((t.feet[4].position_world_m.y - (0.05 + 0.04)).abs() < 0.005);
    assert!(((sum_forces(&sim).y - WEIGHT_N) / WEIGHT_N).abs() < 0.01);
}

#[test]
fn a_steady_push_on_the_body_is_balanced_by_friction_at_the_feet() {
    let sim = settled(
        "[[body_forces]]\nfrom_s = 0.0\nforce_n = [300.0, 0.0, 0.0]\npoint_body_m = [0.0, 0.0, 0.0]\n",
        1500,
    );
    let total = sum_forces(&sim);
    // Statics: the feet push back -300 N in x; the weight is still carried.
    assert!((total.x + 300.0).abs() < 10.0, "{total:?}");
    assert!(((total.y - WEIGHT_N) / WEIGHT_N).abs() < 0.01, "{total:?}");
}

#[test]
fn on_a_slippery_region_the_same_push_makes_the_feet_slide() {
    // mu 0.05 everywhere under the robot: 0.05 * 2649 N = 132 N < 300 N.
    let sim = settled(
        "[[terrain.friction]]\nmin_xz_m = [-3.0, -3.0]\nmax_xz_m = [3.0, 3.0]\nfriction_coefficient = 0.05\n\
         [[body_forces]]\nfrom_s = 0.0\nforce_n = [300.0, 0.0, 0.0]\n",
        500,
    );
    let t = sim.ground_truth();
    assert!(t.feet.iter().any(|f| f.sliding));
    assert!(
        t.body_velocity_world_m_s.x > 0.05,
        "{:?}",
        t.body_velocity_world_m_s
    );
}
