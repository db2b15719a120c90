//! The detectors `eval` and `detect` can run, chosen by name: `geometric` (the baseline in `detector`),
//! `fcaf3d-lychee` (the learned detector, `learned::fcaf3d`, with shipped or given weights) or
//! `cmd:"PROGRAM ARGS"` (any program, [`crate::external_detector`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};

use detector::{Detection, GeometricDetector, ObservedCloud};
use learned::learned_detector::LearnedDetector;

use crate::external_detector::{ExternalDetector, COMMAND_PREFIX};

/// The built-in detectors' names (`eval --detector` also takes `cmd:"PROGRAM ARGS"`).
pub const BUILT_IN_NAMES: [&str; 5] = ["geometric", LEARNED_NAME, FCAF3D_NAME, TR3D_NAME, VOTENET_NAME];

/// The detectors this version has, for messages.
pub const DETECTOR_NAMES: &str = "`geometric`, `fcaf3d-lychee`, `fcaf3d`, `tr3d`, `votenet` or `cmd:\"PROGRAM ARGS\"`";

/// The paper's learned detector, Fcaf3d-lychee: the default.
pub const LEARNED_NAME: &str = "fcaf3d-lychee";

/// FCAF3D (`learned::fcaf3d::Fcaf3dConfig::fcaf3d`), Table 1's first row.
pub const FCAF3D_NAME: &str = "fcaf3d";

/// TR3D (`learned::fcaf3d::Fcaf3dConfig::tr3d`), Table 1's third row.
pub const TR3D_NAME: &str = "tr3d";

/// VoteNet (`learned::votenet`), Table 1's second row.
pub const VOTENET_NAME: &str = "votenet";

/// The learned models, by the name `--detector`, `train --model` and the weights' files use.
pub const LEARNED_NAMES: [&str; 4] = [LEARNED_NAME, FCAF3D_NAME, TR3D_NAME, VOTENET_NAME];

/// The weights `fcaf3d-lychee` uses when none are given: the CPU config trained by `lychee-sim train`
/// (docs/learned-detector.md), with `.json` (model config) and `.detector.json` (score threshold) beside it.
#[must_use]
pub fn shipped_weights() -> PathBuf {
    shipped_weights_of(LEARNED_NAME)
}

/// The shipped weights of learned model `name` ([`LEARNED_NAMES`]): `assets/models/NAME-cpu.safetensors`.
#[must_use]
pub fn shipped_weights_of(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("assets/models/{name}-cpu.safetensors"))
}

/// The files a learned detector is loaded from: the weights, then the model config and the detector settings
/// beside them (`NAME.json`, `NAME.detector.json`; a file that is absent is skipped).
#[must_use]
pub fn learned_detector_files(weights: &Path) -> Vec<PathBuf> {
    let beside =
        [learned::checkpoint::config_path(weights), learned::learned_detector::DetectorSettings::path(weights)];
    std::iter::once(weights.to_path_buf()).chain(beside.into_iter().filter(|p| p.exists())).collect()
}

/// What [`learned_detector_sha256`] covers, in words (for the records that carry it).
pub const LEARNED_SHA256_COVERS: &str = "the weights (.safetensors), then their .json and .detector.json, each \
     preceded by its length in bytes (u64, little-endian)";

/// SHA-256 (hex) of the learned detector's files ([`learned_detector_files`]) read as one stream, each file
/// preceded by its length in bytes (8, little-endian), so that no two sets of files hash alike.
///
/// # Errors
/// A file that cannot be read.
pub fn learned_detector_sha256(weights: &Path) -> Result<String> {
    use sha2::{Digest, Sha256};
    let mut hash = Sha256::new();
    for file in learned_detector_files(weights) {
        let bytes = std::fs::read(&file).with_context(|| format!("cannot read {}", file.display()))?;
        hash.update((bytes.len() as u64).to_le_bytes());
        hash.update(&bytes);
    }
    Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// A detector that turns a stitched, voxelised cloud in the arm base frame into picking points.
#[derive(Clone, Debug)]
pub enum SceneDetector {
    /// The geometric baseline.
    Geometric(GeometricDetector),
    /// The learned Fcaf3d-lychee network, with [`learned_detector_sha256`] of the files it was loaded from.
    Learned(Arc<LearnedDetector>, String),
    /// An external program run per scene.
    External(ExternalDetector),
    /// A function in this process (the Python package's callables).
    InProcess(InProcessDetector),
}

/// The detections of a cloud, or why there are none.
pub type DetectFn = dyn Fn(&ObservedCloud) -> Result<Vec<Detection>> + Send + Sync;

/// A detector that is a function in this process, given the observed cloud only. Its detections are checked
/// like an external program's ([`crate::external_detector::validate_detections`]).
#[derive(Clone)]
pub struct InProcessDetector(pub Arc<DetectFn>);

impl std::fmt::Debug for InProcessDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("InProcessDetector")
    }
}

impl SceneDetector {
    /// The detector called `name`; `timeout` limits an external program per scene; `weights` are the learned
    /// detector's (default [`shipped_weights`]) and refused for the others.
    pub fn from_name(name: &str, timeout: Duration, weights: Option<&Path>) -> Result<Self> {
        let learned = LEARNED_NAMES.contains(&name);
        if !learned {
            if let Some(w) = weights {
                anyhow::bail!(
                    "weights {} given, but detector `{name}` takes none (only the learned ones do: {})",
                    w.display(),
                    LEARNED_NAMES.join(", ")
                );
            }
        }
        if name == "geometric" {
            return Ok(Self::Geometric(GeometricDetector { config: detector::GeometricConfig::default() }));
        }
        if learned {
            let path = weights.map_or_else(|| shipped_weights_of(name), Path::to_path_buf);
            if weights.is_none() && !path.exists() {
                anyhow::bail!(
                    "detector `{name}`: no trained weights at {} (train some with `lychee-sim train --model {name}` and pass --weights FILE)",
                    path.display()
                );
            }
            let d = LearnedDetector::load(&path).with_context(|| format!("detector `{name}`"))?;
            return Ok(Self::Learned(Arc::new(d), learned_detector_sha256(&path)?));
        }
        match name.strip_prefix(COMMAND_PREFIX) {
            Some(command_line) => Ok(Self::External(ExternalDetector::parse(command_line, timeout)?)),
            None => anyhow::bail!("unknown detector `{name}` (this version has {DETECTOR_NAMES})"),
        }
    }

    /// The SHA-256 of the learned detector's weights and configs ([`learned_detector_sha256`]); `None` for the
    /// others.
    #[must_use]
    pub fn weights_sha256(&self) -> Option<&str> {
        match self {
            Self::Learned(_, sha256) => Some(sha256),
            Self::Geometric(_) | Self::External(_) | Self::InProcess(_) => None,
        }
    }

    /// The detections of scene `scene_seed`'s cloud. The seed names the scene in error messages; no detector
    /// is given it.
    pub fn detect(&self, cloud_in_base: &ObservedCloud, scene_seed: u64) -> Result<Vec<Detection>> {
        match self {
            Self::Geometric(d) => Ok(d.detect(cloud_in_base)),
            Self::Learned(d, _) => {
                d.detect(cloud_in_base).with_context(|| format!("scene seed {scene_seed}: {LEARNED_NAME}"))
            }
            Self::External(d) => d.detect(cloud_in_base, scene_seed),
            Self::InProcess(d) => (d.0)(cloud_in_base)
                .and_then(|dets| crate::external_detector::validate_detections(&dets).map(|()| dets))
                .with_context(|| format!("scene seed {scene_seed}: detector")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_weights_are_the_files_their_record_names() {
        let shipped: Vec<&str> = LEARNED_NAMES.into_iter().filter(|n| shipped_weights_of(n).exists()).collect();
        assert_eq!(shipped, LEARNED_NAMES, "every learned model ships weights");
        // The comparison's box-supervision row ships beside them, as Fcaf3d-lychee weights of its own name.
        let box_row = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/fcaf3d-lychee-box-cpu.safetensors");
        let files = shipped.iter().map(|&n| (n, shipped_weights_of(n))).chain([(LEARNED_NAME, box_row)]);
        for (name, weights) in files {
            let record_path = weights.with_extension("record.json");
            let record: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&record_path).expect("record")).expect("record JSON");
            assert_eq!(record["model"].as_str(), Some(name), "{}", record_path.display());
            let sha256 = learned_detector_sha256(&weights).expect("hash");
            assert_eq!(record["detector_weights_sha256"].as_str(), Some(sha256.as_str()), "{}", record_path.display());
            let d = SceneDetector::from_name(name, Duration::from_secs(1), Some(&weights)).expect("the weights load");
            assert_eq!(d.weights_sha256(), Some(sha256.as_str()));
        }
    }

    #[test]
    fn shipped_weights_load_and_weights_are_refused_elsewhere() {
        let d = SceneDetector::from_name(LEARNED_NAME, Duration::from_secs(1), None).expect("the shipped weights load");
        let SceneDetector::Learned(d, _) = d else { panic!("not the learned detector") };
        assert!((0.0..=1.0).contains(&d.min_score));
        assert!(d.detect(&ObservedCloud::default()).expect("empty cloud").is_empty());
        let err = SceneDetector::from_name("geometric", Duration::from_secs(1), Some(&shipped_weights()))
            .expect_err("weights refused");
        assert!(err.to_string().contains("takes none"));
        assert!(SceneDetector::from_name("fcaf3d-plain", Duration::from_secs(1), None).is_err());
    }
}
