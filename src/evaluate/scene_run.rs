//! One scene run: build the scene (and plan its views), capture it from the three poses through the pipeline,
//! then detect, cut and score it.

use std::time::Instant;

use anyhow::{Context, Result};
use glam::Vec3;

use scenes::{OcclusionLevel, Scene};
use sensor_model::ColorCoverage;

use super::context::{RunContext, StageTimes};
use crate::frames::capture_frame;
use crate::metrics::{match_scene, ScoredDetection, ScoredTarget};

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
    /// Its rerun recording, `.rrd` bytes (only where [`Keep::recording`] asked: [`crate::rerun_recording`]).
    pub recording: Option<Vec<u8>>,
}

/// What a scene run keeps besides its scores.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Keep {
    /// The report's preview of the scene (frontal colour and depth images, the stitched cloud).
    pub preview: bool,
    /// A rerun recording of the scene ([`SceneOutcome::recording`]).
    pub recording: bool,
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
        let cameras = sim::episode::posed_cameras(&ctx.episode.device, poses);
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

/// A scene built, captured from its three poses and run through the perception pipeline (no detector yet).
pub struct CapturedScene {
    /// The scene as built (occlusion measured from the capture views).
    pub scene: Scene,
    /// How the capture plan fared in the collision check.
    pub arm_plan: ArmPlan,
    /// The captures and the scene at the cut.
    pub episode: sim::episode::Episode,
    /// Error of the hand-eye estimate the pipeline was given: (rotation, radians; translation, metres).
    pub hand_eye_error: (f64, f64),
    /// The stitched, filtered, voxelised cloud in `base`.
    pub out: detector::PipelineOutput,
    /// Stage times of the scene, capture and pipeline (the detector's is 0).
    pub times: StageTimes,
}

/// Builds scene `seed` at `requested`, captures it with X̂ = `flange_from_depth_estimate` and runs the
/// pipeline: everything of [`run_scene_with_preview`] before the detector (training sets use it too). The
/// captures render colour where `color` says: [`ColorCoverage::Registered`] unless a capture's image is shown.
pub fn capture_scene(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    flange_from_depth_estimate: &nalgebra::Isometry3<f64>,
    color: ColorCoverage,
) -> Result<CapturedScene> {
    let t0 = Instant::now();
    let built = build_scene(ctx, seed, Some(requested))?;
    let scene_s = t0.elapsed().as_secs_f64();
    let mut captured = capture_built_scene(ctx, seed, built, flange_from_depth_estimate, color)?;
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
    color: ColorCoverage,
) -> Result<CapturedScene> {
    let t1 = Instant::now();
    let config = sim::episode::EpisodeConfig { color_coverage: color, ..ctx.episode.clone() };
    let episode = sim::episode::Episode::run(&ctx.arm, &scene, &poses, &config, seed)
        .with_context(|| format!("scene seed {seed}: capture"))?;
    let t2 = Instant::now();
    let frames: Vec<detector::CaptureFrame> =
        episode.captures.iter().map(|c| capture_frame(&c.capture, c.base_from_flange_measured)).collect();
    let out = detector::run_pipeline(&frames, flange_from_depth_estimate, &ctx.pipeline)
        .with_context(|| format!("scene seed {seed}: pipeline"))?;
    let t3 = Instant::now();
    let times = StageTimes {
        scene_s: 0.0,
        capture_s: (t2 - t1).as_secs_f64(),
        pipeline_s: (t3 - t2).as_secs_f64(),
        detect_s: 0.0,
    };
    let hand_eye_error = episode.hand_eye_error(flange_from_depth_estimate);
    Ok(CapturedScene { scene, arm_plan, episode, hand_eye_error, out, times })
}

/// Runs one scene end to end with the hand-eye estimate `flange_from_depth_estimate` (X̂), keeping what `keep`
/// asks for besides the scores.
pub fn run_scene_with_preview(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    flange_from_depth_estimate: &nalgebra::Isometry3<f64>,
    keep: Keep,
) -> Result<SceneOutcome> {
    // The preview and the recording show whole colour images; otherwise colour is read only through the cloud.
    let color = if keep.preview || keep.recording { ColorCoverage::Full } else { ColorCoverage::Registered };
    let captured = capture_scene(ctx, seed, requested, flange_from_depth_estimate, color)?;
    score_captured_scene(ctx, seed, requested, captured, keep)
}

/// The detector, the cut test and the scoring of a captured scene: the rest of [`run_scene_with_preview`].
pub fn score_captured_scene(
    ctx: &RunContext,
    seed: u64,
    requested: OcclusionLevel,
    captured: CapturedScene,
    keep: Keep,
) -> Result<SceneOutcome> {
    let CapturedScene { scene, arm_plan, episode, hand_eye_error, out, times } = captured;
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
    let recording = if keep.recording {
        let run = format!(
            "eval: scenario `{}`, detector `{}`, wind `{}`",
            ctx.scenario.name, ctx.scenario.detector.name, ctx.scenario.physics.wind
        );
        let scene_record = crate::rerun_recording::EvalScene {
            run: &run,
            seed,
            requested,
            scene: &scene,
            episode: &episode,
            pipeline: &out,
            detections: &dets,
            outcomes: &records.1,
        };
        let id = format!("eval {} {seed:016x}", requested.name());
        Some(
            crate::rerun_recording::eval_scene(&id, &scene_record)
                .with_context(|| format!("scene seed {seed}: rerun"))?,
        )
    } else {
        None
    };
    let preview = if keep.preview {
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
        hand_eye_error,
        times: StageTimes { detect_s: (t4 - t3).as_secs_f64(), ..times },
        preview,
        records,
        recording,
    })
}
