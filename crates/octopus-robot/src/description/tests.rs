//! One test per validation rule, each feeding a broken copy of the real file.

use super::*;
use crate::OCTOPUS3_TOML;

const FILE: &str = "config/octopus3.toml";

/// The real file with the `nth` (0-based) occurrence of `old` replaced by `new`.
fn mutated(old: &str, new: &str, nth: usize) -> String {
    let (idx, _) = OCTOPUS3_TOML
        .match_indices(old)
        .nth(nth)
        .unwrap_or_else(|| panic!("{old:?} occurs fewer than {} times", nth + 1));
    format!(
        "{}{}{}",
        &OCTOPUS3_TOML[..idx],
        new,
        &OCTOPUS3_TOML[idx + old.len()..]
    )
}

fn load(text: &str) -> Result<RobotDescription, DescriptionError> {
    RobotDescription::from_toml_str(text, Path::new(FILE))
}

/// Asserts the text is rejected at `key` with a rule containing `rule`, and
/// that the message names the file, the key and the rule.
fn rejects(text: &str, key: &str, rule: &str) {
    let err = load(text).expect_err("a broken file must be rejected");
    let msg = err.to_string();
    assert_eq!(err.key(), Some(key), "wrong key in: {msg}");
    assert!(msg.starts_with(&format!("{FILE}: {key}: ")), "{msg}");
    assert!(msg.contains(rule), "rule {rule:?} missing in: {msg}");
}

#[test]
fn real_robot_loads_with_the_published_numbers() {
    let r = RobotDescription::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/octopus3.toml"
    )))
    .unwrap();
    assert_eq!(
        r.legs.each_ref().map(|l| l.name.clone()),
        ["LF", "LM", "LR", "RF", "RM", "RR"].map(String::from)
    );
    assert!((r.mass.total_mass_kg() - 270.0).abs() < 1e-12);
    assert_eq!(r.tripods, [[0, 2, 4], [1, 3, 5]]);
    // Eq. 18-19 by hand: 0.9 * 0.5 N*m/A * 2*pi / (1/350 m) = 989.6017 N/A.
    assert!((r.drive.screw_force_per_amp_n() - 989.601_685_880_785_6).abs() < 1e-9);
    assert_eq!(r.find_leg("rm").unwrap().number, 5);
    assert_eq!(r.find_leg("3").unwrap().name, "LR");
    // Standing pose of robot-iii.md through the loaded mountings.
    let body = r.body_kinematics();
    let lf = body
        .inverse(&[
            Vec3::new(-0.3, -0.85, -0.65),
            Vec3::new(-0.45, -0.85, 0.0),
            Vec3::new(-0.3, -0.85, 0.65),
            Vec3::new(0.3, -0.85, -0.65),
            Vec3::new(0.45, -0.85, 0.0),
            Vec3::new(0.3, -0.85, 0.65),
        ])
        .unwrap();
    assert!((lf[0].lengths_m - Vec3::new(0.829115, 0.824391, 0.864024)).amax() < 1e-6);
    assert!((lf[1].lengths_m - Vec3::new(0.810581, 0.831345, 0.831345)).amax() < 1e-6);
}

#[test]
fn rotation_matrix_form_equals_angle_form() {
    // LM: Ry(180)*Rz(-70) written out as a matrix.
    let (s, c) = (70f64.to_radians().sin(), 70f64.to_radians().cos());
    let m = format!(
        "rotation = {{ matrix = [[{:.15}, {:.15}, 0.0], [{:.15}, {:.15}, 0.0], [0.0, 0.0, -1.0]] }}",
        -c, -s, -s, c
    );
    let r = load(&mutated(
        "rotation = { ry_deg = 180.0, rz_deg = -70.0 }",
        &m,
        0,
    ))
    .unwrap();
    let d = RobotDescription::octopus3();
    assert!(
        (r.legs[1].mounting.rotation.matrix() - d.legs[1].mounting.rotation.matrix()).amax()
            < 1e-12
    );
}

#[test]
fn geometry_rules_name_the_leg_key() {
    rejects(
        &mutated(
            "u2_m = [0.0, 0.234, 0.135]",
            "u2_m = [0.01, 0.234, 0.135]",
            2,
        ),
        "legs[2].u2_m",
        "U2 must lie in the leg frame's x = 0 plane",
    );
    rejects(
        &mutated("u1_m = [0.0, 0.0, 0.0]", "u1_m = [0.0, 0.0, 0.001]", 0),
        "legs[0].u1_m",
        "U1 is the leg frame's origin",
    );
    rejects(
        &mutated(
            "u3_m = [0.0, 0.234, -0.135]",
            "u3_m = [0.0, 0.24, -0.135]",
            4,
        ),
        "legs[4].u3_m",
        "U3 must be U2 mirrored",
    );
    rejects(
        &mutated(
            "s3_m = [0.0, 0.059, -0.034]",
            "s3_m = [0.0, 0.059, -0.03]",
            1,
        ),
        "legs[1].s3_m",
        "S3 must be S2 mirrored",
    );
    rejects(
        &mutated("foot_m = [0.1, 0.0, 0.0]", "foot_m = [0.1, 0.02, 0.0]", 3),
        "legs[3].foot_m",
        "foot tip must lie on the thigh's x axis",
    );
    rejects(
        &mutated(
            "stroke_l2_m = [0.698, 1.112]",
            "stroke_l2_m = [1.112, 0.698]",
            5,
        ),
        "legs[5].stroke_l2_m",
        "0 < min < max",
    );
    rejects(
        &mutated(
            "stroke_l1_m = [0.676, 1.091]",
            "stroke_l1_m = [0.676, 0.676]",
            0,
        ),
        "legs[0].stroke_l1_m",
        "0 < min < max",
    );
    rejects(
        &mutated("s2_m = [0.0, 0.059, 0.034]", "s2_m = [0.0, nan, 0.034]", 0),
        "legs[0].s2_m",
        "finite",
    );
    rejects(
        &mutated(
            "stroke_l3_m = [0.698, 1.112]",
            "stroke_l3_m = [0.698, inf]",
            2,
        ),
        "legs[2].stroke_l3_m",
        "finite",
    );
    rejects(
        &mutated("foot_radius_m = 0.04", "foot_radius_m = 0.2", 1),
        "legs[1].foot_radius_m",
        "smaller than the foot tip's distance",
    );
}

#[test]
fn mounting_rules() {
    rejects(
        &mutated(
            "origin_m = [-0.1234141, 0.0, 0.0]",
            "origin_m = [0.1234141, 0.0, 0.0]",
            0,
        ),
        "legs[1].origin_m",
        "a left leg's origin must have x < 0",
    );
    rejects(
        &mutated(
            "rotation = { ry_deg = 0.0, rz_deg = -70.0 }",
            "rotation = { ry_deg = 180.0, rz_deg = -70.0 }",
            0,
        ),
        "legs[4].rotation",
        "x axis must point outward",
    );
    rejects(
        &mutated(
            "rotation = { ry_deg = 0.0, rz_deg = -70.0 }",
            "rotation = { ry_deg = 0.0 }",
            0,
        ),
        "legs[4].rotation",
        "either both ry_deg and rz_deg",
    );
    rejects(
        &mutated(
            "rotation = { ry_deg = 0.0, rz_deg = -70.0 }",
            "rotation = { matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.1]] }",
            0,
        ),
        "legs[4].rotation.matrix",
        "must be a rotation",
    );
    rejects(
        &mutated(
            "rotation = { ry_deg = 0.0, rz_deg = -70.0 }",
            "rotation = { matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]] }",
            0,
        ),
        "legs[4].rotation.matrix",
        "determinant +1",
    );
    rejects(
        &mutated(
            "rotation = { ry_deg = 0.0, rz_deg = -70.0 }",
            "rotation = { ry_deg = nan, rz_deg = -70.0 }",
            0,
        ),
        "legs[4].rotation.ry_deg",
        "finite",
    );
}

#[test]
fn leg_set_rules() {
    rejects(
        &mutated("number = 3", "number = 2", 0),
        "legs[2].number",
        "leg number 2 is used twice",
    );
    rejects(
        &mutated("number = 6", "number = 7", 0),
        "legs[5].number",
        "from 1 to 6",
    );
    rejects(
        &mutated("name = \"RR\"", "name = \"LF\"", 0),
        "legs[5].name",
        "already used by leg 1",
    );
    rejects(
        &mutated("name = \"RR\"", "name = \"R R\"", 0),
        "legs[5].name",
        "non-empty word",
    );
    let five = OCTOPUS3_TOML[..OCTOPUS3_TOML.rfind("[[legs]]").unwrap()].to_string();
    rejects(&five, "legs", "exactly 6 legs");
    rejects(
        &mutated("name = \"Octopus III\"", "name = \" \"", 0),
        "name",
        "must not be empty",
    );
}

#[test]
fn tripod_rules() {
    rejects(
        &mutated(
            "tripods = [[1, 3, 5], [2, 4, 6]]",
            "tripods = [[1, 2, 3], [4, 5, 6]]",
            0,
        ),
        "tripods[0]",
        "must hold legs of both sides",
    );
    rejects(
        &mutated(
            "tripods = [[1, 3, 5], [2, 4, 6]]",
            "tripods = [[1, 3, 5], [2, 4, 5]]",
            0,
        ),
        "tripods[1][2]",
        "leg 5 is in a tripod twice",
    );
    rejects(
        &mutated(
            "tripods = [[1, 3, 5], [2, 4, 6]]",
            "tripods = [[1, 3, 5], [2, 4, 9]]",
            0,
        ),
        "tripods[1][2]",
        "does not exist",
    );
    rejects(
        &mutated(
            "tripods = [[1, 3, 5], [2, 4, 6]]",
            "tripods = [[1, 3, 5, 2], [4, 6]]",
            0,
        ),
        "tripods",
        "two groups of three",
    );
}

#[test]
fn drive_and_mass_rules() {
    rejects(
        &mutated("gear_ratio = 3.5", "gear_ratio = 0.0", 0),
        "drive.gear_ratio",
        "greater than zero",
    );
    rejects(
        &mutated("screw_efficiency = 0.9", "screw_efficiency = 1.2", 0),
        "drive.screw_efficiency",
        "at most 1",
    );
    rejects(
        &mutated("peak_current_a = 7.8", "peak_current_a = 2.0", 0),
        "drive.peak_current_a",
        "at least drive.rated_current_a",
    );
    rejects(
        &mutated("counts_per_m = 22937600.0", "counts_per_m = 22937000.0", 0),
        "drive.counts_per_m",
        "must equal encoder_counts_per_rev * gear_ratio / screw_lead_m",
    );
    rejects(
        &mutated("coulomb_friction_n = 20.0", "coulomb_friction_n = -1.0", 0),
        "drive.coulomb_friction_n",
        "must not be negative",
    );
    rejects(
        &mutated("max_speed_m_s = 0.2362", "max_speed_m_s = nan", 0),
        "drive.max_speed_m_s",
        "finite",
    );
    rejects(
        &mutated("body_mass_kg = 210.0", "body_mass_kg = -5.0", 0),
        "mass.body_mass_kg",
        "greater than zero",
    );
    rejects(
        &mutated(
            "body_inertia_kg_m2 = [32.4, 47.1, 20.3]",
            "body_inertia_kg_m2 = [32.4, 0.0, 20.3]",
            0,
        ),
        "mass.body_inertia_kg_m2",
        "greater than zero",
    );
    rejects(
        &mutated(
            "thigh_com_t_m = [0.11, 0.05, 0.0]",
            "thigh_com_t_m = [0.11, inf, 0.0]",
            0,
        ),
        "mass.thigh_com_t_m",
        "finite",
    );
}

#[test]
fn schema_errors_name_file_and_position() {
    let unknown = mutated("gear_ratio = 3.5", "gear_ratio = 3.5\ngear_ration = 3.5", 0);
    let msg = load(&unknown).unwrap_err().to_string();
    assert!(
        msg.starts_with(FILE) && msg.contains("gear_ration") && msg.contains("line"),
        "{msg}"
    );
    let missing = mutated("screw_lead_m = 0.010\n", "", 0);
    let msg = load(&missing).unwrap_err().to_string();
    assert!(msg.contains("screw_lead_m"), "{msg}");
    let wrong_type = mutated("number = 4", "number = \"four\"", 0);
    assert!(matches!(
        load(&wrong_type),
        Err(DescriptionError::Parse { .. })
    ));
    let bad_side = mutated("side = \"right\"", "side = \"middle\"", 0);
    let msg = load(&bad_side).unwrap_err().to_string();
    assert!(msg.contains("middle"), "{msg}");
    let err = RobotDescription::load(Path::new("/nonexistent/robot.toml")).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("/nonexistent/robot.toml: cannot read"),
        "{err}"
    );
}

#[test]
fn truncated_and_corrupted_files_never_panic() {
    // Every prefix of the file, and every single-byte corruption on a coarse
    // grid, is either a valid description or a typed error.
    let bytes = OCTOPUS3_TOML.as_bytes();
    for cut in (0..bytes.len()).step_by(7) {
        let text = String::from_utf8_lossy(&bytes[..cut]);
        let _ = load(&text);
    }
    for pos in (0..bytes.len()).step_by(13) {
        for b in [b'[', b'"', b'=', b'9', b'-', b'\n', b'x'] {
            let mut v = bytes.to_vec();
            v[pos] = b;
            let _ = load(&String::from_utf8_lossy(&v));
        }
    }
}
