//! Kernel maps: for each kernel offset, the `(input row, output row)` pairs of a sparse convolution, found by
//! hash look-up (MinkowskiEngine's kernel map), and the [`CoordinateManager`] that caches them.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;

use super::coords::SparseCoords;
use crate::error::LearnedError;

/// The cubic kernels of the detector's convolutions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelShape {
    /// 1×1×1: the single offset 0 (shortcut projections).
    K1,
    /// 2×2×2: offsets `{0, 1}³ · s` (generative transposed convolution, pooling).
    K2,
    /// 3×3×3: offsets `{−1, 0, 1}³ · s`, centre at index 13.
    K3,
}

impl KernelShape {
    /// Number of offsets (the weight's first dimension): 1, 8 or 27.
    pub fn volume(self) -> usize {
        match self {
            Self::K1 => 1,
            Self::K2 => 8,
            Self::K3 => 27,
        }
    }

    /// The offsets in units of the input tensor stride, in weight order: x slowest, z fastest.
    pub fn unit_offsets(self) -> Vec<[i32; 3]> {
        let range: &[i32] = match self {
            Self::K1 => &[0],
            Self::K2 => &[0, 1],
            Self::K3 => &[-1, 0, 1],
        };
        let mut out = Vec::with_capacity(self.volume());
        for &dx in range {
            for &dy in range {
                for &dz in range {
                    out.push([dx, dy, dz]);
                }
            }
        }
        out
    }
}

/// The pairs of one kernel offset: `in_rows[i]` contributes to `out_rows[i]` through weight `W_k`.
/// Sorted by output row; an output row appears at most once.
#[derive(Clone, Debug, Default)]
pub struct OffsetPairs {
    /// Input rows, `(m_k,)`.
    pub in_rows: Vec<u32>,
    /// Output rows, `(m_k,)`, strictly increasing.
    pub out_rows: Vec<u32>,
    /// Whether the pairs are exactly `(r, r)` for every row `r` of equal-size input and output (the centre of a
    /// submanifold convolution): the convolution then skips the gather.
    pub identity: bool,
}

impl OffsetPairs {
    fn finish(mut self, n_in: usize, n_out: usize) -> Self {
        self.identity = n_in == n_out
            && self.in_rows.len() == n_out
            && self
                .in_rows
                .iter()
                .zip(&self.out_rows)
                .enumerate()
                .all(|(r, (&i, &o))| i as usize == r && o as usize == r);
        self
    }
}

/// A kernel map: per kernel offset `k` (weight order), the `(input row, output row)` pairs, for `n_in` input
/// rows and `n_out` output rows.
#[derive(Debug)]
pub struct KernelMap {
    /// The kernel whose offsets index `pairs`.
    pub kernel: KernelShape,
    /// Rows of the input tensor.
    pub n_in: usize,
    /// Rows of the output tensor.
    pub n_out: usize,
    /// Per offset, its pairs; `pairs.len() == kernel.volume()`.
    pub pairs: Vec<OffsetPairs>,
    /// Whether input and output are the same coordinate set (a submanifold convolution).
    pub submanifold: bool,
    transposed: OnceLock<Arc<KernelMap>>,
}

impl KernelMap {
    /// Builds the map of a convolution from `input` (stride `s`) to `output` with `kernel`: for output
    /// coordinate `o` and offset `d`, the input row at `o + d · s`, when present (MinkowskiEngine's rule; the
    /// kernel sits at the output coordinate, its offsets scaled by the input stride). Output stride must be `s`
    /// (submanifold) or a multiple of it (strided).
    pub fn build(input: &SparseCoords, output: &SparseCoords, kernel: KernelShape) -> Result<Self, LearnedError> {
        if output.stride() % input.stride() != 0 {
            return Err(LearnedError::Sparse {
                operation: "KernelMap::build",
                reason: format!(
                    "output stride {} is not a multiple of input stride {}",
                    output.stride(),
                    input.stride()
                ),
            });
        }
        let s = input.stride();
        let offsets: Vec<[i32; 3]> = kernel.unit_offsets().into_iter().map(|d| d.map(|v| v * s)).collect();
        // Chunks of output rows looked up in parallel; each chunk's lists are concatenated in chunk order, so the
        // result is the same for any thread count.
        const CHUNK: usize = 1024;
        let out_coords = output.coords();
        let chunks: Vec<Vec<OffsetPairs>> = out_coords
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(ci, chunk)| {
                let mut lists = vec![OffsetPairs::default(); offsets.len()];
                for (j, o) in chunk.iter().enumerate() {
                    let row = (ci * CHUNK + j) as u32;
                    for (list, d) in lists.iter_mut().zip(&offsets) {
                        if let Some(r) = input.row_of(&[o[0], o[1] + d[0], o[2] + d[1], o[3] + d[2]]) {
                            list.in_rows.push(r);
                            list.out_rows.push(row);
                        }
                    }
                }
                lists
            })
            .collect();
        let mut pairs = vec![OffsetPairs::default(); offsets.len()];
        for lists in chunks {
            for (p, l) in pairs.iter_mut().zip(lists) {
                p.in_rows.extend(l.in_rows);
                p.out_rows.extend(l.out_rows);
            }
        }
        let (n_in, n_out) = (input.len(), output.len());
        let pairs = pairs.into_iter().map(|p| p.finish(n_in, n_out)).collect();
        Ok(Self { kernel, n_in, n_out, pairs, submanifold: input.id() == output.id(), transposed: OnceLock::new() })
    }

    /// The map of the transposed convolution: the same pairs swapped (input ↔ output), re-sorted by the new
    /// output row; built once and kept.
    pub fn transposed(&self) -> Arc<KernelMap> {
        self.transposed.get_or_init(|| Arc::new(self.build_transposed())).clone()
    }

    fn build_transposed(&self) -> KernelMap {
        let k = self.pairs.len();
        let pairs = if self.submanifold && self.kernel != KernelShape::K2 {
            // A symmetric kernel on one coordinate set: offset k's swapped pairs are exactly offset (K−1−k)'s,
            // already sorted by output row (c_in = c_out + d_k ⇔ c_out = c_in + d_{K−1−k}).
            (0..k).map(|j| self.pairs[k - 1 - j].clone()).collect()
        } else {
            self.pairs
                .iter()
                .map(|p| {
                    let mut swapped: Vec<(u32, u32)> =
                        p.in_rows.iter().copied().zip(p.out_rows.iter().copied()).collect();
                    // Input rows are unique per offset too (one output per input and offset), so the order is total.
                    swapped.sort_unstable();
                    OffsetPairs {
                        out_rows: swapped.iter().map(|x| x.0).collect(),
                        in_rows: swapped.iter().map(|x| x.1).collect(),
                        identity: false,
                    }
                    .finish(self.n_out, self.n_in)
                })
                .collect()
        };
        KernelMap {
            kernel: self.kernel,
            n_in: self.n_out,
            n_out: self.n_in,
            pairs,
            submanifold: self.submanifold,
            transposed: OnceLock::new(),
        }
    }

    /// Total number of pairs over all offsets (the number of `c_in × c_out` row products of one pass).
    pub fn num_pairs(&self) -> usize {
        self.pairs.iter().map(|p| p.in_rows.len()).sum()
    }
}

/// Caches of one network pass: the coarser and finer coordinate sets derived from each set (so that every
/// stride has one coordinate set and one hash map) and the kernel maps per `(input set, output set, kernel)`.
/// Shareable between threads.
#[derive(Debug, Default)]
pub struct CoordinateManager {
    maps: Mutex<HashMap<(u64, u64, KernelShape), Arc<KernelMap>>>,
    downsampled: Mutex<HashMap<u64, Arc<SparseCoords>>>,
    upsampled: Mutex<HashMap<u64, Arc<SparseCoords>>>,
    upsampled_k3: Mutex<HashMap<u64, Arc<SparseCoords>>>,
}

fn poisoned(operation: &'static str) -> LearnedError {
    LearnedError::Sparse { operation, reason: "cache lock poisoned by a panic in another thread".into() }
}

impl CoordinateManager {
    /// An empty manager.
    pub fn new() -> Self {
        Self::default()
    }

    /// The kernel map from `input` to `output` with `kernel`, built on first use.
    pub fn kernel_map(
        &self,
        input: &SparseCoords,
        output: &SparseCoords,
        kernel: KernelShape,
    ) -> Result<Arc<KernelMap>, LearnedError> {
        let key = (input.id(), output.id(), kernel);
        if let Some(m) = self.maps.lock().map_err(|_| poisoned("CoordinateManager::kernel_map"))?.get(&key) {
            return Ok(m.clone());
        }
        let map = Arc::new(KernelMap::build(input, output, kernel)?);
        let mut maps = self.maps.lock().map_err(|_| poisoned("CoordinateManager::kernel_map"))?;
        Ok(maps.entry(key).or_insert(map).clone())
    }

    /// The map of a transposed convolution from `coarse` back to `fine`: the swapped map of the forward
    /// convolution `fine → coarse` with the same kernel.
    pub fn transposed_kernel_map(
        &self,
        coarse: &SparseCoords,
        fine: &SparseCoords,
        kernel: KernelShape,
    ) -> Result<Arc<KernelMap>, LearnedError> {
        Ok(self.kernel_map(fine, coarse, kernel)?.transposed())
    }

    /// `coords.downsampled()` (stride `2s`), built once per set.
    pub fn downsampled(&self, coords: &Arc<SparseCoords>) -> Result<Arc<SparseCoords>, LearnedError> {
        Self::derived(&self.downsampled, coords, SparseCoords::downsampled)
    }

    /// `coords.upsampled()` (stride `s/2`, eight children per cell), built once per set.
    pub fn upsampled(&self, coords: &Arc<SparseCoords>) -> Result<Arc<SparseCoords>, LearnedError> {
        Self::derived(&self.upsampled, coords, SparseCoords::upsampled)
    }

    /// `coords.upsampled_k3()` (stride `s/2`, the cells a kernel-3 generative transposed convolution
    /// reaches), built once per set.
    pub fn upsampled_k3(&self, coords: &Arc<SparseCoords>) -> Result<Arc<SparseCoords>, LearnedError> {
        Self::derived(&self.upsampled_k3, coords, SparseCoords::upsampled_k3)
    }

    fn derived(
        cache: &Mutex<HashMap<u64, Arc<SparseCoords>>>,
        coords: &Arc<SparseCoords>,
        f: impl FnOnce(&SparseCoords) -> Result<SparseCoords, LearnedError>,
    ) -> Result<Arc<SparseCoords>, LearnedError> {
        if let Some(c) = cache.lock().map_err(|_| poisoned("CoordinateManager::derived"))?.get(&coords.id()) {
            return Ok(c.clone());
        }
        let c = Arc::new(f(coords)?);
        Ok(cache.lock().map_err(|_| poisoned("CoordinateManager::derived"))?.entry(coords.id()).or_insert(c).clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparse::testing::random_coords;

    #[test]
    fn sparse_submanifold_centre_is_identity() {
        let c = random_coords(300, 2, 1, 7);
        let m = KernelMap::build(&c, &c, KernelShape::K3).expect("map");
        let centre = &m.pairs[13];
        assert!(centre.identity);
        assert_eq!(centre.in_rows.len(), c.len());
        assert!(m.pairs.iter().enumerate().all(|(k, p)| (k == 13) == p.identity));
        // Every pair really is at its offset.
        let offs = KernelShape::K3.unit_offsets();
        for (p, d) in m.pairs.iter().zip(&offs) {
            assert!(p.out_rows.windows(2).all(|w| w[0] < w[1]));
            for (&i, &o) in p.in_rows.iter().zip(&p.out_rows) {
                let (ci, co) = (c.coords()[i as usize], c.coords()[o as usize]);
                assert_eq!(ci, [co[0], co[1] + d[0], co[2] + d[1], co[3] + d[2]]);
            }
        }
        // Submanifold symmetry: offset k and its mirror 26 − k hold the same pairs swapped.
        for k in 0..27 {
            let mut a: Vec<_> = m.pairs[k].in_rows.iter().zip(&m.pairs[k].out_rows).map(|(&i, &o)| (i, o)).collect();
            let mut b: Vec<_> =
                m.pairs[26 - k].in_rows.iter().zip(&m.pairs[26 - k].out_rows).map(|(&i, &o)| (o, i)).collect();
            a.sort_unstable();
            b.sort_unstable();
            assert_eq!(a, b);
        }
    }

    #[test]
    fn sparse_transposed_map_is_swapped_forward_map() {
        let fine = random_coords(300, 2, 1, 11);
        let coarse = fine.downsampled().expect("down");
        let cases = [
            (&fine, &coarse, KernelShape::K2),
            (&fine, &coarse, KernelShape::K3),
            (&fine, &fine, KernelShape::K3),
            (&coarse, &coarse, KernelShape::K3),
        ];
        for (input, output, kernel) in cases {
            let m = KernelMap::build(input, output, kernel).expect("map");
            let t = m.transposed();
            assert_eq!((t.n_in, t.n_out), (m.n_out, m.n_in));
            for (p, q) in m.pairs.iter().zip(&t.pairs) {
                assert!(q.out_rows.windows(2).all(|w| w[0] < w[1]));
                let mut a: Vec<_> = p.in_rows.iter().zip(&p.out_rows).map(|(&i, &o)| (i, o)).collect();
                let mut b: Vec<_> = q.out_rows.iter().zip(&q.in_rows).map(|(&o, &i)| (o, i)).collect();
                a.sort_unstable();
                b.sort_unstable();
                assert_eq!(a, b);
            }
            // Swapping twice gives the forward map back.
            let tt = t.transposed();
            for (p, q) in m.pairs.iter().zip(&tt.pairs) {
                assert_eq!((&p.in_rows, &p.out_rows), (&q.in_rows, &q.out_rows));
            }
        }
        // A k2 stride-2 map covers every fine voxel exactly once (each lies in one coarse cell's 2³ block).
        let m = KernelMap::build(&fine, &coarse, KernelShape::K2).expect("map");
        assert_eq!(m.num_pairs(), fine.len());
    }

    #[test]
    fn sparse_manager_caches_maps_and_sets() {
        let cm = CoordinateManager::new();
        let c = Arc::new(random_coords(200, 2, 1, 3));
        let a = cm.kernel_map(&c, &c, KernelShape::K3).expect("map");
        let b = cm.kernel_map(&c, &c, KernelShape::K3).expect("map");
        assert!(Arc::ptr_eq(&a, &b));
        let d1 = cm.downsampled(&c).expect("down");
        let d2 = cm.downsampled(&c).expect("down");
        assert!(Arc::ptr_eq(&d1, &d2));
        let t1 = cm.transposed_kernel_map(&d1, &c, KernelShape::K2).expect("t");
        let t2 = cm.transposed_kernel_map(&d1, &c, KernelShape::K2).expect("t");
        assert!(Arc::ptr_eq(&t1, &t2));
    }
}
