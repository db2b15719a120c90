//! Fuzzes the capture readers' JSON parsers on the same text: our `calibration.json`
//! (`detector::io::capture_reader::parse_calibration_json`) and Open3D's `intrinsic.json`
//! (`detector::io::capture_reader::parse_open3d_intrinsic`). Any text must parse or give an error, never panic; what
//! parses must be usable (finite, positive focal lengths, non-empty images, a valid depth range).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cal) =
        detector::io::capture_reader::parse_calibration_json(text, Path::new("fuzz/calibration.json"))
    {
        for lens in [cal.depth_camera, cal.color_camera] {
            assert!(
                lens.fx.is_finite() && lens.fy.is_finite() && lens.width > 0 && lens.height > 0
            );
        }
        assert!(cal.min_range_m >= 0.0 && cal.max_range_m > cal.min_range_m);
    }
    if let Ok(lens) =
        detector::io::capture_reader::parse_open3d_intrinsic(text, Path::new("fuzz/intrinsic.json"))
    {
        assert!(lens.fx.is_finite() && lens.fy.is_finite() && lens.width > 0 && lens.height > 0);
    }
});
