//! FCAF3D's losses as candle ops (gradients flow to every head output): sigmoid focal loss over all
//! locations (Lin et al., ICCV 2017; γ 2, α 0.25) normalised by `max(n_pos, 1)`; centerness BCE on the
//! positives (mean); axis-aligned `1 − IoU` of the predicted and target boxes on the positives, weighted by the
//! centerness targets (normalised by their sum). For picking-point targets the regression loss is instead the
//! L1 distance of the predicted and target offsets in units of [`OFFSET_LOSS_UNIT_M`], weighted the same way;
//! with segmentation labels, the auxiliary segmentation's mean cross-entropy over the labelled rows, times
//! [`SEG_LOSS_WEIGHT`], is added.

use candle_core::{Device, Tensor};

use super::assigner::LevelTargets;
use super::neck_head::{LevelOutput, Regression};
use crate::error::LearnedError;
use crate::tensors::{sigmoid, tensor_err};

/// Focal-loss exponent γ (FCAF3D: 2).
pub const FOCAL_GAMMA: f64 = 2.0;
/// Focal-loss weight α of the positives (FCAF3D: 0.25).
pub const FOCAL_ALPHA: f64 = 0.25;

/// Unit of the offset regression's L1 loss, metres: 1 cm, so that a typical error weighs about as much as
/// the focal loss does.
pub const OFFSET_LOSS_UNIT_M: f64 = 0.01;

/// Weight of the auxiliary segmentation's cross-entropy in the total loss.
pub const SEG_LOSS_WEIGHT: f64 = 0.5;

/// The total loss and its parts.
#[derive(Clone, Debug)]
pub struct LossParts {
    /// `focal + centerness + bbox`, a scalar tensor (call `backward` on it).
    pub total: Tensor,
    /// Focal loss value.
    pub focal: f32,
    /// Centerness BCE value (0 without positives).
    pub centerness: f32,
    /// Regression loss value: `1 − IoU` for boxes, offset L1 for picking points (0 without positives).
    pub bbox: f32,
    /// Segmentation cross-entropy, before its weight (0 without segmentation labels).
    pub seg: f32,
    /// Number of positive locations.
    pub n_pos: usize,
}

/// `max(x, 0) − x·t + log(1 + e^{−|x|})`: binary cross-entropy with logits, element-wise.
fn bce_with_logits(x: &Tensor, t: &Tensor) -> candle_core::Result<Tensor> {
    let soft = x.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    (x.relu()? - x.mul(t)?)? + soft
}

/// The losses of one batch: head outputs and targets per level (same order and rows).
pub fn fcaf3d_loss(levels: &[LevelOutput], targets: &[LevelTargets]) -> Result<LossParts, LearnedError> {
    const OP: &str = "fcaf3d_loss";
    let t = tensor_err(OP);
    if levels.len() != targets.len() || levels.iter().zip(targets).any(|(l, tg)| l.coords.len() != tg.box_index.len()) {
        return Err(LearnedError::Sparse { operation: OP, reason: "targets do not match the head levels".into() });
    }
    let cat =
        |f: &dyn Fn(&LevelOutput) -> &Tensor| Tensor::cat(&levels.iter().map(f).collect::<Vec<_>>(), 0).map_err(&t);
    let cls = cat(&|l| &l.cls_logits)?.flatten_all().map_err(&t)?;
    let dist = cat(&|l| l.regression.tensor())?;
    let kind = |l: &LevelOutput| std::mem::discriminant(&l.regression);
    if levels.iter().any(|l| kind(l) != kind(&levels[0])) {
        return Err(LearnedError::Sparse { operation: OP, reason: "levels mix regression kinds".into() });
    }
    let points = levels.first().is_some_and(|l| matches!(l.regression, Regression::Offsets(_)));
    let center_size = levels.first().is_some_and(|l| matches!(l.regression, Regression::CenterSize(_)));
    let n: usize = targets.iter().map(|tg| tg.box_index.len()).sum();
    let mut labels = Vec::with_capacity(n);
    let (mut pos, mut ctr_t, mut face_t) = (Vec::new(), Vec::new(), Vec::new());
    for tg in targets {
        let rows: Vec<&[f32]> = if points {
            tg.offset_targets_m.iter().map(|r| &r[..]).collect()
        } else if center_size {
            tg.center_size_targets_m.iter().map(|r| &r[..]).collect()
        } else {
            tg.face_targets_m.iter().map(|r| &r[..]).collect()
        };
        if rows.len() != tg.box_index.len() {
            return Err(LearnedError::Sparse {
                operation: OP,
                reason: "the targets are not of the head's regression kind".into(),
            });
        }
        for (r, b) in tg.box_index.iter().enumerate() {
            if b.is_some() {
                pos.push(labels.len() as u32);
                ctr_t.push(tg.center_targets[r]);
                face_t.extend_from_slice(rows[r]);
            }
            labels.push(if b.is_some() { 1f32 } else { 0.0 });
        }
    }
    let seg = seg_loss(levels, targets)?;
    let n_pos = pos.len();
    let dev = Device::Cpu;
    // Focal loss.
    let lab = Tensor::from_vec(labels, n, &dev).map_err(&t)?;
    let p = sigmoid(&cls).map_err(&t)?;
    let one_minus_pt = (p.mul(&lab.affine(-1.0, 1.0).map_err(&t)?).map_err(&t)?
        + p.affine(-1.0, 1.0).and_then(|q| q.mul(&lab)).map_err(&t)?)
    .map_err(&t)?;
    let alpha_t = lab.affine(2.0 * FOCAL_ALPHA - 1.0, 1.0 - FOCAL_ALPHA).map_err(&t)?;
    let focal = bce_with_logits(&cls, &lab)
        .and_then(|ce| ce.mul(&alpha_t)?.mul(&one_minus_pt.powf(FOCAL_GAMMA)?))
        .and_then(|l| l.sum_all()?.affine(1.0 / n_pos.max(1) as f64, 0.0))
        .map_err(&t)?;
    let focal_v = focal.to_scalar::<f32>().map_err(&t)?;
    // The classification terms of the total: focal plus the weighted segmentation, added once here.
    let (classification, seg_v) = match &seg {
        Some(s) => {
            ((&focal + s.affine(SEG_LOSS_WEIGHT, 0.0).map_err(&t)?).map_err(&t)?, s.to_scalar::<f32>().map_err(&t)?)
        }
        None => (focal, 0.0),
    };
    if n_pos == 0 {
        return Ok(LossParts { total: classification, focal: focal_v, centerness: 0.0, bbox: 0.0, seg: seg_v, n_pos });
    }
    let idx = Tensor::from_vec(pos, n_pos, &dev).map_err(&t)?;
    let pd = dist.index_select(&idx, 0).map_err(&t)?;
    let v = |x: &Tensor| x.to_scalar::<f32>().map_err(&t);
    if center_size {
        // TR3D: no centerness; the mean DIoU loss over the positives.
        let td = Tensor::from_vec(face_t, (n_pos, 6), &dev).map_err(&t)?;
        let diou = diou_loss(&pd, &td).and_then(|l| l.mean_all()).map_err(&t)?;
        let total = (&classification + &diou).map_err(&t)?;
        return Ok(LossParts { focal: focal_v, centerness: 0.0, bbox: v(&diou)?, seg: seg_v, total, n_pos });
    }
    let Some(ctrs) = levels.iter().map(|l| l.centerness_logits.as_ref()).collect::<Option<Vec<_>>>() else {
        return Err(LearnedError::Sparse { operation: OP, reason: "a box or point head without centerness".into() });
    };
    let ctr = Tensor::cat(&ctrs, 0).and_then(|c| c.flatten_all()).map_err(&t)?;
    // Centerness BCE on the positives.
    let ctr_targets = Tensor::from_vec(ctr_t.clone(), n_pos, &dev).map_err(&t)?;
    let ctr_loss = ctr.index_select(&idx, 0).and_then(|c| bce_with_logits(&c, &ctr_targets)?.mean_all()).map_err(&t)?;
    let weight_sum: f32 = ctr_t.iter().sum();
    let weighted_mean = |per_row: Tensor| -> candle_core::Result<Tensor> {
        per_row.mul(&ctr_targets)?.sum_all()?.affine(1.0 / f64::from(weight_sum.max(1e-6)), 0.0)
    };
    if points {
        // Offset L1, weighted by the Gaussian centerness targets.
        let td = Tensor::from_vec(face_t, (n_pos, 3), &dev).map_err(&t)?;
        let l1 = (&pd - &td)
            .and_then(|d| d.abs()?.sum(1)?.affine(1.0 / OFFSET_LOSS_UNIT_M, 0.0))
            .and_then(weighted_mean)
            .map_err(&t)?;
        let total = ((&classification + &ctr_loss).and_then(|s| s + &l1)).map_err(&t)?;
        return Ok(LossParts { focal: focal_v, centerness: v(&ctr_loss)?, bbox: v(&l1)?, seg: seg_v, total, n_pos });
    }
    // 1 − IoU, weighted by the centerness targets.
    let td = Tensor::from_vec(face_t, (n_pos, 6), &dev).map_err(&t)?;
    let col = |x: &Tensor, k: usize| x.narrow(1, k, 1);
    let extent = |x: &Tensor, axis: usize| -> candle_core::Result<Tensor> { col(x, 2 * axis)? + col(x, 2 * axis + 1)? };
    let overlap = |axis: usize| -> candle_core::Result<Tensor> {
        col(&pd, 2 * axis)?.minimum(&col(&td, 2 * axis)?)?
            + col(&pd, 2 * axis + 1)?.minimum(&col(&td, 2 * axis + 1)?)?
    };
    let vol = |x: &Tensor| -> candle_core::Result<Tensor> { extent(x, 0)?.mul(&extent(x, 1)?)?.mul(&extent(x, 2)?) };
    let iou = (|| -> candle_core::Result<Tensor> {
        let inter = overlap(0)?.mul(&overlap(1)?)?.mul(&overlap(2)?)?;
        let union = ((vol(&pd)? + vol(&td)?)? - &inter)?;
        inter.div(&union)?.flatten_all()
    })()
    .map_err(&t)?;
    let bbox = iou.affine(-1.0, 1.0).and_then(weighted_mean).map_err(&t)?;
    let total = ((&classification + &ctr_loss).and_then(|s| s + &bbox)).map_err(&t)?;
    Ok(LossParts { focal: focal_v, centerness: v(&ctr_loss)?, bbox: v(&bbox)?, seg: seg_v, total, n_pos })
}

/// The axis-aligned DIoU loss per row (Zheng et al., AAAI 2020; TR3D's `TR3DAxisAlignedIoULoss`, mode
/// `diou`): `1 − IoU + ρ² / c²`, ρ the distance of the centres and c the diagonal of the smallest box holding
/// both. Boxes are `[cx, cy, cz, size_x, size_y, size_z]` rows (`(n, 6)`, any common origin), metres.
pub fn diou_loss(pred: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let col = |x: &Tensor, k: usize| x.narrow(1, k, 1);
    // Per axis: overlap, the two sizes, squared centre distance, squared enclosing extent.
    let axes = (0..3)
        .map(|a| {
            let (cp, sp, ct, st) = (col(pred, a)?, col(pred, a + 3)?, col(target, a)?, col(target, a + 3)?);
            let (lo_p, hi_p) = ((&cp - sp.affine(0.5, 0.0)?)?, (&cp + sp.affine(0.5, 0.0)?)?);
            let (lo_t, hi_t) = ((&ct - st.affine(0.5, 0.0)?)?, (&ct + st.affine(0.5, 0.0)?)?);
            let overlap = (hi_p.minimum(&hi_t)? - lo_p.maximum(&lo_t)?)?.relu()?;
            let enclosing = (hi_p.maximum(&hi_t)? - lo_p.minimum(&lo_t)?)?;
            Ok([overlap, sp, st, (&cp - &ct)?.sqr()?, enclosing.sqr()?])
        })
        .collect::<candle_core::Result<Vec<_>>>()?;
    let product = |k: usize| axes[0][k].mul(&axes[1][k])?.mul(&axes[2][k]);
    let sum = |k: usize| (&axes[0][k] + &axes[1][k])? + &axes[2][k];
    let inter = product(0)?;
    let union = ((product(1)? + product(2)?)? - &inter)?;
    let iou = inter.div(&union.affine(1.0, 1e-12)?)?;
    let penalty = sum(3)?.div(&sum(4)?.affine(1.0, 1e-12)?)?;
    (iou.affine(-1.0, 1.0)? + penalty)?.flatten_all()
}

/// The auxiliary segmentation's mean cross-entropy over the labelled rows of the levels that have both
/// segmentation logits and labels; `None` when no row is labelled.
fn seg_loss(levels: &[LevelOutput], targets: &[LevelTargets]) -> Result<Option<Tensor>, LearnedError> {
    let t = tensor_err("fcaf3d_loss (segmentation)");
    let mut parts = Vec::new();
    let mut count = 0usize;
    for (l, tg) in levels.iter().zip(targets) {
        let (Some(logits), false) = (&l.seg_logits, tg.seg_labels.is_empty()) else { continue };
        if tg.seg_labels.len() != l.coords.len() {
            return Err(LearnedError::Sparse {
                operation: "fcaf3d_loss",
                reason: "segmentation labels do not match the level".into(),
            });
        }
        let classes = logits.dims().get(1).copied().unwrap_or(0);
        let rows: Vec<u32> = (0..tg.seg_labels.len() as u32).filter(|&r| tg.seg_labels[r as usize] >= 0).collect();
        if rows.is_empty() {
            continue;
        }
        if rows.iter().any(|&r| tg.seg_labels[r as usize] as usize >= classes) {
            return Err(LearnedError::Sparse {
                operation: "fcaf3d_loss",
                reason: format!("a segmentation label ≥ {classes} classes"),
            });
        }
        let k = rows.len();
        let mut one_hot = vec![0f32; k * classes];
        for (i, &r) in rows.iter().enumerate() {
            one_hot[i * classes + tg.seg_labels[r as usize] as usize] = 1.0;
        }
        let idx = Tensor::from_vec(rows, k, &Device::Cpu).map_err(&t)?;
        let x = logits.index_select(&idx, 0).map_err(&t)?;
        let y = Tensor::from_vec(one_hot, (k, classes), &Device::Cpu).map_err(&t)?;
        // −Σ y · log_softmax(x), with the row maximum taken out for stability.
        let ce = (|| -> candle_core::Result<Tensor> {
            let m = x.detach().max_keepdim(1)?;
            let z = x.broadcast_sub(&m)?;
            let lse = z.exp()?.sum_keepdim(1)?.log()?;
            let log_p = z.broadcast_sub(&lse)?;
            log_p.mul(&y)?.sum_all()?.neg()
        })()
        .map_err(&t)?;
        parts.push(ce);
        count += k;
    }
    let mut parts = parts.into_iter();
    let Some(mut sum) = parts.next() else { return Ok(None) };
    for p in parts {
        sum = (sum + p).map_err(&t)?;
    }
    Ok(Some(sum.affine(1.0 / count as f64, 0.0).map_err(&t)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fcaf3d::assigner::assign_for;
    use crate::fcaf3d::optim::AdamW;
    use crate::fcaf3d::scene::{synthetic_scene, SceneConfig};
    use crate::fcaf3d::{Fcaf3d, Fcaf3dConfig};
    use crate::sparse::{CoordinateManager, SparseTensor};

    #[test]
    fn tr3d_diou_is_zero_on_equal_boxes_and_grows_with_the_centre_distance() {
        let t = |rows: &[[f32; 6]]| Tensor::from_vec(rows.concat(), (rows.len(), 6), &Device::Cpu).expect("tensor");
        let target = t(&[[0.0, 0.0, 0.0, 0.08, 0.08, 0.16]; 3]);
        let pred = t(&[
            [0.0, 0.0, 0.0, 0.08, 0.08, 0.16],
            [0.04, 0.0, 0.0, 0.08, 0.08, 0.16],
            [1.0, 0.0, 0.0, 0.08, 0.08, 0.16],
        ]);
        let l = diou_loss(&pred, &target).and_then(|x| x.to_vec1::<f32>()).expect("loss");
        assert!(l[0].abs() < 1e-5, "{l:?}");
        // Half overlap in x: IoU 1/3; centres 4 cm apart in an enclosing box 12 × 8 × 16 cm.
        let expect = 1.0 - 1.0 / 3.0 + 0.04f32.powi(2) / (0.12f32.powi(2) + 0.08f32.powi(2) + 0.16f32.powi(2));
        assert!((l[1] - expect).abs() < 1e-4, "{} vs {expect}", l[1]);
        assert!(l[2] > 1.8 && l[2] < 2.0, "disjoint and far: 1 + ρ²/c² → 2, got {}", l[2]);
    }

    /// A tiny network for `target` and one synthetic scene: its voxels, boxes, and per-voxel organ labels
    /// (fruit where red dominates, leaf elsewhere).
    fn tiny(target: crate::fcaf3d::Target) -> (Fcaf3d, SparseTensor, Vec<Vec<crate::fcaf3d::Aabb>>, Vec<i32>) {
        let config = Fcaf3dConfig {
            stem_channels: 8,
            channels: [8, 16, 16, 16],
            blocks: [1, 1, 1, 1],
            head_channels: 16,
            se_reduction: 4,
            prune_count: 2000,
            target,
            ..Fcaf3dConfig::cpu()
        };
        let config = match target {
            crate::fcaf3d::Target::NearestBox { level } => Fcaf3dConfig::tr3d(&config, level),
            _ => config,
        };
        let model = Fcaf3d::new(config).expect("model");
        let scene = synthetic_scene(
            &SceneConfig { n_clusters: 3, extent_m: 1.2, leaves_per_cluster: 2, ..SceneConfig::default() },
            3,
        )
        .expect("scene");
        let points: Vec<(u32, [f32; 3])> = scene.points.iter().map(|p| (0, *p)).collect();
        let (xs, kept) = crate::fcaf3d::voxelize_kept(&points, &scene.colors, 0.01).expect("voxels");
        let labels = kept.iter().map(|&i| if scene.colors[i][0] > scene.colors[i][1] { 5 } else { 6 }).collect();
        (model, xs, vec![scene.boxes], labels)
    }

    fn loss_of(model: &Fcaf3d, xs: &SparseTensor, boxes: &[Vec<crate::fcaf3d::Aabb>], labels: &[i32]) -> LossParts {
        let cm = CoordinateManager::new();
        let levels = model.forward(xs, &cm, true).expect("forward");
        let c = &model.config;
        let mut targets = assign_for(c, &levels, boxes).expect("assign");
        targets[0].seg_labels =
            crate::fcaf3d::assigner::seg_labels(&levels[0], xs.coords.coords(), labels, c.seg_classes);
        fcaf3d_loss(&levels, &targets).expect("loss")
    }

    #[test]
    fn fcaf3d_loss_gradients_are_finite_and_nonzero_for_every_parameter() {
        use crate::fcaf3d::Target;
        for target in [Target::picking_point(), Target::Box, Target::NearestBox { level: 0 }] {
            let (model, xs, boxes, labels) = tiny(target);
            let parts = loss_of(&model, &xs, &boxes, &labels);
            assert!(parts.n_pos >= boxes[0].len(), "{} positives", parts.n_pos);
            let tr3d = matches!(target, Target::NearestBox { .. });
            // TR3D has neither centerness nor the segmentation head.
            let parts_on = if tr3d {
                vec![parts.focal, parts.bbox]
            } else {
                vec![parts.focal, parts.centerness, parts.bbox, parts.seg]
            };
            for v in parts_on {
                assert!(v.is_finite() && v > 0.0, "{parts:?}");
            }
            let grads = parts.total.backward().expect("backward");
            // Box targets: the regression scale of a level without positives gets no gradient (only the IoU
            // loss reaches it), and picking-point boxes all sit on the finest level. Point targets have
            // positives on every level.
            let n_levels = model.neck_head.scales.len();
            let exempt: Vec<String> = match target {
                crate::fcaf3d::Target::Box => {
                    (1..n_levels).map(|k| format!("head.scale{}", k + model.neck_head.first_level)).collect()
                }
                crate::fcaf3d::Target::Point { .. } | crate::fcaf3d::Target::NearestBox { .. } => Vec::new(),
            };
            for (name, var) in model.named_vars() {
                if exempt.contains(&name) {
                    continue;
                }
                let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("{target:?}: no gradient for {name}"));
                let g = g.flatten_all().and_then(|g| g.to_vec1::<f32>()).expect("vec");
                assert!(g.iter().all(|x| x.is_finite()), "{name}: non-finite gradient");
                assert!(g.iter().any(|x| *x != 0.0), "{target:?}: {name}: all-zero gradient");
            }
        }
    }

    #[test]
    /// 40 AdamW steps (lr 1e-3, wd 1e-4, clip 10) on one fixed scene cut its loss by ≥ 20 %.
    fn fcaf3d_adamw_overfits_one_scene() {
        let (model, xs, boxes, labels) = tiny(crate::fcaf3d::Target::picking_point());
        let mut opt = AdamW::new(model.vars(), 1e-3, 1e-4, 10.0);
        let first = loss_of(&model, &xs, &boxes, &labels);
        let mut last = first.clone();
        for _ in 0..40 {
            let parts = loss_of(&model, &xs, &boxes, &labels);
            opt.backward_step(&parts.total).expect("step");
            last = parts;
        }
        let end = loss_of(&model, &xs, &boxes, &labels);
        let (a, b) = (first.total.to_scalar::<f32>().expect("s"), end.total.to_scalar::<f32>().expect("s"));
        assert!(b.is_finite() && b < 0.8 * a, "loss {a} → {b} (last step {:?})", last.total.to_scalar::<f32>());
    }
}
