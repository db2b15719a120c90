//! Weights files: safetensors with every trainable tensor and every norm's running statistics, the network's
//! [`NetworkConfig`] as JSON beside them (`NAME.safetensors` + `NAME.json`), and the optimiser state for resuming.
//!
//! Tensor names are those of [`Network::named_vars`]; a norm `N` adds `N.running_mean` and `N.running_var`.
//! Loading checks that every tensor the configuration needs is present with its exact shape, and refuses
//! extra ones, so a file from another configuration fails with the tensor named instead of silently loading.
//! Files are written to a temporary name and renamed, so an interrupted save leaves the old file intact.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use crate::error::LearnedError;
use crate::fcaf3d::AdamW;
use crate::network::{Network, NetworkConfig};
use interchange::write_atomic_with as write_atomic;

/// The config file beside a weights file: same stem, `.json`.
#[must_use]
pub fn config_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

fn ckpt_err(path: &Path, reason: impl Into<String>) -> LearnedError {
    LearnedError::Checkpoint { path: path.display().to_string(), reason: reason.into() }
}

/// The tensors a weights file holds for `model`: variables, then running statistics, by name.
fn model_tensors(model: &Network, dtype: DType) -> Result<HashMap<String, Tensor>, LearnedError> {
    let t = crate::tensors::tensor_err("checkpoint::model_tensors");
    let mut map = HashMap::new();
    for (name, var) in model.named_vars() {
        map.insert(name, var.as_tensor().to_dtype(dtype).map_err(&t)?);
    }
    for (name, norm) in model.named_norms() {
        let (mean, var) = norm.running_stats()?;
        map.insert(format!("{name}.running_mean"), mean.to_dtype(dtype).map_err(&t)?);
        map.insert(format!("{name}.running_var"), var.to_dtype(dtype).map_err(&t)?);
    }
    Ok(map)
}

/// Saves `model`'s weights to `path` (safetensors, f32, or f16 when `half` — half the size, for shipped
/// files) and its configuration to [`config_path`]`(path)`.
pub fn save_weights(model: &Network, path: &Path, half: bool) -> Result<(), LearnedError> {
    let tensors = model_tensors(model, if half { DType::F16 } else { DType::F32 })?;
    let config = serde_json::to_string_pretty(&model.config())?;
    let cfg_path = config_path(path);
    write_atomic(&cfg_path, |tmp| {
        std::fs::write(tmp, config + "\n")
            .map_err(|source| LearnedError::Io { path: tmp.display().to_string(), error: source })
    })?;
    write_atomic(path, |tmp| candle_core::safetensors::save(&tensors, tmp).map_err(|e| ckpt_err(path, e.to_string())))
}

/// Reads the configuration beside `weights` ([`config_path`]).
pub fn load_config(weights: &Path) -> Result<NetworkConfig, LearnedError> {
    let cfg_path = config_path(weights);
    let text = std::fs::read_to_string(&cfg_path)
        .map_err(|source| LearnedError::Io { path: cfg_path.display().to_string(), error: source })?;
    let config = NetworkConfig::from_json(&text).map_err(|e| ckpt_err(&cfg_path, format!("model config: {e}")))?;
    config.validate().map_err(|e| ckpt_err(&cfg_path, e.to_string()))?;
    Ok(config)
}

/// Loads a model from `weights` and the configuration beside it.
pub fn load_weights(weights: &Path) -> Result<Network, LearnedError> {
    let config = load_config(weights)?;
    let bytes = std::fs::read(weights)
        .map_err(|source| LearnedError::Io { path: weights.display().to_string(), error: source })?;
    load_weights_from_bytes(config, &bytes, weights)
}

/// Builds a model of `config` and fills it from safetensors `bytes` (`origin` names them in errors).
pub fn load_weights_from_bytes(config: NetworkConfig, bytes: &[u8], origin: &Path) -> Result<Network, LearnedError> {
    let model = Network::new(config)?;
    let mut file = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
        .map_err(|e| ckpt_err(origin, format!("not a safetensors file: {e}")))?;
    let mut take = |name: &str, shape: &[usize]| -> Result<Tensor, LearnedError> {
        let x = file.remove(name).ok_or_else(|| ckpt_err(origin, format!("tensor `{name}` is missing")))?;
        if x.dims() != shape {
            return Err(ckpt_err(
                origin,
                format!("tensor `{name}` has shape {:?}, the model needs {shape:?}", x.dims()),
            ));
        }
        let x = x.to_dtype(DType::F32).map_err(|e| ckpt_err(origin, format!("tensor `{name}`: {e}")))?;
        let finite = x
            .flatten_all()
            .and_then(|v| v.to_vec1::<f32>())
            .map_err(|e| ckpt_err(origin, e.to_string()))?
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(ckpt_err(origin, format!("tensor `{name}` holds NaN or infinite values")));
        }
        Ok(x)
    };
    for (name, var) in model.named_vars() {
        let x = take(&name, var.dims())?;
        var.set(&x).map_err(|e| ckpt_err(origin, format!("tensor `{name}`: {e}")))?;
    }
    for (name, norm) in model.named_norms() {
        let c = norm.gamma.elem_count();
        let mean = take(&format!("{name}.running_mean"), &[c])?;
        let var = take(&format!("{name}.running_var"), &[c])?;
        norm.set_running_stats(mean, var)?;
    }
    if let Some(extra) = file.keys().min() {
        return Err(ckpt_err(
            origin,
            format!("tensor `{extra}` is not part of this model configuration ({} unknown)", file.len()),
        ));
    }
    Ok(model)
}

/// Saves the optimiser's moments and step count (for `train --resume`) to `path` (safetensors).
pub fn save_optimizer(opt: &AdamW, path: &Path) -> Result<(), LearnedError> {
    let mut map = HashMap::new();
    let (m, v) = opt.moments();
    for (i, (m, v)) in m.iter().zip(v).enumerate() {
        map.insert(format!("m.{i:04}"), m.clone());
        map.insert(format!("v.{i:04}"), v.clone());
    }
    let step =
        Tensor::new(&[opt.steps() as f32], &Device::Cpu).map_err(crate::tensors::tensor_err("save_optimizer"))?;
    map.insert("step".into(), step);
    write_atomic(path, |tmp| candle_core::safetensors::save(&map, tmp).map_err(|e| ckpt_err(path, e.to_string())))
}

/// Restores what [`save_optimizer`] wrote into `opt` (built over the same model's variables).
pub fn load_optimizer(opt: &mut AdamW, path: &Path) -> Result<(), LearnedError> {
    let bytes =
        std::fs::read(path).map_err(|source| LearnedError::Io { path: path.display().to_string(), error: source })?;
    load_optimizer_from_bytes(opt, &bytes, path)
}

/// [`load_optimizer`] on the bytes of an optimiser file already read (`path` names it in errors).
pub fn load_optimizer_from_bytes(opt: &mut AdamW, bytes: &[u8], path: &Path) -> Result<(), LearnedError> {
    let mut file = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
        .map_err(|e| ckpt_err(path, format!("not a safetensors file: {e}")))?;
    let n = opt.num_vars();
    let mut m = Vec::with_capacity(n);
    let mut v = Vec::with_capacity(n);
    for i in 0..n {
        m.push(file.remove(&format!("m.{i:04}")).ok_or_else(|| ckpt_err(path, format!("moment m.{i:04} is missing")))?);
        v.push(file.remove(&format!("v.{i:04}")).ok_or_else(|| ckpt_err(path, format!("moment v.{i:04} is missing")))?);
    }
    let step = file
        .remove("step")
        .and_then(|s| s.to_vec1::<f32>().ok())
        .and_then(|s| s.first().copied())
        .ok_or_else(|| ckpt_err(path, "`step` is missing"))?;
    opt.restore(m, v, step as u64).map_err(|e| ckpt_err(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fcaf3d::scene::{synthetic_scene, SceneConfig};
    use crate::fcaf3d::{assign_for, fcaf3d_loss, voxelize, Fcaf3d, Fcaf3dConfig};
    use crate::sparse::CoordinateManager;

    fn tiny() -> Fcaf3dConfig {
        Fcaf3dConfig {
            channels: [8, 8, 8, 8],
            stem_channels: 8,
            head_channels: 8,
            blocks: [1, 1, 1, 1],
            ..Fcaf3dConfig::cpu()
        }
    }

    #[test]
    fn fcaf3d_weights_round_trip_bit_exact_and_refuse_other_shapes() {
        let dir = tempdir();
        let model = Fcaf3d::new(tiny()).expect("model");
        // One training pass so the running statistics are not the initial ones.
        let s = synthetic_scene(&SceneConfig::default(), 3).expect("scene");
        let pts: Vec<(u32, [f32; 3])> = s.points.iter().map(|p| (0, *p)).collect();
        let xs = voxelize(&pts, &s.colors, 0.01).expect("voxels");
        let levels = model.forward(&xs, &CoordinateManager::new(), true).expect("fwd");
        let t = assign_for(&model.config, &levels, std::slice::from_ref(&s.boxes)).expect("assign");
        let mut opt = AdamW::new(model.vars(), 1e-3, 1e-4, 10.0);
        opt.backward_step(&fcaf3d_loss(&levels, &t).expect("loss").total).expect("step");

        let path = dir.join("w.safetensors");
        let model = Network::Sparse(model);
        save_weights(&model, &path, false).expect("save");
        let back = load_weights(&path).expect("load");
        let (Network::Sparse(model), Network::Sparse(back)) = (&model, &back) else { panic!("not sparse") };
        let a = model.forward(&xs, &CoordinateManager::new(), false).expect("fwd");
        let b = back.forward(&xs, &CoordinateManager::new(), false).expect("fwd");
        let bits = |l: &[crate::fcaf3d::LevelOutput]| -> Vec<u32> {
            l.iter()
                .flat_map(|x| x.cls_logits.flatten_all().and_then(|v| v.to_vec1::<f32>()).expect("v"))
                .map(f32::to_bits)
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));

        // Half precision: the same tensors, smaller, outputs close.
        let half = dir.join("h.safetensors");
        let model = Network::Sparse(Fcaf3d::new(tiny()).expect("model"));
        save_weights(&model, &half, true).expect("save half");
        assert!(std::fs::metadata(&half).expect("meta").len() < std::fs::metadata(&path).expect("meta").len() * 6 / 10);
        load_weights(&half).expect("load half");

        // A file from another configuration names the first mismatching tensor.
        let other = Network::Sparse(Fcaf3d::new(Fcaf3dConfig { head_channels: 16, ..tiny() }).expect("model"));
        let other_path = dir.join("o.safetensors");
        save_weights(&other, &other_path, false).expect("save");
        std::fs::copy(config_path(&path), config_path(&other_path)).expect("copy config");
        let err = load_weights(&other_path).expect_err("wrong shapes").to_string();
        assert!(err.contains("shape") && err.contains("o.safetensors"), "{err}");
        // Not a safetensors file; no config beside it.
        std::fs::write(&other_path, b"not weights").expect("write");
        assert!(load_weights(&other_path).expect_err("garbage").to_string().contains("not a safetensors file"));
        assert!(load_weights(&dir.join("none.safetensors")).is_err());

        // Optimiser state round trip.
        let opt_path = dir.join("opt.safetensors");
        save_optimizer(&opt, &opt_path).expect("save opt");
        let mut opt2 = AdamW::new(back.vars(), 1e-3, 1e-4, 10.0);
        load_optimizer(&mut opt2, &opt_path).expect("load opt");
        assert_eq!(opt2.steps(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn tempdir() -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("fcaf3d-ckpt-{}-{:?}", std::process::id(), std::thread::current().id()));
        std::fs::create_dir_all(&d).expect("dir");
        d
    }
}
