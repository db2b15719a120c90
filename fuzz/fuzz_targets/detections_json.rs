//! Fuzzes the external-detector output reader `lychee_sim::external_detector::read_detections` (the
//! `detections.json` schema plus its checks): any bytes must give detections or an error, never a panic, and
//! accepted detections must be usable by the scorer (finite, scores in (0, 1]).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(dets) = lychee_sim::external_detector::read_detections(data) {
        for d in &dets {
            assert!(d.picking_point_in_base.iter().all(|v| v.is_finite()));
            assert!(d.score > 0.0 && d.score <= 1.0);
        }
    }
    // The unchecked reader underneath must not panic either.
    let _ = detector::read_detections_json(data);
});
