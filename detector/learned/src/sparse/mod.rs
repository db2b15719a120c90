//! Sparse convolution on candle, with MinkowskiEngine's semantics (Choy et al., CVPR 2019) as FCAF3D
//! (Rukhovich et al., ECCV 2022) uses them: voxel coordinates `(batch, x, y, z)` at a tensor stride with one
//! hash map per coordinate set ([`SparseCoords`]), kernel maps found by hash look-up and cached per
//! `(input set, output set, kernel)` ([`CoordinateManager`]), a fused gather-GEMM-scatter convolution as a
//! candle custom op with CPU forward and backward ([`sparse_conv`]) and its composed-ops oracle
//! ([`sparse_conv_composed`]), and the coordinate rules of stride-2 conv, generative transposed conv, union
//! addition and pruning ([`ops`]).
//!
//! ```
//! use std::sync::Arc;
//! use candle_core::{Device, Tensor};
//! use learned::sparse::{ConvImpl, ConvStride, CoordinateManager, KernelShape, SparseCoords, SparseTensor};
//!
//! let coords = Arc::new(SparseCoords::new(vec![[0, 0, 0, 0], [0, 1, 0, 0], [1, 5, 5, 5]], 1)?);
//! let xs = SparseTensor::new(Tensor::ones((3, 4), candle_core::DType::F32, &Device::Cpu)?, coords)?;
//! let weight = Tensor::ones((27, 4, 8), candle_core::DType::F32, &Device::Cpu)?;
//! let cm = CoordinateManager::new();
//! let ys = ConvImpl::Fused.conv(&xs, &weight, KernelShape::K3, ConvStride::One, &cm)?;
//! assert_eq!(ys.features.dims(), &[3, 8]);
//! // Voxel 0 sees itself and voxel 1: 2 neighbours × 4 channels.
//! assert_eq!(ys.features.to_vec2::<f32>()?[0][0], 8.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod composed;
pub mod conv;
pub mod coords;
pub mod kernel_map;
pub mod ops;
pub mod pair_kernels;
pub mod pool;
pub mod se_res;
pub mod synthetic;

pub use composed::sparse_conv_composed;
pub use conv::{sparse_conv, FusedSparseConv};
pub use coords::{Coord, SparseCoords};
pub use kernel_map::{CoordinateManager, KernelMap, KernelShape, OffsetPairs};
pub use ops::{
    conv_transpose, generative_conv_transpose, generative_conv_transpose_k3, prune, union_add, ConvImpl, ConvStride,
    SparseTensor,
};
pub use pool::max_pool_k2;
pub use se_res::{SeResBlock, SeResConfig, SparseBatchNorm, SqueezeExcitation};

/// Helpers for the tests of this module tree.
#[cfg(test)]
pub(crate) mod testing {
    use candle_core::{Device, Shape, Tensor};

    use super::coords::SparseCoords;
    use super::synthetic::{surface_coords, uniform_values};

    /// About `n` surface-like voxels over `batch` samples at tensor stride `stride` (a power of two: the
    /// stride-1 set downsampled, so fewer rows than `n` when `stride > 1`).
    pub fn random_coords(n: usize, batch: usize, stride: i32, seed: u64) -> SparseCoords {
        let mut c = surface_coords(n * stride.max(1) as usize, batch, seed).expect("coords");
        let mut s = 1;
        while s < stride {
            c = c.downsampled().expect("downsampled");
            s *= 2;
        }
        c
    }

    /// A tensor of uniform values in [−1, 1).
    pub fn random_tensor<S: Into<Shape>>(shape: S, seed: u64) -> Tensor {
        let shape: Shape = shape.into();
        Tensor::from_vec(uniform_values(shape.elem_count(), seed), shape, &Device::Cpu).expect("tensor")
    }
}
