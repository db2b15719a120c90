//! `lychee-sim ablate`: the paper's Table 2 on our data, scaled to a base configuration (by default the
//! `cpu` preset) — voxel downsampling none vs the scenario's, SE off vs on, layer-4 channels 2× layer 3 (the
//! paper's 512 vs 256) — and the plain FCAF3D row of Table 1 (no SE, layer 4 at 2×, FCAF3D's coarsest-first
//! head from stride 8 with its assigner's 27 locations). Every row is trained with the same recipe on the same
//! cached training scenes, its epoch and score threshold chosen on the validation scenes, and scored on
//! held-out test scenes with eval's matching.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use serde::Serialize;

use detector::fcaf3d::{Fcaf3dConfig, Fcaf3dDetector};
use scenes::OcclusionLevel;

use super::samples::{load_or_generate, CloudInput, Sample, Split};
use super::{scored_detections, train, TrainOptions};
use crate::evaluate::RunContext;
use crate::metrics::{match_scene, score};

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
            model: Fcaf3dConfig {
                se: false,
                head_min_stride: 8,
                assigner_min_locations: 27,
                target: detector::fcaf3d::Target::Box,
                seg_classes: 0,
                ..wide4(base)
            },
            input: CloudInput::Voxelised,
        },
    ]
}

/// The measured figures of one row.
#[derive(Clone, Debug, Serialize)]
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
    /// Test precision and recall, overall.
    pub test_precision: f64,
    /// Test recall, overall.
    pub test_recall: f64,
    /// Test F1 per level.
    pub test_f1_levels: BTreeMap<String, f64>,
    /// Wall time of the row's `train` call, seconds: the epochs and validations, plus generating any scenes the
    /// shared cache lacked (the `no-voxel` row makes its stitched clouds the first time).
    pub train_s: f64,
    /// Mean inference time per test scene, milliseconds.
    pub inference_ms: f64,
}

/// What `lychee-sim ablate` is asked to do: the recipe and scene counts every row shares.
#[derive(Clone, Debug)]
pub struct AblateOptions {
    /// The base options (model = the base configuration; `out` = the ablation folder).
    pub base: TrainOptions,
    /// Held-out test scenes.
    pub test_scenes: usize,
    /// Only these rows (by name); empty: all.
    pub only: Vec<String>,
}

/// Runs the rows; writes `OUT/ablation.json` and `OUT/ablation.md`; returns the results.
pub fn ablate(ctx: &RunContext, opts: &AblateOptions) -> Result<Vec<AblationResult>> {
    let all = rows(&opts.base.model);
    let unknown: Vec<&String> = opts.only.iter().filter(|n| !all.iter().any(|r| r.name == n.as_str())).collect();
    if !unknown.is_empty() {
        anyhow::bail!(
            "unknown ablation row(s) {unknown:?} (rows: {})",
            all.iter().map(|r| r.name).collect::<Vec<_>>().join(", ")
        );
    }
    let samples_dir = opts.base.out.join("samples");
    let mut results = Vec::new();
    for row in all.iter().filter(|r| opts.only.is_empty() || opts.only.iter().any(|n| n == r.name)) {
        eprintln!("ablate: row `{}` ({})", row.name, row.change);
        let row_opts = TrainOptions {
            model: row.model.clone(),
            out: opts.base.out.join(row.name),
            samples_dir: Some(samples_dir.clone()),
            input: row.input,
            ..opts.base.clone()
        };
        let t = Instant::now();
        let history = train(ctx, &row_opts)?;
        let train_s = t.elapsed().as_secs_f64();
        let best = history.iter().max_by(|a, b| a.val_f1.total_cmp(&b.val_f1).then(b.epoch.cmp(&a.epoch))).cloned();
        let Some(best) = best else { anyhow::bail!("row `{}` trained no epoch", row.name) };
        let weights: PathBuf = row_opts.out.join("fcaf3d-lychee.safetensors");
        let det = Fcaf3dDetector::load(&weights)?;
        let test = load_or_generate(
            ctx,
            opts.base.recipe.seed,
            Split::Test,
            opts.test_scenes,
            row.input,
            &samples_dir,
            &|| {},
        )?;
        let ti = Instant::now();
        let matches: Vec<_> = test
            .iter()
            .map(|s: &Sample| -> Result<_> {
                Ok(match_scene(&s.scored_targets(), &scored_detections(&det, s)?, ctx.scenario.match_radius_m))
            })
            .collect::<Result<_>>()?;
        let inference_ms = ti.elapsed().as_secs_f64() * 1e3 / test.len().max(1) as f64;
        let sc = score(&matches);
        results.push(AblationResult {
            name: row.name.to_string(),
            change: row.change.to_string(),
            parameters: det.model.num_parameters(),
            best_epoch: best.epoch,
            threshold: best.val_threshold,
            val_f1: best.val_f1,
            test_f1: sc.overall.f1,
            test_precision: sc.overall.precision,
            test_recall: sc.overall.recall,
            test_f1_levels: sc.levels.iter().map(|(k, v)| (k.clone(), v.f1)).collect(),
            train_s,
            inference_ms,
        });
        // Written after every row, so a long ablation shows its progress and keeps what it finished.
        write_results(opts, &results)?;
    }
    Ok(results)
}

/// The Markdown table of `results`.
#[must_use]
pub fn table(results: &[AblationResult]) -> String {
    let mut s = String::from("| row | change | params | best epoch | threshold | val F1 | test P | test R | test F1 | unobstructed | slight | severe | train s | ms/scene |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in results {
        let lv = |l: OcclusionLevel| r.test_f1_levels.get(l.name()).map_or("–".to_string(), |f| format!("{f:.3}"));
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {:.0} | {:.0} |\n",
            r.name,
            r.change,
            r.parameters,
            r.best_epoch,
            r.threshold,
            r.val_f1,
            r.test_precision,
            r.test_recall,
            r.test_f1,
            lv(OcclusionLevel::Unobstructed),
            lv(OcclusionLevel::Slight),
            lv(OcclusionLevel::Severe),
            r.train_s,
            r.inference_ms
        ));
    }
    s
}

fn write_results(opts: &AblateOptions, results: &[AblationResult]) -> Result<()> {
    let out = &opts.base.out;
    let json = serde_json::json!({
        "recipe": opts.base.recipe,
        "base_model": opts.base.model,
        "scenes": { "train": opts.base.train_scenes, "val": opts.base.val_scenes, "test": opts.test_scenes },
        "rows": results,
    });
    interchange::write_atomic(&out.join("ablation.json"), (serde_json::to_string_pretty(&json)? + "\n").as_bytes())?;
    let md = format!(
        "# Ablation (Table 2 analogue)\n\n{} training, {} validation, {} test scenes; {} epochs; base config widths {:?}.\n\n{}",
        opts.base.train_scenes,
        opts.base.val_scenes,
        opts.test_scenes,
        opts.base.recipe.epochs,
        opts.base.model.channels,
        table(results)
    );
    interchange::write_atomic(&out.join("ablation.md"), md.as_bytes())?;
    Ok(())
}
