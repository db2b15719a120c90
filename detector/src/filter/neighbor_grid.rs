//! Exact k-nearest-neighbour distances of *every* point of a cloud, cell by cell over a uniform grid.
//!
//! Statistical outlier removal asks for the k nearest neighbours of each point of the cloud. The points of one
//! grid cell share their candidates, the 3×3×3 block of cells around it, so the block is gathered once into
//! contiguous arrays and each of the cell's points scans it in a branch-free loop. A point's answer is exact
//! when k candidates lie nearer to it than the block's faces (no point outside the block can then be among its
//! k nearest); the others (isolated points, sparse regions) are answered by the kd-tree.

use std::num::NonZeroUsize;
use std::ops::Range;

use glam::{UVec3, Vec3};
use rayon::prelude::*;

use crate::spatial::PointIndex;

/// Cells per rayon task: enough to amortise a task, small enough to balance two threads.
const CELL_CHUNK: usize = 64;

/// Points sampled (through the kd-tree) to choose the cell size.
const SIZE_SAMPLES: usize = 1024;

/// The cell edge as a multiple of the sampled k-th-neighbour distance's upper quartile. Larger cells send
/// fewer points to the tree but give every point more candidates to scan; 1.2 was the fastest of 1.0–1.4 on
/// the bench cloud (`bench sor`, 2 threads).
const CELL_OVER_KTH: f32 = 1.2;

/// A point's first scan keeps the candidates within this factor of its predecessor's squared k-th distance
/// (points of one cell have similar ones), so the k nearest are sorted out of a short list; when fewer than
/// k fall inside, it scans again up to the block's faces.
const FIRST_SCAN_OVER_PREVIOUS: f32 = 1.3;

/// Bits per cell coordinate in a packed cell key (three of them fit a u64).
const COORD_BITS: u32 = 21;

/// The largest cell coordinate: coordinates run 1 ..= `MAX_COORD` so that a block (±1) never leaves the key.
const MAX_COORD: u32 = (1 << COORD_BITS) - 2;

/// One task's answers: (point, mean distance) pairs and the points left for the k-d tree.
type CellAnswers = (Vec<(u32, f64)>, Vec<usize>);

/// The mean distance (m, f64) from each point of `positions` to its `k` nearest points, itself included (fewer
/// when the cloud has fewer than `k` points), in `positions` order; one point's distances are summed in
/// ascending order, as Open3D does. `index` must be a [`PointIndex`] over `positions`. Exact: the same values
/// as asking the tree for every point, up to which of several neighbours tied in f32 squared distance is taken
/// as the k-th. The result does not depend on the thread count.
pub(crate) fn knn_mean_distances(positions: &[Vec3], index: &PointIndex, k: NonZeroUsize) -> Vec<f64> {
    let n = positions.len();
    let Some(grid) = cell_size(positions, index, k).and_then(|cell_m| Grid::new(positions, cell_m)) else {
        return tree_means(positions, index, &(0..n).collect::<Vec<_>>(), k);
    };
    let cells: Vec<usize> = (0..grid.cell_keys.len()).collect();
    // Each task answers the points of its cells as (point, value) pairs and lists the ones left for the tree.
    let parts: Vec<CellAnswers> = cells
        .par_chunks(CELL_CHUNK)
        .map(|chunk| {
            let mut scratch = Scratch::default();
            let mut answered = Vec::new();
            let mut missed = Vec::new();
            for &c in chunk {
                grid.answer_cell(c, k.get(), &mut scratch, &mut answered, &mut missed);
            }
            (answered, missed)
        })
        .collect();
    let mut values = vec![0.0f64; n];
    let mut missed = Vec::new();
    for (answered, m) in parts {
        for (i, v) in answered {
            values[i as usize] = v;
        }
        missed.extend(m);
    }
    // `missed` is in cell order, so neighbouring tree queries follow each other.
    for (&i, v) in missed.iter().zip(tree_means(positions, index, &missed, k)) {
        values[i] = v;
    }
    values
}

/// The means of [`knn_mean_distances`] for `queries` (indices into `positions`), from the kd-tree.
fn tree_means(positions: &[Vec3], index: &PointIndex, queries: &[usize], k: NonZeroUsize) -> Vec<f64> {
    queries
        .par_chunks(1024)
        .flat_map_iter(|chunk| {
            let mut out = Vec::with_capacity(chunk.len());
            index.for_each_knn_distances(positions, chunk, k, |d| out.push(mean_of_ascending(d)));
            out
        })
        .collect()
}

/// The mean of ascending distances, summed in that order.
fn mean_of_ascending(d: &[f64]) -> f64 {
    d.iter().sum::<f64>() / d.len() as f64
}

/// The cell edge (m) for `positions`: [`CELL_OVER_KTH`] times the upper quartile of the k-th neighbour
/// distance over an evenly strided sample, so most points find their k nearest inside their block. `None`
/// when the cloud is too small for a grid to pay, or its points coincide.
fn cell_size(positions: &[Vec3], index: &PointIndex, k: NonZeroUsize) -> Option<f32> {
    let n = positions.len();
    if n < 8 * k.get() {
        return None;
    }
    let sample: Vec<usize> = (0..n).step_by((n / SIZE_SAMPLES).max(1)).collect();
    let mut kth = Vec::with_capacity(sample.len());
    index.for_each_knn_distances(positions, &sample, k, |d| kth.push(d[d.len() - 1]));
    kth.sort_unstable_by(f64::total_cmp);
    let cell_m = kth[kth.len() * 3 / 4] as f32 * CELL_OVER_KTH;
    (cell_m > 0.0 && cell_m.is_finite()).then_some(cell_m)
}

/// The points sorted by grid cell, their positions as structure of arrays, and the occupied cells.
struct Grid {
    /// Cell edge, m.
    cell_m: f32,
    /// The lower corner of cell (0, 0, 0), m; the cloud starts in cell (1, 1, 1).
    origin: Vec3,
    /// Rounding allowance (m) of a point's cell and of the faces computed from it.
    slack_m: f32,
    /// The point index (into the input) of each sorted point.
    order: Vec<u32>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    /// The packed key ([`pack`]) of each occupied cell, ascending.
    cell_keys: Vec<u64>,
    /// Where each cell's points start in the sorted arrays; one more entry than cells.
    cell_starts: Vec<u32>,
}

/// The buffers one task reuses from point to point.
#[derive(Default)]
struct Scratch {
    /// The block's candidates, structure of arrays.
    cx: Vec<f32>,
    cy: Vec<f32>,
    cz: Vec<f32>,
    /// Squared distances from the current point to the candidates, m².
    d2: Vec<f32>,
    /// Slots of the candidates inside the current limit.
    slots: Vec<u32>,
    /// (squared distance bits << 32 | slot) of those.
    keyed: Vec<u64>,
    /// The k nearest distances, m.
    d: Vec<f64>,
}

/// The key of cell `c`: ordered as (x, y, z) lexicographically, so a column of cells along z is one key range.
fn pack(c: [u32; 3]) -> u64 {
    (u64::from(c[0]) << (2 * COORD_BITS)) | (u64::from(c[1]) << COORD_BITS) | u64::from(c[2])
}

impl Grid {
    /// Sorts `positions` into cells of `cell_m` (widened where the cloud would need more than [`MAX_COORD`]
    /// cells a side). `None` when the cloud's extent or its coordinates are too large for f32 arithmetic.
    fn new(positions: &[Vec3], cell_m: f32) -> Option<Self> {
        let (lo, hi) = positions
            .iter()
            .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let extent = (hi - lo).max_element();
        let cell_m = cell_m.max(extent / (MAX_COORD - 2) as f32);
        let origin = lo - Vec3::splat(cell_m);
        // f32 rounding of (p − origin) / cell and of origin + c·cell is a few ulps of the largest magnitude.
        let slack_m = 1e-5 * (lo.abs().max(hi.abs()).max_element() + cell_m);
        if !(extent.is_finite() && slack_m.is_finite() && (hi + Vec3::splat(3.0 * cell_m)).is_finite()) {
            return None;
        }
        let inv = 1.0 / cell_m;
        let mut keyed: Vec<(u64, u32)> = positions
            .par_iter()
            .enumerate()
            .map(|(i, &p)| {
                let c = ((p - origin) * inv).floor().as_uvec3().clamp(UVec3::ONE, UVec3::splat(MAX_COORD - 1));
                (pack(c.to_array()), i as u32)
            })
            .collect();
        // (key, index) pairs are unique, so the parallel unstable sort is deterministic.
        keyed.par_sort_unstable();
        let order: Vec<u32> = keyed.iter().map(|&(_, i)| i).collect();
        let axis = |a: usize| order.iter().map(|&i| positions[i as usize][a]).collect();
        let (xs, ys, zs) = (axis(0), axis(1), axis(2));
        let mut cell_keys = Vec::new();
        let mut cell_starts = Vec::new();
        for (s, &(key, _)) in keyed.iter().enumerate() {
            if cell_keys.last() != Some(&key) {
                cell_keys.push(key);
                cell_starts.push(s as u32);
            }
        }
        cell_starts.push(keyed.len() as u32);
        Some(Self { cell_m, origin, slack_m, order, xs, ys, zs, cell_keys, cell_starts })
    }

    /// The sorted-point range of the occupied cells with keys in `lo..=hi`.
    fn key_range(&self, lo: u64, hi: u64) -> Range<usize> {
        let a = self.cell_keys.partition_point(|&key| key < lo);
        let b = a + self.cell_keys[a..].iter().take_while(|&&key| key <= hi).count();
        self.cell_starts[a] as usize..self.cell_starts[b] as usize
    }

    /// Answers the points of cell `c` whose k nearest lie inside its block, pushing (input index, mean), and
    /// pushes the input indices of the others to `missed`.
    fn answer_cell(
        &self,
        c: usize,
        k: usize,
        s: &mut Scratch,
        answered: &mut Vec<(u32, f64)>,
        missed: &mut Vec<usize>,
    ) {
        let key = self.cell_keys[c];
        let mask = (1u64 << COORD_BITS) - 1;
        let cell = [key >> (2 * COORD_BITS), (key >> COORD_BITS) & mask, key & mask].map(|v| v as u32);
        let [x, y, z] = cell;
        s.cx.clear();
        s.cy.clear();
        s.cz.clear();
        for bx in [x - 1, x, x + 1] {
            for by in [y - 1, y, y + 1] {
                let r = self.key_range(pack([bx, by, z - 1]), pack([bx, by, z + 1]));
                s.cx.extend_from_slice(&self.xs[r.clone()]);
                s.cy.extend_from_slice(&self.ys[r.clone()]);
                s.cz.extend_from_slice(&self.zs[r]);
            }
        }
        let own = self.cell_starts[c] as usize..self.cell_starts[c + 1] as usize;
        if s.cx.len() < k {
            missed.extend(own.map(|j| self.order[j] as usize));
            return;
        }
        // The block spans cells x−1 ..= x+1 on each axis: its faces, m.
        let block_lo = self.origin + (UVec3::from_array(cell) - UVec3::ONE).as_vec3() * self.cell_m;
        let block_hi = block_lo + Vec3::splat(3.0 * self.cell_m);
        let mut previous_kth2 = f32::INFINITY;
        for j in own {
            let q = Vec3::new(self.xs[j], self.ys[j], self.zs[j]);
            // Every point nearer to q than this lies inside the block, so it is a candidate.
            let inside_m = (q - block_lo).min(block_hi - q).min_element() - self.slack_m;
            if inside_m <= 0.0 {
                missed.push(self.order[j] as usize);
                continue;
            }
            let inside2 = inside_m * inside_m;
            s.d2.clear();
            s.d2.extend(
                s.cx.iter()
                    .zip(&s.cy)
                    .zip(&s.cz)
                    .map(|((&x, &y), &z)| (x - q.x) * (x - q.x) + (y - q.y) * (y - q.y) + (z - q.z) * (z - q.z)),
            );
            s.slots.resize(s.d2.len(), 0);
            let first2 = (previous_kth2 * FIRST_SCAN_OVER_PREVIOUS).min(inside2);
            let mut m = compact_within(&s.d2, first2, &mut s.slots);
            if m < k && first2 < inside2 {
                m = compact_within(&s.d2, inside2, &mut s.slots);
            }
            if m < k {
                missed.push(self.order[j] as usize);
                previous_kth2 = f32::INFINITY;
                continue;
            }
            // Non-negative f32s order as their bits: one u64 sort orders by distance, ties by slot.
            s.keyed.clear();
            s.keyed.extend(
                s.slots[..m].iter().map(|&slot| (u64::from(s.d2[slot as usize].to_bits()) << 32) | u64::from(slot)),
            );
            if m > 2 * k {
                s.keyed.select_nth_unstable(k - 1);
                s.keyed.truncate(k);
            }
            s.keyed.sort_unstable();
            let nearest = &s.keyed[..k];
            previous_kth2 = f32::from_bits((nearest[k - 1] >> 32) as u32);
            let qd = q.as_dvec3();
            s.d.clear();
            s.d.extend(nearest.iter().map(|&kd| {
                let slot = (kd & 0xffff_ffff) as usize;
                qd.distance(Vec3::new(s.cx[slot], s.cy[slot], s.cz[slot]).as_dvec3())
            }));
            // Already in f32 order, so the f64 sort only mends rounding swaps.
            insertion_sort(&mut s.d);
            answered.push((self.order[j], mean_of_ascending(&s.d)));
        }
    }
}

/// Writes the slots of the candidates with squared distance below `limit2` to the front of `slots` and returns
/// their count; `slots` must be at least as long as `d2`. Branch-free: every slot is written, the count
/// advances only for those inside.
fn compact_within(d2: &[f32], limit2: f32, slots: &mut [u32]) -> usize {
    let mut m = 0;
    for (slot, &d) in d2.iter().enumerate() {
        slots[m] = slot as u32;
        m += usize::from(d < limit2);
    }
    m
}

/// Sorts a short, nearly sorted slice, ascending in the total order.
fn insertion_sort(d: &mut [f64]) {
    for i in 1..d.len() {
        let mut j = i;
        while j > 0 && d[j - 1].total_cmp(&d[j]).is_gt() {
            d.swap(j - 1, j);
            j -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random value in [0, 1).
    fn unit(i: u64) -> f32 {
        let x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(29).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        (x >> 40) as f32 / (1u64 << 24) as f32
    }

    /// A wavy noisy surface of `n` points, sparse outliers around it and an exact duplicate cluster.
    fn surface_with_outliers(n: u64, lattice_m: Option<f32>) -> Vec<Vec3> {
        let mut pts: Vec<Vec3> = (0..n)
            .map(|i| {
                let (u, v) = (unit(3 * i), unit(3 * i + 1));
                let z = 0.05 * (6.0 * u).sin() * (4.0 * v).cos() + 0.002 * unit(3 * i + 2);
                Vec3::new(0.4 * u - 0.2, 0.3 * v + 1.0, z + 0.7)
            })
            .collect();
        pts.extend((0..n / 50).map(|i| Vec3::new(unit(7 * i), unit(7 * i + 1) + 1.0, unit(7 * i + 2)) * 0.6));
        pts.extend(std::iter::repeat_n(Vec3::new(0.0, 1.1, 0.7), 30));
        if let Some(step) = lattice_m {
            for p in &mut pts {
                *p = (*p / step).round() * step;
            }
        }
        pts
    }

    #[test]
    fn grid_means_equal_the_tree_means_for_every_point() {
        for (n, lattice_m, k) in
            [(20_000, None, 20), (20_000, None, 3), (5_000, Some(0.004), 20), (5_000, Some(0.004), 45)]
        {
            let pts = surface_with_outliers(n, lattice_m);
            let k = NonZeroUsize::new(k).expect("k > 0");
            let index = PointIndex::new(&pts).expect("index");
            let grid = knn_mean_distances(&pts, &index, k);
            let tree = tree_means(&pts, &index, &(0..pts.len()).collect::<Vec<_>>(), k);
            // The two may differ only in which of the neighbours tied in f32 squared distance make the k
            // nearest: not at all on the continuous clouds; on the lattice, whose snapped f32 coordinates make
            // many near-ties, by a few such swaps (f64 distances a few 1e-10 m apart).
            for (i, (g, t)) in grid.iter().zip(&tree).enumerate() {
                assert!((g - t).abs() <= 1e-6 * t.abs(), "k = {k}, point {i}: grid {g}, tree {t}");
            }
            if lattice_m.is_none() {
                assert_eq!(grid, tree, "k = {k}");
            }
            // Most points were answered by the grid itself, not sent to the tree.
            let cell_m = cell_size(&pts, &index, k).expect("cell size");
            let g = Grid::new(&pts, cell_m).expect("grid");
            let (mut answered, mut missed) = (Vec::new(), Vec::new());
            let mut s = Scratch::default();
            for c in 0..g.cell_keys.len() {
                g.answer_cell(c, k.get(), &mut s, &mut answered, &mut missed);
            }
            assert_eq!(answered.len() + missed.len(), pts.len());
            assert!(answered.len() > pts.len() / 2, "{} of {} answered", answered.len(), pts.len());
        }
    }

    #[test]
    fn clouds_a_grid_cannot_hold_go_to_the_tree() {
        let k = NonZeroUsize::new(4).expect("k > 0");
        // Too small for a grid, all coinciding, and one spanning most of f32's range.
        let small = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        let same = vec![Vec3::splat(0.5); 100];
        let mut wide: Vec<Vec3> = (0..200).map(|i| Vec3::splat(i as f32 * 1e-3)).collect();
        wide.push(Vec3::splat(3e38));
        wide.push(Vec3::splat(-3e38));
        for pts in [small, same, wide] {
            let index = PointIndex::new(&pts).expect("index");
            let tree = tree_means(&pts, &index, &(0..pts.len()).collect::<Vec<_>>(), k);
            assert_eq!(knn_mean_distances(&pts, &index, k), tree);
        }
    }
}
