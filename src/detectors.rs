//! The detectors `eval` and `detect` can run, chosen by name: `geometric` (the baseline in `detector`),
//! `fcaf3d-lychee` (the learned detector, `learned::fcaf3d`, with shipped or given weights) or
//! `cmd:"PROGRAM ARGS"` (any program, [`crate::external_detector`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};

use detector::{Detection, GeometricDetector, ObservedCloud};
use learned::fcaf3d::Fcaf3dDetector;

use crate::external_detector::{ExternalDetector, COMMAND_PREFIX};

/// The built-in detectors' names (`eval --detector` also takes `cmd:"PROGRAM ARGS"`).
pub const BUILT_IN_NAMES: [&str; 2] = ["geometric", LEARNED_NAME];

/// The detectors this version has, for messages.
pub const DETECTOR_NAMES: &str = "`geometric`, `fcaf3d-lychee` or `cmd:\"PROGRAM ARGS\"`";

/// The learned detector's name.
pub const LEARNED_NAME: &str = "fcaf3d-lychee";

/// The weights `fcaf3d-lychee` uses when none are given: the CPU config trained by `lychee-sim train`
/// (docs/learned-detector.md), with `.json` (model config) and `.detector.json` (score threshold) beside it.
#[must_use]
pub fn shipped_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/fcaf3d-lychee-cpu.safetensors")
}

/// A detector that turns a stitched, voxelised cloud in the arm base frame into picking points.
#[derive(Clone, Debug)]
pub enum SceneDetector {
    /// The geometric baseline.
    Geometric(GeometricDetector),
    /// The learned Fcaf3d-lychee network.
    Learned(Arc<Fcaf3dDetector>),
    /// An external program run per scene.
    External(ExternalDetector),
}

impl SceneDetector {
    /// The detector called `name`; `timeout` limits an external program per scene; `weights` are the learned
    /// detector's (default [`shipped_weights`]) and refused for the others.
    pub fn from_name(name: &str, timeout: Duration, weights: Option<&Path>) -> Result<Self> {
        if name != LEARNED_NAME {
            if let Some(w) = weights {
                anyhow::bail!(
                    "weights {} given, but detector `{name}` takes none (only `{LEARNED_NAME}` does)",
                    w.display()
                );
            }
        }
        if name == "geometric" {
            return Ok(Self::Geometric(GeometricDetector { config: detector::GeometricConfig::default() }));
        }
        if name == LEARNED_NAME {
            let path = weights.map_or_else(shipped_weights, Path::to_path_buf);
            if weights.is_none() && !path.exists() {
                anyhow::bail!(
                    "detector `{LEARNED_NAME}`: no trained weights at {} (train some with `lychee-sim train` and pass --weights FILE)",
                    path.display()
                );
            }
            let d = Fcaf3dDetector::load(&path).with_context(|| format!("detector `{LEARNED_NAME}`"))?;
            return Ok(Self::Learned(Arc::new(d)));
        }
        match name.strip_prefix(COMMAND_PREFIX) {
            Some(command_line) => Ok(Self::External(ExternalDetector::parse(command_line, timeout)?)),
            None => anyhow::bail!("unknown detector `{name}` (this version has {DETECTOR_NAMES})"),
        }
    }

    /// The detections of scene `scene_seed`'s cloud. The seed names the scene in error messages; no detector
    /// is given it.
    pub fn detect(&self, cloud_in_base: &ObservedCloud, scene_seed: u64) -> Result<Vec<Detection>> {
        match self {
            Self::Geometric(d) => Ok(d.detect(cloud_in_base)),
            Self::Learned(d) => {
                d.detect(cloud_in_base).with_context(|| format!("scene seed {scene_seed}: {LEARNED_NAME}"))
            }
            Self::External(d) => d.detect(cloud_in_base, scene_seed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_weights_load_and_weights_are_refused_elsewhere() {
        let d = SceneDetector::from_name(LEARNED_NAME, Duration::from_secs(1), None).expect("the shipped weights load");
        let SceneDetector::Learned(d) = d else { panic!("not the learned detector") };
        assert!((0.0..=1.0).contains(&d.min_score));
        assert!(d.detect(&ObservedCloud::default()).expect("empty cloud").is_empty());
        let err = SceneDetector::from_name("geometric", Duration::from_secs(1), Some(&shipped_weights()))
            .expect_err("weights refused");
        assert!(err.to_string().contains("takes none"));
        assert!(SceneDetector::from_name("fcaf3d", Duration::from_secs(1), None).is_err());
    }
}
