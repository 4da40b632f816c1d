//! The daemon's command parser must answer every line with a request or a
//! typed error, never panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(line) = std::str::from_utf8(data) {
        let _ = octopus_client::parse_request(line);
    }
});
