//! `lychee-sim train`: the learned detectors (Fcaf3d-lychee, FCAF3D, TR3D; docs/learned-detector.md), and the
//! options it shares with `ablate`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

use super::choices::library_name;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    train: TrainArgs,
    /// Continue an interrupted run in OUT (same options).
    #[arg(long)]
    resume: bool,
    /// Stop after this many epochs of this invocation (continue later with --resume).
    #[arg(long)]
    stop_after: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { train, resume, stop_after } = args;
    let (ctx, mut opts) = train_options(train)?;
    opts.resume = resume;
    opts.stop_after_epochs = stop_after;
    let history = lychee_sim::train::train(&ctx, &opts)?;
    if let Some(best) = history.iter().max_by(|a, b| a.val_f1.total_cmp(&b.val_f1)) {
        println!(
            "best epoch {}: validation F1 {:.3} at score ≥ {:.2} → {}",
            best.epoch,
            best.val_f1,
            best.val_threshold,
            opts.out.join(format!("{}.safetensors", opts.model_name)).display()
        );
    }
    Ok(())
}

/// The options `train` and `ablate` share.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Scenario whose scenes, sensor and pipeline produce the training clouds (`paper` or a TOML file).
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// The model: `fcaf3d-lychee` (the paper's), `fcaf3d` (FCAF3D: no SE, layer 4 at 2×, head from stride 8,
    /// the inside-box assigner 27 / 18, box targets and the IoU loss, no segmentation) or `tr3d` (TR3D: no SE,
    /// stages 2–4 at one width, TR3D's neck with head levels at strides 16 and 32, the 6 locations nearest a
    /// box's centre, the DIoU loss, no centerness, no segmentation) or `votenet` (VoteNet: PointNet++, one vote
    /// per seed, distances scaled from rooms to a cluster; presets `cpu` and `paper` only).
    #[arg(long, value_parser = library_name(&lychee_sim::detectors::LEARNED_NAMES), default_value = "fcaf3d-lychee")]
    model: String,
    /// Width preset: `cpu` (the documented light configuration for CPU training), `paper` (the paper's
    /// widths) or `layer4-512` (the paper's widths with layer 4 at 512, FCAF3D's own). Presets name widths only.
    #[arg(long, value_parser = library_name(&learned::fcaf3d::Fcaf3dConfig::PRESET_NAMES), default_value = "cpu")]
    preset: String,
    /// The training box around each picking point: W × W × 2W metres (the default 2 × 2 × 4 cm: 0.02). Labels
    /// only: detections are scored at their point.
    #[arg(long, value_name = "W")]
    box_width_m: Option<f32>,
    /// TR3D: the head level every box is assigned to (TR3D's `label2level`, one level for the one class):
    /// 0 (stride 16) or 1 (stride 32).
    #[arg(long, value_name = "LEVEL")]
    head_level: Option<usize>,
    /// Turn the squeeze-excitation blocks off (the paper's ablation).
    #[arg(long)]
    no_se: bool,
    /// Turn the auxiliary organ segmentation head off (its labels come from the simulator).
    #[arg(long)]
    no_aux_seg: bool,
    /// Fcaf3d-lychee with FCAF3D's box supervision instead of picking-point targets: the inside-box assigner
    /// (27 / 18), centerness of the box, face distances with the IoU loss (the comparison's
    /// `fcaf3d-lychee-box` row, with --no-aux-seg).
    #[arg(long)]
    box_supervision: bool,
    /// Training scenes.
    #[arg(long, default_value_t = 120)]
    scenes: usize,
    /// Validation scenes (choose the best epoch and the score threshold).
    #[arg(long, default_value_t = 30)]
    val_scenes: usize,
    /// Epochs (FCAF3D: 12, learning rate ×0.1 after 8 and 11; milestones scale with --epochs).
    #[arg(long, default_value_t = 12)]
    epochs: usize,
    /// Scenes per optimisation step.
    #[arg(long, default_value_t = 1)]
    batch_size: usize,
    /// Initial learning rate (AdamW).
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Train without the augmentations (flips, ±5°, scale 0.9–1.1, σ 0.1 m translation).
    #[arg(long)]
    no_augment: bool,
    /// Run seed: scene seeds, order, augmentations (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Output folder.
    #[arg(long, default_value = "out/train")]
    out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
    /// Train on the scenes of a set `lychee-sim generate` wrote to DIR (all its complete scenes) instead of
    /// --scenes scenes generated in-process.
    #[arg(long, value_name = "DIR", conflicts_with = "scenes")]
    from_set: Option<PathBuf>,
    /// Validate on the scenes of a generated set in DIR instead of --val-scenes scenes generated in-process.
    #[arg(long, value_name = "DIR", conflicts_with = "val_scenes")]
    val_from_set: Option<PathBuf>,
}

/// The evaluation context and training options of `args`.
pub fn train_options(args: TrainArgs) -> Result<(RunContext, lychee_sim::train::TrainOptions)> {
    let scenario = Scenario::load(&args.scenario)?;
    let name = args.model.as_str();
    if (args.no_se || args.no_aux_seg || args.box_supervision) && name != lychee_sim::detectors::LEARNED_NAME {
        anyhow::bail!("--no-se, --no-aux-seg and --box-supervision are Fcaf3d-lychee's ablations; `{name}` has none");
    }
    if args.head_level.is_some() && name != lychee_sim::detectors::TR3D_NAME {
        anyhow::bail!("--head-level is TR3D's choice of head level; `{name}` has no such option");
    }
    let train_box_m = args.box_width_m.map(|w| [w, w, 2.0 * w]);
    let model = if name == lychee_sim::detectors::VOTENET_NAME {
        let mut model = learned::votenet::VoteNetConfig::preset(&args.preset).context("--preset")?;
        model.train_box_m = train_box_m;
        learned::network::NetworkConfig::VoteNet(model)
    } else {
        let widths = learned::fcaf3d::Fcaf3dConfig::preset(&args.preset).context("--preset")?;
        let mut model = match name {
            lychee_sim::detectors::FCAF3D_NAME => learned::fcaf3d::Fcaf3dConfig::fcaf3d(&widths),
            lychee_sim::detectors::TR3D_NAME => {
                learned::fcaf3d::Fcaf3dConfig::tr3d(&widths, args.head_level.unwrap_or(0))
            }
            _ => widths,
        };
        model.validate().context("--head-level")?;
        model.se &= !args.no_se;
        if args.no_aux_seg {
            model.seg_classes = 0;
        }
        if args.box_supervision {
            let fcaf3d = learned::fcaf3d::Fcaf3dConfig::fcaf3d(&model);
            model.target = fcaf3d.target;
            model.assigner_min_locations = fcaf3d.assigner_min_locations;
            model.assigner_top_k = fcaf3d.assigner_top_k;
        }
        model.train_box_m = train_box_m;
        learned::network::NetworkConfig::Sparse(model)
    };
    model.validate().context("--box-width-m")?;
    let epochs = args.epochs;
    let mut recipe = learned::fcaf3d::TrainConfig {
        epochs,
        batch_size: args.batch_size,
        lr: args.lr,
        seed: args.seed.unwrap_or(scenario.seed),
        ..Default::default()
    };
    // FCAF3D's milestones (after epochs 8 and 11 of 12), scaled to the requested length.
    recipe.lr_milestones = [8usize, 11].iter().map(|&m| (m * epochs).div_ceil(12)).filter(|&m| m < epochs).collect();
    if args.no_augment {
        recipe.augmentation = learned::fcaf3d::Augmentation::none();
    }
    let ctx = RunContext::new(scenario)?;
    let opts = lychee_sim::train::TrainOptions {
        model_name: args.model,
        model,
        recipe,
        train_scenes: args.scenes,
        val_scenes: args.val_scenes,
        out: args.out,
        resume: false,
        progress: !args.no_progress,
        stop_after_epochs: None,
        samples_dir: None,
        input: lychee_sim::train::samples::CloudInput::Voxelised,
        train_from_set: args.from_set,
        val_from_set: args.val_from_set,
    };
    Ok((ctx, opts))
}
