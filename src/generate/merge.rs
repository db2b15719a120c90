//! `lychee-sim merge --out DIR`: the set-level files of a training set, built from its scene records —
//! `mmdet3d/lychee_infos_{train,val}.pkl` (+ the example config and dataset module), `coco/{train,val}.json`,
//! `yolo/data.yaml`, and `manifest.json` (last). An unsharded `generate` ends with it; after a sharded run it
//! is run once when every shard has finished. The files depend only on the scene records, never on how the
//! scenes were sharded, so a merged set has the bytes of an unsharded one.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::{bail, Context, Result};

use super::layout::scene_dir;
use super::manifest::{sha256_hex, split_of, Manifest, ManifestScene, SceneRecord, ShardManifest, MANIFEST_FORMAT};
use super::{keypoints, mmdet3d};

/// What [`merge`] found.
#[derive(Clone, Debug)]
pub struct MergeSummary {
    /// Scenes in the set.
    pub scenes: u64,
    /// Shards that wrote them.
    pub shards: u64,
    /// Scenes per split.
    pub splits: BTreeMap<String, u64>,
    /// 3-D boxes in the info files.
    pub boxes: usize,
    /// 2-D keypoint labels per COCO visibility flag.
    pub keypoints_by_visibility: BTreeMap<u8, usize>,
    /// The set's size on disk.
    pub disk: super::disk_usage::DiskUsage,
}

fn read_shard_manifests(root: &Path) -> Result<Vec<ShardManifest>> {
    let dir = root.join("shards");
    let entries = std::fs::read_dir(&dir).with_context(|| {
        format!("{} has no shards/ folder: run `lychee-sim generate --out {}` first", root.display(), root.display())
    })?;
    let mut paths: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("shard-") && n.ends_with(".json") && !n.ends_with(".timing.json"))
        })
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let bytes = std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
            serde_json::from_slice(&bytes).with_context(|| format!("{} is not a shard manifest", p.display()))
        })
        .collect()
}

/// Builds the set-level files of the set in `root` (see the module docs). Errors, writing nothing, when a shard
/// is missing, the shards disagree (seed, scenario, count, image format), or a scene's record or files are
/// missing or changed since its shard wrote it.
pub fn merge(root: &Path) -> Result<MergeSummary> {
    let shards = read_shard_manifests(root)?;
    let Some(first) = shards.first() else {
        bail!("{}/shards holds no shard manifest: run `lychee-sim generate` first", root.display());
    };
    let n = first.shard.count;
    for s in &shards {
        if s.run_seed != first.run_seed
            || s.scenario != first.scenario
            || s.count != first.count
            || s.image_ext != first.image_ext
        {
            bail!(
                "shard {} disagrees with shard {} (seed, scenario, --count or --jpeg): one folder holds one set",
                s.shard.label(),
                first.shard.label()
            );
        }
        if s.shard.count != n {
            bail!("shards of {} and {} in one folder: remove the stale shards/ files", n, s.shard.count);
        }
    }
    let have: BTreeSet<u64> = shards.iter().map(|s| s.shard.index).collect();
    if let Some(missing) = (0..n).find(|i| !have.contains(i)) {
        bail!("shard {missing}/{n} has not finished (no shards/shard-{missing}-of-{n}.json)");
    }
    let mut record_sums: BTreeMap<u64, &str> = BTreeMap::new();
    for s in &shards {
        for sc in &s.scenes {
            record_sums.insert(sc.index, &sc.record_sha256);
        }
    }
    let mut records = Vec::with_capacity(first.count as usize);
    let mut scenes = Vec::with_capacity(first.count as usize);
    for index in 0..first.count {
        let sum = record_sums.get(&index).with_context(|| format!("scene {index} is in no shard manifest"))?;
        let path = root.join(scene_dir(index)).join("scene.json");
        let bytes = std::fs::read(&path).with_context(|| format!("scene {index}: cannot read {}", path.display()))?;
        let record_sha256 = sha256_hex(&bytes);
        if record_sha256 != *sum {
            bail!("scene {index}: {} changed since its shard wrote it; rerun that shard", path.display());
        }
        let r: SceneRecord =
            serde_json::from_slice(&bytes).with_context(|| format!("{} is not a scene record", path.display()))?;
        if let Some(f) = r.files.keys().find(|f| !root.join(f).is_file()) {
            bail!("scene {index}: {f} is missing; rerun its shard");
        }
        scenes.push(ManifestScene {
            index,
            seed: r.seed,
            requested_level: r.requested_level.clone(),
            measured_level: r.measured_level.clone(),
            split: r.split.clone(),
            record_sha256,
            files: r.files.clone(),
        });
        records.push(r);
    }

    let mut files: BTreeMap<String, String> = BTreeMap::new();
    let mut put = |rel: &str, bytes: &[u8]| -> Result<()> {
        let path = root.join(rel);
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p).with_context(|| format!("cannot create folder {}", p.display()))?;
        }
        interchange::write_atomic(&path, bytes)?;
        files.insert(rel.to_string(), sha256_hex(bytes));
        Ok(())
    };
    let mut splits = BTreeMap::new();
    for split in ["train", "val"] {
        let of_split = || records.iter().filter(move |r| r.split == split);
        splits.insert(split.to_string(), of_split().count() as u64);
        put(&format!("mmdet3d/lychee_infos_{split}.pkl"), &mmdet3d::info_pickle(of_split())?)?;
        put(&format!("coco/{split}.json"), &keypoints::coco_json(of_split())?)?;
        // Ultralytics needs both image folders to exist, even for a set with no val scene.
        std::fs::create_dir_all(root.join(format!("yolo/images/{split}"))).context("yolo/images")?;
        std::fs::create_dir_all(root.join(format!("yolo/labels/{split}"))).context("yolo/labels")?;
    }
    put("mmdet3d/fcaf3d_lychee.py", mmdet3d::FCAF3D_CONFIG.as_bytes())?;
    put("mmdet3d/lychee_dataset.py", mmdet3d::DATASET_MODULE.as_bytes())?;
    put("yolo/data.yaml", keypoints::YOLO_DATA_YAML.as_bytes())?;
    debug_assert!(records.iter().all(|r| r.split == split_of(r.index)));

    let manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        run_seed: first.run_seed,
        scenario: first.scenario.clone(),
        count: first.count,
        splits: splits.clone(),
        mmdet3d_frame: mmdet3d::FRAME_NOTE.into(),
        scenes,
        files,
    };
    let mut bytes = serde_json::to_vec_pretty(&manifest).context("manifest.json")?;
    bytes.push(b'\n');
    interchange::write_atomic(&root.join("manifest.json"), &bytes)?;
    Ok(MergeSummary {
        scenes: first.count,
        shards: n,
        splits,
        boxes: records.iter().map(|r| r.boxes_3d.len()).sum(),
        keypoints_by_visibility: keypoints::visibility_counts(records.iter()),
        disk: super::disk_usage::disk_usage(root, first.count)?,
    })
}
