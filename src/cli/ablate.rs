//! `lychee-sim ablate`: the paper's Table 2 rows (and Table 1's plain FCAF3D) trained with one recipe on the
//! same scenes and scored on held-out test scenes (docs/learned-detector.md).

use anyhow::{bail, Result};

use super::train::{train_options, TrainArgs};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    train: TrainArgs,
    /// Held-out test scenes every row is scored on.
    #[arg(long, default_value_t = 30)]
    test_scenes: usize,
    /// Only these rows (comma-separated: fcaf3d-lychee, no-voxel, no-se, layer4-2x, fcaf3d-plain).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { train, test_scenes, only } = args;
    if test_scenes == 0 {
        bail!("--test-scenes must be at least 1");
    }
    let (ctx, base) = train_options(train)?;
    let opts = lychee_sim::train::ablate::AblateOptions { base, test_scenes, only };
    let results = lychee_sim::train::ablate::ablate(&ctx, &opts)?;
    print!("{}", lychee_sim::train::ablate::table(&results));
    println!("→ {}", opts.base.out.join("ablation.json").display());
    Ok(())
}
