//! The conv → BN → activation block both necks are made of.

use candle_core::Var;

use crate::error::LearnedError;
use crate::sparse::{ConvImpl, ConvStride, CoordinateManager, KernelShape, SparseBatchNorm, SparseTensor};
use crate::tensors::{kaiming_var, tensor_err};

/// A conv k3 → BN block, followed by the neck's activation: FCAF3D's output blocks (`c → head_channels`,
/// ELU), TR3D's lateral and output blocks (ReLU).
#[derive(Debug)]
pub struct ConvBnBlock {
    /// Conv k3, `(27, c_in, c_out)`.
    pub conv: Var,
    /// Its norm.
    pub bn: SparseBatchNorm,
}

/// The activation after a block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// ELU (α 1): FCAF3D's.
    Elu,
    /// ReLU: TR3D's.
    Relu,
}

impl ConvBnBlock {
    /// A block `c_in → c_out`, Kaiming-normal from `seed`.
    pub fn new(c_in: usize, c_out: usize, seed: u64) -> Result<Self, LearnedError> {
        Ok(Self { conv: kaiming_var(27, c_in, c_out, seed)?, bn: SparseBatchNorm::new(c_out)? })
    }

    /// conv k3 (submanifold) → BN → `activation` on `x`; `train` selects batch statistics.
    pub fn forward(
        &self,
        x: &SparseTensor,
        cm: &CoordinateManager,
        train: bool,
        activation: Activation,
    ) -> Result<SparseTensor, LearnedError> {
        let t = tensor_err("ConvBnBlock::forward");
        let o = ConvImpl::Fused.conv(x, self.conv.as_tensor(), KernelShape::K3, ConvStride::One, cm)?;
        let f = self.bn.forward(&o.features, train)?;
        let f = match activation {
            Activation::Elu => f.elu(1.0),
            Activation::Relu => f.relu(),
        }
        .map_err(t)?;
        o.with_features(f)
    }
}
