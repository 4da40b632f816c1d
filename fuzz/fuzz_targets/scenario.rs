//! The scenario loader must accept or refuse any text, never panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = octopus_sim::Scenario::from_toml_str(text, Path::new("fuzz.toml"));
    }
});
