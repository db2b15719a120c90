//! `lychee-sim render`: one capture of a scene folder's view or of a PLY mesh from a pose (docs/sensor.md).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use lychee_sim::render_cmd::{output_files, render, RenderInput};
use sensor_model::{ColorResolution, DepthMode, DeviceCalibration, NoiseConfig, RendererKind};

use super::choices::{library_enum, library_name};

#[derive(clap::Args)]
pub struct Args {
    /// A `lychee-sim scene` folder (scene.ply + views.json).
    #[arg(long, conflicts_with = "mesh")]
    scene: Option<PathBuf>,
    /// The view of the scene folder (0 = frontal, 1 = left45, 2 = right45).
    #[arg(long, default_value_t = 0)]
    view: usize,
    /// Any PLY mesh in the base frame (metres).
    #[arg(long, requires = "pose")]
    mesh: Option<PathBuf>,
    /// JSON file with `base_from_depth` (4×4 row-major), for --mesh.
    #[arg(long)]
    pose: Option<PathBuf>,
    /// Depth mode (passive-ir: no depth, IR from ambient light only).
    #[arg(long, value_parser = library_enum(&DepthMode::ALL_WITH_PASSIVE_IR, DepthMode::name),
          default_value = DepthMode::NfovUnbinned.name())]
    mode: DepthMode,
    /// Colour resolution (1536p and 3072p are 4:3).
    #[arg(long, value_parser = library_enum(&ColorResolution::ALL, ColorResolution::name),
          default_value = ColorResolution::default().name())]
    color_resolution: ColorResolution,
    /// Draw the device's factory calibration from this seed (around the reference device); absent: the
    /// reference device.
    #[arg(long)]
    device_seed: Option<u64>,
    /// Sensor noise (`none`: exact geometry).
    #[arg(long, value_parser = library_name(&NoiseConfig::PRESET_NAMES), default_value = "indoor")]
    noise: String,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Renderer: the ray caster (CPU), or the rasteriser (Vulkan; lavapipe without a GPU).
    #[arg(long, value_parser = library_enum(&RendererKind::ALL, RendererKind::name),
          default_value = RendererKind::default().name())]
    renderer: RendererKind,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also write a rerun recording of the capture (docs/rerun.md; needs a build with `--features rerun`).
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let Args { scene, view, mesh, pose, mode, color_resolution, device_seed, noise, seed, renderer, out, rerun } = args;
    let input = match (scene, mesh, pose) {
        (Some(dir), None, _) => RenderInput::SceneView { dir, view },
        (None, Some(mesh), Some(pose)) => RenderInput::MeshPose { mesh, pose },
        _ => bail!("give --scene DIR [--view K], or --mesh FILE.ply --pose FILE.json"),
    };
    let calibration = match device_seed {
        None => DeviceCalibration::reference_for_mode(mode).with_color_resolution(color_resolution),
        Some(seed) => DeviceCalibration::sample(mode, color_resolution, seed),
    };
    let noise = NoiseConfig::from_name(&noise).context("--noise")?;
    render(&input, &calibration, &noise, seed, renderer, &out, rerun.as_deref())?;
    println!("wrote {}/{}", out.display(), output_files(&calibration).join(", "));
    if let Some(path) = &rerun {
        println!("wrote {}", path.display());
    }
    Ok(())
}
