//! Where a set's files lie, relative to its root.

use super::shard::Shard;

/// Folder of scene `index`, relative to the set's root.
pub fn scene_dir(index: u64) -> String {
    format!("scenes/{index:06}")
}

/// Path of a shard's manifest, relative to the set's root.
pub fn shard_manifest_path(shard: &Shard) -> String {
    format!("shards/{}.json", shard.file_stem())
}
