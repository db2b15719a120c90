//! Euclidean clustering.

use glam::Vec3;

use crate::spatial::PointIndex;

/// Euclidean cluster extraction (PCL's `EuclideanClusterExtraction`: region growing over kd-tree radius search).
///
/// Two points are in the same cluster when a chain of points links them with steps of at most `tolerance_m`.
/// Clusters with fewer than `min_points` or more than `max_points` points are discarded, as in PCL.
/// Deterministic: clusters are ordered by their lowest point index, indices ascend within a cluster.
/// Non-finite points belong to no cluster; a non-positive or non-finite tolerance gives no clusters.
pub fn euclidean_clusters(
    positions: &[Vec3],
    tolerance_m: f32,
    min_points: usize,
    max_points: usize,
) -> Vec<Vec<usize>> {
    if !(tolerance_m > 0.0 && tolerance_m.is_finite()) || positions.is_empty() || min_points > max_points {
        return Vec::new();
    }
    // Index only the finite points; `finite[k]` is the original index of the tree's item k.
    let finite: Vec<usize> = (0..positions.len()).filter(|&i| positions[i].is_finite()).collect();
    let finite_positions: Vec<Vec3> = finite.iter().map(|&i| positions[i]).collect();
    let Some(index) = PointIndex::new(&finite_positions) else {
        return Vec::new();
    };
    let mut visited = vec![false; finite.len()];
    let mut clusters = Vec::new();
    let mut queue = Vec::new();
    for seed in 0..finite.len() {
        if visited[seed] {
            continue;
        }
        visited[seed] = true;
        queue.clear();
        queue.push(seed);
        let mut head = 0;
        while head < queue.len() {
            let current = queue[head];
            head += 1;
            for neighbour in index.within(finite_positions[current], tolerance_m) {
                if !visited[neighbour] {
                    visited[neighbour] = true;
                    queue.push(neighbour);
                }
            }
        }
        if (min_points..=max_points).contains(&queue.len()) {
            let mut cluster: Vec<usize> = queue.iter().map(|&k| finite[k]).collect();
            cluster.sort_unstable();
            clusters.push(cluster);
        }
    }
    clusters
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob(center: Vec3, n: usize) -> Vec<Vec3> {
        (0..n).map(|i| center + Vec3::new((i % 5) as f32, ((i / 5) % 5) as f32, (i / 25) as f32) * 0.005).collect()
    }

    #[test]
    fn two_separated_blobs() {
        // Interleave the two blobs' points so the ordering rule is exercised.
        let a = blob(Vec3::ZERO, 50);
        let b = blob(Vec3::new(0.5, 0.0, 0.0), 40);
        let mut positions = Vec::new();
        for i in 0..50 {
            if i < 40 {
                positions.push(b[i]);
            }
            positions.push(a[i]);
        }
        positions.push(Vec3::new(5.0, 5.0, 5.0)); // a lone point
        positions.push(Vec3::NAN);
        let clusters = euclidean_clusters(&positions, 0.02, 2, 1000);
        assert_eq!(clusters.len(), 2);
        assert_eq!(clusters[0].len(), 40); // starts at index 0, a point of b
        assert_eq!(clusters[0][0], 0);
        assert_eq!(clusters[1].len(), 50);
        assert!(clusters.iter().all(|c| c.windows(2).all(|w| w[0] < w[1])));
        assert!(clusters[1].iter().all(|&i| positions[i].x < 0.1));

        // Size limits discard, as PCL does.
        assert_eq!(euclidean_clusters(&positions, 0.02, 45, 1000).len(), 1);
        assert_eq!(euclidean_clusters(&positions, 0.02, 1, 45).len(), 2); // b and the lone point
        assert_eq!(euclidean_clusters(&positions, 1.0, 1, 1000).len(), 2); // a+b merge; the lone point
        assert!(euclidean_clusters(&positions, 0.0, 1, 1000).is_empty());
        assert!(euclidean_clusters(&[], 0.02, 1, 1000).is_empty());
    }
}
