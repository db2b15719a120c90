//! Statistical outlier removal, the paper's eq. (3).

use std::num::NonZeroUsize;

use crate::error::DetectorError;
use crate::filter::neighbor_grid::knn_mean_distances;
use crate::point_cloud::PointCloud;
use crate::spatial::PointIndex;

/// Statistical outlier removal, eq. (3), with Open3D's `remove_statistical_outlier` semantics.
///
/// For each point, its value is the mean distance to its `nb_neighbors` nearest points, the point itself
/// included (so one of them is at distance 0); fewer when the cloud is smaller. With `μ` the mean and `σ` the
/// sample standard deviation (n − 1) of the positive values, a point is kept when `0 < value < μ + std_ratio·σ`.
/// Exactly as Open3D does, `μ` and `σ` are divided by the count of all points that found neighbours (zeros
/// included), and a point whose neighbours all coincide with it (value 0) is removed.
///
/// Returns the kept points and their indices in `cloud`, ascending. Values are computed in parallel, cell by cell
/// over a grid with the kd-tree for the points it cannot settle (exact either way: `neighbor_grid`); the result
/// does not depend on the thread count. An empty cloud gives an empty result.
pub fn remove_statistical_outlier(
    cloud: &PointCloud,
    nb_neighbors: usize,
    std_ratio: f32,
) -> Result<(PointCloud, Vec<usize>), DetectorError> {
    let Some(k) = NonZeroUsize::new(nb_neighbors) else {
        return Err(DetectorError::InvalidParameter {
            name: "nb_neighbors",
            value: nb_neighbors.to_string(),
            reason: "must be at least 1",
        });
    };
    if !(std_ratio > 0.0 && std_ratio.is_finite()) {
        return Err(DetectorError::InvalidParameter {
            name: "std_ratio",
            value: std_ratio.to_string(),
            reason: "must be positive and finite",
        });
    }
    cloud.validate()?;
    if cloud.is_empty() {
        // The same optional arrays as the input, as for a non-empty cloud.
        return Ok((cloud.select(&[]), Vec::new()));
    }
    // The values depend on neighbour distances only, so a parallel tree build cannot change them.
    let Some(index) = PointIndex::new_parallel(&cloud.positions) else {
        return Err(DetectorError::CloudTooLarge {
            operation: "remove_statistical_outlier",
            reason: format!("{} points do not fit the kd-tree", cloud.len()),
        });
    };
    let values = knn_mean_distances(&cloud.positions, &index, k);
    // Every point finds at least itself, so all of them count as "valid" in Open3D's sense.
    let valid = values.len() as f64;
    let mean = values.iter().filter(|&&v| v > 0.0).sum::<f64>() / valid;
    let sq_sum: f64 = values.iter().filter(|&&v| v > 0.0).map(|v| (v - mean) * (v - mean)).sum();
    let std_dev = (sq_sum / (valid - 1.0)).sqrt();
    let threshold = mean + f64::from(std_ratio) * std_dev;
    // With a single point Open3D's threshold is NaN and nothing is kept; `v < NaN` is false here too.
    let kept: Vec<usize> = (0..values.len()).filter(|&i| values[i] > 0.0 && values[i] < threshold).collect();
    Ok((cloud.select(&kept), kept))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn grid_with_outliers() -> PointCloud {
        let mut cloud = PointCloud::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..3 {
                    cloud.push(Vec3::new(i as f32 * 0.01, j as f32 * 0.01, k as f32 * 0.01), [200, 40, 50]);
                }
            }
        }
        cloud.push(Vec3::new(1.0, 1.0, 1.0), [0, 0, 255]);
        cloud.push(Vec3::new(-1.0, 0.5, 2.0), [0, 0, 255]);
        cloud
    }

    #[test]
    fn removes_exactly_the_two_far_outliers() {
        let cloud = grid_with_outliers();
        let (kept, idx) = remove_statistical_outlier(&cloud, 20, 2.0).expect("sor");
        assert_eq!(kept.len(), 300);
        assert_eq!(idx, (0..300).collect::<Vec<_>>());
        assert!(kept.colors.iter().all(|c| *c == [200, 40, 50]));
    }

    #[test]
    fn never_adds_points_and_is_deterministic() {
        let cloud = grid_with_outliers();
        for k in [1, 2, 5, 50, 1000] {
            let (a, ia) = remove_statistical_outlier(&cloud, k, 1.0).expect("sor");
            let (b, ib) = remove_statistical_outlier(&cloud, k, 1.0).expect("sor");
            assert!(a.len() <= cloud.len());
            assert_eq!(ia, ib);
            assert_eq!(a, b);
            assert!(ia.windows(2).all(|w| w[0] < w[1]));
        }
        // k = 1: every point's only neighbour is itself, value 0, so nothing is kept (as in Open3D).
        assert!(remove_statistical_outlier(&cloud, 1, 2.0).expect("sor").0.is_empty());
    }

    #[test]
    fn bad_parameters_and_empty_input() {
        let cloud = grid_with_outliers();
        assert!(remove_statistical_outlier(&cloud, 0, 2.0).is_err());
        assert!(remove_statistical_outlier(&cloud, 20, 0.0).is_err());
        assert!(remove_statistical_outlier(&cloud, 20, f32::NAN).is_err());
        let (empty, idx) = remove_statistical_outlier(&PointCloud::new(), 20, 2.0).expect("empty ok");
        assert!(empty.is_empty() && idx.is_empty());
        // Found by the property tests: an empty labelled cloud kept no (empty) labels.
        let labelled = PointCloud { labels: Some(vec![]), instances: Some(vec![]), ..PointCloud::default() };
        let (empty, _) = remove_statistical_outlier(&labelled, 20, 2.0).expect("empty ok");
        assert_eq!((empty.labels, empty.instances), (Some(vec![]), Some(vec![])));
        let mut nan = cloud.clone();
        nan.positions[3] = Vec3::NAN;
        assert!(matches!(remove_statistical_outlier(&nan, 20, 2.0), Err(DetectorError::NonFinitePoint { index: 3 })));
        // A single point is removed, not an error.
        let mut one = PointCloud::new();
        one.push(Vec3::ZERO, [0; 3]);
        assert!(remove_statistical_outlier(&one, 20, 2.0).expect("one").0.is_empty());
    }
}
