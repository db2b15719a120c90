//! A small process-wide cache of values computed from a lens (ray tables, unprojection tables): every capture
//! of a run shares its lenses, and solving a lens for every pixel costs more than using the result.

use std::sync::{Arc, Mutex};

use crate::lens::RationalLens;

/// Up to `capacity` values keyed by the lens they were built from, the oldest evicted first. Usable in a
/// `static` ([`LensCache::new`] is `const`). A poisoned lock only costs the caching: the value is built anew.
pub struct LensCache<T> {
    capacity: usize,
    entries: Mutex<Vec<(RationalLens, Arc<T>)>>,
}

impl<T> LensCache<T> {
    /// An empty cache that keeps at most `capacity` lenses (at least one).
    #[must_use]
    pub const fn new(capacity: usize) -> Self {
        Self { capacity: if capacity == 0 { 1 } else { capacity }, entries: Mutex::new(Vec::new()) }
    }

    /// The value of `lens`, built by `build` on first use; `build`'s error is returned and nothing is kept.
    pub fn get_or_try_build<E>(
        &self,
        lens: &RationalLens,
        build: impl FnOnce(&RationalLens) -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        if let Ok(entries) = self.entries.lock() {
            if let Some((_, value)) = entries.iter().find(|(l, _)| l == lens) {
                return Ok(Arc::clone(value));
            }
        }
        // Built outside the lock: two threads may build the same lens once each, but neither waits on the other.
        let value = Arc::new(build(lens)?);
        if let Ok(mut entries) = self.entries.lock() {
            if entries.len() >= self.capacity {
                entries.remove(0);
            }
            entries.push((*lens, Arc::clone(&value)));
        }
        Ok(value)
    }

    /// The value of `lens`, built by `build` on first use.
    pub fn get_or_build(&self, lens: &RationalLens, build: impl FnOnce(&RationalLens) -> T) -> Arc<T> {
        match self.get_or_try_build(lens, |l| Ok::<T, std::convert::Infallible>(build(l))) {
            Ok(value) => value,
            Err(never) => match never {},
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens(width: u32) -> RationalLens {
        RationalLens::pinhole(width, 3, 2.0, 2.0, 1.5, 1.0, 1.0)
    }

    #[test]
    fn a_lens_is_built_once_and_the_oldest_lens_is_evicted() {
        let cache = LensCache::new(2);
        let mut builds = 0;
        let mut get = |w: u32| {
            cache.get_or_build(&lens(w), |l| {
                builds += 1;
                l.width
            })
        };
        let first = get(4);
        assert!(Arc::ptr_eq(&first, &get(4)));
        get(5);
        get(6); // evicts 4
        assert_eq!((*get(5), *get(6)), (5, 6));
        let again = get(4);
        assert!(!Arc::ptr_eq(&first, &again));
        assert_eq!(builds, 4);
    }

    #[test]
    fn a_failed_build_keeps_nothing() {
        let cache: LensCache<u32> = LensCache::new(2);
        assert_eq!(cache.get_or_try_build(&lens(4), |_| Err("bad lens")), Err("bad lens"));
        assert_eq!(*cache.get_or_build(&lens(4), |l| l.width), 4);
    }
}
