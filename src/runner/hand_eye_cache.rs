//! Hand-eye estimates for eval episodes: the simulated calibration of `sim::hand_eye` (the paper's
//! eq. 1), run once per calibration seed and cached on disk, so a rerun of the same evaluation reuses the
//! same X̂ instead of rendering the checkerboard again, a calibration being the slowest step of a
//! short run (docs/benchmarks.md).
//!
//! The cache folder is `$LYCHEE_SIM_CACHE_DIR`, else `$XDG_CACHE_HOME/lychee-sim`, else
//! `$HOME/.cache/lychee-sim`; entries live under `handeye/`, named by the seed and a hash of the whole
//! calibration configuration and the crate version. A cached report is only a copy of what the run would
//! compute (same bytes), so deleting the folder changes timings, never results.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use sim::hand_eye::{run_hand_eye_calibration, HandEyeConfig, HandEyeReport};
use sim::robot::arm::Arm;

/// Bumped whenever the calibration procedure changes its results, so stale cache entries are not reused —
/// including changes of the sensor model it renders the checkerboard with (2: `CounterRng::normal_pair` noise).
pub const CALIBRATION_REVISION: u32 = 2;

/// The cache folder for hand-eye reports, if one can be named (see the module docs).
pub fn cache_dir() -> Option<PathBuf> {
    let from_env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    from_env("LYCHEE_SIM_CACHE_DIR")
        .or_else(|| from_env("XDG_CACHE_HOME").map(|p| p.join("lychee-sim")))
        .or_else(|| from_env("HOME").map(|p| p.join(".cache").join("lychee-sim")))
}

/// FNV-1a 64-bit hash (stable across runs and platforms, unlike `DefaultHasher`).
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// The cache file of a calibration `seed` under `cfg`.
pub fn cache_file(dir: &Path, cfg: &HandEyeConfig, seed: u64) -> PathBuf {
    let key = format!("{cfg:?}|{}|{CALIBRATION_REVISION}", env!("CARGO_PKG_VERSION"));
    dir.join("handeye").join(format!("seed{seed}-{:016x}.json", fnv1a64(key.as_bytes())))
}

/// Runs the calibration for `seed`, or reads its cached report. Returns the report and whether it came
/// from the cache. A cache that cannot be read or written is skipped with a warning, never an error.
pub fn calibrate_cached(
    arm: &Arm,
    cfg: &HandEyeConfig,
    seed: u64,
    cache: Option<&Path>,
) -> Result<(HandEyeReport, bool)> {
    let file = cache.map(|d| cache_file(d, cfg, seed));
    if let Some(f) = file.as_deref().filter(|f| f.exists()) {
        match HandEyeReport::read(f) {
            Ok(r) if r.seed == seed => return Ok((r, true)),
            Ok(_) => eprintln!("warning: {} holds another seed; recalibrating", f.display()),
            Err(e) => eprintln!("warning: ignoring unreadable cache entry: {e}"),
        }
    }
    let report =
        run_hand_eye_calibration(arm, cfg, seed).with_context(|| format!("hand-eye calibration, seed {seed}"))?;
    if let Some(f) = &file {
        let written = f
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .map_err(|e| e.to_string())
            .and_then(|()| report.write_report_to(f).map_err(|e| e.to_string()));
        if let Err(e) = written {
            eprintln!("warning: hand-eye cache {} not written: {e}", f.display());
        }
    }
    Ok((report, false))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_files_differ_by_seed_and_config() {
        let d = Path::new("/c");
        let a = HandEyeConfig::default();
        let b = HandEyeConfig::with_poses(12);
        assert_ne!(cache_file(d, &a, 1), cache_file(d, &a, 2));
        assert_ne!(cache_file(d, &a, 1), cache_file(d, &b, 1));
        assert_eq!(cache_file(d, &a, 1), cache_file(d, &HandEyeConfig::default(), 1));
    }
}
