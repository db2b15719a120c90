//! TR3D's neck (Rukhovich et al., "TR3D: Towards Real-Time Indoor 3D Object Detection", ICIP 2023;
//! mmdetection3d's `projects/TR3D/tr3d/tr3d_neck.py`).
//!
//! It takes the backbone's levels at strides 16, 32 and 64 (TR3D drops the stride-8 one) and goes top-down:
//! from stride 64, an up-block (kernel-3 generative transposed convolution, stride 2, BN, ReLU) onto the next
//! finer level, added to the backbone's level there over the union of their voxels, then a lateral block and an
//! output block (each conv k3, BN, ReLU; the output block to the head's width). Its two outputs, strides 16
//! and 32, are the head's levels. Unlike FCAF3D's neck it neither prunes nor has a stride-64 head level.
//!
//! The head ([`super::NeckHead`]) is TR3D's: a 1×1 class and a 1×1 regression layer, no centerness, no
//! per-level scale. One deviation, as for FCAF3D's face distances: the centre offset and the `exp` size are in
//! units of the level's cell (`stride · voxel`, 16 or 32 cm) rather than metres. TR3D's untrained head predicts
//! 1 m boxes, near its indoor objects; around a picking-point box of a few centimetres their IoU is nearly 0,
//! and the DIoU loss's centre term then shrinks fastest by growing the box, which a test run here did until the
//! loss stood at 1.

use candle_core::Var;

use super::blocks::{Activation, ConvBnBlock};
use super::config::{Fcaf3dConfig, TR3D_HEAD_STRIDES};
use crate::error::LearnedError;
use crate::sparse::{generative_conv_transpose_k3, union_add, CoordinateManager, SparseBatchNorm, SparseTensor};
use crate::tensors::{kaiming_var, tensor_err};

/// Index of the stride-16 level among the backbone's levels ([`Fcaf3dConfig::backbone_strides`]).
const FIRST: usize = 3;

/// One up-block: kernel-3 generative transposed convolution, stride 2 → BN → ReLU.
#[derive(Debug)]
pub struct Tr3dUpBlock {
    /// Generative transposed conv, `(27, c_coarse, c_fine)`.
    pub deconv: Var,
    /// Its norm.
    pub bn: SparseBatchNorm,
}

/// TR3D's neck: per head level (strides 16, 32) an up-block from the next coarser level, a lateral block and
/// an output block.
#[derive(Debug)]
pub struct Tr3dNeck {
    /// `up_blocks[k]` maps backbone level `FIRST + k + 1` onto level `FIRST + k` (k = 0: 32 → 16, 1: 64 → 32).
    pub up_blocks: Vec<Tr3dUpBlock>,
    /// `lateral_blocks[k]`: conv k3 `c → c` on head level `k`.
    pub lateral_blocks: Vec<ConvBnBlock>,
    /// `out_blocks[k]`: conv k3 `c → head_channels` on head level `k`.
    pub out_blocks: Vec<ConvBnBlock>,
}

impl Tr3dNeck {
    /// The neck of `config` (backbone widths, head width), seeded from `seed`.
    pub fn new(config: &Fcaf3dConfig, seed: u64) -> Result<Self, LearnedError> {
        let ch = config.backbone_channels();
        let mut neck = Self { up_blocks: Vec::new(), lateral_blocks: Vec::new(), out_blocks: Vec::new() };
        for k in 0..TR3D_HEAD_STRIDES.len() {
            let (c, coarse) = (ch[FIRST + k], ch[FIRST + k + 1]);
            let s = seed + 10 * k as u64;
            neck.up_blocks.push(Tr3dUpBlock { deconv: kaiming_var(27, coarse, c, s)?, bn: SparseBatchNorm::new(c)? });
            neck.lateral_blocks.push(ConvBnBlock::new(c, c, s + 1)?);
            neck.out_blocks.push(ConvBnBlock::new(c, config.head_channels, s + 2)?);
        }
        Ok(neck)
    }

    /// The head levels' features (strides 16 and 32, `head_channels` wide, finest first) from the backbone's six
    /// levels. `train` selects batch statistics in the norms.
    pub fn forward(
        &self,
        levels: &[SparseTensor],
        cm: &CoordinateManager,
        train: bool,
    ) -> Result<Vec<SparseTensor>, LearnedError> {
        const OP: &str = "Tr3dNeck::forward";
        let t = tensor_err(OP);
        let n = TR3D_HEAD_STRIDES.len();
        if levels.len() != FIRST + n + 1 {
            return Err(LearnedError::Sparse {
                operation: OP,
                reason: format!("{} backbone levels, expected {}", levels.len(), FIRST + n + 1),
            });
        }
        let mut x = levels[FIRST + n].clone();
        let mut outs = Vec::with_capacity(n);
        for k in (0..n).rev() {
            let up = &self.up_blocks[k];
            let u = generative_conv_transpose_k3(&x, up.deconv.as_tensor(), cm)?;
            let u = u.with_features(up.bn.forward(&u.features, train)?.relu().map_err(&t)?)?;
            x = union_add(&levels[FIRST + k], &u)?;
            x = self.lateral_blocks[k].forward(&x, cm, train, Activation::Relu)?;
            outs.push(self.out_blocks[k].forward(&x, cm, train, Activation::Relu)?);
        }
        outs.reverse();
        Ok(outs)
    }

    /// The trainable variables with their names, in a fixed order.
    pub fn named_vars(&self) -> Vec<(String, &Var)> {
        let mut v: Vec<(String, &Var)> = Vec::new();
        for (k, u) in self.up_blocks.iter().enumerate() {
            let p = format!("neck.up{}", FIRST + k);
            v.push((format!("{p}.deconv"), &u.deconv));
            v.push((format!("{p}.bn.gamma"), &u.bn.gamma));
            v.push((format!("{p}.bn.beta"), &u.bn.beta));
        }
        for (name, blocks) in [("lateral", &self.lateral_blocks), ("out", &self.out_blocks)] {
            for (k, b) in blocks.iter().enumerate() {
                let p = format!("neck.{name}{}", FIRST + k);
                v.push((format!("{p}.conv"), &b.conv));
                v.push((format!("{p}.bn.gamma"), &b.bn.gamma));
                v.push((format!("{p}.bn.beta"), &b.bn.beta));
            }
        }
        v
    }

    /// The norms with their names, in a fixed order.
    pub fn named_norms(&self) -> Vec<(String, &SparseBatchNorm)> {
        let mut v: Vec<(String, &SparseBatchNorm)> =
            self.up_blocks.iter().enumerate().map(|(k, u)| (format!("neck.up{}.bn", FIRST + k), &u.bn)).collect();
        for (name, blocks) in [("lateral", &self.lateral_blocks), ("out", &self.out_blocks)] {
            for (k, b) in blocks.iter().enumerate() {
                v.push((format!("neck.{name}{}.bn", FIRST + k), &b.bn));
            }
        }
        v
    }
}
