//! The scenes of a `generate` run, made in memory: what `generate` writes to disk and what the Python
//! package's `episode()` hands over as arrays, from one implementation.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use anyhow::{bail, Context, Result};
use nalgebra::Isometry3;

use scenes::OcclusionLevel;

use crate::runner::{build_scene, calibrate, capture_built_scene, hand_eye_estimates, CapturedScene, RunContext};
use crate::scenario::Conditions;

/// The seed of scene `index` of a training-set run: its own stream (`generate/scene`), so training scenes are
/// never the scenes `eval` scores with the same run seed.
pub fn scene_seed(run_seed: u64, index: u64) -> u64 {
    scenes::rng::derive_seed(run_seed, index, "generate/scene")
}

/// The requested level of scene `index`: the scenario's requested levels in turn.
pub fn scene_level(levels: &[OcclusionLevel], index: u64) -> Result<OcclusionLevel> {
    if levels.is_empty() {
        bail!("the scenario requests no occlusion level");
    }
    Ok(levels[(index % levels.len() as u64) as usize])
}

/// One scene of a run, captured and piped, before anything is written.
pub struct MadeScene {
    /// Global index of the scene in the set.
    pub index: u64,
    /// The run's seed.
    pub run_seed: u64,
    /// Its seed ([`scene_seed`]).
    pub seed: u64,
    /// The occlusion level requested for its primary target.
    pub requested: OcclusionLevel,
    /// The hand-eye estimate X̂ its views were stitched with.
    pub flange_from_depth_estimate: Isometry3<f64>,
    /// The scene, its views and the pipeline's output.
    pub captured: CapturedScene,
    /// The stitched, filtered cloud in `base` before voxels (`cloud.ply`), each point's organ code and
    /// instance from its exact ray hit; no normals.
    pub labelled_cloud: detector::PointCloud,
    /// The `[mix]` conditions it was made under (`None` without `[mix]`).
    pub conditions: Option<Conditions>,
}

/// The state a run's scenes share beyond its [`RunContext`]: the hand-eye estimates X̂ (calibrated once per run)
/// and a context per `[mix]` combination, made when a scene first needs it.
pub struct SceneMaker {
    run_seed: u64,
    estimates: Vec<Isometry3<f64>>,
    mixed: Mutex<BTreeMap<Conditions, Arc<RunContext>>>,
}

impl SceneMaker {
    /// The scene maker of run `run_seed` of `ctx`: runs (or reads from the cache) the run's hand-eye
    /// calibrations, as `eval` and `generate` do.
    pub fn new(ctx: &RunContext, run_seed: u64, progress: bool) -> Result<Self> {
        let estimates = hand_eye_estimates(&calibrate(ctx, run_seed, progress)?)?;
        if estimates.is_empty() {
            bail!("the scenario runs no hand-eye calibration");
        }
        Ok(Self { run_seed, estimates, mixed: Mutex::new(BTreeMap::new()) })
    }

    /// The run seed.
    #[must_use]
    pub fn run_seed(&self) -> u64 {
        self.run_seed
    }

    /// The context of scene `index`: `ctx` itself without `[mix]`, else the one of the scene's conditions (the
    /// run's hand-eye estimates serve them all: the arm is calibrated once, whatever the orchard's conditions).
    fn context_of(&self, ctx: &RunContext, index: u64) -> Result<Option<Arc<RunContext>>> {
        if ctx.scenario.mix.is_none() {
            return Ok(None);
        }
        let conditions = ctx.scenario.scene_conditions(self.run_seed, index);
        let mut mixed = self.mixed.lock().map_err(|_| anyhow::anyhow!("a scene thread panicked"))?;
        if let Some(c) = mixed.get(&conditions) {
            return Ok(Some(Arc::clone(c)));
        }
        let scenario = ctx.scenario.with_conditions(&conditions)?;
        let made = Arc::new(RunContext::new(scenario)?);
        mixed.insert(conditions, Arc::clone(&made));
        Ok(Some(made))
    }

    /// Makes scene `index` of the run: built at the requested level (the scenario's levels in turn, or
    /// `level` where given), captured with X̂ number `index mod calibrations` and run through the pipeline,
    /// exactly as `generate` does. `with` gets the scene and the context it was made in.
    pub fn make<T>(
        &self,
        ctx: &RunContext,
        index: u64,
        level: Option<OcclusionLevel>,
        with: impl FnOnce(&RunContext, MadeScene) -> Result<T>,
    ) -> Result<T> {
        let seed = scene_seed(self.run_seed, index);
        let requested = match level {
            Some(l) => l,
            None => scene_level(&ctx.scenario.requested_levels(), index)?,
        };
        (|| {
            let mixed = self.context_of(ctx, index)?;
            let scene_ctx = mixed.as_deref().unwrap_or(ctx);
            let x_hat = self.estimates[(index % self.estimates.len() as u64) as usize];
            let built = build_scene(scene_ctx, seed, Some(requested))?;
            let captured = capture_built_scene(scene_ctx, seed, built, &x_hat, scene_ctx.episode.color_coverage)?;
            let mut labelled_cloud = captured.out.stitched_in_base.clone();
            crate::organ_labels::label_organs(&captured.scene.mesh, &mut labelled_cloud)?;
            labelled_cloud.normals = None;
            let made = MadeScene {
                index,
                run_seed: self.run_seed,
                seed,
                requested,
                flange_from_depth_estimate: x_hat,
                captured,
                labelled_cloud,
                conditions: mixed.is_some().then(|| scene_ctx.scenario.conditions()),
            };
            with(scene_ctx, made)
        })()
        .with_context(|| format!("scene {index} (seed {seed})"))
    }
}
