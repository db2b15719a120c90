//! FCAF3D's generative neck with pruning and its shared anchor-free head, extended to finer levels for
//! picking-point boxes.
//!
//! From the coarsest level (stride 64) down to the finest head level (`head_min_stride`): an up-block
//! (generative transposed conv k2 s2 `C_{i+1} → C_i`, pruned, → BN → ELU → conv k3 → BN → ELU), union-added
//! with the backbone's level `i` (backbone rows first); the pruning keeps, per sample, the generated voxels
//! that the backbone also has and the `prune_count` others whose parent cell scores best on the coarser
//! level's class logit (FCAF3D prunes the union after the up-block's conv and ranks every voxel; keeping the
//! observed voxels protects the few cells a picking-point box contains from an untrained network, and
//! pruning before the conv spares it the ×8 generated rows); per level an output block (conv k3 → head channels →
//! BN → ELU) and the shared 1×1 heads: class (1, bias −4.595 = prior 0.01), centerness (1) and six face
//! distances `exp(scale_i · r) · stride_i · voxel` (metres), head weights N(0, 0.01).
//!
//! Deviation from FCAF3D: the face distances are in units of the level's cell size (`stride · voxel`, as FCOS
//! normalises by stride) so that an untrained head predicts boxes of a cell's size rather than of 1 m, which
//! matters for 2–4 cm boxes; the learned per-level scale stays.

use std::sync::Arc;

use candle_core::{Tensor, Var};

use super::blocks::{Activation, ConvBnBlock};
use super::config::{Fcaf3dConfig, Neck, Target, TR3D_HEAD_STRIDES};
use super::tr3d_neck::Tr3dNeck;
use crate::error::LearnedError;
use crate::sparse::{
    generative_conv_transpose, prune, union_add, ConvImpl, ConvStride, CoordinateManager, KernelShape, SparseBatchNorm,
    SparseCoords, SparseTensor,
};
use crate::tensors::{const_var, kaiming_var, normal_var, tensor_err};

/// FCAF3D's class-bias initialisation, `−log((1 − 0.01) / 0.01)`: an initial foreground probability of 0.01.
pub const CLASS_BIAS_INIT: f32 = -4.595;

/// One up-block: generative transposed conv k2 s2 → BN → ELU → conv k3 → BN → ELU.
#[derive(Debug)]
pub struct UpBlock {
    /// Generative transposed conv, `(8, c_coarse, c_fine)`.
    pub deconv: Var,
    /// Its norm.
    pub bn1: SparseBatchNorm,
    /// Submanifold conv k3, `(27, c_fine, c_fine)`.
    pub conv: Var,
    /// Its norm.
    pub bn2: SparseBatchNorm,
}

/// What the regression head predicts on a level, by the network's [`Target`].
#[derive(Clone, Debug)]
pub enum Regression {
    /// Face distances `[x−, x+, y−, y+, z−, z+]`, metres, `(n, 6)`, all > 0 (boxes).
    FaceDistances(Tensor),
    /// Offsets from the location to the picking point, metres, `(n, 3)` (picking points).
    Offsets(Tensor),
    /// TR3D's box: the offset from the location to the box centre and the box's size
    /// `[dx, dy, dz, size_x, size_y, size_z]`, metres, `(n, 6)`, sizes > 0.
    CenterSize(Tensor),
}

impl Regression {
    /// The tensor, whichever kind.
    pub fn tensor(&self) -> &Tensor {
        match self {
            Self::FaceDistances(t) | Self::Offsets(t) | Self::CenterSize(t) => t,
        }
    }
}

/// What the head predicts on one level, for every voxel of that level.
#[derive(Clone, Debug)]
pub struct LevelOutput {
    /// Tensor stride of the level, voxels.
    pub stride: i32,
    /// The level's coordinates (`n` rows); a row's location is its cell centre, see [`location_m`].
    pub coords: Arc<SparseCoords>,
    /// Class logits, `(n, 1)`.
    pub cls_logits: Tensor,
    /// Centerness logits, `(n, 1)`; `None` for TR3D's head, which has none.
    pub centerness_logits: Option<Tensor>,
    /// The regression: face distances or offsets.
    pub regression: Regression,
    /// Organ-class logits of the auxiliary segmentation, `(n, seg_classes)`: on the finest level only, and
    /// only when the network has the segmentation head.
    pub seg_logits: Option<Tensor>,
}

/// The location of a voxel `c` at tensor stride `stride`: its cell's centre `(c + stride / 2) · voxel_m`,
/// metres. (FCAF3D takes the cell's minimum corner; the centre makes "strictly inside a box" symmetric.)
pub fn location_m(c: &[i32; 4], stride: i32, voxel_m: f32) -> [f32; 3] {
    let h = 0.5 * stride as f32;
    [(c[1] as f32 + h) * voxel_m, (c[2] as f32 + h) * voxel_m, (c[3] as f32 + h) * voxel_m]
}

/// The neck and the shared head.
#[derive(Debug)]
pub struct NeckHead {
    /// Index (into the backbone levels) of the finest head level.
    pub first_level: usize,
    /// Strides of the backbone levels, voxels.
    pub strides: Vec<i32>,
    /// The neck's blocks.
    pub neck: NeckBlocks,
    /// Class head, `(head_channels, 1)`, and bias `(1,)`.
    pub cls: (Var, Var),
    /// Centerness head, `(head_channels, 1)`, and bias `(1,)`; TR3D has none.
    pub centerness: Option<(Var, Var)>,
    /// Regression head, `(head_channels, k)`, and bias `(k,)`: k = 6 face distances or 3 offset components.
    pub regression: (Var, Var),
    /// What the head is trained to find.
    pub target: Target,
    /// Auxiliary segmentation head on the finest level, `(head_channels, seg_classes)` and `(seg_classes,)`.
    pub seg: Option<(Var, Var)>,
    /// Per head level the learned scale of the regression, `(1,)`, initialised to 1 (FCAF3D's neck; TR3D's
    /// head has none).
    pub scales: Vec<Var>,
    /// Voxels kept per sample when pruning.
    pub prune_count: usize,
    /// Voxel size, metres.
    pub voxel_m: f32,
}

/// The blocks of the neck, by kind.
#[derive(Debug)]
pub enum NeckBlocks {
    /// FCAF3D's generative neck.
    Fcaf3d {
        /// `up_blocks[i − first_level]` maps level `i + 1` onto level `i`.
        up_blocks: Vec<UpBlock>,
        /// `out_blocks[i − first_level]`: the output block of level `i`.
        out_blocks: Vec<ConvBnBlock>,
    },
    /// TR3D's neck.
    Tr3d(Tr3dNeck),
}

impl NeckHead {
    /// The neck and head of `config`, seeded from `config.seed + 50_000`.
    pub fn new(config: &Fcaf3dConfig) -> Result<Self, LearnedError> {
        config.validate()?;
        let first = config.first_head_level()?;
        let ch = config.backbone_channels();
        let h = config.head_channels;
        let seed = config.seed + 50_000;
        let (neck, n_scales) = match config.neck {
            Neck::Fcaf3d => {
                let mut up_blocks = Vec::new();
                let mut out_blocks = Vec::new();
                for i in first..ch.len() {
                    if i + 1 < ch.len() {
                        up_blocks.push(UpBlock {
                            deconv: kaiming_var(8, ch[i + 1], ch[i], seed + 10 * i as u64)?,
                            bn1: SparseBatchNorm::new(ch[i])?,
                            conv: kaiming_var(27, ch[i], ch[i], seed + 10 * i as u64 + 1)?,
                            bn2: SparseBatchNorm::new(ch[i])?,
                        });
                    }
                    out_blocks.push(ConvBnBlock::new(ch[i], h, seed + 10 * i as u64 + 2)?);
                }
                (NeckBlocks::Fcaf3d { up_blocks, out_blocks }, ch.len() - first)
            }
            Neck::Tr3d => (NeckBlocks::Tr3d(Tr3dNeck::new(config, seed)?), 0),
        };
        Ok(Self {
            first_level: first,
            strides: config.backbone_strides().to_vec(),
            neck,
            cls: (normal_var(&[h, 1], 0.01, seed + 1001)?, const_var(&[1], CLASS_BIAS_INIT)?),
            centerness: match config.neck {
                Neck::Fcaf3d => Some((normal_var(&[h, 1], 0.01, seed + 1002)?, const_var(&[1], 0.0)?)),
                Neck::Tr3d => None,
            },
            regression: {
                let k = config.target.regression_outputs();
                (normal_var(&[h, k], 0.01, seed + 1003)?, const_var(&[k], 0.0)?)
            },
            target: config.target,
            seg: match config.seg_classes {
                0 => None,
                k => Some((normal_var(&[h, k], 0.01, seed + 1004)?, const_var(&[k], 0.0)?)),
            },
            scales: (0..n_scales).map(|_| const_var(&[1], 1.0)).collect::<Result<_, _>>()?,
            prune_count: config.prune_count,
            voxel_m: config.voxel_m,
        })
    }

    /// Runs the neck and head on the backbone's six levels. Returns the head's outputs from the finest head
    /// level to the coarsest (stride 64).
    pub fn forward(
        &self,
        levels: &[SparseTensor],
        cm: &CoordinateManager,
        train: bool,
    ) -> Result<Vec<LevelOutput>, LearnedError> {
        const OP: &str = "NeckHead::forward";
        let t = tensor_err(OP);
        if levels.len() != self.strides.len() || levels.iter().zip(&self.strides).any(|(l, &s)| l.stride() != s) {
            return Err(LearnedError::Sparse {
                operation: OP,
                reason: format!(
                    "backbone levels at strides {:?}, expected {:?}",
                    levels.iter().map(|l| l.stride()).collect::<Vec<_>>(),
                    self.strides
                ),
            });
        }
        let (up_blocks, out_blocks) = match &self.neck {
            NeckBlocks::Fcaf3d { up_blocks, out_blocks } => (up_blocks, out_blocks),
            NeckBlocks::Tr3d(neck) => {
                let features = neck.forward(levels, cm, train)?;
                return features
                    .into_iter()
                    .zip(TR3D_HEAD_STRIDES)
                    .map(|(f, stride)| self.head(&f.features, f.coords.clone(), stride, None))
                    .collect();
            }
        };
        let top = levels.len() - 1;
        let mut outputs = Vec::with_capacity(top + 1 - self.first_level);
        let mut x = levels[top].clone();
        for i in (self.first_level..=top).rev() {
            let k = i - self.first_level;
            if i < top {
                let up = &up_blocks[k];
                let u = generative_conv_transpose(&x, up.deconv.as_tensor(), cm)?;
                // Prune the generated children before the up-block's conv (see `prune_generated`).
                let u = match outputs.last() {
                    Some(coarser) => self.prune_generated(&u, coarser, &levels[i])?,
                    None => u,
                };
                let u = u.with_features(up.bn1.forward(&u.features, train)?.elu(1.0).map_err(&t)?)?;
                let u = ConvImpl::Fused.conv(&u, up.conv.as_tensor(), KernelShape::K3, ConvStride::One, cm)?;
                let u = u.with_features(up.bn2.forward(&u.features, train)?.elu(1.0).map_err(&t)?)?;
                x = union_add(&levels[i], &u)?;
            }
            let o = out_blocks[k].forward(&x, cm, train, Activation::Elu)?;
            let f = o.features;
            let mut out = self.head(&f, o.coords.clone(), self.strides[i], Some(&self.scales[k]))?;
            if i == self.first_level {
                if let Some((w, b)) = &self.seg {
                    out.seg_logits =
                        Some(f.matmul(w.as_tensor()).and_then(|y| y.broadcast_add(b.as_tensor())).map_err(&t)?);
                }
            }
            outputs.push(out);
        }
        outputs.reverse();
        Ok(outputs)
    }

    /// The shared 1×1 heads on `f (n, head_channels)`; `scale` is the level's learned regression scale
    /// (FCAF3D's; TR3D has none).
    fn head(
        &self,
        f: &Tensor,
        coords: Arc<SparseCoords>,
        stride: i32,
        scale: Option<&Var>,
    ) -> Result<LevelOutput, LearnedError> {
        let t = tensor_err("NeckHead::head");
        let lin = |(w, b): &(Var, Var)| f.matmul(w.as_tensor()).and_then(|y| y.broadcast_add(b.as_tensor()));
        let cls_logits = lin(&self.cls).map_err(&t)?;
        let centerness_logits = self.centerness.as_ref().map(lin).transpose().map_err(&t)?;
        let unit = f64::from(stride) * f64::from(self.voxel_m);
        let raw = lin(&self.regression).map_err(&t)?;
        let scaled = match scale {
            Some(s) => raw.broadcast_mul(s.as_tensor()).map_err(&t)?,
            None => raw,
        };
        let regression = match self.target {
            Target::Box => Regression::FaceDistances(scaled.exp().and_then(|d| d.affine(unit, 0.0)).map_err(&t)?),
            // Offsets are signed: linear in the level's cell size.
            Target::Point { .. } => Regression::Offsets(scaled.affine(unit, 0.0).map_err(&t)?),
            // TR3D's centre offset and exp-size, in units of the level's cell size (see the module doc).
            Target::NearestBox { .. } => Regression::CenterSize(
                (|| Tensor::cat(&[scaled.narrow(1, 0, 3)?, scaled.narrow(1, 3, 3)?.exp()?], 1)?.affine(unit, 0.0))()
                    .map_err(&t)?,
            ),
        };
        Ok(LevelOutput { stride, coords, cls_logits, centerness_logits, regression, seg_logits: None })
    }

    /// FCAF3D's pruning, keeping observed voxels, applied to the generative transposed conv's output `u`
    /// (row `8p + k` is child `k` of row `p` of `coarser`): per sample, a child that is also a voxel of the
    /// backbone level `backbone` stays, and of the others the `prune_count` whose parent has the best class
    /// logit on `coarser` stay (ties by row order; a sample with no more than `prune_count` is not pruned).
    ///
    /// Deviations from FCAF3D, which prunes the union (backbone + up-block output) after the up-block's conv,
    /// ranking all voxels: (1) observed voxels always stay, because a picking-point box is found from the few
    /// observed cells on the peduncle it contains, and an untrained or early network must not prune them away
    /// (the box would get no positive); (2) pruning before the up-block's k3 conv selects the same
    /// coordinates (the parents' scores are known) but spares that conv the ×8 generated rows, most of the
    /// neck's CPU time.
    fn prune_generated(
        &self,
        u: &SparseTensor,
        coarser: &LevelOutput,
        backbone: &SparseTensor,
    ) -> Result<SparseTensor, LearnedError> {
        let t = tensor_err("NeckHead::prune");
        let n = u.len();
        if n != 8 * coarser.coords.len() {
            return Err(LearnedError::Sparse {
                operation: "NeckHead::prune",
                reason: format!("{n} children of {} cells", coarser.coords.len()),
            });
        }
        let batch = u.coords.batch_size();
        let mut mask = vec![false; n];
        let mut rows: Vec<Vec<usize>> = vec![Vec::new(); batch];
        for (r, c) in u.coords.coords().iter().enumerate() {
            if backbone.coords.row_of(c).is_some() {
                mask[r] = true;
            } else {
                rows[c[0] as usize].push(r);
            }
        }
        if rows.iter().all(|v| v.len() <= self.prune_count) {
            return Ok(u.clone());
        }
        let scores = coarser.cls_logits.detach().flatten_all().and_then(|s| s.to_vec1::<f32>()).map_err(&t)?;
        for sample in &mut rows {
            if sample.len() > self.prune_count {
                sample.sort_by(|&a, &b| scores[b / 8].total_cmp(&scores[a / 8]).then(a.cmp(&b)));
                sample.truncate(self.prune_count);
            }
            for &r in sample.iter() {
                mask[r] = true;
            }
        }
        prune(u, &mask)
    }

    /// The trainable variables with their names, in a fixed order.
    pub fn named_vars(&self) -> Vec<(String, &Var)> {
        let mut v: Vec<(String, &Var)> = Vec::new();
        match &self.neck {
            NeckBlocks::Fcaf3d { up_blocks, out_blocks } => {
                for (k, u) in up_blocks.iter().enumerate() {
                    let p = format!("neck.up{}", k + self.first_level);
                    v.push((format!("{p}.deconv"), &u.deconv));
                    v.push((format!("{p}.bn1.gamma"), &u.bn1.gamma));
                    v.push((format!("{p}.bn1.beta"), &u.bn1.beta));
                    v.push((format!("{p}.conv"), &u.conv));
                    v.push((format!("{p}.bn2.gamma"), &u.bn2.gamma));
                    v.push((format!("{p}.bn2.beta"), &u.bn2.beta));
                }
                for (k, o) in out_blocks.iter().enumerate() {
                    let p = format!("neck.out{}", k + self.first_level);
                    v.push((format!("{p}.conv"), &o.conv));
                    v.push((format!("{p}.bn.gamma"), &o.bn.gamma));
                    v.push((format!("{p}.bn.beta"), &o.bn.beta));
                }
            }
            NeckBlocks::Tr3d(neck) => v.extend(neck.named_vars()),
        }
        let heads = [
            ("cls", Some(&self.cls)),
            ("centerness", self.centerness.as_ref()),
            ("regression", Some(&self.regression)),
        ];
        for (name, (w, b)) in heads.into_iter().filter_map(|(n, h)| h.map(|h| (n, h))) {
            v.push((format!("head.{name}.weight"), w));
            v.push((format!("head.{name}.bias"), b));
        }
        if let Some((w, b)) = &self.seg {
            v.push(("head.seg.weight".to_string(), w));
            v.push(("head.seg.bias".to_string(), b));
        }
        for (k, s) in self.scales.iter().enumerate() {
            v.push((format!("head.scale{}", k + self.first_level), s));
        }
        v
    }

    /// The norms with their names, in a fixed order.
    pub fn named_norms(&self) -> Vec<(String, &SparseBatchNorm)> {
        let (up_blocks, out_blocks) = match &self.neck {
            NeckBlocks::Fcaf3d { up_blocks, out_blocks } => (up_blocks, out_blocks),
            NeckBlocks::Tr3d(neck) => return neck.named_norms(),
        };
        let mut v: Vec<(String, &SparseBatchNorm)> = Vec::new();
        for (k, u) in up_blocks.iter().enumerate() {
            v.push((format!("neck.up{}.bn1", k + self.first_level), &u.bn1));
            v.push((format!("neck.up{}.bn2", k + self.first_level), &u.bn2));
        }
        for (k, o) in out_blocks.iter().enumerate() {
            v.push((format!("neck.out{}.bn", k + self.first_level), &o.bn));
        }
        v
    }
}

/// Class logits `(n,)`, centerness logits `(n,)` (empty without a centerness head) and the regression `(n, k)`
/// of a level, on the host.
pub(crate) type HostLevel = (Vec<f32>, Vec<f32>, Vec<Vec<f32>>);

/// Host copies of a level's predictions: class and centerness logits `(n,)` and the regression rows (6 face
/// distances or 3 offset components, metres).
pub(crate) fn level_to_host(l: &LevelOutput) -> Result<HostLevel, LearnedError> {
    let t = tensor_err("LevelOutput::to_host");
    let cls = l.cls_logits.flatten_all().and_then(|x| x.to_vec1::<f32>()).map_err(&t)?;
    let ctr = match &l.centerness_logits {
        Some(c) => c.flatten_all().and_then(|x| x.to_vec1::<f32>()).map_err(&t)?,
        None => Vec::new(),
    };
    let r = l.regression.tensor();
    let k = r.dims().get(1).copied().unwrap_or(1).max(1);
    let d = r.flatten_all().and_then(|x| x.to_vec1::<f32>()).map_err(&t)?;
    Ok((cls, ctr, d.chunks_exact(k).map(<[f32]>::to_vec).collect()))
}
