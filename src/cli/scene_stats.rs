//! `lychee-sim scene-stats`: N scenes per requested level, and how the primaries' measured occlusion lands.

use std::path::PathBuf;

use anyhow::{bail, Result};
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

#[derive(clap::Args)]
pub struct Args {
    /// Scenes per level.
    #[arg(long, default_value_t = 100)]
    per_level: usize,
    /// Run seed (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Scenario: `paper` (embedded) or a TOML file.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Also write the statistics as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { per_level, seed, scenario, json } = args;
    if per_level == 0 {
        bail!("--per-level must be at least 1");
    }
    let scenario = Scenario::load(&scenario)?;
    let seed = seed.unwrap_or(scenario.seed);
    let ctx = RunContext::new(scenario)?;
    eprintln!("lychee-sim scene-stats: scenario `{}`, seed {seed}, {per_level} scenes per level", ctx.scenario.name);
    let stats = lychee_sim::scene_stats::scene_stats(&ctx, seed, per_level)?;
    print!("{}", lychee_sim::scene_stats::stats_table(&stats));
    if let Some(path) = json {
        let mut bytes = serde_json::to_vec_pretty(&stats)?;
        bytes.push(b'\n');
        interchange::write_atomic(&path, &bytes)?;
    }
    Ok(())
}
