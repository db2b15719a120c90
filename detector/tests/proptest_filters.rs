//! Property tests of the point-cloud filters: `voxel_down_sample`,
//! `remove_statistical_outlier` and `remove_radius_outlier`, each checked against an independent brute-force
//! reading of its documented semantics on random clouds (continuous, and snapped to a 5 mm lattice so that
//! duplicates and points exactly on voxel or radius boundaries are common).

use std::collections::BTreeMap;

use detector::{remove_radius_outlier, remove_statistical_outlier, voxel_down_sample, PointCloud};
use glam::{DVec3, Vec3};
use proptest::prelude::*;

/// Lattice step of the snapped clouds, metres.
const LATTICE_M: f32 = 0.005;

/// A random cloud of up to `max_points` points within ±`extent` metres, with optional labels and instances.
fn cloud_strategy(max_points: usize) -> impl Strategy<Value = PointCloud> {
    let point = (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, any::<[u8; 3]>(), 0i32..4, 0i32..3);
    (prop::collection::vec(point, 0..max_points), 0.01f32..2.0, any::<bool>(), any::<bool>()).prop_map(
        |(points, extent, snap, labelled)| {
            let mut cloud = PointCloud::new();
            let mut labels = Vec::new();
            let mut instances = Vec::new();
            for (x, y, z, c, l, i) in points {
                let mut p = Vec3::new(x, y, z) * extent;
                if snap {
                    p = (p / LATTICE_M).round() * LATTICE_M;
                }
                cloud.push(p, c);
                labels.push(l);
                instances.push(i);
            }
            if labelled {
                cloud.labels = Some(labels);
                cloud.instances = Some(instances);
            }
            cloud
        },
    )
}

/// Voxel index of every point, computed from the documented rule (origin `min − voxel/2`, `floor`), in f64.
fn voxel_groups(cloud: &PointCloud, voxel: f64) -> BTreeMap<(i64, i64, i64), Vec<usize>> {
    let lo = cloud.positions.iter().fold(DVec3::splat(f64::INFINITY), |lo, p| lo.min(p.as_dvec3()));
    let origin = lo - DVec3::splat(0.5 * voxel);
    let mut groups: BTreeMap<(i64, i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, p) in cloud.positions.iter().enumerate() {
        let r = ((p.as_dvec3() - origin) / voxel).floor();
        groups.entry((r.x as i64, r.y as i64, r.z as i64)).or_default().push(i);
    }
    groups
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// `voxel_down_sample`: one point per occupied voxel (counted independently), never more points than in
    /// the input, each output point the centroid of its voxel's points (so inside that voxel, within the
    /// input's bounding box and within one voxel diagonal of an input point), colours the rounded mean,
    /// labels one of the voxel's labels, output ordered by voxel index.
    #[test]
    fn voxel_down_sample_invariants(cloud in cloud_strategy(300), voxel in 0.002f32..0.5) {
        let down = voxel_down_sample(&cloud, voxel);
        prop_assert!(down.is_ok(), "{:?}", down.err());
        let down = down.unwrap_or_default();
        prop_assert!(down.check_lengths().is_ok());
        prop_assert!(down.len() <= cloud.len());
        let v = f64::from(voxel);
        let groups = voxel_groups(&cloud, v);
        prop_assert_eq!(down.len(), groups.len(), "output count vs distinct occupied voxels");
        prop_assert_eq!(down.labels.is_some(), cloud.labels.is_some());
        prop_assert_eq!(down.instances.is_some(), cloud.instances.is_some());
        if cloud.is_empty() {
            return Ok(());
        }
        let (lo, hi) = cloud.positions.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(p.as_dvec3()), hi.max(p.as_dvec3())),
        );
        let origin = lo - DVec3::splat(0.5 * v);
        // f32 rounding of the output position, relative to the coordinates' magnitude.
        let tol = 1e-6 * (1.0 + lo.abs().max(hi.abs()).max_element());
        let diagonal = v * 3f64.sqrt();
        for (k, ((key, members), out)) in groups.iter().zip(&down.positions).enumerate() {
            let p = out.as_dvec3();
            let n = members.len() as f64;
            let centroid = members.iter().map(|&i| cloud.positions[i].as_dvec3()).sum::<DVec3>() / n;
            prop_assert!((p - centroid).abs().max_element() <= tol, "voxel {key:?}: {p} vs centroid {centroid}");
            let cell_lo = origin + DVec3::new(key.0 as f64, key.1 as f64, key.2 as f64) * v;
            let cell_hi = cell_lo + DVec3::splat(v);
            prop_assert!(
                p.cmpge(cell_lo - DVec3::splat(tol)).all() && p.cmple(cell_hi + DVec3::splat(tol)).all(),
                "voxel {key:?}: {p} outside [{cell_lo}, {cell_hi}]"
            );
            prop_assert!(
                p.cmpge(lo - DVec3::splat(tol)).all() && p.cmple(hi + DVec3::splat(tol)).all(),
                "{p} outside the input's bounding box [{lo}, {hi}]"
            );
            let nearest = cloud.positions.iter().map(|q| q.as_dvec3().distance(p)).fold(f64::INFINITY, f64::min);
            prop_assert!(nearest <= diagonal + tol, "{p} is {nearest} m from every input point (diagonal {diagonal})");
            for c in 0..3 {
                let mean = members.iter().map(|&i| f64::from(cloud.colors[i][c])).sum::<f64>() / n;
                prop_assert_eq!(down.colors[k][c], mean.round() as u8, "voxel {:?} channel {}", key, c);
            }
            if let (Some(out_labels), Some(labels)) = (down.labels.as_ref(), cloud.labels.as_ref()) {
                prop_assert!(members.iter().any(|&i| labels[i] == out_labels[k]));
            }
            if let (Some(out_inst), Some(inst)) = (down.instances.as_ref(), cloud.instances.as_ref()) {
                prop_assert!(members.iter().any(|&i| inst[i] == out_inst[k]));
            }
        }
    }

    /// `remove_statistical_outlier`: never adds points, returns strictly ascending indices into the input
    /// whose selection is the returned cloud, and keeps exactly the points whose brute-force mean k-NN
    /// distance is positive and below `μ + ratio·σ` (points within 1e-6 relative of the threshold excepted).
    #[test]
    fn statistical_outlier_is_an_ascending_subset_with_the_documented_rule(
        cloud in cloud_strategy(200),
        k in 1usize..30,
        ratio in 0.1f32..4.0,
    ) {
        let result = remove_statistical_outlier(&cloud, k, ratio);
        prop_assert!(result.is_ok(), "{:?}", result.err());
        let (kept, indices) = result.unwrap_or_default();
        prop_assert!(kept.len() <= cloud.len());
        prop_assert_eq!(kept.len(), indices.len());
        prop_assert!(indices.windows(2).all(|w| w[0] < w[1]), "not strictly ascending: {:?}", indices);
        prop_assert!(indices.iter().all(|&i| i < cloud.len()));
        prop_assert_eq!(&kept, &cloud.select(&indices));
        // Brute force: mean distance to the k nearest (the point itself included), in f64.
        let n = cloud.len();
        let values: Vec<f64> = cloud
            .positions
            .iter()
            .map(|p| {
                let mut d: Vec<f64> = cloud.positions.iter().map(|q| p.as_dvec3().distance(q.as_dvec3())).collect();
                d.sort_by(f64::total_cmp);
                let kk = k.min(n);
                d[..kk].iter().sum::<f64>() / kk as f64
            })
            .collect();
        let positive: Vec<f64> = values.iter().copied().filter(|&v| v > 0.0).collect();
        let mean = positive.iter().sum::<f64>() / n as f64;
        let sq: f64 = positive.iter().map(|v| (v - mean).powi(2)).sum();
        let threshold = mean + f64::from(ratio) * (sq / (n as f64 - 1.0)).sqrt();
        let is_kept = {
            let mut flags = vec![false; n];
            for &i in &indices {
                flags[i] = true;
            }
            flags
        };
        for (i, &v) in values.iter().enumerate() {
            let margin = 1e-6 * threshold.abs();
            if v == 0.0 || v > threshold + margin || threshold.is_nan() {
                prop_assert!(!is_kept[i], "point {i}: value {v}, threshold {threshold}: kept");
            } else if v < threshold - margin {
                prop_assert!(is_kept[i], "point {i}: value {v}, threshold {threshold}: removed");
            }
        }
    }

    /// `remove_radius_outlier`: never adds points, returns strictly ascending indices whose selection is the
    /// returned cloud, and keeps exactly the points with more than `nb_points` points (themselves included)
    /// strictly within the radius, by brute force in f64. Radii are often lattice multiples, so the
    /// boundary case (a neighbour at exactly the radius) is exercised.
    #[test]
    fn radius_outlier_matches_brute_force(
        cloud in cloud_strategy(200),
        nb_points in 1usize..12,
        radius_steps in 1u32..40,
        on_lattice in any::<bool>(),
        jitter in 0.0f64..1.0,
    ) {
        let radius = if on_lattice {
            f64::from(radius_steps) * f64::from(LATTICE_M)
        } else {
            (f64::from(radius_steps) + jitter) * f64::from(LATTICE_M)
        };
        let result = remove_radius_outlier(&cloud, nb_points, radius);
        prop_assert!(result.is_ok(), "{:?}", result.err());
        let (kept, indices) = result.unwrap_or_default();
        prop_assert!(kept.len() <= cloud.len());
        prop_assert!(indices.windows(2).all(|w| w[0] < w[1]), "not strictly ascending: {:?}", indices);
        prop_assert_eq!(&kept, &cloud.select(&indices));
        let r2 = radius * radius;
        let expected: Vec<usize> = (0..cloud.len())
            .filter(|&i| {
                let p = cloud.positions[i].as_dvec3();
                cloud.positions.iter().filter(|q| p.distance_squared(q.as_dvec3()) < r2).count() > nb_points
            })
            .collect();
        prop_assert_eq!(indices, expected);
    }
}
