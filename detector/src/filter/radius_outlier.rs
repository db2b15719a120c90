//! Radius outlier removal.

use std::num::NonZeroUsize;

use rayon::prelude::*;

use crate::error::DetectorError;
use crate::point_cloud::PointCloud;
use crate::spatial::PointIndex;

/// Relative margin on the squared radius beyond which f32 rounding in the kd-tree cannot move a point across
/// the f64 decision boundary.
const F32_MARGIN: f64 = 1e-5;

/// Radius outlier removal with Open3D's (legacy `geometry.PointCloud`) `remove_radius_outlier` semantics.
///
/// For each point, its count is the number of points at a distance strictly less than `radius_m` (squared
/// distances compared in f64, as Open3D's nanoflann search does), the point itself included. A point is kept
/// when `count > nb_points`, i.e. when at least `nb_points` *other* points lie within the radius — the test
/// Open3D 0.20's `PointCloud::RemoveRadiusOutliers` writes as `nb_neighbors > nb_points` (its tensor
/// `t.geometry.PointCloud` uses `≥` instead, one point fewer).
///
/// Returns the kept points (with all their arrays) and their indices in `cloud`, ascending. Counts are
/// computed in parallel; the result does not depend on the thread count. An empty cloud gives an empty
/// result. Errors, as Open3D does, when `nb_points` is 0 or `radius_m` is not positive and finite, and on a
/// non-finite point or inconsistent arrays.
///
/// ```
/// use detector::{remove_radius_outlier, PointCloud};
/// use glam::Vec3;
/// let mut cloud = PointCloud::new();
/// for x in [0.0, 0.01, 0.02, 1.0] {
///     cloud.push(Vec3::new(x, 0.0, 0.0), [200, 40, 50]);
/// }
/// let (kept, indices) = remove_radius_outlier(&cloud, 2, 0.05).expect("valid parameters");
/// assert_eq!(indices, vec![0, 1, 2]);
/// # let _ = kept;
/// ```
pub fn remove_radius_outlier(
    cloud: &PointCloud,
    nb_points: usize,
    radius_m: f64,
) -> Result<(PointCloud, Vec<usize>), DetectorError> {
    if nb_points == 0 {
        return Err(DetectorError::InvalidParameter {
            name: "nb_points",
            value: nb_points.to_string(),
            reason: "must be at least 1",
        });
    }
    if !(radius_m > 0.0 && radius_m.is_finite()) {
        return Err(DetectorError::InvalidParameter {
            name: "radius_m",
            value: radius_m.to_string(),
            reason: "must be positive and finite",
        });
    }
    cloud.validate()?;
    // A point can count at most the whole cloud, so with nb_points ≥ len nothing is kept.
    if nb_points >= cloud.len() {
        return Ok((cloud.select(&[]), Vec::new()));
    }
    let Some(index) = PointIndex::new(&cloud.positions) else {
        return Err(DetectorError::CloudTooLarge {
            operation: "remove_radius_outlier",
            reason: format!("{} points do not fit the kd-tree", cloud.len()),
        });
    };
    let positions = &cloud.positions;
    let r2 = radius_m * radius_m;
    // nb_points < len here, so nb_points + 1 neither overflows nor is zero.
    let k = NonZeroUsize::new(nb_points + 1).unwrap_or(NonZeroUsize::MIN);
    let keep: Vec<bool> = positions
        .par_iter()
        .map(|p| {
            // The point passes when its nb_points + 1 nearest (itself included) are all inside the radius.
            let q = p.as_dvec3();
            let nearest = index.nearest_n(*p, k);
            let inside = |j: &usize| q.distance_squared(positions[*j].as_dvec3()) < r2;
            if nearest.iter().all(inside) {
                return true;
            }
            // The kd-tree ranks in f32: only when a rejected neighbour sits at the boundary could another point
            // just inside it have been ranked out of the k nearest. Then count all points near the radius.
            let near_boundary = nearest.iter().any(|j| {
                let d2 = q.distance_squared(positions[*j].as_dvec3());
                d2 >= r2 && d2 <= r2 * (1.0 + F32_MARGIN)
            });
            if !near_boundary {
                return false;
            }
            let search_radius = (radius_m * (1.0 + F32_MARGIN)) as f32;
            index.within(*p, search_radius).iter().filter(|j| inside(j)).count() > nb_points
        })
        .collect();
    let kept: Vec<usize> = (0..keep.len()).filter(|&i| keep[i]).collect();
    Ok((cloud.select(&kept), kept))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Brute force, straight from Open3D's definition.
    fn reference(cloud: &PointCloud, nb_points: usize, radius_m: f64) -> Vec<usize> {
        let p = &cloud.positions;
        (0..p.len())
            .filter(|&i| {
                let count =
                    p.iter().filter(|q| p[i].as_dvec3().distance_squared(q.as_dvec3()) < radius_m * radius_m).count();
                count > nb_points
            })
            .collect()
    }

    #[test]
    fn open3d_counting_rule() {
        // Open3D's tensor test cloud: four points 0.173 m apart on a diagonal, two more far away.
        let mut cloud = PointCloud::new();
        for v in [1.0f32, 1.1, 1.2, 1.3, 5.0, 5.1] {
            cloud.push(Vec3::splat(v), [0; 3]);
        }
        // Within 0.5 m: 1.0 sees itself, 1.1, 1.2 (count 3); 1.1 and 1.2 see all four (count 4).
        assert_eq!(remove_radius_outlier(&cloud, 2, 0.5).expect("ror").1, vec![0, 1, 2, 3]);
        assert_eq!(remove_radius_outlier(&cloud, 3, 0.5).expect("ror").1, vec![1, 2]);
        assert_eq!(remove_radius_outlier(&cloud, 1, 0.5).expect("ror").1, vec![0, 1, 2, 3, 4, 5]);
        // The radius is exclusive: two points exactly 1 m apart are not neighbours.
        let mut pair = PointCloud::new();
        pair.push(Vec3::ZERO, [0; 3]);
        pair.push(Vec3::X, [0; 3]);
        assert!(remove_radius_outlier(&pair, 1, 1.0).expect("ror").1.is_empty());
        assert_eq!(remove_radius_outlier(&pair, 1, 1.0 + 1e-9).expect("ror").1, vec![0, 1]);
    }

    #[test]
    fn matches_brute_force_and_keeps_attributes() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let positions: Vec<Vec3> = (0..600).map(|_| Vec3::new(next(), next(), next() * 0.2)).collect();
        let n = positions.len();
        let cloud = PointCloud::from_parts(positions, vec![[9; 3]; n])
            .and_then(|c| c.with_labels((0..n as i32).collect()))
            .expect("cloud");
        for (nb, r) in [(1, 0.05), (3, 0.08), (6, 0.1), (20, 0.2), (599, 10.0), (600, 10.0)] {
            let (kept, idx) = remove_radius_outlier(&cloud, nb, r).expect("ror");
            assert_eq!(idx, reference(&cloud, nb, r), "nb_points {nb}, radius {r}");
            assert_eq!(kept.labels, Some(idx.iter().map(|&i| i as i32).collect()));
        }
        // A radius set exactly to a pair distance exercises the boundary path.
        let d = cloud.positions[0].as_dvec3().distance(cloud.positions[1].as_dvec3());
        for nb in [1, 2, 5] {
            assert_eq!(remove_radius_outlier(&cloud, nb, d).expect("ror").1, reference(&cloud, nb, d));
        }
    }

    #[test]
    fn bad_parameters_and_empty_input() {
        let mut cloud = PointCloud::new();
        cloud.push(Vec3::ZERO, [0; 3]);
        cloud.push(Vec3::X, [0; 3]);
        assert!(remove_radius_outlier(&cloud, 0, 1.0).is_err());
        assert!(remove_radius_outlier(&cloud, 1, 0.0).is_err());
        assert!(remove_radius_outlier(&cloud, 1, -1.0).is_err());
        assert!(remove_radius_outlier(&cloud, 1, f64::NAN).is_err());
        assert!(remove_radius_outlier(&cloud, 1, f64::INFINITY).is_err());
        assert!(remove_radius_outlier(&cloud, usize::MAX, 1.0).expect("ok").1.is_empty());
        let (empty, idx) = remove_radius_outlier(&PointCloud::new(), 3, 0.1).expect("empty ok");
        assert!(empty.is_empty() && idx.is_empty());
        cloud.positions[1] = Vec3::NAN;
        assert!(matches!(remove_radius_outlier(&cloud, 1, 1.0), Err(DetectorError::NonFinitePoint { index: 1 })));
    }
}
