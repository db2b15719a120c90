//! Frames as our files hold them: a rigid transform `a_from_b` (a point in frame `b` mapped into frame `a`) is
//! written as its 4×4 homogeneous matrix, row-major, translation in metres (ARCHITECTURE.md, "Frames").

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// How far from orthonormal (`‖RᵀR − I‖`, Frobenius) a rotation block written by another program may be:
/// six significant digits, as text files and other tools round them.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// How [`isometry_from_rows`] turns a rotation block that passed the tolerance into a rotation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RotationFit {
    /// The block as written (its quaternion normalised): for files a program wrote at full precision, whose
    /// block is already a rotation, so that reading gives back the transform that was written.
    AsWritten,
    /// The rotation nearest to the block ([`nearest_rotation`]): for blocks that may carry rounding or come
    /// from an estimate.
    Nearest,
}

/// The rotation nearest to `m` in Frobenius norm: `U·diag(1, 1, det(UVᵀ))·Vᵀ` from the SVD of `m`; `None`
/// where the SVD fails or is not finite.
#[must_use]
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let d = (u * v_t).determinant();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d.signum())) * v_t;
    r.iter().all(|x| x.is_finite()).then(|| Rotation3::from_matrix_unchecked(r))
}

/// A rigid transform as its 4×4 homogeneous matrix, row-major.
#[must_use]
pub fn rows_from_isometry(pose: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// The rigid transform of a row-major 4×4 matrix: the rotation block orthonormal within `tolerance` (see
/// [`ROTATION_TOLERANCE`]) with a positive determinant, then made a rotation as `fit` says; the last row
/// exactly `[0, 0, 0, 1]`. The error says which of these fails.
pub fn isometry_from_rows(m: &[[f64; 4]; 4], tolerance: f64, fit: RotationFit) -> Result<Isometry3<f64>, String> {
    if m.iter().flatten().any(|x| !x.is_finite()) {
        return Err("the matrix has a non-finite entry".into());
    }
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let orthonormality = (r.transpose() * r - Matrix3::identity()).norm();
    let is_rotation = orthonormality < tolerance && r.determinant() > 0.0;
    if !is_rotation {
        return Err(format!(
            "the rotation block is not a rotation (|RᵀR − I| = {orthonormality:.3e}, det = {:.6})",
            r.determinant()
        ));
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("the last row must be [0, 0, 0, 1], found {:?}", m[3]));
    }
    let rotation = match fit {
        RotationFit::AsWritten => Rotation3::from_matrix_unchecked(r),
        RotationFit::Nearest => nearest_rotation(&r).ok_or("the rotation block has no singular value decomposition")?,
    };
    Ok(Isometry3::from_parts(
        Translation3::new(m[0][3], m[1][3], m[2][3]),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn rows_round_trip() {
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.7), Vector3::new(0.3, -0.5, 1.1));
        for fit in [RotationFit::AsWritten, RotationFit::Nearest] {
            let back = isometry_from_rows(&rows_from_isometry(&pose), 1e-9, fit).expect("a rotation");
            assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-14);
        }
        // Six digits, as another program might write them: within the tolerance, and snapped.
        let rounded = rows_from_isometry(&pose).map(|row| row.map(|x| (x * 1e6).round() / 1e6));
        let back = isometry_from_rows(&rounded, ROTATION_TOLERANCE, RotationFit::Nearest).expect("a rotation");
        assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-5);
    }

    #[test]
    fn rejects_what_is_not_rigid() {
        let mut rows = rows_from_isometry(&Isometry3::identity());
        rows[0][0] = 2.0;
        assert!(isometry_from_rows(&rows, ROTATION_TOLERANCE, RotationFit::Nearest)
            .expect_err("scaled")
            .contains("not a rotation"));
        let mut rows = rows_from_isometry(&Isometry3::identity());
        rows[0][0] = -1.0;
        assert!(isometry_from_rows(&rows, ROTATION_TOLERANCE, RotationFit::Nearest).is_err(), "a reflection");
        let mut rows = rows_from_isometry(&Isometry3::identity());
        rows[3][0] = 0.5;
        assert!(isometry_from_rows(&rows, ROTATION_TOLERANCE, RotationFit::Nearest)
            .expect_err("projective")
            .contains("last row"));
        rows[3][0] = f64::NAN;
        assert!(isometry_from_rows(&rows, ROTATION_TOLERANCE, RotationFit::Nearest).is_err());
    }
}
