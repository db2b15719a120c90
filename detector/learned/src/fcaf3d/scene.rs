//! Seeded synthetic scenes that look like the stitched, voxelised clouds the detector sees (for tests and
//! benchmarks, not for training data — that comes from the simulator): per cluster a vertical peduncle
//! (cylinder, radius 2 mm) from the fruit-stalk junction up to a horizontal branch, 2–4 fruits (spheres,
//! radius 1.5–2 cm) hanging around the junction, leaves (flat ellipses) near the branch, surface points with
//! Gaussian noise; the picking point on the peduncle's axis with a picking-point box (ARCHITECTURE.md) centred on it.

use super::boxes::Aabb;
use crate::error::LearnedError;
use detector::DEFAULT_BOX_SIZE_M;

/// The knobs of [`synthetic_scene`]. Lengths in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneConfig {
    /// Clusters (picking points) in the scene.
    pub n_clusters: usize,
    /// Side of the square region (x, y) the clusters' junctions are spread over; z in `[0.3, 0.3 + extent/2]`.
    pub extent_m: f32,
    /// Leaves per cluster.
    pub leaves_per_cluster: usize,
    /// Mean spacing of the surface samples (a stitched cloud before voxelisation is denser than 1 cm).
    pub point_spacing_m: f32,
    /// Standard deviation of the Gaussian noise on every point.
    pub noise_m: f32,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self { n_clusters: 3, extent_m: 0.8, leaves_per_cluster: 4, point_spacing_m: 0.004, noise_m: 0.0015 }
    }
}

/// A synthetic scene: points (metres), their colours, and one picking-point box per cluster.
#[derive(Clone, Debug)]
pub struct SyntheticScene {
    /// Surface points, metres.
    pub points: Vec<[f32; 3]>,
    /// RGB per point.
    pub colors: Vec<[u8; 3]>,
    /// Ground-truth boxes ([`DEFAULT_BOX_SIZE_M`], centred on the picking points), metres.
    pub boxes: Vec<Aabb>,
}

/// SplitMix64 with a Box–Muller normal (no dependency).
struct Rng(u64);

impl Rng {
    fn u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn f(&mut self) -> f32 {
        ((self.u64() >> 40) as f32) / (1u64 << 24) as f32
    }
    fn range(&mut self, a: f32, b: f32) -> f32 {
        a + (b - a) * self.f()
    }
    fn normal(&mut self) -> f32 {
        let (u1, u2) = (1.0 - self.f(), self.f());
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
}

/// Generates a scene (same seed and config → same scene).
pub fn synthetic_scene(config: &SceneConfig, seed: u64) -> Result<SyntheticScene, LearnedError> {
    if !(config.point_spacing_m > 0.0 && config.extent_m > 0.0 && config.noise_m >= 0.0) {
        return Err(LearnedError::InvalidParameter {
            name: "SceneConfig",
            value: format!("{config:?}"),
            reason: "spacing and extent must be > 0, noise ≥ 0",
        });
    }
    let mut rng = Rng(seed ^ 0x1ec4_ee5c_e4e5_0007);
    let mut scene = SyntheticScene { points: Vec::new(), colors: Vec::new(), boxes: Vec::new() };
    let area_samples = |area: f32| (area / (config.point_spacing_m * config.point_spacing_m)).ceil() as usize;
    let push = |rng: &mut Rng, p: [f32; 3], c: [u8; 3], scene: &mut SyntheticScene| {
        let n = config.noise_m;
        scene.points.push([p[0] + n * rng.normal(), p[1] + n * rng.normal(), p[2] + n * rng.normal()]);
        scene.colors.push(c);
    };
    const STEM: [u8; 3] = [110, 120, 60];
    const FRUIT: [u8; 3] = [200, 40, 50];
    const LEAF: [u8; 3] = [40, 140, 50];
    for _ in 0..config.n_clusters {
        let e = config.extent_m;
        let junction = [rng.range(0.0, e), rng.range(0.0, e), rng.range(0.3, 0.3 + 0.5 * e)];
        let peduncle = rng.range(0.06, 0.12);
        // Peduncle: vertical cylinder, radius 2 mm, from the junction up to the branch.
        let r = 0.002;
        for _ in 0..area_samples(std::f32::consts::TAU * r * peduncle) {
            let (a, z) = (rng.range(0.0, std::f32::consts::TAU), rng.range(0.0, peduncle));
            push(&mut rng, [junction[0] + r * a.cos(), junction[1] + r * a.sin(), junction[2] + z], STEM, &mut scene);
        }
        let pick = [junction[0], junction[1], junction[2] + rng.range(0.02, 0.8 * peduncle)];
        scene.boxes.push(Aabb { center_m: pick, size_m: DEFAULT_BOX_SIZE_M });
        // Branch: horizontal cylinder, radius 5 mm, 30 cm along a random direction through the peduncle's top.
        let top = [junction[0], junction[1], junction[2] + peduncle];
        let dir = rng.range(0.0, std::f32::consts::TAU);
        let (rb, lb) = (0.005, 0.3);
        for _ in 0..area_samples(std::f32::consts::TAU * rb * lb) {
            let (a, s) = (rng.range(0.0, std::f32::consts::TAU), rng.range(-0.5 * lb, 0.5 * lb));
            let (nx, ny) = (-dir.sin(), dir.cos());
            let p = [
                top[0] + s * dir.cos() + rb * a.cos() * nx,
                top[1] + s * dir.sin() + rb * a.cos() * ny,
                top[2] + rb * a.sin(),
            ];
            push(&mut rng, p, STEM, &mut scene);
        }
        // Fruits hanging below the junction on short stalks.
        for _ in 0..2 + (rng.u64() % 3) as usize {
            let rf = rng.range(0.015, 0.02);
            let a = rng.range(0.0, std::f32::consts::TAU);
            let c = [
                junction[0] + 0.025 * a.cos(),
                junction[1] + 0.025 * a.sin(),
                junction[2] - rf - rng.range(0.005, 0.02),
            ];
            for _ in 0..area_samples(4.0 * std::f32::consts::PI * rf * rf) {
                let z = rng.range(-1.0, 1.0);
                let phi = rng.range(0.0, std::f32::consts::TAU);
                let rho = (1.0 - z * z).max(0.0).sqrt();
                push(
                    &mut rng,
                    [c[0] + rf * rho * phi.cos(), c[1] + rf * rho * phi.sin(), c[2] + rf * z],
                    FRUIT,
                    &mut scene,
                );
            }
        }
        // Leaves: flat ellipses 8 × 3 cm, tilted, near the branch.
        for _ in 0..config.leaves_per_cluster {
            let s = rng.range(-0.15, 0.15);
            let c = [top[0] + s * dir.cos(), top[1] + s * dir.sin(), top[2] + rng.range(-0.02, 0.06)];
            let (yaw, tilt) = (rng.range(0.0, std::f32::consts::TAU), rng.range(-0.6, 0.6));
            let (a_len, b_len) = (0.04, 0.015);
            for _ in 0..area_samples(std::f32::consts::PI * a_len * b_len) {
                let (u, v) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
                if u * u + v * v > 1.0 {
                    continue;
                }
                let (lu, lv) = (u * a_len, v * b_len);
                let p = [
                    c[0] + lu * yaw.cos() - lv * yaw.sin() * tilt.cos(),
                    c[1] + lu * yaw.sin() + lv * yaw.cos() * tilt.cos(),
                    c[2] + lv * tilt.sin(),
                ];
                push(&mut rng, p, LEAF, &mut scene);
            }
        }
    }
    Ok(scene)
}
