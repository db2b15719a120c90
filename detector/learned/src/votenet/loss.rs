//! VoteNet's losses (mmdetection3d's `VoteHead.loss` with its ScanNet weights), for axis-aligned boxes of one
//! class and one size: the vote loss (L1 from each seed inside a box to the nearest of up to three of the boxes
//! holding it, ×10), objectness (cross-entropy with class weights 0.2 / 0.8 over the proposals not ignored, ×5),
//! the centre loss (Chamfer, squared distances, both directions ×10) and the size-residual loss (smooth L1 on the
//! positives, ×10/3). There are no heading, size-class or semantic terms: nothing to classify. Distances are in
//! metres, or in room units with [`VoteNetConfig::room_unit_losses`].

use candle_core::{Device, Tensor};

use super::config::{VoteNetConfig, ROOM_TO_CLUSTER};
use super::model::VoteNetOutput;
use crate::error::LearnedError;
use crate::fcaf3d::boxes::distance2;
use crate::fcaf3d::Aabb;
use crate::tensors::tensor_err;

/// Weight of the vote loss (`loss_dst_weight`).
pub const VOTE_WEIGHT: f64 = 10.0;
/// Weight of the objectness loss.
pub const OBJECTNESS_WEIGHT: f64 = 5.0;
/// Objectness class weights, background then object.
pub const OBJECTNESS_CLASS_WEIGHTS: [f32; 2] = [0.2, 0.8];
/// Weight of each direction of the centre loss.
pub const CENTER_WEIGHT: f64 = 10.0;
/// Weight of the size-residual loss.
pub const SIZE_WEIGHT: f64 = 10.0 / 3.0;
/// Boxes a seed votes for at most (`gt_per_seed`).
pub const GT_PER_SEED: usize = 3;

/// The losses of one batch.
#[derive(Clone, Debug)]
pub struct VoteNetLoss {
    /// The sum of the four, a scalar tensor.
    pub total: Tensor,
    /// Vote loss.
    pub vote: f32,
    /// Objectness loss.
    pub objectness: f32,
    /// Centre loss.
    pub center: f32,
    /// Size-residual loss.
    pub size: f32,
    /// Positive proposals.
    pub n_pos: usize,
}

/// The losses of `out` against `boxes[b]`, the boxes of scene `b`.
pub fn votenet_loss(
    out: &VoteNetOutput,
    boxes: &[Vec<Aabb>],
    config: &VoteNetConfig,
) -> Result<VoteNetLoss, LearnedError> {
    const OP: &str = "votenet_loss";
    let t = tensor_err(OP);
    let dev = Device::Cpu;
    let batch = out.seeds.batch_size();
    if boxes.len() != batch {
        return Err(LearnedError::Sparse {
            operation: OP,
            reason: format!("{} box lists for {batch} scenes", boxes.len()),
        });
    }
    let v = |x: &Tensor| x.to_scalar::<f32>().map_err(&t);
    let unit_m = if config.room_unit_losses { f64::from(ROOM_TO_CLUSTER) } else { 1.0 };
    // Vote loss.
    let (mut rows, mut targets) = (Vec::new(), Vec::new());
    for (b, scene_boxes) in boxes.iter().enumerate() {
        for (i, p) in out.seeds.scene(b).iter().enumerate() {
            let holding: Vec<&Aabb> =
                scene_boxes.iter().filter(|x| x.contains_strictly(*p)).take(GT_PER_SEED).collect();
            if let Some(first) = holding.first() {
                rows.push((out.seeds.offsets[b] + i) as u32);
                for k in 0..GT_PER_SEED {
                    targets.extend_from_slice(&holding.get(k).unwrap_or(first).center_m);
                }
            }
        }
    }
    let zero = Tensor::new(0f32, &dev).map_err(&t)?;
    let vote = if rows.is_empty() {
        zero.clone()
    } else {
        let n = rows.len();
        let idx = Tensor::from_vec(rows, n, &dev).map_err(&t)?;
        let tg = Tensor::from_vec(targets, (n, GT_PER_SEED, 3), &dev).map_err(&t)?;
        out.vote_xyz
            .index_select(&idx, 0)
            .and_then(|x| x.reshape((n, 1, 3)))
            .and_then(|x| x.broadcast_sub(&tg)?.abs()?.sum(2)?.min(1)?.sum_all())
            .and_then(|x| x.affine(VOTE_WEIGHT / n as f64 / unit_m, 0.0))
            .map_err(&t)?
    };
    // Proposal targets: the nearest box centre of the proposal's aggregated position.
    let p = out.proposals.host.len();
    let (mut labels, mut weights, mut assigned) = (vec![0u32; p], vec![0f32; p], vec![None; p]);
    for (b, scene_boxes) in boxes.iter().enumerate() {
        for (i, q) in out.proposals.scene(b).iter().enumerate() {
            let r = out.proposals.offsets[b] + i;
            let nearest = scene_boxes
                .iter()
                .enumerate()
                .map(|(j, x)| (j, distance2(x.center_m, *q).sqrt()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let d = nearest.map_or(f32::INFINITY, |(_, d)| d);
            if d < config.pos_distance_m {
                labels[r] = 1;
                assigned[r] = nearest.map(|(j, _)| (b, j));
            }
            if d < config.pos_distance_m || d > config.neg_distance_m {
                weights[r] = 1.0;
            }
        }
    }
    let n_pos = labels.iter().filter(|&&l| l == 1).count();
    let n_mask: f32 = weights.iter().sum();
    let w: Vec<f32> =
        weights.iter().zip(&labels).map(|(m, &l)| m / (n_mask + 1e-6) * OBJECTNESS_CLASS_WEIGHTS[l as usize]).collect();
    let one_hot: Vec<f32> = labels.iter().flat_map(|&l| if l == 1 { [0.0, 1.0] } else { [1.0, 0.0] }).collect();
    let objectness = (|| -> candle_core::Result<Tensor> {
        let x = &out.objectness;
        let m = x.detach().max_keepdim(1)?;
        let z = x.broadcast_sub(&m)?;
        let log_p = z.broadcast_sub(&z.exp()?.sum_keepdim(1)?.log()?)?;
        let ce = log_p.mul(&Tensor::from_vec(one_hot, (p, 2), &dev)?)?.sum(1)?.neg()?;
        ce.mul(&Tensor::from_vec(w, p, &dev)?)?.sum_all()?.affine(OBJECTNESS_WEIGHT, 0.0)
    })()
    .map_err(&t)?;
    // Centre loss: Chamfer between the predicted centres and the box centres, per scene.
    let n_gt: usize = boxes.iter().map(Vec::len).sum();
    let mut center = zero.clone();
    for (b, scene_boxes) in boxes.iter().enumerate() {
        if scene_boxes.is_empty() {
            continue;
        }
        let (lo, hi) = (out.proposals.offsets[b], out.proposals.offsets[b + 1]);
        let g = scene_boxes.len();
        let gt = Tensor::from_vec(scene_boxes.iter().flat_map(|x| x.center_m).collect::<Vec<f32>>(), (1, g, 3), &dev)
            .map_err(&t)?;
        let pos: Vec<f32> = labels[lo..hi].iter().map(|&l| l as f32 / (n_pos as f32 + 1e-6)).collect();
        let part = (|| -> candle_core::Result<Tensor> {
            let c = out.centers.narrow(0, lo, hi - lo)?.reshape((hi - lo, 1, 3))?;
            let d2 = c.broadcast_sub(&gt)?.sqr()?.sum(2)?; // (proposals, boxes)
            let src = d2.min(1)?.mul(&Tensor::from_vec(pos, hi - lo, &dev)?)?.sum_all()?;
            let dst = d2.min(0)?.sum_all()?.affine(1.0 / (n_gt as f64 + 1e-6), 0.0)?;
            (src + dst)?.affine(CENTER_WEIGHT / (unit_m * unit_m), 0.0)
        })()
        .map_err(&t)?;
        center = (center + part).map_err(&t)?;
    }
    // Size residuals of the positives: target (size − template) / template, smooth L1 (β 1).
    let template = config.train_box();
    let mut size_t = vec![0f32; 3 * p];
    for (r, a) in assigned.iter().enumerate() {
        if let Some((b, j)) = a {
            let s = boxes[*b][*j].size_m;
            for k in 0..3 {
                size_t[3 * r + k] = (s[k] - template[k]) / template[k];
            }
        }
    }
    let pos_w: Vec<f32> = labels.iter().map(|&l| l as f32 / (n_pos as f32 + 1e-6)).collect();
    let size = (|| -> candle_core::Result<Tensor> {
        let d = (&out.size_residuals - Tensor::from_vec(size_t, (p, 3), &dev)?)?.abs()?;
        // smooth L1: 0.5 d² where d < 1, d − 0.5 beyond.
        let small = d.lt(1.0)?.to_dtype(candle_core::DType::F32)?;
        let quad = d.sqr()?.affine(0.5, 0.0)?;
        let lin = d.affine(1.0, -0.5)?;
        let l = ((quad.mul(&small)? + lin.mul(&small.affine(-1.0, 1.0)?)?)?).sum(1)?;
        l.mul(&Tensor::from_vec(pos_w, p, &dev)?)?.sum_all()?.affine(SIZE_WEIGHT, 0.0)
    })()
    .map_err(&t)?;
    let total = (|| (vote.clone() + &objectness)? + &center)().and_then(|x| x + &size).map_err(&t)?;
    Ok(VoteNetLoss { vote: v(&vote)?, objectness: v(&objectness)?, center: v(&center)?, size: v(&size)?, total, n_pos })
}
