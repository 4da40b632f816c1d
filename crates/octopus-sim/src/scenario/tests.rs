use super::*;

const FILE: &str = "test.toml";

fn load(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, Path::new(FILE))
}

const MINIMAL: &str = "name = \"t\"\nseed = 1\n";

/// Expects an `Invalid` error at `key` whose rule mentions `words`.
fn invalid(extra: &str, key: &str, words: &str) {
    let text = format!("{MINIMAL}{extra}");
    let err = load(&text).expect_err(extra);
    let msg = err.to_string();
    assert_eq!(err.key(), Some(key), "{msg}");
    assert!(msg.starts_with(FILE), "names the file: {msg}");
    assert!(msg.contains(words), "{msg} should mention {words:?}");
}

/// Expects a schema (parse) error mentioning `words`.
fn parse_error(extra: &str, words: &str) {
    let text = format!("{MINIMAL}{extra}");
    let err = load(&text).expect_err(extra);
    let msg = err.to_string();
    assert!(matches!(err, ScenarioError::Parse { .. }), "{msg}");
    assert!(msg.starts_with(FILE), "names the file: {msg}");
    assert!(msg.contains(words), "{msg} should mention {words:?}");
}

#[test]
fn builtins_load_and_match_the_paper_setup() {
    for (name, _) in BUILTIN_SCENARIOS {
        let s = Scenario::builtin(name).unwrap();
        assert_eq!(s.name, name);
        assert_eq!(s.initial.pose, InitialPose::Standing);
        assert!(s.faults.is_empty());
    }
    let flat = Scenario::builtin("flat").unwrap();
    assert!(flat.terrain.boxes.is_empty());
    let b20 = Scenario::builtin("bricks-20cm").unwrap();
    // Bricks only under the right side (x > 0), ahead (z < 0 is forward),
    // one layer (0.10 m) met first, then two (0.20 m).
    for b in &b20.terrain.boxes {
        assert!(b.min_m.x > 0.0 && b.max_m.z < -0.65);
    }
    let first = b20.terrain.height_below(0.3, -1.0);
    let second = b20.terrain.height_below(0.3, -2.0);
    assert!((first - 0.10).abs() < 1e-12 && (second - 0.20).abs() < 1e-12);
    assert_eq!(b20.terrain.height_below(-0.3, -2.0), 0.0);
    let b10 = Scenario::builtin("brick-10cm").unwrap();
    assert!((b10.terrain.height_below(0.45, -1.5) - 0.10).abs() < 1e-12);
}

#[test]
fn unknown_builtin_is_named() {
    let e = Scenario::builtin("moon").unwrap_err();
    assert!(e.to_string().contains("\"moon\""), "{e}");
}

#[test]
fn files_on_disk_equal_the_builtins() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
    for (name, _) in BUILTIN_SCENARIOS {
        let from_disk = Scenario::load(&dir.join(format!("{name}.toml"))).unwrap();
        let mut builtin = Scenario::builtin(name).unwrap();
        builtin.source = from_disk.source.clone();
        assert_eq!(from_disk, builtin);
    }
}

#[test]
fn missing_file_names_the_path() {
    let e = Scenario::load(Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
}

#[test]
fn fault_and_force_entries_parse() {
    let s = load(&format!(
        "{MINIMAL}
[[faults]]
kind = \"stuck-encoder\"
at_s = 2.0
leg = 2
actuator = 3
[[faults]]
kind = \"drive-fault\"
at_s = 1.0
leg = 5
actuator = 1
error_code = 0x7500
[[faults]]
kind = \"current-spike\"
at_s = 1.5
leg = 1
actuator = 2
amplitude_a = 3.0
duration_s = 0.01
[[external_forces]]
leg = 4
from_s = 1.0
force_n = [0.0, -490.5, 0.0]
"
    ))
    .unwrap();
    // Sorted by time.
    assert_eq!(s.faults[0].at_s, 1.0);
    assert_eq!(s.faults[0].when, FaultWhen::Time);
    assert_eq!(
        s.faults[0].fault,
        ScenarioFault::Drive {
            axis: AxisId {
                leg: 5,
                actuator: 1
            },
            fault: InjectedFault::DriveFault { error_code: 0x7500 }
        }
    );
    assert_eq!(
        s.faults[2].fault,
        ScenarioFault::Drive {
            axis: AxisId {
                leg: 2,
                actuator: 3
            },
            fault: InjectedFault::StuckEncoder {
                duration_s: f64::INFINITY
            }
        }
    );
    assert_eq!(s.external_forces[0].leg, 3);
    assert_eq!(s.external_forces[0].until_s, f64::INFINITY);
}

// ---- one test per rule -----------------------------------------------------

#[test]
fn rejects_unknown_top_level_key() {
    parse_error("colour = 1\n", "colour");
}

#[test]
fn rejects_unknown_key_in_a_section() {
    parse_error("[drives]\nkp = 3.0\n", "kp");
}

#[test]
fn rejects_missing_seed() {
    let e = load("name = \"x\"\n").unwrap_err();
    assert!(e.to_string().contains("seed"), "{e}");
}

#[test]
fn rejects_wrong_type() {
    parse_error("[initial]\nsettle_s = \"long\"\n", "settle_s");
}

#[test]
fn rejects_empty_name() {
    let e = load("name = \" \"\nseed = 1\n").unwrap_err();
    assert_eq!(e.key(), Some("name"));
}

#[test]
fn rejects_substeps_out_of_range() {
    invalid(
        "[simulation]\nsubsteps = 0\n",
        "simulation.substeps",
        "between 1 and 100",
    );
}

#[test]
fn rejects_unknown_pose() {
    invalid(
        "[initial]\npose = \"crouch\"\n",
        "initial.pose",
        "\"crouch\"",
    );
}

#[test]
fn rejects_negative_settle_time() {
    invalid(
        "[initial]\nsettle_s = -1.0\n",
        "initial.settle_s",
        "negative",
    );
}

#[test]
fn rejects_too_long_settle_time() {
    invalid(
        "[initial]\nsettle_s = 60.0\n",
        "initial.settle_s",
        "at most 10 s",
    );
}

#[test]
fn rejects_non_finite_values() {
    invalid(
        "[initial]\nposition_xz_m = [nan, 0.0]\n",
        "initial.position_xz_m",
        "finite",
    );
}

#[test]
fn rejects_empty_box() {
    invalid(
        "[[terrain.boxes]]\nmin_m = [0.0, 0.0, 0.0]\nmax_m = [1.0, 0.0, 1.0]\n",
        "terrain.boxes[0].max_m",
        "y: min 0 >= max 0",
    );
}

#[test]
fn rejects_steep_slope() {
    invalid(
        "[terrain.slope]\nangle_deg = 50.0\nstart_z_m = -1.0\n",
        "terrain.slope.angle_deg",
        "[0, 45)",
    );
}

#[test]
fn rejects_non_positive_stiffness() {
    invalid(
        "[contact]\nstiffness_n_per_m = 0.0\n",
        "contact.stiffness_n_per_m",
        "greater than zero",
    );
}

#[test]
fn rejects_negative_damping() {
    invalid(
        "[contact]\ndamping_n_s_per_m = -5.0\n",
        "contact.damping_n_s_per_m",
        "negative",
    );
}

#[test]
fn rejects_absurd_friction() {
    invalid(
        "[contact]\nfriction_coefficient = 5.0\n",
        "contact.friction_coefficient",
        "at most 3",
    );
}

#[test]
fn rejects_unknown_power_off_behaviour() {
    invalid(
        "[drives]\npower_off = \"coast\"\n",
        "drives.power_off",
        "\"brake\" or \"free-wheel\"",
    );
}

#[test]
fn rejects_velocity_loop_slower_than_twice_the_position_loop() {
    invalid(
        "[drives]\nposition_bandwidth_hz = 20.0\nvelocity_bandwidth_hz = 30.0\n",
        "drives.velocity_bandwidth_hz",
        "at least twice",
    );
}

#[test]
fn rejects_velocity_loop_too_fast_for_the_physics_rate() {
    invalid(
        "[drives]\nvelocity_bandwidth_hz = 500.0\n",
        "drives.velocity_bandwidth_hz",
        "at most 200 Hz",
    );
}

#[test]
fn rejects_non_positive_following_window() {
    invalid(
        "[drives]\nfollowing_error_window_m = 0.0\n",
        "drives.following_error_window_m",
        "greater than zero",
    );
}

#[test]
fn rejects_fault_on_missing_leg() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nleg = 7\nactuator = 1\n",
        "faults[0].leg",
        "1 to 6",
    );
}

#[test]
fn rejects_fault_on_missing_actuator() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nleg = 1\nactuator = 4\n",
        "faults[0].actuator",
        "1 to 3",
    );
}

#[test]
fn rejects_unknown_fault_kind() {
    invalid(
        "[[faults]]\nkind = \"gremlin\"\nat_s = 1.0\nleg = 1\nactuator = 1\n",
        "faults[0].kind",
        "\"gremlin\"",
    );
}

#[test]
fn rejects_negative_fault_time() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = -1.0\nleg = 1\nactuator = 1\n",
        "faults[0].at_s",
        "negative",
    );
}

#[test]
fn rejects_spike_without_amplitude() {
    invalid(
        "[[faults]]\nkind = \"current-spike\"\nat_s = 1.0\nleg = 1\nactuator = 1\nduration_s = 0.1\n",
        "faults[0].amplitude_a",
        "required",
    );
}

#[test]
fn rejects_spike_without_duration() {
    invalid(
        "[[faults]]\nkind = \"current-spike\"\nat_s = 1.0\nleg = 1\nactuator = 1\namplitude_a = 2.0\n",
        "faults[0].duration_s",
        "required",
    );
}

#[test]
fn rejects_field_of_another_fault_kind() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nleg = 1\nactuator = 1\namplitude_a = 2.0\n",
        "faults[0].amplitude_a",
        "only allowed for kind \"current-spike\"",
    );
}

#[test]
fn rejects_error_code_out_of_range() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nleg = 1\nactuator = 1\nerror_code = 70000\n",
        "faults[0].error_code",
        "16-bit",
    );
}

#[test]
fn rejects_non_positive_duration() {
    invalid(
        "[[faults]]\nkind = \"stuck-encoder\"\nat_s = 1.0\nleg = 1\nactuator = 1\nduration_s = 0.0\n",
        "faults[0].duration_s",
        "greater than zero",
    );
}

#[test]
fn rejects_external_force_on_missing_leg() {
    invalid(
        "[[external_forces]]\nleg = 0\nfrom_s = 1.0\nforce_n = [0.0, 1.0, 0.0]\n",
        "external_forces[0].leg",
        "1 to 6",
    );
}

#[test]
fn rejects_external_force_ending_before_it_starts() {
    invalid(
        "[[external_forces]]\nleg = 1\nfrom_s = 2.0\nuntil_s = 1.0\nforce_n = [0.0, 1.0, 0.0]\n",
        "external_forces[0].until_s",
        "later than from_s",
    );
}

#[test]
fn rejects_non_finite_external_force() {
    invalid(
        "[[external_forces]]\nleg = 1\nfrom_s = 0.0\nforce_n = [0.0, inf, 0.0]\n",
        "external_forces[0].force_n",
        "finite",
    );
}

// ---- phase-conditioned triggers and frame loss ------------------------------

#[test]
fn phase_triggers_and_frame_loss_parse() {
    let s = load(&format!(
        "{MINIMAL}
[[faults]]
kind = \"drive-fault\"
at_s = 1.0
when = \"swing\"
leg = 5
actuator = 1
[[faults]]
kind = \"stuck-encoder\"
at_s = 1.5
when = \"stance\"
leg = 2
actuator = 2
duration_s = 0.2
[[faults]]
kind = \"frame-loss\"
at_s = 2.0
cycles = 20
[[faults]]
kind = \"frame-loss\"
at_s = 2.5
when = \"swing\"
leg = 4
cycles = 5
[[faults]]
kind = \"current-spike\"
at_s = 3.0
when = \"time\"
leg = 1
actuator = 3
amplitude_a = 2.0
duration_s = 0.01
"
    ))
    .unwrap();
    let when: Vec<_> = s.faults.iter().map(|f| f.when).collect();
    assert_eq!(
        when,
        [
            FaultWhen::Swing,
            FaultWhen::Stance,
            FaultWhen::Time,
            FaultWhen::Swing,
            FaultWhen::Time
        ]
    );
    assert_eq!(
        s.faults[2].fault,
        ScenarioFault::FrameLoss {
            cycles: 20,
            leg: None
        }
    );
    assert_eq!(s.faults[2].watched_leg(), None);
    assert_eq!(
        s.faults[3].fault,
        ScenarioFault::FrameLoss {
            cycles: 5,
            leg: Some(4)
        }
    );
    assert_eq!(s.faults[3].watched_leg(), Some(4));
    assert_eq!(s.faults[1].watched_leg(), Some(2));
}

#[test]
fn rejects_unknown_when() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nwhen = \"flight\"\nleg = 1\nactuator = 1\n",
        "faults[0].when",
        "\"time\", \"swing\" or \"stance\" (got \"flight\")",
    );
}

#[test]
fn rejects_zero_lost_cycles() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 0\n",
        "faults[0].cycles",
        "between 1 and 60000",
    );
}

#[test]
fn rejects_negative_and_huge_lost_cycles() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = -3\n",
        "faults[0].cycles",
        "(got -3)",
    );
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 60001\n",
        "faults[0].cycles",
        "between 1 and 60000",
    );
}

#[test]
fn rejects_frame_loss_without_cycles() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\n",
        "faults[0].cycles",
        "required for kind \"frame-loss\"",
    );
}

#[test]
fn rejects_cycles_on_a_drive_fault() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nleg = 1\nactuator = 1\ncycles = 3\n",
        "faults[0].cycles",
        "only allowed for kind \"frame-loss\"",
    );
}

#[test]
fn rejects_actuator_on_a_frame_loss() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 3\nactuator = 1\n",
        "faults[0].actuator",
        "whole bus",
    );
}

#[test]
fn rejects_frame_loss_leg_without_phase() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 3\nleg = 2\n",
        "faults[0].leg",
        "whole bus",
    );
}

#[test]
fn rejects_phase_frame_loss_without_leg() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 3\nwhen = \"stance\"\n",
        "faults[0].leg",
        "required with when = \"stance\"",
    );
}

#[test]
fn rejects_phase_frame_loss_on_missing_leg() {
    invalid(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 3\nwhen = \"swing\"\nleg = 9\n",
        "faults[0].leg",
        "1 to 6",
    );
}

#[test]
fn rejects_drive_fault_without_leg_or_actuator() {
    invalid(
        "[[faults]]\nkind = \"drive-fault\"\nat_s = 1.0\nactuator = 1\n",
        "faults[0].leg",
        "required for kind \"drive-fault\"",
    );
    invalid(
        "[[faults]]\nkind = \"stuck-encoder\"\nat_s = 1.0\nleg = 1\nwhen = \"swing\"\n",
        "faults[0].actuator",
        "required for kind \"stuck-encoder\"",
    );
}

#[test]
fn rejects_when_of_the_wrong_type() {
    parse_error(
        "[[faults]]\nkind = \"frame-loss\"\nat_s = 1.0\ncycles = 3\nwhen = 1\n",
        "when",
    );
}

#[test]
fn fuzz_seed_with_every_fault_kind_loads() {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/seeds/scenario/phase-faults.toml");
    let s = Scenario::load(&p).unwrap();
    assert_eq!(s.faults.len(), 5);
}

#[test]
fn new_terrain_keys_load_into_the_terrain() {
    let s = load(&format!(
        "{MINIMAL}[initial]\nyaw_deg = -45.0\n\
         [[terrain.patches]]\ncentre_xz_m = [0.0, -3.0]\nangle_deg = -10.0\nlength_m = 2.0\nwidth_m = 4.0\n\
         [[terrain.ramps]]\nstart_xz_m = [0.0, -1.0]\nangle_deg = 20.0\nlength_m = 2.0\nwidth_m = 3.0\ntop_length_m = 1.0\n\
         [[terrain.rotated_boxes]]\ncentre_xz_m = [1.0, 1.0]\nsize_m = [0.2, 0.1, 0.4]\nyaw_deg = 10.0\n\
         [[terrain.friction]]\nmin_xz_m = [-1.0, -1.0]\nmax_xz_m = [1.0, 1.0]\nfriction_coefficient = 0.3\n\
         [terrain.height_map]\norigin_xz_m = [5.0, 5.0]\ncell_m = 0.25\nheights_m = [[0.0, 0.1], [0.2, 0.3]]\n\
         [[body_forces]]\nfrom_s = 1.0\nuntil_s = 2.0\nforce_n = [0.0, 0.0, 100.0]\n"
    ))
    .unwrap();
    assert!((s.initial.yaw_rad + 45f64.to_radians()).abs() < 1e-12);
    // The ramp: a 20 deg patch from z = -1 to -3, then a level top 1 m long;
    // the later ramp covers the earlier patch where they overlap.
    let t = &s.terrain;
    assert_eq!(t.patches.len(), 3);
    let tan = 20f64.to_radians().tan();
    assert!((t.height_below(0.0, -2.0) - tan).abs() < 1e-12);
    assert!((t.height_below(0.0, -3.5) - 2.0 * tan).abs() < 1e-12);
    // Beside the ramp (|x| > 1.5 m), the wider -10 deg patch: centre at
    // z = -3, so at z = -3.9 it is 0.9 m further along its (forward)
    // heading: lower.
    assert!((t.height_below(1.8, -3.9) + 0.9 * 10f64.to_radians().tan()).abs() < 1e-12);
    assert_eq!(t.rotated_boxes.len(), 1);
    assert!((t.rotated_boxes[0].centre_m.y - 0.05).abs() < 1e-12);
    assert_eq!(t.friction_at(0.0, 0.0, 0.8), 0.3);
    assert_eq!(t.friction_at(2.0, 0.0, 0.8), 0.8);
    assert!((t.height_below(5.125, 5.125) - 0.15).abs() < 1e-12);
    assert_eq!(s.body_forces.len(), 1);
}

#[test]
fn new_terrain_keys_are_validated() {
    invalid(
        "[initial]\nyaw_deg = 200.0\n",
        "initial.yaw_deg",
        "[-180, 180]",
    );
    invalid(
        "[[terrain.patches]]\ncentre_xz_m = [0.0, 0.0]\nangle_deg = 50.0\nlength_m = 1.0\nwidth_m = 1.0\n",
        "terrain.patches[0].angle_deg",
        "(-45, 45)",
    );
    invalid(
        "[[terrain.patches]]\ncentre_xz_m = [0.0, 0.0]\nangle_deg = 5.0\nlength_m = 0.0\nwidth_m = 1.0\n",
        "terrain.patches[0].length_m",
        "(0, 1000]",
    );
    invalid(
        "[terrain.height_map]\norigin_xz_m = [0.0, 0.0]\ncell_m = 0.5\nheights_m = [[0.0, 0.1], [0.2]]\n",
        "terrain.height_map.heights_m[1]",
        "every row must have 2",
    );
    invalid(
        "[terrain.height_map]\norigin_xz_m = [0.0, 0.0]\ncell_m = 0.5\nheights_m = [[0.0, 0.1]]\n",
        "terrain.height_map.heights_m",
        "2 to 1024 rows",
    );
    invalid(
        "[[terrain.friction]]\nmin_xz_m = [0.0, 0.0]\nmax_xz_m = [1.0, 1.0]\nfriction_coefficient = -0.1\n",
        "terrain.friction[0].friction_coefficient",
        "[0, 3]",
    );
    invalid(
        "[[body_forces]]\nfrom_s = 2.0\nuntil_s = 1.0\nforce_n = [0.0, 0.0, 1.0]\n",
        "body_forces[0].until_s",
        "later than from_s",
    );
    let many = "[[terrain.rotated_boxes]]\ncentre_xz_m = [0.0, 0.0]\nsize_m = [0.1, 0.1, 0.1]\nyaw_deg = 0.0\n"
        .repeat(MAX_TERRAIN_ITEMS + 1);
    invalid(&many, "terrain.rotated_boxes", "at most 256");
    parse_error(
        "[[terrain.patches]]\ncentre_xz_m = [0.0, 0.0]\nangle_deg = 5.0\nlength_m = 1.0\nwidth_m = 1.0\ncolour = 1\n",
        "colour",
    );
}
