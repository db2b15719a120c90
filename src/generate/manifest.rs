//! The records of a training set: `scenes/NNNNNN/scene.json` (one per scene, written last: a scene is
//! complete when it exists and its checksums verify), the shard manifests `shards/shard-I-of-N.json`, and the
//! top-level `manifest.json`. None of them holds a wall time, so the same command gives the same bytes.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::shard::Shard;

/// Format tag of [`SceneRecord::format`].
pub const SCENE_RECORD_FORMAT: &str = "lychee-sim-scene-v1";
/// Format tag of [`ShardManifest::format`].
pub const SHARD_MANIFEST_FORMAT: &str = "lychee-sim-shard-v1";
/// Format tag of [`Manifest::format`].
pub const MANIFEST_FORMAT: &str = "lychee-sim-training-set-v1";

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a file's contents, hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(sha256_hex(&bytes))
}

/// Which split a scene belongs to: 8:2 by global scene index, `index % 5 == 4` → `val`.
pub fn split_of(index: u64) -> &'static str {
    if index % 5 == 4 {
        "val"
    } else {
        "train"
    }
}

/// The scenario a set was made from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScenarioId {
    /// The scenario's `name`.
    pub name: String,
    /// SHA-256 (hex) of the scenario's canonical JSON serialisation (every field, presets applied).
    pub sha256: String,
}

/// One 3-D box of a target in the mmdetection3d DEPTH frame (see [`super::mmdet3d`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Box3dRecord {
    /// The target's index in the scene (`targets.json` `id`).
    pub target_id: u32,
    /// `[cx, cy, cz, dx, dy, dz, yaw]`: gravity centre (metres), full sizes (metres), yaw 0 (radians).
    pub bbox_3d: Vec<f64>,
}

/// One target's picking point in one colour image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeypointRecord {
    /// The target's index in the scene.
    pub target_id: u32,
    /// Keypoint `[x, y]` in COCO pixel coordinates (pixel corners: the top-left pixel spans 0..1), pixels.
    pub xy_px: [f64; 2],
    /// COCO visibility: 2 = visible (the occlusion measurement's ray test from this view), 1 = hidden.
    pub v: u8,
    /// Box `[x, y, w, h]` of the projected picking-point box (ARCHITECTURE.md, "Ground truth"), clipped to the image, pixels.
    pub bbox_px: [f64; 4],
}

/// The annotations of one colour image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewAnnotations {
    /// `frontal`, `left45` or `right45`.
    pub name: String,
    /// Colour image path relative to the set's root.
    pub image: String,
    /// YOLO copy of the image, relative to the set's root.
    pub yolo_image: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Picking points that project inside the image.
    pub keypoints: Vec<KeypointRecord>,
}

/// `scenes/NNNNNN/scene.json`: what the scene is and every file it wrote, with checksums. Written last.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// [`SCENE_RECORD_FORMAT`].
    pub format: String,
    /// Global scene index.
    pub index: u64,
    /// Scene seed (derived from the run seed and the index).
    pub seed: u64,
    /// The run seed.
    pub run_seed: u64,
    /// The scenario.
    pub scenario: ScenarioId,
    /// Requested occlusion level of the primary target.
    pub requested_level: String,
    /// Measured level of the primary target.
    pub measured_level: String,
    /// The sky the scene was lit under: `clear` or `overcast` (a record without it predates the sky presets,
    /// so its scene is made again on resume).
    pub sky: scenes::Sky,
    /// `train` or `val`.
    pub split: String,
    /// Colour image extension, `png` or `jpg`.
    pub image_ext: String,
    /// The scene's cultivar, wind and ambient light, when the scenario's `[mix]` varies them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<crate::scenario::Conditions>,
    /// Points in `cloud.ply` and the mmdet3d `.bin`.
    pub points: usize,
    /// The scored targets' boxes (targets whose measured level is not `hidden`; none when not aimed).
    pub boxes_3d: Vec<Box3dRecord>,
    /// How the robot aimed its close views (docs/episode.md); absent in sets written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aim: Option<SceneAim>,
    /// Per view, the picking points in its colour image.
    pub views: Vec<ViewAnnotations>,
    /// Every file of the scene (relative to the set's root) and its SHA-256, hex; scene.json itself excluded.
    pub files: BTreeMap<String, String>,
}

/// `scene.json`'s `aim`: how the robot aimed its close views at the scene's primary target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneAim {
    /// `approach` or `oracle`.
    pub mode: String,
    /// Whether it took close views; a scene not aimed has no views, an empty cloud and no boxes.
    pub aimed: bool,
    /// Distance of the aim point from the primary's true picking point, m (absent when not aimed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_m: Option<f64>,
    /// Approach views taken.
    pub approach_views: usize,
    /// The close views' stand-off as planned, m.
    pub standoff_m: f64,
}

impl SceneAim {
    /// The record of a scene's aim.
    #[must_use]
    pub fn of(aim: &crate::runner::AimRecord) -> Self {
        Self {
            mode: aim.mode.name().to_string(),
            aimed: aim.aimed(),
            error_m: aim.error_m,
            approach_views: aim.approach_views,
            standoff_m: aim.standoff_m,
        }
    }
}

impl SceneRecord {
    /// Reads a record; `None` when the file is missing or unreadable (an incomplete scene).
    pub fn read(path: &Path) -> Option<Self> {
        let bytes = std::fs::read(path).ok()?;
        serde_json::from_slice(&bytes).ok()
    }

    /// The record's bytes (pretty JSON and a newline).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut b = serde_json::to_vec_pretty(self).context("scene.json")?;
        b.push(b'\n');
        Ok(b)
    }

    /// The bytes of file `rel` of this scene (relative to the set's `root`), checked against its SHA-256 here.
    pub fn read_file(&self, root: &Path, rel: &str) -> Result<Vec<u8>> {
        let want = self.files.get(rel).with_context(|| format!("scene {}: scene.json lists no {rel}", self.index))?;
        let path = root.join(rel);
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        if sha256_hex(&bytes) != *want {
            anyhow::bail!("{}: SHA-256 differs from scene.json (changed since generate?)", path.display());
        }
        Ok(bytes)
    }

    /// Whether every listed file under `root` exists with its checksum.
    pub fn files_verify(&self, root: &Path) -> bool {
        self.files.iter().all(|(rel, sum)| sha256_file(&root.join(rel)).is_ok_and(|s| &s == sum))
    }
}

/// One scene in a shard manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardScene {
    /// Global scene index.
    pub index: u64,
    /// SHA-256 of its `scene.json`.
    pub record_sha256: String,
}

/// `shards/shard-I-of-N.json`: what one shard wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    /// [`SHARD_MANIFEST_FORMAT`].
    pub format: String,
    /// lychee-sim version.
    pub version: String,
    /// The run seed.
    pub run_seed: u64,
    /// The scenario.
    pub scenario: ScenarioId,
    /// Scenes in the whole set (all shards).
    pub count: u64,
    /// Colour image extension, `png` or `jpg`.
    pub image_ext: String,
    /// This shard.
    pub shard: Shard,
    /// Its scenes, ascending.
    pub scenes: Vec<ShardScene>,
}

/// One scene in `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestScene {
    /// Global scene index.
    pub index: u64,
    /// Scene seed.
    pub seed: u64,
    /// Requested level of the primary target.
    pub requested_level: String,
    /// Measured level of the primary target.
    pub measured_level: String,
    /// `train` or `val`.
    pub split: String,
    /// SHA-256 of `scene.json`.
    pub record_sha256: String,
    /// Every file of the scene and its SHA-256.
    pub files: BTreeMap<String, String>,
}

/// `manifest.json`: the whole set. Independent of how it was sharded (the shards' own manifests are in
/// `shards/`), so a merged set and an unsharded one have the same bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// lychee-sim version (`CARGO_PKG_VERSION`).
    pub version: String,
    /// The run seed.
    pub run_seed: u64,
    /// The scenario.
    pub scenario: ScenarioId,
    /// Number of scenes.
    pub count: u64,
    /// Scenes per split.
    pub splits: BTreeMap<String, u64>,
    /// How the mmdet3d DEPTH frame is made from the arm base frame.
    pub mmdet3d_frame: String,
    /// The scenes, ascending.
    pub scenes: Vec<ManifestScene>,
    /// The set-level files (info pickles, COCO, YOLO data.yaml, configs) and their SHA-256.
    pub files: BTreeMap<String, String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_scene_in_five_is_val() {
        for start in [0u64, 3, 1000] {
            assert_eq!((start..start + 5).filter(|&i| split_of(i) == "val").count(), 1);
        }
        assert_eq!(split_of(4), "val");
        assert_eq!(split_of(0), "train");
    }

    #[test]
    fn sha256_matches_the_standard_vector() {
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }
}
