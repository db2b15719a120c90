//! The run context: everything a run needs, built once from a scenario, and the seeds and stage times every
//! run shares.

use anyhow::Result;
use serde::Serialize;

use crate::scenario::Scenario;

/// Everything the loop needs, built once from a scenario.
pub struct RunContext {
    /// The scenario.
    pub scenario: Scenario,
    /// The arm.
    pub arm: sim::robot::arm::Arm,
    /// Episode settings (capture plan, encoder and sensor noise).
    pub episode: sim::episode::EpisodeConfig,
    /// The simulated hand-eye calibration whose X̂ the episodes use.
    pub hand_eye: sim::hand_eye::HandEyeConfig,
    /// The detector.
    pub detector: crate::detectors::SceneDetector,
}

impl RunContext {
    /// Builds the context of a scenario.
    pub fn new(scenario: Scenario) -> Result<Self> {
        let episode = sim::episode::EpisodeConfig::new(
            scenario.capture.clone(),
            scenario.encoder.clone(),
            scenario.sensor.clone(),
            scenario.physics.clone(),
        )?;
        let mut hand_eye = scenario.hand_eye.calibration.clone();
        hand_eye.encoder = episode.encoder.clone();
        hand_eye.flange_from_depth_true = episode.flange_from_depth_true;
        // The checkerboard is seen by the same device's colour camera as the captures.
        hand_eye.device = episode.device.clone();
        hand_eye.validate()?;
        let detector = crate::detectors::SceneDetector::from_name(
            &scenario.detector.name,
            scenario.detector.timeout(),
            scenario.detector.weights.as_deref(),
        )?;
        Ok(Self { scenario, arm: sim::robot::arm::Arm::aubo_i5(), episode, hand_eye, detector })
    }

    /// The context of a scenario scored with `detector` (an in-process one, which `[detector] name` cannot
    /// name), reported under `name`.
    pub fn with_detector(
        mut scenario: Scenario,
        name: &str,
        detector: crate::detectors::SceneDetector,
    ) -> Result<Self> {
        // The scenario's own detector is never loaded: the geometric one stands in while the context is built.
        scenario.detector.name = "geometric".into();
        scenario.detector.weights = None;
        let mut ctx = Self::new(scenario)?;
        ctx.scenario.detector.name = name.to_string();
        ctx.detector = detector;
        Ok(ctx)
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
    pub(crate) fn add(&mut self, o: &StageTimes) {
        self.scene_s += o.scene_s;
        self.capture_s += o.capture_s;
        self.pipeline_s += o.pipeline_s;
        self.detect_s += o.detect_s;
    }
}

/// The seed of scene `index` of a run.
pub fn scene_seed(run_seed: u64, index: u64) -> u64 {
    scenes::rng::derive_seed(run_seed, index, "eval/scene")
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
