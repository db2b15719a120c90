//! Fuzzes `detector::read_ply_from` (ASCII, binary little- and big-endian PLY): any bytes must give a cloud
//! or an error, never a panic, and a cloud it returns must be consistent (arrays of one length, finite
//! positions: the reader promises to refuse NaN or infinite coordinates).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(cloud) = detector::read_ply_from(data, "fuzz.ply") {
        assert!(
            cloud.validate().is_ok(),
            "read_ply_from returned an invalid cloud"
        );
        assert!(
            !cloud.is_empty(),
            "read_ply_from returned an empty cloud (documented as an error)"
        );
    }
});
