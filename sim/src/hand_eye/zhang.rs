//! Camera calibration from views of a planar board: Zhang's method (Z. Zhang, "A flexible new technique for
//! camera calibration", IEEE TPAMI 22(11), 2000).
//!
//! 1. One homography per view (normalised DLT, Hartley 1997) from the board plane (z = 0, metres) to the
//!    detected corners (pixels).
//! 2. Closed-form intrinsics from ≥ 3 homographies: each gives two linear constraints `h₁ᵀBh₂ = 0`,
//!    `h₁ᵀBh₁ = h₂ᵀBh₂` on the symmetric `B = K⁻ᵀK⁻¹` (Zhang's appendix B), solved by SVD on
//!    image coordinates scaled to about ±1 for conditioning.
//! 3. Per-view pose from `K⁻¹H = λ[r₁ r₂ t]`, `r₃ = r₁ × r₂`, projected onto SO(3) by SVD.
//! 4. Linear least squares for the radial k1, k2 (Zhang's §3.3).
//! 5. Levenberg–Marquardt on the reprojection error over the intrinsics, the distortion and every view's
//!    pose (rotation updated on the left, `R ← exp(δω)·R`), with central-difference Jacobians.
//!
//! The lens model is a *subset* of the sensor's rational model (`sensor_model::lens`): zero skew, radial
//! k1, k2 (optionally k3) in the numerator only (k4 = k5 = k6 = 0) and optionally the tangential p1, p2
//! ([`DistortionModel`]). The Azure Kinect's colour lens is rational; over the part of the image a board
//! covers, the polynomial subset reproduces it to a small fraction of a pixel.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use sensor_model::RationalLens;

use super::error::HandEyeError;

/// Views needed for Zhang's closed form without extra constraints.
pub const MIN_VIEWS: usize = 3;
/// Largest normalised radius the estimated lens accepts in [`RationalLens::project`].
const ESTIMATED_MAX_RADIUS: f64 = 2.0;

/// Which distortion coefficients the refinement estimates (the others stay 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistortionModel {
    /// Radial k1, k2.
    K1K2,
    /// Radial k1, k2 and tangential p1, p2.
    K1K2P1P2,
    /// Radial k1, k2, k3 and tangential p1, p2 (OpenCV's default five).
    K1K2K3P1P2,
}

impl DistortionModel {
    /// Number of distortion coefficients estimated.
    #[must_use]
    pub fn num_coefficients(self) -> usize {
        match self {
            DistortionModel::K1K2 => 2,
            DistortionModel::K1K2P1P2 => 4,
            DistortionModel::K1K2K3P1P2 => 5,
        }
    }

    /// The coefficients' names, in parameter order.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            DistortionModel::K1K2 => "k1,k2",
            DistortionModel::K1K2P1P2 => "k1,k2,p1,p2",
            DistortionModel::K1K2K3P1P2 => "k1,k2,k3,p1,p2",
        }
    }
}

/// Settings of [`calibrate_camera`].
#[derive(Debug, Clone, PartialEq)]
pub struct ZhangConfig {
    /// Distortion coefficients to estimate (default k1, k2, k3, p1, p2).
    pub distortion: DistortionModel,
    /// Levenberg–Marquardt iteration cap (default 100).
    pub max_iterations: usize,
}

impl Default for ZhangConfig {
    fn default() -> Self {
        Self { distortion: DistortionModel::K1K2K3P1P2, max_iterations: 100 }
    }
}

/// The result of [`calibrate_camera`].
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    /// Estimated intrinsics (zero skew; distortion per [`ZhangConfig::distortion`], the rest 0).
    pub lens: RationalLens,
    /// The closed-form estimate before refinement (k1, k2 from the linear step).
    pub initial_lens: RationalLens,
    /// Each view's board pose in the camera frame, in the order of the views given.
    pub cam_from_board: Vec<Isometry3<f64>>,
    /// RMS over all corners of the 2-D reprojection error, px (OpenCV's `calibrateCamera` value).
    pub reprojection_rms_px: f64,
    /// The same per view, px.
    pub per_view_rms_px: Vec<f64>,
    /// Levenberg–Marquardt iterations run.
    pub iterations: usize,
}

/// Plane-to-image homography by the normalised DLT: `image ~ H · (x, y, 1)`. `None` for fewer than 4
/// points, mismatched lengths or a degenerate configuration.
#[must_use]
pub fn find_homography(points_in_plane: &[[f64; 2]], points_px: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    let n = points_in_plane.len();
    if n < 4 || points_px.len() != n {
        return None;
    }
    let t_plane = normalising_transform(points_in_plane)?;
    let t_image = normalising_transform(points_px)?;
    let mut a = DMatrix::<f64>::zeros(2 * n, 9);
    for (k, (p, q)) in points_in_plane.iter().zip(points_px).enumerate() {
        let x = t_plane * Vector3::new(p[0], p[1], 1.0);
        let u = t_image * Vector3::new(q[0], q[1], 1.0);
        let (x, y, w) = (x.x, x.y, x.z);
        let (u, v) = (u.x / u.z, u.y / u.z);
        let r0 = [x, y, w, 0.0, 0.0, 0.0, -u * x, -u * y, -u * w];
        let r1 = [0.0, 0.0, 0.0, x, y, w, -v * x, -v * y, -v * w];
        for c in 0..9 {
            a[(2 * k, c)] = r0[c];
            a[(2 * k + 1, c)] = r1[c];
        }
    }
    let h = smallest_right_singular_vector(&a)?;
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let h = t_image.try_inverse()? * hn * t_plane;
    let scale = h[(2, 2)];
    if !(scale.abs() > 1e-15) {
        return Some(h / h.norm());
    }
    Some(h / scale)
}

/// Similarity moving points' centroid to the origin and their mean distance to √2 (Hartley).
fn normalising_transform(points: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
    let (mx, my) = (mx / n, my / n);
    let mean_dist = points.iter().map(|p| (p[0] - mx).hypot(p[1] - my)).sum::<f64>() / n;
    if !(mean_dist > 1e-12) || !mean_dist.is_finite() {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some(Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0))
}

/// The right singular vector of the smallest singular value of `a` (rows ≥ columns), unit length.
fn smallest_right_singular_vector(a: &DMatrix<f64>) -> Option<DVector<f64>> {
    // The eigenvector of AᵀA for its smallest eigenvalue; AᵀA is small (columns²).
    let ata = a.transpose() * a;
    let eig = nalgebra::SymmetricEigen::new(ata);
    let (k, _) = eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    let v = eig.eigenvectors.column(k).into_owned();
    v.iter().all(|x| x.is_finite()).then_some(v)
}

/// Zhang's closed-form intrinsic matrix `K = [[α, γ, u0], [0, β, v0], [0, 0, 1]]` from ≥ 3 homographies
/// (appendix B). `image_size_px` only scales the problem for conditioning. `None` when the views do not
/// determine a positive-definite `B` (e.g. all boards parallel).
#[must_use]
pub fn intrinsics_from_homographies(homographies: &[Matrix3<f64>], image_size_px: [u32; 2]) -> Option<Matrix3<f64>> {
    if homographies.len() < MIN_VIEWS {
        return None;
    }
    let [w, h] = image_size_px.map(f64::from);
    let s = 0.5 * (w + h);
    // Conditioning: work with N·H, whose intrinsics are N·K.
    let norm = Matrix3::new(1.0 / s, 0.0, -0.5 * w / s, 0.0, 1.0 / s, -0.5 * h / s, 0.0, 0.0, 1.0);
    let mut v = DMatrix::<f64>::zeros(2 * homographies.len(), 6);
    let vij = |hm: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (hm.column(i), hm.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    for (k, hm) in homographies.iter().enumerate() {
        let hn = norm * hm;
        let hn = hn / hn.norm();
        let v12 = vij(&hn, 0, 1);
        let v11 = vij(&hn, 0, 0);
        let v22 = vij(&hn, 1, 1);
        for c in 0..6 {
            v[(2 * k, c)] = v12[c];
            v[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    let mut b = smallest_right_singular_vector(&v)?;
    if b[0] < 0.0 {
        b = -b;
    }
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let d = b11 * b22 - b12 * b12;
    if !(d > 0.0) || !(b11 > 0.0) {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / d;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    if !(lambda / b11 > 0.0) {
        return None;
    }
    let alpha = (lambda / b11).sqrt();
    let beta = (lambda * b11 / d).sqrt();
    let gamma = -b12 * alpha * alpha * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha * alpha / lambda;
    let kn = Matrix3::new(alpha, gamma, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
    let k = norm.try_inverse()? * kn;
    k.iter().all(|x| x.is_finite()).then_some(k)
}

/// The board's pose `cam_from_board` from its homography: `K⁻¹H = λ[r₁ r₂ t]` with λ chosen so that
/// ‖r₁‖ = 1 and the board lies in front of the camera, `r₃ = r₁ × r₂`, and the rotation projected onto
/// SO(3) (nearest in Frobenius norm). `None` for a singular `K` or degenerate `H`.
#[must_use]
pub fn pose_from_homography(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<Isometry3<f64>> {
    let m = k.try_inverse()? * h;
    let n1 = m.column(0).norm();
    if !(n1 > 1e-15) {
        return None;
    }
    let mut lambda = 1.0 / n1;
    if (m.column(2) * lambda).z < 0.0 {
        lambda = -lambda;
    }
    let r1: Vector3<f64> = m.column(0) * lambda;
    let r2: Vector3<f64> = m.column(1) * lambda;
    let t: Vector3<f64> = m.column(2) * lambda;
    let q = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let rotation = interchange::nearest_rotation(&q)?;
    Some(Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rotation)))
}

/// Intrinsic parameter vector ↔ lens, for a distortion model: `[fx, fy, cx, cy, k1, k2, (p1, p2), (k3)]`.
fn lens_from_params(params: &[f64], model: DistortionModel, template: &RationalLens) -> RationalLens {
    let mut lens = RationalLens {
        fx: params[0],
        fy: params[1],
        cx: params[2],
        cy: params[3],
        k: [params[4], params[5], 0.0, 0.0, 0.0, 0.0],
        p1: 0.0,
        p2: 0.0,
        max_radius: ESTIMATED_MAX_RADIUS,
        ..*template
    };
    if model != DistortionModel::K1K2 {
        lens.p1 = params[6];
        lens.p2 = params[7];
    }
    if model == DistortionModel::K1K2K3P1P2 {
        lens.k[2] = params[8];
    }
    lens
}

fn params_from_lens(lens: &RationalLens, model: DistortionModel) -> Vec<f64> {
    let mut p = vec![lens.fx, lens.fy, lens.cx, lens.cy, lens.k[0], lens.k[1]];
    if model != DistortionModel::K1K2 {
        p.extend([lens.p1, lens.p2]);
    }
    if model == DistortionModel::K1K2K3P1P2 {
        p.push(lens.k[2]);
    }
    p
}

/// Reprojection residuals `project(cam_from_board · P) − observed` of one view, px, as `[du0, dv0, du1, …]`;
/// `None` when a point does not project.
#[must_use]
pub fn view_residuals(
    lens: &RationalLens,
    cam_from_board: &Isometry3<f64>,
    points_in_board: &[Point3<f64>],
    observed_px: &[[f64; 2]],
) -> Option<Vec<f64>> {
    let mut r = Vec::with_capacity(2 * observed_px.len());
    for (p, o) in points_in_board.iter().zip(observed_px) {
        let c = cam_from_board * p;
        let uv = lens.project([c.x, c.y, c.z])?;
        r.push(uv[0] - o[0]);
        r.push(uv[1] - o[1]);
    }
    Some(r)
}

/// A view's pose moved by a local increment `[δω, δt]`: `R ← exp(δω)·R`, `t ← t + δt`.
fn perturb(pose: &Isometry3<f64>, d: &[f64]) -> Isometry3<f64> {
    let dr = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + Vector3::new(d[3], d[4], d[5])),
        dr * pose.rotation,
    )
}

/// Calibrates a camera from views of a planar board (see the module docs).
///
/// `points_in_board` are the board's corners (z = 0, metres); `views_px[v][k]` is where corner k was found
/// in view v, px. `template` gives the image size (and nothing else) of the returned lens.
///
/// # Errors
/// [`HandEyeError::TooFewViews`] for fewer than [`MIN_VIEWS`] views,
/// [`HandEyeError::PointCount`] when a view does not list every corner, and
/// [`HandEyeError::Degenerate`] when a closed-form step or the refinement fails.
pub fn calibrate_camera(
    points_in_board: &[Point3<f64>],
    views_px: &[Vec<[f64; 2]>],
    template: &RationalLens,
    cfg: &ZhangConfig,
) -> Result<CameraCalibration, HandEyeError> {
    if views_px.len() < MIN_VIEWS {
        return Err(HandEyeError::TooFewViews { usable: views_px.len(), required: MIN_VIEWS });
    }
    if let Some((view, v)) = views_px.iter().enumerate().find(|(_, v)| v.len() != points_in_board.len()) {
        return Err(HandEyeError::PointCount { view, found: v.len(), expected: points_in_board.len() });
    }
    let degenerate = |stage: &'static str| HandEyeError::Degenerate { stage };
    let plane: Vec<[f64; 2]> = points_in_board.iter().map(|p| [p.x, p.y]).collect();
    let homographies = views_px
        .iter()
        .map(|v| find_homography(&plane, v))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| degenerate("homography"))?;
    let k = intrinsics_from_homographies(&homographies, [template.width, template.height])
        .ok_or_else(|| degenerate("closed-form intrinsics"))?;
    let mut poses = homographies
        .iter()
        .map(|h| pose_from_homography(&k, h))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| degenerate("pose from homography"))?;
    let mut lens = RationalLens::pinhole(
        template.width,
        template.height,
        k[(0, 0)],
        k[(1, 1)],
        k[(0, 2)],
        k[(1, 2)],
        ESTIMATED_MAX_RADIUS,
    );
    let k12 = linear_radial_distortion(&lens, &poses, points_in_board, views_px);
    lens.k[..2].copy_from_slice(&k12);
    let initial_lens = lens;
    let model = cfg.distortion;
    let mut intr = params_from_lens(&lens, model);
    let (n_int, n_views) = (intr.len(), poses.len());
    let n_params = n_int + 6 * n_views;
    let n_res: usize = views_px.iter().map(|v| 2 * v.len()).sum();

    let residuals = |intr: &[f64], poses: &[Isometry3<f64>]| -> Option<Vec<f64>> {
        let lens = lens_from_params(intr, model, template);
        let mut all = Vec::with_capacity(n_res);
        for (pose, obs) in poses.iter().zip(views_px) {
            all.extend(view_residuals(&lens, pose, points_in_board, obs)?);
        }
        Some(all)
    };
    let cost_of = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    let mut r = residuals(&intr, &poses).ok_or_else(|| degenerate("initial projection"))?;
    let mut cost = cost_of(&r);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let intrinsic_steps: Vec<f64> = (0..n_int).map(|i| if i < 4 { 1e-3 } else { 1e-6 }).collect();
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        // Jacobian, column by column (views only touch their own rows).
        let mut jac = DMatrix::<f64>::zeros(n_res, n_params);
        for (c, &h) in intrinsic_steps.iter().enumerate() {
            let (mut plus, mut minus) = (intr.clone(), intr.clone());
            plus[c] += h;
            minus[c] -= h;
            let (rp, rm) = (
                residuals(&plus, &poses).ok_or_else(|| degenerate("jacobian"))?,
                residuals(&minus, &poses).ok_or_else(|| degenerate("jacobian"))?,
            );
            for row in 0..n_res {
                jac[(row, c)] = (rp[row] - rm[row]) / (2.0 * h);
            }
        }
        let lens_now = lens_from_params(&intr, model, template);
        let mut row0 = 0;
        for (v, (pose, obs)) in poses.iter().zip(views_px).enumerate() {
            for m in 0..6 {
                let h = 1e-6; // rad for δω, m for δt
                let mut d = [0.0; 6];
                d[m] = h;
                let rp = view_residuals(&lens_now, &perturb(pose, &d), points_in_board, obs);
                d[m] = -h;
                let rm = view_residuals(&lens_now, &perturb(pose, &d), points_in_board, obs);
                let (rp, rm) = (rp.ok_or_else(|| degenerate("jacobian"))?, rm.ok_or_else(|| degenerate("jacobian"))?);
                for (k, (a, b)) in rp.iter().zip(&rm).enumerate() {
                    jac[(row0 + k, n_int + 6 * v + m)] = (a - b) / (2.0 * h);
                }
            }
            row0 += 2 * obs.len();
        }
        let rv = DVector::from_column_slice(&r);
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * rv;
        let mut accepted = false;
        while lambda < 1e12 {
            let mut a = jtj.clone();
            for i in 0..n_params {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-9);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-&jtr));
            let new_intr: Vec<f64> = intr.iter().zip(delta.iter()).map(|(p, d)| p + d).collect();
            let new_poses: Vec<Isometry3<f64>> = poses
                .iter()
                .enumerate()
                .map(|(v, p)| perturb(p, &delta.as_slice()[n_int + 6 * v..n_int + 6 * v + 6]))
                .collect();
            if let Some(new_r) = residuals(&new_intr, &new_poses) {
                let new_cost = cost_of(&new_r);
                if new_cost < cost {
                    let improvement = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                    intr = new_intr;
                    poses = new_poses;
                    r = new_r;
                    cost = new_cost;
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    if improvement < 1e-12 {
                        lambda = 1e12; // converged
                    }
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !accepted || lambda >= 1e12 {
            break;
        }
    }
    lens = lens_from_params(&intr, model, template);
    let mut per_view_rms_px = Vec::with_capacity(n_views);
    let mut offset = 0;
    for obs in views_px {
        let n = obs.len();
        let ss: f64 = r[offset..offset + 2 * n].iter().map(|x| x * x).sum();
        per_view_rms_px.push((ss / n as f64).sqrt());
        offset += 2 * n;
    }
    let n_points = (n_res / 2) as f64;
    Ok(CameraCalibration {
        lens,
        initial_lens,
        cam_from_board: poses,
        reprojection_rms_px: (cost / n_points).sqrt(),
        per_view_rms_px,
        iterations,
    })
}

/// Zhang's linear estimate of k1, k2 given pinhole intrinsics and poses: least squares on
/// `observed − ideal = (ideal − c)·(k1 r² + k2 r⁴)` per coordinate.
fn linear_radial_distortion(
    lens: &RationalLens,
    poses: &[Isometry3<f64>],
    points_in_board: &[Point3<f64>],
    views_px: &[Vec<[f64; 2]>],
) -> [f64; 2] {
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (pose, obs) in poses.iter().zip(views_px) {
        for (p, o) in points_in_board.iter().zip(obs) {
            let c = pose * p;
            if !(c.z > 0.0) {
                continue;
            }
            let (x, y) = (c.x / c.z, c.y / c.z);
            let r2 = x * x + y * y;
            let (u, v) = (lens.fx * x + lens.cx, lens.fy * y + lens.cy);
            for (d, e) in [(u - lens.cx, o[0] - u), (v - lens.cy, o[1] - v)] {
                let (j1, j2) = (d * r2, d * r2 * r2);
                a11 += j1 * j1;
                a12 += j1 * j2;
                a22 += j2 * j2;
                b1 += j1 * e;
                b2 += j2 * e;
            }
        }
    }
    let det = a11 * a22 - a12 * a12;
    if !(det.abs() > 1e-300) {
        return [0.0, 0.0];
    }
    [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn true_lens() -> RationalLens {
        RationalLens {
            k: [0.08, -0.05, 0.0, 0.0, 0.0, 0.0],
            p1: 2e-4,
            p2: -1e-4,
            ..RationalLens::pinhole(1280, 720, 607.0, 606.8, 637.0, 368.0, 2.0)
        }
    }

    fn board_points() -> Vec<Point3<f64>> {
        (0..6).flat_map(|j| (0..9).map(move |i| Point3::new(i as f64 * 0.025, j as f64 * 0.025, 0.0))).collect()
    }

    fn synthetic_views() -> (Vec<Isometry3<f64>>, Vec<Vec<[f64; 2]>>) {
        let lens = true_lens();
        let pts = board_points();
        let mut poses = Vec::new();
        let mut views = Vec::new();
        for k in 0..8 {
            let a = k as f64 * 0.8;
            let rot =
                UnitQuaternion::from_scaled_axis(Vector3::new(0.35 * a.cos(), 0.35 * a.sin(), 0.2 * (a * 0.7).sin()));
            let centre = Vector3::new(0.1, 0.0625, 0.0);
            let t = Vector3::new(0.05 * a.sin(), 0.03 * a.cos(), 0.45 + 0.02 * k as f64) - rot * centre;
            let pose = Isometry3::from_parts(Translation3::from(t), rot);
            let obs: Vec<[f64; 2]> = pts
                .iter()
                .map(|p| {
                    let c = pose * p;
                    lens.project([c.x, c.y, c.z]).expect("in view")
                })
                .collect();
            poses.push(pose);
            views.push(obs);
        }
        (poses, views)
    }

    #[test]
    fn homography_maps_the_plane_exactly() {
        let (_, views) = synthetic_views();
        let lens = RationalLens { k: [0.0; 6], p1: 0.0, p2: 0.0, ..true_lens() };
        let (poses, _) = synthetic_views();
        let pts = board_points();
        let obs: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| {
                let c = poses[1] * p;
                lens.project([c.x, c.y, c.z]).expect("in view")
            })
            .collect();
        let plane: Vec<[f64; 2]> = pts.iter().map(|p| [p.x, p.y]).collect();
        let h = find_homography(&plane, &obs).expect("homography");
        for (p, o) in plane.iter().zip(&obs) {
            let q = h * Vector3::new(p[0], p[1], 1.0);
            assert!((q.x / q.z - o[0]).abs() < 1e-7 && (q.y / q.z - o[1]).abs() < 1e-7);
        }
        assert_eq!(views.len(), 8);
    }

    #[test]
    fn exact_views_recover_the_lens_and_poses() {
        let (poses, views) = synthetic_views();
        let cal = calibrate_camera(&board_points(), &views, &true_lens(), &ZhangConfig::default()).expect("calibrates");
        let t = true_lens();
        assert!((cal.lens.fx - t.fx).abs() < 1e-4, "fx {}", cal.lens.fx);
        assert!((cal.lens.fy - t.fy).abs() < 1e-4, "fy {}", cal.lens.fy);
        assert!((cal.lens.cx - t.cx).abs() < 1e-4 && (cal.lens.cy - t.cy).abs() < 1e-4);
        assert!((cal.lens.k[0] - t.k[0]).abs() < 1e-5 && (cal.lens.k[1] - t.k[1]).abs() < 1e-4);
        assert!(cal.reprojection_rms_px < 1e-6, "rms {}", cal.reprojection_rms_px);
        for (est, truth) in cal.cam_from_board.iter().zip(&poses) {
            assert!((est.translation.vector - truth.translation.vector).norm() < 1e-7);
            assert!(est.rotation.angle_to(&truth.rotation) < 1e-7);
        }
        // The closed form alone is already close on distortion-free data.
        let pinhole = RationalLens { k: [0.0; 6], p1: 0.0, p2: 0.0, ..true_lens() };
        let pts = board_points();
        let plane: Vec<[f64; 2]> = pts.iter().map(|p| [p.x, p.y]).collect();
        let hs: Vec<Matrix3<f64>> = poses
            .iter()
            .map(|pose| {
                let obs: Vec<[f64; 2]> = pts
                    .iter()
                    .map(|p| {
                        let c = pose * p;
                        pinhole.project([c.x, c.y, c.z]).expect("in view")
                    })
                    .collect();
                find_homography(&plane, &obs).expect("homography")
            })
            .collect();
        let k = intrinsics_from_homographies(&hs, [1280, 720]).expect("closed form");
        assert!((k[(0, 0)] - 607.0).abs() < 1e-6 && (k[(1, 1)] - 606.8).abs() < 1e-6, "{k}");
        assert!(k[(0, 1)].abs() < 1e-6 && (k[(0, 2)] - 637.0).abs() < 1e-6 && (k[(1, 2)] - 368.0).abs() < 1e-6);
    }

    #[test]
    fn too_few_or_ragged_views_are_errors() {
        let (_, views) = synthetic_views();
        let pts = board_points();
        assert!(matches!(
            calibrate_camera(&pts, &views[..2], &true_lens(), &ZhangConfig::default()),
            Err(HandEyeError::TooFewViews { usable: 2, required: 3 })
        ));
        let mut ragged = views.clone();
        ragged[1].pop();
        assert!(matches!(
            calibrate_camera(&pts, &ragged, &true_lens(), &ZhangConfig::default()),
            Err(HandEyeError::PointCount { view: 1, .. })
        ));
    }
}
