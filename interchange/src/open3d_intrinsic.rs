//! Open3D's `intrinsic.json` (a `PinholeCameraIntrinsic`): the pinhole camera that Open3D's RGB-D tools read,
//! written beside our captures and read from Open3D's Azure Kinect folders. The format is Open3D's, so other
//! keys are allowed.

use serde::{Deserialize, Serialize};

use crate::json::FieldError;
use crate::lens::RationalLens;

/// A `PinholeCameraIntrinsic`: image size and the column-major `[fx, 0, 0, 0, fy, 0, cx, cy, 1]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Open3dIntrinsic {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// `[fx, 0, 0, 0, fy, 0, cx, cy, 1]`, pixels (column-major 3×3).
    pub intrinsic_matrix: [f64; 9],
}

/// A `PinholeCameraParameters`, which holds its intrinsic under `intrinsic`.
#[derive(Deserialize)]
struct PinholeCameraParameters {
    intrinsic: Open3dIntrinsic,
}

impl Open3dIntrinsic {
    /// The pinhole part of `lens` (the rational distortion is not expressible here).
    pub fn of_lens(lens: &RationalLens) -> Self {
        let l = lens;
        Self { width: l.width, height: l.height, intrinsic_matrix: [l.fx, 0.0, 0.0, 0.0, l.fy, 0.0, l.cx, l.cy, 1.0] }
    }

    /// Parses an `intrinsic.json`: a `PinholeCameraIntrinsic`, or a `PinholeCameraParameters` holding one under
    /// `intrinsic` (the field paths of its errors then start with `intrinsic.`). Whether the matrix is a
    /// pinhole without skew is [`Open3dIntrinsic::lens`]'s to check.
    ///
    /// # Errors
    /// [`FieldError`] naming the field: missing or of the wrong type.
    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        let value: serde_json::Value = crate::json::from_json(text)?;
        if value.get("intrinsic_matrix").is_some() || value.get("intrinsic").is_none() {
            crate::json::from_value(&value)
        } else {
            crate::json::from_value::<PinholeCameraParameters>(&value).map(|p| p.intrinsic)
        }
    }

    /// The distortion-free lens of this intrinsic.
    ///
    /// # Errors
    /// The reason when the matrix is not column-major `[fx,0,0, 0,fy,0, cx,cy,1]` without skew (naming a
    /// row-major one as such).
    pub fn lens(&self) -> Result<RationalLens, String> {
        let m = self.intrinsic_matrix;
        let zeros_ok = [m[1], m[2], m[3], m[5]].iter().all(|&v| v == 0.0);
        if !zeros_ok || m[8] != 1.0 {
            let hint = if m[2] != 0.0 && m[6] == 0.0 { " (it looks row-major)" } else { "" };
            return Err(format!("must be column-major [fx,0,0, 0,fy,0, cx,cy,1] without skew, found {m:?}{hint}"));
        }
        Ok(RationalLens::pinhole(self.width, self.height, m[0], m[4], m[6], m[7], f64::INFINITY))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_forms_read_and_a_row_major_matrix_is_named() {
        let plain = r#"{"width": 4, "height": 3, "intrinsic_matrix": [2, 0, 0, 0, 4, 0, 1.5, 1, 1]}"#;
        let lens = Open3dIntrinsic::from_json(plain).expect("plain").lens().expect("pinhole");
        assert_eq!((lens.width, lens.fx, lens.fy, lens.cx, lens.cy), (4, 2.0, 4.0, 1.5, 1.0));
        let nested = format!(r#"{{"class_name": "PinholeCameraParameters", "intrinsic": {plain}}}"#);
        assert_eq!(Open3dIntrinsic::from_json(&nested).expect("nested"), Open3dIntrinsic::of_lens(&lens));
        let short = r#"{"intrinsic": {"width": 4, "height": 3, "intrinsic_matrix": [2, 0, 0]}}"#;
        assert!(Open3dIntrinsic::from_json(short).expect_err("short").field.starts_with("intrinsic.intrinsic_matrix"));
        let row_major = r#"{"width": 4, "height": 3, "intrinsic_matrix": [2, 0, 1.5, 0, 4, 1, 0, 0, 1]}"#;
        let e = Open3dIntrinsic::from_json(row_major).expect("parses").lens().expect_err("row-major");
        assert!(e.contains("row-major"), "{e}");
    }
}
