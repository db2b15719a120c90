//! The Azure Kinect DK's depth modes (and the passive-IR mode) and the reference device's constants: its
//! normalised intrinsics and depth → colour extrinsics, from which every calibration is derived.
//!
//! Facts from `docs/reference/azure-kinect.md`: per-mode intrinsics come from one calibration stored
//! *normalised* by a reference image size and cropped per mode, with the SDK's rule
//! `fx = fx_n·W_cal`, `fy = fy_n·H_cal`, `cx = cx_n·W_cal − crop_x − 0.5`, `cy = cy_n·H_cal − crop_y − 0.5`.
//! The colour camera's resolutions follow the same rule (`ColorResolution`).

use serde::{Deserialize, Serialize};

use interchange::RationalLens;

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
