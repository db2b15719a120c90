//! Normal estimation by principal component analysis of each point's neighbourhood (Open3D's
//! `estimate_normals`), and orientation towards a camera.

use std::num::NonZeroUsize;

use glam::Vec3;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use crate::error::DetectorError;
use crate::spatial::PointIndex;

/// Which neighbours a point's normal is fitted to (Open3D's `KDTreeSearchParamKNN` / `KDTreeSearchParamHybrid`).
///
/// The neighbourhood always includes the point itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NormalSearch {
    /// The `k` nearest points (`k ≥ 3`).
    Knn(usize),
    /// The (at most) `max_nn` nearest points within `radius_m` metres (`max_nn ≥ 3`, `radius_m > 0`).
    Hybrid {
        /// Search radius in metres.
        radius_m: f32,
        /// Largest number of neighbours used.
        max_nn: usize,
    },
}

/// The normal given to a point whose neighbourhood cannot define a plane (fewer than 3 neighbours, or all of
/// them at one spot): +z, as Open3D does.
pub const DEGENERATE_NORMAL: Vec3 = Vec3::Z;

/// Estimates a unit normal for every point: the eigenvector of the smallest eigenvalue of its neighbourhood's
/// covariance (Hoppe et al. 1992, "Surface reconstruction from unorganized points", §3.2), in f64.
///
/// `positions`: (n,) points in metres, any frame; returns (n,) unit normals in that frame, in the same order.
/// The sign of each normal is arbitrary (as in Open3D); fix it with [`orient_normals_towards_camera_location`].
/// A point with fewer than 3 neighbours (possible with [`NormalSearch::Hybrid`]) or a neighbourhood collapsed
/// to one spot gets [`DEGENERATE_NORMAL`]. Computed in parallel; the result does not depend on the thread
/// count. An empty input gives an empty output.
///
/// ```
/// use detector::normals::{estimate_normals, NormalSearch};
/// use glam::Vec3;
/// let plane: Vec<Vec3> = (0..100).map(|i| Vec3::new((i % 10) as f32, (i / 10) as f32, 0.0)).collect();
/// let normals = estimate_normals(&plane, NormalSearch::Knn(8)).expect("normals");
/// assert!(normals.iter().all(|n| n.z.abs() > 0.999));
/// ```
pub fn estimate_normals(positions: &[Vec3], search: NormalSearch) -> Result<Vec<Vec3>, DetectorError> {
    let (k, radius_m) = match search {
        NormalSearch::Knn(k) => (k, None),
        NormalSearch::Hybrid { radius_m, max_nn } => {
            if !(radius_m > 0.0 && radius_m.is_finite()) {
                return Err(DetectorError::InvalidParameter {
                    name: "radius_m",
                    value: radius_m.to_string(),
                    reason: "must be positive and finite",
                });
            }
            (max_nn, Some(radius_m))
        }
    };
    let k = match NonZeroUsize::new(k) {
        Some(k) if k.get() >= 3 => k,
        _ => {
            return Err(DetectorError::InvalidParameter {
                name: "k",
                value: k.to_string(),
                reason: "a plane needs at least 3 neighbours",
            })
        }
    };
    if let Some(index) = positions.iter().position(|p| !p.is_finite()) {
        return Err(DetectorError::NonFinitePoint { index });
    }
    if positions.is_empty() {
        return Ok(Vec::new());
    }
    let Some(tree) = PointIndex::new(positions) else {
        return Err(DetectorError::CloudTooLarge {
            operation: "estimate_normals",
            reason: format!("{} points do not fit the kd-tree", positions.len()),
        });
    };
    Ok(positions
        .par_iter()
        .map(|&p| {
            let neighbours = match radius_m {
                None => tree.nearest_n(p, k),
                Some(r) => tree.nearest_n_within(p, k, r),
            };
            plane_normal(positions, &neighbours).unwrap_or(DEGENERATE_NORMAL)
        })
        .collect())
}

/// The unit normal of the points at `indices`: smallest-eigenvalue eigenvector of their covariance.
fn plane_normal(positions: &[Vec3], indices: &[usize]) -> Option<Vec3> {
    if indices.len() < 3 {
        return None;
    }
    let point = |i: usize| {
        let p = positions[i];
        Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z))
    };
    // Two passes (mean, then centred sums) so that points far from the origin lose no precision.
    let mean = indices.iter().map(|&i| point(i)).sum::<Vector3<f64>>() / indices.len() as f64;
    let mut covariance = Matrix3::<f64>::zeros();
    for &i in indices {
        let d = point(i) - mean;
        covariance += d * d.transpose();
    }
    covariance /= indices.len() as f64;
    if covariance.amax() <= 0.0 {
        return None;
    }
    let eigen = SymmetricEigen::new(covariance);
    let smallest = eigen.eigenvalues.imin();
    let n = eigen.eigenvectors.column(smallest);
    Vec3::new(n.x as f32, n.y as f32, n.z as f32).try_normalize()
}

/// Flips each normal to face `camera` (Open3D's `orient_normals_towards_camera_location`): afterwards
/// `normals[i] · (camera − positions[i]) ≥ 0`. A zero normal becomes the unit direction to the camera.
///
/// `normals[i]` belongs to `positions[i]`, all in the frame of `camera` (metres). The slices should have the
/// same length; only the common prefix is processed when they do not.
pub fn orient_normals_towards_camera_location(normals: &mut [Vec3], positions: &[Vec3], camera: Vec3) {
    debug_assert_eq!(normals.len(), positions.len(), "one normal per position");
    normals.par_iter_mut().zip(positions.par_iter()).for_each(|(n, &p)| {
        let to_camera = camera - p;
        if *n == Vec3::ZERO {
            if let Some(d) = to_camera.try_normalize() {
                *n = d;
            }
        } else if n.dot(to_camera) < 0.0 {
            *n = -*n;
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64: a tiny deterministic generator for test clouds.
    struct Rng(u64);
    impl Rng {
        fn next_f32(&mut self) -> f32 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    #[test]
    fn plane_normals_are_the_plane_normal() {
        let mut rng = Rng(1);
        let normal = Vec3::new(1.0, 2.0, 2.0) / 3.0;
        let u = normal.any_orthonormal_vector();
        let v = normal.cross(u);
        let origin = Vec3::new(0.2, -0.1, 1.0);
        let pts: Vec<Vec3> =
            (0..2000).map(|_| origin + (rng.next_f32() - 0.5) * 0.3 * u + (rng.next_f32() - 0.5) * 0.3 * v).collect();
        for search in [NormalSearch::Knn(10), NormalSearch::Hybrid { radius_m: 0.02, max_nn: 30 }] {
            let normals = estimate_normals(&pts, search).expect("normals");
            assert_eq!(normals.len(), pts.len());
            for n in &normals {
                assert!((n.length() - 1.0).abs() < 1e-5);
                assert!(n.dot(normal).abs() > 0.9999, "{n} vs {normal}");
            }
        }
    }

    #[test]
    fn sphere_normals_are_radial_and_orient_outwards_from_inside() {
        let mut rng = Rng(2);
        let centre = Vec3::new(0.0, 0.0, 1.0);
        let radius = 0.05;
        let pts: Vec<Vec3> = (0..5000)
            .map(|_| loop {
                let d = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
                if let Some(d) = d.try_normalize() {
                    break centre + radius * d;
                }
            })
            .collect();
        let mut normals = estimate_normals(&pts, NormalSearch::Knn(12)).expect("normals");
        for (n, p) in normals.iter().zip(&pts) {
            let radial = (*p - centre) / radius;
            assert!(n.dot(radial).abs() > 0.995, "{n} vs {radial}");
        }
        // A camera at the centre turns every normal inwards.
        orient_normals_towards_camera_location(&mut normals, &pts, centre);
        for (n, p) in normals.iter().zip(&pts) {
            assert!(n.dot(centre - *p) > 0.0);
        }
        // Deterministic, whatever the scheduling.
        let again = estimate_normals(&pts, NormalSearch::Knn(12)).expect("normals");
        let mut again2 = again.clone();
        orient_normals_towards_camera_location(&mut again2, &pts, centre);
        assert_eq!(again2, normals);
    }

    #[test]
    fn degenerate_and_bad_input() {
        assert!(estimate_normals(&[], NormalSearch::Knn(5)).expect("empty").is_empty());
        let pts = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(5.0, 5.0, 5.0)];
        assert!(estimate_normals(&pts, NormalSearch::Knn(2)).is_err());
        assert!(estimate_normals(&pts, NormalSearch::Hybrid { radius_m: 0.0, max_nn: 5 }).is_err());
        assert!(estimate_normals(&pts, NormalSearch::Hybrid { radius_m: f32::NAN, max_nn: 5 }).is_err());
        let mut nan = pts.clone();
        nan[2] = Vec3::NAN;
        assert!(matches!(
            estimate_normals(&nan, NormalSearch::Knn(3)),
            Err(DetectorError::NonFinitePoint { index: 2 })
        ));
        // The far point has no neighbour within 1.5 m: it gets the fallback; the others the z axis.
        let n = estimate_normals(&pts, NormalSearch::Hybrid { radius_m: 1.5, max_nn: 5 }).expect("normals");
        assert_eq!(n[3], DEGENERATE_NORMAL);
        assert!(n[0].z.abs() > 0.9999);
        // Coincident points give the fallback too, not NaN.
        let same = vec![Vec3::ONE; 10];
        assert!(estimate_normals(&same, NormalSearch::Knn(5))
            .expect("normals")
            .iter()
            .all(|n| *n == DEGENERATE_NORMAL));
        // Orientation of a zero normal: towards the camera.
        let mut zero = vec![Vec3::ZERO];
        orient_normals_towards_camera_location(&mut zero, &[Vec3::new(0.0, 0.0, 2.0)], Vec3::ZERO);
        assert_eq!(zero[0], -Vec3::Z);
    }
}
