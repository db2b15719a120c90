//! Depth-to-colour registration: where the point of a depth pixel lands in the colour image.
//!
//! The back-projection of the robot stack reads each valid depth pixel's colour at this pixel, and the
//! simulator renders colour only there when nothing else looks at the image, so both must compute it with the
//! same arithmetic: this one function.

use glam::DVec3;
use nalgebra::{Isometry3, Point3};

use crate::lens::RationalLens;

/// A valid depth pixel's point and the colour pixel it is registered to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegisteredPoint {
    /// The point in the depth camera frame, metres.
    pub p_in_depth_m: DVec3,
    /// The colour pixel holding its projection, row-major index into the colour image.
    pub color_pixel: usize,
    /// Its depth along the colour camera's axis, metres.
    pub z_in_color_m: f64,
}

/// Registers one depth pixel: `xy_in_depth` is its normalised ray `[x/z, y/z]` (as tabled, `f32`; NaN where the
/// lens cannot unproject), `depth_mm` its z in mm (0: invalid). The point goes through `color_from_depth` into
/// `color_lens`, and the pixel holding its projection is the rounded one (pixel centres are at integers).
/// `None` for an invalid pixel and for a point outside the colour image.
pub fn register_depth_pixel(
    xy_in_depth: [f32; 2],
    depth_mm: u16,
    color_from_depth: &Isometry3<f64>,
    color_lens: &RationalLens,
) -> Option<RegisteredPoint> {
    let [x, y] = xy_in_depth;
    if depth_mm == 0 || !x.is_finite() {
        return None;
    }
    let z_m = f64::from(depth_mm) / 1000.0;
    let p_in_depth_m = DVec3::new(f64::from(x) * z_m, f64::from(y) * z_m, z_m);
    let q = color_from_depth * Point3::new(p_in_depth_m.x, p_in_depth_m.y, p_in_depth_m.z);
    let [u, v] = color_lens.project([q.x, q.y, q.z])?;
    let (i, j) = (u.round() as i64, v.round() as i64);
    let (cw, ch) = (i64::from(color_lens.width), i64::from(color_lens.height));
    if !(0..cw).contains(&i) || !(0..ch).contains(&j) {
        return None;
    }
    Some(RegisteredPoint { p_in_depth_m, color_pixel: (j * cw + i) as usize, z_in_color_m: q.z })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    #[test]
    fn the_axis_point_lands_on_the_centre_pixel_and_the_rest_refuse() {
        let lens = RationalLens::pinhole(5, 3, 100.0, 100.0, 2.0, 1.0, 10.0);
        let identity = Isometry3::identity();
        let r = register_depth_pixel([0.0, 0.0], 1500, &identity, &lens).expect("on axis");
        assert_eq!((r.color_pixel, r.z_in_color_m, r.p_in_depth_m), (5 + 2, 1.5, DVec3::new(0.0, 0.0, 1.5)));
        // One pixel right of centre: x/z = 1/f.
        assert_eq!(register_depth_pixel([0.01, 0.0], 1500, &identity, &lens).map(|r| r.color_pixel), Some(8));
        assert_eq!(register_depth_pixel([0.0, 0.0], 0, &identity, &lens), None, "invalid depth");
        assert_eq!(register_depth_pixel([f32::NAN; 2], 1500, &identity, &lens), None, "no ray");
        assert_eq!(register_depth_pixel([0.5, 0.0], 1500, &identity, &lens), None, "outside the image");
        let behind = Isometry3::from_parts(Translation3::new(0.0, 0.0, -2.0), nalgebra::UnitQuaternion::identity());
        assert_eq!(register_depth_pixel([0.0, 0.0], 1500, &behind, &lens), None, "behind the colour camera");
    }
}
