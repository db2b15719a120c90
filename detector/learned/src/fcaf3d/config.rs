//! The configuration of the Fcaf3d-lychee network, its presets, and the inference settings. Serialised as JSON
//! beside checkpoints.

use serde::{Deserialize, Serialize};

use crate::error::LearnedError;

/// The network's configuration: widths, depths, head level, assigner. Units: voxels of the finest grid for
/// strides, metres for the voxel size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fcaf3dConfig {
    /// Input feature channels (3: RGB / 255).
    pub in_channels: usize,
    /// Channels of the stem (conv k3 s2 + max-pool); MinkResNet uses the first stage's width.
    pub stem_channels: usize,
    /// Residual channels of the four stages (layer1..layer4), at tensor strides 8, 16, 32, 64 voxels.
    pub channels: [usize; 4],
    /// SE-Res blocks per stage (MinkResNet34: 3-4-6-3); the first block of each stage has stride 2.
    pub blocks: [usize; 4],
    /// Whether the squeeze-excitation block is on (the paper's ablation).
    pub se: bool,
    /// SE reduction ratio (the paper: 16).
    pub se_reduction: usize,
    /// Channels of every head level's output block and of the shared head's input (FCAF3D: 128).
    pub head_channels: usize,
    /// Voxel size, metres (FCAF3D: 0.01).
    pub voxel_m: f32,
    /// Tensor stride of the finest head level, voxels: 2, 4 or 8 (8 = plain FCAF3D). Levels finer than the
    /// backbone's stage outputs are built by extra generative up-levels onto the stem's features (stride 4:
    /// after the max-pool; stride 2: after the stem convolution).
    pub head_min_stride: i32,
    /// Pruning: per sample, a finer level keeps its backbone voxels and the `prune_count` best of the voxels
    /// only the generative up-block produced, by the coarser level's class score (FCAF3D ranks all voxels and
    /// keeps 100,000). See [`crate::fcaf3d::neck_head`].
    pub prune_count: usize,
    /// Assigner: a coarser level is used for a box only while it has at least this many locations strictly
    /// inside the box (FCAF3D: 27). See [`crate::fcaf3d::assigner`].
    pub assigner_min_locations: usize,
    /// Assigner: positives per box, the best by centerness (FCAF3D: 18).
    pub assigner_top_k: usize,
    /// What the head is trained to find: FCAF3D's boxes, or picking points ([`Target`]). Configs written
    /// before picking-point supervision existed are box configs.
    #[serde(default = "Target::boxes")]
    pub target: Target,
    /// Auxiliary per-voxel segmentation of the finest head level into this many organ classes (the codes of a
    /// generated `cloud.ply`'s `label`, 0..n); 0: no segmentation head. Only a simulator can supervise it.
    #[serde(default)]
    pub seg_classes: usize,
    /// Seed of the weight initialisation.
    pub seed: u64,
    /// The training box put around each picking point, metres (x, y, z); `None`: `detector::DEFAULT_BOX_SIZE_M`
    /// (2 × 2 × 4 cm). It shapes the labels only: a detection is scored at its point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_box_m: Option<[f32; 3]>,
    /// The neck between backbone and head: FCAF3D's (also Fcaf3d-lychee's) or TR3D's. Configs written before
    /// TR3D existed are FCAF3D necks, and an FCAF3D neck is left out of the JSON so that they keep their bytes.
    #[serde(default, skip_serializing_if = "Neck::is_fcaf3d")]
    pub neck: Neck,
}

/// The neck of the network: how the backbone's levels become the head's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Neck {
    /// FCAF3D's generative neck with pruning (kernel-2 generative transposed convolutions, ELU), head levels
    /// from [`Fcaf3dConfig::head_min_stride`] to stride 64, with centerness ([`crate::fcaf3d::neck_head`]).
    #[default]
    Fcaf3d,
    /// TR3D's neck (Rukhovich et al., "TR3D: Towards Real-Time Indoor 3D Object Detection", ICIP 2023;
    /// mmdetection3d's `projects/TR3D`): the backbone's stride-16, 32 and 64 levels, top-down through
    /// kernel-3 generative transposed convolutions (BN, ReLU) added to the lateral level, a lateral and an
    /// output block (conv k3, BN, ReLU) per level; two head levels, strides 16 and 32; no pruning, no
    /// centerness ([`crate::fcaf3d::tr3d_neck`]).
    Tr3d,
}

impl Neck {
    /// Whether this is FCAF3D's neck (the serde default).
    #[must_use]
    pub fn is_fcaf3d(&self) -> bool {
        *self == Self::Fcaf3d
    }
}

/// The tensor strides of TR3D's two head levels, voxels.
pub const TR3D_HEAD_STRIDES: [i32; 2] = [16, 32];

/// The supervision of the head.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// FCAF3D's: locations strictly inside a box ([`crate::fcaf3d::assigner`]), centerness of the box, six
    /// face distances with an IoU loss.
    Box,
    /// A picking point: on every head level the locations within `max(positive_radius_m, stride · voxel)` of
    /// the point are positives, their centerness target is the Gaussian `exp(−d² / 2σ²)` of their distance d,
    /// and the head regresses the offset from the location to the point (L1, weighted by that Gaussian).
    Point {
        /// Radius of the positives on the finest level, metres.
        positive_radius_m: f32,
        /// σ of the Gaussian centerness target, metres.
        sigma_m: f32,
    },
    /// TR3D's: every box on one head level (`label2level`; with one class, one level for all), the
    /// [`Fcaf3dConfig::assigner_top_k`] locations of that level nearest its centre (TR3D's
    /// `pts_center_threshold`, 6) are its positives, a location chosen by several boxes going to the nearest
    /// centre; the head regresses the centre's offset and the box's size (`exp`), with a DIoU loss.
    NearestBox {
        /// The head level of every box: 0 (stride 16) or 1 (stride 32).
        level: usize,
    },
}

impl Target {
    /// FCAF3D's box supervision.
    #[must_use]
    pub fn boxes() -> Self {
        Self::Box
    }

    /// The picking-point supervision of the presets: positives within 4 cm, σ 1.5 cm.
    #[must_use]
    pub fn picking_point() -> Self {
        Self::Point { positive_radius_m: 0.04, sigma_m: 0.015 }
    }

    /// Outputs of the regression head: 6 face distances or a 3-D offset.
    #[must_use]
    pub fn regression_outputs(&self) -> usize {
        match self {
            Self::Box | Self::NearestBox { .. } => 6,
            Self::Point { .. } => 3,
        }
    }
}

/// Organ classes of the auxiliary segmentation in the presets: the seven organ codes of a generated set
/// (background, ground, branch, MFBB, fruit stalk, fruit, leaf).
pub const ORGAN_CLASSES: usize = 7;

impl Fcaf3dConfig {
    /// The paper's Fcaf3d-lychee: residual channels (64, 128, 256, 256), MinkResNet34 depths, SE on, head 128.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            in_channels: 3,
            stem_channels: 64,
            channels: [64, 128, 256, 256],
            blocks: [3, 4, 6, 3],
            se: true,
            se_reduction: 16,
            head_channels: 128,
            voxel_m: 0.01,
            head_min_stride: 2,
            prune_count: 100_000,
            assigner_min_locations: 4,
            assigner_top_k: 18,
            target: Target::picking_point(),
            seg_classes: ORGAN_CLASSES,
            seed: 0,
            train_box_m: None,
            neck: Neck::Fcaf3d,
        }
    }

    /// The paper's widths with layer 4 at 512 (64, 128, 256, 512: FCAF3D's own), SE on (the paper's Table 2
    /// "layer-4 512" row). A width preset of Fcaf3d-lychee, not the FCAF3D model.
    #[must_use]
    pub fn layer4_512() -> Self {
        Self { channels: [64, 128, 256, 512], ..Self::paper() }
    }

    /// A light configuration for CPU training: stem 16, stages (16, 32, 64, 64), blocks 1-1-2-1, head 32.
    ///
    /// Why: the cost of a pass is dominated by the fine levels (the stride-2 head level holds about as many
    /// voxels as a quarter of the input, the stem conv sees all of it), where the cost of a k3 conv grows with
    /// `c_in · c_out`; quartering the widths cuts it ~16×. Deep coarse stages add little for a 2 × 2 × 4 cm box
    /// whose context is a few centimetres, so one block per stage (two at stride 32, the paper's deepest stage)
    /// keeps the receptive field of MinkResNet's strides at a fraction of the parameters (1.07 M). SE reduction
    /// stays 16 (a hidden width of 1 on the 16-channel stage). Pruning keeps 5,000 generated voxels per level
    /// and sample (besides the observed ones), which about halves a forward pass against 20,000
    /// (`fcaf3d_bench_cpu_preset` times a forward pass).
    #[must_use]
    pub fn cpu() -> Self {
        Self {
            stem_channels: 16,
            channels: [16, 32, 64, 64],
            blocks: [1, 1, 2, 1],
            head_channels: 32,
            prune_count: 5_000,
            ..Self::paper()
        }
    }

    /// The FCAF3D model (Table 1's FCAF3D, mmdetection3d's `configs/fcaf3d`) at the widths of `widths`: the
    /// MinkResNet backbone without squeeze-excitation, layer 4 at twice layer 3 (FCAF3D's 512 against 256), the
    /// head from tensor stride 8, FCAF3D's inside-box assigner (`pts_assign_threshold` 27,
    /// `pts_center_threshold` 18: [`Self::assigner_min_locations`], [`Self::assigner_top_k`]), box targets with
    /// centerness and the IoU loss, no segmentation head. The ablation's `fcaf3d-plain` row is this model.
    #[must_use]
    pub fn fcaf3d(widths: &Self) -> Self {
        let c = widths.channels;
        Self {
            channels: [c[0], c[1], c[2], 2 * c[2]],
            se: false,
            head_min_stride: 8,
            assigner_min_locations: 27,
            assigner_top_k: 18,
            target: Target::Box,
            seg_classes: 0,
            ..widths.clone()
        }
    }

    /// The TR3D model (Table 1's TR3D, mmdetection3d's `projects/TR3D`) at the widths of `widths`: the
    /// MinkResNet backbone without squeeze-excitation with stages 2–4 at one width (TR3D's planes 64, 128, 128,
    /// 128 from `widths`' first two), TR3D's neck ([`Neck::Tr3d`]), the nearest-centre assigner with 6
    /// positives per box on `level` ([`Target::NearestBox`]), the DIoU loss, no segmentation head.
    #[must_use]
    pub fn tr3d(widths: &Self, level: usize) -> Self {
        let c = widths.channels;
        Self {
            channels: [c[0], c[1], c[1], c[1]],
            se: false,
            head_min_stride: TR3D_HEAD_STRIDES[0],
            neck: Neck::Tr3d,
            assigner_top_k: 6,
            target: Target::NearestBox { level },
            seg_classes: 0,
            ..widths.clone()
        }
    }

    /// The training box around each picking point, metres ([`Self::train_box_m`] or the 2 × 2 × 4 cm default).
    #[must_use]
    pub fn train_box(&self) -> [f32; 3] {
        self.train_box_m.unwrap_or(detector::DEFAULT_BOX_SIZE_M)
    }

    /// The names [`Fcaf3dConfig::preset`] takes, the light CPU configuration first.
    pub const PRESET_NAMES: [&'static str; 3] = ["cpu", "paper", "layer4-512"];

    /// Looks a preset up by name: `paper`, `layer4-512` or `cpu`.
    pub fn preset(name: &str) -> Result<Self, LearnedError> {
        match name {
            "paper" => Ok(Self::paper()),
            "layer4-512" => Ok(Self::layer4_512()),
            "cpu" => Ok(Self::cpu()),
            _ => Err(LearnedError::InvalidParameter {
                name: "preset",
                value: name.into(),
                reason: "expected paper, layer4-512 or cpu",
            }),
        }
    }

    /// Tensor strides of the backbone's outputs, voxels: stem conv 2, max-pool 4, then the four stages 8..64.
    pub fn backbone_strides(&self) -> [i32; 6] {
        [2, 4, 8, 16, 32, 64]
    }

    /// Channels of the backbone's outputs, in the order of [`Self::backbone_strides`].
    pub fn backbone_channels(&self) -> [usize; 6] {
        let c = self.channels;
        [self.stem_channels, self.stem_channels, c[0], c[1], c[2], c[3]]
    }

    /// Index (into [`Self::backbone_strides`]) of the finest head level.
    pub fn first_head_level(&self) -> Result<usize, LearnedError> {
        let (allowed, reason): (&[i32], _) = match self.neck {
            Neck::Fcaf3d => (&[2, 4, 8], "must be 2, 4 or 8 with FCAF3D's neck"),
            Neck::Tr3d => (&TR3D_HEAD_STRIDES[..1], "must be 16 with TR3D's neck"),
        };
        let bad =
            LearnedError::InvalidParameter { name: "head_min_stride", value: self.head_min_stride.to_string(), reason };
        if !allowed.contains(&self.head_min_stride) {
            return Err(bad);
        }
        self.backbone_strides().iter().position(|&s| s == self.head_min_stride).ok_or(bad)
    }

    /// Tensor strides of the head's levels, finest first, voxels.
    pub fn head_strides(&self) -> Result<Vec<i32>, LearnedError> {
        let first = self.first_head_level()?;
        Ok(match self.neck {
            Neck::Fcaf3d => self.backbone_strides()[first..].to_vec(),
            Neck::Tr3d => TR3D_HEAD_STRIDES.to_vec(),
        })
    }

    /// Checks the numbers: positive widths and depths, a valid head stride, a finite positive voxel size.
    pub fn validate(&self) -> Result<(), LearnedError> {
        let bad = |name: &'static str, value: String, reason: &'static str| {
            Err(LearnedError::InvalidParameter { name, value, reason })
        };
        if self.in_channels == 0 || self.stem_channels == 0 || self.head_channels == 0 || self.channels.contains(&0) {
            return bad("channels", format!("{:?}", self.channels), "every width must be at least 1");
        }
        if self.blocks.contains(&0) {
            return bad(
                "blocks",
                format!("{:?}", self.blocks),
                "every stage needs at least one block (its stride-2 block)",
            );
        }
        if self.se_reduction == 0 {
            return bad("se_reduction", "0".into(), "must be at least 1");
        }
        if !(self.voxel_m.is_finite() && self.voxel_m > 0.0) {
            return bad("voxel_m", self.voxel_m.to_string(), "must be finite and > 0");
        }
        if self.prune_count == 0 || self.assigner_top_k == 0 {
            return bad(
                "prune_count / assigner_top_k",
                format!("{} / {}", self.prune_count, self.assigner_top_k),
                "must be at least 1",
            );
        }
        if let Target::Point { positive_radius_m, sigma_m } = self.target {
            if !(positive_radius_m.is_finite() && positive_radius_m > 0.0 && sigma_m.is_finite() && sigma_m > 0.0) {
                return bad("target", format!("{:?}", self.target), "radius and σ must be finite and > 0");
            }
        }
        if let Some(b) = self.train_box_m {
            if !b.iter().all(|s| s.is_finite() && *s > 0.0 && *s < 1.0) {
                return bad("train_box_m", format!("{b:?}"), "every side must be finite, > 0 and < 1 m");
            }
        }
        let tr3d_pair = matches!(self.target, Target::NearestBox { .. }) == (self.neck == Neck::Tr3d);
        if !tr3d_pair {
            return bad(
                "target",
                format!("{:?} with neck {:?}", self.target, self.neck),
                "TR3D's neck and TR3D's nearest-box targets go together",
            );
        }
        if let Target::NearestBox { level } = self.target {
            if level >= TR3D_HEAD_STRIDES.len() {
                return bad("target", format!("level {level}"), "TR3D has head levels 0 (stride 16) and 1 (stride 32)");
            }
        }
        if self.seg_classes == 1 || self.seg_classes > 64 {
            return bad("seg_classes", self.seg_classes.to_string(), "must be 0 (off) or 2..=64");
        }
        self.first_head_level().map(|_| ())
    }
}

/// Inference settings (FCAF3D's test config, NMS made 3D).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InferenceConfig {
    /// Candidates kept per level and sample, best by score (FCAF3D: 1000).
    pub top_k_per_level: usize,
    /// Axis-aligned 3D IoU above which the lower-scored box is suppressed (FCAF3D: 0.5).
    pub nms_iou: f32,
    /// Minimum score `sigmoid(cls) · sigmoid(centerness)` (FCAF3D: 0.01).
    pub score_threshold: f32,
    /// Picking-point NMS: a detection within this distance of a better one is suppressed (metres), instead
    /// of the box IoU rule; absent: the IoU rule. Two boxes of 2 × 2 × 4 cm overlap by IoU 0.5 only within
    /// 0.7 cm, so the IoU rule keeps near-duplicates of one picking point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nms_radius_m: Option<f32>,
    /// Fusion of a kept detection (metres): its point becomes the score-weighted mean of the candidate points
    /// within this distance of it that score at least [`FUSE_MIN_RELATIVE_SCORE`] of its score; absent: the
    /// kept candidate's own point. One location's offset is shrunk towards that location, and the best-scoring
    /// locations lie below the picking point (on the stalks and fruit), so a single one biases the point down.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fuse_radius_m: Option<f32>,
}

/// The share of a kept detection's score a candidate needs to join its fusion ([`InferenceConfig::fuse_radius_m`]).
pub const FUSE_MIN_RELATIVE_SCORE: f32 = 0.5;

impl Default for InferenceConfig {
    fn default() -> Self {
        Self { top_k_per_level: 1000, nms_iou: 0.5, score_threshold: 0.01, nms_radius_m: None, fuse_radius_m: None }
    }
}

impl InferenceConfig {
    /// The inference of a picking-point network: NMS by distance, twice the default match radius (4 cm), and
    /// fusion within the match radius (2 cm).
    #[must_use]
    pub fn picking_point() -> Self {
        Self { nms_radius_m: Some(0.04), fuse_radius_m: Some(0.02), ..Self::default() }
    }

    /// The inference that suits a network trained for `target`.
    #[must_use]
    pub fn for_target(target: &Target) -> Self {
        match target {
            Target::Box | Target::NearestBox { .. } => Self::default(),
            Target::Point { .. } => Self::picking_point(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fcaf3d_is_the_plain_model_and_a_default_box_leaves_the_json_as_it_was() {
        let m = Fcaf3dConfig::fcaf3d(&Fcaf3dConfig::cpu());
        assert!(!m.se && m.target == Target::Box && m.seg_classes == 0 && m.head_min_stride == 8);
        assert_eq!((m.assigner_min_locations, m.assigner_top_k), (27, 18));
        assert_eq!(m.channels[3], 2 * m.channels[2]);
        m.validate().expect("FCAF3D validates");
        let json = serde_json::to_string(&Fcaf3dConfig::cpu()).expect("json");
        assert!(!json.contains("train_box_m"), "configs written before the option keep their bytes");
        let wide = Fcaf3dConfig { train_box_m: Some([0.04, 0.04, 0.08]), ..Fcaf3dConfig::cpu() };
        assert_eq!(wide.train_box(), [0.04, 0.04, 0.08]);
        assert_eq!(Fcaf3dConfig::cpu().train_box(), detector::DEFAULT_BOX_SIZE_M);
        assert!(Fcaf3dConfig { train_box_m: Some([0.0, 0.04, 0.08]), ..Fcaf3dConfig::cpu() }.validate().is_err());
    }

    #[test]
    fn tr3d_is_its_own_neck_and_targets_and_round_trips_json() {
        let m = Fcaf3dConfig::tr3d(&Fcaf3dConfig::paper(), 0);
        assert_eq!(m.channels, [64, 128, 128, 128], "TR3D's planes");
        assert!(!m.se && m.neck == Neck::Tr3d && m.seg_classes == 0 && m.assigner_top_k == 6);
        m.validate().expect("TR3D validates");
        assert_eq!(m.head_strides().expect("strides"), vec![16, 32]);
        let back: Fcaf3dConfig = serde_json::from_str(&serde_json::to_string(&m).expect("json")).expect("parse");
        assert_eq!(back, m);
        assert!(Fcaf3dConfig::tr3d(&Fcaf3dConfig::cpu(), 2).validate().is_err());
        assert!(Fcaf3dConfig { neck: Neck::Tr3d, ..Fcaf3dConfig::cpu() }.validate().is_err());
        assert!(Fcaf3dConfig { head_min_stride: 8, ..m.clone() }.validate().is_err());
        assert_eq!(Fcaf3dConfig::cpu().head_strides().expect("strides"), vec![2, 4, 8, 16, 32, 64]);
    }

    #[test]
    fn fcaf3d_config_presets_validate_and_roundtrip_json() {
        for name in ["paper", "layer4-512", "cpu"] {
            let c = Fcaf3dConfig::preset(name).expect("preset");
            c.validate().expect("valid");
            let json = serde_json::to_string(&c).expect("json");
            let back: Fcaf3dConfig = serde_json::from_str(&json).expect("parse");
            assert_eq!(back, c);
        }
        assert!(Fcaf3dConfig::preset("tr3d").is_err());
        let bad = Fcaf3dConfig { head_min_stride: 16, ..Fcaf3dConfig::cpu() };
        assert!(bad.validate().is_err());
        assert_eq!(Fcaf3dConfig::cpu().first_head_level().expect("level"), 0);
    }
}
