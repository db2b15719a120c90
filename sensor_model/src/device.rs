//! A device's factory calibration as the Azure Kinect stores it — the depth and colour intrinsics normalised by
//! their calibration images, and the depth → colour extrinsics — and plausible devices drawn around the
//! reference one by seed.
//!
//! Every mode and colour resolution of one device derives from this one record by the SDK's crop-and-scale
//! rule ([`FactoryCalibration::for_modes`]), so a sampled device is consistent across modes. The spreads of
//! [`FactoryCalibration::sample`] come from the \[dev\] ranges of `docs/reference/azure-kinect.md` (three real
//! devices) where the reference gives them, and are marked \[est\] where it gives a single device's value.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::color_resolution::ColorResolution;
use crate::error::SensorError;
use crate::noise::{stream_id, CounterRng};
use crate::reference::{
    DepthMode, NormalisedIntrinsics, COLOR_FROM_DEPTH_ROTATION_X_RAD, COLOR_FROM_DEPTH_TRANSLATION_M,
    REFERENCE_COLOR_INTRINSICS, REFERENCE_DEPTH_INTRINSICS,
};
use interchange::RationalLens;

/// Depth focal lengths fx, fy of real devices in NFOV unbinned (1024² calibration), pixels \[dev\].
pub const DEPTH_FOCAL_RANGE_PX: [f64; 2] = [504.0, 505.0];
/// Depth principal point x of real devices in NFOV unbinned (crop (192, 180)), pixels \[dev\].
pub const DEPTH_CX_RANGE_PX: [f64; 2] = [321.0, 333.0];
/// Depth principal point y of real devices in NFOV unbinned, pixels \[dev\].
pub const DEPTH_CY_RANGE_PX: [f64; 2] = [326.0, 349.0];
/// Largest |fy − fx| of a sampled depth camera in NFOV unbinned, pixels \[est\] (the reference's is 0.1).
pub const DEPTH_FOCAL_ASPECT_SPREAD_PX: f64 = 0.1;

/// Colour focal lengths at 720p (1280×960 calibration, crop (0, 120)), pixels \[dev\].
pub const COLOR_720P_FOCAL_RANGE_PX: [f64; 2] = [603.0, 612.0];
/// Colour principal point x at 720p, pixels \[dev\].
pub const COLOR_720P_CX_RANGE_PX: [f64; 2] = [635.0, 639.0];
/// Colour principal point y at 720p, pixels \[dev\].
pub const COLOR_720P_CY_RANGE_PX: [f64; 2] = [366.0, 370.0];
/// Colour focal lengths at 1080p (1920×1440 calibration, crop (0, 180)), pixels \[dev\].
pub const COLOR_1080P_FOCAL_RANGE_PX: [f64; 2] = [904.0, 918.0];
/// Colour principal point x at 1080p, pixels \[dev\].
pub const COLOR_1080P_CX_RANGE_PX: [f64; 2] = [953.0, 959.0];
/// Colour principal point y at 1080p, pixels \[dev\].
pub const COLOR_1080P_CY_RANGE_PX: [f64; 2] = [543.0, 555.0];
/// Largest |fy − fx| of a sampled colour camera at 720p, pixels \[est\] (the reference's is 0.2).
pub const COLOR_FOCAL_ASPECT_SPREAD_PX: f64 = 0.2;

/// Largest relative change of each rational coefficient k1..k6 \[est\]: the reference gives one device's.
pub const DISTORTION_RELATIVE_SPREAD: f64 = 0.01;
/// Largest absolute change of the tangential p1, p2 \[est\] (real devices' are ≈ 1e-4 \[dev\]).
pub const TANGENTIAL_SPREAD: f64 = 5.0e-5;
/// Largest change of each component of the depth → colour translation, metres \[est\], around the devices'
/// ≈ (−32.0, −2.1, +3.9) mm \[dev\].
pub const TRANSLATION_SPREAD_M: f64 = 0.0005;
/// Range of the depth → colour rotation about the colour camera's x axis, radians \[dev\]: 5–6° with the
/// depth camera tilted down (negative, as [`COLOR_FROM_DEPTH_ROTATION_X_RAD`] explains).
pub const ROTATION_X_RANGE_RAD: [f64; 2] = [-6.0 * std::f64::consts::PI / 180.0, -5.0 * std::f64::consts::PI / 180.0];
/// Largest tilt of the depth → colour rotation about the y and z axes, radians \[est\] (0.2°).
pub const TILT_SPREAD_RAD: f64 = 0.2 * std::f64::consts::PI / 180.0;

/// Draws of distortion coefficients tried before a sampled device keeps the reference distortion (a draw is
/// rejected when its lens folds over inside the metric radius).
pub const DISTORTION_ATTEMPTS: u64 = 8;
/// Directions × radii at which [`is_monotonic_within_max_radius`] checks a lens.
const MONOTONIC_CHECK_DIRECTIONS: usize = 16;
/// Radii per direction of [`is_monotonic_within_max_radius`].
const MONOTONIC_CHECK_RADII: usize = 256;

/// One device's factory calibration: normalised intrinsics of both cameras and the depth → colour extrinsics.
#[derive(Clone, Debug, PartialEq)]
pub struct FactoryCalibration {
    /// Depth camera intrinsics normalised by the 1024×1024 calibration image.
    pub depth: NormalisedIntrinsics,
    /// Colour camera intrinsics normalised by the 4:3 calibration image.
    pub color: NormalisedIntrinsics,
    /// Rigid transform mapping points in the depth frame to the colour frame, metres.
    pub color_from_depth: Isometry3<f64>,
}

impl FactoryCalibration {
    /// The reference device ([`REFERENCE_DEPTH_INTRINSICS`], [`REFERENCE_COLOR_INTRINSICS`], translation
    /// [`COLOR_FROM_DEPTH_TRANSLATION_M`], rotation [`COLOR_FROM_DEPTH_ROTATION_X_RAD`] about x).
    pub fn reference() -> Self {
        let [tx, ty, tz] = COLOR_FROM_DEPTH_TRANSLATION_M;
        Self {
            depth: REFERENCE_DEPTH_INTRINSICS,
            color: REFERENCE_COLOR_INTRINSICS,
            color_from_depth: Isometry3::from_parts(
                Translation3::new(tx, ty, tz),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), COLOR_FROM_DEPTH_ROTATION_X_RAD),
            ),
        }
    }

    /// A plausible device drawn from `seed` (same seed → the same device, on any thread):
    ///
    /// - depth fx, fy uniform in [`DEPTH_FOCAL_RANGE_PX`] with |fy − fx| ≤ [`DEPTH_FOCAL_ASPECT_SPREAD_PX`],
    ///   cx, cy uniform in [`DEPTH_CX_RANGE_PX`], [`DEPTH_CY_RANGE_PX`] (NFOV unbinned pixels, drawn as
    ///   normalised values so every mode follows);
    /// - colour fx, fy, cx, cy uniform in the intersection of the 720p and 1080p \[dev\] ranges (so both
    ///   resolutions land inside theirs), |fy − fx| ≤ [`COLOR_FOCAL_ASPECT_SPREAD_PX`] at 720p;
    /// - each k1..k6 scaled by `1 ± DISTORTION_RELATIVE_SPREAD`, p1 and p2 moved by ±[`TANGENTIAL_SPREAD`],
    ///   redrawn until both lenses stay monotonic inside their metric radius (reference distortion after
    ///   [`DISTORTION_ATTEMPTS`] failures);
    /// - translation the reference's ± [`TRANSLATION_SPREAD_M`] per axis, rotation uniform in
    ///   [`ROTATION_X_RANGE_RAD`] about x then ±[`TILT_SPREAD_RAD`] about y and z.
    pub fn sample(seed: u64) -> Self {
        let rng = CounterRng::new(seed, stream_id("sensor_model/device"), 0);
        let mut draw_index = 0u32;
        let mut u = |range: [f64; 2]| {
            draw_index += 1;
            range[0] + (range[1] - range[0]) * rng.uniform(0, draw_index)
        };
        let reference = Self::reference();

        // Depth: NFOV unbinned pixels → normalised (1024² calibration, crop (192, 180)).
        let nfov = DepthMode::NfovUnbinned;
        let [dw, dh] = nfov.calibration_size_px();
        let [dcx, dcy] = nfov.crop_px();
        let depth_fx_px = u(shrink(DEPTH_FOCAL_RANGE_PX, DEPTH_FOCAL_ASPECT_SPREAD_PX));
        let depth_fy_px = depth_fx_px + u([-DEPTH_FOCAL_ASPECT_SPREAD_PX, DEPTH_FOCAL_ASPECT_SPREAD_PX]);
        let depth_cx_n = u(principal_range_n(DEPTH_CX_RANGE_PX, dw, dcx));
        let depth_cy_n = u(principal_range_n(DEPTH_CY_RANGE_PX, dh, dcy));
        let depth = NormalisedIntrinsics {
            cx: depth_cx_n,
            cy: depth_cy_n,
            fx: depth_fx_px / f64::from(dw),
            fy: depth_fy_px / f64::from(dh),
            ..reference.depth
        };

        // Colour: 720p pixels → normalised (1280×960 calibration), inside the 1080p ranges too.
        let (r720, r1080) = (ColorResolution::R720p, ColorResolution::R1080p);
        let [cw, ch] = r720.calibration_size_px();
        let [cw2, ch2] = r1080.calibration_size_px();
        let focal_n =
            intersect(focal_range_n(COLOR_720P_FOCAL_RANGE_PX, cw), focal_range_n(COLOR_1080P_FOCAL_RANGE_PX, cw2));
        let color_fx_px = u(shrink(focal_n.map(|f| f * f64::from(cw)), COLOR_FOCAL_ASPECT_SPREAD_PX));
        let color_fy_px = color_fx_px + u([-COLOR_FOCAL_ASPECT_SPREAD_PX, COLOR_FOCAL_ASPECT_SPREAD_PX]);
        let color_cx_n = u(intersect(
            principal_range_n(COLOR_720P_CX_RANGE_PX, cw, r720.crop_px()[0]),
            principal_range_n(COLOR_1080P_CX_RANGE_PX, cw2, r1080.crop_px()[0]),
        ));
        let color_cy_n = u(intersect(
            principal_range_n(COLOR_720P_CY_RANGE_PX, ch, r720.crop_px()[1]),
            principal_range_n(COLOR_1080P_CY_RANGE_PX, ch2, r1080.crop_px()[1]),
        ));
        let color = NormalisedIntrinsics {
            cx: color_cx_n,
            cy: color_cy_n,
            fx: color_fx_px / f64::from(cw),
            fy: color_fy_px / f64::from(ch),
            ..reference.color
        };

        // Extrinsics.
        let t = COLOR_FROM_DEPTH_TRANSLATION_M.map(|v| v + u([-TRANSLATION_SPREAD_M, TRANSLATION_SPREAD_M]));
        let roll = u(ROTATION_X_RANGE_RAD);
        let pitch = u([-TILT_SPREAD_RAD, TILT_SPREAD_RAD]);
        let yaw = u([-TILT_SPREAD_RAD, TILT_SPREAD_RAD]);
        // nalgebra's Euler order: R = R_z(yaw)·R_y(pitch)·R_x(roll), the x rotation first.
        let color_from_depth = Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        );

        // Distortion: redraw (on fresh counter indices) until both lenses are monotonic.
        let (depth, color) = (1..=DISTORTION_ATTEMPTS)
            .map(|attempt| {
                (perturb_distortion(&depth, &rng, attempt, 0), perturb_distortion(&color, &rng, attempt, 16))
            })
            .find(|(d, c)| {
                is_monotonic_within_max_radius(&nfov_lens(d)) && is_monotonic_within_max_radius(&color_720p_lens(c))
            })
            .unwrap_or((depth, color));
        Self { depth, color, color_from_depth }
    }

    /// The calibration of this device in depth mode `mode` with colour at `color_resolution`, by the SDK's
    /// crop-and-scale rule; the range is the mode's (0 and 0 for the passive-IR mode).
    pub fn for_modes(&self, mode: DepthMode, color_resolution: ColorResolution) -> DeviceCalibration {
        let depth_lens = self.depth.to_lens(mode.calibration_size_px(), mode.crop_px(), mode.resolution_px());
        let color_lens = self.color.to_lens(
            color_resolution.calibration_size_px(),
            color_resolution.crop_px(),
            color_resolution.resolution_px(),
        );
        let [min_range_m, max_range_m] = mode.operating_range_m().unwrap_or([0.0, 0.0]);
        DeviceCalibration {
            depth_mode: mode,
            depth_lens,
            color_resolution,
            color_lens,
            color_from_depth: self.color_from_depth,
            min_range_m,
            max_range_m,
            device_seed: None,
        }
    }
}

/// Whether `lens` maps the undistorted plane one-to-one inside its metric radius: along 16 directions and 256
/// radii up to `max_radius`, the distortion's Jacobian determinant stays positive and the distorted radius
/// grows with the undistorted one (a lens that folds over would make unprojection ambiguous).
pub fn is_monotonic_within_max_radius(lens: &RationalLens) -> bool {
    (0..MONOTONIC_CHECK_DIRECTIONS).all(|d| {
        let angle = std::f64::consts::TAU * d as f64 / MONOTONIC_CHECK_DIRECTIONS as f64;
        let (dx, dy) = (angle.cos(), angle.sin());
        let mut previous_radius = 0.0f64;
        (1..=MONOTONIC_CHECK_RADII).all(|i| {
            let r = lens.max_radius * i as f64 / MONOTONIC_CHECK_RADII as f64;
            let Some((xy, j)) = lens.distort_with_jacobian([r * dx, r * dy]) else {
                return false;
            };
            let radius = xy[0].hypot(xy[1]);
            let ok = j[0][0] * j[1][1] - j[0][1] * j[1][0] > 0.0 && radius > previous_radius;
            previous_radius = radius;
            ok
        })
    })
}

/// `intrinsics` with k1..k6 scaled by `1 ± DISTORTION_RELATIVE_SPREAD` and p1, p2 moved by ±`TANGENTIAL_SPREAD`,
/// from counter index `attempt`, draws `first_draw..first_draw + 8`.
fn perturb_distortion(
    intrinsics: &NormalisedIntrinsics,
    rng: &CounterRng,
    attempt: u64,
    first_draw: u32,
) -> NormalisedIntrinsics {
    let signed = |draw: u32| 2.0 * rng.uniform(attempt, first_draw + draw) - 1.0;
    let mut k = intrinsics.k;
    for (i, k_i) in k.iter_mut().enumerate() {
        *k_i *= 1.0 + DISTORTION_RELATIVE_SPREAD * signed(i as u32);
    }
    NormalisedIntrinsics {
        k,
        p1: intrinsics.p1 + TANGENTIAL_SPREAD * signed(6),
        p2: intrinsics.p2 + TANGENTIAL_SPREAD * signed(7),
        ..*intrinsics
    }
}

/// The NFOV-unbinned depth lens of normalised depth intrinsics.
fn nfov_lens(depth: &NormalisedIntrinsics) -> RationalLens {
    let m = DepthMode::NfovUnbinned;
    depth.to_lens(m.calibration_size_px(), m.crop_px(), m.resolution_px())
}

/// The 720p colour lens of normalised colour intrinsics.
fn color_720p_lens(color: &NormalisedIntrinsics) -> RationalLens {
    let r = ColorResolution::R720p;
    color.to_lens(r.calibration_size_px(), r.crop_px(), r.resolution_px())
}

/// The normalised range of a principal-point range `range_px` at a mode cropped by `crop_px` out of a
/// calibration image `calibration_px` wide (or high): the inverse of `c = c_n·W_cal − crop − 0.5`.
fn principal_range_n(range_px: [f64; 2], calibration_px: u32, crop_px: u32) -> [f64; 2] {
    range_px.map(|c| (c + f64::from(crop_px) + 0.5) / f64::from(calibration_px))
}

/// The normalised range of a focal-length range `range_px` for a calibration image `calibration_px` wide.
fn focal_range_n(range_px: [f64; 2], calibration_px: u32) -> [f64; 2] {
    range_px.map(|f| f / f64::from(calibration_px))
}

/// The overlap of two ranges (the first one's lower end twice when they do not overlap).
fn intersect(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let lo = a[0].max(b[0]);
    [lo, a[1].min(b[1]).max(lo)]
}

/// `range` shrunk by `margin` at both ends, so a value drawn in it stays in `range` after moving by ±`margin`.
fn shrink(range: [f64; 2], margin: f64) -> [f64; 2] {
    [range[0] + margin, (range[1] - margin).max(range[0] + margin)]
}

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

#[cfg(test)]
mod tests {
    use super::*;

    fn within(range: [f64; 2], v: f64) -> bool {
        v >= range[0] - 1e-9 && v <= range[1] + 1e-9
    }

    #[test]
    fn reference_is_the_reference_device_and_its_lenses_are_monotonic() {
        let reference = FactoryCalibration::reference().for_modes(DepthMode::NfovUnbinned, ColorResolution::R720p);
        assert_eq!(reference, DeviceCalibration::reference());
        // Bit for bit the derivation the reference device always had, so default outputs keep their bytes.
        use crate::reference::{COLOR_720P_CALIBRATION_SIZE_PX, COLOR_720P_CROP_PX, COLOR_720P_SIZE_PX};
        let old_color =
            REFERENCE_COLOR_INTRINSICS.to_lens(COLOR_720P_CALIBRATION_SIZE_PX, COLOR_720P_CROP_PX, COLOR_720P_SIZE_PX);
        assert_eq!(reference.color_lens, old_color);
        let old_depth = REFERENCE_DEPTH_INTRINSICS.to_lens([1024, 1024], [192, 180], [640, 576]);
        assert_eq!(reference.depth_lens, old_depth);
        let old_rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), COLOR_FROM_DEPTH_ROTATION_X_RAD);
        assert_eq!(reference.color_from_depth.rotation, old_rotation);
        assert_eq!(reference.color_from_depth.translation.vector, Vector3::from(COLOR_FROM_DEPTH_TRANSLATION_M));
        assert_eq!((reference.min_range_m, reference.max_range_m), (0.5, 3.86));
        assert!(is_monotonic_within_max_radius(&reference.depth_lens));
        assert!(is_monotonic_within_max_radius(&reference.color_lens));
        // A lens whose distortion turns back inside the radius is caught.
        let folding = RationalLens { k: [-0.5, 0.0, 0.0, 0.0, 0.0, 0.0], p1: 0.0, p2: 0.0, ..reference.depth_lens };
        assert!(!is_monotonic_within_max_radius(&folding));
    }

    #[test]
    fn sampled_devices_lie_in_the_real_devices_ranges() {
        let reference_fov =
            DeviceCalibration::reference().depth_lens.field_of_view_rad().expect("fov").map(f64::to_degrees);
        let mut fov_range = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        for seed in 0..200u64 {
            let cal = DeviceCalibration::sample(DepthMode::NfovUnbinned, ColorResolution::R720p, seed);
            cal.validate().expect("valid");
            let d = &cal.depth_lens;
            assert!(within(DEPTH_FOCAL_RANGE_PX, d.fx) && within(DEPTH_FOCAL_RANGE_PX, d.fy), "seed {seed}: {d:?}");
            assert!((d.fx - d.fy).abs() <= DEPTH_FOCAL_ASPECT_SPREAD_PX + 1e-9);
            assert!(within(DEPTH_CX_RANGE_PX, d.cx) && within(DEPTH_CY_RANGE_PX, d.cy), "seed {seed}: {d:?}");
            let c = &cal.color_lens;
            assert!(within(COLOR_720P_FOCAL_RANGE_PX, c.fx) && within(COLOR_720P_FOCAL_RANGE_PX, c.fy), "{c:?}");
            assert!(within(COLOR_720P_CX_RANGE_PX, c.cx) && within(COLOR_720P_CY_RANGE_PX, c.cy), "{c:?}");
            let c1080 = cal.clone().with_color_resolution(ColorResolution::R1080p).color_lens;
            assert!(within(COLOR_1080P_FOCAL_RANGE_PX, c1080.fx) && within(COLOR_1080P_FOCAL_RANGE_PX, c1080.fy));
            assert!(
                within(COLOR_1080P_CX_RANGE_PX, c1080.cx) && within(COLOR_1080P_CY_RANGE_PX, c1080.cy),
                "{c1080:?}"
            );
            for (lens, reference) in [(d, REFERENCE_DEPTH_INTRINSICS), (c, REFERENCE_COLOR_INTRINSICS)] {
                assert!(is_monotonic_within_max_radius(lens), "seed {seed}");
                for (k, k_ref) in lens.k.iter().zip(reference.k) {
                    assert!((k - k_ref).abs() <= DISTORTION_RELATIVE_SPREAD * k_ref.abs() + 1e-12);
                }
                assert!((lens.p1 - reference.p1).abs() <= TANGENTIAL_SPREAD + 1e-12);
                assert!((lens.p2 - reference.p2).abs() <= TANGENTIAL_SPREAD + 1e-12);
            }
            // The field of view stays the reference device's (73.1°×65.7° for the 640×576 crop) within 1.5°.
            let [h, v] = d.field_of_view_rad().expect("fov").map(f64::to_degrees);
            fov_range = [fov_range[0].min(h), fov_range[1].max(h), fov_range[2].min(v), fov_range[3].max(v)];
            assert!(
                (h - reference_fov[0]).abs() < 1.5 && (v - reference_fov[1]).abs() < 1.5,
                "seed {seed}: {h}° × {v}°"
            );
            let t = cal.color_from_depth.translation.vector;
            for (v, v_ref) in t.iter().zip(COLOR_FROM_DEPTH_TRANSLATION_M) {
                assert!((v - v_ref).abs() <= TRANSLATION_SPREAD_M + 1e-12, "seed {seed}: {t:?}");
            }
            let (roll, pitch, yaw) = cal.color_from_depth.rotation.euler_angles();
            assert!(within(ROTATION_X_RANGE_RAD, roll), "seed {seed}: roll {}°", roll.to_degrees());
            assert!(pitch.abs() <= TILT_SPREAD_RAD + 1e-9 && yaw.abs() <= TILT_SPREAD_RAD + 1e-9);
            // The depth axis still points down in the colour frame, 5–6° off the colour axis.
            let axis = cal.color_from_depth.rotation * Vector3::z();
            assert!(axis.y > 0.085 && axis.y < 0.106, "seed {seed}: {axis:?}");
        }
        println!(
            "NFOV FOV over 200 devices: {:.2}–{:.2}° × {:.2}–{:.2}° (reference {:.2}° × {:.2}°)",
            fov_range[0], fov_range[1], fov_range[2], fov_range[3], reference_fov[0], reference_fov[1]
        );
    }

    #[test]
    fn same_seed_same_device_and_seeds_differ() {
        let a = DeviceCalibration::sample(DepthMode::WfovBinned, ColorResolution::R1080p, 7);
        let b = DeviceCalibration::sample(DepthMode::WfovBinned, ColorResolution::R1080p, 7);
        assert_eq!(a, b);
        let c = DeviceCalibration::sample(DepthMode::WfovBinned, ColorResolution::R1080p, 8);
        assert_ne!(a.depth_lens.fx, c.depth_lens.fx);
        assert_ne!(a.color_lens.cx, c.color_lens.cx);
        assert_ne!(a.depth_lens.k, c.depth_lens.k);
        assert_ne!(a.color_from_depth, c.color_from_depth);
        assert_ne!(
            a,
            DeviceCalibration::reference_for_mode(DepthMode::WfovBinned).with_color_resolution(ColorResolution::R1080p)
        );
    }

    #[test]
    fn one_sampled_device_is_consistent_across_modes_and_resolutions() {
        let factory = FactoryCalibration::sample(11);
        for mode in DepthMode::ALL_WITH_PASSIVE_IR {
            let cal = factory.for_modes(mode, ColorResolution::R720p);
            cal.validate().expect("valid");
            // The same normalised focal length in every mode.
            let [w_cal, _] = mode.calibration_size_px();
            assert!((cal.depth_lens.fx / f64::from(w_cal) - factory.depth.fx).abs() < 1e-15);
            assert_eq!(cal.color_from_depth, factory.color_from_depth);
        }
        for r in ColorResolution::ALL {
            let direct = factory.for_modes(DepthMode::NfovUnbinned, r);
            let rebuilt = factory.for_modes(DepthMode::NfovUnbinned, ColorResolution::R720p).with_color_resolution(r);
            let (a, b) = (direct.color_lens, rebuilt.color_lens);
            assert_eq!((a.width, a.height), (b.width, b.height));
            assert!(
                (a.fx - b.fx).abs() < 1e-9 && (a.cx - b.cx).abs() < 1e-9 && (a.cy - b.cy).abs() < 1e-9,
                "{}",
                r.name()
            );
        }
    }
}
