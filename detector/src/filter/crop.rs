//! Cropping a cloud to an axis-aligned box.

use glam::Vec3;

use crate::point_cloud::PointCloud;

/// The points inside the axis-aligned box `[min, max]` (bounds inclusive, in the cloud's frame, metres) and their
/// indices in `cloud`, ascending — Open3D's `crop` with an `AxisAlignedBoundingBox`.
///
/// A point is kept when `min ≤ p ≤ max` on all three axes. All arrays (normals, labels, instances) follow the
/// points. A NaN coordinate is never inside; a box with `min > max` on some axis (or a NaN bound) contains
/// nothing, so the result is empty (Open3D errors on such a box; here the empty result is the answer).
///
/// ```
/// use detector::{crop_aabb, PointCloud};
/// use glam::Vec3;
/// let mut cloud = PointCloud::new();
/// cloud.push(Vec3::new(0.0, 0.0, 1.0), [200, 40, 50]);
/// cloud.push(Vec3::new(0.0, 0.0, 3.0), [200, 40, 50]);
/// let (near, kept) = crop_aabb(&cloud, Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, 1.0, 1.0));
/// assert_eq!((near.len(), kept), (1, vec![0]));
/// ```
pub fn crop_aabb(cloud: &PointCloud, min: Vec3, max: Vec3) -> (PointCloud, Vec<usize>) {
    let inside = |p: &Vec3| p.cmpge(min).all() && p.cmple(max).all();
    let indices: Vec<usize> = cloud.positions.iter().enumerate().filter(|(_, p)| inside(p)).map(|(i, _)| i).collect();
    (cloud.select(&indices), indices)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_are_inclusive_and_attributes_follow() {
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),    // on the min corner: kept
            Vec3::new(1.0, 1.0, 1.0),    // on the max corner: kept
            Vec3::new(0.5, 0.5, 1.0001), // just above in z
            Vec3::new(-1e-6, 0.5, 0.5),  // just below in x
            Vec3::new(0.5, f32::NAN, 0.5),
            Vec3::new(0.5, 0.5, 0.5),
        ];
        let cloud = PointCloud::from_parts(positions, vec![[1, 2, 3]; 6])
            .and_then(|c| c.with_labels(vec![10, 11, 12, 13, 14, 15]))
            .expect("cloud");
        let (inside, kept) = crop_aabb(&cloud, Vec3::ZERO, Vec3::ONE);
        assert_eq!(kept, vec![0, 1, 5]);
        assert_eq!(inside.labels, Some(vec![10, 11, 15]));
        assert_eq!(inside.positions[2], Vec3::splat(0.5));
        // An inverted or degenerate box.
        assert!(crop_aabb(&cloud, Vec3::ONE, Vec3::ZERO).1.is_empty());
        assert!(crop_aabb(&cloud, Vec3::splat(f32::NAN), Vec3::ONE).1.is_empty());
        let (flat, kept) = crop_aabb(&cloud, Vec3::new(0.0, 0.0, 0.5), Vec3::new(1.0, 1.0, 0.5));
        assert_eq!((flat.len(), kept), (1, vec![5]));
        assert!(crop_aabb(&PointCloud::new(), Vec3::ZERO, Vec3::ONE).0.is_empty());
    }
}
