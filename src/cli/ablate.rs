//! `lychee-sim ablate`: the paper's Table 2 rows (and Table 1's plain FCAF3D) trained with one recipe on the
//! same scenes and scored on held-out test scenes (docs/learned-detector.md).

use std::path::PathBuf;

use anyhow::{bail, Result};

use super::train::{train_options, TrainArgs};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    train: TrainArgs,
    /// Held-out test scenes every row is scored on.
    #[arg(long, default_value_t = 30)]
    test_scenes: usize,
    /// Test on the scenes of a set `lychee-sim generate` wrote to DIR instead of --test-scenes scenes
    /// generated in-process.
    #[arg(long, value_name = "DIR", conflicts_with = "test_scenes")]
    test_from_set: Option<PathBuf>,
    /// Only these rows (comma-separated: fcaf3d-lychee, no-voxel, no-se, layer4-2x, no-aux-seg, fcaf3d-plain,
    /// geometric: the untrained baseline).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Continue an interrupted ablation in OUT (same options): keep its finished rows, continue the row it
    /// was training.
    #[arg(long)]
    resume: bool,
    /// Stop (resumably) after this many training epochs of this invocation, over all rows.
    #[arg(long)]
    stop_after: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { train, test_scenes, test_from_set, only, resume, stop_after } = args;
    if test_scenes == 0 {
        bail!("--test-scenes must be at least 1");
    }
    if stop_after == Some(0) {
        bail!("--stop-after must be at least 1");
    }
    let (ctx, mut base) = train_options(train)?;
    if base.model_name != lychee_sim::detectors::LEARNED_NAME {
        bail!("ablate varies Fcaf3d-lychee (its `fcaf3d-plain` row is FCAF3D): drop --model {}", base.model_name);
    }
    base.resume = resume;
    base.stop_after_epochs = stop_after;
    let opts = lychee_sim::train::ablate::AblateOptions { base, test_scenes, test_from_set, only };
    let results = lychee_sim::train::ablate::ablate(&ctx, &opts)?;
    let differences = lychee_sim::train::ablate::differences_from_base(&opts.base.out, &results)?;
    print!("{}", lychee_sim::train::ablate::table(&results, &differences));
    println!("→ {}", opts.base.out.join("ablation.json").display());
    Ok(())
}
