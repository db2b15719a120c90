//! `lychee-sim merge`: a sharded training set's set-level files, once every shard is done
//! (docs/datasets.md).

use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args)]
pub struct Args {
    /// The set's folder (the shards' common --out).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let out = args.out;
    let m = lychee_sim::generate::merge::merge(&out)?;
    println!(
        "merged {} scenes from {} shards (train {}, val {}; {} boxes; keypoints visible {}, hidden {}) → {}/manifest.json",
        m.scenes,
        m.shards,
        m.splits.get("train").copied().unwrap_or(0),
        m.splits.get("val").copied().unwrap_or(0),
        m.boxes,
        m.keypoints_by_visibility.get(&2).copied().unwrap_or(0),
        m.keypoints_by_visibility.get(&1).copied().unwrap_or(0),
        out.display()
    );
    println!("disk: {}", m.disk.summary());
    Ok(())
}
