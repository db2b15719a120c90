//! Helpers shared by the integration tests that compare generated sets.

use std::collections::BTreeMap;
use std::path::Path;

/// Every file of the set in `root` by its relative path, except `shards/` and `timing.json` (how a set was
/// made, not what it holds).
pub fn set_files(root: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).expect("read dir").flatten() {
            let p = e.path();
            let rel = p.strip_prefix(root).expect("under root").to_string_lossy().replace('\\', "/");
            if p.is_dir() {
                if rel != "shards" {
                    walk(root, &p, out);
                }
            } else if rel != "timing.json" {
                out.insert(rel, std::fs::read(&p).expect("read file"));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

/// Fails unless the sets in `a` and `b` hold the same files with the same bytes (see [`set_files`]).
pub fn assert_same_set(a: &Path, b: &Path, what: &str) {
    let (fa, fb) = (set_files(a), set_files(b));
    let only_a: Vec<&String> = fa.keys().filter(|k| !fb.contains_key(*k)).collect();
    let only_b: Vec<&String> = fb.keys().filter(|k| !fa.contains_key(*k)).collect();
    assert!(
        only_a.is_empty() && only_b.is_empty(),
        "{what}: files only in the baseline {only_a:?}, only in the other {only_b:?}"
    );
    let differ: Vec<&String> = fa.iter().filter(|(k, v)| fb.get(*k) != Some(v)).map(|(k, _)| k).collect();
    assert!(differ.is_empty(), "{what}: files differ: {differ:?}");
    assert!(fa.len() > 60, "{what}: only {} files", fa.len());
}
