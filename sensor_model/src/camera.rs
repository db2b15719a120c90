//! Azure Kinect DK depth modes (and the passive-IR mode), per-mode intrinsics from a device's factory
//! calibration, the depth → colour extrinsics, and a depth camera posed in the arm base frame.
//!
//! Facts from `shared/reference/azure-kinect.md`: per-mode intrinsics come from one calibration stored
//! *normalised* by a reference image size and cropped per mode, with the SDK's rule
//! `fx = fx_n·W_cal`, `fy = fy_n·H_cal`, `cx = cx_n·W_cal − crop_x − 0.5`, `cy = cy_n·H_cal − crop_y − 0.5`.
//! The colour camera's resolutions follow the same rule ([`ColorResolution`]). The reference device is
//! [`FactoryCalibration::reference`]; [`DeviceCalibration::sample`] draws other plausible devices.

use glam::Vec3;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::color_resolution::ColorResolution;
use crate::error::SensorError;
use crate::factory_calibration::FactoryCalibration;
use crate::lens::RationalLens;
use crate::mask::IlluminationMask;

/// A depth-camera mode of the Azure Kinect DK: the four depth modes and the passive-IR mode.
///
/// Every depth mode has its resolution, range, crop and mask; NFOV unbinned is the one validated against the
/// specification by this crate's tests. [`DepthMode::PassiveIr`] has the illuminator off: no depth (DEPTH16 all
/// 0), no operating range, and IR16 images the ambient light only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthMode {
    /// Narrow field of view, 640×576, 75°×65°, 0.5–3.86 m, hexagonal illumination mask.
    NfovUnbinned,
    /// Narrow field of view 2×2 binned, 320×288, 0.5–5.46 m.
    NfovBinned,
    /// Wide field of view 2×2 binned, 512×512, 120°×120°, 0.25–2.88 m, circular mask.
    WfovBinned,
    /// Wide field of view unbinned, 1024×1024, 0.25–2.21 m, circular mask.
    WfovUnbinned,
    /// Passive IR, 1024×1024 through the wide (WFOV unbinned) crop, illuminator off: no depth, IR16 = ambient.
    PassiveIr,
}

impl DepthMode {
    /// The four modes that measure depth (every mode but [`DepthMode::PassiveIr`]).
    pub const ALL: [DepthMode; 4] =
        [DepthMode::NfovUnbinned, DepthMode::NfovBinned, DepthMode::WfovBinned, DepthMode::WfovUnbinned];

    /// Every mode: [`Self::ALL`] and [`DepthMode::PassiveIr`].
    pub const ALL_WITH_PASSIVE_IR: [DepthMode; 5] = [
        DepthMode::NfovUnbinned,
        DepthMode::NfovBinned,
        DepthMode::WfovBinned,
        DepthMode::WfovUnbinned,
        DepthMode::PassiveIr,
    ];

    /// The names [`Self::from_name`] accepts, for error messages.
    pub const NAMES: &'static str = "nfov-unbinned, nfov-binned, wfov-binned, wfov-unbinned, passive-ir";

    /// The mode's name on the command line and in `calibration.json` (`nfov-unbinned`, …).
    pub fn name(self) -> &'static str {
        match self {
            DepthMode::NfovUnbinned => "nfov-unbinned",
            DepthMode::NfovBinned => "nfov-binned",
            DepthMode::WfovBinned => "wfov-binned",
            DepthMode::WfovUnbinned => "wfov-unbinned",
            DepthMode::PassiveIr => "passive-ir",
        }
    }

    /// Parses [`Self::name`] (any of [`Self::NAMES`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL_WITH_PASSIVE_IR.into_iter().find(|m| m.name() == name)
    }

    /// Whether the mode measures depth (the illuminator is on): false only for [`DepthMode::PassiveIr`].
    pub fn has_depth(self) -> bool {
        self != DepthMode::PassiveIr
    }

    /// Image size `[width, height]`, pixels.
    pub fn resolution_px(self) -> [u32; 2] {
        match self {
            DepthMode::NfovUnbinned => [640, 576],
            DepthMode::NfovBinned => [320, 288],
            DepthMode::WfovBinned => [512, 512],
            DepthMode::WfovUnbinned | DepthMode::PassiveIr => [1024, 1024],
        }
    }

    /// Operating range `[min, max]` of the depth value (z), metres \[spec\]; `None` for the passive-IR mode,
    /// which measures no depth.
    pub fn operating_range_m(self) -> Option<[f64; 2]> {
        match self {
            DepthMode::NfovUnbinned => Some([0.5, 3.86]),
            DepthMode::NfovBinned => Some([0.5, 5.46]),
            DepthMode::WfovBinned => Some([0.25, 2.88]),
            DepthMode::WfovUnbinned => Some([0.25, 2.21]),
            DepthMode::PassiveIr => None,
        }
    }

    /// Size `[W_cal, H_cal]` of the calibration image this mode's intrinsics are scaled to, pixels.
    pub fn calibration_size_px(self) -> [u32; 2] {
        match self {
            DepthMode::NfovUnbinned | DepthMode::WfovUnbinned | DepthMode::PassiveIr => [1024, 1024],
            DepthMode::NfovBinned | DepthMode::WfovBinned => [512, 512],
        }
    }

    /// Crop `[crop_x, crop_y]` from the calibration image to this mode's image, pixels.
    pub fn crop_px(self) -> [u32; 2] {
        match self {
            DepthMode::NfovUnbinned => [192, 180],
            DepthMode::NfovBinned => [96, 90],
            DepthMode::WfovBinned | DepthMode::WfovUnbinned | DepthMode::PassiveIr => [0, 0],
        }
    }

    /// Whether the mode is a narrow-field (hexagonal mask) mode.
    pub fn is_narrow(self) -> bool {
        matches!(self, DepthMode::NfovUnbinned | DepthMode::NfovBinned)
    }
}

/// Intrinsics normalised by the calibration image size, as the SDK's calibration blob stores them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormalisedIntrinsics {
    /// Principal point x divided by the calibration width.
    pub cx: f64,
    /// Principal point y divided by the calibration height.
    pub cy: f64,
    /// Focal length x divided by the calibration width.
    pub fx: f64,
    /// Focal length y divided by the calibration height.
    pub fy: f64,
    /// Radial coefficients k1..k6 (dimensionless, unaffected by scaling).
    pub k: [f64; 6],
    /// Tangential p1.
    pub p1: f64,
    /// Tangential p2.
    pub p2: f64,
    /// Valid undistorted normalised radius.
    pub max_radius: f64,
}

impl NormalisedIntrinsics {
    /// Reads the SDK's 14 leading parameters in blob order
    /// `[cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, codx, cody, p2, p1]` — note **p2 before p1**.
    pub fn from_sdk_parameters(params: &[f64; 14], max_radius: f64) -> Self {
        Self {
            cx: params[0],
            cy: params[1],
            fx: params[2],
            fy: params[3],
            k: [params[4], params[5], params[6], params[7], params[8], params[9]],
            p2: params[12],
            p1: params[13],
            max_radius,
        }
    }

    /// The lens for an image cropped by `crop_px` out of a calibration image of `calibration_size_px`, with
    /// the SDK's rule `fx = fx_n·W_cal`, `cx = cx_n·W_cal − crop_x − 0.5` (same for y with `H_cal`).
    pub fn to_lens(&self, calibration_size_px: [u32; 2], crop_px: [u32; 2], image_size_px: [u32; 2]) -> RationalLens {
        let [w_cal, h_cal] = calibration_size_px.map(f64::from);
        RationalLens {
            width: image_size_px[0],
            height: image_size_px[1],
            fx: self.fx * w_cal,
            fy: self.fy * h_cal,
            cx: self.cx * w_cal - f64::from(crop_px[0]) - 0.5,
            cy: self.cy * h_cal - f64::from(crop_px[1]) - 0.5,
            k: self.k,
            p1: self.p1,
            p2: self.p2,
            max_radius: self.max_radius,
        }
    }
}

/// The reference device's depth calibration, normalised by the 1024×1024 calibration image \[dev\].
///
/// Chosen inside the range of three real devices: in NFOV unbinned it gives fx = 504.5, fy = 504.6,
/// cx = 326.0, cy = 336.0 px; k1..k6 are one device's; p1, p2 ≈ 1e-4; metric radius 1.74.
pub const REFERENCE_DEPTH_INTRINSICS: NormalisedIntrinsics = NormalisedIntrinsics {
    cx: 518.5 / 1024.0,
    cy: 516.5 / 1024.0,
    fx: 504.5 / 1024.0,
    fy: 504.6 / 1024.0,
    k: [3.13, 2.32, 0.13, 3.46, 3.35, 0.66],
    p1: 1.0e-4,
    p2: 1.1e-4,
    max_radius: 1.74,
};

/// The reference device's colour calibration, normalised by the 1280×960 (4:3) calibration image \[dev\].
///
/// At 720p (cropped by (0, 120)) it gives fx = 607.0, fy = 606.8, cx = 637.0, cy = 368.0 px.
pub const REFERENCE_COLOR_INTRINSICS: NormalisedIntrinsics = NormalisedIntrinsics {
    cx: 637.5 / 1280.0,
    cy: 488.5 / 960.0,
    fx: 607.0 / 1280.0,
    fy: 606.8 / 960.0,
    k: [0.72, -2.89, 1.63, 0.60, -2.72, 1.57],
    p1: 4.0e-4,
    p2: -2.0e-4,
    max_radius: 1.7,
};

/// Colour calibration image size for the 16:9 720p mode, pixels (= [`ColorResolution::R720p`]'s).
pub const COLOR_720P_CALIBRATION_SIZE_PX: [u32; 2] = [1280, 960];
/// Crop from the colour calibration image to 720p, pixels.
pub const COLOR_720P_CROP_PX: [u32; 2] = [0, 120];
/// 720p colour image size, pixels.
pub const COLOR_720P_SIZE_PX: [u32; 2] = [1280, 720];

/// Translation of `color_from_depth`: the depth camera's origin in the colour frame, metres \[dev\].
pub const COLOR_FROM_DEPTH_TRANSLATION_M: [f64; 3] = [-0.0320, -0.0021, 0.0039];
/// Rotation angle of `color_from_depth` about the colour camera's x axis, radians \[dev\].
///
/// Negative: the depth camera is tilted ~6° *down* relative to the colour camera, so its optical axis seen
/// from the colour frame, `R·(0, 0, 1) = (0, sin 6°, cos 6°)`, points towards +y (down); `R_x(θ)·(0,0,1) =
/// (0, −sin θ, cos θ)` gives θ = −6°. (Real devices store `R[1][2] ≈ +0.10`.)
pub const COLOR_FROM_DEPTH_ROTATION_X_RAD: f64 = -6.0 * std::f64::consts::PI / 180.0;

/// One device's calibration for one depth mode and one colour resolution: the lenses in pixels, the
/// extrinsics and the depth range.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceCalibration {
    /// The depth mode the depth lens belongs to.
    pub depth_mode: DepthMode,
    /// Depth camera intrinsics for `depth_mode`.
    pub depth_lens: RationalLens,
    /// The colour resolution the colour lens belongs to.
    pub color_resolution: ColorResolution,
    /// Colour camera intrinsics for `color_resolution`.
    pub color_lens: RationalLens,
    /// Rigid transform mapping points in the depth frame to the colour frame, metres.
    pub color_from_depth: Isometry3<f64>,
    /// Minimum valid depth (z), metres (0 in the passive-IR mode, which measures no depth).
    pub min_range_m: f64,
    /// Maximum valid depth (z), metres (0 in the passive-IR mode).
    pub max_range_m: f64,
    /// The seed this device was drawn from ([`Self::sample`]); `None` for the reference device and for a
    /// calibration read from a file. It also draws the device's systematic depth bias
    /// ([`crate::systematic_bias::SystematicBias::sample`]), which no calibration file records.
    pub device_seed: Option<u64>,
}

impl DeviceCalibration {
    /// The reference device in NFOV unbinned mode with 720p colour.
    pub fn reference() -> Self {
        Self::reference_for_mode(DepthMode::NfovUnbinned)
    }

    /// The reference device in `mode` with 720p colour.
    pub fn reference_for_mode(mode: DepthMode) -> Self {
        FactoryCalibration::reference().for_modes(mode, ColorResolution::R720p)
    }

    /// A plausible device drawn around the reference from `seed` (same seed → the same device), in `mode`
    /// with colour at `color_resolution`; the spreads are [`FactoryCalibration::sample`]'s.
    pub fn sample(mode: DepthMode, color_resolution: ColorResolution, seed: u64) -> Self {
        Self { device_seed: Some(seed), ..FactoryCalibration::sample(seed).for_modes(mode, color_resolution) }
    }

    /// The same device with its colour lens re-derived for `color_resolution` (the SDK's crop-and-scale rule
    /// applied to this calibration's colour lens, so a sampled device stays the same device).
    #[must_use]
    pub fn with_color_resolution(mut self, color_resolution: ColorResolution) -> Self {
        let from = self.color_resolution;
        if from == color_resolution {
            return self;
        }
        let [w_from, h_from] = from.calibration_size_px().map(f64::from);
        let [cx_from, cy_from] = from.crop_px().map(f64::from);
        let l = self.color_lens;
        // Back to the normalised calibration, then forward to the new size.
        let normalised = NormalisedIntrinsics {
            cx: (l.cx + cx_from + 0.5) / w_from,
            cy: (l.cy + cy_from + 0.5) / h_from,
            fx: l.fx / w_from,
            fy: l.fy / h_from,
            k: l.k,
            p1: l.p1,
            p2: l.p2,
            max_radius: l.max_radius,
        };
        self.color_lens = normalised.to_lens(
            color_resolution.calibration_size_px(),
            color_resolution.crop_px(),
            color_resolution.resolution_px(),
        );
        self.color_resolution = color_resolution;
        self
    }

    /// `depth_from_color = color_from_depth⁻¹`.
    pub fn depth_from_color(&self) -> Isometry3<f64> {
        self.color_from_depth.inverse()
    }

    /// Checks that the calibration can be rendered: positive finite focal lengths, non-empty images, a finite
    /// extrinsic and `0 < min_range_m < max_range_m` (both 0 in the passive-IR mode).
    pub fn validate(&self) -> Result<(), SensorError> {
        for (field, lens) in [("depth_lens", &self.depth_lens), ("color_lens", &self.color_lens)] {
            let finite = [lens.fx, lens.fy, lens.cx, lens.cy, lens.p1, lens.p2, lens.max_radius]
                .iter()
                .chain(lens.k.iter())
                .all(|v| v.is_finite());
            if !finite || !(lens.fx > 0.0) || !(lens.fy > 0.0) || !(lens.max_radius > 0.0) {
                return Err(SensorError::InvalidParameter {
                    field,
                    reason: "focal lengths and max_radius must be positive and all parameters finite".into(),
                });
            }
            if lens.width == 0 || lens.height == 0 || lens.width > 8192 || lens.height > 8192 {
                return Err(SensorError::InvalidParameter {
                    field,
                    reason: format!("image size {}×{} is not in 1..=8192", lens.width, lens.height),
                });
            }
        }
        if !self.depth_mode.has_depth() {
            if self.min_range_m != 0.0 || self.max_range_m != 0.0 {
                return Err(SensorError::InvalidParameter {
                    field: "min_range_m/max_range_m",
                    reason: format!(
                        "passive IR has no depth range: need 0 and 0, got {} and {}",
                        self.min_range_m, self.max_range_m
                    ),
                });
            }
        } else if !(self.min_range_m > 0.0) || !(self.max_range_m > self.min_range_m) || !self.max_range_m.is_finite() {
            return Err(SensorError::InvalidParameter {
                field: "min_range_m/max_range_m",
                reason: format!("need 0 < min < max, got {} and {}", self.min_range_m, self.max_range_m),
            });
        }
        if !isometry_is_finite(&self.color_from_depth) {
            return Err(SensorError::InvalidParameter {
                field: "color_from_depth",
                reason: "non-finite transform".into(),
            });
        }
        Ok(())
    }
}

/// Whether every component of an isometry is finite.
pub(crate) fn isometry_is_finite(iso: &Isometry3<f64>) -> bool {
    iso.translation.vector.iter().all(|v| v.is_finite()) && iso.rotation.coords.iter().all(|v| v.is_finite())
}

/// A depth camera (with its colour camera) posed in the arm base frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedCamera {
    /// The device's calibration.
    pub calibration: DeviceCalibration,
    /// Pose of the depth camera: maps points in `depth` to `base`, metres.
    pub base_from_depth: Isometry3<f64>,
}

impl PosedCamera {
    /// A posed camera.
    pub fn new(calibration: DeviceCalibration, base_from_depth: Isometry3<f64>) -> Self {
        Self { calibration, base_from_depth }
    }

    /// A camera at `eye_in_base` looking at `target_in_base`, with image "up" (−y) as close as possible to
    /// `up_in_base`. `None` when the eye and target coincide or the view direction is parallel to `up`.
    pub fn looking_at(
        calibration: DeviceCalibration,
        eye_in_base: [f64; 3],
        target_in_base: [f64; 3],
        up_in_base: [f64; 3],
    ) -> Option<Self> {
        let eye = Vector3::from(eye_in_base);
        let z = (Vector3::from(target_in_base) - eye).try_normalize(1e-12)?;
        let up = Vector3::from(up_in_base);
        // OpenCV frame, right-handed: x (right) = y × z with y ≈ −up, i.e. x = z × up; then y = z × x.
        let x = z.cross(&up).try_normalize(1e-12)?;
        let y = z.cross(&x);
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
        let base_from_depth =
            Isometry3::from_parts(Translation3::from(eye), UnitQuaternion::from_rotation_matrix(&rot));
        Some(Self { calibration, base_from_depth })
    }

    /// `base_from_color = base_from_depth · depth_from_color`.
    pub fn base_from_color(&self) -> Isometry3<f64> {
        self.base_from_depth * self.calibration.depth_from_color()
    }

    /// The illumination mask of this camera's depth mode and image size.
    pub fn illumination_mask(&self) -> IlluminationMask {
        IlluminationMask::for_lens(self.calibration.depth_mode, &self.calibration.depth_lens)
    }

    /// Where a point in `base` lands in the depth image: `(u, v, z_m)`, or `None` behind the camera or
    /// outside the lens model's valid radius. The pixel may be outside the image.
    pub fn project_from_base(&self, p_in_base: [f64; 3]) -> Option<([f64; 2], f64)> {
        let p_in_depth = self.base_from_depth.inverse_transform_point(&Point3::from(p_in_base));
        let uv = self.calibration.depth_lens.project([p_in_depth.x, p_in_depth.y, p_in_depth.z])?;
        Some((uv, p_in_depth.z))
    }
}

impl scenes::Viewpoint for PosedCamera {
    /// The depth camera's focal point in `base`.
    fn origin_in_base(&self) -> Vec3 {
        let t = self.base_from_depth.translation.vector;
        Vec3::new(t.x as f32, t.y as f32, t.z as f32)
    }

    /// True when `p_in_base` projects (through the rational lens) inside the depth image and its illumination
    /// mask, and its depth **z along the optical axis** lies in `[min_range_m, max_range_m]`.
    ///
    /// The range is tested on z, not along the ray, because the Azure Kinect's operating range is specified
    /// for the depth value it reports, which is z (DEPTH16).
    fn sees(&self, p_in_base: Vec3) -> bool {
        let p = [f64::from(p_in_base.x), f64::from(p_in_base.y), f64::from(p_in_base.z)];
        let Some((uv, z)) = self.project_from_base(p) else {
            return false;
        };
        let cal = &self.calibration;
        z >= cal.min_range_m
            && z <= cal.max_range_m
            && cal.depth_lens.contains_pixel(uv)
            && self.illumination_mask().contains(uv[0], uv[1])
    }

    fn image_size_px(&self) -> [u32; 2] {
        [self.calibration.depth_lens.width, self.calibration.depth_lens.height]
    }

    fn project_px(&self, p_in_base: Vec3) -> Option<[f32; 2]> {
        let p = [f64::from(p_in_base.x), f64::from(p_in_base.y), f64::from(p_in_base.z)];
        self.project_from_base(p).map(|(uv, _)| [uv[0] as f32, uv[1] as f32])
    }

    fn pixel_ray_in_base(&self, u: f32, v: f32) -> Option<Vec3> {
        let [x, y] = self.calibration.depth_lens.unproject(f64::from(u), f64::from(v))?;
        let d = self.base_from_depth.rotation * Vector3::new(x, y, 1.0).normalize();
        Some(Vec3::new(d.x as f32, d.y as f32, d.z as f32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenes::Viewpoint;

    #[test]
    fn viewpoint_pixel_rays_and_projection_agree() {
        let cam =
            PosedCamera::looking_at(DeviceCalibration::reference(), [0.0, 0.0, 0.5], [1.0, 0.0, 0.5], [0.0, 0.0, 1.0])
                .expect("pose");
        assert_eq!(cam.image_size_px(), [640, 576]);
        for (u, v) in [(320.0f32, 288.0f32), (10.0, 20.0), (600.0, 500.0)] {
            let d = cam.pixel_ray_in_base(u, v).expect("ray");
            assert!((d.length() - 1.0).abs() < 1e-5);
            let p = cam.origin_in_base() + d * 1.3;
            let [pu, pv] = cam.project_px(p).expect("projects");
            assert!((pu - u).abs() < 1e-2 && (pv - v).abs() < 1e-2, "({u}, {v}) → ({pu}, {pv})");
        }
    }

    #[test]
    fn nfov_unbinned_intrinsics_match_real_devices() {
        let lens = DeviceCalibration::reference().depth_lens;
        assert_eq!((lens.width, lens.height), (640, 576));
        assert!((lens.fx - 504.5).abs() < 0.5 && (lens.fy - 504.5).abs() < 0.5);
        assert!((321.0..=333.0).contains(&lens.cx), "cx {}", lens.cx);
        assert!((326.0..=349.0).contains(&lens.cy), "cy {}", lens.cy);
        let color = DeviceCalibration::reference().color_lens;
        assert_eq!((color.width, color.height), (1280, 720));
        assert!((color.fx - 607.0).abs() < 1.0 && (color.cx - 637.0).abs() < 1.0 && (color.cy - 368.0).abs() < 1.0);
    }

    #[test]
    fn lens_round_trip_over_whole_image_below_1e_6_px() {
        let cal = DeviceCalibration::reference();
        for lens in [cal.depth_lens, cal.color_lens] {
            let mut worst = 0.0f64;
            for j in 0..lens.height {
                for i in 0..lens.width {
                    let (u, v) = (f64::from(i), f64::from(j));
                    let xy = lens.unproject(u, v).unwrap_or_else(|| panic!("unproject ({u}, {v}) failed"));
                    let uv = lens.project([xy[0], xy[1], 1.0]).expect("projects back");
                    worst = worst.max((uv[0] - u).abs()).max((uv[1] - v).abs());
                }
            }
            assert!(worst < 1e-6, "worst round-trip error {worst} px for {}×{}", lens.width, lens.height);
        }
    }

    #[test]
    fn nfov_field_of_view_needs_the_rational_distortion() {
        let lens = DeviceCalibration::reference().depth_lens;
        let [h, v] = lens.field_of_view_rad().expect("fov").map(f64::to_degrees);
        assert!((h - 75.0).abs() < 2.5, "horizontal FOV {h}°");
        assert!((v - 65.0).abs() < 2.5, "vertical FOV {v}°");
        let pinhole = RationalLens { k: [0.0; 6], p1: 0.0, p2: 0.0, ..lens };
        let [hp, vp] = pinhole.field_of_view_rad().expect("fov").map(f64::to_degrees);
        println!("FOV rational {h:.2}° × {v:.2}°, pinhole {hp:.2}° × {vp:.2}°");
        assert!((hp - 64.8).abs() < 0.5, "pinhole horizontal FOV {hp}°");
        assert!((vp - 59.5).abs() < 0.8, "pinhole vertical FOV {vp}°");
    }

    #[test]
    fn color_from_depth_tilts_depth_axis_down_in_color_frame() {
        let cal = DeviceCalibration::reference();
        let axis = cal.color_from_depth.rotation * Vector3::z();
        assert!(axis.y > 0.09 && axis.y < 0.11, "depth axis in colour frame {axis:?}");
        let t = cal.color_from_depth.translation.vector;
        assert!((t.norm() - 0.0323).abs() < 0.001);
        let id = cal.color_from_depth * cal.depth_from_color();
        assert!(id.translation.vector.norm() < 1e-12 && id.rotation.angle() < 1e-12);
    }

    #[test]
    fn sdk_blob_order_swaps_p1_and_p2() {
        let mut params = [0.0; 14];
        params[12] = 2.0;
        params[13] = 1.0;
        let n = NormalisedIntrinsics::from_sdk_parameters(&params, 1.74);
        assert_eq!((n.p1, n.p2), (1.0, 2.0));
    }

    #[test]
    fn every_mode_has_a_consistent_lens() {
        for mode in DepthMode::ALL {
            let cal = DeviceCalibration::reference_for_mode(mode);
            cal.validate().expect("valid");
            assert_eq!([cal.depth_lens.width, cal.depth_lens.height], mode.resolution_px());
            assert_eq!(DepthMode::from_name(mode.name()), Some(mode));
            let centre = cal.depth_lens.unproject(cal.depth_lens.cx, cal.depth_lens.cy).expect("centre");
            assert!(centre[0].abs() < 1e-3 && centre[1].abs() < 1e-3);
        }
    }

    #[test]
    fn passive_ir_has_the_wide_lens_no_range_and_sees_nothing() {
        let cal = DeviceCalibration::reference_for_mode(DepthMode::PassiveIr);
        cal.validate().expect("valid");
        assert_eq!(cal.depth_lens, DeviceCalibration::reference_for_mode(DepthMode::WfovUnbinned).depth_lens);
        assert_eq!((cal.min_range_m, cal.max_range_m), (0.0, 0.0));
        assert!(!DepthMode::PassiveIr.has_depth() && DepthMode::ALL.iter().all(|m| m.has_depth()));
        assert_eq!(DepthMode::from_name("passive-ir"), Some(DepthMode::PassiveIr));
        for mode in DepthMode::ALL_WITH_PASSIVE_IR {
            assert!(DepthMode::NAMES.contains(mode.name()));
        }
        let cam =
            PosedCamera::looking_at(cal.clone(), [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]).expect("pose");
        assert!(!cam.sees(Vec3::new(1.0, 0.0, 1.0)), "no depth, so no depth point is seen");
        let bad = DeviceCalibration { max_range_m: 2.0, ..cal };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn every_color_resolution_has_a_consistent_lens() {
        let cal = DeviceCalibration::reference();
        assert_eq!(cal.color_resolution, ColorResolution::R720p);
        assert_eq!(ColorResolution::R720p.calibration_size_px(), COLOR_720P_CALIBRATION_SIZE_PX);
        assert_eq!(ColorResolution::R720p.crop_px(), COLOR_720P_CROP_PX);
        assert_eq!(ColorResolution::R720p.resolution_px(), COLOR_720P_SIZE_PX);
        for r in ColorResolution::ALL {
            let c = cal.clone().with_color_resolution(r);
            c.validate().expect("valid");
            let lens = c.color_lens;
            assert_eq!([lens.width, lens.height], r.resolution_px(), "{}", r.name());
            assert_eq!(c.color_resolution, r);
            // Principal point inside the image, near its centre; focal length scales with the width.
            let (w, h) = (f64::from(lens.width), f64::from(lens.height));
            assert!(lens.cx > 0.45 * w && lens.cx < 0.55 * w && lens.cy > 0.45 * h && lens.cy < 0.55 * h, "{lens:?}");
            assert!((lens.fx / w - 607.0 / 1280.0).abs() < 1e-9, "{}: fx {}", r.name(), lens.fx);
            // The same camera: the centre of the image looks along the same ray at every resolution.
            let xy = lens.unproject(lens.cx, lens.cy).expect("centre");
            assert!(xy[0].abs() < 1e-6 && xy[1].abs() < 1e-6);
            let [hfov, vfov] = lens.field_of_view_rad().expect("fov").map(f64::to_degrees);
            let four_by_three = r.is_four_by_three();
            assert!((hfov - 90.0).abs() < 4.0, "{}: {hfov}°", r.name());
            // 16:9 is a vertical crop of 4:3: the same width of view, less height.
            assert!(if four_by_three { vfov > 70.0 } else { (vfov - 59.0).abs() < 4.0 }, "{}: {vfov}°", r.name());
        }
    }

    #[test]
    fn reference_1080p_intrinsics_match_real_devices() {
        let lens = DeviceCalibration::reference().with_color_resolution(ColorResolution::R1080p).color_lens;
        assert_eq!((lens.width, lens.height), (1920, 1080));
        assert!((904.0..=918.0).contains(&lens.fx) && (904.0..=918.0).contains(&lens.fy), "{lens:?}");
        assert!((953.0..=959.0).contains(&lens.cx), "cx {}", lens.cx);
        assert!((543.0..=555.0).contains(&lens.cy), "cy {}", lens.cy);
        // Derived directly from the normalised calibration too, not only through the 720p lens.
        let r = ColorResolution::R1080p;
        let direct = REFERENCE_COLOR_INTRINSICS.to_lens(r.calibration_size_px(), r.crop_px(), r.resolution_px());
        assert!((direct.cx - lens.cx).abs() < 1e-9 && (direct.cy - lens.cy).abs() < 1e-9);
        assert!((direct.fx - lens.fx).abs() < 1e-9);
    }

    fn camera_at_origin_looking_along_x() -> PosedCamera {
        PosedCamera::looking_at(DeviceCalibration::reference(), [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0])
            .expect("valid pose")
    }

    #[test]
    fn looking_at_builds_an_opencv_frame() {
        let cam = camera_at_origin_looking_along_x();
        let r = cam.base_from_depth.rotation;
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12, "z forward");
        assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-12, "y down");
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12, "x right");
    }

    #[test]
    fn sees_is_false_behind_outside_and_beyond_range() {
        let cam = camera_at_origin_looking_along_x();
        assert!(cam.sees(Vec3::new(2.0, 0.0, 1.0)), "straight ahead at 2 m");
        assert!(!cam.sees(Vec3::new(-2.0, 0.0, 1.0)), "behind");
        assert!(!cam.sees(Vec3::new(2.0, 3.0, 1.0)), "outside the image (56° to the side)");
        assert!(!cam.sees(Vec3::new(5.0, 0.0, 1.0)), "beyond 3.86 m");
        assert!(!cam.sees(Vec3::new(0.3, 0.0, 1.0)), "nearer than 0.5 m");
        // Pixel (40, 40) is inside the image but in the mask's cut-off top-left corner; (5, 300) is inside both.
        let at_pixel = |u: f64, v: f64| {
            let xy = cam.calibration.depth_lens.unproject(u, v).expect("unprojects");
            let p = cam.base_from_depth * Point3::new(2.0 * xy[0], 2.0 * xy[1], 2.0);
            Vec3::new(p.x as f32, p.y as f32, p.z as f32)
        };
        assert!(!cam.sees(at_pixel(40.0, 40.0)), "cut-off corner");
        assert!(cam.sees(at_pixel(5.0, 300.0)), "left edge of the middle rows");
        assert!((cam.origin_in_base() - Vec3::new(0.0, 0.0, 1.0)).length() < 1e-6);
    }
}
