//! What a training set takes on disk, by what its files hold (docs/datasets.md). A file with several
//! names (YOLO's images are hard links to the scenes' colour images) counts once, under the first name met:
//! `scenes/` is walked first.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

/// Bytes of a set by kind of content.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DiskUsage {
    /// Scenes in the set (the divisor of [`DiskUsage::bytes_per_scene`]).
    pub scenes: u64,
    /// Bytes per kind: `colour`, `depth`, `ir` (the views' images), `cloud` (`cloud.ply`), `scene_json`
    /// (records, targets, calibrations, poses), `mmdet3d`, `coco`, `yolo` (labels; images are links), `set`
    /// (manifest, shard records, timing).
    pub bytes: BTreeMap<&'static str, u64>,
}

impl DiskUsage {
    /// All bytes.
    pub fn total(&self) -> u64 {
        self.bytes.values().sum()
    }

    /// All bytes over the scene count.
    pub fn bytes_per_scene(&self) -> u64 {
        self.total() / self.scenes.max(1)
    }

    /// One line: the size per scene in MB, then each kind's share per scene.
    pub fn summary(&self) -> String {
        let mb = |b: u64| b as f64 / 1e6 / self.scenes.max(1) as f64;
        let parts: Vec<String> = self.bytes.iter().map(|(k, &b)| format!("{k} {:.2}", mb(b))).collect();
        format!("{:.2} MB per scene ({}; MB per scene)", mb(self.total()), parts.join(", "))
    }
}

/// The kind of the file at `rel` (a path relative to the set's root, `/`-separated).
fn kind(rel: &str) -> &'static str {
    let name = rel.rsplit('/').next().unwrap_or(rel);
    match rel.split('/').next() {
        Some("scenes") if name.starts_with("color.") => "colour",
        Some("scenes") if name == interchange::capture_folder::DEPTH_FILE => "depth",
        Some("scenes") if name == interchange::capture_folder::IR_FILE => "ir",
        Some("scenes") if name == "cloud.ply" => "cloud",
        Some("scenes") => "scene_json",
        Some("mmdet3d") => "mmdet3d",
        Some("coco") => "coco",
        Some("yolo") => "yolo",
        _ => "set",
    }
}

/// The disk usage of the set in `root` holding `scenes` scenes.
pub fn disk_usage(root: &Path, scenes: u64) -> Result<DiskUsage> {
    let mut usage = DiskUsage { scenes, bytes: BTreeMap::new() };
    let mut seen = HashSet::new();
    let mut top: Vec<_> = std::fs::read_dir(root)
        .with_context(|| format!("cannot read {}", root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    top.sort_by_key(|p| (!p.ends_with("scenes"), p.clone()));
    for path in top {
        walk(root, &path, &mut seen, &mut usage)?;
    }
    Ok(usage)
}

fn walk(root: &Path, path: &Path, seen: &mut HashSet<(u64, u64)>, usage: &mut DiskUsage) -> Result<()> {
    let meta = std::fs::symlink_metadata(path).with_context(|| format!("cannot read {}", path.display()))?;
    if meta.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        entries.sort();
        for e in entries {
            walk(root, &e, seen, usage)?;
        }
        return Ok(());
    }
    if !meta.is_file() || !seen.insert(file_id(&meta, path)) {
        return Ok(());
    }
    let rel = path.strip_prefix(root).unwrap_or(path).to_string_lossy().replace('\\', "/");
    *usage.bytes.entry(kind(&rel)).or_default() += meta.len();
    Ok(())
}

#[cfg(unix)]
fn file_id(meta: &std::fs::Metadata, _path: &Path) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    (meta.dev(), meta.ino())
}

/// Without inode numbers every name counts: links are then reported as copies.
#[cfg(not(unix))]
fn file_id(_meta: &std::fs::Metadata, path: &Path) -> (u64, u64) {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    path.hash(&mut h);
    (0, h.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_follow_the_set_layout() {
        assert_eq!(kind("scenes/000001/view_2/color.png"), "colour");
        assert_eq!(kind("scenes/000001/view_2/color.jpg"), "colour");
        assert_eq!(kind("scenes/000001/view_0/depth.png"), "depth");
        assert_eq!(kind("scenes/000001/view_0/ir.png"), "ir");
        assert_eq!(kind("scenes/000001/cloud.ply"), "cloud");
        assert_eq!(kind("scenes/000001/view_0/view.json"), "scene_json");
        assert_eq!(kind("mmdet3d/points/000001.bin"), "mmdet3d");
        assert_eq!(kind("yolo/images/train/000001_view_0.png"), "yolo");
        assert_eq!(kind("manifest.json"), "set");
    }

    #[cfg(unix)]
    #[test]
    fn a_hard_link_counts_once_under_the_scene() {
        let dir = std::env::temp_dir().join(format!("lychee-disk-usage-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("scenes/000000/view_0")).expect("temp files");
        std::fs::create_dir_all(dir.join("yolo/images/train")).expect("temp files");
        std::fs::write(dir.join("scenes/000000/view_0/color.png"), [0u8; 1000]).expect("temp files");
        std::fs::hard_link(dir.join("scenes/000000/view_0/color.png"), dir.join("yolo/images/train/000000_view_0.png"))
            .expect("temp files");
        std::fs::write(dir.join("manifest.json"), [0u8; 10]).expect("temp files");
        let u = disk_usage(&dir, 1).expect("temp files");
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(u.bytes.get("colour"), Some(&1000));
        assert_eq!(u.bytes.get("yolo"), None, "{u:?}");
        assert_eq!(u.total(), 1010);
    }
}
