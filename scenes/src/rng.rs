//! Random streams: every subsystem draws from its own stream derived from (seed, scene index, name), so
//! re-rolling one subsystem (say, leaves) never moves another (branches). ARCHITECTURE.md, "Determinism".

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a bijective 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a hash of a subsystem name.
fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The seed of subsystem `name` for scene `scene_index` of a run seeded with `seed`.
pub fn derive_seed(seed: u64, scene_index: u64, name: &str) -> u64 {
    mix64(mix64(seed ^ mix64(scene_index)) ^ name_hash(name))
}

/// A ChaCha8 stream for subsystem `name` of scene `scene_index`.
pub fn stream(seed: u64, scene_index: u64, name: &str) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(seed, scene_index, name))
}

/// The seed of item `index` (one cluster, one shoot, one leaf) of subsystem `name`: every item has a stream
/// of its own, so how many draws one item makes (a leaf's pair count, a cluster's fruit count) never moves
/// the next item, and adding items never moves the earlier ones.
pub fn derive_item_seed(seed: u64, scene_index: u64, name: &str, index: u64) -> u64 {
    mix64(derive_seed(seed, scene_index, name) ^ mix64(index.wrapping_add(0x5EED)))
}

/// A ChaCha8 stream for item `index` of subsystem `name` of scene `scene_index` ([`derive_item_seed`]).
pub fn item_stream(seed: u64, scene_index: u64, name: &str, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_item_seed(seed, scene_index, name, index))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_name_and_index() {
        assert_ne!(derive_seed(1, 0, "leaves"), derive_seed(1, 0, "branches"));
        assert_ne!(derive_seed(1, 0, "leaves"), derive_seed(1, 1, "leaves"));
        assert_eq!(derive_seed(7, 3, "fruit"), derive_seed(7, 3, "fruit"));
    }

    #[test]
    fn item_streams_differ_by_item_and_from_the_subsystem_stream() {
        let items: std::collections::HashSet<u64> = (0..1000).map(|i| derive_item_seed(1, 0, "leaves", i)).collect();
        assert_eq!(items.len(), 1000);
        assert!(!items.contains(&derive_seed(1, 0, "leaves")));
        assert_ne!(derive_item_seed(1, 0, "leaves", 3), derive_item_seed(1, 0, "shoots", 3));
        assert_ne!(derive_item_seed(1, 0, "leaves", 3), derive_item_seed(1, 1, "leaves", 3));
    }
}
