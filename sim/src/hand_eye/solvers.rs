//! Eye-in-hand solvers for `flange_from_cam`: the paper's closed-loop average (eq. (1)) with a proper
//! rotation mean, and the classic AX = XB solver of Tsai & Lenz for comparison.
//!
//! Inputs are the controller's `base_from_flange(i)` (forward kinematics of the reported joints) and the
//! camera calibration's `cam_from_board(i)`, one per view, same order.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use interchange::nearest_rotation;

/// The chordal L2 mean of rotations: the rotation nearest (Frobenius) to their arithmetic mean,
/// `U·diag(1, 1, det(UVᵀ))·Vᵀ` from the SVD of `Σ R_i / N` (what scipy's `Rotation.mean` computes; the
/// plain mean of matrices is not a rotation). `None` for no rotations.
#[must_use]
pub fn chordal_mean_rotation(rotations: &[Rotation3<f64>]) -> Option<Rotation3<f64>> {
    if rotations.is_empty() {
        return None;
    }
    let sum = rotations.iter().fold(Matrix3::zeros(), |acc, r| acc + r.matrix());
    nearest_rotation(&(sum / rotations.len() as f64))
}

/// The mean of rigid transforms: [`chordal_mean_rotation`] of their rotations and the arithmetic mean of
/// their translations. `None` for no poses.
#[must_use]
pub fn mean_isometry(poses: &[Isometry3<f64>]) -> Option<Isometry3<f64>> {
    let rotations: Vec<Rotation3<f64>> = poses.iter().map(|p| p.rotation.to_rotation_matrix()).collect();
    let rotation = chordal_mean_rotation(&rotations)?;
    let t = poses.iter().fold(Vector3::zeros(), |acc, p| acc + p.translation.vector) / poses.len() as f64;
    Some(Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rotation)))
}

/// The paper's closed-loop hand-eye estimate, eq. (1):
/// `X̂ = mean_i (cam_from_board(i) · board_from_base · base_from_flange(i))⁻¹`, i.e. each view closes the
/// loop flange → base → board → camera through the independently measured board pose `base_from_board`;
/// the average uses [`mean_isometry`] (the paper writes an arithmetic mean of matrices, which is not a
/// rigid transform). Returns `flange_from_cam`; `None` for mismatched or empty inputs.
#[must_use]
pub fn closed_loop_flange_from_cam(
    base_from_flange: &[Isometry3<f64>],
    cam_from_board: &[Isometry3<f64>],
    base_from_board: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    if base_from_flange.len() != cam_from_board.len() {
        return None;
    }
    let board_from_base = base_from_board.inverse();
    let per_view: Vec<Isometry3<f64>> =
        base_from_flange.iter().zip(cam_from_board).map(|(bf, cb)| (cb * board_from_base * bf).inverse()).collect();
    mean_isometry(&per_view)
}

/// Smallest rotation of a relative motion used by [`tsai_lenz_flange_from_cam`], rad (pairs that barely
/// rotate constrain the rotation axis poorly).
pub const TSAI_MIN_PAIR_ROTATION_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// Tsai & Lenz's AX = XB solver (R. Y. Tsai, R. K. Lenz, "A new technique for fully autonomous and
/// efficient 3D robotics hand/eye calibration", IEEE Trans. Robotics and Automation 5(3), 1989), as
/// OpenCV's `calibrateHandEye(…, CALIB_HAND_EYE_TSAI)`, over all pairs i < j whose flange motion turns by at
/// least [`TSAI_MIN_PAIR_ROTATION_RAD`]:
///
/// - A = base_from_flange(i)⁻¹·base_from_flange(j), B = cam_from_board(i)·cam_from_board(j)⁻¹, A·X = X·B
///   with X = `flange_from_cam`.
/// - Rotation: with P = 2 sin(θ/2)·n (modified Rodrigues), skew(P_A + P_B)·P′ = P_B − P_A in least
///   squares, P_X = 2P′/√(1 + |P′|²).
/// - Translation: (R_A − I)·t_X = R_X·t_B − t_A in least squares.
///
/// `None` for mismatched inputs, fewer than two usable pairs, or a degenerate system (all motions about
/// parallel axes).
#[must_use]
pub fn tsai_lenz_flange_from_cam(
    base_from_flange: &[Isometry3<f64>],
    cam_from_board: &[Isometry3<f64>],
) -> Option<Isometry3<f64>> {
    let n = base_from_flange.len();
    if cam_from_board.len() != n {
        return None;
    }
    let mut motions = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let a = base_from_flange[i].inverse() * base_from_flange[j];
            let b = cam_from_board[i] * cam_from_board[j].inverse();
            if a.rotation.angle() >= TSAI_MIN_PAIR_ROTATION_RAD {
                motions.push((a, b));
            }
        }
    }
    if motions.len() < 2 {
        return None;
    }
    let modified_rodrigues = |q: &UnitQuaternion<f64>| {
        let q = if q.w < 0.0 { -q.into_inner() } else { q.into_inner() };
        2.0 * q.imag()
    };
    let m = motions.len();
    let mut lhs = DMatrix::<f64>::zeros(3 * m, 3);
    let mut rhs = DVector::<f64>::zeros(3 * m);
    for (k, (a, b)) in motions.iter().enumerate() {
        let (pa, pb) = (modified_rodrigues(&a.rotation), modified_rodrigues(&b.rotation));
        lhs.fixed_view_mut::<3, 3>(3 * k, 0).copy_from(&(pa + pb).cross_matrix());
        rhs.fixed_rows_mut::<3>(3 * k).copy_from(&(pb - pa));
    }
    let p_prime = least_squares(&lhs, &rhs)?;
    let p_prime = Vector3::new(p_prime[0], p_prime[1], p_prime[2]);
    let p = 2.0 * p_prime / (1.0 + p_prime.norm_squared()).sqrt();
    let p2 = p.norm_squared();
    let r = Matrix3::identity() * (1.0 - 0.5 * p2)
        + 0.5 * (p * p.transpose() + (4.0 - p2).max(0.0).sqrt() * p.cross_matrix());
    let r_x = nearest_rotation(&r)?;
    let mut lhs = DMatrix::<f64>::zeros(3 * m, 3);
    let mut rhs = DVector::<f64>::zeros(3 * m);
    for (k, (a, b)) in motions.iter().enumerate() {
        let ra = a.rotation.to_rotation_matrix().into_inner();
        lhs.fixed_view_mut::<3, 3>(3 * k, 0).copy_from(&(ra - Matrix3::identity()));
        rhs.fixed_rows_mut::<3>(3 * k).copy_from(&(r_x * b.translation.vector - a.translation.vector));
    }
    let t = least_squares(&lhs, &rhs)?;
    Some(Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_rotation_matrix(&r_x)))
}

/// Least-squares solution of an over-determined system by SVD; `None` when it is rank deficient.
fn least_squares(a: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let svd = a.clone().svd(true, true);
    let max = svd.singular_values.iter().copied().fold(0.0, f64::max);
    let min = svd.singular_values.iter().copied().fold(f64::INFINITY, f64::min);
    if !(min > 1e-9 * max) {
        return None;
    }
    let x = svd.solve(b, 0.0).ok()?;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::arm::Arm;
    use crate::robot::encoder::EncoderNoise;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> UnitQuaternion<f64> {
        let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        UnitQuaternion::from_scaled_axis(axis.normalize() * rng.random_range(0.0..max_angle))
    }

    fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
        let t = Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(0.2..1.0));
        Isometry3::from_parts(Translation3::from(t), random_rotation(rng, 3.0))
    }

    fn is_rotation(r: &Rotation3<f64>) -> bool {
        let m = r.matrix();
        (m.transpose() * m - Matrix3::identity()).norm() < 1e-12 && (m.determinant() - 1.0).abs() < 1e-12
    }

    #[test]
    fn chordal_mean_is_a_rotation_and_fixes_identical_rotations() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..20 {
            let rs: Vec<Rotation3<f64>> = (0..7).map(|_| random_rotation(&mut rng, 3.1).to_rotation_matrix()).collect();
            let mean = chordal_mean_rotation(&rs).expect("mean");
            assert!(is_rotation(&mean), "{mean}");
            let r = random_rotation(&mut rng, 3.1).to_rotation_matrix();
            let same = chordal_mean_rotation(&[r; 5]).expect("mean");
            assert!((same.matrix() - r.matrix()).norm() < 1e-12);
        }
        // Symmetric spread about a rotation averages back to it.
        let centre = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 1.0));
        let d = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.0));
        let mean =
            chordal_mean_rotation(&[(centre * d).to_rotation_matrix(), (centre * d.inverse()).to_rotation_matrix()])
                .expect("mean");
        assert!(UnitQuaternion::from_rotation_matrix(&mean).angle_to(&centre) < 1e-12);
        assert!(chordal_mean_rotation(&[]).is_none());
    }

    /// Exact synthetic views of a board: `cam_from_board(i) = (base_from_flange(i)·X)⁻¹·base_from_board`.
    fn exact_views(
        rng: &mut ChaCha8Rng,
        x: &Isometry3<f64>,
        base_from_board: &Isometry3<f64>,
        n: usize,
    ) -> (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) {
        let flanges: Vec<Isometry3<f64>> = (0..n).map(|_| random_pose(rng)).collect();
        let cams = flanges.iter().map(|f| (f * x).inverse() * base_from_board).collect();
        (flanges, cams)
    }

    #[test]
    fn tsai_lenz_recovers_x_from_exact_motions() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for _ in 0..10 {
            let x = random_pose(&mut rng);
            let board = random_pose(&mut rng);
            let (flanges, cams) = exact_views(&mut rng, &x, &board, 8);
            let est = tsai_lenz_flange_from_cam(&flanges, &cams).expect("solvable");
            assert!((est.translation.vector - x.translation.vector).norm() < 1e-6);
            assert!(est.rotation.angle_to(&x.rotation) < 1e-6);
        }
        let (flanges, cams) = exact_views(&mut rng, &Isometry3::identity(), &Isometry3::identity(), 1);
        assert!(tsai_lenz_flange_from_cam(&flanges, &cams).is_none());
    }

    #[test]
    fn closed_loop_is_exact_without_noise_and_degrades_with_encoder_noise() {
        let arm = Arm::aubo_i5();
        let x = crate::hand_eye::nominal_flange_from_depth();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let base_from_board = Isometry3::from_parts(Translation3::new(0.9, 0.0, 0.4), random_rotation(&mut rng, 3.0));
        let q_ready = crate::planning::capture_poses::READY_JOINTS_RAD;
        let joints: Vec<[f64; 6]> = (0..16)
            .map(|_| {
                let mut q = q_ready;
                q.iter_mut().for_each(|v| *v += rng.random_range(-0.3..0.3));
                q
            })
            .collect();
        let cams: Vec<Isometry3<f64>> =
            joints.iter().map(|q| (arm.forward_kinematics(q) * x).inverse() * base_from_board).collect();
        let error_at = |sigma: f64| {
            let enc = EncoderNoise { sigma_rad: sigma };
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            let (mut rot, mut trans) = (0.0, 0.0);
            let trials = 20;
            for _ in 0..trials {
                let flanges: Vec<Isometry3<f64>> =
                    joints.iter().map(|q| arm.forward_kinematics(&enc.measure(q, &mut rng))).collect();
                let est = closed_loop_flange_from_cam(&flanges, &cams, &base_from_board).expect("estimate");
                rot += est.rotation.angle_to(&x.rotation);
                trans += (est.translation.vector - x.translation.vector).norm();
            }
            (rot / trials as f64, trans / trials as f64)
        };
        let (r0, t0) = error_at(0.0);
        assert!(r0 < 1e-12 && t0 < 1e-12, "{r0} rad, {t0} m");
        let (r1, t1) = error_at(2e-4);
        let (r2, t2) = error_at(1e-3);
        assert!(r1 > r0 && r2 > 2.0 * r1, "rotation errors {r0} {r1} {r2}");
        assert!(t1 > t0 && t2 > 2.0 * t1, "translation errors {t0} {t1} {t2}");
        assert!(closed_loop_flange_from_cam(&[], &[], &base_from_board).is_none());
    }
}
