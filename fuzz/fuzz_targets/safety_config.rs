//! The safety configuration loader must accept or refuse any text, never
//! panic; an accepted configuration must pass its own validation.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;
use std::sync::OnceLock;

static ROBOT: OnceLock<octopus_robot::RobotDescription> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let robot = ROBOT.get_or_init(octopus_robot::RobotDescription::octopus3);
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(c) =
            octopus_safety::SafetyConfig::from_toml_str(text, robot, Path::new("fuzz.toml"))
    {
        c.validate(robot, Path::new("fuzz.toml"))
            .expect("accepted config validates");
        assert!(c.max_speed_m_s <= robot.drive.max_speed_m_s);
    }
});
