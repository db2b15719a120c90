//! The candle helpers the sparse convolutions and the network share: the error mapping, sigmoid and the seeded
//! parameter initialisers.

use crate::error::LearnedError;

/// Maps a candle error to [`LearnedError::Tensor`] tagged with `operation`.
pub(crate) fn tensor_err(operation: &'static str) -> impl Fn(candle_core::Error) -> LearnedError {
    move |source| LearnedError::Tensor { operation, source }
}

/// `1 / (1 + e^{−x})` from candle's core ops (candle-core has no sigmoid of its own).
pub(crate) fn sigmoid(xs: &candle_core::Tensor) -> candle_core::Result<candle_core::Tensor> {
    xs.neg()?.exp()?.affine(1.0, 1.0)?.recip()
}

/// Seeded conv weights `(k, c_in, c_out)` drawn from N(0, std²), as a variable.
pub(crate) fn normal_var(dims: &[usize], std: f64, seed: u64) -> Result<candle_core::Var, LearnedError> {
    let t = tensor_err("fcaf3d::normal_var");
    let v = crate::sparse::synthetic::normal_values(dims.iter().product(), std, seed);
    let x = candle_core::Tensor::from_vec(v, dims, &candle_core::Device::Cpu).map_err(&t)?;
    candle_core::Var::from_tensor(&x).map_err(t)
}

/// Kaiming-normal conv weights `(k, c_in, c_out)`, std `√(2 / (k · c_out))` (MinkResNet's fan-out mode), seeded.
pub(crate) fn kaiming_var(k: usize, c_in: usize, c_out: usize, seed: u64) -> Result<candle_core::Var, LearnedError> {
    normal_var(&[k, c_in, c_out], (2.0 / (k * c_out).max(1) as f64).sqrt(), seed)
}

/// A constant-filled variable of shape `dims`.
pub(crate) fn const_var(dims: &[usize], value: f32) -> Result<candle_core::Var, LearnedError> {
    let t = tensor_err("fcaf3d::const_var");
    let x = candle_core::Tensor::from_vec(vec![value; dims.iter().product()], dims, &candle_core::Device::Cpu)
        .map_err(&t)?;
    candle_core::Var::from_tensor(&x).map_err(t)
}
