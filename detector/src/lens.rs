//! The Brown–Conrady rational lens model (OpenCV's `CALIB_RATIONAL_MODEL`, the Azure Kinect's calibration model).

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::error::DetectorError;

/// Newton steps allowed in [`RationalLens::unproject`].
const UNPROJECT_MAX_ITERATIONS: usize = 50;
/// Convergence threshold on the distorted normalised coordinates (about 1e-9 px at f ≈ 500 px).
const UNPROJECT_TOLERANCE: f64 = 1e-12;

/// A pinhole camera with rational radial and tangential distortion, coefficients in OpenCV order.
///
/// With normalised undistorted coordinates `(x, y) = (X/Z, Y/Z)` and `r² = x² + y²`:
/// `radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)`,
/// `x'' = x·radial + 2 p1 x y + p2 (r² + 2x²)`, `y'' = y·radial + p1 (r² + 2y²) + 2 p2 x y`,
/// `u = fx x'' + cx`, `v = fy y'' + cy`.
///
/// Pixel coordinates: `(0, 0)` is the centre of the top-left pixel, so pixel `(i, j)` has `u = i`, `v = j`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RationalLens {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal focal length in pixels.
    pub fx: f64,
    /// Vertical focal length in pixels.
    pub fy: f64,
    /// Principal point, horizontal, in pixels.
    pub cx: f64,
    /// Principal point, vertical, in pixels.
    pub cy: f64,
    /// Radial coefficients `[k1, k2, k3, k4, k5, k6]` (k1–k3 numerator, k4–k6 denominator).
    pub k: [f64; 6],
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radius of the normalised undistorted coordinates beyond which the model is invalid
    /// (1.74 for the Azure Kinect depth camera).
    pub max_radius: f64,
}

impl RationalLens {
    /// A distortion-free pinhole lens (`k = 0`, `p = 0`) with an unlimited valid radius.
    #[must_use]
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { width, height, fx, fy, cx, cy, k: [0.0; 6], p1: 0.0, p2: 0.0, max_radius: f64::INFINITY }
    }

    /// Checks the parameters: non-zero size, positive finite focal lengths, finite coefficients,
    /// positive `max_radius`. `lens` names the lens in the error.
    pub fn validate(&self, lens: &'static str) -> Result<(), DetectorError> {
        let fail = |reason: String| Err(DetectorError::InvalidLens { lens, reason });
        if self.width == 0 || self.height == 0 {
            return fail(format!("image size {}x{} is empty", self.width, self.height));
        }
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return fail(format!("focal lengths fx={} fy={} must be positive and finite", self.fx, self.fy));
        }
        let coefficients = [self.cx, self.cy, self.p1, self.p2];
        if coefficients.iter().chain(&self.k).any(|c| !c.is_finite()) {
            return fail("principal point and distortion coefficients must be finite".into());
        }
        if self.max_radius.is_nan() || self.max_radius <= 0.0 {
            return fail(format!("max_radius {} must be positive", self.max_radius));
        }
        Ok(())
    }

    /// Whether the pixel coordinates fall on the image (pixel centres at integers, edges at -0.5).
    pub fn contains(&self, u: f64, v: f64) -> bool {
        u >= -0.5 && v >= -0.5 && u < f64::from(self.width) - 0.5 && v < f64::from(self.height) - 0.5
    }

    /// Projects a point in the camera frame (OpenCV: x right, y down, z forward, metres) to pixel `[u, v]`.
    ///
    /// `None` when the point is not in front of the camera (`z <= 0`) or lies beyond `max_radius`.
    /// The result may fall outside the image; check with [`RationalLens::contains`].
    pub fn project(&self, p_in_cam: DVec3) -> Option<[f64; 2]> {
        if p_in_cam.z.is_nan() || p_in_cam.z <= 0.0 {
            return None;
        }
        let xy = [p_in_cam.x / p_in_cam.z, p_in_cam.y / p_in_cam.z];
        let r = xy[0].hypot(xy[1]);
        if r.is_nan() || r > self.max_radius {
            return None;
        }
        let d = self.distort(xy);
        Some([self.fx * d[0] + self.cx, self.fy * d[1] + self.cy])
    }

    /// Applies the distortion to normalised undistorted coordinates `[x, y]`, giving `[x'', y'']`.
    pub fn distort(&self, xy: [f64; 2]) -> [f64; 2] {
        self.distort_with_jacobian(xy).0
    }

    /// The distortion and its Jacobian `[[dx''/dx, dx''/dy], [dy''/dx, dy''/dy]]`.
    fn distort_with_jacobian(&self, [x, y]: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let (p1, p2) = (self.p1, self.p2);
        let r2 = x * x + y * y;
        let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        let dnum = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
        let dden = k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6);
        let radial = num / den;
        // d(radial)/d(r²).
        let dradial = (dnum * den - num * dden) / (den * den);
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let cross = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
        let jacobian = [
            [radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x, cross],
            [cross, radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x],
        ];
        ([xd, yd], jacobian)
    }

    /// The normalised undistorted coordinates `[x/z, y/z]` of the ray through pixel `(u, v)`.
    ///
    /// Inverts [`RationalLens::distort`] by damped Newton iteration with the analytic Jacobian.
    /// `None` when the iteration does not converge, the Jacobian is singular, or the solution lies
    /// beyond `max_radius` (where the model is invalid and folds back on itself).
    pub fn unproject(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        let target = [(u - self.cx) / self.fx, (v - self.cy) / self.fy];
        if !(target[0].is_finite() && target[1].is_finite()) {
            return None;
        }
        let residual = |xy: [f64; 2]| {
            let d = self.distort(xy);
            [d[0] - target[0], d[1] - target[1]]
        };
        let norm = |r: [f64; 2]| r[0].hypot(r[1]);
        let mut xy = target;
        for _ in 0..UNPROJECT_MAX_ITERATIONS {
            let (d, j) = self.distort_with_jacobian(xy);
            let r = [d[0] - target[0], d[1] - target[1]];
            let r_norm = norm(r);
            if !r_norm.is_finite() {
                return None;
            }
            if r_norm < UNPROJECT_TOLERANCE {
                return (xy[0].hypot(xy[1]) <= self.max_radius).then_some(xy);
            }
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det.is_nan() || det.abs() <= 1e-12 {
                return None;
            }
            let step = [(j[1][1] * r[0] - j[0][1] * r[1]) / det, (j[0][0] * r[1] - j[1][0] * r[0]) / det];
            // Backtrack so that the residual decreases: far from the centre the full step can overshoot.
            let mut scale = 1.0;
            loop {
                let trial = [xy[0] - scale * step[0], xy[1] - scale * step[1]];
                if norm(residual(trial)) < r_norm || scale < 1e-4 {
                    xy = trial;
                    break;
                }
                scale *= 0.5;
            }
        }
        None
    }

    /// The unit ray direction (camera frame) through pixel `(u, v)`, or `None` as for [`RationalLens::unproject`].
    pub fn unproject_ray(&self, u: f64, v: f64) -> Option<DVec3> {
        let [x, y] = self.unproject(u, v)?;
        Some(DVec3::new(x, y, 1.0).normalize())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An Azure Kinect NFOV-unbinned-like depth lens.
    pub(crate) fn kinect_depth_lens() -> RationalLens {
        RationalLens {
            width: 640,
            height: 576,
            fx: 504.5,
            fy: 504.5,
            cx: 321.7,
            cy: 337.6,
            k: [3.13, 2.32, 0.13, 3.46, 3.35, 0.66],
            p1: 1e-4,
            p2: 1e-4,
            max_radius: 1.74,
        }
    }

    #[test]
    fn round_trip_over_whole_image() {
        let lens = kinect_depth_lens();
        let mut worst_px: f64 = 0.0;
        for j in 0..lens.height {
            for i in 0..lens.width {
                let (u, v) = (f64::from(i), f64::from(j));
                let xy = lens.unproject(u, v).unwrap_or_else(|| panic!("pixel ({i}, {j}) did not unproject"));
                let uv = lens.project(DVec3::new(xy[0], xy[1], 1.0)).expect("projects");
                worst_px = worst_px.max((uv[0] - u).hypot(uv[1] - v));
            }
        }
        assert!(worst_px < 1e-6, "worst round-trip error {worst_px} px");
    }

    #[test]
    fn field_of_view_with_distortion() {
        let lens = kinect_depth_lens();
        let angle_deg = |a: DVec3, b: DVec3| a.angle_between(b).to_degrees();
        let ray = |u: f64, v: f64| lens.unproject_ray(u, v).expect("edge ray");
        let right = f64::from(lens.width) - 0.5;
        let bottom = f64::from(lens.height) - 0.5;
        let horizontal = angle_deg(ray(-0.5, lens.cy), ray(right, lens.cy));
        let vertical = angle_deg(ray(lens.cx, -0.5), ray(lens.cx, bottom));
        // These coefficients give about 73.1° × 65.7°.
        assert!((horizontal - 75.0).abs() < 2.5, "horizontal FOV {horizontal}°");
        assert!((vertical - 65.0).abs() < 2.5, "vertical FOV {vertical}°");
        // The pinhole model alone would give about 64.8° horizontally.
        let pinhole = RationalLens::pinhole(640, 576, 504.5, 504.5, 319.5, 287.5);
        let pin_h = angle_deg(
            pinhole.unproject_ray(-0.5, 287.5).expect("ray"),
            pinhole.unproject_ray(639.5, 287.5).expect("ray"),
        );
        assert!((pin_h - 64.8).abs() < 0.1, "pinhole FOV {pin_h}°");
        // Corner rays stay inside the valid radius.
        assert!(lens.unproject(-0.5, -0.5).is_some());
        assert!(lens.unproject(right, bottom).is_some());
    }

    #[test]
    fn project_rejects_behind_and_out_of_radius() {
        let lens = kinect_depth_lens();
        assert!(lens.project(DVec3::new(0.0, 0.0, -1.0)).is_none());
        assert!(lens.project(DVec3::new(0.0, 0.0, 0.0)).is_none());
        assert!(lens.project(DVec3::new(2.0, 0.0, 1.0)).is_none());
        assert!(lens.unproject(-5000.0, 0.0).is_none());
        assert!(lens.unproject(f64::NAN, 0.0).is_none());
    }

    #[test]
    fn validate_rejects_bad_lenses() {
        let mut lens = kinect_depth_lens();
        assert!(lens.validate("depth_lens").is_ok());
        lens.fx = 0.0;
        assert!(lens.validate("depth_lens").is_err());
        let mut lens = kinect_depth_lens();
        lens.width = 0;
        assert!(lens.validate("depth_lens").is_err());
        let mut lens = kinect_depth_lens();
        lens.k[2] = f64::NAN;
        assert!(lens.validate("depth_lens").is_err());
    }
}
