//! Gather-free pair kernels of the fused sparse convolution: the rows of each kernel-map pair are read in
//! place and the products added straight into their output rows, so no gathered copy, no packing and no
//! product buffer exist. Compiled for AVX-512 (chosen at run time); [`super::conv`] falls back to gather + GEMM
//! elsewhere.
//!
//! Sum order is fixed by the data (input channels in order, pairs in map order), never by threads.

/// Pairs (or weight-gradient rows) per register tile: 6 × 64 accumulators are 24 of the 32 AVX-512 registers.
const TILE: usize = 6;

/// Whether the AVX-512 kernels can run here (AVX-512F and FMA).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVAILABLE: OnceLock<bool> = OnceLock::new();
        *AVAILABLE.get_or_init(|| std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The column block width for `c_out` channels (16, 32 or 64), or `None` when `c_out` is no multiple of 16.
pub fn column_block(c_out: usize) -> Option<usize> {
    [64, 32, 16].into_iter().find(|&b| c_out.is_multiple_of(b))
}

/// `out[out_rows[p] − r0] += x[in_rows[p]] · w` for every pair `p`, `x (· × c_in)`, `w (c_in × c_out)`,
/// `out (· × c_out)`. Needs [`available`] and [`column_block`]`(c_out)`; returns false (doing nothing) without.
#[allow(clippy::too_many_arguments)]
pub fn scatter_pairs(
    out: &mut [f32],
    r0: usize,
    x: &[f32],
    c_in: usize,
    w: &[f32],
    c_out: usize,
    in_rows: &[u32],
    out_rows: &[u32],
) -> bool {
    let Some(block) = column_block(c_out) else { return false };
    if !available() {
        return false;
    }
    assert_eq!(in_rows.len(), out_rows.len(), "pair lists differ in length");
    assert_eq!(w.len(), c_in * c_out, "weight block size");
    // Every row index must lie inside its operand (bugs, not user input): the kernels index unchecked.
    assert!(in_rows.iter().all(|&i| (i as usize + 1) * c_in <= x.len()), "input row out of bounds");
    assert!(
        out_rows.iter().all(|&o| o as usize >= r0 && (o as usize - r0 + 1) * c_out <= out.len()),
        "output row out of bounds"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX-512F and FMA are present (`available`); the asserts above bound every row the kernel touches.
    unsafe {
        match block {
            64 => scatter_pairs_avx512::<64>(out, r0, x, c_in, w, c_out, in_rows, out_rows),
            32 => scatter_pairs_avx512::<32>(out, r0, x, c_in, w, c_out, in_rows, out_rows),
            _ => scatter_pairs_avx512::<16>(out, r0, x, c_in, w, c_out, in_rows, out_rows),
        }
    }
    true
}

/// `dw += Σ_p x[in_rows[p]]ᵀ · g[out_rows[p]]` over the pairs in order, `dw (c_in × c_out)`. Needs
/// [`available`] and [`column_block`]`(c_out)`; returns false (doing nothing) without.
pub fn outer_pairs(
    dw: &mut [f32],
    x: &[f32],
    c_in: usize,
    g: &[f32],
    c_out: usize,
    in_rows: &[u32],
    out_rows: &[u32],
) -> bool {
    let Some(block) = column_block(c_out) else { return false };
    if !available() {
        return false;
    }
    assert_eq!(in_rows.len(), out_rows.len(), "pair lists differ in length");
    assert_eq!(dw.len(), c_in * c_out, "weight block size");
    assert!(in_rows.iter().all(|&i| (i as usize + 1) * c_in <= x.len()), "input row out of bounds");
    assert!(out_rows.iter().all(|&o| (o as usize + 1) * c_out <= g.len()), "gradient row out of bounds");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: as for `scatter_pairs`.
    unsafe {
        match block {
            64 => outer_pairs_avx512::<64>(dw, x, c_in, g, c_out, in_rows, out_rows),
            32 => outer_pairs_avx512::<32>(dw, x, c_in, g, c_out, in_rows, out_rows),
            _ => outer_pairs_avx512::<16>(dw, x, c_in, g, c_out, in_rows, out_rows),
        }
    }
    true
}

/// One tile of up to [`TILE`] pairs (`N` of them) × `B` columns: accumulate over the input channels, then add
/// into the output rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
// Index loops over the constant tile sizes keep the accumulators in registers.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
unsafe fn scatter_tile<const N: usize, const B: usize>(
    out: &mut [f32],
    r0: usize,
    x: &[f32],
    c_in: usize,
    w: &[f32],
    c_out: usize,
    col: usize,
    ins: &[u32],
    outs: &[u32],
) {
    let mut acc = [[0f32; B]; N];
    let xp = x.as_ptr();
    let wp = w.as_ptr();
    let rows: [usize; N] = std::array::from_fn(|p| ins[p] as usize * c_in);
    for i in 0..c_in {
        // SAFETY (caller): `w` is c_in × c_out and col + B <= c_out; every `rows[p] + i` lies inside `x`.
        let wr: &[f32; B] = &*(wp.add(i * c_out + col) as *const [f32; B]);
        for p in 0..N {
            let a = *xp.add(rows[p] + i);
            for j in 0..B {
                acc[p][j] = a.mul_add(wr[j], acc[p][j]);
            }
        }
    }
    for p in 0..N {
        let o = (outs[p] as usize - r0) * c_out + col;
        let dst = &mut out[o..o + B];
        for j in 0..B {
            dst[j] += acc[p][j];
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn scatter_pairs_avx512<const B: usize>(
    out: &mut [f32],
    r0: usize,
    x: &[f32],
    c_in: usize,
    w: &[f32],
    c_out: usize,
    in_rows: &[u32],
    out_rows: &[u32],
) {
    for col in (0..c_out).step_by(B) {
        for (p, n) in tiles(in_rows.len()) {
            let (ins, outs) = (&in_rows[p..p + n], &out_rows[p..p + n]);
            match n {
                TILE => scatter_tile::<TILE, B>(out, r0, x, c_in, w, c_out, col, ins, outs),
                4 => scatter_tile::<4, B>(out, r0, x, c_in, w, c_out, col, ins, outs),
                2 => scatter_tile::<2, B>(out, r0, x, c_in, w, c_out, col, ins, outs),
                _ => scatter_tile::<1, B>(out, r0, x, c_in, w, c_out, col, ins, outs),
            }
        }
    }
}

/// `N` rows (input channels `i0..i0 + N`) × `B` columns of `dw`, summed over all pairs in order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
// Index loops over the constant tile sizes keep the accumulators in registers.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
unsafe fn outer_tile<const N: usize, const B: usize>(
    dw: &mut [f32],
    x: &[f32],
    c_in: usize,
    g: &[f32],
    c_out: usize,
    i0: usize,
    col: usize,
    in_rows: &[u32],
    out_rows: &[u32],
) {
    let mut acc = [[0f32; B]; N];
    let (xp, gp) = (x.as_ptr(), g.as_ptr());
    for (&i, &o) in in_rows.iter().zip(out_rows) {
        // SAFETY (caller): every pair's rows lie inside `x` and `g`; i0 + N <= c_in, col + B <= c_out.
        let gr: &[f32; B] = &*(gp.add(o as usize * c_out + col) as *const [f32; B]);
        let xr = xp.add(i as usize * c_in + i0);
        for r in 0..N {
            let a = *xr.add(r);
            for j in 0..B {
                acc[r][j] = a.mul_add(gr[j], acc[r][j]);
            }
        }
    }
    for r in 0..N {
        let o = (i0 + r) * c_out + col;
        let dst = &mut dw[o..o + B];
        for j in 0..B {
            dst[j] += acc[r][j];
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn outer_pairs_avx512<const B: usize>(
    dw: &mut [f32],
    x: &[f32],
    c_in: usize,
    g: &[f32],
    c_out: usize,
    in_rows: &[u32],
    out_rows: &[u32],
) {
    // Blocks of pairs small enough that their rows of `x` and `g` stay in L1 over the tiles' passes.
    for (ins, outs) in in_rows.chunks(OUTER_PAIR_BLOCK).zip(out_rows.chunks(OUTER_PAIR_BLOCK)) {
        for col in (0..c_out).step_by(B) {
            for (i0, n) in tiles(c_in) {
                match n {
                    TILE => outer_tile::<TILE, B>(dw, x, c_in, g, c_out, i0, col, ins, outs),
                    4 => outer_tile::<4, B>(dw, x, c_in, g, c_out, i0, col, ins, outs),
                    2 => outer_tile::<2, B>(dw, x, c_in, g, c_out, i0, col, ins, outs),
                    _ => outer_tile::<1, B>(dw, x, c_in, g, c_out, i0, col, ins, outs),
                }
            }
        }
    }
}

/// Pairs per block of the weight-gradient kernel (a fixed size: the sum order must not depend on threads).
const OUTER_PAIR_BLOCK: usize = 64;

/// Splits `0..len` into `(start, n)` tiles of [`TILE`], then one each of 4, 2 and 1 for the rest (a tile of one
/// row wastes most of the registers, so the remainder takes as few passes as possible).
fn tiles(len: usize) -> impl Iterator<Item = (usize, usize)> {
    let full = len / TILE;
    let rest = len % TILE;
    let tail = [4, 2, 1].into_iter().filter(move |&n| rest & n != 0);
    (0..full).map(|t| (t * TILE, TILE)).chain(tail.scan(full * TILE, |start, n| {
        let s = *start;
        *start += n;
        Some((s, n))
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_pair_tiles_cover_every_row_once() {
        for len in 0..40 {
            let t: Vec<(usize, usize)> = tiles(len).collect();
            let mut next = 0;
            for &(s, n) in &t {
                assert_eq!(s, next, "len {len}: {t:?}");
                assert!([TILE, 4, 2, 1].contains(&n));
                next += n;
            }
            assert_eq!(next, len, "len {len}: {t:?}");
        }
    }
}
