//! Reading capture folders: ours (the file contract of [`interchange::capture_folder`]: what the simulator's
//! `Capture::write_to_dir` writes, and what the robot's capture tool writes from a real Azure Kinect) and
//! Open3D's Azure Kinect RGB-D folders.
//!
//! # Our capture folder
//! - `depth.png`: 16-bit greyscale PNG, DEPTH16 = millimetres of z along the depth camera's optical axis,
//!   0 = invalid; the depth lens's size.
//! - `color.png`: 8-bit RGB PNG (sRGB), the colour lens's size.
//! - `calibration.json` ([`CalibrationRecord`]): every key carries its unit ([`read_calibration_json`] lists them); format tag
//!   [`CALIBRATION_FORMAT`].
//! - `flange_pose.json` (optional, [`interchange::capture_folder::FLANGE_POSE_FILE`]): the controller's
//!   flange pose at capture time,
//!   `{"base_from_flange": [[r00, r01, r02, tx], [r10, r11, r12, ty], [r20, r21, r22, tz], [0, 0, 0, 1]]}`,
//!   a 4×4 homogeneous matrix, row-major (`[row][column]`), translation in metres. Without it the caller has
//!   no arm pose, and a cloud built from the capture stays in the depth camera frame.
//! - `ir.png` may be present and is not read.
//!
//! # Open3D's Azure Kinect folder
//! `color/00000.jpg` (or `.png`), `depth/00000.png` (16-bit mm, aligned to the colour camera) and
//! `intrinsic.json` (`width`, `height`, `intrinsic_matrix` column-major `[fx,0,0, 0,fy,0, cx,cy,1]`).

use std::path::{Path, PathBuf};

use glam::Vec3;
use image::{DynamicImage, ImageReader};
use nalgebra::Isometry3;

use crate::capture_frame::CaptureFrame;
use crate::error::DetectorError;
use crate::point_cloud::PointCloud;
use interchange::capture_folder::{
    CalibrationRecord, FlangePoseRecord, CALIBRATION_FILE, CALIBRATION_FORMAT, COLOR_FILE, DEPTH_FILE, DEPTH_MODES,
    DEPTH_UNIT, PASSIVE_IR_MODE,
};
use interchange::open3d_intrinsic::Open3dIntrinsic;
use interchange::RationalLens;

/// Open3D's depth scale: DEPTH16 values per metre.
const OPEN3D_DEPTH_UNITS_PER_M: f64 = 1000.0;
/// Orthonormality tolerance of `color_from_depth_row_major_m` (the simulator writes it exactly).
const CALIBRATION_ROTATION_TOLERANCE: f64 = 1e-6;
/// Orthonormality tolerance of a flange pose (controllers may print a few digits only); it is re-orthonormalised.
const FLANGE_ROTATION_TOLERANCE: f64 = 1e-4;

fn field_error(file: &Path, e: interchange::json::FieldError) -> DetectorError {
    json_error(file, &e.field, e.reason)
}

fn json_error(file: &Path, field: &str, reason: impl Into<String>) -> DetectorError {
    DetectorError::CalibrationFile { path: file.display().to_string(), field: field.to_string(), reason: reason.into() }
}

fn io_error(path: &Path, source: std::io::Error) -> DetectorError {
    DetectorError::Io { path: path.display().to_string(), error: source }
}

fn image_error(path: &Path, reason: impl Into<String>) -> DetectorError {
    DetectorError::Image { path: path.display().to_string(), reason: reason.into() }
}

/// Reads `calibration.json` (format `lychee-sim-calibration-v1`, [`CalibrationRecord`]) and checks what its
/// values mean. Its keys, all required, none other allowed:
///
/// - `format`: [`CALIBRATION_FORMAT`]; `depth_mode`: one of [`DEPTH_MODES`]; `depth_unit`: [`DEPTH_UNIT`];
/// - `depth_camera`, `color_camera`: `width_px`, `height_px` (pixels), `fx_px`, `fy_px`, `cx_px`, `cy_px`
///   (pixels; pixel `(0, 0)` is the centre of the top-left pixel), `k1`…`k6`, `p1`, `p2` (rational model,
///   OpenCV order, dimensionless), `max_radius_normalised` (largest valid undistorted radius of `(x/z, y/z)`);
/// - `color_from_depth_row_major_m`: 4×4 rigid transform, row-major, translation in metres;
/// - `min_range_m`, `max_range_m`: valid depth range, metres, `0 ≤ min < max`.
/// - `color_resolution` (optional, `720p` when absent): the colour mode's name; the colour lens gives its size.
///
/// Errors name the file and the field (`depth_camera.fx_px`, `color_from_depth_row_major_m[3]`, …).
pub fn read_calibration_json(path: &Path) -> Result<CalibrationRecord, DetectorError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    parse_calibration_json(&text, path)
}

/// [`read_calibration_json`] on the text of a `calibration.json`; `path` names its source in errors (it is not
/// opened). The entry point of the `calibration_json` fuzz target.
pub fn parse_calibration_json(text: &str, path: &Path) -> Result<CalibrationRecord, DetectorError> {
    checked_calibration(text, path).map(|(record, _)| record)
}

/// [`parse_calibration_json`] with the record's `color_from_depth` as the rigid transform its check made
/// (orthonormal within 1e-6, snapped to the nearest rotation).
fn checked_calibration(text: &str, path: &Path) -> Result<(CalibrationRecord, Isometry3<f64>), DetectorError> {
    let record = CalibrationRecord::from_json(text).map_err(|e| field_error(path, e))?;
    let fail = |field: &str, reason: String| json_error(path, field, reason);
    if record.format != CALIBRATION_FORMAT {
        return Err(fail("format", format!("expected {CALIBRATION_FORMAT:?}, found {:?}", record.format)));
    }
    let depth_mode = record.depth_mode.as_str();
    if depth_mode == PASSIVE_IR_MODE {
        return Err(fail("depth_mode", "a passive-IR capture has no depth to build a point cloud from".into()));
    }
    if !DEPTH_MODES.contains(&depth_mode) {
        return Err(fail("depth_mode", format!("unknown mode {depth_mode:?}; expected one of {DEPTH_MODES:?}")));
    }
    if record.depth_unit != DEPTH_UNIT {
        return Err(fail("depth_unit", format!("expected {DEPTH_UNIT:?}, found {:?}", record.depth_unit)));
    }
    for (lens, field, name) in
        [(&record.depth_camera, "depth_camera", "depth_lens"), (&record.color_camera, "color_camera", "color_lens")]
    {
        crate::error::check_lens(lens, name).map_err(|e| fail(field, e.to_string()))?;
    }
    let color_from_depth = interchange::isometry_from_rows(
        &record.color_from_depth_row_major_m,
        CALIBRATION_ROTATION_TOLERANCE,
        interchange::RotationFit::Nearest,
    )
    .map_err(|reason| fail("color_from_depth_row_major_m", reason))?;
    let (min_range_m, max_range_m) = (record.min_range_m, record.max_range_m);
    if min_range_m < 0.0 {
        return Err(fail("min_range_m", format!("{min_range_m} must be non-negative")));
    }
    if max_range_m <= min_range_m {
        return Err(fail("max_range_m", format!("{max_range_m} must exceed min_range_m = {min_range_m}")));
    }
    Ok((record, color_from_depth))
}

/// Reads the optional `flange_pose.json` ([`FlangePoseRecord`]: `{"base_from_flange": 4×4 row-major, metres}`,
/// see the module docs).
///
/// `Ok(None)` when the file does not exist; an error when it exists but cannot be read, is not that object,
/// or does not hold a rigid transform (rotation orthonormal within 1e-4, then snapped to the nearest rotation).
pub fn read_flange_pose(path: &Path) -> Result<Option<Isometry3<f64>>, DetectorError> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    let record = FlangePoseRecord::from_json(&text).map_err(|e| field_error(path, e))?;
    interchange::isometry_from_rows(
        &record.base_from_flange,
        FLANGE_ROTATION_TOLERANCE,
        interchange::RotationFit::Nearest,
    )
    .map(Some)
    .map_err(|reason| json_error(path, "base_from_flange", reason))
}

/// Writes `flange_pose.json` (see [`read_flange_pose`]), atomically (temporary file, then rename).
pub fn write_flange_pose(path: &Path, base_from_flange: &Isometry3<f64>) -> Result<(), DetectorError> {
    let bytes = interchange::capture_folder::flange_pose_json(base_from_flange)
        .ok_or(DetectorError::NonFiniteTransform { name: "base_from_flange" })?;
    interchange::write_atomic_with(path, |tmp| std::fs::write(tmp, &bytes).map_err(|e| io_error(tmp, e)))
}

/// Decodes an image file (format from its content).
fn decode_image(path: &Path) -> Result<DynamicImage, DetectorError> {
    let bytes = std::fs::read(path).map_err(|e| io_error(path, e))?;
    decode_image_bytes(&bytes, path)
}

/// Decodes an image held in memory (format from its content); `path` names it in errors.
fn decode_image_bytes(bytes: &[u8], path: &Path) -> Result<DynamicImage, DetectorError> {
    let reader = ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format().map_err(|e| io_error(path, e))?;
    reader.decode().map_err(|e| image_error(path, e.to_string()))
}

fn check_image_size(path: &Path, found: (u32, u32), expected: (u32, u32), source: &str) -> Result<(), DetectorError> {
    if found == expected {
        Ok(())
    } else {
        Err(image_error(
            path,
            format!("is {}x{} pixels but {source} says {}x{}", found.0, found.1, expected.0, expected.1),
        ))
    }
}

/// A 16-bit greyscale PNG (`depth.png`, DEPTH16 millimetres, or `ir.png`) held in memory, of the size `expected`
/// (width, height) that `source` gives; row-major. `path` names the file in errors.
pub fn decode_luma16(bytes: &[u8], path: &Path, expected: (u32, u32), source: &str) -> Result<Vec<u16>, DetectorError> {
    match decode_image_bytes(bytes, path)? {
        DynamicImage::ImageLuma16(img) => {
            check_image_size(path, img.dimensions(), expected, source)?;
            Ok(img.into_raw())
        }
        other => Err(image_error(
            path,
            format!("is {:?}; a depth or IR image must be 16-bit greyscale (L16)", other.color()),
        )),
    }
}

/// An 8-bit RGB image (`color.png` or `color.jpg`) held in memory, of the size `expected` (width, height) that
/// `source` gives; row-major RGB. `path` names the file in errors.
pub fn decode_rgb8(bytes: &[u8], path: &Path, expected: (u32, u32), source: &str) -> Result<Vec<u8>, DetectorError> {
    rgb8_of(decode_image_bytes(bytes, path)?, path, expected, source, false)
}

/// A DEPTH16 PNG of the given size, row-major millimetres.
fn read_depth16(path: &Path, expected: (u32, u32), source: &str) -> Result<Vec<u16>, DetectorError> {
    let bytes = std::fs::read(path).map_err(|e| io_error(path, e))?;
    decode_luma16(&bytes, path, expected, source)
}

/// An 8-bit colour image of the given size, row-major RGB; RGBA is accepted (alpha dropped) when `allow_rgba`.
fn read_rgb8(path: &Path, expected: (u32, u32), source: &str, allow_rgba: bool) -> Result<Vec<u8>, DetectorError> {
    rgb8_of(decode_image(path)?, path, expected, source, allow_rgba)
}

fn rgb8_of(
    img: DynamicImage,
    path: &Path,
    expected: (u32, u32),
    source: &str,
    allow_rgba: bool,
) -> Result<Vec<u8>, DetectorError> {
    let img = match img {
        DynamicImage::ImageRgb8(img) => img,
        DynamicImage::ImageRgba8(img) if allow_rgba => DynamicImage::ImageRgba8(img).into_rgb8(),
        other => {
            return Err(image_error(
                path,
                format!(
                    "is {:?}; a colour image must be 8-bit RGB{}",
                    other.color(),
                    if allow_rgba { " or RGBA" } else { "" }
                ),
            ))
        }
    };
    check_image_size(path, img.dimensions(), expected, source)?;
    Ok(img.into_raw())
}

/// Reads one of our capture folders (`depth.png`, `color.png`, `calibration.json`) into a [`CaptureFrame`]
/// taken at `base_from_flange` (the controller's pose; [`read_flange_pose`] reads it from the folder's
/// `flange_pose.json` when there is one, else pass the identity and stay in the depth frame).
///
/// Errors name the file: a missing file, an undecodable image, a depth image that is not 16-bit greyscale or
/// a colour image that is not 8-bit RGB, an image whose size differs from its lens in `calibration.json`, a
/// missing or invalid calibration field, or a non-finite `base_from_flange`.
pub fn read_capture_dir(dir: &Path, base_from_flange: Isometry3<f64>) -> Result<CaptureFrame, DetectorError> {
    let calibration_path = dir.join(CALIBRATION_FILE);
    let text = std::fs::read_to_string(&calibration_path).map_err(|e| io_error(&calibration_path, e))?;
    let (calibration, color_from_depth) = checked_calibration(&text, &calibration_path)?;
    let d = &calibration.depth_camera;
    let c = &calibration.color_camera;
    let depth_mm = read_depth16(&dir.join(DEPTH_FILE), (d.width, d.height), "calibration.json's depth_camera")?;
    let color_rgb = read_rgb8(&dir.join(COLOR_FILE), (c.width, c.height), "calibration.json's color_camera", false)?;
    let frame = CaptureFrame {
        depth_mm,
        depth_lens: calibration.depth_camera,
        color_rgb,
        color_lens: calibration.color_camera,
        color_from_depth,
        base_from_flange,
        instance_labels: None,
    };
    frame.validate()?;
    Ok(frame)
}

/// Reads Open3D's `intrinsic.json` (a `PinholeCameraIntrinsic`, or a `PinholeCameraParameters` holding one
/// under `intrinsic`) as a distortion-free lens. `intrinsic_matrix` is column-major
/// `[fx, 0, 0, 0, fy, 0, cx, cy, 1]`; a skewed or row-major matrix is refused. Other keys are ignored.
pub fn read_open3d_intrinsic(path: &Path) -> Result<RationalLens, DetectorError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
    parse_open3d_intrinsic(&text, path)
}

/// [`read_open3d_intrinsic`] on the text of an `intrinsic.json`; `path` names its source in errors (it is not
/// opened). Used by the `calibration_json` fuzz target.
pub fn parse_open3d_intrinsic(text: &str, path: &Path) -> Result<RationalLens, DetectorError> {
    let intrinsic = Open3dIntrinsic::from_json(text).map_err(|e| field_error(path, e))?;
    let lens = intrinsic.lens().map_err(|reason| json_error(path, "intrinsic_matrix", reason))?;
    crate::error::check_lens(&lens, "open3d_intrinsic")
        .map_err(|e| json_error(path, "intrinsic_matrix", e.to_string()))?;
    Ok(lens)
}

/// Reads frame `frame_index` of an Open3D Azure Kinect RGB-D folder and back-projects it to a cloud in the
/// colour camera frame (OpenCV axes, metres), Open3D's `create_from_rgbd_image` with a pinhole camera and depth
/// scale 1000: pixel `(u, v)` with depth `d` mm gives `z = d / 1000`, `x = (u − cx)·z/fx`, `y = (v − cy)·z/fy`,
/// coloured by the same colour pixel. Pixels of depth 0 are skipped; points are in row-major pixel order. No
/// depth truncation is applied (Open3D's default truncates at 3 m).
///
/// Files: `color/NNNNN.jpg` (or `.png` when there is no `.jpg`), `depth/NNNNN.png` (16-bit greyscale mm,
/// aligned to the colour image) and `intrinsic.json` ([`read_open3d_intrinsic`]); `NNNNN` is the index with
/// five digits. Both images must have the intrinsic's size.
pub fn read_open3d_rgbd_dir(dir: &Path, frame_index: usize) -> Result<PointCloud, DetectorError> {
    let lens = read_open3d_intrinsic(&dir.join("intrinsic.json"))?;
    let size = (lens.width, lens.height);
    let jpg = dir.join("color").join(format!("{frame_index:05}.jpg"));
    let color_path: PathBuf = if jpg.exists() { jpg } else { dir.join("color").join(format!("{frame_index:05}.png")) };
    let color_rgb = read_rgb8(&color_path, size, "intrinsic.json", true)?;
    let depth_mm = read_depth16(&dir.join("depth").join(format!("{frame_index:05}.png")), size, "intrinsic.json")?;
    let width = lens.width as usize;
    let mut cloud = PointCloud::with_capacity(depth_mm.len());
    for (index, &d) in depth_mm.iter().enumerate() {
        if d == 0 {
            continue;
        }
        let (u, v) = ((index % width) as f64, (index / width) as f64);
        let z = f64::from(d) / OPEN3D_DEPTH_UNITS_PER_M;
        let p = Vec3::new(((u - lens.cx) * z / lens.fx) as f32, ((v - lens.cy) * z / lens.fy) as f32, z as f32);
        let c = &color_rgb[3 * index..3 * index + 3];
        cloud.push(p, [c[0], c[1], c[2]]);
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, ImageFormat, Luma, Rgb, Rgba};
    use interchange::capture_folder::FLANGE_POSE_FILE;

    /// `calibration.json` as `sensor_model::Capture::write_to_dir` writes it (serde_json pretty-printing of its
    /// `CalibrationRecord`), small lenses so the test images stay tiny.
    const CALIBRATION_JSON: &str = r#"{
  "format": "lychee-sim-calibration-v1",
  "depth_mode": "nfov-unbinned",
  "depth_unit": "millimetres of z along the depth optical axis, 0 = invalid",
  "depth_camera": {
    "width_px": 8,
    "height_px": 6,
    "fx_px": 8.0,
    "fy_px": 8.0,
    "cx_px": 3.5,
    "cy_px": 2.5,
    "k1": 0.0,
    "k2": 0.0,
    "k3": 0.0,
    "k4": 0.0,
    "k5": 0.0,
    "k6": 0.0,
    "p1": 0.0,
    "p2": 0.0,
    "max_radius_normalised": 1.74
  },
  "color_camera": {
    "width_px": 16,
    "height_px": 12,
    "fx_px": 16.0,
    "fy_px": 16.0,
    "cx_px": 7.5,
    "cy_px": 5.5,
    "k1": 0.5,
    "k2": -2.5,
    "k3": 1.25,
    "k4": 0.1,
    "k5": -1.0,
    "k6": 0.75,
    "p1": 0.0005,
    "p2": -0.0003,
    "max_radius_normalised": 1.7
  },
  "color_from_depth_row_major_m": [
    [
      0.9999999999999999,
      0.0,
      0.0,
      -0.032
    ],
    [
      0.0,
      0.9945218953682733,
      -0.10452846326765347,
      -0.002
    ],
    [
      0.0,
      0.10452846326765347,
      0.9945218953682733,
      0.004
    ],
    [
      0.0,
      0.0,
      0.0,
      1.0
    ]
  ],
  "min_range_m": 0.5,
  "max_range_m": 3.86
}"#;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("detector_capture_io_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    fn save_depth(path: &Path, width: u32, height: u32, depth_mm: &[u16]) {
        ImageBuffer::<Luma<u16>, _>::from_raw(width, height, depth_mm.to_vec())
            .expect("buffer")
            .save_with_format(path, ImageFormat::Png)
            .expect("depth png");
    }

    fn save_rgb(path: &Path, width: u32, height: u32, rgb: &[u8], format: ImageFormat) {
        ImageBuffer::<Rgb<u8>, _>::from_raw(width, height, rgb.to_vec())
            .expect("buffer")
            .save_with_format(path, format)
            .expect("colour image");
    }

    /// A capture folder like the simulator's: returns the images written.
    fn write_capture(dir: &Path) -> (Vec<u16>, Vec<u8>) {
        let depth: Vec<u16> = (0..48).map(|i| if i % 7 == 0 { 0 } else { 500 + 37 * i }).collect();
        let color: Vec<u8> = (0..16 * 12 * 3).map(|i| (i * 13 % 256) as u8).collect();
        save_depth(&dir.join("depth.png"), 8, 6, &depth);
        save_rgb(&dir.join("color.png"), 16, 12, &color, ImageFormat::Png);
        save_depth(&dir.join("ir.png"), 8, 6, &[7; 48]);
        std::fs::write(dir.join("calibration.json"), CALIBRATION_JSON).expect("json");
        (depth, color)
    }

    #[test]
    fn reads_a_simulator_capture_folder() {
        let dir = temp_dir("capture");
        let (depth, color) = write_capture(&dir);
        let base_from_flange = Isometry3::translation(0.1, 0.2, 0.3);
        let frame = read_capture_dir(&dir, base_from_flange).expect("reads");
        assert_eq!(frame.depth_mm, depth);
        assert_eq!(frame.color_rgb, color);
        assert_eq!((frame.depth_lens.width, frame.depth_lens.height), (8, 6));
        assert_eq!(frame.color_lens.k, [0.5, -2.5, 1.25, 0.1, -1.0, 0.75]);
        assert_eq!((frame.color_lens.p1, frame.color_lens.p2, frame.color_lens.max_radius), (0.0005, -0.0003, 1.7));
        assert_eq!(frame.base_from_flange, base_from_flange);
        let t = frame.color_from_depth.translation.vector;
        assert!((t - nalgebra::Vector3::new(-0.032, -0.002, 0.004)).norm() < 1e-15);
        let angle = frame.color_from_depth.rotation.angle();
        assert!((angle - 6f64.to_radians()).abs() < 1e-12, "{angle}");
        let calibration = read_calibration_json(&dir.join("calibration.json")).expect("calibration");
        assert_eq!(
            (calibration.depth_mode.as_str(), calibration.min_range_m, calibration.max_range_m),
            ("nfov-unbinned", 0.5, 3.86)
        );
        // The frame goes through the usual back-projection.
        assert!(!crate::depth_to_point_cloud(&frame).expect("cloud").is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn calibration_errors_name_file_and_field() {
        let dir = temp_dir("calibration_errors");
        write_capture(&dir);
        let path = dir.join("calibration.json");
        let with = |from: &str, to: &str| {
            assert!(CALIBRATION_JSON.contains(from), "{from}");
            std::fs::write(&path, CALIBRATION_JSON.replacen(from, to, 1)).expect("write");
            read_capture_dir(&dir, Isometry3::identity())
        };
        // (edit, the field the error is filed under, a word its message must hold). An error that shows only
        // at the end of an object (a missing key, an invalid lens) is filed under the object.
        let cases = [
            ("\"fx_px\": 8.0", "\"fx_px\": \"8\"", "depth_camera.fx_px", "string"),
            ("\"fx_px\": 8.0,", "", "depth_camera", "fx_px"),
            ("\"fx_px\": 8.0", "\"fx_px\": -8.0", "depth_camera", "fx"),
            ("\"p2\": -0.0003", "\"p2\": -0.0003, \"p3\": 0", "color_camera", "p3"),
            ("\"width_px\": 16", "\"width_px\": -16", "color_camera.width_px", "-16"),
            ("lychee-sim-calibration-v1", "v2", "format", "v2"),
            ("nfov-unbinned", "nfov-quadrupled", "depth_mode", "nfov-quadrupled"),
            ("millimetres", "metres", "depth_unit", "metres"),
            ("\"min_range_m\": 0.5", "\"min_range_m\": 5.0", "max_range_m", "min_range_m"),
            ("\"max_range_m\": 3.86", "\"range\": 3.86", "range", "unknown field"),
            ("0.9945218953682733,\n      -0.1", "0.5,\n      -0.1", "color_from_depth_row_major_m", "rotation"),
            ("      0.0,\n      1.0\n", "      0.5,\n      1.0\n", "color_from_depth_row_major_m", ""),
            ("      -0.032\n", "      -0.032, 7\n", "color_from_depth_row_major_m[0]", "4"),
            // A list where the object should be: serde reads a record from a list too, and its first item is no
            // format tag.
            ("{\n  \"format\"", "[{\n  \"format\"", "[0]", "expected a string"),
        ];
        let mut wrong = Vec::new();
        for (from, to, field, word) in cases {
            match with(from, to) {
                Err(DetectorError::CalibrationFile { field: found, reason, .. })
                    if found == field && reason.contains(word) => {}
                other => wrong.push(format!("{to:?}: expected {field} ({word}), got {other:?}")),
            }
        }
        assert!(wrong.is_empty(), "{}", wrong.join("\n"));
        match with("\"max_range_m\": 3.86", "\"max_range_m\": 3.86, \"x\": 1") {
            Err(e) => assert!(e.to_string().contains("calibration.json: field x: unknown field"), "{e}"),
            Ok(_) => panic!("unknown field accepted"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn wrong_images_give_clear_errors() {
        let dir = temp_dir("image_errors");
        write_capture(&dir);
        let image_reason = |result: Result<CaptureFrame, DetectorError>| match result {
            Err(DetectorError::Image { path, reason }) => format!("{path}: {reason}"),
            other => panic!("expected an image error, got {other:?}"),
        };
        // Depth of the wrong size, then of the wrong type (8-bit), colour of the wrong type and size.
        save_depth(&dir.join("depth.png"), 6, 8, &[1000; 48]);
        let reason = image_reason(read_capture_dir(&dir, Isometry3::identity()));
        assert!(reason.contains("depth.png") && reason.contains("6x8") && reason.contains("8x6"), "{reason}");
        ImageBuffer::<Luma<u8>, _>::from_raw(8, 6, vec![9u8; 48])
            .expect("buffer")
            .save_with_format(dir.join("depth.png"), ImageFormat::Png)
            .expect("png");
        let reason = image_reason(read_capture_dir(&dir, Isometry3::identity()));
        assert!(reason.contains("16-bit greyscale") && reason.contains("L8"), "{reason}");
        save_depth(&dir.join("depth.png"), 8, 6, &[1000; 48]);
        ImageBuffer::<Rgba<u8>, _>::from_raw(16, 12, vec![9u8; 16 * 12 * 4])
            .expect("buffer")
            .save_with_format(dir.join("color.png"), ImageFormat::Png)
            .expect("png");
        assert!(image_reason(read_capture_dir(&dir, Isometry3::identity())).contains("8-bit RGB"));
        save_rgb(&dir.join("color.png"), 8, 6, &[0; 144], ImageFormat::Png);
        assert!(image_reason(read_capture_dir(&dir, Isometry3::identity())).contains("color_camera says 16x12"));
        std::fs::write(dir.join("color.png"), b"not a png").expect("write");
        assert!(image_reason(read_capture_dir(&dir, Isometry3::identity())).contains("color.png"));
        std::fs::remove_file(dir.join("color.png")).expect("rm");
        assert!(matches!(read_capture_dir(&dir, Isometry3::identity()), Err(DetectorError::Io { .. })));
        // A non-finite pose is refused.
        write_capture(&dir);
        let mut pose = Isometry3::identity();
        pose.translation.vector.x = f64::NAN;
        assert!(matches!(read_capture_dir(&dir, pose), Err(DetectorError::NonFiniteTransform { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn flange_pose_round_trips_and_is_optional() {
        let dir = temp_dir("flange");
        let path = dir.join(FLANGE_POSE_FILE);
        assert_eq!(read_flange_pose(&path).expect("absent is fine"), None);
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(0.4, -0.1, 0.9),
            nalgebra::UnitQuaternion::from_euler_angles(0.3, -1.2, 2.5),
        );
        write_flange_pose(&path, &pose).expect("write");
        let back = read_flange_pose(&path).expect("read").expect("present");
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-12);
        // Six printed digits, as a controller might write: accepted and snapped to a rotation.
        let (s, c) = (0.5f64.sin(), 0.5f64.cos());
        let text = format!(
            "{{\"base_from_flange\": [[{c:.6}, {:.6}, 0, 0.1], [{s:.6}, {c:.6}, 0, 0.2], [0, 0, 1, 0.3], [0, 0, 0, 1]]}}",
            -s
        );
        std::fs::write(&path, text).expect("write");
        let rounded = read_flange_pose(&path).expect("read").expect("present");
        assert!((rounded.rotation.angle() - 0.5).abs() < 1e-5);
        for bad in [
            "{\"base_from_flange\": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}",
            "{\"base_from_flange\": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}",
            "{\"base_from_flange\": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]}",
            "{\"flange\": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}",
            "not json",
        ] {
            std::fs::write(&path, bad).expect("write");
            assert!(matches!(read_flange_pose(&path), Err(DetectorError::CalibrationFile { .. })), "{bad}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn write_open3d_dir(dir: &Path, color_format: ImageFormat) -> (Vec<u16>, Vec<u8>) {
        std::fs::create_dir_all(dir.join("color")).expect("dir");
        std::fs::create_dir_all(dir.join("depth")).expect("dir");
        // Open3D's recorder adds its own keys beside the intrinsic: they are ignored.
        std::fs::write(
            dir.join("intrinsic.json"),
            r#"{"color_mode": "MJPG_720P", "depth_mode": "NFOV_UNBINNED", "serial_number_": "000123",
                "width": 4, "height": 3, "intrinsic_matrix": [2.0, 0, 0, 0, 4.0, 0, 1.5, 1.0, 1]}"#,
        )
        .expect("json");
        let depth: Vec<u16> = vec![1000, 0, 2000, 1000, 1000, 1000, 1000, 1000, 1000, 1000, 1000, 3000];
        let color: Vec<u8> = (0..36).map(|i| (i * 7) as u8).collect();
        save_depth(&dir.join("depth/00003.png"), 4, 3, &depth);
        let ext = if color_format == ImageFormat::Jpeg { "jpg" } else { "png" };
        save_rgb(&dir.join(format!("color/00003.{ext}")), 4, 3, &color, color_format);
        (depth, color)
    }

    #[test]
    fn reads_open3d_rgbd_folders() {
        let dir = temp_dir("open3d_png");
        let (_, color) = write_open3d_dir(&dir, ImageFormat::Png);
        let cloud = read_open3d_rgbd_dir(&dir, 3).expect("reads");
        assert_eq!(cloud.len(), 11, "one pixel has no depth");
        // Pixel (0, 0), 1 m: x = (0 − 1.5)·1/2, y = (0 − 1)·1/4.
        assert_eq!(cloud.positions[0], Vec3::new(-0.75, -0.25, 1.0));
        assert_eq!(cloud.colors[0], [color[0], color[1], color[2]]);
        // Pixel (2, 0), 2 m, is the second point (pixel (1, 0) was skipped).
        assert_eq!(cloud.positions[1], Vec3::new(0.5, -0.5, 2.0));
        assert_eq!(cloud.colors[1], [color[6], color[7], color[8]]);
        // Pixel (3, 2), 3 m.
        assert_eq!(cloud.positions[10], Vec3::new(2.25, 0.75, 3.0));
        assert!(matches!(read_open3d_rgbd_dir(&dir, 4), Err(DetectorError::Io { .. })));
        let _ = std::fs::remove_dir_all(&dir);

        let dir = temp_dir("open3d_jpg");
        write_open3d_dir(&dir, ImageFormat::Jpeg);
        let cloud = read_open3d_rgbd_dir(&dir, 3).expect("reads the jpg");
        assert_eq!(cloud.len(), 11);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn open3d_errors() {
        let dir = temp_dir("open3d_errors");
        write_open3d_dir(&dir, ImageFormat::Png);
        let intrinsic = dir.join("intrinsic.json");
        // Row-major by mistake.
        std::fs::write(&intrinsic, r#"{"width": 4, "height": 3, "intrinsic_matrix": [2, 0, 1.5, 0, 4, 1, 0, 0, 1]}"#)
            .expect("w");
        match read_open3d_rgbd_dir(&dir, 3) {
            Err(e) => assert!(e.to_string().contains("row-major") && e.to_string().contains("intrinsic_matrix"), "{e}"),
            Ok(_) => panic!("row-major accepted"),
        }
        // The PinholeCameraParameters form is accepted; a size that disagrees with the images is not.
        std::fs::write(
            &intrinsic,
            r#"{"class_name": "PinholeCameraParameters", "extrinsic": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1],
                "intrinsic": {"width": 5, "height": 3, "intrinsic_matrix": [2, 0, 0, 0, 4, 0, 1.5, 1, 1]}}"#,
        )
        .expect("w");
        match read_open3d_rgbd_dir(&dir, 3) {
            Err(DetectorError::Image { reason, .. }) => {
                assert!(reason.contains("intrinsic.json says 5x3"), "{reason}")
            }
            other => panic!("{other:?}"),
        }
        std::fs::write(&intrinsic, r#"{"width": 4, "height": 3, "intrinsic_matrix": [0, 0, 0, 0, 4, 0, 1.5, 1, 1]}"#)
            .expect("w");
        assert!(matches!(read_open3d_rgbd_dir(&dir, 3), Err(DetectorError::CalibrationFile { .. })));
        std::fs::write(&intrinsic, r#"{"width": 4, "height": 3, "intrinsic_matrix": [2, 0, 0, 0, 4, 0, 1.5, 1]}"#)
            .expect("w");
        assert!(matches!(read_open3d_rgbd_dir(&dir, 3), Err(DetectorError::CalibrationFile { .. })));
        // A colour image as depth.
        std::fs::write(&intrinsic, r#"{"width": 4, "height": 3, "intrinsic_matrix": [2, 0, 0, 0, 4, 0, 1.5, 1, 1]}"#)
            .expect("w");
        save_rgb(&dir.join("depth/00003.png"), 4, 3, &[0; 36], ImageFormat::Png);
        match read_open3d_rgbd_dir(&dir, 3) {
            Err(DetectorError::Image { reason, .. }) => {
                assert!(reason.contains("16-bit greyscale"), "{reason}")
            }
            other => panic!("{other:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
