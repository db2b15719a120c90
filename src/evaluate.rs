//! The evaluation loop: for every requested level, generate scenes, capture them from the three arm
//! poses, run the perception pipeline and detector, and score the detections against the ground truth.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use scenes::{OcclusionLevel, Scene};

use crate::frames::capture_frame;
use crate::metrics::{match_scene, score, SceneMatch, ScoredDetection, ScoredTarget};
use crate::report::plots::ReportFigures;
use crate::report::{
    radius_map, ArmPlanSummary, HandEyeCalibration, HandEyeSummary, Report, StitchSummary, TargetCounts,
    ACCURACY_DEFINITION,
};
use crate::scenario::Scenario;
use sim::calibration::CalibrationReport;

/// Match radii reported besides the scenario's own (0.01, 0.02, 0.03 m; ARCHITECTURE.md, "Scoring").
pub const REPORTED_RADII_M: [f32; 3] = [0.01, 0.02, 0.03];

/// Everything the loop needs, built once from a scenario.
pub struct RunContext {
    /// The scenario.
    pub scenario: Scenario,
    /// The arm.
    pub arm: sim::arm::Arm,
    /// Episode settings (capture plan, encoder and sensor noise).
    pub episode: sim::episode::EpisodeConfig,
    /// The simulated hand-eye calibration whose X̂ the episodes use.
    pub calibration: sim::calibration::CalibrationConfig,
    /// Pipeline settings.
    pub pipeline: detector::PipelineConfig,
    /// The detector.
    pub detector: crate::detectors::SceneDetector,
}

impl RunContext {
    /// Builds the context of a scenario.
    pub fn new(scenario: Scenario) -> Result<Self> {
        let episode = sim::episode::EpisodeConfig::from_parts(
            scenario.capture.standoff_m,
            scenario.capture.side_angle_deg.to_radians(),
            scenario.capture.elevation_deg.to_radians(),
            scenario.encoder.sigma_rad,
            &scenario.sensor.ambient,
        )?
        .with_wind(
            sim::wind::WindPreset::from_name(&scenario.physics.wind)
                .with_context(|| format!("unknown wind `{}` (calm, breeze, gusty)", scenario.physics.wind))?,
        )
        .with_raycast_backend(sensor_model::RaycastBackend::from_name(&scenario.sensor.raycaster).with_context(
            || format!("unknown raycaster `{}` ({})", scenario.sensor.raycaster, sensor_model::RaycastBackend::NAMES),
        )?)
        .with_calibration(
            scenario.sensor.device_calibration().map_err(|reason| anyhow::anyhow!("[sensor]: {reason}"))?,
        );
        let p = &scenario.pipeline;
        let pipeline = detector::PipelineConfig {
            color_filter: detector::ColorFilter { sigma1_red: p.color_sigma1_red, sigma2_green: p.color_sigma2_green },
            sor_nb_neighbors: p.sor_nb_neighbors,
            sor_std_ratio: p.sor_std_ratio,
            voxel_size_m: p.voxel_size_m,
            max_depth_m: p.max_depth_m,
        };
        let mut calibration = sim::calibration::CalibrationConfig::with_poses(scenario.hand_eye.poses);
        calibration.encoder = episode.encoder.clone();
        calibration.flange_from_depth_true = episode.flange_from_depth_true;
        // The checkerboard is seen by the same device's colour camera as the captures.
        calibration.calibration = episode.calibration.clone();
        calibration.validate()?;
        let detector = crate::detectors::SceneDetector::from_name(
            &scenario.detector.name,
            scenario.detector.timeout(),
            scenario.detector.weights.as_deref(),
        )?;
        Ok(Self { scenario, arm: sim::arm::Arm::aubo_i5(), episode, calibration, pipeline, detector })
    }
}

/// Wall time of each stage of one scene, seconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageTimes {
    /// Scene generation and occlusion control.
    pub scene_s: f64,
    /// Rendering the three captures.
    pub capture_s: f64,
    /// Filtering, stitching, downsampling.
    pub pipeline_s: f64,
    /// Detection.
    pub detect_s: f64,
}

impl StageTimes {
    fn add(&mut self, o: &StageTimes) {
        self.scene_s += o.scene_s;
        self.capture_s += o.capture_s;
        self.pipeline_s += o.pipeline_s;
        self.detect_s += o.detect_s;
    }
}

/// A view whose valid depth pixels are fewer than this share of its image counts as blind
/// ([`SceneOutcome::blind_views`]).
pub const BLIND_VIEW_VALID_SHARE: f64 = 0.01;

/// The result of one scene.
pub struct SceneOutcome {
    /// The level requested for the primary target.
    pub requested: OcclusionLevel,
    /// The primary target's measured level.
    pub primary_measured: OcclusionLevel,
    /// All targets with their scored levels.
    pub targets: Vec<ScoredTarget>,
    /// The detections.
    pub detections: Vec<ScoredDetection>,
    /// Stitching error of each scored target whose MFBB reached the stitched cloud: its level and the
    /// distances of its MFBB-labelled points from the true MFBB surface at the cut.
    pub stitch: Vec<(OcclusionLevel, sim::stitch_error::StitchErrorStats)>,
    /// The collision check of the capture plan.
    pub arm_plan: ArmPlan,
    /// Capture views that saw (almost) nothing: under [`BLIND_VIEW_VALID_SHARE`] of their depth pixels valid
    /// (a camera inside or against a leaf, or facing empty space).
    pub blind_views: usize,
    /// Hand-eye estimate error of the episode: (rotation rad, translation m).
    pub hand_eye_error: (f64, f64),
    /// Stage wall times.
    pub times: StageTimes,
    /// What the report shows of this scene (only for the preview scenes: [`run_scene_with_preview`]).
    pub preview: Option<crate::report::preview::ScenePreview>,
    /// Its lines of `targets.jsonl` and `detections.jsonl` (matched at the scenario's radius).
    pub records: (Vec<crate::report::records::TargetLine>, Vec<crate::report::records::DetectionLine>),
}

/// The seed of scene `index` of a run.
pub fn scene_seed(run_seed: u64, index: u64) -> u64 {
    scenes::rng::derive_seed(run_seed, index, "eval/scene")
}

/// How the arm's capture plan of a scene fared in the collision check (`sim::planning`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ArmPlan {
    /// The requested plan (stand-off, elevation) collided with the canopy and another was used.
    pub replanned: bool,
    /// Distinct leaves the arm or camera brushes along the plan (soft: not collisions).
    pub leaf_contacts: usize,
}

/// The seed stream of a scene's aim error ([`sim::episode::aim_point`]).
const AIM_STREAM: &str = "eval/aim";

/// Aim points drawn for a scene before its capture plan is given up as unreachable.
const AIM_ATTEMPTS: usize = 8;

/// Generates scene `seed` with the primary target at `level`, planning the capture views first (the
/// occlusion is measured from them). The views are aimed at the primary picking point plus the scene's aim
/// error (`[capture] aim_error_m`), as a robot aims from its approach estimate. The plan is then checked for arm and camera collisions with the canopy
/// at the poses and along the moves; a colliding plan is replanned (other stand-off or elevation) and the
/// scene regenerated for the new views, so its occlusion is controlled for the views actually used.
pub fn build_scene(
    ctx: &RunContext,
    seed: u64,
    level: Option<OcclusionLevel>,
) -> Result<(Scene, Vec<sim::capture_poses::CapturePose>, ArmPlan)> {
    let true_target = scenes::primary_picking_point(&ctx.scenario.scene, seed);
    // An approach estimate the arm cannot take all three views around is estimated anew, as a robot would
    // re-estimate (draws from the scene's own stream, so the outcome stays deterministic).
    let mut aim_rng = scenes::rng::stream(seed, 0, AIM_STREAM);
    let mut planned = None;
    let mut last_error = None;
    for _ in 0..AIM_ATTEMPTS {
        let aim = sim::episode::aim_point(true_target, ctx.scenario.capture.aim_error_m, &mut aim_rng);
        match sim::episode::plan_views(&ctx.arm, aim, &ctx.episode) {
            Ok(p) => {
                planned = Some((aim, p));
                break;
            }
            Err(e) => last_error = Some(e),
        }
    }
    let (target, poses) = match (planned, last_error) {
        (Some(p), _) => p,
        (None, Some(e)) => {
            return Err(
                anyhow::Error::new(e).context(format!("scene seed {seed}: capture poses ({AIM_ATTEMPTS} aim points)"))
            )
        }
        (None, None) => anyhow::bail!("scene seed {seed}: no aim point tried"),
    };
    let generate = |poses: &[sim::capture_poses::CapturePose]| -> Result<Scene> {
        let cameras = sim::episode::posed_cameras(&ctx.episode.calibration, poses);
        let views: Vec<&dyn scenes::Viewpoint> = cameras.iter().map(|c| c as &dyn scenes::Viewpoint).collect();
        scenes::generate(&ctx.scenario.scene, seed, level, &views).with_context(|| format!("scene seed {seed}"))
    };
    let scene = generate(&poses)?;
    let check = sim::planning::check_plan(&ctx.arm, &poses, &scene.mesh);
    if !check.colliding {
        return Ok((scene, poses, ArmPlan { replanned: false, leaf_contacts: check.leaf_instances_touched }));
    }
    let (poses, _) = sim::planning::plan_views_collision_free(&ctx.arm, &scene.mesh, target, &ctx.episode)
        .with_context(|| format!("scene seed {seed}: collision-free capture plan"))?;
    // Occluders are leaves (soft), so the hard geometry the new plan avoids does not change with the views;
    // the layout choice may, hence the second check.
    let scene = generate(&poses)?;
    let check = sim::planning::check_plan(&ctx.arm, &poses, &scene.mesh);
    if check.colliding {
        anyhow::bail!("scene seed {seed}: the replanned capture plan still collides with the canopy");
    }
    Ok((scene, poses, ArmPlan { replanned: true, leaf_contacts: check.leaf_instances_touched }))
}

/// The seed of hand-eye calibration `k` of a run.
pub fn calibration_seed(run_seed: u64, k: u64) -> u64 {
    scenes::rng::derive_seed(run_seed, k, "eval/hand_eye")
}

/// X̂ = `flange_from_depth` of each report, in order; an error where a cached report's rows are not rigid.
pub fn hand_eye_estimates(calibrations: &[CalibrationReport]) -> Result<Vec<nalgebra::Isometry3<f64>>> {
    calibrations
        .iter()
        .map(|c| {
            c.flange_from_depth().map_err(|reason| anyhow::anyhow!("hand-eye report of seed {}: {reason}", c.seed))
        })
        .collect()
}

/// Runs (or reads from the cache, [`crate::handeye_cache`]) the run's hand-eye calibrations.
pub fn calibrate(ctx: &RunContext, run_seed: u64, progress: bool) -> Result<Vec<CalibrationReport>> {
    let cache = crate::handeye_cache::cache_dir();
    (0..ctx.scenario.hand_eye.calibrations as u64)
        .map(|k| {
            let seed = calibration_seed(run_seed, k);
            let t = Instant::now();
            let (report, cached) =
                crate::handeye_cache::calibrate_cached(&ctx.arm, &ctx.calibration, seed, cache.as_deref())?;
            if progress {
                eprintln!(
                    "hand-eye calibration {}/{}: {:.3}°, {:.2} mm, reprojection {:.3} px ({})",
                    k + 1,
                    ctx.scenario.hand_eye.calibrations,
                    report.rotation_error_deg,
                    report.translation_error_mm,
                    report.reprojection_rms_px,
                    if cached { "cached".to_string() } else { format!("{:.1} s", t.elapsed().as_secs_f64()) }
                );
            }
            Ok(report)
        })
        .collect()
}

/// A scene built, captured from its three poses and run through the perception pipeline (no detector yet).
pub struct CapturedScene {
    /// The scene as built (occlusion measured from the capture views).
    pub scene: Scene,
    /// How the capture plan fared in the collision check.
    pub arm_plan: ArmPlan,
    /// The captures, the hand-eye estimate and the scene at the cut.
    pub episode: sim::episode::Episode,
    /// The stitched, filtered, voxelised cloud in `base`.
    pub out: detector::PipelineOutput,
    /// Stage times of the scene, capture and pipeline (the detector's is 0).
    pub times: StageTimes,
}

/// Builds scene `seed` at `requested`, captures it with X̂ = `flange_from_depth_estimate` and runs the
/// pipeline: everything of [`run_scene`] before the detector (training sets use it too).
pub fn capture_scene(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    flange_from_depth_estimate: &nalgebra::Isometry3<f64>,
) -> Result<CapturedScene> {
    let t0 = Instant::now();
    let built = build_scene(ctx, seed, Some(requested))?;
    let scene_s = t0.elapsed().as_secs_f64();
    let mut captured = capture_built_scene(ctx, seed, built, flange_from_depth_estimate)?;
    captured.times.scene_s = scene_s;
    Ok(captured)
}

/// [`capture_scene`] for a scene already built (with its capture poses and plan check): the captures and the
/// pipeline. The scene may be any scene, e.g. one edited to be degenerate (no targets, everything hidden, a
/// leaf over the lens); its `times.scene_s` is 0.
pub fn capture_built_scene(
    ctx: &RunContext,
    seed: u64,
    (scene, poses, arm_plan): (Scene, Vec<sim::capture_poses::CapturePose>, ArmPlan),
    flange_from_depth_estimate: &nalgebra::Isometry3<f64>,
) -> Result<CapturedScene> {
    let t1 = Instant::now();
    let episode = sim::episode::capture(&ctx.arm, &scene, &poses, &ctx.episode, flange_from_depth_estimate, seed)
        .with_context(|| format!("scene seed {seed}: capture"))?;
    let t2 = Instant::now();
    let frames: Vec<detector::CaptureFrame> =
        episode.captures.iter().map(|c| capture_frame(&c.capture, c.base_from_flange_measured)).collect();
    let out = detector::run_pipeline(&frames, &episode.flange_from_depth_estimate, &ctx.pipeline)
        .with_context(|| format!("scene seed {seed}: pipeline"))?;
    let t3 = Instant::now();
    let times = StageTimes {
        scene_s: 0.0,
        capture_s: (t2 - t1).as_secs_f64(),
        pipeline_s: (t3 - t2).as_secs_f64(),
        detect_s: 0.0,
    };
    Ok(CapturedScene { scene, arm_plan, episode, out, times })
}

/// Runs one scene end to end with the hand-eye estimate `flange_from_depth_estimate` (X̂).
pub fn run_scene(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    flange_from_depth_estimate: &nalgebra::Isometry3<f64>,
) -> Result<SceneOutcome> {
    run_scene_with_preview(ctx, seed, requested, flange_from_depth_estimate, false)
}

/// [`run_scene`], keeping the report's preview of the scene (frontal colour and depth images, the stitched
/// cloud) when `want_preview` is set.
pub fn run_scene_with_preview(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    flange_from_depth_estimate: &nalgebra::Isometry3<f64>,
    want_preview: bool,
) -> Result<SceneOutcome> {
    let captured = capture_scene(ctx, seed, requested, flange_from_depth_estimate)?;
    score_captured_scene(ctx, seed, requested, captured, want_preview)
}

/// The detector, the cut test and the scoring of a captured scene: the rest of [`run_scene_with_preview`].
pub fn score_captured_scene(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    captured: CapturedScene,
    want_preview: bool,
) -> Result<SceneOutcome> {
    let CapturedScene { scene, arm_plan, episode, out, times } = captured;
    let blind_views = episode
        .captures
        .iter()
        .filter(|c| (c.capture.valid_depth_pixels() as f64) < BLIND_VIEW_VALID_SHARE * c.capture.depth_mm.len() as f64)
        .count();
    let t3 = Instant::now();
    // The detector sees what the sensor observed; the cloud's truth labels stay here, for the scoring.
    let dets = ctx.detector.detect(&detector::ObservedCloud::from_cloud(&out.cloud_in_base)?, seed)?;
    let t4 = Instant::now();

    // Ground truth for scoring is the scene as it is at the cut (the clusters may have swayed since the
    // captures); the occlusion labels are those measured when the scene was built.
    let truth = &episode.scene_at_cut;
    let requests: Vec<sim::cut::CutRequest> = dets
        .iter()
        .map(|d| sim::cut::CutRequest {
            picking_point_in_base: Vec3::from_array(d.picking_point_in_base),
            stem_axis_in_base: d.stem_axis_in_base.map(Vec3::from_array),
        })
        .collect();
    // A scene without targets has nothing to cut (the cut test needs a target to judge a cut against).
    let cuts = if truth.targets.is_empty() {
        Vec::new()
    } else {
        sim::cut::evaluate_cuts(&ctx.scenario.cut, &truth.mesh, &truth.targets, &requests)
            .with_context(|| format!("scene seed {seed}: cut"))?
    };
    let harvested: std::collections::BTreeSet<u32> = cuts.iter().filter(|c| c.success).map(|c| c.target_id).collect();
    let thresholds = &ctx.scenario.scene.occlusion;
    let mut targets = Vec::with_capacity(truth.targets.len());
    let mut stitch = Vec::new();
    let instances = out.stitched_in_base.instances.as_deref().unwrap_or(&[]);
    for t in &truth.targets {
        let ratio = t.occlusion.as_ref().map_or(1.0, |o| o.ratio);
        let level = Some(thresholds.level(ratio)).filter(|&l| l != OcclusionLevel::Hidden);
        targets.push(ScoredTarget { picking_point: t.picking_point, level, cut_success: harvested.contains(&t.id) });
        if let (Some(level), false) = (level, instances.is_empty()) {
            if let Some(st) =
                sim::stitch_error::mfbb_stitch_error(&out.stitched_in_base.positions, instances, &truth.mesh, t)
                    .with_context(|| format!("scene seed {seed}: stitching error"))?
            {
                stitch.push((level, st));
            }
        }
    }
    let primary_measured =
        scene.primary().and_then(|t| t.occlusion.as_ref()).map_or(OcclusionLevel::Hidden, |o| o.level);
    let detections: Vec<ScoredDetection> = dets
        .iter()
        .map(|d| ScoredDetection { picking_point: Vec3::from_array(d.picking_point_in_base), score: d.score })
        .collect();
    let records = {
        // The organ under each point of the detector's cloud, for what the false positives lie on.
        let organ_codes = match &out.cloud_in_base.instances {
            Some(instances) => crate::organ_labels::organ_codes(&scene.mesh, instances)?,
            None => vec![-1; out.cloud_in_base.len()],
        };
        let truth_records: Vec<scenes::TargetRecord> = truth.targets.iter().map(scenes::Target::record).collect();
        let facts = crate::report::records::SceneFacts {
            seed,
            requested,
            cultivar: &ctx.scenario.cultivar,
            wind: &ctx.scenario.physics.wind,
            truth: &truth_records,
            cloud_m: &out.cloud_in_base.positions,
            organ_codes: &organ_codes,
        };
        let radius = ctx.scenario.match_radius_m;
        crate::report::records::scene_records(
            &facts,
            &targets,
            &detections,
            &match_scene(&targets, &detections, radius),
            radius,
        )
    };
    let preview = if want_preview {
        let frontal = episode.captures.iter().find(|c| c.name == "frontal").or(episode.captures.first());
        frontal.map(|c| {
            crate::report::preview::ScenePreview::from_capture(requested, seed, &c.capture, &out.cloud_in_base)
        })
    } else {
        None
    };
    Ok(SceneOutcome {
        requested,
        primary_measured,
        targets,
        detections,
        stitch,
        arm_plan,
        blind_views,
        hand_eye_error: episode.hand_eye_error(),
        times: StageTimes { detect_s: (t4 - t3).as_secs_f64(), ..times },
        preview,
        records,
    })
}

/// `timing.json`: wall times (not part of the deterministic report).
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Whole run, seconds.
    pub total_s: f64,
    /// Scenes run.
    pub scenes: usize,
    /// Rayon worker threads.
    pub threads: usize,
    /// Stage sums over scenes (CPU-overlapping when scenes run in parallel), seconds.
    pub stages_s: StageTimes,
}

/// Runs the evaluation of `ctx.scenario` with `scenes_per_level` scenes per requested level. Returns the
/// report, the timing and the hand-eye calibration reports the episodes used.
pub fn evaluate(
    ctx: &RunContext,
    seed: u64,
    scenes_per_level: usize,
    progress: bool,
) -> Result<(Report, Timing, Vec<CalibrationReport>)> {
    let (report, timing, calibrations, _) = evaluate_with_figures(ctx, seed, scenes_per_level, progress)?;
    Ok((report, timing, calibrations))
}

/// [`evaluate`], also returning what the plots of `report.html` need (TP errors, detection scores and
/// outcomes, and the previews of the first scene of each requested level).
pub fn evaluate_with_figures(
    ctx: &RunContext,
    seed: u64,
    scenes_per_level: usize,
    progress: bool,
) -> Result<(Report, Timing, Vec<CalibrationReport>, ReportFigures)> {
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
            // The first scene of each level is the report's preview of that level.
            let want_preview = index % scenes_per_level.max(1) as u64 == 0;
            let r = run_scene_with_preview(ctx, scene_seed(seed, index), level, x_hat, want_preview);
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();

    let radius = ctx.scenario.match_radius_m;
    let matches_at =
        |r: f32| -> Vec<SceneMatch> { outcomes.iter().map(|o| match_scene(&o.targets, &o.detections, r)).collect() };
    let headline = matches_at(radius);
    let scores = score(&headline);
    let mut radii: Vec<f32> = REPORTED_RADII_M.to_vec();
    if !radii.iter().any(|r| (r - radius).abs() < 1e-6) {
        radii.push(radius);
    }
    let by_radius = radius_map(radii.iter().map(|&r| (r, score(&matches_at(r)))).collect());
    let figures = gather_figures(&mut outcomes, &headline, radius);
    let breakdown = crate::report::records::Breakdown::of(&figures.records.0, &figures.records.1);

    let mut counts = TargetCounts::default();
    for o in &outcomes {
        counts.total += o.targets.len();
        counts.scored += o.targets.iter().filter(|t| t.level.is_some()).count();
        counts.scenes_without_scored_targets += usize::from(o.targets.iter().all(|t| t.level.is_none()));
    }
    counts.hidden = counts.total - counts.scored;
    counts.detections_on_hidden = headline.iter().map(|m| m.matched_hidden).sum();
    let mut primary: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for o in &outcomes {
        *primary.entry(o.requested.name().into()).or_default().entry(o.primary_measured.name().into()).or_default() +=
            1;
    }
    let n = outcomes.len().max(1) as f64;
    let hand_eye_error = HandEyeSummary {
        rotation_deg_mean: outcomes.iter().map(|o| o.hand_eye_error.0.to_degrees()).sum::<f64>() / n,
        translation_mm_mean: outcomes.iter().map(|o| o.hand_eye_error.1 * 1e3).sum::<f64>() / n,
        calibrations: calibrations.iter().map(HandEyeCalibration::from).collect(),
    };
    let stitching = stitch_summary(outcomes.iter().flat_map(|o| o.stitch.iter()));
    let report = Report {
        scenario: ctx.scenario.name.clone(),
        seed,
        detector: ctx.scenario.detector.name.clone(),
        match_radius_m: radius,
        accuracy_definition: ACCURACY_DEFINITION.to_string(),
        scenes: outcomes.len(),
        loc_error_m: scores.overall.loc_error_m.clone(),
        levels: scores.levels,
        overall: scores.overall,
        by_match_radius: by_radius,
        targets: counts,
        primary_measured_levels: primary,
        hand_eye_error,
        wind: ctx.scenario.physics.wind.clone(),
        stitching,
        arm_plans: ArmPlanSummary {
            scenes: outcomes.len(),
            replanned: outcomes.iter().filter(|o| o.arm_plan.replanned).count(),
            with_leaf_contacts: outcomes.iter().filter(|o| o.arm_plan.leaf_contacts > 0).count(),
            blind_views: outcomes.iter().map(|o| o.blind_views).sum(),
        },
        breakdown,
    };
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
    Ok((report, timing, calibrations, figures))
}

/// What the plots need from the scenes matched at the headline radius; moves the previews out of `outcomes`.
fn gather_figures(outcomes: &mut [SceneOutcome], headline: &[SceneMatch], radius_m: f32) -> ReportFigures {
    let mut figures = ReportFigures { match_radius_m: radius_m, ..ReportFigures::default() };
    for (o, m) in outcomes.iter_mut().zip(headline) {
        for (&l, errors) in &m.tp {
            figures.tp_errors.extend(errors.iter().map(|&e| (l, e)));
        }
        for (&l, &n) in &m.targets {
            *figures.targets.entry(l).or_default() += n;
        }
        figures.detections.extend(o.detections.iter().zip(&m.outcomes).map(|(d, &r)| (d.score, r)));
        let (t, d) = std::mem::take(&mut o.records);
        figures.records.0.extend(t);
        figures.records.1.extend(d);
        if let Some(mut p) = o.preview.take() {
            p.targets = o.targets.clone();
            p.detections = o.detections.iter().copied().zip(m.outcomes.iter().copied()).collect();
            figures.previews.push(p);
        }
    }
    figures
}

/// RMS stitching error per level and overall, pooled over all measured points.
fn stitch_summary<'a>(
    entries: impl Iterator<Item = &'a (OcclusionLevel, sim::stitch_error::StitchErrorStats)> + Clone,
) -> BTreeMap<String, StitchSummary> {
    let pool = |pred: &dyn Fn(OcclusionLevel) -> bool| {
        let (mut sq, mut n, mut targets) = (0.0, 0usize, 0usize);
        for (l, st) in entries.clone() {
            if pred(*l) {
                sq += st.rms_m * st.rms_m * st.count as f64;
                n += st.count;
                targets += 1;
            }
        }
        StitchSummary { rms_mm: if n == 0 { 0.0 } else { (sq / n as f64).sqrt() * 1e3 }, points: n, targets }
    };
    let mut m: BTreeMap<String, StitchSummary> =
        OcclusionLevel::SCORED.iter().map(|&l| (l.name().to_string(), pool(&|x| x == l))).collect();
    m.insert("overall".to_string(), pool(&|_| true));
    m
}

/// Makes sure `dir` exists and is writable before a long run starts, so a bad `--out` fails at once.
pub fn prepare_output_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create output folder {}", dir.display()))?;
    let probe = dir.join(".lychee-sim-write-test");
    std::fs::write(&probe, b"").with_context(|| format!("output folder {} is not writable", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Writes `report.json`, `report.md`, `timing.json` and the hand-eye reports `handeye/calibration_K.json`
/// into `dir` (created if missing), as one unit: every file is written whole under a temporary name and the
/// set is renamed into place only when all are on disk, so a failure leaves none of them written or replaced.
pub fn write_outputs(dir: &Path, report: &Report, timing: &Timing, calibrations: &[CalibrationReport]) -> Result<()> {
    write_outputs_with_figures(dir, report, timing, calibrations, None)
}

/// [`write_outputs`]; with `figures`, also `report.html` (self-contained) and the figure files `figures/*`
/// that the richer `report.md` links to.
pub fn write_outputs_with_figures(
    dir: &Path,
    report: &Report,
    timing: &Timing,
    calibrations: &[CalibrationReport],
    figures: Option<&ReportFigures>,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create output folder {}", dir.display()))?;
    // Everything is rendered to bytes first and written as one unit: a full disk or a read-only folder
    // leaves no report half-written (and no new figure beside an old report).
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    for (k, c) in calibrations.iter().enumerate() {
        let report = c.report_json().context("hand-eye report")?;
        files.push((dir.join("handeye").join(format!("calibration_{k}.json")), report));
    }
    let timing_json = serde_json::to_vec_pretty(timing).context("timing.json")?;
    let mut markdown = report.to_markdown();
    if let Some(figures) = figures {
        let rendered = crate::report::html::render(report, figures)?;
        files.extend(rendered.files.into_iter().map(|(name, bytes)| (dir.join(name), bytes)));
        files.push((dir.join("report.html"), rendered.html.into_bytes()));
        markdown.push_str(&rendered.markdown);
        files.push((
            dir.join("targets.jsonl"),
            crate::report::records::jsonl(&figures.records.0).context("targets.jsonl")?,
        ));
        files.push((
            dir.join("detections.jsonl"),
            crate::report::records::jsonl(&figures.records.1).context("detections.jsonl")?,
        ));
    }
    files.push((dir.join("report.json"), report.to_json()));
    files.push((dir.join("report.md"), markdown.into_bytes()));
    files.push((dir.join("timing.json"), timing_json));
    let mut created = Vec::new();
    for folder in [dir.join("handeye"), dir.join("figures")] {
        if files.iter().any(|(p, _)| p.parent() == Some(folder.as_path())) && !folder.is_dir() {
            std::fs::create_dir_all(&folder)
                .with_context(|| format!("cannot create output folder {}", folder.display()))?;
            created.push(folder);
        }
    }
    if let Err(e) = interchange::write_all_atomic(&files) {
        for folder in &created {
            let _ = std::fs::remove_dir(folder); // only if still empty
        }
        return Err(e.into());
    }
    Ok(())
}
