//! What one ray of a depth pixel returns, the record every renderer stage passes on: the surface it met
//! ([`SurfacePoint`], for the multipath estimate), its return ([`SubSample`], for the ToF model) and a pixel's
//! primary-ray result ([`Primary`]).

use glam::Vec3;

/// Where a ToF ray met a surface and how that surface faces the camera: what the multipath estimate needs of
/// each hit. Vectors have `base`'s orientation, positions are `range·direction` from the camera centre (the
/// geometry is rotation-invariant, so no camera frame is needed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Unit direction of the ray in `base` (zero where unknown; not NaN, so returns compare equal).
    pub direction: Vec3,
    /// Unit normal of the surface hit, in `base`, facing the camera (zero for a miss).
    pub normal: Vec3,
    /// 850 nm reflectance of the surface hit (0 for a miss).
    pub reflectance: f32,
}

impl SurfacePoint {
    /// No ray known.
    pub const NONE: SurfacePoint = SurfacePoint { direction: Vec3::ZERO, normal: Vec3::ZERO, reflectance: 0.0 };

    /// Whether the ray direction is known (a unit vector, not [`Self::NONE`]'s zero).
    #[inline]
    pub fn has_direction(&self) -> bool {
        self.direction.length_squared() > 0.5
    }
}

/// One sub-sample of a pixel: what a single ray returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SubSample {
    /// Range along the ray, metres; `f32::INFINITY` when the ray hit nothing.
    pub range_m: f32,
    /// Returned signal `S` (0 for a miss).
    pub signal: f32,
    /// Collected ambient `B` in the units of `S` (0 for a miss).
    pub ambient_signal: f32,
    /// The ray and the surface it met, for the multipath estimate ([`SurfacePoint::NONE`] where unknown).
    pub surface: SurfacePoint,
}

impl SubSample {
    /// A ray that hit nothing.
    pub const MISS: SubSample =
        SubSample { range_m: f32::INFINITY, signal: 0.0, ambient_signal: 0.0, surface: SurfacePoint::NONE };

    /// A return of `signal` from range `range_m` (metres) with ambient `ambient_signal` and no surface record
    /// (a mixed or indirect return).
    pub const fn at_range(range_m: f32, signal: f32, ambient_signal: f32) -> Self {
        SubSample { range_m, signal, ambient_signal, surface: SurfacePoint::NONE }
    }
}

/// Primary-ray result of one depth pixel.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Primary {
    /// What the pixel-centre ray returned (`NaN` range when the pixel is not lit).
    pub sample: SubSample,
    /// z in metres (`INFINITY` for a miss, `NaN` when unlit).
    pub z_m: f32,
    /// Cosine between the pixel-centre ray and the optical axis.
    pub cos_axis: f32,
    /// Triangle hit by the pixel-centre ray (`u32::MAX` for a miss or an unlit pixel): the ground-truth label.
    pub triangle: u32,
}

impl Primary {
    /// A pixel outside the illumination mask or the lens's valid radius.
    pub const UNLIT: Primary =
        Primary { sample: SubSample::at_range(f32::NAN, 0.0, 0.0), z_m: f32::NAN, cos_axis: 1.0, triangle: u32::MAX };

    /// The primary of a lit pixel whose centre ray `dir_cam` (camera frame, unit) returned `sample` from
    /// `triangle`.
    #[inline]
    pub fn lit(sample: SubSample, triangle: u32, dir_cam: Vec3) -> Self {
        Primary { sample, z_m: sample.range_m * dir_cam.z, cos_axis: dir_cam.z, triangle }
    }
}
