//! Inference: FCAF3D's test procedure with a 3D NMS. Per level and sample the score of a location is
//! `sigmoid(cls) · sigmoid(centerness)` (TR3D, without centerness: `sigmoid(cls)`); the `top_k_per_level` best above the threshold become boxes
//! (location ± predicted face distances), then greedy axis-aligned 3D NMS (not mmdet3d's bird's-eye one:
//! picking points stack vertically) at `nms_iou`. The picking point is the box centre. A picking-point network
//! ([`super::Target::Point`]) predicts the point itself (location + offset); its box is the DESIGN box
//! ([`detector::DEFAULT_BOX_SIZE_M`]) around it, its NMS may suppress by distance (`nms_radius_m`), and a kept
//! point may be fused with the good candidates around it (`fuse_radius_m`).

use super::boxes::{distance2, Aabb};
use super::config::{InferenceConfig, FUSE_MIN_RELATIVE_SCORE};
use super::neck_head::{level_to_host, location_m, LevelOutput, Regression};
use crate::error::LearnedError;
use detector::Detection;
use detector::DEFAULT_BOX_SIZE_M;

/// `1 / (1 + e^{−x})` on a scalar.
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Greedy NMS: indices of `boxes` kept, by descending `scores` (ties: lower index first), dropping every box
/// whose axis-aligned 3D IoU with a kept one exceeds `iou`.
pub fn nms_3d(boxes: &[Aabb], scores: &[f32], iou: f32) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len().min(scores.len())).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept.iter().all(|&k| boxes[k].iou(&boxes[i]) <= iou) {
            kept.push(i);
        }
    }
    kept
}

/// Greedy NMS by distance: indices of `points` kept, by descending `scores` (ties: lower index first),
/// dropping every point within `radius_m` of a kept one.
pub fn nms_radius(points: &[[f32; 3]], scores: &[f32], radius_m: f32) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len().min(scores.len())).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let r2 = radius_m * radius_m;
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept.iter().all(|&k| distance2(points[k], points[i]) > r2) {
            kept.push(i);
        }
    }
    kept
}

/// The score-weighted mean of the centres of `boxes` within `radius_m` of box `kept` that score at least
/// [`FUSE_MIN_RELATIVE_SCORE`] of its score (`kept` among them), metres.
fn fused_point(boxes: &[Aabb], scores: &[f32], kept: usize, radius_m: f32) -> [f32; 3] {
    let c = boxes[kept].center_m;
    let (mut weight, mut sum) = (0.0f64, [0.0f64; 3]);
    for (b, &s) in boxes.iter().zip(scores) {
        if distance2(b.center_m, c) <= radius_m * radius_m && s >= FUSE_MIN_RELATIVE_SCORE * scores[kept] {
            weight += f64::from(s);
            for (total, &x) in sum.iter_mut().zip(&b.center_m) {
                *total += f64::from(s) * f64::from(x);
            }
        }
    }
    if weight > 0.0 {
        [(sum[0] / weight) as f32, (sum[1] / weight) as f32, (sum[2] / weight) as f32]
    } else {
        c
    }
}

/// Detections per sample (`batch_size` lists, each by descending score) from the head outputs of
/// [`super::Fcaf3d::forward`] (run with `train = false`), locations at voxel size `voxel_m`. Boxes and
/// picking points in metres, in the cloud's frame (`base` for stitched clouds).
pub fn detect(
    levels: &[LevelOutput],
    config: &InferenceConfig,
    voxel_m: f32,
    batch_size: usize,
) -> Result<Vec<Vec<Detection>>, LearnedError> {
    let mut cands: Vec<(Vec<Aabb>, Vec<f32>)> = vec![(Vec::new(), Vec::new()); batch_size];
    for level in levels {
        let (cls, ctr, dist) = level_to_host(level)?;
        let mut per_sample: Vec<Vec<(f32, usize)>> = vec![Vec::new(); batch_size];
        for (r, c) in level.coords.coords().iter().enumerate() {
            let b = c[0] as usize;
            if b >= batch_size {
                return Err(LearnedError::Sparse {
                    operation: "detect",
                    reason: format!("sample {b} ≥ batch size {batch_size}"),
                });
            }
            // TR3D's head has no centerness: its score is the class probability alone.
            let s = sigmoid(cls[r]) * ctr.get(r).map_or(1.0, |&c| sigmoid(c));
            if s.is_finite() && s >= config.score_threshold {
                per_sample[b].push((s, r));
            }
        }
        for (b, mut rows) in per_sample.into_iter().enumerate() {
            rows.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            rows.truncate(config.top_k_per_level);
            for (s, r) in rows {
                let p = location_m(&level.coords.coords()[r], level.stride, voxel_m);
                let d = &dist[r];
                let bx = match &level.regression {
                    Regression::FaceDistances(_) => Aabb::from_min_max(
                        [p[0] - d[0], p[1] - d[2], p[2] - d[4]],
                        [p[0] + d[1], p[1] + d[3], p[2] + d[5]],
                    ),
                    Regression::Offsets(_) => {
                        Aabb { center_m: [p[0] + d[0], p[1] + d[1], p[2] + d[2]], size_m: DEFAULT_BOX_SIZE_M }
                    }
                    Regression::CenterSize(_) => {
                        Aabb { center_m: [p[0] + d[0], p[1] + d[1], p[2] + d[2]], size_m: [d[3], d[4], d[5]] }
                    }
                };
                cands[b].0.push(bx);
                cands[b].1.push(s);
            }
        }
    }
    Ok(cands
        .into_iter()
        .map(|(boxes, scores)| {
            let kept = match config.nms_radius_m {
                Some(radius) => nms_radius(&boxes.iter().map(|b| b.center_m).collect::<Vec<_>>(), &scores, radius),
                None => nms_3d(&boxes, &scores, config.nms_iou),
            };
            kept.into_iter()
                .map(|i| {
                    let point = match config.fuse_radius_m {
                        Some(radius) => fused_point(&boxes, &scores, i, radius),
                        None => boxes[i].center_m,
                    };
                    Detection {
                        picking_point_in_base: point,
                        box_center_in_base: point,
                        box_size_m: boxes[i].size_m,
                        score: scores[i],
                        stem_axis_in_base: None,
                    }
                })
                .collect()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fusion_weights_the_good_candidates_within_the_radius() {
        let at = |z: f32| Aabb { center_m: [0.0, 0.0, z], size_m: DEFAULT_BOX_SIZE_M };
        // Kept (1.0); joins (0.6); too far (0.9 at 3 cm); too weak (0.4 < half of 1.0).
        let boxes = [at(0.0), at(0.01), at(0.03), at(0.005)];
        let scores = [1.0, 0.6, 0.9, 0.4];
        let p = fused_point(&boxes, &scores, 0, 0.02);
        assert!((p[2] - 0.006 / 1.6).abs() < 1e-6, "{p:?}");
        assert_eq!(fused_point(&boxes[..1], &scores[..1], 0, 0.02), [0.0, 0.0, 0.0]);
    }
    use crate::fcaf3d::{voxelize, Fcaf3d, Fcaf3dConfig};
    use crate::sparse::CoordinateManager;

    #[test]
    fn fcaf3d_nms_is_3d_not_birds_eye() {
        let a = Aabb { center_m: [0.0, 0.0, 0.0], size_m: [0.02, 0.02, 0.04] };
        let above = Aabb { center_m: [0.0, 0.0, 0.05], ..a };
        let overlapping = Aabb { center_m: [0.0, 0.0, 0.005], ..a };
        let kept = nms_3d(&[a, above, overlapping], &[0.9, 0.8, 0.85], 0.5);
        assert_eq!(kept, vec![0, 1]);
    }

    #[test]
    fn fcaf3d_detect_returns_sorted_boxes_in_metres() {
        let config = Fcaf3dConfig { channels: [8, 8, 8, 8], stem_channels: 8, head_channels: 8, ..Fcaf3dConfig::cpu() };
        let model = Fcaf3d::new(config).expect("model");
        let points: Vec<(u32, [f32; 3])> =
            (0..600).map(|i| (i % 2, [0.002 * (i % 50) as f32, 0.003 * (i / 50) as f32, 0.4])).collect();
        let xs = voxelize(&points, &vec![[150, 60, 60]; points.len()], 0.01).expect("voxels");
        let levels = model.forward(&xs, &CoordinateManager::new(), false).expect("forward");
        // The untrained class prior is 0.01 and centerness 0.5: a threshold of 0 keeps everything.
        let inf = InferenceConfig {
            score_threshold: 0.0,
            top_k_per_level: 50,
            nms_iou: 0.5,
            nms_radius_m: None,
            fuse_radius_m: None,
        };
        let dets = detect(&levels, &inf, 0.01, 2).expect("detect");
        assert_eq!(dets.len(), 2);
        for d in &dets {
            assert!(!d.is_empty());
            assert!(d.windows(2).all(|w| w[0].score >= w[1].score));
            for det in d {
                assert!(det.box_size_m.iter().all(|&s| s > 0.0 && s < 5.0));
                assert!((det.picking_point_in_base[2] - 0.4).abs() < 1.0);
            }
        }
        assert!(detect(&levels, &InferenceConfig::default(), 0.01, 2).expect("detect").iter().all(|d| d.is_empty()));
    }
}
