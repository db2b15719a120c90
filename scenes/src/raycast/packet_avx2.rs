//! The kernels of the packet traversal in AVX2 intrinsics, for packets of whole 8-lane blocks: the box test with
//! its lane mask from one `movemask` per block, the leaf's triangle test with the best-hit update, and the
//! interval test of two sibling boxes, each lane's arithmetic that of
//! [`super::triangle::PreparedTriangle::hit_lanes`] and of the portable box test, operation for operation (no
//! fused multiply-add), so both paths find the same bits.
//!
//! Every function here is `unsafe`: call it only from code compiled with AVX2 enabled, on a CPU that has it.

use std::arch::x86_64::*;

use super::packet::{Lanes, Node, PacketBounds, PacketRays, BOX_MARGIN};
use super::triangle::PreparedTriangle;

/// Lanes of one AVX register; a packet is a whole number of them.
pub(super) const WIDTH: usize = 8;

/// Block `block` (lanes `8·block ..`) of `x`; `block < N / 8`.
#[inline(always)]
unsafe fn load<const N: usize>(x: &[f32; N], block: usize) -> __m256 {
    _mm256_loadu_ps(x.as_ptr().add(WIDTH * block))
}

/// The smallest of 8 lanes (exact whatever the order: no NaN reaches it).
#[inline(always)]
unsafe fn horizontal_min(v: __m256) -> f32 {
    let m = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let m = _mm_min_ps(m, _mm_movehl_ps(m, m));
    _mm_cvtss_f32(_mm_min_ss(m, _mm_movehdup_ps(m)))
}

/// The largest of 8 lanes.
#[inline(always)]
unsafe fn horizontal_max(v: __m256) -> f32 {
    let m = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let m = _mm_max_ps(m, _mm_movehl_ps(m, m));
    _mm_cvtss_f32(_mm_max_ss(m, _mm_movehdup_ps(m)))
}

/// The largest of `x`: the portable `lane_max`.
#[inline(always)]
pub(super) unsafe fn lane_max<const N: usize>(x: &[f32; N]) -> f32 {
    let mut m = load(x, 0);
    for block in 1..N / WIDTH {
        m = _mm256_max_ps(m, load(x, block));
    }
    horizontal_max(m)
}

/// The portable `box_near`, 8 lanes at a time: the nearest entry into `node`'s box over the lanes whose ray meets it
/// before their best distance (`∞` if none), and those lanes.
#[inline(always)]
pub(super) unsafe fn box_near<const N: usize>(node: &Node, rays: &PacketRays<'_, N>, best: &[f32; N]) -> (f32, Lanes) {
    let (o, inv) = (rays.o, &rays.inv);
    let margin = _mm256_set1_ps(1.0 + BOX_MARGIN);
    let infinity = _mm256_set1_ps(f32::INFINITY);
    let mut near = infinity;
    let mut lanes: Lanes = 0;
    for block in 0..N / WIDTH {
        let mut t_near = _mm256_setzero_ps();
        let mut t_far = _mm256_mul_ps(load(best, block), margin);
        for a in 0..3 {
            let (oa, ia) = (load(&o[a], block), load(&inv[a], block));
            let t0 = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(node.min[a]), oa), ia);
            let t1 = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(node.max[a]), oa), ia);
            // `if t0 < t1 { (t0, t1) } else { (t1, t0) }`: min_ps(a, b) is `a < b ? a : b`, max_ps `a > b ? a : b`.
            let lo = _mm256_min_ps(t0, t1);
            let hi = _mm256_mul_ps(_mm256_max_ps(t1, t0), margin);
            t_near = _mm256_max_ps(lo, t_near);
            t_far = _mm256_min_ps(hi, t_far);
        }
        let meets = _mm256_cmp_ps::<_CMP_LE_OQ>(t_near, t_far);
        let entry = _mm256_blendv_ps(infinity, t_near, meets);
        let finite = _mm256_cmp_ps::<_CMP_LT_OQ>(entry, infinity);
        lanes |= Lanes::from(_mm256_movemask_ps(finite) as u8) << (WIDTH * block);
        near = _mm256_min_ps(near, entry);
    }
    (horizontal_min(near), lanes)
}

/// Tests triangle `tri` (slot `slot`) on the 8-lane blocks of the packet with a lane in `lanes` and keeps it where it
/// is nearer than the best; returns the lanes where it is exactly as near (ties the caller settles by face
/// index).
#[inline(always)]
pub(super) unsafe fn leaf_triangle<const N: usize>(
    tri: &PreparedTriangle,
    slot: u32,
    lanes: Lanes,
    rays: &PacketRays<'_, N>,
    best_dist: &mut [f32; N],
    best_slot: &mut [u32; N],
) -> Lanes {
    let (a, ab, ac, n) = (tri.a, tri.ab, tri.ac, tri.n);
    let zero = _mm256_setzero_ps();
    let sign = _mm256_set1_ps(-0.0);
    let splat = |x: f32| _mm256_set1_ps(x);
    let dot = |x: f32, y: f32, z: f32, vx: __m256, vy: __m256, vz: __m256| {
        _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(splat(x), vx), _mm256_mul_ps(splat(y), vy)),
            _mm256_mul_ps(splat(z), vz),
        )
    };
    let (o, d) = (rays.o, rays.d);
    let mut ties: Lanes = 0;
    for block in 0..N / WIDTH {
        if (lanes >> (WIDTH * block)) & 0xff == 0 {
            continue;
        }
        let (dx, dy, dz) = (load(&d[0], block), load(&d[1], block), load(&d[2], block));
        let d_n = dot(n.x, n.y, n.z, dx, dy, dz);
        let px = _mm256_sub_ps(load(&o[0], block), splat(a.x));
        let py = _mm256_sub_ps(load(&o[1], block), splat(a.y));
        let pz = _mm256_sub_ps(load(&o[2], block), splat(a.z));
        // t = (px·nx) + (py·ny) + (pz·nz): the products in hit_lanes' operand order (a product's bits do not
        // depend on it, the sums' order does).
        let t = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(px, splat(n.x)), _mm256_mul_ps(py, splat(n.y))),
            _mm256_mul_ps(pz, splat(n.z)),
        );
        let ex = _mm256_xor_ps(_mm256_sub_ps(_mm256_mul_ps(dy, pz), _mm256_mul_ps(py, dz)), sign);
        let ey = _mm256_xor_ps(_mm256_sub_ps(_mm256_mul_ps(dz, px), _mm256_mul_ps(pz, dx)), sign);
        let ez = _mm256_xor_ps(_mm256_sub_ps(_mm256_mul_ps(dx, py), _mm256_mul_ps(px, dy)), sign);
        let back = _mm256_cmp_ps::<_CMP_LT_OQ>(t, zero);
        let ad = _mm256_andnot_ps(sign, d_n);
        let ac_e = dot(ac.x, ac.y, ac.z, ex, ey, ez);
        let ab_e = dot(ab.x, ab.y, ab.z, ex, ey, ez);
        let v = _mm256_blendv_ps(ac_e, _mm256_xor_ps(ac_e, sign), back);
        let w = _mm256_blendv_ps(_mm256_xor_ps(ab_e, sign), ab_e, back);
        let d_neg = _mm256_cmp_ps::<_CMP_LT_OQ>(d_n, zero);
        let d_pos = _mm256_cmp_ps::<_CMP_GT_OQ>(d_n, zero);
        let t_pos = _mm256_cmp_ps::<_CMP_GT_OQ>(t, zero);
        let miss = _mm256_or_ps(
            _mm256_or_ps(
                _mm256_or_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(d_n, zero), _mm256_and_ps(back, d_neg)),
                _mm256_or_ps(_mm256_and_ps(t_pos, d_pos), _mm256_cmp_ps::<_CMP_LT_OQ>(v, zero)),
            ),
            _mm256_or_ps(
                _mm256_or_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(v, ad), _mm256_cmp_ps::<_CMP_LT_OQ>(w, zero)),
                _mm256_cmp_ps::<_CMP_GT_OQ>(_mm256_add_ps(v, w), ad),
            ),
        );
        if _mm256_movemask_ps(miss) == 0xff {
            continue;
        }
        let inv_d = _mm256_div_ps(splat(1.0), ad);
        let toi = _mm256_mul_ps(_mm256_blendv_ps(t, _mm256_xor_ps(t, sign), back), inv_d);
        let dist = _mm256_blendv_ps(toi, splat(f32::INFINITY), miss);
        let b = load(best_dist, block);
        let better = _mm256_cmp_ps::<_CMP_LT_OQ>(dist, b);
        if _mm256_movemask_ps(better) != 0 {
            _mm256_storeu_ps(best_dist.as_mut_ptr().add(WIDTH * block), _mm256_blendv_ps(b, dist, better));
            let slots = best_slot.as_mut_ptr().add(WIDTH * block).cast::<__m256i>();
            let kept = _mm256_loadu_si256(slots);
            _mm256_storeu_si256(
                slots,
                _mm256_blendv_epi8(kept, _mm256_set1_epi32(slot as i32), _mm256_castps_si256(better)),
            );
        }
        ties |= Lanes::from(_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(dist, b)) as u8) << (WIDTH * block);
    }
    ties
}

/// [`PacketBounds::entry`] of two sibling boxes at once, one box per 128-bit half (its three axes in the first
/// three lanes): the same products and selections, so the same bounds.
#[inline(always)]
pub(super) unsafe fn child_entries(bounds: &PacketBounds, children: &[Node; 2], limit: f32) -> [Option<f32>; 2] {
    let p = children.as_ptr().cast::<f32>();
    // Each node is `min, count, max, first`: one 256-bit load per node.
    let (left, right) = (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)));
    let mins = _mm256_permute2f128_ps::<0x20>(left, right);
    let maxs = _mm256_permute2f128_ps::<0x31>(left, right);
    let origin = _mm256_broadcast_ps(&*bounds.origin.as_ptr().cast::<__m128>());
    let inv_lo = _mm256_broadcast_ps(&*bounds.inv_lo.as_ptr().cast::<__m128>());
    let inv_hi = _mm256_broadcast_ps(&*bounds.inv_hi.as_ptr().cast::<__m128>());
    // All lanes of an axis share the sign of `inv_lo`, whose sign bit picks the near plane: max for rays going
    // down the axis.
    let near = _mm256_blendv_ps(mins, maxs, inv_lo);
    let far = _mm256_blendv_ps(maxs, mins, inv_lo);
    let (dn, df) = (_mm256_sub_ps(near, origin), _mm256_sub_ps(far, origin));
    let near_lo = _mm256_min_ps(_mm256_mul_ps(dn, inv_lo), _mm256_mul_ps(dn, inv_hi));
    let margin = _mm256_set1_ps(1.0 + BOX_MARGIN);
    let far_hi = _mm256_mul_ps(_mm256_max_ps(_mm256_mul_ps(df, inv_lo), _mm256_mul_ps(df, inv_hi)), margin);
    // The fourth lane of each half (count, first) becomes the start values: 0 for the entry, the limit for
    // the exit.
    let near_lo = _mm256_blend_ps::<0b1000_1000>(near_lo, _mm256_setzero_ps());
    let far_hi = _mm256_blend_ps::<0b1000_1000>(far_hi, _mm256_set1_ps(limit * (1.0 + BOX_MARGIN)));
    let lo = _mm256_max_ps(near_lo, _mm256_permute_ps::<0b10_11_00_01>(near_lo));
    let lo = _mm256_max_ps(lo, _mm256_permute_ps::<0b01_00_11_10>(lo));
    let hi = _mm256_min_ps(far_hi, _mm256_permute_ps::<0b10_11_00_01>(far_hi));
    let hi = _mm256_min_ps(hi, _mm256_permute_ps::<0b01_00_11_10>(hi));
    let meets = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lo, hi));
    let (lo_l, lo_r) = (_mm256_castps256_ps128(lo), _mm256_extractf128_ps::<1>(lo));
    [(meets & 1 != 0).then(|| _mm_cvtss_f32(lo_l)), (meets & 0x10 != 0).then(|| _mm_cvtss_f32(lo_r))]
}
