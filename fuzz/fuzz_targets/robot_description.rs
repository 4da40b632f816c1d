//! The robot description loader must accept or refuse any text, never
//! panic; an accepted description must have finite strokes.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(r) = octopus_robot::RobotDescription::from_toml_str(text, Path::new("fuzz.toml"))
    {
        for leg in &r.legs {
            for s in leg.geometry.strokes() {
                assert!(s.min_m.is_finite() && s.max_m.is_finite() && s.min_m < s.max_m);
            }
        }
    }
});
