//! The whole Fcaf3d-lychee network and the voxelisation of its input.

use std::sync::Arc;

use candle_core::{Device, Tensor, Var};

use super::backbone::Backbone;
use super::config::Fcaf3dConfig;
use super::neck_head::{LevelOutput, NeckHead};
use crate::error::LearnedError;
use crate::sparse::{CoordinateManager, SparseCoords, SparseTensor};
use crate::tensors::tensor_err;

/// Fcaf3d-lychee: [`Backbone`] + [`NeckHead`].
///
/// ```
/// use learned::fcaf3d::{voxelize, Fcaf3d, Fcaf3dConfig};
/// use learned::sparse::CoordinateManager;
///
/// let config = Fcaf3dConfig { channels: [8, 8, 8, 8], stem_channels: 8, head_channels: 8, ..Fcaf3dConfig::cpu() };
/// let model = Fcaf3d::new(config)?;
/// let points: Vec<(u32, [f32; 3])> = (0..200).map(|i| (0, [0.3 * (i as f32 * 0.7).sin(), 0.005 * i as f32, 0.2])).collect();
/// let xs = voxelize(&points, &vec![[200, 30, 40]; points.len()], 0.01)?;
/// let levels = model.forward(&xs, &CoordinateManager::new(), false)?;
/// assert_eq!(levels[0].stride, 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct Fcaf3d {
    /// The configuration it was built from.
    pub config: Fcaf3dConfig,
    /// The backbone.
    pub backbone: Backbone,
    /// The neck and shared head.
    pub neck_head: NeckHead,
}

impl Fcaf3d {
    /// A freshly initialised network (seeded Kaiming-normal convs, FCAF3D's head init).
    pub fn new(config: Fcaf3dConfig) -> Result<Self, LearnedError> {
        config.validate()?;
        Ok(Self { backbone: Backbone::new(&config)?, neck_head: NeckHead::new(&config)?, config })
    }

    /// Runs the network on `xs (n, in_channels)` (stride 1, e.g. from [`voxelize`]); returns the head's
    /// outputs per level, finest first. `train` selects batch statistics in the norms (and updates the
    /// running ones); `cm` caches kernel maps for this pass (one per scene batch).
    pub fn forward(
        &self,
        xs: &SparseTensor,
        cm: &CoordinateManager,
        train: bool,
    ) -> Result<Vec<LevelOutput>, LearnedError> {
        if xs.channels() != self.config.in_channels {
            return Err(LearnedError::Sparse {
                operation: "Fcaf3d::forward",
                reason: format!("input has {} channels, the model {}", xs.channels(), self.config.in_channels),
            });
        }
        let levels = self.backbone.forward(xs, cm, train)?;
        self.neck_head.forward(&levels, cm, train)
    }

    /// Every trainable variable with its name, in a fixed order (backbone, then neck and head).
    pub fn named_vars(&self) -> Vec<(String, &Var)> {
        let mut v = self.backbone.named_vars();
        v.extend(self.neck_head.named_vars());
        v
    }

    /// Every batch norm with its name (their running statistics are saved with the weights), in a fixed order.
    pub fn named_norms(&self) -> Vec<(String, &crate::sparse::SparseBatchNorm)> {
        let mut v = self.backbone.named_norms();
        v.extend(self.neck_head.named_norms());
        v
    }

    /// The trainable variables, in the order of [`Self::named_vars`] (for the optimiser).
    pub fn vars(&self) -> Vec<Var> {
        self.named_vars().into_iter().map(|(_, v)| v.clone()).collect()
    }

    /// Number of trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.named_vars().iter().map(|(_, v)| v.elem_count()).sum()
    }
}

/// Voxelises points `(batch, [x, y, z] metres)` with colours (`colors[i]` for point `i`) at `voxel_m`: one
/// point per voxel (the first), features RGB / 255, `(n_voxels, 3)` at stride 1 (FCAF3D's input).
pub fn voxelize(points: &[(u32, [f32; 3])], colors: &[[u8; 3]], voxel_m: f32) -> Result<SparseTensor, LearnedError> {
    Ok(voxelize_kept(points, colors, voxel_m)?.0)
}

/// [`voxelize`], also returning per voxel the index of the point it kept (to carry per-point labels).
pub fn voxelize_kept(
    points: &[(u32, [f32; 3])],
    colors: &[[u8; 3]],
    voxel_m: f32,
) -> Result<(SparseTensor, Vec<usize>), LearnedError> {
    if colors.len() != points.len() {
        return Err(LearnedError::Sparse {
            operation: "voxelize",
            reason: format!("{} colours for {} points", colors.len(), points.len()),
        });
    }
    let (coords, kept) = SparseCoords::from_points(points, voxel_m)?;
    let feats: Vec<f32> = kept.iter().flat_map(|&i| colors[i].map(|c| f32::from(c) / 255.0)).collect();
    let features = Tensor::from_vec(feats, (kept.len(), 3), &Device::Cpu).map_err(tensor_err("voxelize"))?;
    Ok((SparseTensor::new(features, Arc::new(coords))?, kept))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fcaf3d::loss::fcaf3d_loss;
    use crate::fcaf3d::scene::{synthetic_scene, SceneConfig};
    use std::time::Instant;

    /// A ~40k-voxel input: the Open3D benchmark's `cloud300k.ply` (39,128 voxels at 1 cm; `LYCHEE_SIM_BENCH_DATA`) when present, else a
    /// synthetic scene of similar size.
    fn bench_input() -> (SparseTensor, &'static str) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/bench/data/cloud300k.ply");
        if std::path::Path::new(path).exists() {
            let cloud = detector::read_ply(std::path::Path::new(path)).expect("ply");
            let pts: Vec<(u32, [f32; 3])> = cloud.positions.iter().map(|p| (0, [p.x, p.y, p.z])).collect();
            (voxelize(&pts, &cloud.colors, 0.01).expect("voxels"), "cloud300k.ply")
        } else {
            let s = synthetic_scene(
                &SceneConfig { n_clusters: 40, extent_m: 1.5, leaves_per_cluster: 10, ..SceneConfig::default() },
                1,
            )
            .expect("scene");
            let pts: Vec<(u32, [f32; 3])> = s.points.iter().map(|p| (0, *p)).collect();
            (voxelize(&pts, &s.colors, 0.01).expect("voxels"), "synthetic")
        }
    }

    fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
        f();
        let mut v: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    /// Parameter counts and CPU timings (not a timed assert): `cargo test --release -p detector
    /// fcaf3d_bench -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn fcaf3d_bench_cpu_preset() {
        for name in ["paper", "layer4-512", "cpu"] {
            let m = Fcaf3d::new(Fcaf3dConfig::preset(name).expect("preset")).expect("model");
            println!("params {name}: {}", m.num_parameters());
        }
        let (xs, source) = bench_input();
        println!("input {source}: {} voxels", xs.len());
        let prune_counts: Vec<usize> = std::env::var("FCAF3D_PRUNE")
            .ok()
            .map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect())
            .unwrap_or_else(|| vec![Fcaf3dConfig::cpu().prune_count]);
        for prune_count in prune_counts {
            let model = Fcaf3d::new(Fcaf3dConfig { prune_count, ..Fcaf3dConfig::cpu() }).expect("model");
            let levels = model.forward(&xs, &CoordinateManager::new(), false).expect("fwd");
            println!(
                "prune_count {prune_count}: level sizes {:?}",
                levels.iter().map(|l| (l.stride, l.coords.len())).collect::<Vec<_>>()
            );
            // Eval outputs on 1 and 2 threads, before any training pass changes the running statistics.
            let bits: Vec<Vec<u32>> = [1, 2]
                .iter()
                .map(|&threads| {
                    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
                    let out = pool.install(|| model.forward(&xs, &CoordinateManager::new(), false).expect("fwd"));
                    out.iter()
                        .flat_map(|l| l.cls_logits.flatten_all().and_then(|x| x.to_vec1::<f32>()).expect("v"))
                        .map(f32::to_bits)
                        .collect()
                })
                .collect();
            println!("  head logits bit-identical on 1 and 2 threads: {}", bits[0] == bits[1]);
            for threads in [1, 2] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
                pool.install(|| {
                    let fwd = median_ms(3, || {
                        let _ = model.forward(&xs, &CoordinateManager::new(), false).expect("fwd");
                    });
                    let boxes = vec![vec![crate::fcaf3d::Aabb { center_m: [0.0; 3], size_m: [0.02, 0.02, 0.04] }]];
                    let fb = median_ms(3, || {
                        let levels = model.forward(&xs, &CoordinateManager::new(), true).expect("fwd");
                        let t = crate::fcaf3d::assigner::assign_for(&model.config, &levels, &boxes).expect("assign");
                        let _ = fcaf3d_loss(&levels, &t).expect("loss").total.backward().expect("bwd");
                    });
                    let bb = median_ms(3, || {
                        let _ = model.backbone.forward(&xs, &CoordinateManager::new(), false).expect("fwd");
                    });
                    println!("  {threads} thread(s): forward (eval) {fwd:.0} ms (backbone {bb:.0} ms), forward+backward (train) {fb:.0} ms");
                });
            }
        }
    }
}
