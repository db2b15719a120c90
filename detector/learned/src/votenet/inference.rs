//! VoteNet's test procedure (`VoteHead.get_bboxes` with ScanNet's test config): per proposal the object
//! probability (softmax of the objectness) is the score, the box is the predicted centre with the template size
//! scaled by the residual, boxes holding at most [`MIN_POINTS_IN_BOX`] of the input points are dropped as empty,
//! proposals above the score threshold go through an axis-aligned 3D NMS (IoU 0.25); the picking point is the box
//! centre.

use super::model::VoteNetOutput;
use crate::error::LearnedError;
use crate::fcaf3d::inference::nms_3d;
use crate::fcaf3d::{Aabb, InferenceConfig};
use crate::tensors::tensor_err;
use detector::Detection;

/// A box must hold more input points than this to be kept (mmdetection3d's `VoteHead.multiclass_nms_single`:
/// `points_in_boxes_all(points).sum() > 5`, before its NMS).
pub const MIN_POINTS_IN_BOX: usize = 5;

/// ScanNet's VoteNet test settings: NMS IoU 0.25, score threshold 0.05 (`top_k_per_level` unused: every
/// proposal is a candidate).
#[must_use]
pub fn inference_config() -> InferenceConfig {
    InferenceConfig { nms_iou: 0.25, score_threshold: 0.05, ..InferenceConfig::default() }
}

/// Detections per scene of `out` (run with `train = false` and seed sampling on `inputs[b]`, the points scene `b`
/// was sampled to), best first; `template` is the size template, metres.
pub fn detect(
    out: &VoteNetOutput,
    inputs: &[Vec<[f32; 3]>],
    config: &InferenceConfig,
    template: [f32; 3],
) -> Result<Vec<Vec<Detection>>, LearnedError> {
    if inputs.len() != out.proposals.batch_size() {
        return Err(LearnedError::Sparse {
            operation: "votenet::detect",
            reason: format!("{} input scenes for {} scenes of proposals", inputs.len(), out.proposals.batch_size()),
        });
    }
    let t = tensor_err("votenet::detect");
    let obj = out.objectness.to_vec2::<f32>().map_err(&t)?;
    let centers = out.centers.to_vec2::<f32>().map_err(&t)?;
    let res = out.size_residuals.to_vec2::<f32>().map_err(&t)?;
    let mut all = Vec::with_capacity(out.proposals.batch_size());
    for (b, input) in inputs.iter().enumerate() {
        let (mut boxes, mut scores) = (Vec::new(), Vec::new());
        for r in out.proposals.offsets[b]..out.proposals.offsets[b + 1] {
            let score = 1.0 / (1.0 + (obj[r][0] - obj[r][1]).exp());
            if !(score.is_finite() && score > config.score_threshold) {
                continue;
            }
            // A residual below −1 would make the side negative: keep it at a thousandth of the template.
            let size = [0, 1, 2].map(|k| template[k] * (1.0 + res[r][k]).max(1e-3));
            let bx = Aabb { center_m: [centers[r][0], centers[r][1], centers[r][2]], size_m: size };
            if is_empty(&bx, input) {
                continue;
            }
            boxes.push(bx);
            scores.push(score);
        }
        all.push(
            nms_3d(&boxes, &scores, config.nms_iou)
                .into_iter()
                .map(|i| Detection {
                    picking_point_in_base: boxes[i].center_m,
                    box_center_in_base: boxes[i].center_m,
                    box_size_m: boxes[i].size_m,
                    score: scores[i],
                    stem_axis_in_base: None,
                })
                .collect(),
        );
    }
    Ok(all)
}

/// Whether `b` holds at most [`MIN_POINTS_IN_BOX`] of `points` (strictly inside).
fn is_empty(b: &Aabb, points: &[[f32; 3]]) -> bool {
    points.iter().filter(|p| b.contains_strictly(**p)).nth(MIN_POINTS_IN_BOX).is_none()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn votenet_drops_boxes_holding_five_points_or_fewer() {
        let b = Aabb { center_m: [0.0, 0.0, 0.0], size_m: [0.04, 0.04, 0.08] };
        let inside: Vec<[f32; 3]> = (0..6).map(|i| [0.0, 0.0, i as f32 * 0.005]).collect();
        let outside = [[0.1, 0.0, 0.0]; 10];
        assert!(is_empty(&b, &[&inside[..5], &outside[..]].concat()));
        assert!(!is_empty(&b, &[&inside[..], &outside[..]].concat()));
    }
}
