//! Our capture folder: the file contract between the simulator, which writes it (`sensor_model`'s
//! `Capture::write_to_dir`), and the robot stack, which reads it (`detector::io::capture_reader`) as it
//! would read what the robot's capture tool writes from a real Azure Kinect DK.
//!
//! - [`DEPTH_FILE`]: 16-bit greyscale PNG, DEPTH16 = millimetres of z along the depth camera's optical axis
//!   ([`DEPTH_UNIT`]), 0 = invalid; the depth lens's size.
//! - [`IR_FILE`]: 16-bit greyscale PNG, active IR brightness (IR16), 0 outside the illumination mask; in the
//!   passive-IR mode the ambient light only (and the depth image all 0). The robot stack does not read it.
//! - [`COLOR_FILE`]: 8-bit RGB PNG (sRGB) at the colour lens's size (default 1280×720).
//! - [`CALIBRATION_FILE`]: a [`CalibrationRecord`]; every key carries its unit.
//! - [`FLANGE_POSE_FILE`] (optional): the controller's flange pose at capture time, [`flange_pose_json`].
//!   Without it the reader has no arm pose, and a cloud built from the capture stays in the depth camera
//!   frame.
//!
//! The true `base_from_depth` and the per-pixel ground truth are never written: the pipeline must use the
//! arm's forward kinematics with the estimated hand-eye transform, as on the robot.

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::json::FieldError;
use crate::lens::RationalLens;

/// The depth image's file name.
pub const DEPTH_FILE: &str = "depth.png";
/// The IR image's file name.
pub const IR_FILE: &str = "ir.png";
/// The colour image's file name.
pub const COLOR_FILE: &str = "color.png";
/// The calibration's file name.
pub const CALIBRATION_FILE: &str = "calibration.json";
/// The optional flange pose's file name.
pub const FLANGE_POSE_FILE: &str = "flange_pose.json";

/// [`CalibrationRecord::format`]'s one value.
pub const CALIBRATION_FORMAT: &str = "lychee-sim-calibration-v1";
/// [`CalibrationRecord::depth_unit`]'s one value: the only DEPTH16 encoding there is.
pub const DEPTH_UNIT: &str = "millimetres of z along the depth optical axis, 0 = invalid";
/// The depth modes that measure depth, as [`CalibrationRecord::depth_mode`] names them.
pub const DEPTH_MODES: [&str; 4] = ["nfov-unbinned", "nfov-binned", "wfov-binned", "wfov-unbinned"];
/// The mode without depth (ambient IR only), as [`CalibrationRecord::depth_mode`] names it.
pub const PASSIVE_IR_MODE: &str = "passive-ir";
/// The colour resolution a record without `color_resolution` has.
pub const DEFAULT_COLOR_RESOLUTION: &str = "720p";

/// The contents of [`CALIBRATION_FILE`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationRecord {
    /// Format tag, [`CALIBRATION_FORMAT`].
    pub format: String,
    /// Depth mode name: one of [`DEPTH_MODES`], or [`PASSIVE_IR_MODE`].
    pub depth_mode: String,
    /// Colour resolution name (`720p`, `1080p`, …). Absent means [`DEFAULT_COLOR_RESOLUTION`]: files written
    /// before the key existed read as 720p, and a 720p calibration leaves it out so its bytes stay what they
    /// were.
    #[serde(default = "default_color_resolution", skip_serializing_if = "is_default_color_resolution")]
    pub color_resolution: String,
    /// What DEPTH16 holds: [`DEPTH_UNIT`].
    pub depth_unit: String,
    /// Depth camera intrinsics (keys [`crate::lens_keys::CALIBRATION_JSON`]; pixel `(0, 0)` is the centre of
    /// the top-left pixel).
    #[serde(with = "crate::lens_keys::calibration_json")]
    pub depth_camera: RationalLens,
    /// Colour camera intrinsics (the same keys).
    #[serde(with = "crate::lens_keys::calibration_json")]
    pub color_camera: RationalLens,
    /// `color_from_depth` as a 4×4 homogeneous matrix, row-major (`[row][column]`), translation in metres.
    pub color_from_depth_row_major_m: [[f64; 4]; 4],
    /// Minimum valid depth z, metres (0 in the passive-IR mode).
    pub min_range_m: f64,
    /// Maximum valid depth z, metres (0 in the passive-IR mode).
    pub max_range_m: f64,
}

impl CalibrationRecord {
    /// Parses the text of a [`CALIBRATION_FILE`]: every key of the record is required (but
    /// `color_resolution`), none other allowed. What the values mean (the format tag, a mode name, a valid
    /// lens, a rigid transform) is the reader's to check.
    ///
    /// # Errors
    /// [`FieldError`] naming the field: missing, of the wrong type, or unknown.
    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        crate::json::from_json(text)
    }
}

fn default_color_resolution() -> String {
    DEFAULT_COLOR_RESOLUTION.to_string()
}

fn is_default_color_resolution(name: &str) -> bool {
    name == DEFAULT_COLOR_RESOLUTION
}

/// The contents of [`FLANGE_POSE_FILE`]: `{"base_from_flange": [[r00, r01, r02, tx], …, [0, 0, 0, 1]]}`, a
/// 4×4 homogeneous matrix, row-major (`[row][column]`), translation in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlangePoseRecord {
    /// The controller's flange pose in the arm base frame.
    pub base_from_flange: [[f64; 4]; 4],
}

impl FlangePoseRecord {
    /// Parses the text of a [`FLANGE_POSE_FILE`] (whether the matrix is a rigid transform is the reader's
    /// to check).
    ///
    /// # Errors
    /// [`FieldError`] naming the field: missing, of the wrong type, or unknown.
    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        crate::json::from_json(text)
    }
}

/// The bytes of a [`FLANGE_POSE_FILE`] (pretty-printed JSON). `None` for a non-finite transform.
pub fn flange_pose_json(base_from_flange: &Isometry3<f64>) -> Option<Vec<u8>> {
    let rows = crate::rows_from_isometry(base_from_flange);
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    serde_json::to_vec_pretty(&FlangePoseRecord { base_from_flange: rows }).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_and_refuses_unknown_keys() {
        let lens = RationalLens::pinhole(4, 3, 2.0, 2.0, 1.5, 1.0, 1.0);
        let record = CalibrationRecord {
            format: CALIBRATION_FORMAT.into(),
            depth_mode: DEPTH_MODES[0].into(),
            color_resolution: "1080p".into(),
            depth_unit: DEPTH_UNIT.into(),
            depth_camera: lens,
            color_camera: lens,
            color_from_depth_row_major_m: crate::rows_from_isometry(&Isometry3::identity()),
            min_range_m: 0.5,
            max_range_m: 3.86,
        };
        let text = serde_json::to_string(&record).expect("serialises");
        assert_eq!(CalibrationRecord::from_json(&text).expect("parses"), record);
        let unknown = text.replacen("\"min_range_m\"", "\"range\":1,\"min_range_m\"", 1);
        assert!(CalibrationRecord::from_json(&unknown).expect_err("unknown").reason.contains("range"));
        let default = CalibrationRecord { color_resolution: DEFAULT_COLOR_RESOLUTION.into(), ..record };
        let text = serde_json::to_string(&default).expect("serialises");
        assert!(!text.contains("color_resolution"), "{text}");
        assert_eq!(serde_json::from_str::<CalibrationRecord>(&text).expect("parses"), default);
    }

    #[test]
    fn a_flange_pose_is_written_as_rows() {
        let pose = Isometry3::translation(0.1, -0.2, 0.3);
        let bytes = flange_pose_json(&pose).expect("finite");
        let value: serde_json::Value = serde_json::from_slice(&bytes).expect("json");
        assert_eq!(value["base_from_flange"][0][3], 0.1);
        assert_eq!(value["base_from_flange"][3][3], 1.0);
        assert!(flange_pose_json(&Isometry3::translation(f64::NAN, 0.0, 0.0)).is_none());
    }
}
