//! The evaluation loop: for every requested level, generate scenes, capture them from the three arm
//! poses, run the perception pipeline and detector, and score the detections against the ground truth.
//!
//! The scene itself is built, captured and piped by [`crate::runner`]; this module scores it.
//!
//! - [`scene_run`]: one scene, the runner's capture → detect → score;
//! - this module: the loop over scenes; [`outcomes`]: `Report::from_outcomes`, the report of their outcomes;
//! - [`output`]: the files.

pub mod outcomes;
pub mod output;
pub mod scene_run;

pub use outcomes::REPORTED_RADII_M;
pub use output::{prepare_output_dir, write_outputs_with_figures};
pub use scene_run::{run_scene_with_preview, score_captured_scene, Keep, SceneOutcome, BLIND_VIEW_VALID_SHARE};

use std::time::Instant;

use anyhow::Result;
use rayon::prelude::*;

use scenes::OcclusionLevel;

use crate::report::figures::ReportFigures;
use crate::report::Report;
use crate::runner::{calibrate, hand_eye_estimates, scene_seed, RunContext, StageTimes, Timing};
use sim::hand_eye::HandEyeReport;

/// What [`evaluate_with_figures`] returns.
pub struct Evaluation {
    /// The scores.
    pub report: Report,
    /// Wall and stage times.
    pub timing: Timing,
    /// The hand-eye calibration reports the episodes used.
    pub calibrations: Vec<HandEyeReport>,
    /// What the plots of `report.html` need (TP errors, detection scores and outcomes, the previews of the
    /// first scene of each requested level).
    pub figures: ReportFigures,
    /// The rerun recordings asked for, `.rrd` bytes, in scene order ([`crate::rerun_recording`]).
    pub recordings: Vec<Vec<u8>>,
}

/// Refuses a scenario `eval` cannot score: one with a `[mix]` section (`generate`'s alone).
pub fn check_eval_scenario(scenario: &crate::scenario::Scenario) -> Result<()> {
    if scenario.mix.is_some() {
        anyhow::bail!(
            "scenario `{}` has a [mix] section, which only `generate` uses: eval scores one cultivar, wind and ambient per run",
            scenario.name
        );
    }
    Ok(())
}

/// Runs the evaluation of `ctx.scenario` with `scenes_per_level` scenes per requested level, recording the
/// first `recorded_per_level` scenes of each level for rerun.
pub fn evaluate_with_figures(
    ctx: &RunContext,
    seed: u64,
    scenes_per_level: usize,
    recorded_per_level: usize,
    progress: bool,
) -> Result<Evaluation> {
    let start = Instant::now();
    let calibrations = calibrate(ctx, seed, progress)?;
    let estimates = hand_eye_estimates(&calibrations)?;
    let levels = ctx.scenario.requested_levels();
    let jobs: Vec<(u64, OcclusionLevel)> = levels
        .iter()
        .enumerate()
        .flat_map(|(li, &l)| (0..scenes_per_level).map(move |i| ((li * scenes_per_level + i) as u64, l)))
        .collect();
    let bar = crate::progress::bar(progress, jobs.len(), "scenes", "eval");
    let mut outcomes: Vec<SceneOutcome> = jobs
        .par_iter()
        .map(|&(index, level)| {
            let x_hat = &estimates[(index % estimates.len() as u64) as usize];
            let rank = index % scenes_per_level.max(1) as u64;
            // The first scene of each level is the report's preview of that level.
            let keep = Keep { preview: rank == 0, recording: rank < recorded_per_level as u64 };
            let r = run_scene_with_preview(ctx, scene_seed(seed, index), level, x_hat, keep);
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();

    let recordings = outcomes.iter_mut().filter_map(|o| o.recording.take()).collect();
    let (report, figures) = Report::from_outcomes(ctx, seed, &mut outcomes, &calibrations);
    let mut stages = StageTimes::default();
    for o in &outcomes {
        stages.add(&o.times);
    }
    let timing = Timing {
        total_s: start.elapsed().as_secs_f64(),
        scenes: outcomes.len(),
        threads: rayon::current_num_threads(),
        stages_s: stages,
    };
    Ok(Evaluation { report, timing, calibrations, figures, recordings })
}
