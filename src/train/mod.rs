//! `lychee-sim train`: trains the Fcaf3d-lychee network ([`learned::fcaf3d`]) on scenes generated in-process
//! ([`samples`]), validates it every epoch with eval's own matching and F1, and writes safetensors checkpoints.
//!
//! Output folder:
//! - `samples/`: the cached training and validation scenes.
//! - `last.safetensors` (+ `.json` model config, `.optimizer.safetensors`) and `train_state.json`: the state
//!   after the last finished epoch, for `--resume`; `previous.safetensors` and `previous.optimizer.safetensors`:
//!   the epoch before, kept so that a run killed while saving resumes from the files its `train_state.json`
//!   names (by SHA-256).
//! - `MODEL.safetensors` (`fcaf3d-lychee` or `fcaf3d`, + `.json`, `.detector.json` with the score threshold): the
//!   epoch with the best validation F1, the file `eval --detector MODEL --weights` takes.
//! - `history.json`, `training_curve.svg` and `training_curve.png`: loss and validation F1 per epoch.
//! - `MODEL.record.json` ([`record`]): what made the best weights (their SHA-256, the sets, the recipe,
//!   each invocation's command, commit and wall time).
//!
//! Scenes without a cloud (the robot could not aim at them) are left out of training; validation scores
//! their targets as misses, as eval does.
//!
//! Same seed, same options, same thread count: same weights. (The fused sparse convolution is bit-identical
//! across thread counts, candle's reductions are not guaranteed to be.)

pub mod ablate;
pub mod bootstrap;
pub mod comparison;
pub mod curve;
pub mod epoch_record;
pub mod raster;
pub mod record;
pub mod samples;

pub use epoch_record::EpochRecord;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use learned::checkpoint::{
    load_config, load_optimizer_from_bytes, load_weights_from_bytes, save_optimizer, save_weights,
};
use learned::fcaf3d::{AdamW, LossFigures, TrainConfig};
use learned::learned_detector::{DetectorSettings, LearnedDetector};
use learned::network::{Network, NetworkConfig};
use scenes::OcclusionLevel;

use crate::metrics::{match_scene, score, ScoredDetection, ScoredTarget};
use crate::runner::RunContext;
use samples::{load_or_generate, CloudInput, Sample, Split};

/// The score thresholds the validation tries (the best by overall F1 is kept with the weights). Down to 0.01,
/// FCAF3D's own candidate threshold: small training budgets leave the network under-confident.
pub const SCORE_THRESHOLDS: [f32; 22] = [
    0.01, 0.02, 0.03, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85,
    0.9, 0.95,
];

/// What `lychee-sim train` is asked to do.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The model's name ([`crate::detectors::LEARNED_NAMES`]): the best weights are `out/NAME.safetensors`.
    pub model_name: String,
    /// The model configuration (a preset by default).
    pub model: NetworkConfig,
    /// The recipe.
    pub recipe: TrainConfig,
    /// Training scenes.
    pub train_scenes: usize,
    /// Validation scenes.
    pub val_scenes: usize,
    /// Output folder.
    pub out: PathBuf,
    /// Continue from `out/last.safetensors` and `train_state.json`.
    pub resume: bool,
    /// Progress bars on stderr.
    pub progress: bool,
    /// Stop (resumably) after this many epochs of this invocation, e.g. to fit a cluster job's time limit.
    pub stop_after_epochs: Option<usize>,
    /// Where the scenes are cached (default `out/samples`; `ablate` shares one cache between its rows).
    pub samples_dir: Option<PathBuf>,
    /// Which pipeline cloud the network is given.
    pub input: CloudInput,
    /// Train on the scenes of this `lychee-sim generate` set (all its complete scenes) instead of
    /// `train_scenes` generated in-process.
    pub train_from_set: Option<PathBuf>,
    /// Validate on the scenes of this generated set instead of `val_scenes` generated in-process.
    pub val_from_set: Option<PathBuf>,
}

/// `train_state.json`: where a resumed run continues.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// Epochs finished.
    pub epochs_done: usize,
    /// The run's recipe (a resume must use the same).
    pub recipe: TrainConfig,
    /// Training and validation scene counts.
    pub scenes: [usize; 2],
    /// Per-epoch figures so far.
    pub history: Vec<EpochRecord>,
    /// Best epoch so far (1-based) by validation F1; 0: none.
    pub best_epoch: usize,
    /// The checkpoint files this state belongs to (absent in states written before they were recorded).
    #[serde(default)]
    pub checkpoint: Option<CheckpointSums>,
}

/// SHA-256 of a checkpoint's weight and optimiser files: which of `last.*` / `previous.*` a state belongs to.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CheckpointSums {
    /// Of `NAME.safetensors`.
    pub weights_sha256: String,
    /// Of `NAME.optimizer.safetensors`.
    pub optimizer_sha256: String,
}

/// The checkpoint files that are rotated (`last` → `previous`), by suffix: weights and optimiser state. (The
/// model config beside the weights, `last.json`, is the run's and does not change.)
const ROTATED: [&str; 2] = [".safetensors", ".optimizer.safetensors"];

/// The bytes of `last{suffix}` or, failing that, `previous{suffix}` in `dir` whose SHA-256 is `want` (any
/// `last{suffix}` when the state records no sums).
fn checkpoint_file(dir: &Path, suffix: &str, want: Option<&str>) -> Result<(PathBuf, Vec<u8>)> {
    for name in ["last", "previous"] {
        let path = dir.join(format!("{name}{suffix}"));
        match (std::fs::read(&path), want) {
            (Ok(bytes), None) => return Ok((path, bytes)),
            (Ok(bytes), Some(w)) if crate::generate::manifest::sha256_hex(&bytes) == w => return Ok((path, bytes)),
            (Err(e), None) => return Err(e).with_context(|| format!("--resume: reading {}", path.display())),
            _ => {}
        }
    }
    anyhow::bail!("--resume: neither last{suffix} nor previous{suffix} in {} is the file train_state.json names (SHA-256 differs)", dir.display())
}

/// Fault-injection hook of the reliability tests: `LYCHEE_SIM_FAULT=train-save:EPOCH:STEP` aborts the process
/// (no destructors, like a kill) at `STEP` of epoch `EPOCH`'s checkpoint save.
fn fault_point(epoch: usize, step: &str) {
    if std::env::var("LYCHEE_SIM_FAULT").is_ok_and(|v| v == format!("train-save:{epoch}:{step}")) {
        eprintln!("train: fault injected at {step} of epoch {epoch}'s save");
        std::process::abort();
    }
}

/// `det`'s detections of `sample`'s cloud, as the scorer sees them.
pub fn scored_detections(det: &LearnedDetector, sample: &Sample) -> Result<Vec<ScoredDetection>> {
    detections_as_scored(sample, |cloud| {
        det.detect(cloud).with_context(|| format!("scene seed {}", sample.record.seed))
    })
}

/// The detections of `det` on one sample (none without a cloud: a scene the robot could not aim at).
///
/// # Errors
/// When the detector fails.
pub fn scene_detections(det: &crate::detectors::SceneDetector, sample: &Sample) -> Result<Vec<ScoredDetection>> {
    detections_as_scored(sample, |cloud| det.detect(cloud, sample.record.seed))
}

/// What `detect` finds in `sample`'s cloud, as the scorer sees it. A scene the robot could not aim at has no
/// cloud: nothing to detect, its targets are misses.
fn detections_as_scored(
    sample: &Sample,
    detect: impl FnOnce(&detector::ObservedCloud) -> Result<Vec<detector::Detection>>,
) -> Result<Vec<ScoredDetection>> {
    if sample.cloud.is_empty() {
        return Ok(Vec::new());
    }
    Ok(detect(&detector::ObservedCloud::from_cloud(&sample.cloud)?)?
        .iter()
        .map(|d| ScoredDetection { picking_point: glam::Vec3::from_array(d.picking_point_in_base), score: d.score })
        .collect())
}

/// The validation of `det`'s network: the best threshold of [`SCORE_THRESHOLDS`] by overall F1, that F1, and
/// the per-level F1 there (`det.min_score` is not used: every threshold is tried).
pub fn validate(
    det: &LearnedDetector,
    val: &[Sample],
    radius_m: f32,
) -> Result<(f32, f64, std::collections::BTreeMap<String, f64>)> {
    let all: Vec<Vec<ScoredDetection>> = val.iter().map(|s| scored_detections(det, s)).collect::<Result<_>>()?;
    let targets: Vec<_> = val.iter().map(Sample::scored_targets).collect();
    Ok(best_threshold(&targets, &all, radius_m))
}

/// The threshold of [`SCORE_THRESHOLDS`] with the best overall F1 of `detections[k]` against `targets[k]`
/// (eval's matching within `radius_m`), that F1 (0 when none matches), and the per-level F1 there.
#[must_use]
pub fn best_threshold(
    targets: &[Vec<ScoredTarget>],
    detections: &[Vec<ScoredDetection>],
    radius_m: f32,
) -> (f32, f64, std::collections::BTreeMap<String, f64>) {
    let mut best = (SCORE_THRESHOLDS[0], -1.0, Default::default());
    for &t in &SCORE_THRESHOLDS {
        let matches: Vec<_> = targets
            .iter()
            .zip(detections)
            .map(|(tg, d)| {
                let kept: Vec<ScoredDetection> = d.iter().copied().filter(|x| x.score >= t).collect();
                match_scene(tg, &kept, radius_m)
            })
            .collect();
        let s = score(&matches);
        if s.overall.f1 > best.1 {
            best = (t, s.overall.f1, s.levels.iter().map(|(k, v)| (k.clone(), v.f1)).collect());
        }
    }
    (best.0, best.1.max(0.0), best.2)
}

/// Runs the training; returns the history.
pub fn train(ctx: &RunContext, opts: &TrainOptions) -> Result<Vec<EpochRecord>> {
    opts.recipe.validate().context("training recipe")?;
    opts.model.validate().context("model config")?;
    if (opts.train_scenes == 0 && opts.train_from_set.is_none())
        || (opts.val_scenes == 0 && opts.val_from_set.is_none())
    {
        anyhow::bail!("--scenes and --val-scenes must be at least 1");
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let seed = opts.recipe.seed;
    let samples_dir = opts.samples_dir.clone().unwrap_or_else(|| opts.out.join("samples"));
    let t0 = Instant::now();
    // The bar counts the scenes generated in-process (or read from the cache); a set's scenes load quickly.
    let in_process = |set: &Option<PathBuf>, n: usize| if set.is_some() { 0 } else { n };
    let bar = crate::progress::bar(
        opts.progress,
        in_process(&opts.train_from_set, opts.train_scenes) + in_process(&opts.val_from_set, opts.val_scenes),
        "scenes",
        "train",
    );
    let tick = || bar.inc(1);
    let train_set = match &opts.train_from_set {
        Some(dir) => samples::load_set(ctx, dir, opts.input, &|| {}).context("--from-set")?,
        None => load_or_generate(ctx, seed, Split::Train, opts.train_scenes, opts.input, &samples_dir, &tick)?,
    };
    let val_set = match &opts.val_from_set {
        Some(dir) => samples::load_set(ctx, dir, opts.input, &|| {}).context("--val-from-set")?,
        None => load_or_generate(ctx, seed, Split::Val, opts.val_scenes, opts.input, &samples_dir, &tick)?,
    };
    bar.finish_and_clear();
    // What a resumed run must match: the scenes actually used (a set's count when read from one).
    let scene_counts = [train_set.len(), val_set.len()];
    // Scenes the robot could not aim at have no cloud: nothing to learn from (validation keeps them, as misses).
    let train_samples: Vec<_> =
        train_set.iter().filter(|s| !s.cloud.is_empty()).map(|s| s.train_sample(opts.model.train_box())).collect();
    if train_samples.is_empty() {
        anyhow::bail!("none of the {} training scenes has a cloud (the robot aimed at none)", train_set.len());
    }
    let n_boxes: usize = train_samples.iter().map(|s| s.boxes.len()).sum();
    eprintln!(
        "train: {} training scenes ({n_boxes} boxes; {} without a cloud left out), {} validation scenes ready in {:.0} s",
        train_samples.len(),
        train_set.len() - train_samples.len(),
        val_set.len(),
        t0.elapsed().as_secs_f64()
    );

    let provenance = crate::provenance::Provenance::of_this_run();
    let sources = [
        record::SplitSource::of(opts.train_from_set.as_deref(), seed, train_set.len())?,
        record::SplitSource::of(opts.val_from_set.as_deref(), seed, val_set.len())?,
    ];
    let last = opts.out.join("last.safetensors");
    let last_opt = opts.out.join("last.optimizer.safetensors");
    let state_path = opts.out.join("train_state.json");
    let best_path = opts.out.join(format!("{}.safetensors", opts.model_name));
    let (model, mut opt, mut state) = if opts.resume {
        let text = std::fs::read_to_string(&state_path)
            .with_context(|| format!("--resume: reading {}", state_path.display()))?;
        let state: TrainState =
            serde_json::from_str(&text).with_context(|| format!("{}: not a training state", state_path.display()))?;
        if state.recipe != opts.recipe || state.scenes != scene_counts {
            anyhow::bail!(
                "--resume: {} was trained with other options (recipe or scene counts differ)",
                state_path.display()
            );
        }
        // A run killed while saving epoch k + 1 left the state of epoch k: its files may be `previous.*` then.
        let sums = state.checkpoint.as_ref();
        if load_config(&last)? != opts.model {
            anyhow::bail!("--resume: {} has another model configuration", last.display());
        }
        let (weights, bytes) = checkpoint_file(&opts.out, ROTATED[0], sums.map(|s| s.weights_sha256.as_str()))?;
        let model = load_weights_from_bytes(opts.model.clone(), &bytes, &weights)?;
        let (optimizer, bytes) = checkpoint_file(&opts.out, ROTATED[1], sums.map(|s| s.optimizer_sha256.as_str()))?;
        let mut opt = AdamW::new(model.vars(), opts.recipe.lr, opts.recipe.weight_decay, opts.recipe.max_grad_norm);
        load_optimizer_from_bytes(&mut opt, &bytes, &optimizer)?;
        eprintln!("train: resuming after epoch {}", state.epochs_done);
        (model, opt, state)
    } else {
        let model = Network::new(opts.model.clone())?;
        let opt = AdamW::new(model.vars(), opts.recipe.lr, opts.recipe.weight_decay, opts.recipe.max_grad_norm);
        let state = TrainState {
            epochs_done: 0,
            recipe: opts.recipe.clone(),
            scenes: scene_counts,
            history: Vec::new(),
            best_epoch: 0,
            checkpoint: None,
        };
        (model, opt, state)
    };
    // The network lives in its detector (min_score 0: validation tries every threshold); training updates its
    // variables in place.
    let inference = opts.model.inference();
    let det = LearnedDetector { network: model, inference: inference.clone(), min_score: 0.0 };
    let model = &det.network;
    eprintln!("train: model {} parameters", model.num_parameters());
    let epochs_before = state.epochs_done;
    let write_record = |state: &TrainState| -> Result<()> {
        if state.best_epoch == 0 {
            return Ok(());
        }
        let path = record::record_path(&best_path);
        // A resumed run keeps the invocations before it (each writes its own entry, replaced as it goes on).
        let mut invocations = match record::TrainingRecord::read(&path)? {
            Some(r) => r.invocations.into_iter().filter(|i| i.provenance != provenance).collect(),
            None => Vec::new(),
        };
        invocations.push(record::Invocation {
            provenance: provenance.clone(),
            epochs_before,
            epochs_after: state.epochs_done,
            wall_s: t0.elapsed().as_secs_f64(),
        });
        let best = &state.history[state.best_epoch - 1];
        record::TrainingRecord {
            model: opts.model_name.clone(),
            detector_weights_sha256: crate::detectors::learned_detector_sha256(&best_path)?,
            detector_weights_sha256_covers: crate::detectors::LEARNED_SHA256_COVERS.to_string(),
            best_epoch: state.best_epoch,
            val_f1_best: best.val_f1,
            min_score: best.val_threshold,
            recipe: state.recipe.clone(),
            train: sources[0].clone(),
            val: sources[1].clone(),
            invocations,
        }
        .write(&path)
    };

    let batch = opts.recipe.batch_size;
    let steps_per_epoch = train_samples.len().div_ceil(batch);
    let last_epoch =
        opts.stop_after_epochs.map_or(opts.recipe.epochs, |n| (state.epochs_done + n).min(opts.recipe.epochs));
    for epoch in state.epochs_done..last_epoch {
        opt.lr = opts.recipe.lr_at_epoch(epoch);
        let mut order: Vec<usize> = (0..train_samples.len()).collect();
        order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(scenes::rng::derive_seed(
            seed,
            epoch as u64,
            "train/order",
        )));
        let bar = crate::progress::bar(
            opts.progress,
            steps_per_epoch,
            "steps",
            &format!("epoch {}/{}", epoch + 1, opts.recipe.epochs),
        );
        let te = Instant::now();
        let (mut sums, mut n, mut pos_per_box, mut n_pb) = ([0f64; 6], 0usize, 0f64, 0usize);
        for (step, chunk) in order.chunks(batch).enumerate() {
            let augmented: Vec<_> = chunk
                .iter()
                .map(|&i| {
                    let aug_seed =
                        scenes::rng::derive_seed(seed, (epoch * train_samples.len() + i) as u64, "train/augment");
                    opts.recipe.augmentation.apply(&train_samples[i], aug_seed)
                })
                .collect();
            let refs: Vec<_> = augmented.iter().collect();
            let st =
                model.train_step(&mut opt, &refs).with_context(|| format!("epoch {} step {}", epoch + 1, step + 1))?;
            let l = &st.losses;
            for (s, v) in sums.iter_mut().zip([l.loss, l.focal, l.centerness, l.bbox, l.seg, l.vote]) {
                *s += f64::from(v);
            }
            n += 1;
            if st.n_boxes > 0 {
                pos_per_box += st.n_pos as f64 / st.n_boxes as f64;
                n_pb += 1;
            }
            bar.set_message(format!("loss {:.3}", sums[0] / n as f64));
            bar.inc(1);
        }
        bar.finish_and_clear();
        let steps_s = te.elapsed().as_secs_f64();
        let tv = Instant::now();
        let (threshold, f1, levels) = validate(&det, &val_set, ctx.scenario.match_radius_m)?;
        let mean = |i: usize| (sums[i] / n.max(1) as f64) as f32;
        let rec = EpochRecord {
            epoch: epoch + 1,
            lr: opt.lr,
            losses: LossFigures {
                loss: mean(0),
                focal: mean(1),
                centerness: mean(2),
                bbox: mean(3),
                seg: mean(4),
                vote: mean(5),
            },
            positives_per_box: (pos_per_box / n_pb.max(1) as f64) as f32,
            val_threshold: threshold,
            val_f1: f1,
            val_f1_levels: levels,
            scenes_per_s: train_samples.len() as f64 / steps_s.max(1e-9),
            val_s: tv.elapsed().as_secs_f64(),
        };
        let l = &rec.losses;
        let parts = match &opts.model {
            NetworkConfig::Sparse(_) => format!(
                "focal {:.3}, centerness {:.3}, regression {:.3}, segmentation {:.3}",
                l.focal, l.centerness, l.bbox, l.seg
            ),
            NetworkConfig::VoteNet(_) => {
                format!("objectness {:.3}, vote {:.3}, centre and size {:.3}", l.focal, l.vote, l.bbox)
            }
        };
        eprintln!(
            "epoch {}/{}: loss {:.3} ({parts}), {:.1} positives/box, val F1 {:.3} at score ≥ {:.2} ({}), {:.2} scenes/s",
            rec.epoch,
            opts.recipe.epochs,
            rec.losses.loss,
            rec.positives_per_box,
            rec.val_f1,
            rec.val_threshold,
            OcclusionLevel::SCORED.iter().map(|l| format!("{} {:.3}", l.name(), rec.val_f1_levels.get(l.name()).copied().unwrap_or(0.0))).collect::<Vec<_>>().join(", "),
            rec.scenes_per_s
        );
        let is_best = state.history.iter().all(|h| rec.val_f1 > h.val_f1);
        state.history.push(rec.clone());
        state.epochs_done = epoch + 1;
        if is_best {
            state.best_epoch = epoch + 1;
            save_weights(model, &best_path, false)?;
            let settings = DetectorSettings { inference: inference.clone(), min_score: rec.val_threshold };
            interchange::write_atomic(
                &DetectorSettings::path(&best_path),
                (serde_json::to_string_pretty(&settings)? + "\n").as_bytes(),
            )?;
        }
        // The state on disk names its checkpoint by SHA-256 and that checkpoint survives until the next state
        // is written: `last.*` becomes `previous.*`, the new `last.*` is written, then the state.
        fault_point(epoch + 1, "start");
        for suffix in ROTATED {
            let (cur, prev) = (opts.out.join(format!("last{suffix}")), opts.out.join(format!("previous{suffix}")));
            if cur.exists() {
                std::fs::rename(&cur, &prev)
                    .with_context(|| format!("cannot rename {} to {}", cur.display(), prev.display()))?;
            }
        }
        fault_point(epoch + 1, "rotated");
        save_weights(model, &last, false)?;
        fault_point(epoch + 1, "weights");
        save_optimizer(&opt, &last_opt)?;
        fault_point(epoch + 1, "optimizer");
        let sum = |path: &Path| std::fs::read(path).map(|b| crate::generate::manifest::sha256_hex(&b));
        state.checkpoint = Some(CheckpointSums {
            weights_sha256: sum(&last).with_context(|| format!("cannot read back {}", last.display()))?,
            optimizer_sha256: sum(&last_opt).with_context(|| format!("cannot read back {}", last_opt.display()))?,
        });
        interchange::write_atomic(&state_path, (serde_json::to_string_pretty(&state)? + "\n").as_bytes())?;
        fault_point(epoch + 1, "state");
        write_history(&opts.out, &state)?;
        write_record(&state)?;
    }
    // Again after the loop: a run killed between its state and its history gets its history back on resume.
    write_history(&opts.out, &state)?;
    Ok(state.history)
}

fn write_history(out: &Path, state: &TrainState) -> Result<()> {
    interchange::write_atomic(
        &out.join("history.json"),
        (serde_json::to_string_pretty(&state.history)? + "\n").as_bytes(),
    )?;
    let svg = curve::training_curve_svg(&state.history, state.best_epoch)?;
    interchange::write_atomic(&out.join("training_curve.svg"), svg.as_bytes())?;
    let png = curve::training_curve_png(&state.history, state.best_epoch)?;
    interchange::write_atomic(&out.join("training_curve.png"), &png)?;
    Ok(())
}
