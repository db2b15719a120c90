//! A counter-based (stateless) random number generator for per-pixel noise.
//!
//! Every random number is a pure function of `(seed, stream, frame index, pixel index, draw index)`, hashed
//! with the SplitMix64 finaliser (Steele, Lea & Flood, "Fast splittable pseudorandom number generators",
//! OOPSLA 2014). Pixels can therefore be rendered in any order on any number of threads and still give the
//! same bytes — the determinism rule of ARCHITECTURE.md.

/// SplitMix64's output function: a bijective 64-bit mixer with full avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A 64-bit id of a named stream (FNV-1a of the name), so each subsystem draws from its own stream
/// (ARCHITECTURE.md: streams derive from (seed, scene index, subsystem name)).
pub fn stream_id(name: &str) -> u64 {
    name.bytes().fold(0xCBF2_9CE4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3))
}

/// A keyed counter-based generator: one key per (seed, stream, frame), indexed by (pixel, draw).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CounterRng {
    key: u64,
}

impl CounterRng {
    /// The generator of stream `stream` (see [`stream_id`]) for frame `frame_index` of seed `seed`.
    pub fn new(seed: u64, stream: u64, frame_index: u32) -> Self {
        Self { key: mix64(seed ^ mix64(stream ^ mix64(u64::from(frame_index)))) }
    }

    /// 64 random bits for `(index, draw)`.
    #[inline]
    pub fn bits(&self, index: u64, draw: u32) -> u64 {
        mix64(self.key ^ mix64(index.wrapping_mul(0x1_0000_0001).wrapping_add(u64::from(draw)) ^ 0x5851_F42D_4C95_7F2D))
    }

    /// A uniform number in the open interval (0, 1) for `(index, draw)`.
    #[inline]
    pub fn uniform(&self, index: u64, draw: u32) -> f64 {
        ((self.bits(index, draw) >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Two independent standard normal numbers for `(index, draw)` from one 64-bit draw: Box–Muller's cosine
    /// and sine branches on its two 32-bit halves as uniforms, with the logarithm, sine and cosine from short
    /// polynomials (IEEE arithmetic only: the same bits on every platform, and about 4× cheaper than two
    /// draws with libm's functions). The 32-bit uniforms cut the tails at √(2·ln 2³³) ≈ 6.8 σ (a probability of
    /// 1e-11), which per-pixel sensor noise never reaches in practice; the polynomials are good to 1e-10.
    #[inline(always)]
    pub fn normal_pair(&self, index: u64, draw: u32) -> [f64; 2] {
        let bits = self.bits(index, draw);
        const SCALE: f64 = 1.0 / 4_294_967_296.0;
        let u1 = ((bits >> 32) as f64 + 0.5) * SCALE;
        let u2 = ((bits & 0xffff_ffff) as f64 + 0.5) * SCALE;
        let radius = (-2.0 * ln_approx(u1)).sqrt();
        let (sin, cos) = sin_cos_approx(std::f64::consts::TAU * u2);
        [radius * cos, radius * sin]
    }

    /// `out[m] = self.normal_pair(index0 + m, draw)`: the same values, in a branch-free loop the compiler
    /// vectorises (8 lanes where the CPU has AVX-512).
    pub fn fill_normal_pairs(&self, index0: u64, draw: u32, out: &mut [[f64; 2]]) {
        #[cfg(target_arch = "x86_64")]
        if avx512_available() {
            // SAFETY: the CPU has AVX-512F and DQ, checked above.
            return unsafe { self.fill_normal_pairs_avx512(index0, draw, out) };
        }
        self.fill_normal_pairs_body(index0, draw, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq")]
    unsafe fn fill_normal_pairs_avx512(&self, index0: u64, draw: u32, out: &mut [[f64; 2]]) {
        self.fill_normal_pairs_body(index0, draw, out);
    }

    #[inline(always)]
    fn fill_normal_pairs_body(&self, index0: u64, draw: u32, out: &mut [[f64; 2]]) {
        for (m, pair) in out.iter_mut().enumerate() {
            *pair = self.normal_pair(index0.wrapping_add(m as u64), draw);
        }
    }
}

/// Whether this CPU runs [`CounterRng::fill_normal_pairs`]'s AVX-512 loop (std caches the detection).
#[cfg(target_arch = "x86_64")]
fn avx512_available() -> bool {
    std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512dq")
}

/// ln u for a positive normal (not subnormal) f64 `u`: u = m·2^e with m ∈ [√½, √2], ln m = 2·atanh((m − 1)/(m + 1))
/// to the s¹³ term (|s| ≤ 0.172: relative error ≤ 2e-12, also as u → 1). Branch-free, so it vectorises.
#[inline(always)]
fn ln_approx(u: f64) -> f64 {
    debug_assert!(u.is_normal() && u > 0.0);
    let bits = u.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let high = m > std::f64::consts::SQRT_2;
    let m = if high { m * 0.5 } else { m };
    let e = if high { e + 1 } else { e };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let atanh = s
        * (1.0
            + s2 * (1.0 / 3.0
                + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0 + s2 * (1.0 / 11.0 + s2 * (1.0 / 13.0)))))));
    e as f64 * std::f64::consts::LN_2 + 2.0 * atanh
}

/// (sin θ, cos θ) for θ ∈ [0, 2π]: reduced to the nearest quadrant (Cody–Waite two-part π/2), then Taylor
/// polynomials to r¹⁰ / r¹¹ on |r| ≤ π/4 (alternating series: errors below (π/4)¹²/12! = 1.2e-10 and
/// (π/4)¹³/13! = 7e-12).
#[inline(always)]
fn sin_cos_approx(theta: f64) -> (f64, f64) {
    // π/2 as the nearest f64 plus the remainder.
    const PIO2_HI: f64 = std::f64::consts::FRAC_PI_2;
    const PIO2_LO: f64 = 6.123_233_995_736_766e-17;
    // θ ≥ 0: truncation of θ·2/π + ½ is the nearest quadrant.
    let q = (theta * std::f64::consts::FRAC_2_PI + 0.5) as i64;
    let qf = q as f64;
    let r = (theta - qf * PIO2_HI) - qf * PIO2_LO;
    let r2 = r * r;
    let c = 1.0
        + r2 * (-1.0 / 2.0
            + r2 * (1.0 / 24.0 + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40_320.0 + r2 * (-1.0 / 3_628_800.0)))));
    let s = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5_040.0 + r2 * (1.0 / 362_880.0 + r2 * (-1.0 / 39_916_800.0))))));
    // Quadrant q: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s); written as selects so it vectorises.
    let odd = q & 1 != 0;
    let (sin, cos) = (if odd { c } else { s }, if odd { -s } else { c });
    if q & 2 != 0 {
        (-sin, -cos)
    } else {
        (sin, cos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_depend_on_frame_index_and_draw() {
        let rng = CounterRng::new(42, stream_id("test"), 3);
        assert_ne!(rng.bits(17, 2), CounterRng::new(42, stream_id("test"), 4).bits(17, 2));
        assert_ne!(rng.bits(17, 2), rng.bits(17, 3));
        assert_ne!(rng.bits(17, 2), rng.bits(18, 2));
    }

    #[test]
    fn normal_pairs_are_independent_unit_normals_and_their_polynomials_are_accurate() {
        let rng = CounterRng::new(7, stream_id("test"), 1);
        let n = 400_000u64;
        let pairs: Vec<[f64; 2]> = (0..n).map(|i| rng.normal_pair(i, (i % 3) as u32)).collect();
        for c in 0..2 {
            let mean = pairs.iter().map(|p| p[c]).sum::<f64>() / n as f64;
            let var = pairs.iter().map(|p| (p[c] - mean).powi(2)).sum::<f64>() / n as f64;
            let kurt = pairs.iter().map(|p| (p[c] - mean).powi(4)).sum::<f64>() / n as f64 / (var * var);
            assert!(
                mean.abs() < 0.01 && (var - 1.0).abs() < 0.01 && (kurt - 3.0).abs() < 0.05,
                "{c}: {mean} {var} {kurt}"
            );
            // The share beyond 2σ, against 2·(1 − Φ(2)) = 0.0455.
            let tail = pairs.iter().filter(|p| p[c].abs() > 2.0).count() as f64 / n as f64;
            assert!((tail - 0.0455).abs() < 0.002, "{c}: tail {tail}");
        }
        let corr = pairs.iter().map(|p| p[0] * p[1]).sum::<f64>() / n as f64;
        assert!(corr.abs() < 0.01, "correlation {corr}");
        assert_eq!(rng.normal_pair(17, 2), CounterRng::new(7, stream_id("test"), 1).normal_pair(17, 2));
        assert_ne!(rng.normal_pair(17, 2), rng.normal_pair(17, 3));
        // The batch (vectorised where the CPU allows) gives the same bits as one at a time.
        let mut batch = vec![[0.0; 2]; 1003];
        rng.fill_normal_pairs(u64::MAX - 500, 4, &mut batch);
        for (m, pair) in batch.iter().enumerate() {
            let single = rng.normal_pair((u64::MAX - 500).wrapping_add(m as u64), 4);
            assert_eq!(pair.map(f64::to_bits), single.map(f64::to_bits), "{m}");
        }
        rng.fill_normal_pairs_body(9, 1, &mut batch);
        for (m, pair) in batch.iter().enumerate() {
            assert_eq!(pair.map(f64::to_bits), rng.normal_pair(9 + m as u64, 1).map(f64::to_bits), "{m}");
        }
        // The sine and cosine over their whole domain (quadrant boundaries and ends included), the logarithm's
        // relative error over (0, 1], down to the smallest uniform and up to 1.
        let mut worst = 0.0f64;
        for k in 0..=200_000 {
            let theta = std::f64::consts::TAU * f64::from(k) / 200_000.0;
            let (s, c) = sin_cos_approx(theta);
            worst = worst.max((c - theta.cos()).abs()).max((s - theta.sin()).abs());
        }
        assert!(worst < 1.2e-10, "sine/cosine error {worst:e}");
        let mut worst_ln = 0.0f64;
        let near_one = (1..2000).map(|k| 1.0 - f64::from(k) * f64::EPSILON);
        let spread = (1..200_000).map(|k| (f64::from(k) / 200_000.0).powi(7));
        for u in near_one.chain(spread).chain([0.5 / (1u64 << 53) as f64, 0.5, std::f64::consts::FRAC_1_SQRT_2, 1.0]) {
            let exact = u.ln();
            let err = if exact == 0.0 { ln_approx(u).abs() } else { ((ln_approx(u) - exact) / exact).abs() };
            worst_ln = worst_ln.max(err);
        }
        assert!(worst_ln < 2e-12, "logarithm relative error {worst_ln:e}");
    }

    #[test]
    fn uniform_is_strictly_inside_the_unit_interval() {
        let rng = CounterRng::new(0, 0, 0);
        for i in 0..10_000 {
            let u = rng.uniform(i, 0);
            assert!(u > 0.0 && u < 1.0);
        }
    }
}
