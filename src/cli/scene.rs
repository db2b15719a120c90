//! `lychee-sim scene`: one scene's files (scene.ply, targets.json, views.json; docs/scenes.md).

use std::path::PathBuf;

use anyhow::{Context, Result};
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

use scenes::OcclusionLevel;

use super::choices::library_enum;

#[derive(clap::Args)]
pub struct Args {
    /// Scene seed.
    #[arg(long)]
    seed: u64,
    /// Requested occlusion level of the primary target; none: natural.
    #[arg(long, value_parser = library_enum(&OcclusionLevel::SCORED, OcclusionLevel::name))]
    occlusion: Option<OcclusionLevel>,
    /// Scenario: `paper` (embedded) or a TOML file.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also write preview.png: the colour camera's view from the frontal capture pose.
    #[arg(long)]
    preview: bool,
    /// Also write a rerun recording of the scene and its capture poses (docs/rerun.md; needs a build with
    /// `--features rerun`).
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { seed, occlusion, scenario, out, preview, rerun } = args;
    let ctx = RunContext::new(Scenario::load(&scenario)?)?;
    lychee_sim::scene_export::write_scene(&ctx, seed, occlusion, preview, &out, rerun.as_deref())
        .with_context(|| format!("scene --seed {seed}"))?;
    let extra = if preview { ", preview.png" } else { "" };
    println!("wrote {}/scene.ply, scene.obj, scene.mtl, targets.json, views.json{extra}", out.display());
    if let Some(path) = &rerun {
        println!("wrote {}", path.display());
    }
    Ok(())
}
