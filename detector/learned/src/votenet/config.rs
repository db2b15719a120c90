//! The configuration of VoteNet (Qi et al., "Deep Hough Voting for 3D Object Detection in Point Clouds",
//! ICCV 2019; mmdetection3d's `configs/_base_/models/votenet.py`), its presets, and its distances scaled from
//! rooms to a lychee cluster. Serialised as JSON beside checkpoints.

use serde::{Deserialize, Serialize};

use crate::error::LearnedError;

/// The tag that marks a VoteNet config in JSON (`"family": "votenet"`), so that a weights file's config says
/// which network it is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VoteNetFamily {
    /// VoteNet.
    #[default]
    Votenet,
}

/// The factor from mmdetection3d's ScanNet distances (rooms of several metres, objects near 1 m, 40,000 input
/// points) to this simulator's stitched clouds (a cluster's surroundings within about 1 m, picking-point boxes of
/// centimetres, a few thousand 1 cm voxels): every distance is multiplied by it, the network's own too. Its
/// vote and centre offsets are predicted in room units and multiplied by it, and its height feature divided by
/// it, so that its layers see the magnitudes they see in a room: with offsets in metres, an untrained voting
/// layer throws the votes several box sizes away.
pub const ROOM_TO_CLUSTER: f32 = 0.2;

/// VoteNet's configuration. Distances in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoteNetConfig {
    /// Always `votenet`: tells this config from the sparse detectors'.
    pub family: VoteNetFamily,
    /// Points sampled from the cloud per scene (mmdetection3d's `PointSample`, 40,000 on ScanNet), with
    /// replacement when the cloud has fewer.
    pub input_points: usize,
    /// Centroids of the four set-abstraction layers (farthest-point sampling; ScanNet: 2048, 1024, 512, 256).
    pub sa_points: [usize; 4],
    /// Ball-query radii of the set-abstraction layers (ScanNet: 0.2, 0.4, 0.8, 1.2 m).
    pub sa_radius_m: [f32; 4],
    /// Neighbours per ball query (64, 32, 16, 16).
    pub sa_samples: [usize; 4],
    /// Shared-MLP widths of each set-abstraction layer (ScanNet: (64, 64, 128), then (128, 128, 256) ×3).
    pub sa_channels: [[usize; 3]; 4],
    /// Widths of the two feature-propagation layers ((256, 256) ×2); the seeds are the second one's output.
    pub fp_channels: [[usize; 2]; 2],
    /// Widths of the voting module's two hidden layers ((256, 256)); its output is an offset and a feature
    /// residual per seed (one vote per seed).
    pub vote_channels: [usize; 2],
    /// Proposals: votes sampled by farthest-point sampling for the aggregation (ScanNet: 256).
    pub proposals: usize,
    /// Ball-query radius of the vote aggregation (0.3 m).
    pub aggregation_radius_m: f32,
    /// Neighbours per aggregation ball query (16).
    pub aggregation_samples: usize,
    /// Shared-MLP widths of the vote aggregation ((128, 128, 128)).
    pub aggregation_channels: [usize; 3],
    /// Widths of the proposal head's shared layers ((128, 128)).
    pub head_channels: [usize; 2],
    /// A proposal nearer than this to a box centre is a positive (`pos_distance_thr`, 0.3 m).
    pub pos_distance_m: f32,
    /// A proposal farther than this from every box centre is a negative (`neg_distance_thr`, 0.6 m); between
    /// the two it is ignored.
    pub neg_distance_m: f32,
    /// Seed of the weight initialisation and of the test-time point sampling.
    pub seed: u64,
    /// The training box put around each picking point, metres; `None`: `detector::DEFAULT_BOX_SIZE_M`. It is
    /// also the one size template (mmdetection3d's `mean_sizes`) the size residual is relative to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_box_m: Option<[f32; 3]>,
    /// Measure the vote and centre losses in room units (distances ÷ [`ROOM_TO_CLUSTER`]), so that they weigh
    /// against the objectness as at the authors' scale; `false` (the presets', and the shipped weights'): metres.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub room_unit_losses: bool,
}

impl VoteNetConfig {
    /// mmdetection3d's VoteNet at its own widths, with its distances scaled to a cluster ([`ROOM_TO_CLUSTER`])
    /// and its point counts to the voxelised stitched clouds: 4,096 input points (a cloud's median is about
    /// 5,400 voxels, where a ScanNet scan is sampled to 40,000 points), the set-abstraction centroids at a quarter
    /// of ScanNet's (512, 256, 128, 64 of 2,048, 1,024, 512, 256), which keeps SA1's centroids about 3 cm apart,
    /// finer than its 4 cm radius as ScanNet's 14 cm are than 20 cm. The proposals are every seed (256, where
    /// ScanNet takes 256 of 1,024): a picking-point box holds one or two seeds, and a quarter of them leaves
    /// most boxes without a proposal (docs/learned-detector.md).
    #[must_use]
    pub fn paper() -> Self {
        let s = ROOM_TO_CLUSTER;
        Self {
            family: VoteNetFamily::Votenet,
            input_points: 4096,
            sa_points: [512, 256, 128, 64],
            sa_radius_m: [0.2 * s, 0.4 * s, 0.8 * s, 1.2 * s],
            sa_samples: [64, 32, 16, 16],
            sa_channels: [[64, 64, 128], [128, 128, 256], [128, 128, 256], [128, 128, 256]],
            fp_channels: [[256, 256], [256, 256]],
            vote_channels: [256, 256],
            proposals: 256,
            aggregation_radius_m: 0.3 * s,
            aggregation_samples: 16,
            aggregation_channels: [128, 128, 128],
            head_channels: [128, 128],
            pos_distance_m: 0.3 * s,
            neg_distance_m: 0.6 * s,
            seed: 0,
            train_box_m: None,
            room_unit_losses: false,
        }
    }

    /// The `paper` preset at a quarter of its widths, for training on two CPU cores; distances and point counts
    /// as `paper`.
    #[must_use]
    pub fn cpu() -> Self {
        let q = |c: usize| (c / 4).max(1);
        let p = Self::paper();
        Self {
            sa_channels: p.sa_channels.map(|l| l.map(q)),
            fp_channels: p.fp_channels.map(|l| l.map(q)),
            vote_channels: p.vote_channels.map(q),
            aggregation_channels: p.aggregation_channels.map(q),
            head_channels: p.head_channels.map(q),
            ..p
        }
    }

    /// The names [`Self::preset`] takes.
    pub const PRESET_NAMES: [&'static str; 2] = ["cpu", "paper"];

    /// Looks a preset up by name.
    pub fn preset(name: &str) -> Result<Self, LearnedError> {
        match name {
            "cpu" => Ok(Self::cpu()),
            "paper" => Ok(Self::paper()),
            _ => Err(LearnedError::InvalidParameter {
                name: "preset",
                value: name.into(),
                reason: "VoteNet's presets are cpu and paper",
            }),
        }
    }

    /// The training box (and size template), metres.
    #[must_use]
    pub fn train_box(&self) -> [f32; 3] {
        self.train_box_m.unwrap_or(detector::DEFAULT_BOX_SIZE_M)
    }

    /// Outputs of the proposal head per proposal: 2 objectness logits, 3 centre offsets, 3 size residuals (no
    /// heading bins, no size classes, no semantic classes: boxes are axis-aligned, of one class and one size).
    pub const HEAD_OUTPUTS: usize = 8;

    /// Checks the numbers, naming the first impossible field.
    pub fn validate(&self) -> Result<(), LearnedError> {
        let bad = |name: &'static str, value: String, reason: &'static str| {
            Err(LearnedError::InvalidParameter { name, value, reason })
        };
        let widths = self
            .sa_channels
            .iter()
            .flatten()
            .chain(self.fp_channels.iter().flatten())
            .chain(&self.vote_channels)
            .chain(&self.aggregation_channels)
            .chain(&self.head_channels);
        if widths.clone().any(|&c| c == 0) {
            return bad("channels", "0".into(), "every width must be at least 1");
        }
        let counts = [self.input_points, self.proposals, self.aggregation_samples];
        if counts.contains(&0) || self.sa_points.contains(&0) || self.sa_samples.contains(&0) {
            return bad("points", format!("{:?} {:?}", self.sa_points, counts), "every count must be at least 1");
        }
        if self.sa_points.windows(2).any(|w| w[1] > w[0]) || self.sa_points[0] > self.input_points {
            return bad("sa_points", format!("{:?}", self.sa_points), "each layer samples from the one before it");
        }
        if self.proposals > self.sa_points[1] {
            return bad("proposals", self.proposals.to_string(), "proposals are sampled from the seeds (sa_points[1])");
        }
        let radii = self.sa_radius_m.iter().chain([&self.aggregation_radius_m]);
        if radii.into_iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            return bad("radius", format!("{:?}", self.sa_radius_m), "radii must be finite and > 0");
        }
        if !(self.pos_distance_m > 0.0 && self.pos_distance_m <= self.neg_distance_m && self.neg_distance_m.is_finite())
        {
            return bad(
                "pos_distance_m / neg_distance_m",
                format!("{} / {}", self.pos_distance_m, self.neg_distance_m),
                "must be 0 < pos ≤ neg, finite",
            );
        }
        if let Some(b) = self.train_box_m {
            if !b.iter().all(|s| s.is_finite() && *s > 0.0 && *s < 1.0) {
                return bad("train_box_m", format!("{b:?}"), "every side must be finite, > 0 and < 1 m");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn votenet_presets_validate_round_trip_and_scale_the_rooms() {
        for name in VoteNetConfig::PRESET_NAMES {
            let c = VoteNetConfig::preset(name).expect("preset");
            c.validate().expect("valid");
            let json = serde_json::to_string(&c).expect("json");
            assert!(json.contains("\"family\":\"votenet\""));
            assert_eq!(serde_json::from_str::<VoteNetConfig>(&json).expect("parse"), c);
        }
        let p = VoteNetConfig::paper();
        assert!((p.sa_radius_m[0] - 0.04).abs() < 1e-6 && (p.pos_distance_m - 0.06).abs() < 1e-6);
        assert_eq!(VoteNetConfig::cpu().sa_channels[0], [16, 16, 32]);
        assert!(VoteNetConfig { proposals: 1024, ..p.clone() }.validate().is_err());
        assert!(VoteNetConfig { pos_distance_m: 0.5, ..p }.validate().is_err());
        assert!(VoteNetConfig::preset("fcaf3d").is_err());
    }
}
