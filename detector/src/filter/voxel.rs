//! Voxel-grid downsampling.

use std::collections::HashMap;
use std::hash::{BuildHasher, Hasher};

use glam::DVec3;
use rayon::prelude::*;

use crate::error::DetectorError;
use crate::point_cloud::PointCloud;

/// Voxel downsampling with Open3D's `voxel_down_sample` semantics.
///
/// The grid origin is `min_bound − 0.5·voxel_size_m`; a point falls in voxel `floor((p − origin) / voxel_size_m)`;
/// each occupied voxel gives one point at the mean of its points' positions and colours (colours rounded to the
/// nearest integer). Normals, when present, are averaged and renormalised (a zero mean stays zero: "no normal");
/// labels are a majority vote (ties go to the smallest label), and instances a majority vote among the points
/// that carry the winning label (all points when the cloud has no labels), ties to the smallest; Open3D's
/// tensor cloud would average them, which means nothing for a label.
/// Means are accumulated in f64 in ascending point order; the output is sorted by voxel index
/// `(ix, iy, iz)` lexicographically, so it is deterministic (Open3D's order is arbitrary: compare as sets).
///
/// An empty cloud gives an empty cloud with the same optional arrays (normals, labels, instances). Errors on a non-positive or non-finite voxel size, a non-finite point,
/// or a cloud so large relative to the voxel that indices would overflow `i32` (as Open3D refuses it).
pub fn voxel_down_sample(cloud: &PointCloud, voxel_size_m: f32) -> Result<PointCloud, DetectorError> {
    if !(voxel_size_m > 0.0 && voxel_size_m.is_finite()) {
        return Err(DetectorError::InvalidParameter {
            name: "voxel_size_m",
            value: voxel_size_m.to_string(),
            reason: "must be positive and finite",
        });
    }
    cloud.validate()?;
    if cloud.is_empty() {
        // Keeps which optional arrays the input carries (an empty labelled cloud stays labelled).
        return Ok(cloud.select(&[]));
    }
    let voxel = f64::from(voxel_size_m);
    let (min_bound, max_bound) =
        cloud.positions.iter().fold((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)), |(lo, hi), p| {
            (lo.min(p.as_dvec3()), hi.max(p.as_dvec3()))
        });
    if ((max_bound - min_bound) / voxel).max_element() + 1.0 > f64::from(i32::MAX) {
        return Err(DetectorError::CloudTooLarge {
            operation: "voxel_down_sample",
            reason: format!("voxel size {voxel_size_m} m is too small for the cloud's extent"),
        });
    }
    let origin = min_bound - DVec3::splat(0.5 * voxel);
    let dims = ((max_bound - origin) / voxel).floor() + DVec3::ONE;
    let (ny, nz) = (dims.y as u64, dims.z as u64);
    if dims.x * dims.y * dims.z >= 2f64.powi(63) {
        return Err(DetectorError::CloudTooLarge {
            operation: "voxel_down_sample",
            reason: format!("voxel size {voxel_size_m} m gives more than 2^63 grid cells"),
        });
    }
    // Linear cell index in (ix, iy, iz) lexicographic order, so sorting keys sorts voxels that way.
    let keys: Vec<u64> = cloud
        .positions
        .par_iter()
        .map(|p| {
            let r = ((p.as_dvec3() - origin) / voxel).floor();
            (r.x as u64 * ny + r.y as u64) * nz + r.z as u64
        })
        .collect();
    // One sequential pass assigns each point its voxel slot, in ascending point order: sums are then
    // accumulated in the same order whatever the thread count (byte-identical output).
    let mut slot_of_key: HashMap<u64, u32, BuildKeyHasher> =
        HashMap::with_capacity_and_hasher(cloud.len() / 4, BuildKeyHasher);
    let mut slot_keys: Vec<u64> = Vec::new();
    let slots: Vec<u32> = keys
        .iter()
        .map(|&k| {
            *slot_of_key.entry(k).or_insert_with(|| {
                slot_keys.push(k);
                (slot_keys.len() - 1) as u32
            })
        })
        .collect();
    let n_slots = slot_keys.len();
    let mut position_sum = vec![DVec3::ZERO; n_slots];
    let mut color_sum = vec![[0u32; 3]; n_slots];
    let mut count = vec![0u32; n_slots];
    for (i, &s) in slots.iter().enumerate() {
        let s = s as usize;
        position_sum[s] += cloud.positions[i].as_dvec3();
        let c = cloud.colors[i];
        for k in 0..3 {
            color_sum[s][k] += u32::from(c[k]);
        }
        count[s] += 1;
    }
    // Members of each slot in ascending point order (a counting sort), for the optional attributes.
    let has_extras = cloud.normals.is_some() || cloud.labels.is_some() || cloud.instances.is_some();
    let (offsets, members) = if has_extras {
        let mut offsets = vec![0usize; n_slots + 1];
        for s in 0..n_slots {
            offsets[s + 1] = offsets[s] + count[s] as usize;
        }
        let mut fill = offsets.clone();
        let mut members = vec![0usize; cloud.len()];
        for (i, &s) in slots.iter().enumerate() {
            members[fill[s as usize]] = i;
            fill[s as usize] += 1;
        }
        (offsets, members)
    } else {
        (Vec::new(), Vec::new())
    };
    let mut order: Vec<u32> = (0..n_slots as u32).collect();
    order.sort_unstable_by_key(|&s| slot_keys[s as usize]);

    let mut out = PointCloud::with_capacity(n_slots);
    let mut normals = cloud.normals.as_ref().map(|_| Vec::with_capacity(n_slots));
    let mut labels = cloud.labels.as_ref().map(|_| Vec::with_capacity(n_slots));
    let mut instances = cloud.instances.as_ref().map(|_| Vec::with_capacity(n_slots));
    for &s in &order {
        let s = s as usize;
        let n = f64::from(count[s]);
        let mean_color = color_sum[s].map(|c| (f64::from(c) / n).round() as u8);
        out.push((position_sum[s] / n).as_vec3(), mean_color);
        if !has_extras {
            continue;
        }
        let members = &members[offsets[s]..offsets[s + 1]];
        if let (Some(out_normals), Some(normals_in)) = (normals.as_mut(), cloud.normals.as_ref()) {
            let sum: DVec3 = members.iter().map(|&i| normals_in[i].as_dvec3()).sum();
            out_normals.push(sum.try_normalize().unwrap_or(DVec3::ZERO).as_vec3());
        }
        let label = cloud.labels.as_ref().map(|labels_in| majority(members.iter().map(|&i| labels_in[i])));
        if let (Some(out_labels), Some(label)) = (labels.as_mut(), label) {
            out_labels.push(label);
        }
        if let (Some(out_instances), Some(instances_in)) = (instances.as_mut(), cloud.instances.as_ref()) {
            let same_label = |i: &usize| match (cloud.labels.as_ref(), label) {
                (Some(labels_in), Some(label)) => labels_in[*i] == label,
                _ => true,
            };
            out_instances.push(majority(members.iter().filter(|i| same_label(i)).map(|&i| instances_in[i])));
        }
    }
    out.normals = normals;
    out.labels = labels;
    out.instances = instances;
    Ok(out)
}

/// A multiplicative hasher for voxel keys (SipHash's DoS resistance is not needed for grid cells, and
/// it is the hot path of the downsampling).
#[derive(Clone, Copy, Default)]
struct BuildKeyHasher;

impl BuildHasher for BuildKeyHasher {
    type Hasher = KeyHasher;
    fn build_hasher(&self) -> KeyHasher {
        KeyHasher(0)
    }
}

struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u64(&mut self, k: u64) {
        // Fibonacci hashing with a fold of the high half, so nearby cells spread over the table.
        let h = (k ^ (k >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 32);
    }
}

/// The most frequent value, ties to the smallest; 0 for no values (never the case for an occupied voxel).
fn majority(values: impl Iterator<Item = i32>) -> i32 {
    let mut sorted: Vec<i32> = values.collect();
    sorted.sort_unstable();
    let (mut best, mut best_count) = (0, 0);
    let mut k = 0;
    while k < sorted.len() {
        let run = sorted[k..].iter().take_while(|&&v| v == sorted[k]).count();
        // Strictly greater: on a tie the earlier (smaller) value stays.
        if run > best_count {
            (best, best_count) = (sorted[k], run);
        }
        k += run;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn known_cloud_counts_and_centroids() {
        let mut cloud = PointCloud::new();
        // min_bound = (0,0,0), origin = (-0.5,-0.5,-0.5) for a 1 m voxel.
        cloud.push(Vec3::new(0.0, 0.0, 0.0), [0, 0, 0]);
        cloud.push(Vec3::new(0.4, 0.2, 0.0), [100, 50, 1]); // same voxel as the first
        cloud.push(Vec3::new(0.6, 0.0, 0.0), [10, 10, 10]); // voxel (1,0,0)
        cloud.push(Vec3::new(1.4, 0.1, 0.3), [20, 20, 20]); // voxel (1,0,0)
        cloud.push(Vec3::new(0.0, 2.0, 0.0), [255, 255, 255]); // voxel (0,2,0)
        let down = voxel_down_sample(&cloud, 1.0).expect("voxels");
        assert_eq!(down.len(), 3);
        // Sorted by (ix, iy, iz): (0,0,0), (0,2,0), (1,0,0).
        assert!((down.positions[0] - Vec3::new(0.2, 0.1, 0.0)).length() < 1e-6);
        assert_eq!(down.colors[0], [50, 25, 1]); // 0.5 rounds away from zero
        assert!((down.positions[1] - Vec3::new(0.0, 2.0, 0.0)).length() < 1e-6);
        assert_eq!(down.colors[1], [255, 255, 255]);
        assert!((down.positions[2] - Vec3::new(1.0, 0.05, 0.15)).length() < 1e-6);
        assert_eq!(down.colors[2], [15, 15, 15]);
    }

    #[test]
    fn grid_at_one_centimetre() {
        let mut cloud = PointCloud::new();
        // A 0.1 m cube sampled every 4 mm (no sample on a voxel boundary); the half-voxel origin offset makes
        // floor((0.004 i + 0.005) / 0.01) run over 0..=10: 11 voxels a side.
        for i in 0..26 {
            for j in 0..26 {
                for k in 0..26 {
                    cloud.push(Vec3::new(i as f32, j as f32, k as f32) * 0.004, [10, 20, 30]);
                }
            }
        }
        let down = voxel_down_sample(&cloud, 0.01).expect("voxels");
        assert_eq!(down.len(), 11 * 11 * 11);
        assert!(down.colors.iter().all(|c| *c == [10, 20, 30]));
    }

    #[test]
    fn errors_and_empty() {
        let mut cloud = PointCloud::new();
        cloud.push(Vec3::ZERO, [0; 3]);
        assert!(voxel_down_sample(&cloud, 0.0).is_err());
        assert!(voxel_down_sample(&cloud, -1.0).is_err());
        assert!(voxel_down_sample(&cloud, f32::NAN).is_err());
        assert!(voxel_down_sample(&PointCloud::new(), 0.01).expect("empty").is_empty());
        cloud.push(Vec3::new(1e30, 0.0, 0.0), [0; 3]);
        assert!(voxel_down_sample(&cloud, 1e-6).is_err());
        let bad = PointCloud { positions: vec![Vec3::ZERO], colors: vec![], ..PointCloud::default() };
        assert!(voxel_down_sample(&bad, 0.01).is_err());
    }

    /// Found by the property tests: an empty labelled cloud came back without its (empty) labels and
    /// instances, unlike a non-empty one.
    #[test]
    fn empty_cloud_keeps_its_optional_arrays() {
        let cloud = PointCloud {
            labels: Some(vec![]),
            instances: Some(vec![]),
            normals: Some(vec![]),
            ..PointCloud::default()
        };
        let down = voxel_down_sample(&cloud, 0.002).expect("empty");
        assert!(down.is_empty());
        assert_eq!((down.normals, down.labels, down.instances), (Some(vec![]), Some(vec![]), Some(vec![])));
    }

    #[test]
    fn normals_averaged_labels_and_instances_voted() {
        // Voxel A (1 m voxels): four points; voxel B: two points with opposite normals.
        let cloud = PointCloud::from_parts(
            vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(0.1, 0.0, 0.0),
                Vec3::new(0.2, 0.0, 0.0),
                Vec3::new(0.3, 0.0, 0.0),
                Vec3::new(5.0, 0.0, 0.0),
                Vec3::new(5.1, 0.0, 0.0),
            ],
            vec![[0; 3]; 6],
        )
        .and_then(|c| c.with_normals(vec![Vec3::X, Vec3::Y, Vec3::X, Vec3::Y, Vec3::Z, -Vec3::Z]))
        // A: labels 3, 2, 3, 2 tie → 2; B: 9, 4 tie → 4.
        .and_then(|c| c.with_labels(vec![3, 2, 3, 2, 9, 4]))
        // A: among label-2 points (indices 1, 3) instances 11, 10 tie → 10, although 50 is the overall majority.
        .and_then(|c| c.with_instances(vec![50, 11, 50, 10, 1, 2]))
        .expect("cloud");
        let down = voxel_down_sample(&cloud, 1.0).expect("voxels");
        assert_eq!(down.len(), 2);
        assert!(down.check_lengths().is_ok());
        let normals = down.normals.as_ref().expect("normals");
        let diagonal = Vec3::new(1.0, 1.0, 0.0).normalize();
        assert!((normals[0] - diagonal).length() < 1e-6);
        assert_eq!(normals[1], Vec3::ZERO, "opposite normals cancel to 'no normal', not NaN");
        assert_eq!(down.labels, Some(vec![2, 4]));
        assert_eq!(down.instances, Some(vec![10, 2]));
        assert_eq!(majority([5, 5, 1, 7, 7, 7].into_iter()), 7);
        // Without labels, instances vote over all points.
        let mut no_labels = cloud.clone();
        no_labels.labels = None;
        let down = voxel_down_sample(&no_labels, 1.0).expect("voxels");
        assert_eq!((down.labels, down.instances), (None, Some(vec![50, 1])));
    }
}
