//! Sparse max-pooling, kernel 2, stride 2 (MinkowskiEngine's `MinkowskiMaxPooling(2, 2)`, FCAF3D's stem): each
//! coarse cell `floor(c / 2s) · 2s` takes the channel-wise maximum over its present children. Built from
//! composed candle ops, so candle's autograd routes the gradient to the maximal child.

use std::sync::Arc;

use candle_core::{DType, Device, Tensor};

use super::kernel_map::{CoordinateManager, KernelShape};
use super::ops::SparseTensor;
use crate::error::LearnedError;

/// A value below any feature: the stand-in of an absent child (never the maximum, since every coarse cell has
/// at least one child).
const ABSENT: f32 = -1e30;

/// Max-pooling k2 s2 of `xs (n, c)` at stride `s`: `(n', c)` on `unique(floor(c / 2s) · 2s)` at stride `2s`
/// (the same coordinate set as a stride-2 convolution's, cached by `cm`).
pub fn max_pool_k2(xs: &SparseTensor, cm: &CoordinateManager) -> Result<SparseTensor, LearnedError> {
    const OP: &str = "max_pool_k2";
    let t = |source| LearnedError::Tensor { operation: OP, source };
    let coarse: Arc<_> = cm.downsampled(&xs.coords)?;
    let map = cm.kernel_map(&xs.coords, &coarse, KernelShape::K2)?;
    let (n_out, c) = (coarse.len(), xs.channels());
    let mut per_offset = Vec::with_capacity(map.pairs.len());
    for p in &map.pairs {
        let m = p.in_rows.len();
        let mut absent = vec![ABSENT; n_out];
        for &o in &p.out_rows {
            absent[o as usize] = 0.0;
        }
        let absent = Tensor::from_vec(absent, (n_out, 1), &Device::Cpu).map_err(t)?;
        let base = Tensor::zeros((n_out, c), DType::F32, &Device::Cpu).map_err(t)?;
        let slab = if m == 0 {
            base
        } else {
            let in_idx = Tensor::from_slice(&p.in_rows, m, &Device::Cpu).map_err(t)?;
            let out_idx = Tensor::from_slice(&p.out_rows, m, &Device::Cpu).map_err(t)?;
            base.index_add(&out_idx, &xs.features.index_select(&in_idx, 0).map_err(t)?, 0).map_err(t)?
        };
        per_offset.push(slab.broadcast_add(&absent).map_err(t)?);
    }
    let features = Tensor::stack(&per_offset, 0).and_then(|s| s.max(0)).map_err(t)?;
    SparseTensor::new(features, coarse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparse::coords::SparseCoords;
    use candle_core::Var;

    #[test]
    fn sparse_max_pool_takes_child_maximum_and_routes_gradient() {
        let coords =
            Arc::new(SparseCoords::new(vec![[0, 0, 0, 0], [0, 1, 1, 1], [0, 2, 0, 0], [1, 0, 0, 0]], 1).expect("c"));
        let x =
            Var::from_tensor(&Tensor::new(&[[1f32, -5.], [3., -7.], [-2., -1.], [-4., 0.5]], &Device::Cpu).expect("t"))
                .expect("v");
        let xs = SparseTensor::new(x.as_tensor().clone(), coords).expect("xs");
        let cm = CoordinateManager::new();
        let ys = max_pool_k2(&xs, &cm).expect("pool");
        assert_eq!(ys.stride(), 2);
        assert_eq!(ys.coords.coords(), &[[0, 0, 0, 0], [0, 2, 0, 0], [1, 0, 0, 0]]);
        assert_eq!(ys.features.to_vec2::<f32>().expect("v"), vec![vec![3., -5.], vec![-2., -1.], vec![-4., 0.5]]);
        let g = ys.features.sum_all().and_then(|s| s.backward()).expect("grad");
        let dx = g.get(x.as_tensor()).expect("dx").to_vec2::<f32>().expect("v");
        assert_eq!(dx, vec![vec![0., 1.], vec![1., 0.], vec![1., 1.], vec![1., 1.]]);
    }
}
