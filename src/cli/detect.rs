//! `lychee-sim detect`: picking points in PLY clouds or capture folders, written as detections.json
//! (docs/sensor.md).

use std::path::PathBuf;

use anyhow::Result;
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

use super::choices::library_name;

#[derive(clap::Args)]
pub struct Args {
    /// PLY clouds (one frame) or capture folders (depth.png, color.png, calibration.json, flange_pose.json).
    #[arg(long, num_args = 1.., required = true)]
    input: Vec<PathBuf>,
    /// Hand-eye estimate for capture folders: JSON with `flange_from_depth` (4×4 row-major), or calibrate's
    /// handeye_report.json.
    #[arg(long)]
    hand_eye: Option<PathBuf>,
    /// Detector: `fcaf3d-lychee` (the paper's), `fcaf3d` (FCAF3D), `tr3d` (TR3D) or `votenet` (VoteNet, which
    /// fails its overfit check: docs/learned-detector.md), each with its shipped weights, or `geometric` (the
    /// baseline).
    #[arg(long, value_parser = library_name(&lychee_sim::detectors::BUILT_IN_NAMES), default_value = "fcaf3d-lychee")]
    detector: String,
    /// Weights of a learned detector (default: the shipped ones).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Scenario whose [pipeline] parameters apply (`paper` or a TOML file).
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
    /// Also write a rerun recording of the clouds and the detections (docs/rerun.md; needs a build with
    /// `--features rerun`).
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { input, hand_eye, detector, weights, scenario, out, rerun } = args;
    if let Some(path) = &rerun {
        lychee_sim::rerun_recording::check_request(path)?;
    }
    let ctx = RunContext::new(Scenario::load(&scenario)?)?;
    let chosen = lychee_sim::detectors::SceneDetector::from_name(
        &detector,
        ctx.scenario.detector.timeout(),
        weights.as_deref(),
    )?;
    let found = lychee_sim::detect_cmd::detect(&input, hand_eye.as_deref(), &ctx.scenario.pipeline, &chosen)?;
    let mut bytes = Vec::new();
    detector::write_detections_json(&found.detections, &mut bytes)?;
    let mut files = vec![(out.clone(), bytes)];
    if let Some(path) = &rerun {
        let run = format!("detect: detector `{}`, {:?} frame", detector, found.frame);
        let recording = lychee_sim::rerun_recording::detect_run(
            "detect",
            &run,
            &found.filtered_per_input(),
            &found.voxelised,
            &found.detections,
        )?;
        interchange::create_parent_dir(path)?;
        files.push((path.clone(), recording));
    }
    interchange::write_all_atomic(&files)?;
    println!("{} detections ({:?} frame) → {}", found.detections.len(), found.frame, out.display());
    if let Some(path) = &rerun {
        println!("wrote {}", path.display());
    }
    Ok(())
}
