//! A thin wrapper over kiddo's immutable kd-tree for the neighbour queries the filters and clustering need.

use std::num::NonZeroUsize;

use glam::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// A kd-tree over a slice of finite positions; items are the indices into that slice.
pub(crate) struct PointIndex {
    tree: ImmutableKdTree<f32, 3>,
}

impl PointIndex {
    /// Builds the index; `None` when the slice is empty, holds a non-finite point, or is too large for u32 items.
    pub(crate) fn new(positions: &[Vec3]) -> Option<Self> {
        let points = Self::checked_points(positions)?;
        Some(Self { tree: ImmutableKdTree::new_from_slice(&points).ok()? })
    }

    /// Like [`Self::new`], with the tree built on the rayon pool. Only for callers whose results depend on
    /// neighbour *distances* alone (ties between equidistant neighbours may be broken differently).
    pub(crate) fn new_parallel(positions: &[Vec3]) -> Option<Self> {
        let points = Self::checked_points(positions)?;
        Some(Self { tree: ImmutableKdTree::new_from_slice_parallel(&points).ok()? })
    }

    /// The positions as kiddo points; `None` when empty or not all finite.
    fn checked_points(positions: &[Vec3]) -> Option<Vec<[f32; 3]>> {
        if positions.is_empty() || positions.iter().any(|p| !p.is_finite()) {
            return None;
        }
        Some(positions.iter().map(|p| p.to_array()).collect())
    }

    /// Indices of the `k` nearest points to `query` (the query itself included when it is in the index).
    pub(crate) fn nearest_n(&self, query: Vec3, k: NonZeroUsize) -> Vec<usize> {
        self.tree
            .query(&query.to_array())
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .execute()
            .into_iter()
            .map(|r| r.item as usize)
            .collect()
    }

    /// Calls `f(distances)` with the distances (m, f64, ascending) from `positions[i]` to its `k` nearest points
    /// (itself included) for each `i` of `queries`, in `queries` order, on the calling thread; `distances`
    /// is one buffer reused across queries, so a batch allocates only the tree's own result lists. Queries in
    /// spatial order (e.g. along [`morton_order`]) run faster: each one's search is bounded by its predecessor's.
    pub(crate) fn for_each_knn_distances(
        &self,
        positions: &[Vec3],
        queries: &[usize],
        k: NonZeroUsize,
        mut f: impl FnMut(&[f64]),
    ) {
        let mut d: Vec<f64> = Vec::with_capacity(k.get());
        let mut scratch = self.tree.create_scratch::<SquaredEuclidean<f32>>();
        // The previous query's k neighbours are k points of the cloud, so the farthest of them from this query
        // bounds its k-th neighbour distance; searching within that radius (plus a margin for f32 rounding)
        // prunes the walk and finds the same neighbours.
        let mut prev: Vec<u32> = Vec::with_capacity(k.get());
        for &i in queries {
            let p = positions[i];
            let pd = p.as_dvec3();
            let bounded = (prev.len() == k.get()).then(|| {
                let b2 = prev.iter().map(|&j| p.distance_squared(positions[j as usize])).fold(0.0f32, f32::max);
                self.tree
                    .query(&p.to_array())
                    .nearest_n::<SquaredEuclidean<f32>>(k)
                    .within(b2 * (1.0 + 1e-4) + 1e-12)
                    .unsorted()
                    .with_scratch(&mut scratch)
                    .execute()
            });
            let hits = match bounded {
                Some(hits) if hits.len() == k.get() => hits,
                _ => self
                    .tree
                    .query(&p.to_array())
                    .nearest_n::<SquaredEuclidean<f32>>(k)
                    .unsorted()
                    .with_scratch(&mut scratch)
                    .execute(),
            };
            prev.clear();
            prev.extend(hits.iter().map(|h| h.item));
            d.clear();
            d.extend(prev.iter().map(|&j| pd.distance(positions[j as usize].as_dvec3())));
            // The tree sorts by f32 distance; Open3D sums the f64 distances in ascending order.
            d.sort_unstable_by(f64::total_cmp);
            f(&d);
        }
    }

    /// Indices of all points within `radius_m` of `query` (inclusive), in no particular order.
    pub(crate) fn within(&self, query: Vec3, radius_m: f32) -> Vec<usize> {
        self.tree
            .query(&query.to_array())
            .within::<SquaredEuclidean<f32>>(radius_m * radius_m)
            .unsorted()
            .execute()
            .into_iter()
            .map(|r| r.item as usize)
            .collect()
    }

    /// The nearest point to `query`: its index and its squared distance (m²). Allocates nothing.
    pub(crate) fn nearest_one(&self, query: Vec3) -> (usize, f32) {
        let r = self.tree.query(&query.to_array()).nearest_one::<SquaredEuclidean<f32>>().execute();
        (r.item as usize, r.distance)
    }

    /// Indices of the (at most) `k` nearest points within `radius_m` of `query` (inclusive), nearest first
    /// (Open3D's hybrid search).
    pub(crate) fn nearest_n_within(&self, query: Vec3, k: NonZeroUsize, radius_m: f32) -> Vec<usize> {
        self.tree
            .query(&query.to_array())
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .within(radius_m * radius_m)
            .execute()
            .into_iter()
            .map(|r| r.item as usize)
            .collect()
    }
}

/// The permutation that sorts `points` along a Morton (Z-order) curve over their bounding box (1024 cells a
/// side): neighbouring queries in this order reuse the same kd-tree nodes and cache lines.
pub(crate) fn morton_order(points: &[Vec3]) -> Vec<usize> {
    // Indices are packed into 32 bits below; a larger cloud (beyond any kd-tree here) keeps its order.
    if u32::try_from(points.len()).is_err() {
        return (0..points.len()).collect();
    }
    let (lo, hi) =
        points.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let extent = (hi - lo).max_element();
    let scale = if extent > 0.0 && extent.is_finite() { 1023.0 / extent } else { 0.0 };
    // Spreads the low 10 bits of v to every third bit.
    let spread = |v: u32| {
        let mut x = v & 0x3ff;
        x = (x | (x << 16)) & 0x0300_00ff;
        x = (x | (x << 8)) & 0x0300_f00f;
        x = (x | (x << 4)) & 0x030c_30c3;
        (x | (x << 2)) & 0x0924_9249
    };
    // Key in the high half, index in the low half: one u64 sorts by key, ties by index.
    let mut keyed: Vec<u64> = points
        .par_iter()
        .enumerate()
        .map(|(i, &p)| {
            let q = ((p - lo) * scale).as_uvec3();
            let key = spread(q.x) | (spread(q.y) << 1) | (spread(q.z) << 2);
            (u64::from(key) << 32) | i as u64
        })
        .collect();
    // The keys are unique, so the unstable (parallel) sort is deterministic.
    keyed.par_sort_unstable();
    keyed.into_par_iter().map(|k| (k & 0xffff_ffff) as usize).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knn_and_radius() {
        let pts: Vec<Vec3> = (0..100).map(|i| Vec3::new(i as f32, 0.0, 0.0)).collect();
        let idx = PointIndex::new(&pts).expect("index");
        let mut n = idx.nearest_n(Vec3::new(10.0, 0.0, 0.0), NonZeroUsize::new(3).expect("nz"));
        n.sort_unstable();
        assert_eq!(n, vec![9, 10, 11]);
        let mut w = idx.within(Vec3::new(50.0, 0.0, 0.0), 2.0);
        w.sort_unstable();
        assert_eq!(w, vec![48, 49, 50, 51, 52]);
        // Many identical coordinates on one axis must not break construction.
        let grid: Vec<Vec3> = (0..2000).map(|i| Vec3::new(0.0, (i % 7) as f32, 0.0)).collect();
        assert!(PointIndex::new(&grid).is_some());
        assert!(PointIndex::new(&[]).is_none());
    }

    #[test]
    fn nearest_one_and_hybrid() {
        let pts: Vec<Vec3> = (0..100).map(|i| Vec3::new(i as f32, 0.0, 0.0)).collect();
        let idx = PointIndex::new(&pts).expect("index");
        let (i, d2) = idx.nearest_one(Vec3::new(10.2, 0.0, 0.0));
        assert_eq!(i, 10);
        assert!((d2 - 0.04).abs() < 1e-5);
        let k = NonZeroUsize::new(3).expect("nz");
        assert_eq!(idx.nearest_n_within(Vec3::new(10.2, 0.0, 0.0), k, 5.0), vec![10, 11, 9]);
        assert_eq!(idx.nearest_n_within(Vec3::new(10.2, 0.0, 0.0), k, 1.0), vec![10, 11]);
        assert!(idx.nearest_n_within(Vec3::new(10.5, 3.0, 0.0), k, 1.0).is_empty());
    }
}
