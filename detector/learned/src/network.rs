//! The learned networks behind one type, whichever family: the sparse-convolution detectors of [`crate::fcaf3d`]
//! (Fcaf3d-lychee, FCAF3D, TR3D) and the point-based VoteNet ([`crate::votenet`]). Training, checkpoints and the
//! detector take a [`Network`] and its [`NetworkConfig`], so every model is trained, saved, loaded and run the
//! same way.

use serde::Serialize;

use crate::error::LearnedError;
use crate::fcaf3d::train::{StepStats, TrainSample};
use crate::fcaf3d::{voxelize, AdamW, Fcaf3d, Fcaf3dConfig, InferenceConfig};
use crate::sparse::{CoordinateManager, SparseBatchNorm};
use crate::votenet::{sample_points, sampling_seed, ProposalSampling, VoteNet, VoteNetConfig};
use candle_core::Var;
use detector::{Detection, ObservedCloud};

/// A network's configuration, as serialised beside its weights: a sparse detector's [`Fcaf3dConfig`] as it
/// always was, or a [`VoteNetConfig`] (told apart by its `"family": "votenet"`).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum NetworkConfig {
    /// Fcaf3d-lychee, FCAF3D or TR3D.
    Sparse(Fcaf3dConfig),
    /// VoteNet.
    VoteNet(VoteNetConfig),
}

impl NetworkConfig {
    /// Parses a config file's JSON: VoteNet's when it says `"family": "votenet"`, a sparse detector's otherwise
    /// (so that the error names the field of the family the file claims).
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        let value: serde_json::Value = serde_json::from_str(text)?;
        if value.get("family").and_then(serde_json::Value::as_str) == Some("votenet") {
            serde_json::from_value(value).map(Self::VoteNet)
        } else {
            serde_json::from_value(value).map(Self::Sparse)
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), LearnedError> {
        match self {
            Self::Sparse(c) => c.validate(),
            Self::VoteNet(c) => c.validate(),
        }
    }

    /// The training box around each picking point, metres.
    #[must_use]
    pub fn train_box(&self) -> [f32; 3] {
        match self {
            Self::Sparse(c) => c.train_box(),
            Self::VoteNet(c) => c.train_box(),
        }
    }

    /// The inference settings that suit the network.
    #[must_use]
    pub fn inference(&self) -> InferenceConfig {
        match self {
            Self::Sparse(c) => InferenceConfig::for_target(&c.target),
            Self::VoteNet(_) => crate::votenet::inference::inference_config(),
        }
    }
}

/// A network of either family.
#[derive(Debug)]
pub enum Network {
    /// Fcaf3d-lychee, FCAF3D or TR3D.
    Sparse(Fcaf3d),
    /// VoteNet.
    VoteNet(VoteNet),
}

impl Network {
    /// A freshly initialised network of `config`.
    pub fn new(config: NetworkConfig) -> Result<Self, LearnedError> {
        Ok(match config {
            NetworkConfig::Sparse(c) => Self::Sparse(Fcaf3d::new(c)?),
            NetworkConfig::VoteNet(c) => Self::VoteNet(VoteNet::new(c)?),
        })
    }

    /// Its configuration.
    #[must_use]
    pub fn config(&self) -> NetworkConfig {
        match self {
            Self::Sparse(m) => NetworkConfig::Sparse(m.config.clone()),
            Self::VoteNet(m) => NetworkConfig::VoteNet(m.config.clone()),
        }
    }

    /// Every trainable variable with its name, in a fixed order.
    pub fn named_vars(&self) -> Vec<(String, &Var)> {
        match self {
            Self::Sparse(m) => m.named_vars(),
            Self::VoteNet(m) => m.named_vars(),
        }
    }

    /// Every batch norm with its name, in a fixed order.
    pub fn named_norms(&self) -> Vec<(String, &SparseBatchNorm)> {
        match self {
            Self::Sparse(m) => m.named_norms(),
            Self::VoteNet(m) => m.named_norms(),
        }
    }

    /// The trainable variables (for the optimiser).
    pub fn vars(&self) -> Vec<Var> {
        self.named_vars().into_iter().map(|(_, v)| v.clone()).collect()
    }

    /// Number of trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.named_vars().iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// One optimisation step on `batch` (already augmented).
    pub fn train_step(&self, opt: &mut AdamW, batch: &[&TrainSample]) -> Result<StepStats, LearnedError> {
        match self {
            Self::Sparse(m) => crate::fcaf3d::train::train_step(m, opt, batch),
            Self::VoteNet(m) => crate::votenet::train::train_step(m, opt, batch),
        }
    }

    /// Detections in `cloud`'s frame by `inference`, best first, before any final threshold. An empty cloud
    /// has none.
    pub fn detect(&self, cloud: &ObservedCloud, inference: &InferenceConfig) -> Result<Vec<Detection>, LearnedError> {
        cloud.validate()?;
        if cloud.is_empty() {
            return Ok(Vec::new());
        }
        let dets = match self {
            Self::Sparse(m) => {
                let pts: Vec<(u32, [f32; 3])> = cloud.positions().iter().map(|p| (0, p.to_array())).collect();
                let xs = voxelize(&pts, cloud.colors(), m.config.voxel_m)?;
                let levels = m.forward(&xs, &CoordinateManager::new(), false)?;
                crate::fcaf3d::detect(&levels, inference, m.config.voxel_m, 1)?
            }
            Self::VoteNet(m) => {
                let pts: Vec<[f32; 3]> = cloud.positions().iter().map(|p| p.to_array()).collect();
                let pts = sample_points(&pts, m.config.input_points, sampling_seed(&pts, m.config.seed));
                let inputs = [pts];
                let out = m.forward(&inputs, ProposalSampling::Seeds, false)?;
                crate::votenet::inference::detect(&out, &inputs, inference, m.config.train_box())?
            }
        };
        Ok(dets.into_iter().next().unwrap_or_default())
    }
}
