//! The Brown–Conrady *rational* lens model of the Azure Kinect DK (OpenCV's `CALIB_RATIONAL_MODEL` order).
//!
//! Normalised image coordinates `(x, y) = (X/Z, Y/Z)` in the camera frame (OpenCV: x right, y down,
//! z forward) are distorted by
//!
//! ```text
//! r² = x² + y²
//! radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
//! x'' = x·radial + 2 p1 x y + p2 (r² + 2 x²)
//! y'' = y·radial + p1 (r² + 2 y²) + 2 p2 x y
//! u = fx·x'' + cx,   v = fy·y'' + cy
//! ```
//!
//! Pixel `(0, 0)` is the *centre* of the top-left pixel, so pixel `(i, j)` is at `u = i, v = j` and the image
//! covers `u ∈ [−0.5, width − 0.5)`, `v ∈ [−0.5, height − 0.5)`.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Newton iterations allowed in [`RationalLens::unproject`].
const MAX_UNPROJECT_ITERATIONS: usize = 40;
/// Convergence tolerance of [`RationalLens::unproject`] on the distorted normalised coordinates
/// (1e-12 ≈ 5e-10 px at fx ≈ 500).
const UNPROJECT_TOLERANCE: f64 = 1e-12;
/// Residual accepted as converged when the iteration budget runs out (≈ 5e-7 px at fx ≈ 500).
const UNPROJECT_ACCEPT: f64 = 1e-9;

/// A camera's intrinsics under the rational distortion model, for one image size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RationalLens {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel-centre convention).
    pub cx: f64,
    /// Principal point y, pixels (pixel-centre convention).
    pub cy: f64,
    /// Radial coefficients `[k1, k2, k3, k4, k5, k6]` (k1..k3 numerator, k4..k6 denominator).
    pub k: [f64; 6],
    /// First tangential coefficient (OpenCV `p1`).
    pub p1: f64,
    /// Second tangential coefficient (OpenCV `p2`).
    pub p2: f64,
    /// Largest undistorted normalised radius `sqrt(x² + y²)` for which the model is valid (the SDK's
    /// "metric radius": 1.74 for the depth camera).
    pub max_radius: f64,
}

impl RationalLens {
    /// A pinhole lens (all distortion coefficients zero) of the given size and intrinsics.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64, max_radius: f64) -> Self {
        Self { width, height, fx, fy, cx, cy, k: [0.0; 6], p1: 0.0, p2: 0.0, max_radius }
    }

    /// Number of pixels, `width · height`.
    pub fn num_pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The radial factor and its derivative with respect to `r²`, or `None` where the denominator vanishes.
    fn radial_and_derivative(&self, r2: f64) -> Option<(f64, f64)> {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        if !(den.abs() > 1e-12) {
            return None;
        }
        let dnum = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
        let dden = k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6);
        Some((num / den, (dnum * den - num * dden) / (den * den)))
    }

    /// Distorts undistorted normalised coordinates `[x, y]` into distorted normalised coordinates
    /// `[x'', y'']`; `None` where the rational denominator vanishes.
    pub fn distort(&self, xy: [f64; 2]) -> Option<[f64; 2]> {
        let [x, y] = xy;
        let r2 = x * x + y * y;
        let (radial, _) = self.radial_and_derivative(r2)?;
        Some([
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        ])
    }

    /// [`Self::distort`] and its analytic 2×2 Jacobian `[[∂x''/∂x, ∂x''/∂y], [∂y''/∂x, ∂y''/∂y]]`.
    pub fn distort_with_jacobian(&self, xy: [f64; 2]) -> Option<([f64; 2], [[f64; 2]; 2])> {
        let [x, y] = xy;
        let (p1, p2) = (self.p1, self.p2);
        let r2 = x * x + y * y;
        let (radial, d_radial) = self.radial_and_derivative(r2)?;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let dxd_dx = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x;
        let dxd_dy = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y;
        let dyd_dx = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y;
        let dyd_dy = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x;
        Some(([xd, yd], [[dxd_dx, dxd_dy], [dyd_dx, dyd_dy]]))
    }

    /// Projects a point in the camera frame (metres) to pixel coordinates `[u, v]`.
    ///
    /// `None` behind or on the camera plane (`z ≤ 0`), beyond [`Self::max_radius`], or for non-finite input.
    /// The result may lie outside the image; see [`Self::contains_pixel`].
    pub fn project(&self, p_in_cam: [f64; 3]) -> Option<[f64; 2]> {
        let [px, py, pz] = p_in_cam;
        if !(pz > 0.0) || !px.is_finite() || !py.is_finite() || !pz.is_finite() {
            return None;
        }
        let xy = [px / pz, py / pz];
        if xy[0] * xy[0] + xy[1] * xy[1] > self.max_radius * self.max_radius {
            return None;
        }
        let [xd, yd] = self.distort(xy)?;
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// Whether pixel coordinates `[u, v]` lie inside the image (`u ∈ [−0.5, width − 0.5)`, same for v).
    pub fn contains_pixel(&self, uv: [f64; 2]) -> bool {
        uv[0] >= -0.5 && uv[0] < self.width as f64 - 0.5 && uv[1] >= -0.5 && uv[1] < self.height as f64 - 0.5
    }

    /// Undistorted normalised coordinates `[x/z, y/z]` of pixel `(u, v)`.
    ///
    /// Solves `distort(x, y) = ((u − cx)/fx, (v − cy)/fy)` by Newton / Gauss–Newton iteration with the analytic
    /// Jacobian (step-halving when a step does not reduce the residual). `None` when it does not converge, or the
    /// solution lies beyond [`Self::max_radius`].
    pub fn unproject(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        if !(self.fx.abs() > 0.0) || !(self.fy.abs() > 0.0) || !u.is_finite() || !v.is_finite() {
            return None;
        }
        let target = [(u - self.cx) / self.fx, (v - self.cy) / self.fy];
        let mut xy = target;
        let residual_of = |xy: [f64; 2]| -> Option<([f64; 2], f64)> {
            let d = self.distort(xy)?;
            let e = [d[0] - target[0], d[1] - target[1]];
            Some((e, e[0].hypot(e[1])))
        };
        let (mut err, mut err_norm) = residual_of(xy)?;
        for _ in 0..MAX_UNPROJECT_ITERATIONS {
            if err_norm < UNPROJECT_TOLERANCE {
                break;
            }
            let (_, j) = self.distort_with_jacobian(xy)?;
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if !(det.abs() > 1e-15) {
                return None;
            }
            let step = [(j[1][1] * err[0] - j[0][1] * err[1]) / det, (-j[1][0] * err[0] + j[0][0] * err[1]) / det];
            let mut scale = 1.0;
            let mut improved = false;
            for _ in 0..20 {
                let cand = [xy[0] - scale * step[0], xy[1] - scale * step[1]];
                if let Some((e, n)) = residual_of(cand) {
                    if n < err_norm {
                        xy = cand;
                        err = e;
                        err_norm = n;
                        improved = true;
                        break;
                    }
                }
                scale *= 0.5;
            }
            if !improved {
                break;
            }
        }
        let converged = err_norm < UNPROJECT_ACCEPT;
        let inside = xy[0] * xy[0] + xy[1] * xy[1] <= self.max_radius * self.max_radius;
        (converged && inside).then_some(xy)
    }

    /// Undistorted normalised coordinates of pixel `(u, v)` and the 2×2 Jacobian `∂(x, y)/∂(u, v)` there, for
    /// cheap sub-pixel ray directions (`xy(u + du, v + dv) ≈ xy + J·[du, dv]`).
    pub fn unproject_with_jacobian(&self, u: f64, v: f64) -> Option<([f64; 2], [[f64; 2]; 2])> {
        let xy = self.unproject(u, v)?;
        Some((xy, self.unprojection_jacobian(xy)?))
    }

    /// The 2×2 Jacobian `∂(x, y)/∂(u, v)` of the unprojection at undistorted normalised coordinates `xy` (those
    /// [`Self::unproject`] gave for the pixel): [`Self::unproject_with_jacobian`] for a known `xy`.
    pub fn unprojection_jacobian(&self, xy: [f64; 2]) -> Option<[[f64; 2]; 2]> {
        let (_, j) = self.distort_with_jacobian(xy)?;
        // ∂(x'',y'')/∂(x,y) = j; ∂(x'',y'')/∂(u,v) = diag(1/fx, 1/fy); so ∂(x,y)/∂(u,v) = j⁻¹·diag(1/fx, 1/fy).
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if !(det.abs() > 1e-15) {
            return None;
        }
        let inv = [[j[1][1] / det, -j[0][1] / det], [-j[1][0] / det, j[0][0] / det]];
        Some([[inv[0][0] / self.fx, inv[0][1] / self.fy], [inv[1][0] / self.fx, inv[1][1] / self.fy]])
    }

    /// Checks the parameters: non-zero size, positive finite focal lengths, finite coefficients, positive
    /// `max_radius`. The error is the reason, for the caller to name the lens in.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("image size {}x{} is empty", self.width, self.height));
        }
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return Err(format!("focal lengths fx={} fy={} must be positive and finite", self.fx, self.fy));
        }
        let coefficients = [self.cx, self.cy, self.p1, self.p2];
        if coefficients.iter().chain(&self.k).any(|c| !c.is_finite()) {
            return Err("principal point and distortion coefficients must be finite".into());
        }
        if self.max_radius.is_nan() || self.max_radius <= 0.0 {
            return Err(format!("max_radius {} must be positive", self.max_radius));
        }
        Ok(())
    }

    /// The unit ray direction (camera frame) through pixel `(u, v)`, or `None` as for [`Self::unproject`].
    pub fn unproject_ray(&self, u: f64, v: f64) -> Option<DVec3> {
        let [x, y] = self.unproject(u, v)?;
        Some(DVec3::new(x, y, 1.0).normalize())
    }

    /// Horizontal and vertical field of view in radians, edge to edge of the image through the principal
    /// point's row and column (`None` where an edge cannot be unprojected).
    pub fn field_of_view_rad(&self) -> Option<[f64; 2]> {
        let left = self.unproject(-0.5, self.cy)?;
        let right = self.unproject(self.width as f64 - 0.5, self.cy)?;
        let top = self.unproject(self.cx, -0.5)?;
        let bottom = self.unproject(self.cx, self.height as f64 - 0.5)?;
        let angle = |a: [f64; 2], b: [f64; 2]| {
            let da = [a[0], a[1], 1.0];
            let db = [b[0], b[1], 1.0];
            let dot = da[0] * db[0] + da[1] * db[1] + da[2] * db[2];
            let na = (da[0] * da[0] + da[1] * da[1] + 1.0).sqrt();
            let nb = (db[0] * db[0] + db[1] * db[1] + 1.0).sqrt();
            (dot / (na * nb)).clamp(-1.0, 1.0).acos()
        };
        Some([angle(left, right), angle(top, bottom)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_lens() -> RationalLens {
        RationalLens {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 51.0,
            cx: 32.3,
            cy: 23.9,
            k: [3.13, 2.32, 0.13, 3.46, 3.35, 0.66],
            p1: 1e-4,
            p2: -2e-4,
            max_radius: 1.74,
        }
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let lens = test_lens();
        for &xy in &[[0.1, -0.2], [0.7, 0.4], [-0.9, 0.8]] {
            let (_, j) = lens.distort_with_jacobian(xy).expect("finite");
            let h = 1e-7;
            for c in 0..2 {
                let mut a = xy;
                let mut b = xy;
                a[c] += h;
                b[c] -= h;
                let da = lens.distort(a).expect("finite");
                let db = lens.distort(b).expect("finite");
                for r in 0..2 {
                    let fd = (da[r] - db[r]) / (2.0 * h);
                    assert!((fd - j[r][c]).abs() < 1e-6, "J[{r}][{c}] {} vs {fd}", j[r][c]);
                }
            }
        }
    }

    #[test]
    fn project_rejects_points_behind_and_beyond_max_radius() {
        let lens = test_lens();
        assert!(lens.project([0.0, 0.0, -1.0]).is_none());
        assert!(lens.project([0.0, 0.0, 0.0]).is_none());
        assert!(lens.project([2.0, 0.0, 1.0]).is_none());
        assert!(lens.project([f64::NAN, 0.0, 1.0]).is_none());
        assert!(lens.unproject(f64::NAN, 0.0).is_none());
        assert!(lens.unproject(-5000.0, 0.0).is_none());
    }

    #[test]
    fn unproject_with_jacobian_predicts_neighbouring_pixels() {
        let lens = test_lens();
        let (xy, j) = lens.unproject_with_jacobian(10.0, 7.0).expect("inside");
        let xy2 = lens.unproject(10.25, 6.75).expect("inside");
        let pred = [xy[0] + j[0][0] * 0.25 - j[0][1] * 0.25, xy[1] + j[1][0] * 0.25 - j[1][1] * 0.25];
        assert!((pred[0] - xy2[0]).abs() < 1e-4 && (pred[1] - xy2[1]).abs() < 1e-4);
    }

    /// An Azure Kinect NFOV-unbinned-like depth lens.
    fn kinect_depth_lens() -> RationalLens {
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
                let uv = lens.project([xy[0], xy[1], 1.0]).expect("projects");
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
        let pinhole = RationalLens::pinhole(640, 576, 504.5, 504.5, 319.5, 287.5, f64::INFINITY);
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
    fn validate_rejects_bad_lenses() {
        let mut lens = kinect_depth_lens();
        assert!(lens.validate().is_ok());
        lens.fx = 0.0;
        assert!(lens.validate().is_err());
        let mut lens = kinect_depth_lens();
        lens.width = 0;
        assert!(lens.validate().is_err());
        let mut lens = kinect_depth_lens();
        lens.k[2] = f64::NAN;
        assert!(lens.validate().is_err());
    }
}
