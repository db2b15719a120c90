//! The same sparse convolution built from composed candle ops (`index_select`, `matmul`, `index_add`), with
//! candle's own autograd: the fused op's correctness oracle and its benchmark baseline.

use std::sync::Arc;

use candle_core::{Device, Tensor};

use super::conv::check_operands;
use super::kernel_map::KernelMap;
use crate::error::LearnedError;

/// Composed-ops sparse convolution of `xs (map.n_in, c_in)` with `weight (K, c_in, c_out)` over `map`:
/// `(map.n_out, c_out)`. Same contract as [`super::sparse_conv`], several times slower.
pub fn sparse_conv_composed(xs: &Tensor, weight: &Tensor, map: &Arc<KernelMap>) -> Result<Tensor, LearnedError> {
    const OP: &str = "sparse_conv_composed";
    check_operands(OP, xs, weight, map)?;
    let tensor = |source| LearnedError::Tensor { operation: OP, source };
    let c_out = weight.dims()[2];
    let mut out = Tensor::zeros((map.n_out, c_out), xs.dtype(), xs.device()).map_err(tensor)?;
    for (k, p) in map.pairs.iter().enumerate() {
        if p.in_rows.is_empty() {
            continue;
        }
        let wk = weight.get(k).map_err(tensor)?;
        let m = p.in_rows.len();
        let in_idx = Tensor::from_slice(&p.in_rows, m, &Device::Cpu).map_err(tensor)?;
        let out_idx = Tensor::from_slice(&p.out_rows, m, &Device::Cpu).map_err(tensor)?;
        let product = xs.index_select(&in_idx, 0).and_then(|g| g.matmul(&wk)).map_err(tensor)?;
        out = out.index_add(&out_idx, &product, 0).map_err(tensor)?;
    }
    Ok(out)
}
