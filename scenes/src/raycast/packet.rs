//! What a packet traversal reads, whichever kernels run it (the portable ones in `bvh`, the AVX2 ones in
//! `packet_avx2`): the BVH node, a packet's rays and their bounds, the box margin and the lane reductions.

/// A set of a packet's lanes: bit i, lane i.
pub(super) type Lanes = u64;

/// Relative margin on box distances: far slab distances are multiplied by `1 + BOX_MARGIN` and a box is
/// visited while its near distance is at most `best · (1 + BOX_MARGIN)`. Ize's bound for the slab test alone is
/// 2γ₃ ≈ 3.6e-7; 2⁻¹⁶ also covers a hit distance rounded below its box's entry and the f32 clipping of the
/// boxes of split triangles.
pub(super) const BOX_MARGIN: f32 = 1.0 / 65536.0;

/// One BVH node: its box and either two children (`count == 0`: at `first`, `first + 1`) or `count` triangles
/// from `first` in the BVH's triangle arrays.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub(super) struct Node {
    pub(super) min: [f32; 3],
    pub(super) count: u32,
    pub(super) max: [f32; 3],
    pub(super) first: u32,
}

/// A packet's rays by component (`[axis][lane]`): origins, unit directions and their reciprocals.
pub(super) struct PacketRays<'a, const N: usize> {
    pub(super) o: &'a [[f32; N]; 3],
    pub(super) d: &'a [[f32; N]; 3],
    /// `1 / d`, zero components taken as the smallest normal number: finite reciprocals, no 0 · ∞ (the boxes
    /// are padded, so a ray along a face starts strictly inside its slab).
    pub(super) inv: [[f32; N]; 3],
}

impl<'a, const N: usize> PacketRays<'a, N> {
    #[inline(always)]
    pub(super) fn new(o: &'a [[f32; N]; 3], d: &'a [[f32; N]; 3]) -> Self {
        let mut inv = [[0f32; N]; 3];
        for a in 0..3 {
            for i in 0..N {
                let c = d[a][i];
                inv[a][i] = 1.0 / if c == 0.0 { f32::MIN_POSITIVE } else { c };
            }
        }
        Self { o, d, inv }
    }
}

/// The bounds of a packet of rays from one origin whose directions have the same sign on each axis: one
/// conservative box test for all its rays (interval arithmetic on the reciprocal directions), which settles
/// most boxes no ray of a coherent packet meets before the per-ray test is run.
pub(super) struct PacketBounds {
    /// Whether the packet qualifies for [`Self::entry`].
    pub(super) usable: bool,
    /// The packet's origin, then a zero (four lanes for the SIMD test of two boxes).
    pub(super) origin: [f32; 4],
    /// The smallest and largest reciprocal direction components over the lanes, per axis, then a zero.
    pub(super) inv_lo: [f32; 4],
    pub(super) inv_hi: [f32; 4],
}

impl PacketBounds {
    #[inline(always)]
    pub(super) fn new<const N: usize>(o: &[[f32; N]; 3], inv: &[[f32; N]; 3]) -> Self {
        let mut usable = true;
        let (mut inv_lo, mut inv_hi) = ([0f32; 4], [0f32; 4]);
        for a in 0..3 {
            usable &= o[a].iter().all(|&x| x.to_bits() == o[a][0].to_bits());
            let positive = inv[a][0] > 0.0;
            usable &= inv[a].iter().all(|&x| (x > 0.0) == positive);
            inv_lo[a] = lane_min(&inv[a]);
            inv_hi[a] = lane_max(&inv[a]);
        }
        Self { usable, origin: [o[0][0], o[1][0], o[2][0], 0.0], inv_lo, inv_hi }
    }

    /// A lower bound on the entry distance into `node`'s box of every ray of the packet that meets it before
    /// `limit`, or `None` when none does (the packet must be [`Self::usable`]). Each bound is the lanes' own
    /// product `(plane − origin) · inv` at an extreme `inv` (rounding is monotonic), so it holds for every
    /// lane's test.
    #[inline(always)]
    pub(super) fn entry(&self, node: &Node, limit: f32) -> Option<f32> {
        let mut lo = 0f32;
        let mut hi = limit * (1.0 + BOX_MARGIN);
        for a in 0..3 {
            let (near, far) =
                if self.inv_lo[a] > 0.0 { (node.min[a], node.max[a]) } else { (node.max[a], node.min[a]) };
            let (dn, df) = (near - self.origin[a], far - self.origin[a]);
            let (n0, n1) = (dn * self.inv_lo[a], dn * self.inv_hi[a]);
            let (f0, f1) = (df * self.inv_lo[a], df * self.inv_hi[a]);
            let near_lo = if n0 < n1 { n0 } else { n1 };
            let far_hi = (if f0 > f1 { f0 } else { f1 }) * (1.0 + BOX_MARGIN);
            lo = if near_lo > lo { near_lo } else { lo };
            hi = if far_hi < hi { far_hi } else { hi };
        }
        (lo <= hi).then_some(lo)
    }
}

/// The smallest of `x`.
#[inline(always)]
pub(super) fn lane_min<const N: usize>(x: &[f32; N]) -> f32 {
    reduce_by_halves(x, |a, b| if b < a { b } else { a })
}

/// The largest of `x`.
#[inline(always)]
pub(super) fn lane_max<const N: usize>(x: &[f32; N]) -> f32 {
    reduce_by_halves(x, |a, b| if b > a { b } else { a })
}

/// `x` folded with `pick` by halves: a short tree of vector operations rather than a serial chain.
#[inline(always)]
fn reduce_by_halves<const N: usize>(x: &[f32; N], pick: impl Fn(f32, f32) -> f32) -> f32 {
    let mut m = *x;
    let mut width = N;
    while width > 1 {
        let half = width / 2;
        for i in 0..half {
            m[i] = pick(m[i], m[i + half]);
        }
        if width % 2 == 1 {
            m[0] = pick(m[0], m[width - 1]);
        }
        width = half;
    }
    m[0]
}
