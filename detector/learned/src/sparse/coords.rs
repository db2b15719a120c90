//! A sparse tensor's coordinates: `(batch, x, y, z)` voxel indices at one tensor stride, with the hash map
//! from coordinate to row (MinkowskiEngine's coordinate map; one per coordinate set, so one per stride of a
//! backbone).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::LearnedError;
use detector::DetectorError;

/// One voxel coordinate `[batch, x, y, z]`; x, y, z in voxels of the finest grid (multiples of the stride).
pub type Coord = [i32; 4];

/// The multiplier of [`CoordHasher`] (FxHash's).
const MIX: u64 = 0x517c_c1b7_2722_0a95;

/// A small multiplicative hasher for [`Coord`] keys (std's SipHash is several times slower for 16-byte keys).
/// Only look-ups use it; nothing iterates the map, so its order never reaches an output.
#[derive(Default, Clone, Copy)]
pub struct CoordHasher(u64);

impl Hasher for CoordHasher {
    fn finish(&self) -> u64 {
        // A final avalanche so that the low bits the table uses depend on every input bit.
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h
    }

    fn write(&mut self, bytes: &[u8]) {
        // `[i32; 4]` hashes as one 16-byte slice: mix it 4 bytes at a time.
        let mut chunks = bytes.chunks_exact(4);
        for c in &mut chunks {
            let v = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            self.0 = (self.0.rotate_left(5) ^ u64::from(v)).wrapping_mul(MIX);
        }
        for &b in chunks.remainder() {
            self.0 = (self.0.rotate_left(5) ^ u64::from(b)).wrapping_mul(MIX);
        }
    }

    fn write_i32(&mut self, i: i32) {
        // `i as u32` keeps the bit pattern of negative coordinates.
        self.0 = (self.0.rotate_left(5) ^ u64::from(i as u32)).wrapping_mul(MIX);
    }

    fn write_usize(&mut self, _: usize) {
        // The array length prefix: a constant for `[i32; 4]` keys, so skip it.
    }
}

/// The hash map from coordinate to row index.
pub type CoordMap = HashMap<Coord, u32, BuildHasherDefault<CoordHasher>>;

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// The coordinates of a sparse tensor: `n` unique voxels `[batch, x, y, z]` at tensor stride `stride` (every
/// x, y, z is a multiple of it), in row order, with the map coordinate → row.
///
/// A coordinate set is immutable once built; its `id` keys the kernel-map cache of a
/// [`super::CoordinateManager`].
#[derive(Debug)]
pub struct SparseCoords {
    id: u64,
    stride: i32,
    coords: Vec<Coord>,
    index: CoordMap,
    batch_size: usize,
}

impl SparseCoords {
    /// Builds a coordinate set from `coords` (row order kept) at tensor stride `stride` ≥ 1.
    ///
    /// Errors when a batch index is negative, a coordinate is not a multiple of the stride, a coordinate
    /// repeats, or there are more than `u32::MAX` rows.
    pub fn new(coords: Vec<Coord>, stride: i32) -> Result<Self, LearnedError> {
        const OP: &str = "SparseCoords::new";
        if stride < 1 {
            return Err(LearnedError::Sparse { operation: OP, reason: format!("tensor stride {stride} < 1") });
        }
        if coords.len() >= u32::MAX as usize {
            return Err(LearnedError::Sparse { operation: OP, reason: format!("{} rows exceed u32", coords.len()) });
        }
        let mut index = CoordMap::with_capacity_and_hasher(coords.len(), Default::default());
        let mut batch_size = 0usize;
        for (row, c) in coords.iter().enumerate() {
            if c[0] < 0 {
                return Err(LearnedError::Sparse {
                    operation: OP,
                    reason: format!("row {row}: negative batch index {}", c[0]),
                });
            }
            if c[1..].iter().any(|v| v.rem_euclid(stride) != 0) {
                return Err(LearnedError::Sparse {
                    operation: OP,
                    reason: format!("row {row}: coordinate {c:?} is not a multiple of the tensor stride {stride}"),
                });
            }
            if index.insert(*c, row as u32).is_some() {
                return Err(LearnedError::Sparse {
                    operation: OP,
                    reason: format!("row {row}: coordinate {c:?} repeats"),
                });
            }
            batch_size = batch_size.max(c[0] as usize + 1);
        }
        Ok(Self { id: NEXT_ID.fetch_add(1, Ordering::Relaxed), stride, coords, index, batch_size })
    }

    /// Voxelises points `(batch, [x, y, z] in metres)` at `voxel_m` (cell = `floor(p / voxel_m)`, the cell's
    /// minimum corner is its location) and keeps the first point per cell; returns the coordinates at
    /// stride 1 and, per row, the index of the point it kept.
    pub fn from_points(points: &[(u32, [f32; 3])], voxel_m: f32) -> Result<(Self, Vec<usize>), LearnedError> {
        if !(voxel_m.is_finite() && voxel_m > 0.0) {
            return Err(LearnedError::InvalidParameter {
                name: "voxel_m",
                value: voxel_m.to_string(),
                reason: "must be finite and > 0",
            });
        }
        let mut seen = CoordMap::with_capacity_and_hasher(points.len(), Default::default());
        let mut coords = Vec::new();
        let mut kept = Vec::new();
        for (i, (b, p)) in points.iter().enumerate() {
            if p.iter().any(|v| !v.is_finite()) {
                return Err(DetectorError::NonFinitePoint { index: i }.into());
            }
            let cell = p.map(|v| (v / voxel_m).floor());
            if cell.iter().any(|v| v.abs() > (i32::MAX / 4) as f32) {
                return Err(DetectorError::CloudTooLarge {
                    operation: "SparseCoords::from_points",
                    reason: format!("point {i} lies outside the i32 voxel range"),
                }
                .into());
            }
            let c = [*b as i32, cell[0] as i32, cell[1] as i32, cell[2] as i32];
            if let std::collections::hash_map::Entry::Vacant(e) = seen.entry(c) {
                e.insert(coords.len() as u32);
                coords.push(c);
                kept.push(i);
            }
        }
        Ok((Self::new(coords, 1)?, kept))
    }

    /// This set's unique id (the kernel-map cache key); unrelated to its content.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// The tensor stride, in finest-grid voxels.
    pub fn stride(&self) -> i32 {
        self.stride
    }

    /// Number of rows (voxels).
    pub fn len(&self) -> usize {
        self.coords.len()
    }

    /// Whether the set holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    /// The coordinates in row order.
    pub fn coords(&self) -> &[Coord] {
        &self.coords
    }

    /// One more than the largest batch index (0 when empty).
    pub fn batch_size(&self) -> usize {
        self.batch_size
    }

    /// The row of coordinate `c`, if present.
    pub fn row_of(&self, c: &Coord) -> Option<u32> {
        self.index.get(c).copied()
    }

    /// The batch index of every row, `(n,)`.
    pub fn batch_indices(&self) -> Vec<u32> {
        self.coords.iter().map(|c| c[0] as u32).collect()
    }

    /// The coarser set of a stride-2 convolution or pooling (MinkowskiEngine's rule):
    /// `unique(floor(c / 2s) · 2s)` at stride `2s`, in sorted `(batch, x, y, z)` order.
    pub fn downsampled(&self) -> Result<Self, LearnedError> {
        let s2 = self.stride.checked_mul(2).ok_or(LearnedError::Sparse {
            operation: "SparseCoords::downsampled",
            reason: format!("stride {} overflows", self.stride),
        })?;
        let mut out: Vec<Coord> = self
            .coords
            .iter()
            .map(|c| [c[0], c[1].div_euclid(s2) * s2, c[2].div_euclid(s2) * s2, c[3].div_euclid(s2) * s2])
            .collect();
        out.sort_unstable();
        out.dedup();
        Self::new(out, s2)
    }

    /// The finer set of a generative transposed convolution with kernel 2: each cell `c` yields the eight
    /// cells `c + {0,1}³ · (s/2)` at stride `s/2`; row `8·i + k` is child `k = 4·dx + 2·dy + dz` of row `i`.
    /// Errors when the stride is 1 or odd.
    pub fn upsampled(&self) -> Result<Self, LearnedError> {
        if self.stride < 2 || self.stride % 2 != 0 {
            return Err(LearnedError::Sparse {
                operation: "SparseCoords::upsampled",
                reason: format!("stride {} cannot be halved", self.stride),
            });
        }
        let h = self.stride / 2;
        let mut out = Vec::with_capacity(self.coords.len() * 8);
        for c in &self.coords {
            for k in 0..8 {
                let (dx, dy, dz) = ((k >> 2) & 1, (k >> 1) & 1, k & 1);
                out.push([c[0], c[1] + dx * h, c[2] + dy * h, c[3] + dz * h]);
            }
        }
        Self::new(out, h)
    }

    /// The finer set of a generative transposed convolution with kernel 3 (TR3D's neck): each cell `c` yields
    /// the cells `c + {−1, 0, 1}³ · (s/2)` at stride `s/2` (its eight children and the children of its
    /// neighbours that border on it), each once, in sorted `(batch, x, y, z)` order. Errors when the stride is
    /// 1 or odd.
    pub fn upsampled_k3(&self) -> Result<Self, LearnedError> {
        if self.stride < 2 || self.stride % 2 != 0 {
            return Err(LearnedError::Sparse {
                operation: "SparseCoords::upsampled_k3",
                reason: format!("stride {} cannot be halved", self.stride),
            });
        }
        let h = self.stride / 2;
        let mut out = Vec::with_capacity(self.coords.len() * 27);
        for c in &self.coords {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        out.push([c[0], c[1] + dx * h, c[2] + dy * h, c[3] + dz * h]);
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        Self::new(out, h)
    }

    /// The rows for which `mask` is true, in order (pruning).
    pub fn masked(&self, mask: &[bool]) -> Result<(Self, Vec<u32>), LearnedError> {
        if mask.len() != self.len() {
            return Err(LearnedError::Sparse {
                operation: "SparseCoords::masked",
                reason: format!("mask has {} entries for {} rows", mask.len(), self.len()),
            });
        }
        let rows: Vec<u32> = (0..self.len() as u32).filter(|&r| mask[r as usize]).collect();
        let coords = rows.iter().map(|&r| self.coords[r as usize]).collect();
        Ok((Self::new(coords, self.stride)?, rows))
    }

    /// The union with `other` (same stride): this set's rows first, then `other`'s coordinates not in it, in
    /// `other`'s order; returns the union and, per row of `other`, its row in the union.
    pub fn union(&self, other: &SparseCoords) -> Result<(Self, Vec<u32>), LearnedError> {
        if self.stride != other.stride {
            return Err(LearnedError::Sparse {
                operation: "SparseCoords::union",
                reason: format!("strides differ: {} vs {}", self.stride, other.stride),
            });
        }
        let mut coords = self.coords.clone();
        let mut rows_b = Vec::with_capacity(other.len());
        for c in &other.coords {
            match self.row_of(c) {
                Some(r) => rows_b.push(r),
                None => {
                    rows_b.push(coords.len() as u32);
                    coords.push(*c);
                }
            }
        }
        Ok((Self::new(coords, self.stride)?, rows_b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_downsample_follows_floor_rule() {
        let c = SparseCoords::new(vec![[0, -1, 0, 3], [0, 0, 1, 2], [1, -2, 0, 2], [0, 1, 0, 3], [0, 5, 5, 5]], 1)
            .expect("coords");
        let d = c.downsampled().expect("down");
        assert_eq!(d.stride(), 2);
        assert_eq!(d.coords(), &[[0, -2, 0, 2], [0, 0, 0, 2], [0, 4, 4, 4], [1, -2, 0, 2]]);
        let d2 = d.downsampled().expect("down");
        assert_eq!(d2.stride(), 4);
        assert_eq!(d2.coords(), &[[0, -4, 0, 0], [0, 0, 0, 0], [0, 4, 4, 4], [1, -4, 0, 0]]);
    }

    #[test]
    fn sparse_upsample_yields_eight_children_per_cell() {
        let c = SparseCoords::new(vec![[0, 4, -4, 0], [1, 0, 0, 0]], 4).expect("coords");
        let u = c.upsampled().expect("up");
        assert_eq!(u.stride(), 2);
        assert_eq!(u.len(), 16);
        assert_eq!(u.coords()[0], [0, 4, -4, 0]);
        assert_eq!(u.coords()[7], [0, 6, -2, 2]);
        assert_eq!(u.coords()[8 + 5], [1, 2, 0, 2]);
        // Downsampling the children gives back the parents.
        let back = u.downsampled().expect("down");
        let mut parents = c.coords().to_vec();
        parents.sort_unstable();
        assert_eq!(back.coords(), &parents[..]);
        assert!(SparseCoords::new(vec![[0, 0, 0, 0]], 1).expect("c").upsampled().is_err());
    }

    #[test]
    fn sparse_coords_reject_bad_input() {
        assert!(SparseCoords::new(vec![[0, 1, 0, 0]], 2).is_err());
        assert!(SparseCoords::new(vec![[0, 0, 0, 0], [0, 0, 0, 0]], 1).is_err());
        assert!(SparseCoords::new(vec![[-1, 0, 0, 0]], 1).is_err());
        let c = SparseCoords::new(vec![[0, 0, 0, 0]], 1).expect("c");
        assert!(c.masked(&[true, false]).is_err());
        assert!(c.union(&SparseCoords::new(vec![[0, 0, 0, 0]], 2).expect("c")).is_err());
    }

    #[test]
    fn sparse_union_and_mask() {
        let a = SparseCoords::new(vec![[0, 0, 0, 0], [0, 1, 0, 0]], 1).expect("a");
        let b = SparseCoords::new(vec![[0, 2, 0, 0], [0, 0, 0, 0]], 1).expect("b");
        let (u, rows_b) = a.union(&b).expect("union");
        assert_eq!(u.coords(), &[[0, 0, 0, 0], [0, 1, 0, 0], [0, 2, 0, 0]]);
        assert_eq!(rows_b, vec![2, 0]);
        let (m, rows) = u.masked(&[false, true, true]).expect("mask");
        assert_eq!(m.coords(), &[[0, 1, 0, 0], [0, 2, 0, 0]]);
        assert_eq!(rows, vec![1, 2]);
    }
}
