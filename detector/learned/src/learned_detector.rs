//! A trained network as a picking-point detector, loaded from its weights file with the config and the
//! detector settings beside it.

use serde::{Deserialize, Serialize};

use crate::error::LearnedError;
use crate::fcaf3d::InferenceConfig;
use crate::network::Network;
use detector::{Detection, ObservedCloud};

/// The trained network as a picking-point detector: the network's own inference, then the detections scoring
/// at least `min_score`.
#[derive(Debug)]
pub struct LearnedDetector {
    /// The network.
    pub network: Network,
    /// Candidate selection and NMS.
    pub inference: InferenceConfig,
    /// Final score threshold (chosen on validation scenes by `lychee-sim train`).
    pub min_score: f32,
}

/// What [`LearnedDetector`] needs beside the network, saved as `NAME.detector.json` next to `NAME.safetensors`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorSettings {
    /// Candidate selection and NMS.
    pub inference: InferenceConfig,
    /// Final score threshold.
    pub min_score: f32,
}

impl Default for DetectorSettings {
    fn default() -> Self {
        Self { inference: InferenceConfig::default(), min_score: 0.5 }
    }
}

impl DetectorSettings {
    /// The settings file beside `weights`.
    #[must_use]
    pub fn path(weights: &std::path::Path) -> std::path::PathBuf {
        weights.with_extension("detector.json")
    }
}

impl LearnedDetector {
    /// Loads `weights`, the network config beside it and its [`DetectorSettings`] (defaults when that file is
    /// absent).
    pub fn load(weights: &std::path::Path) -> Result<Self, LearnedError> {
        let network = crate::checkpoint::load_weights(weights)?;
        let sp = DetectorSettings::path(weights);
        let settings = match std::fs::read_to_string(&sp) {
            Ok(text) => serde_json::from_str::<DetectorSettings>(&text)
                .map_err(|e| LearnedError::Checkpoint { path: sp.display().to_string(), reason: e.to_string() })?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => DetectorSettings::default(),
            Err(source) => return Err(LearnedError::Io { path: sp.display().to_string(), error: source }),
        };
        if !(0.0..=1.0).contains(&settings.min_score) {
            return Err(LearnedError::Checkpoint {
                path: sp.display().to_string(),
                reason: format!("min_score {} is outside [0, 1]", settings.min_score),
            });
        }
        Ok(Self { network, inference: settings.inference, min_score: settings.min_score })
    }

    /// Detections in `cloud`'s frame (`base` for stitched clouds), best first. An empty cloud has none.
    pub fn detect(&self, cloud: &ObservedCloud) -> Result<Vec<Detection>, LearnedError> {
        let mut dets = self.network.detect(cloud, &self.inference)?;
        dets.retain(|d| d.score >= self.min_score);
        Ok(dets)
    }
}
