//! Training of the Fcaf3d-lychee network: samples, FCAF3D's augmentations, the step learning-rate schedule and
//! one optimisation step (the trained network as a detector is [`crate::network::LearnedDetector`]).
//!
//! FCAF3D's recipe (Rukhovich et al. 2022; `docs/reference/fcaf3d.md`): AdamW lr 1e-3, weight decay 1e-4,
//! gradient clipping at L2 norm 10, 12 epochs with the learning rate ×0.1 after epochs 8 and 11; augmentation by
//! flips in x and y, a rotation of ±5° about the vertical, scaling 0.9–1.1 and a translation of σ 0.1 m.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::assigner::{assign_for, seg_labels};
use super::boxes::Aabb;
use super::loss::fcaf3d_loss;
use super::model::{voxelize_kept, Fcaf3d};
use super::optim::AdamW;
use crate::error::LearnedError;
use crate::sparse::CoordinateManager;
use detector::DetectorError;
use detector::PointCloud;

/// One training scene: a stitched, voxelised cloud in the arm base frame and its picking-point boxes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainSample {
    /// Point positions, metres, `base` frame (z up).
    pub points: Vec<[f32; 3]>,
    /// Point colours, sRGB, one per point.
    pub colors: Vec<[u8; 3]>,
    /// Ground-truth boxes, metres, centred on the visible targets' picking points.
    pub boxes: Vec<Aabb>,
    /// Organ label per point (the simulator's codes, −1 unlabelled) for the auxiliary segmentation; empty
    /// when the cloud is unlabelled.
    pub labels: Vec<i32>,
}

impl TrainSample {
    /// A sample from a cloud (with its organ labels, if it has them) and the picking points of its targets,
    /// each given a box of `box_size_m`.
    #[must_use]
    pub fn from_cloud(cloud: &PointCloud, picking_points_m: &[[f32; 3]], box_size_m: [f32; 3]) -> Self {
        Self {
            points: cloud.positions.iter().map(|p| p.to_array()).collect(),
            colors: cloud.colors.clone(),
            boxes: picking_points_m.iter().map(|&c| Aabb { center_m: c, size_m: box_size_m }).collect(),
            labels: cloud.labels.clone().unwrap_or_default(),
        }
    }
}

/// FCAF3D's training augmentations, applied about the cloud's centroid (so coordinates stay in range).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Augmentation {
    /// Mirror x with probability ½.
    pub flip_x: bool,
    /// Mirror y with probability ½.
    pub flip_y: bool,
    /// Rotation about the vertical (z) drawn uniformly in ±this, radians.
    pub rotation_max_rad: f32,
    /// Uniform scale range `[min, max]`.
    pub scale_range: [f32; 2],
    /// Per-axis Gaussian translation σ, metres.
    pub translation_sigma_m: f32,
}

impl Augmentation {
    /// The paper's (FCAF3D's) augmentations: flips in x/y, ±5°, 0.9–1.1, σ 0.1 m.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            flip_x: true,
            flip_y: true,
            rotation_max_rad: 5f32.to_radians(),
            scale_range: [0.9, 1.1],
            translation_sigma_m: 0.1,
        }
    }

    /// No augmentation.
    #[must_use]
    pub fn none() -> Self {
        Self { flip_x: false, flip_y: false, rotation_max_rad: 0.0, scale_range: [1.0, 1.0], translation_sigma_m: 0.0 }
    }

    /// `sample` transformed by one draw of the augmentations from `seed`. Box centres move with the points;
    /// box sizes stay (they are the picking-point label's fixed size, not an object's extent).
    #[must_use]
    pub fn apply(&self, sample: &TrainSample, seed: u64) -> TrainSample {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let fx = if self.flip_x && rng.random::<bool>() { -1.0 } else { 1.0 };
        let fy = if self.flip_y && rng.random::<bool>() { -1.0 } else { 1.0 };
        let angle = if self.rotation_max_rad > 0.0 {
            rng.random_range(-self.rotation_max_rad..=self.rotation_max_rad)
        } else {
            0.0
        };
        let [lo, hi] = self.scale_range;
        let scale = if hi > lo { rng.random_range(lo..=hi) } else { lo };
        let mut gauss = || {
            // Box–Muller from two uniforms (deterministic for the seed).
            let u1: f32 = rng.random_range(f32::EPSILON..1.0);
            let u2: f32 = rng.random();
            (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
        };
        let shift = [
            gauss() * self.translation_sigma_m,
            gauss() * self.translation_sigma_m,
            gauss() * self.translation_sigma_m,
        ];
        let n = sample.points.len().max(1) as f64;
        let mut c = [0f64; 3];
        for p in &sample.points {
            for a in 0..3 {
                c[a] += f64::from(p[a]) / n;
            }
        }
        let c = c.map(|v| v as f32);
        let (s, co) = angle.sin_cos();
        let map = |p: [f32; 3]| -> [f32; 3] {
            let (x, y, z) = ((p[0] - c[0]) * fx, (p[1] - c[1]) * fy, p[2] - c[2]);
            let (x, y) = (co * x - s * y, s * x + co * y);
            [c[0] + scale * x + shift[0], c[1] + scale * y + shift[1], c[2] + scale * z + shift[2]]
        };
        TrainSample {
            points: sample.points.iter().map(|&p| map(p)).collect(),
            colors: sample.colors.clone(),
            boxes: sample.boxes.iter().map(|b| Aabb { center_m: map(b.center_m), size_m: b.size_m }).collect(),
            labels: sample.labels.clone(),
        }
    }
}

/// The training recipe. Defaults: FCAF3D's (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Passes over the training scenes.
    pub epochs: usize,
    /// Scenes per optimisation step.
    pub batch_size: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// AdamW's decoupled weight decay.
    pub weight_decay: f64,
    /// Gradient clipping, global L2 norm.
    pub max_grad_norm: f64,
    /// Epochs (1-based counts completed) after which the learning rate is multiplied by `lr_gamma`.
    pub lr_milestones: Vec<usize>,
    /// The step schedule's factor.
    pub lr_gamma: f64,
    /// The augmentations.
    pub augmentation: Augmentation,
    /// Seed of the scene order and augmentation draws.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 12,
            batch_size: 1,
            lr: 1e-3,
            weight_decay: 1e-4,
            max_grad_norm: 10.0,
            lr_milestones: vec![8, 11],
            lr_gamma: 0.1,
            augmentation: Augmentation::paper(),
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// The learning rate of (0-based) `epoch` under the step schedule.
    #[must_use]
    pub fn lr_at_epoch(&self, epoch: usize) -> f64 {
        let passed = self.lr_milestones.iter().filter(|&&m| epoch >= m).count();
        self.lr * self.lr_gamma.powi(passed as i32)
    }

    /// Checks the recipe, naming the first impossible field.
    pub fn validate(&self) -> Result<(), LearnedError> {
        let bad = |name: &'static str, value: String, reason: &'static str| {
            Err(LearnedError::InvalidParameter { name, value, reason })
        };
        if self.epochs == 0 {
            return bad("epochs", "0".into(), "must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "0".into(), "must be at least 1");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", self.lr.to_string(), "must be positive and finite");
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return bad("weight_decay", self.weight_decay.to_string(), "must be ≥ 0 and finite");
        }
        if self.max_grad_norm.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return bad("max_grad_norm", self.max_grad_norm.to_string(), "must be positive");
        }
        if !(self.lr_gamma > 0.0 && self.lr_gamma <= 1.0) {
            return bad("lr_gamma", self.lr_gamma.to_string(), "must be in (0, 1]");
        }
        let a = &self.augmentation;
        if !(a.scale_range[0] > 0.0 && a.scale_range[0] <= a.scale_range[1] && a.scale_range[1].is_finite()) {
            return bad("augmentation.scale_range", format!("{:?}", a.scale_range), "must be 0 < min ≤ max");
        }
        if !(a.rotation_max_rad >= 0.0
            && a.rotation_max_rad.is_finite()
            && a.translation_sigma_m >= 0.0
            && a.translation_sigma_m.is_finite())
        {
            return bad("augmentation", format!("{a:?}"), "rotation and translation must be ≥ 0 and finite");
        }
        Ok(())
    }
}

/// A training loss and its parts as numbers: one step's, or their means over an epoch's steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossFigures {
    /// Total loss.
    pub loss: f32,
    /// Classification loss: focal (the sparse detectors), objectness cross-entropy (VoteNet).
    pub focal: f32,
    /// Centerness BCE.
    pub centerness: f32,
    /// Regression loss: 1 − IoU (boxes), offset L1 (picking points), DIoU (TR3D), centre + size (VoteNet).
    pub bbox: f32,
    /// Auxiliary segmentation cross-entropy (0 without the segmentation head or labels).
    #[serde(default)]
    pub seg: f32,
    /// VoteNet's vote loss (0 for the others, and then left out of the JSON).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub vote: f32,
}

/// Whether a loss figure is exactly 0 (a part the model does not have).
fn is_zero(x: &f32) -> bool {
    *x == 0.0
}

/// What one optimisation step measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// The step's loss and its parts.
    #[serde(flatten)]
    pub losses: LossFigures,
    /// Positive locations in the batch.
    pub n_pos: usize,
    /// Ground-truth boxes in the batch.
    pub n_boxes: usize,
    /// Gradient global norm before clipping.
    pub grad_norm: f64,
}

/// A point of a batch: its sample's index and position (metres).
type BatchPoint = (u32, [f32; 3]);

/// The points of `samples` as `(batch index, point)` and their colours, for [`voxelize`].
fn batch_points(samples: &[&TrainSample]) -> (Vec<BatchPoint>, Vec<[u8; 3]>) {
    let mut pts = Vec::new();
    let mut cols = Vec::new();
    for (b, s) in samples.iter().enumerate() {
        pts.extend(s.points.iter().map(|&p| (b as u32, p)));
        cols.extend_from_slice(&s.colors);
    }
    (pts, cols)
}

/// One optimisation step of `model` on `batch` (already augmented): forward in training mode, assignment,
/// losses, backward, AdamW update at the optimiser's current learning rate.
pub fn train_step(model: &Fcaf3d, opt: &mut AdamW, batch: &[&TrainSample]) -> Result<StepStats, LearnedError> {
    if batch.iter().any(|s| s.points.is_empty()) {
        return Err(DetectorError::EmptyCloud { operation: "train_step", input: "sample" }.into());
    }
    let (pts, cols) = batch_points(batch);
    let (xs, kept) = voxelize_kept(&pts, &cols, model.config.voxel_m)?;
    let levels = model.forward(&xs, &CoordinateManager::new(), true)?;
    let boxes: Vec<Vec<Aabb>> = batch.iter().map(|s| s.boxes.clone()).collect();
    let mut targets = assign_for(&model.config, &levels, &boxes)?;
    if model.config.seg_classes > 0 && batch.iter().all(|s| s.labels.len() == s.points.len()) {
        let labels: Vec<i32> = batch.iter().flat_map(|s| s.labels.iter().copied()).collect();
        let voxel_labels: Vec<i32> = kept.iter().map(|&i| labels[i]).collect();
        targets[0].seg_labels = seg_labels(&levels[0], xs.coords.coords(), &voxel_labels, model.config.seg_classes);
    }
    let parts = fcaf3d_loss(&levels, &targets)?;
    let loss = parts.total.to_scalar::<f32>().map_err(crate::tensors::tensor_err("train_step"))?;
    if !loss.is_finite() {
        return Err(LearnedError::Sparse { operation: "train_step", reason: format!("the loss is {loss} (diverged)") });
    }
    let grad_norm = opt.backward_step(&parts.total)?;
    Ok(StepStats {
        losses: LossFigures {
            loss,
            focal: parts.focal,
            centerness: parts.centerness,
            bbox: parts.bbox,
            seg: parts.seg,
            vote: 0.0,
        },
        n_pos: parts.n_pos,
        n_boxes: boxes.iter().map(Vec::len).sum(),
        grad_norm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fcaf3d::scene::{synthetic_scene, SceneConfig};
    use crate::fcaf3d::{Fcaf3dConfig, InferenceConfig};
    use crate::learned_detector::LearnedDetector;
    use crate::network::Network;
    use detector::ObservedCloud;

    #[test]
    fn fcaf3d_step_schedule_and_validation() {
        let c = TrainConfig::default();
        assert_eq!(c.lr_at_epoch(0), 1e-3);
        assert_eq!(c.lr_at_epoch(7), 1e-3);
        assert!((c.lr_at_epoch(8) - 1e-4).abs() < 1e-12);
        assert!((c.lr_at_epoch(11) - 1e-5).abs() < 1e-12);
        c.validate().expect("default valid");
        assert!(TrainConfig { epochs: 0, ..c.clone() }.validate().is_err());
        assert!(TrainConfig { lr: f64::NAN, ..c.clone() }.validate().is_err());
        let aug = Augmentation { scale_range: [1.2, 1.1], ..Augmentation::paper() };
        assert!(TrainConfig { augmentation: aug, ..c }.validate().is_err());
    }

    #[test]
    fn fcaf3d_augmentation_is_seeded_rigid_up_to_scale_and_moves_boxes_with_points() {
        let s = synthetic_scene(&SceneConfig::default(), 5).expect("scene");
        let sample = TrainSample {
            points: s.points.clone(),
            colors: s.colors.clone(),
            boxes: s.boxes.clone(),
            labels: Vec::new(),
        };
        let aug = Augmentation::paper();
        let a = aug.apply(&sample, 9);
        assert_eq!(a, aug.apply(&sample, 9));
        assert_ne!(a, aug.apply(&sample, 10));
        assert_eq!(Augmentation::none().apply(&sample, 9).points.len(), sample.points.len());
        // Distances scale uniformly (rotation, flips and translation are isometries).
        let d =
            |p: [f32; 3], q: [f32; 3]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        let r0 = d(a.points[0], a.points[100]) / d(sample.points[0], sample.points[100]);
        let r1 = d(a.points[5], a.boxes[0].center_m) / d(sample.points[5], sample.boxes[0].center_m);
        assert!((0.9..=1.1).contains(&r0) && (r0 - r1).abs() < 1e-3, "{r0} {r1}");
        // Vertical stays vertical: z differences only scale.
        let dz = (a.points[0][2] - a.points[100][2]) / (sample.points[0][2] - sample.points[100][2]);
        assert!((dz - r0).abs() < 1e-3, "{dz} {r0}");
        assert_eq!(a.boxes[0].size_m, sample.boxes[0].size_m);
    }

    #[test]
    fn fcaf3d_training_steps_lower_the_loss_and_the_detector_finds_boxes() {
        let config = Fcaf3dConfig {
            channels: [8, 16, 16, 16],
            stem_channels: 8,
            head_channels: 16,
            blocks: [1, 1, 1, 1],
            ..Fcaf3dConfig::cpu()
        };
        let model = Fcaf3d::new(config).expect("model");
        let s = synthetic_scene(&SceneConfig::default(), 2).expect("scene");
        let sample = TrainSample {
            points: s.points.clone(),
            colors: s.colors.clone(),
            boxes: s.boxes.clone(),
            labels: Vec::new(),
        };
        let mut opt = AdamW::new(model.vars(), 3e-3, 1e-4, 10.0);
        let first = train_step(&model, &mut opt, &[&sample]).expect("step");
        assert!(first.n_pos > 0 && first.n_boxes == s.boxes.len());
        let mut last = first;
        for _ in 0..40 {
            last = train_step(&model, &mut opt, &[&sample]).expect("step");
        }
        assert!(last.losses.loss < 0.8 * first.losses.loss, "{} → {}", first.losses.loss, last.losses.loss);
        let positions = sample.points.iter().map(|p| glam::Vec3::from_array(*p)).collect();
        let cloud = ObservedCloud::new(positions, sample.colors.clone()).expect("cloud");
        let det =
            LearnedDetector { network: Network::Sparse(model), inference: InferenceConfig::default(), min_score: 0.0 };
        let dets = det.detect(&cloud).expect("detect");
        assert!(!dets.is_empty());
        assert!(det.detect(&ObservedCloud::default()).expect("empty").is_empty());
        let empty = TrainSample::default();
        assert!(det.network.train_step(&mut opt, &[&empty]).is_err());
    }

    #[test]
    fn tr3d_training_steps_lower_the_loss_and_its_weights_round_trip() {
        let widths = Fcaf3dConfig {
            channels: [8, 16, 16, 16],
            stem_channels: 8,
            head_channels: 16,
            blocks: [1, 1, 1, 1],
            ..Fcaf3dConfig::cpu()
        };
        let model = Fcaf3d::new(Fcaf3dConfig::tr3d(&widths, 0)).expect("model");
        let s = synthetic_scene(&SceneConfig::default(), 3).expect("scene");
        let boxes = s.boxes.iter().map(|b| Aabb { size_m: [0.08, 0.08, 0.16], ..*b }).collect();
        let sample = TrainSample { points: s.points.clone(), colors: s.colors.clone(), boxes, labels: Vec::new() };
        let mut opt = AdamW::new(model.vars(), 3e-3, 1e-4, 10.0);
        let first = train_step(&model, &mut opt, &[&sample]).expect("step");
        assert!(first.n_pos > 0 && first.n_pos <= 6 * first.n_boxes, "{first:?}");
        assert_eq!(first.losses.centerness, 0.0, "TR3D has no centerness");
        let mut last = first;
        for _ in 0..40 {
            last = train_step(&model, &mut opt, &[&sample]).expect("step");
        }
        assert!(last.losses.loss < 0.8 * first.losses.loss, "{} → {}", first.losses.loss, last.losses.loss);
        let dir = std::env::temp_dir().join(format!("tr3d-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("tr3d.safetensors");
        let model = Network::Sparse(model);
        crate::checkpoint::save_weights(&model, &path, false).expect("save");
        let back = crate::checkpoint::load_weights(&path).expect("load");
        assert_eq!(back.config(), model.config());
        let positions: Vec<_> = sample.points.iter().map(|p| glam::Vec3::from_array(*p)).collect();
        let cloud = ObservedCloud::new(positions, sample.colors.clone()).expect("cloud");
        let a = LearnedDetector { network: model, inference: InferenceConfig::default(), min_score: 0.0 };
        let b = LearnedDetector { network: back, inference: InferenceConfig::default(), min_score: 0.0 };
        let (da, db) = (a.detect(&cloud).expect("detect"), b.detect(&cloud).expect("detect"));
        assert!(!da.is_empty() && da == db, "the loaded network detects what the saved one did");
        std::fs::remove_dir_all(&dir).ok();
    }
}
