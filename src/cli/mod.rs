//! The command line: one file per command, each with its `Args` and its `run`; `choices.rs` holds the closed
//! choices as `ValueEnum`s.

pub mod ablate;
pub mod bench;
pub mod calibrate;
pub mod choices;
pub mod compare;
pub mod detect;
pub mod eval;
pub mod generate;
pub mod merge;
pub mod render;
pub mod scene;
pub mod scene_stats;
pub mod train;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "lychee-sim", version, about = "Simulator and evaluator for lychee picking-point perception")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Generate scenes at every requested occlusion level, capture, detect and score them.
    Eval(eval::Args),
    /// Generate one scene and write scene.ply, targets.json and views.json.
    Scene(scene::Args),
    /// Render one capture of a scene folder's view or of a PLY mesh from a pose.
    Render(render::Args),
    /// Detect picking points in PLY clouds or capture folders; writes detections.json.
    Detect(detect::Args),
    /// Simulated hand-eye calibration: render a checkerboard from N arm poses, detect its corners, run
    /// Zhang's calibration and the paper's closed-loop eq. (1) (and Tsai–Lenz); writes handeye_report.json.
    Calibrate(calibrate::Args),
    /// Time a stage; prints one JSON line.
    Bench(bench::Args),
    /// Train the learned Fcaf3d-lychee detector on scenes generated in-process (cached in OUT/samples) or read
    /// from a generated set (--from-set), with validation F1 per epoch; writes OUT/fcaf3d-lychee.safetensors
    /// (best epoch), checkpoints for --resume, history.json, training_curve.svg and training_curve.png.
    Train(train::Args),
    /// The paper's Table 2 on our data (voxels none vs 1 cm, SE off/on, layer 4 at 2×) and the plain FCAF3D
    /// row of Table 1, each trained with the same recipe on the same scenes, scored on held-out test scenes;
    /// prints the table and writes OUT/ablation.json and OUT/ablation.md.
    Ablate(ablate::Args),
    /// The paper's Table 1 in simulation: trained detectors and the baseline scored on one held-out set, with
    /// 95 % intervals overall and per level, paired differences, the paper's pairwise orders and Kendall's τ;
    /// writes OUT/comparison.json and OUT/comparison.md.
    Compare(compare::Args),
    /// Write a synthetic training set: per scene the three captures (colour, DEPTH16, IR16, calibrations, arm
    /// poses), the labelled stitched cloud and ground truth, plus mmdetection3d, COCO-keypoint and YOLO-pose
    /// layouts and a manifest with checksums. Resumable; shardable (docs/datasets.md).
    Generate(generate::Args),
    /// Build a sharded training set's info files, COCO and YOLO files and manifest once every shard is done.
    Merge(merge::Args),
    /// Generate N scenes per requested level and report how the primaries' measured occlusion lands.
    SceneStats(scene_stats::Args),
}

impl Command {
    /// The long runs of many scenes, which get the heap tuning of `main`.
    pub fn is_long_run(&self) -> bool {
        matches!(
            self,
            Command::Eval(_) | Command::Generate(_) | Command::Train(_) | Command::Ablate(_) | Command::Compare(_)
        )
    }

    /// Runs the command.
    pub fn run(self) -> Result<()> {
        match self {
            Command::Eval(args) => eval::run(args),
            Command::Scene(args) => scene::run(args),
            Command::Render(args) => render::run(args),
            Command::Detect(args) => detect::run(args),
            Command::Calibrate(args) => calibrate::run(args),
            Command::Bench(args) => bench::run(args),
            Command::Train(args) => train::run(args),
            Command::Ablate(args) => ablate::run(args),
            Command::Compare(args) => compare::run(args),
            Command::Generate(args) => generate::run(args),
            Command::Merge(args) => merge::run(args),
            Command::SceneStats(args) => scene_stats::run(args),
        }
    }
}
