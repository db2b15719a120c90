//! The geometric baseline detector: fruit clusters by colour, the MFBB above them by a robust line fit.
//!
//! Input is the stitched, filtered, voxelised cloud in `base` (z up, metres), as [`crate::run_pipeline`] gives it.
//! For each lychee cluster it finds the top of the fruit, fits the stem (MFBB) in a cylinder above it, and puts
//! the picking point on the stem line a fixed height above the fruit top; the line's direction is reported as
//! the detection's `stem_axis_in_base` (none when no stem was found and the point falls back above the axis).

use glam::{Vec2, Vec3};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cluster::euclidean_clusters;
use crate::detection::{Detection, DEFAULT_BOX_SIZE_M};
use crate::observed_cloud::ObservedCloud;

/// Most stem candidates one line fit looks at (the nearest to the cluster axis); bounds the pair search at ~20k.
const MAX_STEM_CANDIDATES: usize = 200;
/// Refinement rounds of the stem line (PCA on inliers, re-select inliers).
const STEM_REFINE_ROUNDS: usize = 3;

/// Parameters of [`GeometricDetector`]. Lengths in metres, colours as sRGB channels normalised to 0..1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GeometricConfig {
    /// Fruit colour rule: a point is fruit when `r > fruit_red_over_green · g`, `r > fruit_red_over_blue · b` and
    /// `r > fruit_min_red`. Ratios do not change under Lambert shading, so the rule holds in shadow: ripe lychee
    /// (≈ 150–210, 20–60, 30–70) has r/g ≥ 2.5, twigs and MFBB (≈ 110–150, 70–100, 45–70) have r/g ≤ 2.15.
    /// Default 2.2.
    pub fruit_red_over_green: f32,
    /// See `fruit_red_over_green`. Default 1.6.
    pub fruit_red_over_blue: f32,
    /// See `fruit_red_over_green`; rejects near-black points whose ratios are noise. Default 0.25.
    pub fruit_min_red: f32,
    /// Euclidean clustering tolerance for fruit points, metres. Default 0.02 (two voxels at 1 cm).
    pub cluster_tolerance_m: f32,
    /// Fruit clusters with fewer points are ignored. Default 25 (a few fruit at 1 cm voxels).
    pub min_cluster_points: usize,
    /// Fruit clusters with more points are ignored (as PCL does). Default 1,000,000.
    pub max_cluster_points: usize,
    /// Two fruit clusters are merged (one lychee cluster split by an occluder) when their horizontal bounding
    /// boxes overlap by at least this fraction of the smaller one's area and their vertical gap is at most
    /// `merge_max_vertical_gap_m`. Default 0.5.
    pub merge_min_overlap: f32,
    /// See `merge_min_overlap`, metres. Default 0.05.
    pub merge_max_vertical_gap_m: f32,
    /// The cluster top is the z of its `top_rank`-th highest fruit point (1 = the highest), so that one stray
    /// point does not lift it. Default 3.
    pub top_rank: usize,
    /// Fruit points within this depth below the top define the cluster axis (their xy centroid), metres.
    /// Default 0.03 (about the top fruit).
    pub top_band_m: f32,
    /// Stem candidates are non-fruit points from the cluster top up to this height above it, metres.
    /// Default 0.12 (the MFBB reaches its branch node 6–12 cm above the cluster).
    pub stem_search_height_m: f32,
    /// ... and within this horizontal distance of the cluster axis, metres. Default 0.05.
    pub stem_search_radius_m: f32,
    /// A candidate is on the stem line when within this distance of it, metres. Default 0.008.
    pub stem_inlier_distance_m: f32,
    /// A stem needs at least this many inliers. Default 4.
    pub stem_min_points: usize,
    /// A stem's inliers must span at least this height, metres. Default 0.02.
    pub stem_min_span_m: f32,
    /// A stem may lean at most this far from vertical, degrees (the MFBB leans up to ~25°). Default 35.
    pub stem_max_tilt_deg: f32,
    /// A stem's lowest inlier must be at most this high above the cluster top, metres: the MFBB starts at the top
    /// fruit-stalk junction, so a line found only higher up is more likely the parent branch. Default 0.05.
    pub stem_max_start_above_top_m: f32,
    /// Height of the picking point above the cluster top, metres. Default 0.05, matching the scene generator's
    /// default geometry: the top fruit-stalk junction sits 0–1.5 cm above the highest fruit and the picking point
    /// 4 cm above the junction.
    pub pick_height_above_fruit_top_m: f32,
    /// Box full sizes, metres, axis-aligned in `base`, centred on the picking point. Default 0.02 × 0.02 × 0.04.
    pub box_size_m: [f32; 3],
    /// Cluster size at which the cluster term of the score is 0.5, points. Default 40.
    pub score_cluster_half_points: f32,
    /// Stem inlier count at which the stem term of the score is 0.5, points. Default 6.
    pub score_stem_half_points: f32,
    /// Score factor of a detection without a stem (point straight above the top). Default 0.3.
    pub fallback_score_factor: f32,
    /// Of two detections whose picking points are closer than this, the lower-scored one is dropped, metres.
    /// Default 0.04.
    pub nms_radius_m: f32,
    /// Detections scoring below this are dropped. Default 0.2: in simulated three-view captures the
    /// detections below it came from small red blobs (colour bled onto bark behind fruit edges whose depth
    /// pixels were invalidated), not from clusters.
    pub min_score: f32,
}

impl Default for GeometricConfig {
    fn default() -> Self {
        Self {
            fruit_red_over_green: 2.2,
            fruit_red_over_blue: 1.6,
            fruit_min_red: 0.25,
            cluster_tolerance_m: 0.02,
            min_cluster_points: 25,
            max_cluster_points: 1_000_000,
            merge_min_overlap: 0.5,
            merge_max_vertical_gap_m: 0.05,
            top_rank: 3,
            top_band_m: 0.03,
            stem_search_height_m: 0.12,
            stem_search_radius_m: 0.05,
            stem_inlier_distance_m: 0.008,
            stem_min_points: 4,
            stem_min_span_m: 0.02,
            stem_max_tilt_deg: 35.0,
            stem_max_start_above_top_m: 0.05,
            pick_height_above_fruit_top_m: 0.05,
            box_size_m: DEFAULT_BOX_SIZE_M,
            score_cluster_half_points: 40.0,
            score_stem_half_points: 6.0,
            fallback_score_factor: 0.3,
            nms_radius_m: 0.04,
            min_score: 0.2,
        }
    }
}

impl GeometricConfig {
    /// Whether a colour (sRGB 0..255) is fruit by the ratio rule of `fruit_red_over_green`.
    pub fn is_fruit(&self, rgb: [u8; 3]) -> bool {
        let [r, g, b] = rgb.map(|c| f32::from(c) / 255.0);
        r > self.fruit_min_red && r > self.fruit_red_over_green * g && r > self.fruit_red_over_blue * b
    }
}

/// The geometric baseline detector.
///
/// ```
/// use detector::{GeometricDetector, ObservedCloud};
/// let detector = GeometricDetector::default();
/// assert!(detector.detect(&ObservedCloud::default()).is_empty());
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GeometricDetector {
    /// Its parameters.
    pub config: GeometricConfig,
}

/// A straight line: a point on it and a unit direction pointing up (`direction.z > 0`).
#[derive(Clone, Copy, Debug)]
struct Line {
    point: Vec3,
    direction: Vec3,
}

impl Line {
    fn distance(&self, p: Vec3) -> f32 {
        (p - self.point).cross(self.direction).length()
    }

    /// The point of the line at height `z` (the direction is never horizontal here).
    fn at_z(&self, z: f32) -> Vec3 {
        self.point + self.direction * ((z - self.point.z) / self.direction.z)
    }
}

/// A fitted stem: its line, inlier count and RMS distance of the inliers to the line.
struct Stem {
    line: Line,
    inliers: usize,
    rms_m: f32,
}

impl GeometricDetector {
    /// A detector with the given parameters.
    #[must_use]
    pub fn new(config: GeometricConfig) -> Self {
        Self { config }
    }

    /// Detects picking points in a cloud in `base` (z up). Returns detections by descending score (ties by
    /// position), deterministic for any thread count; empty when there is no fruit.
    ///
    /// Per cluster, the score is `cluster · (0.5 + 0.5 · stem)` with a fitted stem and
    /// `cluster · fallback_score_factor` without, where `cluster = n / (n + score_cluster_half_points)` for `n`
    /// fruit points and `stem = m / (m + score_stem_half_points) · (1 − 0.5 · rms / stem_inlier_distance_m)` for
    /// `m` stem inliers at RMS distance `rms`. So it lies in (0, 1), grows with the evidence, and a stem-backed
    /// detection outranks a fallback one of the same cluster size.
    pub fn detect(&self, cloud_in_base: &ObservedCloud) -> Vec<Detection> {
        let cfg = &self.config;
        let n = cloud_in_base.len();
        let positions = cloud_in_base.positions();
        let colors = cloud_in_base.colors();
        let mut fruit = Vec::new();
        let mut other = Vec::new();
        for i in 0..n {
            if !positions[i].is_finite() {
                continue;
            }
            if cfg.is_fruit(colors[i]) {
                fruit.push(i);
            } else {
                other.push(positions[i]);
            }
        }
        if fruit.is_empty() {
            return Vec::new();
        }
        let fruit_positions: Vec<Vec3> = fruit.iter().map(|&i| positions[i]).collect();
        let clusters = euclidean_clusters(
            &fruit_positions,
            cfg.cluster_tolerance_m,
            cfg.min_cluster_points.max(1),
            cfg.max_cluster_points,
        );
        let clusters: Vec<Vec<Vec3>> = self
            .merge_split_clusters(&fruit_positions, clusters)
            .into_iter()
            .map(|c| c.into_iter().map(|k| fruit_positions[k]).collect())
            .collect();

        let mut detections: Vec<Detection> =
            clusters.par_iter().filter_map(|cluster| self.detect_cluster(cluster, &other)).collect();
        sort_detections(&mut detections);
        let mut kept: Vec<Detection> = Vec::with_capacity(detections.len());
        for det in detections {
            let p = Vec3::from_array(det.picking_point_in_base);
            let suppressed =
                kept.iter().any(|k| Vec3::from_array(k.picking_point_in_base).distance(p) < cfg.nms_radius_m);
            if !suppressed && det.score >= cfg.min_score {
                kept.push(det);
            }
        }
        kept
    }

    /// Merges fruit clusters that are pieces of one lychee cluster (see `merge_min_overlap`); keeps the order by
    /// lowest point index, indices ascending.
    fn merge_split_clusters(&self, positions: &[Vec3], clusters: Vec<Vec<usize>>) -> Vec<Vec<usize>> {
        let cfg = &self.config;
        let bounds: Vec<(Vec3, Vec3)> = clusters
            .iter()
            .map(|c| {
                c.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &k| {
                    (lo.min(positions[k]), hi.max(positions[k]))
                })
            })
            .collect();
        // Union-find with the root always the lower cluster index.
        let mut parent: Vec<usize> = (0..clusters.len()).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for a in 0..clusters.len() {
            for b in a + 1..clusters.len() {
                let ((lo_a, hi_a), (lo_b, hi_b)) = (bounds[a], bounds[b]);
                let overlap =
                    (hi_a.truncate().min(hi_b.truncate()) - lo_a.truncate().max(lo_b.truncate())).max(Vec2::ZERO);
                let area = |lo: Vec3, hi: Vec3| ((hi.x - lo.x) * (hi.y - lo.y)).max(1e-8);
                let smaller = area(lo_a, hi_a).min(area(lo_b, hi_b));
                let vertical_gap = (lo_a.z.max(lo_b.z) - hi_a.z.min(hi_b.z)).max(0.0);
                if overlap.x * overlap.y >= cfg.merge_min_overlap * smaller
                    && vertical_gap <= cfg.merge_max_vertical_gap_m
                {
                    let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                    parent[ra.max(rb)] = ra.min(rb);
                }
            }
        }
        let mut merged: Vec<Vec<usize>> = vec![Vec::new(); clusters.len()];
        for (i, cluster) in clusters.into_iter().enumerate() {
            let r = root(&mut parent, i);
            merged[r].extend(cluster);
        }
        merged
            .into_iter()
            .filter(|c| !c.is_empty())
            .map(|mut c| {
                c.sort_unstable();
                c
            })
            .collect()
    }

    /// One detection for one fruit cluster (positions in `base`), or `None` when it has too few points.
    fn detect_cluster(&self, cluster: &[Vec3], other: &[Vec3]) -> Option<Detection> {
        let cfg = &self.config;
        if cluster.is_empty() {
            return None;
        }
        let mut heights: Vec<f32> = cluster.iter().map(|p| p.z).collect();
        heights.sort_by(|a, b| b.total_cmp(a));
        let top_z = heights[(cfg.top_rank.max(1) - 1).min(heights.len() - 1)];
        let (sum, count) = cluster
            .iter()
            .filter(|p| p.z >= top_z - cfg.top_band_m)
            .fold((Vec2::ZERO, 0usize), |(s, n), p| (s + p.truncate(), n + 1));
        let axis_xy = sum / count.max(1) as f32;
        let pick_z = top_z + cfg.pick_height_above_fruit_top_m;

        let cluster_term = cluster.len() as f32 / (cluster.len() as f32 + cfg.score_cluster_half_points.max(1e-6));
        let stem = self.fit_stem(axis_xy, top_z, other);
        let stem_pick = stem.as_ref().and_then(|s| {
            let p = s.line.at_z(pick_z);
            (p.truncate().distance(axis_xy) <= cfg.stem_search_radius_m).then_some((p, s))
        });
        // The fitted line's direction is the stem estimate the cut test aligns the jaws with; the fallback has none.
        let (picking_point, score, stem_axis) = match stem_pick {
            Some((p, s)) => {
                let support = s.inliers as f32 / (s.inliers as f32 + cfg.score_stem_half_points.max(1e-6));
                let tightness = 1.0 - 0.5 * (s.rms_m / cfg.stem_inlier_distance_m).clamp(0.0, 1.0);
                (p, cluster_term * (0.5 + 0.5 * support * tightness), Some(s.line.direction))
            }
            None => (axis_xy.extend(pick_z), cluster_term * cfg.fallback_score_factor, None),
        };
        if !picking_point.is_finite() || score.is_nan() || score <= 0.0 {
            return None;
        }
        Some(Detection {
            picking_point_in_base: picking_point.to_array(),
            box_center_in_base: picking_point.to_array(),
            box_size_m: cfg.box_size_m,
            score: score.min(1.0),
            stem_axis_in_base: stem_axis.filter(|d| d.is_finite()).map(|d| d.to_array()),
        })
    }

    /// Fits the stem above a cluster: a deterministic RANSAC over all candidate pairs (most inliers, then least
    /// summed distance), refined by PCA on the inliers. `None` when no line meets the support, span and tilt rules.
    fn fit_stem(&self, axis_xy: Vec2, top_z: f32, other: &[Vec3]) -> Option<Stem> {
        let cfg = &self.config;
        let mut candidates: Vec<(f32, usize)> = other
            .iter()
            .enumerate()
            .filter(|(_, p)| p.z > top_z && p.z <= top_z + cfg.stem_search_height_m)
            .map(|(i, p)| (p.truncate().distance(axis_xy), i))
            .filter(|(d, _)| *d <= cfg.stem_search_radius_m)
            .collect();
        if candidates.len() < cfg.stem_min_points.max(2) {
            return None;
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        candidates.truncate(MAX_STEM_CANDIDATES);
        let points: Vec<Vec3> = candidates.iter().map(|&(_, i)| other[i]).collect();
        let min_cos_tilt = cfg.stem_max_tilt_deg.to_radians().cos();
        let inlier_d = cfg.stem_inlier_distance_m;

        let max_start_z = top_z + cfg.stem_max_start_above_top_m;
        // (inlier count, summed inlier distance, lowest inlier z).
        let evaluate = |line: &Line| -> (usize, f32, f32) {
            points.iter().fold((0, 0.0, f32::INFINITY), |(n, s, lo), &p| {
                let d = line.distance(p);
                if d <= inlier_d {
                    (n + 1, s + d, lo.min(p.z))
                } else {
                    (n, s, lo)
                }
            })
        };
        let mut best: Option<(Line, usize, f32)> = None;
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                let Some(mut direction) = (points[j] - points[i]).try_normalize() else {
                    continue;
                };
                if direction.z < 0.0 {
                    direction = -direction;
                }
                if direction.z < min_cos_tilt || points[i].distance(points[j]) < 0.5 * cfg.stem_min_span_m {
                    continue;
                }
                let line = Line { point: points[i], direction };
                let (n, s, lo) = evaluate(&line);
                if lo > max_start_z {
                    continue;
                }
                let better = match best {
                    None => true,
                    Some((_, bn, bs)) => n > bn || (n == bn && s < bs),
                };
                if better {
                    best = Some((line, n, s));
                }
            }
        }
        let (mut line, _, _) = best?;
        for _ in 0..STEM_REFINE_ROUNDS {
            let inliers: Vec<Vec3> = points.iter().copied().filter(|&p| line.distance(p) <= inlier_d).collect();
            match principal_line(&inliers) {
                Some(refined)
                    if refined.direction.z >= min_cos_tilt && {
                        let (n, _, lo) = evaluate(&refined);
                        n >= inliers.len() && lo <= max_start_z
                    } =>
                {
                    line = refined;
                }
                _ => break,
            }
        }
        let inliers: Vec<Vec3> = points.iter().copied().filter(|&p| line.distance(p) <= inlier_d).collect();
        let (lo, hi) =
            inliers.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.z), hi.max(p.z)));
        if inliers.len() < cfg.stem_min_points.max(2) || hi - lo < cfg.stem_min_span_m || lo > max_start_z {
            return None;
        }
        let rms_m = (inliers.iter().map(|&p| line.distance(p).powi(2)).sum::<f32>() / inliers.len() as f32).sqrt();
        Some(Stem { line, inliers: inliers.len(), rms_m })
    }
}

/// The least-squares line through points: their centroid and principal axis (pointing up).
fn principal_line(points: &[Vec3]) -> Option<Line> {
    if points.len() < 2 {
        return None;
    }
    let centroid = points.iter().copied().sum::<Vec3>() / points.len() as f32;
    let mut covariance = Matrix3::<f64>::zeros();
    for p in points {
        let d = (*p - centroid).as_dvec3();
        let v = Vector3::new(d.x, d.y, d.z);
        covariance += v * v.transpose();
    }
    let eigen = SymmetricEigen::new(covariance);
    let (k, _) = eigen.eigenvalues.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let axis = eigen.eigenvectors.column(k);
    let mut direction = Vec3::new(axis[0] as f32, axis[1] as f32, axis[2] as f32).try_normalize()?;
    if direction.z < 0.0 {
        direction = -direction;
    }
    Some(Line { point: centroid, direction })
}

/// Sorts by descending score, then ascending position, so equal scores have a fixed order.
fn sort_detections(detections: &mut [Detection]) {
    detections.sort_by(|a, b| {
        b.score.total_cmp(&a.score).then_with(|| {
            let (pa, pb) = (a.picking_point_in_base, b.picking_point_in_base);
            pa[0].total_cmp(&pb[0]).then(pa[1].total_cmp(&pb[1])).then(pa[2].total_cmp(&pb[2]))
        })
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::voxel::voxel_down_sample;
    use crate::point_cloud::PointCloud;

    const FRUIT_RGB: [f32; 3] = [180.0, 40.0, 50.0];
    const STEM_RGB: [f32; 3] = [130.0, 85.0, 55.0];

    fn shaded(rgb: [f32; 3], shade: f32) -> [u8; 3] {
        rgb.map(|c| (c * shade).round() as u8)
    }

    /// Points on a sphere every ~4 mm (Fibonacci lattice), shaded by a light from above.
    fn add_fruit(cloud: &mut PointCloud, center: Vec3, radius_m: f32) {
        let n = (4.0 * std::f32::consts::PI * radius_m * radius_m / (0.004 * 0.004)).ceil() as usize;
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f32;
            let normal = Vec3::new(r * a.cos(), r * a.sin(), z);
            cloud.push(center + normal * radius_m, shaded(FRUIT_RGB, 0.5 + 0.5 * normal.z.max(0.0)));
        }
    }

    /// A stem: a line of points every 3 mm from `bottom` along `direction` for `length_m`, thickened to a 6 mm rod.
    fn add_stem(cloud: &mut PointCloud, bottom: Vec3, direction: Vec3, length_m: f32) {
        let steps = (length_m / 0.003) as usize;
        for s in 0..=steps {
            let p = bottom + direction * (s as f32 * 0.003);
            for (k, off) in [Vec3::ZERO, Vec3::X * 0.003, Vec3::Y * 0.003, -Vec3::X * 0.003].iter().enumerate() {
                cloud.push(p + *off, shaded(STEM_RGB, 0.6 + 0.1 * k as f32));
            }
        }
    }

    /// A cluster of 7 fruit of 15 mm radius whose highest fruit top is at `top`, with a stem leaning by
    /// `lean_deg` towards +x starting 1 cm above the top. Returns the expected picking point.
    fn add_cluster(cloud: &mut PointCloud, top: Vec3, lean_deg: f32, with_stem: bool) -> Vec3 {
        let r = 0.015;
        let c0 = top - Vec3::Z * r;
        let offsets = [
            Vec3::ZERO,
            Vec3::new(0.028, 0.0, -0.02),
            Vec3::new(-0.028, 0.0, -0.022),
            Vec3::new(0.0, 0.028, -0.025),
            Vec3::new(0.0, -0.028, -0.024),
            Vec3::new(0.012, 0.01, -0.05),
            Vec3::new(-0.01, -0.012, -0.055),
        ];
        for o in offsets {
            add_fruit(cloud, c0 + o, r);
        }
        let lean = lean_deg.to_radians();
        let direction = Vec3::new(lean.sin(), 0.0, lean.cos());
        let junction = top + Vec3::Z * 0.01;
        if with_stem {
            add_stem(cloud, junction, direction, 0.09);
        }
        // On the stem line at 0.05 m above the fruit top.
        junction + direction * (0.04 / direction.z)
    }

    fn detect(cloud: &PointCloud) -> Vec<Detection> {
        let voxelised = voxel_down_sample(cloud, 0.01).expect("voxels");
        GeometricDetector::default().detect(&ObservedCloud::from_cloud(&voxelised).expect("observed"))
    }

    #[test]
    fn picking_point_on_a_vertical_stem() {
        let mut cloud = PointCloud::new();
        let expected = add_cluster(&mut cloud, Vec3::new(0.4, -0.1, 1.2), 0.0, true);
        let dets = detect(&cloud);
        assert_eq!(dets.len(), 1, "{dets:?}");
        let p = Vec3::from_array(dets[0].picking_point_in_base);
        assert!(p.distance(expected) < 0.01, "picking point {p} vs expected {expected}");
        assert!(dets[0].score > 0.3 && dets[0].score <= 1.0);
        assert_eq!(dets[0].box_center_in_base, dets[0].picking_point_in_base);
        assert_eq!(dets[0].box_size_m, [0.02, 0.02, 0.04]);
    }

    #[test]
    fn picking_point_follows_a_leaning_stem() {
        let mut cloud = PointCloud::new();
        let expected = add_cluster(&mut cloud, Vec3::new(0.0, 0.3, 0.9), 22.0, true);
        let dets = detect(&cloud);
        assert_eq!(dets.len(), 1, "{dets:?}");
        let p = Vec3::from_array(dets[0].picking_point_in_base);
        assert!(p.distance(expected) < 0.01, "picking point {p} vs expected {expected}");
        // The fitted line's direction comes with it: up, leaning ~22° towards +x.
        let axis = Vec3::from_array(dets[0].stem_axis_in_base.expect("stem direction"));
        let lean = 22f32.to_radians();
        let truth = Vec3::new(lean.sin(), 0.0, lean.cos());
        assert!((axis.length() - 1.0).abs() < 1e-4);
        assert!(axis.angle_between(truth) < 5f32.to_radians(), "axis {axis}");
    }

    #[test]
    fn no_stem_falls_back_with_lower_score() {
        let mut with = PointCloud::new();
        add_cluster(&mut with, Vec3::new(0.0, 0.0, 1.0), 0.0, true);
        let mut without = PointCloud::new();
        let top = Vec3::new(0.0, 0.0, 1.0);
        add_cluster(&mut without, top, 0.0, false);
        let a = detect(&with);
        let b = detect(&without);
        assert_eq!((a.len(), b.len()), (1, 1));
        assert!(b[0].score < a[0].score);
        assert!(a[0].stem_axis_in_base.is_some() && b[0].stem_axis_in_base.is_none());
        let p = Vec3::from_array(b[0].picking_point_in_base);
        assert!((p.z - (top.z + 0.05)).abs() < 0.01, "fallback height {}", p.z);
        assert!(p.truncate().distance(top.truncate()) < 0.015);
    }

    #[test]
    fn a_line_far_above_the_top_is_not_the_stem() {
        let mut cloud = PointCloud::new();
        let top = Vec3::new(0.0, 0.0, 1.0);
        add_cluster(&mut cloud, top, 0.0, false);
        // A vertical twig 3 cm to the side, from 7 to 12 cm above the fruit: the parent branch's side shoot.
        add_stem(&mut cloud, top + Vec3::new(0.03, 0.0, 0.07), Vec3::Z, 0.05);
        let dets = detect(&cloud);
        assert_eq!(dets.len(), 1);
        let p = Vec3::from_array(dets[0].picking_point_in_base);
        assert!(p.truncate().distance(top.truncate()) < 0.015, "fell back to the axis: {p}");
    }

    #[test]
    fn two_clusters_sorted_and_deterministic() {
        let mut cloud = PointCloud::new();
        let e1 = add_cluster(&mut cloud, Vec3::new(0.0, 0.0, 1.0), 0.0, true);
        let e2 = add_cluster(&mut cloud, Vec3::new(0.3, 0.0, 1.1), 10.0, false);
        let dets = detect(&cloud);
        assert_eq!(dets.len(), 2, "{dets:?}");
        assert!(dets[0].score >= dets[1].score);
        assert!(Vec3::from_array(dets[0].picking_point_in_base).distance(e1) < 0.01);
        assert!(Vec3::from_array(dets[1].picking_point_in_base).distance(e2) < 0.03);
        assert_eq!(detect(&cloud), dets);
    }

    #[test]
    fn nothing_from_empty_or_green_clouds() {
        assert!(GeometricDetector::default().detect(&ObservedCloud::default()).is_empty());
        let mut green = PointCloud::new();
        for i in 0..2000 {
            let p = Vec3::new((i % 20) as f32 * 0.005, ((i / 20) % 10) as f32 * 0.005, (i / 200) as f32 * 0.005);
            green.push(p, [60, 150, 50]);
        }
        assert!(detect(&green).is_empty());
        // Stems alone are not fruit either.
        let mut stems = PointCloud::new();
        add_stem(&mut stems, Vec3::ZERO, Vec3::Z, 0.2);
        assert!(detect(&stems).is_empty());
        // NaN points do not panic (a cloud whose arrays differ in length cannot be observed at all).
        let bad =
            ObservedCloud::new(vec![Vec3::NAN, Vec3::ZERO], vec![[200, 40, 50], [30, 120, 40]]).expect("observed");
        assert!(GeometricDetector::default().detect(&bad).is_empty());
    }

    #[test]
    fn fruit_colour_rule_is_shading_invariant() {
        let cfg = GeometricConfig::default();
        for shade in [0.5, 0.75, 1.0] {
            for rgb in [[150.0, 60.0, 70.0], [210.0, 20.0, 30.0], [180.0, 40.0, 50.0]] {
                assert!(cfg.is_fruit(shaded(rgb, shade)), "{rgb:?} x {shade}");
            }
            for rgb in [[110.0, 70.0, 45.0], [150.0, 100.0, 70.0], [150.0, 70.0, 45.0], [60.0, 150.0, 50.0]] {
                assert!(!cfg.is_fruit(shaded(rgb, shade)), "{rgb:?} x {shade}");
            }
        }
    }
}
