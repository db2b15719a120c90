//! `lychee-sim generate`: a synthetic training set, resumable and shardable (docs/datasets.md).

use std::path::PathBuf;

use anyhow::{bail, Result};
use lychee_sim::evaluate::prepare_output_dir;
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario: `paper` (embedded) or a TOML file.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Scenes in the whole set (all shards together).
    #[arg(long)]
    count: u64,
    /// Run seed (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Make only the scenes i with i % N == I (default: from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX,
    /// else the whole set).
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Colour images as JPEG (quality 95) instead of PNG.
    #[arg(long)]
    jpeg: bool,
    /// Worker threads (default: RAYON_NUM_THREADS or all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// The set's folder.
    #[arg(long)]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args { scenario, count, seed, shard, jpeg, threads, out, no_progress } = args;
    use lychee_sim::generate::{generate, shard::Shard, GenerateOptions};
    if count == 0 {
        bail!("--count must be at least 1");
    }
    if threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let shard = match shard.as_deref() {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env()?.unwrap_or(Shard::WHOLE),
    };
    let scenario = Scenario::load(&scenario)?;
    let run_seed = seed.unwrap_or(scenario.seed);
    let ctx = RunContext::new(scenario)?;
    prepare_output_dir(&out)?;
    let opts = GenerateOptions { count, run_seed, shard, jpeg, threads, out: out.clone(), progress: !no_progress };
    eprintln!(
        "lychee-sim generate: scenario `{}`, seed {run_seed}, {count} scenes, shard {}, {}",
        ctx.scenario.name,
        shard.label(),
        if jpeg { "JPEG colour" } else { "PNG colour" }
    );
    let s = generate(&ctx, &opts)?;
    let next = if s.merged {
        format!("wrote {}/manifest.json", out.display())
    } else {
        format!("run `lychee-sim merge --out {}` once every shard is done", out.display())
    };
    println!(
        "shard {}: {} scenes ({} made, {} already complete) in {:.1} s on {} threads ({:.2} scenes/min); {next}",
        shard.label(),
        s.scenes,
        s.generated,
        s.skipped,
        s.total_s,
        s.threads,
        s.scenes_per_minute
    );
    if let Some(disk) = &s.disk {
        println!("disk: {}", disk.summary());
    }
    Ok(())
}
