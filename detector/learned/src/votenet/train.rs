//! One VoteNet training step on augmented samples.

use super::loss::votenet_loss;
use super::model::{sample_points, sampling_seed, ProposalSampling, VoteNet};
use crate::error::LearnedError;
use crate::fcaf3d::train::{LossFigures, StepStats, TrainSample};
use crate::fcaf3d::{Aabb, AdamW};
use detector::DetectorError;

/// One optimisation step of `model` on `batch`: each scene sampled to the input size, forward in training mode
/// with proposals sampled from the votes, the losses, backward, AdamW.
///
/// The sampling is part of the augmentation, as `PointSample` is part of mmdetection3d's training pipeline: its
/// seed is a hash of the (augmented) points, so a scene augmented afresh is sampled afresh, and a scene trained
/// without augmentation is sampled the same way every epoch.
pub fn train_step(model: &VoteNet, opt: &mut AdamW, batch: &[&TrainSample]) -> Result<StepStats, LearnedError> {
    if batch.iter().any(|s| s.points.is_empty()) {
        return Err(DetectorError::EmptyCloud { operation: "votenet::train_step", input: "sample" }.into());
    }
    let scenes: Vec<Vec<[f32; 3]>> = batch
        .iter()
        .map(|s| sample_points(&s.points, model.config.input_points, sampling_seed(&s.points, model.config.seed)))
        .collect();
    let out = model.forward(&scenes, ProposalSampling::Votes, true)?;
    let boxes: Vec<Vec<Aabb>> = batch.iter().map(|s| s.boxes.clone()).collect();
    let l = votenet_loss(&out, &boxes, &model.config)?;
    let loss = l.total.to_scalar::<f32>().map_err(crate::tensors::tensor_err("votenet::train_step"))?;
    if !loss.is_finite() {
        return Err(LearnedError::Sparse {
            operation: "votenet::train_step",
            reason: format!("the loss is {loss} (diverged)"),
        });
    }
    let grad_norm = opt.backward_step(&l.total)?;
    Ok(StepStats {
        losses: LossFigures {
            loss,
            focal: l.objectness,
            centerness: 0.0,
            bbox: l.center + l.size,
            seg: 0.0,
            vote: l.vote,
        },
        n_pos: l.n_pos,
        n_boxes: boxes.iter().map(Vec::len).sum(),
        grad_norm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fcaf3d::scene::{synthetic_scene, SceneConfig};
    use crate::votenet::{inference, VoteNetConfig, VoteNetOutput};

    /// A small VoteNet: few points and narrow layers.
    pub(crate) fn tiny() -> VoteNetConfig {
        VoteNetConfig {
            input_points: 1024,
            sa_points: [256, 128, 64, 32],
            sa_samples: [16, 16, 8, 8],
            sa_channels: [[8, 8, 16], [16, 16, 16], [16, 16, 16], [16, 16, 16]],
            fp_channels: [[16, 16], [16, 16]],
            vote_channels: [16, 16],
            proposals: 64,
            aggregation_channels: [16, 16, 16],
            head_channels: [16, 16],
            train_box_m: Some([0.08, 0.08, 0.16]),
            ..VoteNetConfig::cpu()
        }
    }

    #[test]
    fn votenet_training_steps_lower_the_loss_and_the_network_detects() {
        let model = VoteNet::new(tiny()).expect("model");
        let s = synthetic_scene(&SceneConfig::default(), 2).expect("scene");
        let boxes = s.boxes.iter().map(|b| Aabb { size_m: [0.08, 0.08, 0.16], ..*b }).collect();
        let sample = TrainSample { points: s.points.clone(), colors: s.colors.clone(), boxes, labels: Vec::new() };
        let mut opt = AdamW::new(model.vars(), 3e-3, 1e-4, 10.0);
        let first = train_step(&model, &mut opt, &[&sample, &sample]).expect("step");
        assert!(first.losses.vote > 0.0 && first.losses.focal > 0.0 && first.losses.bbox > 0.0, "{first:?}");
        let mut last = first;
        for _ in 0..30 {
            last = train_step(&model, &mut opt, &[&sample]).expect("step");
        }
        assert!(last.losses.loss < 0.8 * first.losses.loss, "{} → {}", first.losses.loss, last.losses.loss);
        let inputs = [sample_points(&sample.points, model.config.input_points, 0)];
        let out = model.forward(&inputs, ProposalSampling::Seeds, false).expect("forward");
        let dets =
            inference::detect(&out, &inputs, &inference::inference_config(), model.config.train_box()).expect("detect");
        assert_eq!(dets.len(), 1);
        assert!(dets[0].windows(2).all(|w| w[0].score >= w[1].score));
        assert!(train_step(&model, &mut opt, &[&TrainSample::default()]).is_err());
    }

    /// A tiny VoteNet run in training mode on the synthetic scene `scene_seed` (points drawn from
    /// `sample_seed`), with 8 × 8 × 16 cm boxes on its picking points.
    fn trained_forward(scene_seed: u64, sample_seed: u64) -> (VoteNet, VoteNetOutput, Vec<Aabb>) {
        let model = VoteNet::new(tiny()).expect("model");
        let s = synthetic_scene(&SceneConfig::default(), scene_seed).expect("scene");
        let boxes: Vec<Aabb> = s.boxes.iter().map(|b| Aabb { size_m: [0.08, 0.08, 0.16], ..*b }).collect();
        let pts = sample_points(&s.points, model.config.input_points, sample_seed);
        let out = model.forward(&[pts], ProposalSampling::Votes, true).expect("forward");
        (model, out, boxes)
    }

    #[test]
    fn votenet_room_unit_losses_weigh_votes_5_and_centres_25_times_more() {
        let (model, out, boxes) = trained_forward(3, 2);
        let metres = crate::votenet::votenet_loss(&out, std::slice::from_ref(&boxes), &model.config).expect("loss");
        let room = VoteNetConfig { room_unit_losses: true, ..model.config.clone() };
        let rooms = crate::votenet::votenet_loss(&out, &[boxes], &room).expect("loss");
        assert!(metres.vote > 0.0 && metres.center > 0.0, "{metres:?}");
        assert!((rooms.vote / metres.vote - 5.0).abs() < 1e-3, "{} / {}", rooms.vote, metres.vote);
        assert!((rooms.center / metres.center - 25.0).abs() < 1e-2, "{} / {}", rooms.center, metres.center);
        assert_eq!((rooms.objectness, rooms.size), (metres.objectness, metres.size));
    }

    #[test]
    fn votenet_gradients_reach_every_parameter() {
        let (model, out, boxes) = trained_forward(5, 1);
        let l = crate::votenet::votenet_loss(&out, &[boxes], &model.config).expect("loss");
        let grads = l.total.backward().expect("backward");
        for (name, var) in model.named_vars() {
            let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("no gradient for {name}"));
            let g = g.flatten_all().and_then(|g| g.to_vec1::<f32>()).expect("vec");
            assert!(g.iter().all(|x| x.is_finite()), "{name}: non-finite gradient");
            assert!(g.iter().any(|x| *x != 0.0), "{name}: all-zero gradient");
        }
    }
}
