//! A minimal AdamW (Loshchilov & Hutter, "Decoupled Weight Decay Regularization", ICLR 2019) over candle
//! [`Var`]s, with global-norm gradient clipping (FCAF3D's training: lr 1e-3, weight decay 1e-4, clip 10).

use candle_core::{backprop::GradStore, Tensor, Var};

use crate::error::LearnedError;
use crate::tensors::tensor_err;

/// AdamW state: the variables, their first and second moments, the step count.
#[derive(Debug)]
pub struct AdamW {
    vars: Vec<Var>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    /// Learning rate.
    pub lr: f64,
    /// Decoupled weight decay (applied as `θ ← θ · (1 − lr · wd)`).
    pub weight_decay: f64,
    /// Global L2 norm the gradients are clipped to (`f64::INFINITY`: none).
    pub max_grad_norm: f64,
    /// β₁ (0.9).
    pub beta1: f64,
    /// β₂ (0.999).
    pub beta2: f64,
    /// ε (1e-8).
    pub eps: f64,
}

impl AdamW {
    /// An optimiser over `vars` (β 0.9 / 0.999, ε 1e-8).
    pub fn new(vars: Vec<Var>, lr: f64, weight_decay: f64, max_grad_norm: f64) -> Self {
        Self {
            vars,
            m: Vec::new(),
            v: Vec::new(),
            step: 0,
            lr,
            weight_decay,
            max_grad_norm,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Number of variables it updates.
    pub fn num_vars(&self) -> usize {
        self.vars.len()
    }

    /// The first and second moments, one per variable in order (empty before the first step).
    pub fn moments(&self) -> (&[Tensor], &[Tensor]) {
        (&self.m, &self.v)
    }

    /// Restores moments and the step count saved from an optimiser over the same variables (resume).
    pub fn restore(&mut self, m: Vec<Tensor>, v: Vec<Tensor>, step: u64) -> Result<(), LearnedError> {
        if step > 0 && (m.len() != self.vars.len() || v.len() != self.vars.len()) {
            return Err(LearnedError::Sparse {
                operation: "AdamW::restore",
                reason: format!("{} moments for {} variables", m.len(), self.vars.len()),
            });
        }
        for (i, var) in self.vars.iter().enumerate().take(m.len()) {
            if m[i].dims() != var.dims() || v[i].dims() != var.dims() {
                return Err(LearnedError::Sparse {
                    operation: "AdamW::restore",
                    reason: format!("moment {i} has shape {:?}, the variable {:?}", m[i].dims(), var.dims()),
                });
            }
        }
        self.m = m;
        self.v = v;
        self.step = step;
        Ok(())
    }

    /// `loss.backward()` then [`Self::step`]; returns the gradients' global norm before clipping.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<f64, LearnedError> {
        let grads = loss.backward().map_err(tensor_err("AdamW::backward_step"))?;
        self.step(&grads)
    }

    /// One update from `grads` (a variable without a gradient counts as a zero gradient). Returns the global
    /// L2 norm of the gradients before clipping.
    pub fn step(&mut self, grads: &GradStore) -> Result<f64, LearnedError> {
        let t = tensor_err("AdamW::step");
        if self.m.is_empty() {
            for var in &self.vars {
                self.m.push(var.as_tensor().zeros_like().map_err(&t)?);
                self.v.push(var.as_tensor().zeros_like().map_err(&t)?);
            }
        }
        let gs: Vec<Tensor> = self
            .vars
            .iter()
            // Detached: a gradient computed from variables carries their graph, and moments built on it would
            // chain every step's graph to the next (unbounded memory).
            .map(|var| match grads.get(var.as_tensor()) {
                Some(g) => Ok(g.detach()),
                None => var.as_tensor().zeros_like(),
            })
            .collect::<candle_core::Result<_>>()
            .map_err(&t)?;
        // The norm summed in variable order (deterministic).
        let mut sq = 0f64;
        for g in &gs {
            sq += f64::from(g.sqr().and_then(|s| s.sum_all()).and_then(|s| s.to_scalar::<f32>()).map_err(&t)?);
        }
        let norm = sq.sqrt();
        let clip = if norm.is_finite() && norm > self.max_grad_norm { self.max_grad_norm / (norm + 1e-6) } else { 1.0 };
        self.step += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bc1 = 1.0 - b1.powi(self.step as i32);
        let bc2 = 1.0 - b2.powi(self.step as i32);
        for (i, var) in self.vars.iter().enumerate() {
            let g = gs[i].affine(clip, 0.0).map_err(&t)?;
            let m = (self.m[i].affine(b1, 0.0).map_err(&t)? + g.affine(1.0 - b1, 0.0).map_err(&t)?).map_err(&t)?;
            let v = (self.v[i].affine(b2, 0.0).map_err(&t)?
                + g.sqr().and_then(|s| s.affine(1.0 - b2, 0.0)).map_err(&t)?)
            .map_err(&t)?;
            let update = m
                .affine(1.0 / bc1, 0.0)
                .and_then(|mh| mh.div(&v.affine(1.0 / bc2, 0.0)?.sqrt()?.affine(1.0, self.eps)?))
                .map_err(&t)?;
            let theta = var
                .as_tensor()
                .affine(1.0 - self.lr * self.weight_decay, 0.0)
                .and_then(|th| th - update.affine(self.lr, 0.0)?)
                .map_err(&t)?;
            var.set(&theta).map_err(&t)?;
            self.m[i] = m.detach();
            self.v[i] = v.detach();
        }
        Ok(norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn fcaf3d_adamw_minimises_a_quadratic_and_clips() {
        let x = Var::from_tensor(&Tensor::new(&[3f32, -2.0], &Device::Cpu).expect("t")).expect("v");
        let mut opt = AdamW::new(vec![x.clone()], 0.1, 0.0, 1.0);
        let mut first_norm = 0.0;
        for i in 0..200 {
            let loss = x.as_tensor().sqr().and_then(|s| s.sum_all()).expect("loss");
            let n = opt.backward_step(&loss).expect("step");
            if i == 0 {
                first_norm = n;
            }
        }
        assert!((first_norm - (36f64 + 16.0).sqrt()).abs() < 1e-4);
        let v = x.as_tensor().to_vec1::<f32>().expect("v");
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
        assert_eq!(opt.steps(), 200);
    }

    #[test]
    fn fcaf3d_adamw_moments_hold_no_graph() {
        // A gradient of `w · x` w.r.t. `x` is built from `w`, a variable: it tracks ops. Moments kept from it
        // would chain every step's graph (the 24 GB training run this test stands for).
        let x = Var::from_tensor(&Tensor::new(&[1f32, 2.0], &Device::Cpu).expect("t")).expect("v");
        let w = Var::from_tensor(&Tensor::new(&[3f32, 4.0], &Device::Cpu).expect("t")).expect("v");
        let mut opt = AdamW::new(vec![x.clone(), w.clone()], 0.01, 0.0, 10.0);
        for _ in 0..3 {
            let loss = x.as_tensor().mul(w.as_tensor()).and_then(|p| p.sqr()).and_then(|s| s.sum_all()).expect("loss");
            opt.backward_step(&loss).expect("step");
        }
        let (m, v) = opt.moments();
        assert!(m.iter().chain(v).all(|t| !t.track_op()));
    }
}
