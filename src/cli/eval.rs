//! `lychee-sim eval`: generate scenes at every requested occlusion level, capture, detect and score them.

use std::path::PathBuf;

use anyhow::{bail, Result};
use lychee_sim::evaluate::{evaluate_with_figures, prepare_output_dir, write_outputs_with_figures, Evaluation};
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

use sensor_model::RendererKind;
use sim::world::wind::WindPreset;

use super::choices::library_enum;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario: `paper` (embedded) or a TOML file.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Scenes per requested level (default: the scenario's).
    #[arg(long)]
    scenes_per_level: Option<usize>,
    /// Run seed (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Detector (default: the scenario's, `fcaf3d-lychee` in the built-in ones): `fcaf3d-lychee` (learned;
    /// docs/learned-detector.md), `fcaf3d` (FCAF3D), `tr3d` (TR3D), `votenet` (VoteNet, which fails its overfit check),
    /// `geometric` (the baseline) or `cmd:"PROGRAM ARGS"` (an external program per scene; docs/eval.md,
    /// "External detectors").
    #[arg(long)]
    detector: Option<String>,
    /// Weights of a learned detector (`.safetensors`, with its `.json` beside it; default: the shipped ones).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Wind between the captures and the cut (default: the scenario's).
    #[arg(long, value_parser = library_enum(&WindPreset::ALL, WindPreset::name))]
    wind: Option<WindPreset>,
    /// Renderer of the captures (default: the scenario's `[sensor] renderer`, the ray caster): `wgpu` is the
    /// rasteriser (any Vulkan adapter; lavapipe on machines without a GPU).
    #[arg(long, value_parser = library_enum(&RendererKind::ALL, RendererKind::name))]
    renderer: Option<RendererKind>,
    /// Output folder for report.json, report.md and timing.json.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// A small run (the scenario's quick_scenes_per_level) for smoke tests.
    #[arg(long)]
    quick: bool,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Also write a rerun recording of the first scene of each requested level (docs/rerun.md; needs a build
    /// with `--features rerun`).
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    /// Scenes per requested level in the rerun recording.
    #[arg(long, default_value_t = 1, requires = "rerun")]
    rerun_scenes: usize,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        scenario,
        scenes_per_level,
        seed,
        detector,
        weights,
        wind,
        renderer,
        out,
        quick,
        no_progress,
        rerun,
        rerun_scenes,
    } = args;
    if let Some(path) = &rerun {
        lychee_sim::rerun_recording::check_request(path)?;
        if rerun_scenes == 0 {
            bail!("--rerun-scenes must be at least 1");
        }
    }
    let mut scenario = Scenario::load(&scenario)?;
    lychee_sim::evaluate::check_eval_scenario(&scenario)?;
    if let Some(w) = wind {
        scenario.physics.wind = w;
    }
    if let Some(r) = renderer {
        scenario.sensor.renderer = r;
    }
    if let Some(d) = detector {
        scenario.detector.name = d;
    }
    if weights.is_some() {
        scenario.detector.weights = weights;
    }
    let n = match (scenes_per_level, quick) {
        (Some(0), _) => bail!("--scenes-per-level must be at least 1"),
        (Some(n), _) => n,
        (None, true) => scenario.quick_scenes_per_level,
        (None, false) => scenario.scenes_per_level,
    };
    let seed = seed.unwrap_or(scenario.seed);
    let ctx = RunContext::new(scenario)?;
    prepare_output_dir(&out)?;
    eprintln!(
        "lychee-sim eval: scenario `{}`, seed {seed}, {n} scenes per level, {} levels, wind `{}`, {} threads",
        ctx.scenario.name,
        ctx.scenario.levels.len(),
        ctx.scenario.physics.wind.name(),
        rayon::current_num_threads()
    );
    let provenance = lychee_sim::provenance::Provenance::of_this_run();
    let recorded = if rerun.is_some() { rerun_scenes } else { 0 };
    let Evaluation { report, timing, calibrations, figures, recordings } =
        evaluate_with_figures(&ctx, seed, n, recorded, !no_progress)?;
    write_outputs_with_figures(&out, &report, &timing, &provenance, &calibrations, Some(&figures))?;
    if let Some(path) = &rerun {
        lychee_sim::rerun_recording::write_rrd(path, &recordings)?;
        let mb = recordings.iter().map(Vec::len).sum::<usize>() as f64 / 1e6;
        println!("wrote {} ({} scenes, {mb:.1} MB)", path.display(), recordings.len());
    }
    println!("{}", report.table());
    let e = &report.loc_error_m;
    let mm = |v: [f64; 3]| format!("{:.1}/{:.1}/{:.1}", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3);
    println!(
        "localisation error of TPs (mm, x/y/z): mean {}, std {}, p95 |e| {}; within ±15 mm: {:.1} %",
        mm(e.mean),
        mm(e.std),
        mm(e.p95_abs),
        e.within_15mm * 100.0
    );
    println!(
        "{} ({} scenes in {:.1} s); wrote {}/report.json, report.md, report.html, figures/, timing.json, provenance.json",
        report.accuracy_definition,
        timing.scenes,
        timing.total_s,
        out.display()
    );
    Ok(())
}
