//! `lychee-sim ablate`: the paper's Table 2 on our data, scaled to a base configuration (by default the
//! `cpu` preset) — voxel downsampling none vs the scenario's, SE off vs on, layer-4 channels 2× layer 3 (the
//! paper's 512 vs 256) — and the plain FCAF3D row of Table 1 (no SE, layer 4 at 2×, FCAF3D's coarsest-first
//! head from stride 8 with its assigner's 27 locations). Every row is trained with the same recipe on the same
//! cached training scenes, its epoch and score threshold chosen on the validation scenes, and scored on
//! held-out test scenes with eval's matching.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use learned::fcaf3d::Fcaf3dConfig;
use learned::learned_detector::LearnedDetector;
use learned::network::NetworkConfig;
use scenes::OcclusionLevel;

use super::bootstrap::{f1_ci95, paired_f1_difference, SceneCounts, BOOTSTRAP_RESAMPLES};
use super::samples::{load_or_generate, CloudInput, Sample, Split};
use super::{scored_detections, train, TrainOptions, TrainState};
use crate::metrics::{match_scene, score, SceneMatch};
use crate::runner::RunContext;

/// One row of the ablation: a name, what it changes, the model and its input.
#[derive(Clone, Debug)]
pub struct AblationRow {
    /// Short name (also its folder under OUT).
    pub name: &'static str,
    /// What differs from the base, in the paper's terms.
    pub change: &'static str,
    /// The model.
    pub model: Fcaf3dConfig,
    /// The pipeline cloud it is given.
    pub input: CloudInput,
}

/// The rows built from `base` (Fcaf3d-lychee at the base widths: SE on, layer 4 as wide as layer 3, voxels).
#[must_use]
pub fn rows(base: &Fcaf3dConfig) -> Vec<AblationRow> {
    let wide4 = |c: &Fcaf3dConfig| Fcaf3dConfig {
        channels: [c.channels[0], c.channels[1], c.channels[2], 2 * c.channels[2]],
        ..c.clone()
    };
    vec![
        AblationRow { name: "fcaf3d-lychee", change: "SE on, layer 4 = layer 3, 1 cm voxels (the paper's choice)", model: base.clone(), input: CloudInput::Voxelised },
        AblationRow { name: "no-voxel", change: "no voxel downsampling of the stitched cloud", model: base.clone(), input: CloudInput::Stitched },
        AblationRow { name: "no-se", change: "squeeze-excitation off", model: Fcaf3dConfig { se: false, ..base.clone() }, input: CloudInput::Voxelised },
        AblationRow { name: "layer4-2x", change: "layer 4 at 2× layer 3 (the paper's 512 vs 256)", model: wide4(base), input: CloudInput::Voxelised },
        AblationRow {
            name: "no-aux-seg",
            change: "no auxiliary organ segmentation head (the simulator's labels unused)",
            model: Fcaf3dConfig { seg_classes: 0, ..base.clone() },
            input: CloudInput::Voxelised,
        },
        AblationRow {
            name: "fcaf3d-plain",
            change: "plain FCAF3D: no SE, layer 4 at 2×, head from stride 8, box targets with the 27-location assigner, no segmentation",
            model: Fcaf3dConfig::fcaf3d(base),
            input: CloudInput::Voxelised,
        },
    ]
}

/// The measured figures of one row.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AblationResult {
    /// Row name.
    pub name: String,
    /// What it changes.
    pub change: String,
    /// Trainable parameters.
    pub parameters: usize,
    /// The epoch chosen on validation (1-based).
    pub best_epoch: usize,
    /// The score threshold chosen on validation.
    pub threshold: f32,
    /// Validation F1 there.
    pub val_f1: f64,
    /// Test F1, overall.
    pub test_f1: f64,
    /// The 95 % interval of the overall test F1: percentiles 2.5 and 97.5 of [`BOOTSTRAP_RESAMPLES`] resamples
    /// of the test scenes with replacement.
    #[serde(default)]
    pub test_f1_ci95: [f64; 2],
    /// Test precision and recall, overall.
    pub test_precision: f64,
    /// Test recall, overall.
    pub test_recall: f64,
    /// Test F1 per level.
    pub test_f1_levels: BTreeMap<String, f64>,
    /// Scenes the row was trained, validated and tested on.
    #[serde(default)]
    pub scenes: [usize; 3],
    /// Training time, seconds: every epoch's steps and validation (from the row's history, over however many
    /// invocations trained it; making or loading the scenes is not counted).
    pub train_s: f64,
    /// Mean inference time per test scene, milliseconds.
    pub inference_ms: f64,
}

/// What `lychee-sim ablate` is asked to do: the recipe and scene counts every row shares.
#[derive(Clone, Debug)]
pub struct AblateOptions {
    /// The base options (model = the base configuration; `out` = the ablation folder; `resume` and
    /// `stop_after_epochs` apply to the ablation as a whole, see [`ablate`]).
    pub base: TrainOptions,
    /// Held-out test scenes generated in-process (`train/test` seeds).
    pub test_scenes: usize,
    /// Test on the scenes of this `lychee-sim generate` set instead of `test_scenes` generated in-process.
    pub test_from_set: Option<PathBuf>,
    /// Only these rows (by name); empty: all.
    pub only: Vec<String>,
}

/// `OUT/ROW/test_scenes.json`: a row's per-scene test counts.
fn scene_counts_path(row_out: &Path) -> PathBuf {
    row_out.join("test_scenes.json")
}

/// Runs the rows; writes `OUT/ablation.json`, `OUT/ablation.md` and `OUT/ROW/test_scenes.json`; returns the
/// results of every row finished so far.
///
/// With `base.resume`, rows already in `OUT/ablation.json` are kept (its recipe, base model and sets must be
/// this call's) and a row with a `train_state.json` continues its training. With `base.stop_after_epochs` the
/// call stops, resumably, once it has trained that many epochs over all its rows.
pub fn ablate(ctx: &RunContext, opts: &AblateOptions) -> Result<Vec<AblationResult>> {
    let NetworkConfig::Sparse(base) = &opts.base.model else {
        anyhow::bail!("ablate varies Fcaf3d-lychee, a sparse detector; its base model is VoteNet");
    };
    let all = rows(base);
    let unknown: Vec<&String> =
        opts.only.iter().filter(|n| n.as_str() != BASELINE_ROW && !all.iter().any(|r| r.name == n.as_str())).collect();
    if !unknown.is_empty() {
        anyhow::bail!(
            "unknown ablation row(s) {unknown:?} (rows: {}, {BASELINE_ROW})",
            all.iter().map(|r| r.name).collect::<Vec<_>>().join(", ")
        );
    }
    let chosen = |name: &str| opts.only.is_empty() || opts.only.iter().any(|n| n == name);
    let samples_dir = opts.base.out.join("samples");
    let load_test = |input: CloudInput| -> Result<Vec<Sample>> {
        match &opts.test_from_set {
            Some(dir) => super::samples::load_set(ctx, dir, input, &|| {}).context("--test-from-set"),
            None => {
                load_or_generate(ctx, opts.base.recipe.seed, Split::Test, opts.test_scenes, input, &samples_dir, &|| {})
            }
        }
    };
    if let Some(dir) = &opts.test_from_set {
        // Every row must be scored on the same scenes: a set still being made (or interrupted) would not give them.
        if !dir.join("manifest.json").is_file() {
            anyhow::bail!(
                "--test-from-set {}: no manifest.json, so the set is incomplete (run its `generate` command again to finish it)",
                dir.display()
            );
        }
    }
    let setup = setup_json(opts);
    let mut results = if opts.base.resume { kept_results(opts, &setup)? } else { Vec::new() };
    let mut epochs_left = opts.base.stop_after_epochs;
    let mut stopped = false;
    for row in all.iter().filter(|r| chosen(r.name)) {
        if results.iter().any(|r: &AblationResult| r.name == row.name) {
            eprintln!("ablate: row `{}` kept from {}", row.name, opts.base.out.join("ablation.json").display());
            continue;
        }
        if epochs_left == Some(0) {
            eprintln!("ablate: stopped before row `{}` (--stop-after); continue with --resume", row.name);
            stopped = true;
            break;
        }
        eprintln!("ablate: row `{}` ({})", row.name, row.change);
        let row_out = opts.base.out.join(row.name);
        let state_path = row_out.join("train_state.json");
        let resume = opts.base.resume && state_path.exists();
        let before = if resume { read_state(&state_path)?.epochs_done } else { 0 };
        let row_opts = TrainOptions {
            // Every row is a variant of Fcaf3d-lychee, its weights named so (`fcaf3d-plain` included).
            model_name: crate::detectors::LEARNED_NAME.to_string(),
            model: NetworkConfig::Sparse(row.model.clone()),
            out: row_out.clone(),
            samples_dir: Some(samples_dir.clone()),
            input: row.input,
            resume,
            stop_after_epochs: epochs_left,
            ..opts.base.clone()
        };
        let history = train(ctx, &row_opts)?;
        if let Some(left) = &mut epochs_left {
            *left = left.saturating_sub(history.len() - before);
        }
        if history.len() < opts.base.recipe.epochs {
            eprintln!(
                "ablate: row `{}` stopped after epoch {} of {} (--stop-after); continue with --resume",
                row.name,
                history.len(),
                opts.base.recipe.epochs
            );
            stopped = true;
            break;
        }
        let best = history.iter().max_by(|a, b| a.val_f1.total_cmp(&b.val_f1).then(b.epoch.cmp(&a.epoch))).cloned();
        let Some(best) = best else { anyhow::bail!("row `{}` trained no epoch", row.name) };
        let weights: PathBuf = row_out.join("fcaf3d-lychee.safetensors");
        let det = LearnedDetector::load(&weights)?;
        let test = load_test(row.input)?;
        let ti = Instant::now();
        let matches: Vec<_> = test
            .iter()
            .map(|s: &Sample| -> Result<_> {
                Ok(match_scene(&s.scored_targets(), &scored_detections(&det, s)?, ctx.scenario.match_radius_m))
            })
            .collect::<Result<_>>()?;
        let inference_ms = ti.elapsed().as_secs_f64() * 1e3 / test.len().max(1) as f64;
        let counts: Vec<SceneCounts> =
            test.iter().zip(&matches).map(|(s, m)| SceneCounts::of(s.record.seed, m)).collect();
        interchange::write_atomic(&scene_counts_path(&row_out), (serde_json::to_string(&counts)? + "\n").as_bytes())?;
        let state = read_state(&state_path)?;
        // Steps plus validation of every epoch, whichever invocations ran them.
        let train_s: f64 = history.iter().map(|h| state.scenes[0] as f64 / h.scenes_per_s.max(1e-9) + h.val_s).sum();
        let sc = score(&matches);
        results.push(AblationResult {
            name: row.name.to_string(),
            change: row.change.to_string(),
            parameters: det.network.num_parameters(),
            best_epoch: best.epoch,
            threshold: best.val_threshold,
            val_f1: best.val_f1,
            test_f1: sc.overall.f1,
            test_f1_ci95: f1_ci95(&counts),
            test_precision: sc.overall.precision,
            test_recall: sc.overall.recall,
            test_f1_levels: sc.levels.iter().map(|(k, v)| (k.clone(), v.f1)).collect(),
            scenes: [state.scenes[0], state.scenes[1], test.len()],
            train_s,
            inference_ms,
        });
        sort_rows(&all, &mut results);
        // Written after every row, so a long ablation shows its progress and keeps what it finished.
        write_results(opts, &setup, &results)?;
    }
    if !stopped && chosen(BASELINE_ROW) && !results.iter().any(|r| r.name == BASELINE_ROW) {
        eprintln!("ablate: row `{BASELINE_ROW}` (the geometric baseline, not trained)");
        let val = match &opts.base.val_from_set {
            Some(dir) => super::samples::load_set(ctx, dir, CloudInput::Voxelised, &|| {}).context("--val-from-set")?,
            None => load_or_generate(
                ctx,
                opts.base.recipe.seed,
                Split::Val,
                opts.base.val_scenes,
                CloudInput::Voxelised,
                &samples_dir,
                &|| {},
            )?,
        };
        let test = load_test(CloudInput::Voxelised)?;
        let det = crate::detectors::SceneDetector::from_name(BASELINE_ROW, std::time::Duration::MAX, None)?;
        let matches = |set: &[Sample]| -> Result<Vec<SceneMatch>> {
            set.iter()
                .map(|s| {
                    let found = super::scene_detections(&det, s)?;
                    Ok(match_scene(&s.scored_targets(), &found, ctx.scenario.match_radius_m))
                })
                .collect()
        };
        let val_f1 = score(&matches(&val)?).overall.f1;
        let ti = Instant::now();
        let test_matches = matches(&test)?;
        let inference_ms = ti.elapsed().as_secs_f64() * 1e3 / test.len().max(1) as f64;
        let counts: Vec<SceneCounts> =
            test.iter().zip(&test_matches).map(|(s, m)| SceneCounts::of(s.record.seed, m)).collect();
        let row_out = opts.base.out.join(BASELINE_ROW);
        std::fs::create_dir_all(&row_out).with_context(|| format!("creating {}", row_out.display()))?;
        interchange::write_atomic(&scene_counts_path(&row_out), (serde_json::to_string(&counts)? + "\n").as_bytes())?;
        let sc = score(&test_matches);
        results.push(AblationResult {
            name: BASELINE_ROW.to_string(),
            change: "the geometric baseline (eval's default detector), not trained".to_string(),
            parameters: 0,
            best_epoch: 0,
            threshold: 0.0,
            val_f1,
            test_f1: sc.overall.f1,
            test_f1_ci95: f1_ci95(&counts),
            test_precision: sc.overall.precision,
            test_recall: sc.overall.recall,
            test_f1_levels: sc.levels.iter().map(|(k, v)| (k.clone(), v.f1)).collect(),
            scenes: [0, val.len(), test.len()],
            train_s: 0.0,
            inference_ms,
        });
        sort_rows(&all, &mut results);
        write_results(opts, &setup, &results)?;
    }
    Ok(results)
}

/// Rows in the table's order whatever order they were run in, the baseline last.
fn sort_rows(all: &[AblationRow], results: &mut [AblationResult]) {
    results.sort_by_key(|r| all.iter().position(|a| a.name == r.name).unwrap_or(usize::MAX));
}

/// The untrained row: the geometric detector on the same validation and test scenes, paired with the others.
pub const BASELINE_ROW: &str = "geometric";

fn read_state(path: &Path) -> Result<TrainState> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a training state", path.display()))
}

/// What every row of one ablation shares: a resumed ablation must match it.
fn setup_json(opts: &AblateOptions) -> serde_json::Value {
    let set = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
    serde_json::json!({
        "recipe": opts.base.recipe,
        "base_model": opts.base.model,
        "sets": {
            "train": set(&opts.base.train_from_set),
            "val": set(&opts.base.val_from_set),
            "test": set(&opts.test_from_set),
        },
        "in_process_scenes": { "train": opts.base.train_scenes, "val": opts.base.val_scenes, "test": opts.test_scenes },
    })
}

/// The rows of `OUT/ablation.json` to keep on `--resume`: none without the file; an error if it was made with
/// another setup.
fn kept_results(opts: &AblateOptions, setup: &serde_json::Value) -> Result<Vec<AblationResult>> {
    let path = opts.base.out.join("ablation.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let file: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not an ablation record", path.display()))?;
    if file.get("setup") != Some(setup) {
        anyhow::bail!("--resume: {} was made with other options (recipe, base model or sets differ)", path.display());
    }
    Vec::<AblationResult>::deserialize(&file["rows"]).with_context(|| format!("{}: rows unreadable", path.display()))
}

/// The row every other row is compared with.
pub const BASE_ROW: &str = "fcaf3d-lychee";

/// Each row's test F1 minus [`BASE_ROW`]'s with its paired 95 % interval, from the rows' `test_scenes.json`
/// under `out` (rows without one, or tested on other scenes, are left out).
pub fn differences_from_base(out: &Path, results: &[AblationResult]) -> Result<BTreeMap<String, (f64, [f64; 2])>> {
    let read = |name: &str| -> Result<Option<Vec<SceneCounts>>> {
        let path = scene_counts_path(&out.join(name));
        match std::fs::read_to_string(&path) {
            Ok(t) => {
                Ok(Some(serde_json::from_str(&t).with_context(|| format!("{}: not scene counts", path.display()))?))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
        }
    };
    let Some(base) = read(BASE_ROW)? else { return Ok(BTreeMap::new()) };
    let mut out_map = BTreeMap::new();
    for r in results.iter().filter(|r| r.name != BASE_ROW) {
        if let Some(d) = read(&r.name)?.and_then(|row| paired_f1_difference(&row, &base)) {
            out_map.insert(r.name.clone(), d);
        }
    }
    Ok(out_map)
}

/// The Markdown table of `results`, with each row's F1 difference from [`BASE_ROW`] where known.
#[must_use]
pub fn table(results: &[AblationResult], differences: &BTreeMap<String, (f64, [f64; 2])>) -> String {
    let mut s = String::from("| row | change | params | best epoch | threshold | val F1 | test P | test R | test F1 (95 % interval) | ΔF1 vs fcaf3d-lychee (paired 95 %) | unobstructed | slight | severe | train s | ms/scene |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in results {
        let lv = |l: OcclusionLevel| r.test_f1_levels.get(l.name()).map_or("–".to_string(), |f| format!("{f:.3}"));
        let diff = differences
            .get(&r.name)
            .map_or("–".to_string(), |(d, ci)| format!("{d:+.3} ({:+.3} to {:+.3})", ci[0], ci[1]));
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} ({:.3}–{:.3}) | {diff} | {} | {} | {} | {:.0} | {:.0} |\n",
            r.name,
            r.change,
            r.parameters,
            r.best_epoch,
            r.threshold,
            r.val_f1,
            r.test_precision,
            r.test_recall,
            r.test_f1,
            r.test_f1_ci95[0],
            r.test_f1_ci95[1],
            lv(OcclusionLevel::Unobstructed),
            lv(OcclusionLevel::Slight),
            lv(OcclusionLevel::Severe),
            r.train_s,
            r.inference_ms
        ));
    }
    s
}

/// One row's entry of `ablation.json`'s `f1_difference_from_base`: [`differences_from_base`]'s pair, named.
#[derive(Serialize, Deserialize)]
struct F1Difference {
    difference: f64,
    ci95: [f64; 2],
}

/// The Markdown table ([`table`]) of an `ablation.json` that [`ablate`] wrote: how the docs render a kept
/// ablation record (`docs/results/`).
///
/// # Errors
/// When `record` lacks the rows or their differences, or they are not this version's fields.
pub fn table_of_record(record: &serde_json::Value) -> Result<String> {
    let results = Vec::<AblationResult>::deserialize(&record["rows"]).context("an ablation record's `rows`")?;
    let differences = BTreeMap::<String, F1Difference>::deserialize(&record["f1_difference_from_base"])
        .context("an ablation record's `f1_difference_from_base`")?
        .into_iter()
        .map(|(name, d)| (name, (d.difference, d.ci95)))
        .collect();
    Ok(table(&results, &differences))
}

fn write_results(opts: &AblateOptions, setup: &serde_json::Value, results: &[AblationResult]) -> Result<()> {
    let out = &opts.base.out;
    let differences = differences_from_base(out, results)?;
    let json = serde_json::json!({
        "setup": setup,
        "rows": results,
        "f1_difference_from_base": differences
            .iter()
            .map(|(k, &(difference, ci95))| (k, F1Difference { difference, ci95 }))
            .collect::<BTreeMap<_, _>>(),
    });
    interchange::write_atomic(&out.join("ablation.json"), (serde_json::to_string_pretty(&json)? + "\n").as_bytes())?;
    let test = results.first().map_or(0, |r| r.scenes[2]);
    let md = format!(
        "# Ablation (Table 2 analogue)\n\n{} training, {} validation, {test} test scenes; {} epochs; base config widths {}. Intervals: {BOOTSTRAP_RESAMPLES} bootstrap resamples of the test scenes (ΔF1: the same resamples for both rows).\n\n{}",
        results.first().map_or(0, |r| r.scenes[0]),
        results.first().map_or(0, |r| r.scenes[1]),
        opts.base.recipe.epochs,
        match &opts.base.model {
            NetworkConfig::Sparse(c) => format!("{:?}", c.channels),
            NetworkConfig::VoteNet(c) => format!("{:?}", c.sa_channels),
        },
        table(results, &differences)
    );
    interchange::write_atomic(&out.join("ablation.md"), md.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kept_record_renders_the_table_ablate_printed() {
        let row = |name: &str, f1: f64| AblationResult {
            name: name.into(),
            change: "a change".into(),
            parameters: 1000,
            best_epoch: 3,
            threshold: 0.2,
            val_f1: 0.9,
            test_f1: f1,
            test_f1_ci95: [f1 - 0.01, f1 + 0.01],
            test_precision: 0.9,
            test_recall: 0.9,
            test_f1_levels: BTreeMap::from([("severe".to_string(), 0.8)]),
            scenes: [10, 5, 20],
            train_s: 12.0,
            inference_ms: 3.0,
        };
        let results = vec![row(BASE_ROW, 0.9), row("no-se", 0.92)];
        let differences = BTreeMap::from([("no-se".to_string(), (0.02, [0.01, 0.03]))]);
        let record = serde_json::json!({
            "rows": results,
            "f1_difference_from_base": { "no-se": { "difference": 0.02, "ci95": [0.01, 0.03] } },
        });
        let want = table(&results, &differences);
        assert_eq!(table_of_record(&record).expect("a record"), want);
        assert!(want.contains("| no-se | a change |") && want.contains("+0.020 (+0.010 to +0.030)"), "{want}");
        assert!(table_of_record(&serde_json::json!({ "rows": [] })).is_err(), "no differences");
    }
}
