//! PointNet++'s layers (Qi et al., NeurIPS 2017), as VoteNet uses them: farthest-point sampling, ball query and
//! 3-nearest-neighbour interpolation on the host (they choose rows, with no gradient), and the shared MLPs,
//! grouping and pooling as candle ops, so that gradients reach both features and coordinates (votes are
//! grouped by their predicted positions).
//!
//! A batch of scenes is one tensor of rows with the scenes' rows consecutive ([`PointSet::offsets`]); sampling and
//! neighbourhoods stay within a scene, the norms see the whole batch.

use candle_core::{Tensor, Var};

use crate::error::LearnedError;
use crate::fcaf3d::boxes::distance2;
use crate::sparse::SparseBatchNorm;
use crate::tensors::{kaiming_var, tensor_err};

/// Farthest-point sampling (the CUDA kernel's rule): the first point, then repeatedly the point farthest from
/// those chosen (ties: the lower index); `m` indices into `points`. With fewer than `m` points every point is
/// taken and the rest repeat the sequence from its start.
#[must_use]
pub fn farthest_point_sample(points: &[[f32; 3]], m: usize) -> Vec<u32> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    let mut chosen = Vec::with_capacity(m);
    let mut dist = vec![f32::INFINITY; n];
    let mut last = 0usize;
    for _ in 0..m.min(n) {
        chosen.push(last as u32);
        let mut best = (f32::NEG_INFINITY, 0usize);
        for (i, p) in points.iter().enumerate() {
            let d = distance2(*p, points[last]).min(dist[i]);
            dist[i] = d;
            if d > best.0 {
                best = (d, i);
            }
        }
        last = best.1;
    }
    for k in n..m {
        chosen.push(chosen[k % n]);
    }
    chosen
}

/// Ball query (the CUDA kernel's rule): per centroid the first `k` points (in index order) strictly within
/// `radius_m`, the rest of its `k` slots filled with the first one found (a centroid that is a point always
/// finds itself; one that finds none gets point 0). `centroids.len() · k` indices into `points`.
#[must_use]
pub fn ball_query(points: &[[f32; 3]], centroids: &[[f32; 3]], radius_m: f32, k: usize) -> Vec<u32> {
    let r2 = radius_m * radius_m;
    let mut out = Vec::with_capacity(centroids.len() * k);
    for c in centroids {
        let start = out.len();
        for (i, p) in points.iter().enumerate() {
            if distance2(*p, *c) < r2 {
                out.push(i as u32);
                if out.len() - start == k {
                    break;
                }
            }
        }
        let first = out.get(start).copied().unwrap_or(0);
        out.resize(start + k, first);
    }
    out
}

/// The three nearest `known` points of each `unknown` point and their interpolation weights
/// `(1 / (d + 1e-8)) / Σ` (PointNet++'s feature propagation, d the Euclidean distance): `3 · unknown.len()`
/// indices into `known` and as many weights. Needs at least one known point (fewer than three repeat the last).
#[must_use]
pub fn three_nn(unknown: &[[f32; 3]], known: &[[f32; 3]]) -> (Vec<u32>, Vec<f32>) {
    let mut idx = Vec::with_capacity(3 * unknown.len());
    let mut w = Vec::with_capacity(3 * unknown.len());
    for u in unknown {
        let mut best = [(f32::INFINITY, 0u32); 3];
        for (i, p) in known.iter().enumerate() {
            let d = distance2(*u, *p);
            if d < best[2].0 {
                best[2] = (d, i as u32);
                best.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            }
        }
        for k in 1..3 {
            if !best[k].0.is_finite() {
                best[k] = best[k - 1];
            }
        }
        let recip = best.map(|(d, _)| 1.0 / (d.sqrt() + 1e-8));
        let sum: f32 = recip.iter().sum();
        for (k, (_, i)) in best.iter().enumerate() {
            idx.push(*i);
            w.push(recip[k] / sum);
        }
    }
    (idx, w)
}

/// Variables and norms with their names.
pub type NamedParts<'a> = (Vec<(String, &'a Var)>, Vec<(String, &'a SparseBatchNorm)>);

/// A shared MLP: per layer a 1×1 convolution without bias (a matrix on every row), batch norm over the rows and
/// ReLU (mmdetection3d's `ConvModule` with BN).
#[derive(Debug)]
pub struct SharedMlp {
    /// Per layer the weight `(c_in, c_out)` and its norm.
    pub layers: Vec<(Var, SparseBatchNorm)>,
}

impl SharedMlp {
    /// Layers `c_in → widths[0] → …`, Kaiming-normal from `seed`.
    pub fn new(c_in: usize, widths: &[usize], seed: u64) -> Result<Self, LearnedError> {
        let mut layers = Vec::with_capacity(widths.len());
        let mut c = c_in;
        for (k, &w) in widths.iter().enumerate() {
            let weight = kaiming_var(1, c, w, seed + k as u64)?;
            let weight = Var::from_tensor(&weight.as_tensor().reshape((c, w)).map_err(tensor_err("SharedMlp::new"))?)
                .map_err(tensor_err("SharedMlp::new"))?;
            layers.push((weight, SparseBatchNorm::new(w)?));
            c = w;
        }
        Ok(Self { layers })
    }

    /// `x (rows, c_in)` through every layer; `train` selects batch statistics.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor, LearnedError> {
        let t = tensor_err("SharedMlp::forward");
        let mut x = x.clone();
        for (w, bn) in &self.layers {
            x = bn.forward(&x.matmul(w.as_tensor()).map_err(&t)?, train)?.relu().map_err(&t)?;
        }
        Ok(x)
    }

    /// Output width.
    #[must_use]
    pub fn out_channels(&self) -> usize {
        self.layers.last().map_or(0, |(w, _)| w.dims()[1])
    }

    /// Variables and norms with names under `prefix`.
    pub fn named(&self, prefix: &str) -> NamedParts<'_> {
        let mut vars = Vec::new();
        let mut norms = Vec::new();
        for (k, (w, bn)) in self.layers.iter().enumerate() {
            vars.push((format!("{prefix}.{k}.weight"), w));
            vars.push((format!("{prefix}.{k}.bn.gamma"), &bn.gamma));
            vars.push((format!("{prefix}.{k}.bn.beta"), &bn.beta));
            norms.push((format!("{prefix}.{k}.bn"), bn));
        }
        (vars, norms)
    }
}

/// The points of one layer for a batch: positions (a tensor, for gradients, and a host copy, for sampling),
/// optional features, and where each scene's rows start.
#[derive(Clone, Debug)]
pub struct PointSet {
    /// Positions, `(n, 3)`, metres.
    pub xyz: Tensor,
    /// The same positions on the host.
    pub host: Vec<[f32; 3]>,
    /// Features, `(n, c)`; `None` for the bare input.
    pub features: Option<Tensor>,
    /// Scene `b`'s rows are `offsets[b]..offsets[b + 1]`.
    pub offsets: Vec<usize>,
}

impl PointSet {
    /// Scene `b`'s host positions.
    #[must_use]
    pub fn scene(&self, b: usize) -> &[[f32; 3]] {
        &self.host[self.offsets[b]..self.offsets[b + 1]]
    }

    /// Scenes in the batch.
    #[must_use]
    pub fn batch_size(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

/// A set-abstraction layer (`PointSAModule`, max pooling, `use_xyz`, `normalize_xyz`): around each of its
/// centroids, the ball query's neighbours, their positions relative to the centroid divided by the radius
/// joined to their features, the shared MLP, and the maximum over the neighbours.
#[derive(Debug)]
pub struct SetAbstraction {
    /// Ball-query radius, metres.
    pub radius_m: f32,
    /// Neighbours per centroid.
    pub samples: usize,
    /// The shared MLP.
    pub mlp: SharedMlp,
}

impl SetAbstraction {
    /// The layer on `input` around the centroids `centroids[b]` (indices into scene `b`'s rows); returns the
    /// centroids as a new point set with the pooled features.
    pub fn forward(&self, input: &PointSet, centroids: &[Vec<u32>], train: bool) -> Result<PointSet, LearnedError> {
        const OP: &str = "SetAbstraction::forward";
        let t = tensor_err(OP);
        let dev = candle_core::Device::Cpu;
        let (mut centre_rows, mut group_rows, mut offsets) = (Vec::new(), Vec::new(), vec![0usize]);
        for (b, idx) in centroids.iter().enumerate() {
            let pts = input.scene(b);
            let o = input.offsets[b] as u32;
            let cs: Vec<[f32; 3]> = idx.iter().map(|&i| pts[i as usize]).collect();
            centre_rows.extend(idx.iter().map(|&i| i + o));
            group_rows.extend(ball_query(pts, &cs, self.radius_m, self.samples).into_iter().map(|i| i + o));
            offsets.push(centre_rows.len());
        }
        let m = centre_rows.len();
        let k = self.samples;
        let centre_idx = Tensor::from_vec(centre_rows.clone(), m, &dev).map_err(&t)?;
        let group_idx = Tensor::from_vec(group_rows, m * k, &dev).map_err(&t)?;
        let repeat: Vec<u32> = (0..m as u32).flat_map(|r| std::iter::repeat_n(r, k)).collect();
        let repeat = Tensor::from_vec(repeat, m * k, &dev).map_err(&t)?;
        let new_xyz = input.xyz.index_select(&centre_idx, 0).map_err(&t)?;
        let rel = (input.xyz.index_select(&group_idx, 0).map_err(&t)?
            - new_xyz.index_select(&repeat, 0).map_err(&t)?)
        .and_then(|d| d.affine(1.0 / f64::from(self.radius_m), 0.0))
        .map_err(&t)?;
        let grouped = match &input.features {
            Some(f) => Tensor::cat(&[&rel, &f.index_select(&group_idx, 0).map_err(&t)?], 1).map_err(&t)?,
            None => rel,
        };
        let h = self.mlp.forward(&grouped, train)?;
        let c = self.mlp.out_channels();
        let pooled = h.reshape((m, k, c)).and_then(|x| x.max(1)).map_err(&t)?;
        Ok(PointSet {
            xyz: new_xyz,
            host: centre_rows.iter().map(|&r| input.host[r as usize]).collect(),
            features: Some(pooled),
            offsets,
        })
    }
}

/// A feature-propagation layer (`PointFPModule`): the coarser set's features interpolated onto the finer set's
/// points from their three nearest coarser points, joined to the finer set's own features, and the shared MLP.
#[derive(Debug)]
pub struct FeaturePropagation {
    /// The shared MLP.
    pub mlp: SharedMlp,
}

impl FeaturePropagation {
    /// Features for `fine`'s points from `coarse`; returns `fine` with them.
    pub fn forward(&self, fine: &PointSet, coarse: &PointSet, train: bool) -> Result<PointSet, LearnedError> {
        const OP: &str = "FeaturePropagation::forward";
        let t = tensor_err(OP);
        let dev = candle_core::Device::Cpu;
        let coarse_f = coarse
            .features
            .as_ref()
            .ok_or(LearnedError::Sparse { operation: OP, reason: "the coarser set has no features".into() })?;
        let (mut idx, mut w) = (Vec::new(), Vec::new());
        for b in 0..fine.batch_size() {
            let (i, wb) = three_nn(fine.scene(b), coarse.scene(b));
            let o = coarse.offsets[b] as u32;
            idx.extend(i.into_iter().map(|i| i + o));
            w.extend(wb);
        }
        let n = fine.host.len();
        let c = coarse_f.dims()[1];
        let idx = Tensor::from_vec(idx, 3 * n, &dev).map_err(&t)?;
        let w = Tensor::from_vec(w, (3 * n, 1), &dev).map_err(&t)?;
        let interp = coarse_f
            .index_select(&idx, 0)
            .and_then(|x| x.broadcast_mul(&w))
            .and_then(|x| x.reshape((n, 3, c))?.sum(1))
            .map_err(&t)?;
        let joined = match &fine.features {
            Some(f) => Tensor::cat(&[&interp, f], 1).map_err(&t)?,
            None => interp,
        };
        Ok(PointSet { features: Some(self.mlp.forward(&joined, train)?), ..fine.clone() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn votenet_sampling_and_neighbourhoods_follow_the_kernels_rules() {
        let pts: Vec<[f32; 3]> = (0..10).map(|i| [i as f32 * 0.125, 0.0, 0.0]).collect();
        // First the point 0, then the farthest (9), then the one farthest from both (4: ties go low).
        assert_eq!(farthest_point_sample(&pts, 3), vec![0, 9, 4]);
        assert_eq!(farthest_point_sample(&pts[..2], 4), vec![0, 1, 0, 1]);
        // Within 0.15 m of point 2 (0.25 m): 1, 2, 3, padded with the first.
        assert_eq!(ball_query(&pts, &[pts[2]], 0.15, 5), vec![1, 2, 3, 1, 1]);
        let (idx, w) = three_nn(&[[0.3125, 0.0, 0.0]], &pts);
        assert_eq!(idx[..2].iter().copied().collect::<std::collections::BTreeSet<u32>>(), [2, 3].into());
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5 && (w[0] - w[1]).abs() < 1e-4);
    }
}
