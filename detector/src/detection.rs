//! Detections: what every detector returns, and their JSON file format.

use std::io::{Read, Write};

use serde::{Deserialize, Serialize};

use crate::error::DetectorError;

/// The default box for box-based detectors, full sizes in metres (x, y, z in `base`): 0.02 × 0.02 horizontally,
/// 0.04 vertically (ARCHITECTURE.md, "Ground truth").
pub const DEFAULT_BOX_SIZE_M: [f32; 3] = [0.02, 0.02, 0.04];

/// One detected picking point with its box and confidence.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Detection {
    /// The picking point on the MFBB, metres, in the arm base frame.
    pub picking_point_in_base: [f32; 3],
    /// The box centre, metres, in the arm base frame.
    pub box_center_in_base: [f32; 3],
    /// The box's full sizes (not half-extents), metres, axis-aligned in the base frame.
    pub box_size_m: [f32; 3],
    /// Confidence in (0, 1]; higher is better.
    pub score: f32,
    /// Estimated unit direction of the MFBB at the picking point, in the arm base frame, pointing up the stem;
    /// `None` when the detector did not estimate one (the cut test then assumes vertical, +z). Optional in the
    /// JSON file: absent when `None`, and files written before it existed still read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stem_axis_in_base: Option<[f32; 3]>,
}

impl Detection {
    /// A detection whose box, of [`DEFAULT_BOX_SIZE_M`], is centred on the picking point (no stem direction).
    #[must_use]
    pub fn with_default_box(picking_point_in_base: [f32; 3], score: f32) -> Self {
        Self {
            picking_point_in_base,
            box_center_in_base: picking_point_in_base,
            box_size_m: DEFAULT_BOX_SIZE_M,
            score,
            stem_axis_in_base: None,
        }
    }
}

/// Writes detections as a pretty-printed JSON array of [`Detection`] objects.
pub fn write_detections_json(dets: &[Detection], mut w: impl Write) -> Result<(), DetectorError> {
    serde_json::to_writer_pretty(&mut w, dets)?;
    w.write_all(b"\n").map_err(serde_json::Error::io)?;
    Ok(())
}

/// Reads detections written by [`write_detections_json`].
pub fn read_detections_json(r: impl Read) -> Result<Vec<Detection>, DetectorError> {
    Ok(serde_json::from_reader(r)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trip() {
        let dets = vec![
            Detection::with_default_box([0.1, 0.2, 0.3], 0.9),
            Detection {
                picking_point_in_base: [1.0, -2.0, 3.5],
                box_center_in_base: [1.0, -2.0, 3.5],
                box_size_m: [0.03, 0.03, 0.05],
                score: 0.25,
                stem_axis_in_base: Some([0.0, 0.6, 0.8]),
            },
        ];
        let mut bytes = Vec::new();
        write_detections_json(&dets, &mut bytes).expect("write");
        assert_eq!(read_detections_json(bytes.as_slice()).expect("read"), dets);
        let text = String::from_utf8(bytes).expect("utf8");
        assert!(text.contains("\"picking_point_in_base\""));
        // Only the detection with a direction writes the key.
        assert_eq!(text.matches("\"stem_axis_in_base\"").count(), 1);
    }

    #[test]
    fn json_without_stem_axis_still_reads() {
        // A detections.json written before `stem_axis_in_base` existed.
        let old = br#"[{"picking_point_in_base": [0.1, 0.2, 0.3], "box_center_in_base": [0.1, 0.2, 0.3],
                        "box_size_m": [0.02, 0.02, 0.04], "score": 0.9}]"#;
        let dets = read_detections_json(&old[..]).expect("reads");
        assert_eq!(dets, vec![Detection::with_default_box([0.1, 0.2, 0.3], 0.9)]);
        assert_eq!(dets[0].stem_axis_in_base, None);
    }

    #[test]
    fn bad_json_is_an_error() {
        assert!(matches!(read_detections_json(&b"{not json"[..]), Err(DetectorError::Json { .. })));
        assert!(read_detections_json(&b"[{\"score\": 1.0}]"[..]).is_err());
    }
}
