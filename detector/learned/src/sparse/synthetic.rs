//! Seeded surface-like voxel sets for tests and benchmarks: random spheres' surfaces voxelised at 1 cm, so the
//! neighbour density (≈ 9 of 27 k3 neighbours occupied) resembles the stitched clouds the detector sees.

use std::sync::Arc;

use candle_core::{Device, Tensor, Var};

use super::composed::sparse_conv_composed;
use super::conv::sparse_conv;
use super::coords::{CoordMap, SparseCoords};
use super::kernel_map::{KernelMap, KernelShape};
use crate::error::LearnedError;

/// SplitMix64: a tiny seeded generator (no dependency), good enough for synthetic geometry.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n_voxels` unique voxels spread evenly over `batch_size` samples: per sample, spheres of radius 3–10 cm at
/// random places in a 40 cm cube, each one's surface voxelised at 1 cm and filled completely (about 30 random
/// surface points per voxel) before the next, until the sample has its share. Coordinates at stride 1, in
/// generation order. Same seed → same set.
pub fn surface_coords(n_voxels: usize, batch_size: usize, seed: u64) -> Result<SparseCoords, LearnedError> {
    if batch_size == 0 {
        return Err(LearnedError::InvalidParameter {
            name: "batch_size",
            value: "0".into(),
            reason: "must be at least 1",
        });
    }
    let mut rng = SplitMix64(seed ^ 0x5eed_5ca1_ab1e_0001);
    let voxel_m = 0.01;
    let mut coords = Vec::with_capacity(n_voxels);
    let mut seen = CoordMap::with_capacity_and_hasher(n_voxels, Default::default());
    for b in 0..batch_size {
        let target = n_voxels * (b + 1) / batch_size;
        while coords.len() < target {
            let c = [rng.next_f64() * 0.4, rng.next_f64() * 0.4, rng.next_f64() * 0.4];
            let r = 0.03 + rng.next_f64() * 0.07;
            let samples = (30.0 * 4.0 * std::f64::consts::PI * r * r / (voxel_m * voxel_m)).ceil() as usize;
            for _ in 0..samples {
                if coords.len() >= target {
                    break;
                }
                // Uniform on the sphere: z = cos θ uniform in [−1, 1], φ uniform.
                let z = 2.0 * rng.next_f64() - 1.0;
                let phi = std::f64::consts::TAU * rng.next_f64();
                let rho = (1.0 - z * z).max(0.0).sqrt();
                let p = [c[0] + r * rho * phi.cos(), c[1] + r * rho * phi.sin(), c[2] + r * z];
                let v = [
                    b as i32,
                    (p[0] / voxel_m).floor() as i32,
                    (p[1] / voxel_m).floor() as i32,
                    (p[2] / voxel_m).floor() as i32,
                ];
                if let std::collections::hash_map::Entry::Vacant(e) = seen.entry(v) {
                    e.insert(coords.len() as u32);
                    coords.push(v);
                }
            }
        }
    }
    SparseCoords::new(coords, 1)
}

/// Deterministic pseudo-random values in [−1, 1), `len` of them (test features and weights).
pub fn uniform_values(len: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64(seed ^ 0x0dd_ba11_cafe_f00d);
    (0..len).map(|_| (2.0 * rng.next_f64() - 1.0) as f32).collect()
}

/// Deterministic normal values with standard deviation `std`, `len` of them (Box–Muller; weight init).
pub fn normal_values(len: usize, std: f64, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64(seed ^ 0x6a09_e667_f3bc_c908);
    (0..len)
        .map(|_| {
            // 1 − u lies in (0, 1]: the logarithm stays finite.
            let (u1, u2) = (1.0 - rng.next_f64(), rng.next_f64());
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * std) as f32
        })
        .collect()
}

/// One benchmark case of `lychee-sim bench sparse-conv`: a 3×3×3 submanifold convolution `c → c` on
/// [`surface_coords`] (one sample), its kernel map built once (as a network pass caches it), features and
/// weights as candle variables.
pub struct ConvBenchCase {
    /// The k3 submanifold kernel map of the voxels.
    pub map: Arc<KernelMap>,
    xs: Var,
    weight: Var,
    // The upstream gradient: L = Σ conv(xs, w) ⊙ r.
    r: Tensor,
}

impl ConvBenchCase {
    /// `n_voxels` voxels (seeded), `channels` in and out.
    pub fn new(n_voxels: usize, channels: usize, seed: u64) -> Result<Self, LearnedError> {
        let t = |source| LearnedError::Tensor { operation: "ConvBenchCase::new", source };
        let coords = surface_coords(n_voxels, 1, seed)?;
        let map = Arc::new(KernelMap::build(&coords, &coords, KernelShape::K3)?);
        let n = coords.len();
        let xs = Tensor::from_vec(uniform_values(n * channels, seed + 1), (n, channels), &Device::Cpu).map_err(t)?;
        // Kaiming-like scale keeps the values O(1).
        let scale = (2.0 / (27 * channels.max(1)) as f64).sqrt();
        let weight = Tensor::from_vec(
            uniform_values(27 * channels * channels, seed + 2),
            (27, channels, channels),
            &Device::Cpu,
        )
        .and_then(|w| w.affine(scale, 0.0))
        .map_err(t)?;
        let r = Tensor::from_vec(uniform_values(n * channels, seed + 3), (n, channels), &Device::Cpu).map_err(t)?;
        Ok(Self { map, xs: Var::from_tensor(&xs).map_err(t)?, weight: Var::from_tensor(&weight).map_err(t)?, r })
    }

    /// One forward + backward pass of the fused op ([`sparse_conv`]); returns the loss.
    pub fn fused_step(&self) -> Result<f32, LearnedError> {
        self.step(sparse_conv)
    }

    /// One forward + backward pass of the composed-ops oracle ([`sparse_conv_composed`]); returns the loss.
    pub fn composed_step(&self) -> Result<f32, LearnedError> {
        self.step(sparse_conv_composed)
    }

    fn step(
        &self,
        f: fn(&Tensor, &Tensor, &Arc<KernelMap>) -> Result<Tensor, LearnedError>,
    ) -> Result<f32, LearnedError> {
        let t = |source| LearnedError::Tensor { operation: "ConvBenchCase::step", source };
        let out = f(self.xs.as_tensor(), self.weight.as_tensor(), &self.map)?;
        let loss = (&out * &self.r).and_then(|l| l.sum_all()).map_err(t)?;
        let grads = loss.backward().map_err(t)?;
        if grads.get(self.xs.as_tensor()).is_none() || grads.get(self.weight.as_tensor()).is_none() {
            return Err(LearnedError::Sparse {
                operation: "ConvBenchCase::step",
                reason: "a gradient is missing".into(),
            });
        }
        loss.to_scalar::<f32>().map_err(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sparse_surface_coords_are_seeded_and_surface_like() {
        let a = surface_coords(2000, 2, 5).expect("coords");
        let b = surface_coords(2000, 2, 5).expect("coords");
        assert_eq!(a.len(), 2000);
        assert_eq!(a.coords(), b.coords());
        assert_eq!(a.batch_size(), 2);
        let m = KernelMap::build(&a, &a, KernelShape::K3).expect("map");
        let per_voxel = m.num_pairs() as f64 / a.len() as f64;
        assert!((6.0..16.0).contains(&per_voxel), "{per_voxel} neighbours per voxel");
        let case = ConvBenchCase::new(500, 8, 1).expect("case");
        let (a, b) = (case.fused_step().expect("fused"), case.composed_step().expect("composed"));
        assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} vs {b}");
    }
}
