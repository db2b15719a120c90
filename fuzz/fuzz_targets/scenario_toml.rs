//! Fuzzes `lychee_sim::scenario::Scenario::from_toml_str` (TOML parsing, cultivar merging and validation):
//! any text must give a validated scenario or an error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(s) = lychee_sim::scenario::Scenario::from_toml_str(text, "fuzz.toml") {
        // A scenario that validated must expose its levels and time-out without panicking.
        let _ = s.requested_levels();
        let _ = s.detector.timeout();
    }
});
