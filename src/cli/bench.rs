//! `lychee-sim bench`: time one stage and print one JSON line (docs/benchmarks.md).

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;

use scenes::RaycastBackend;

use super::choices::library_enum;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
pub enum What {
    /// One default scene: geometry, occlusion control and measurement.
    Scene {
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 20)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// `voxel_down_sample(0.01)` on a PLY cloud (e.g. the Open3D benchmark's cloud300k.ply).
    Voxel(CloudBench),
    /// `remove_statistical_outlier(20, 2.0)` on a PLY cloud.
    Sor(CloudBench),
    /// Point-to-point ICP, 30 iterations, max correspondence 0.02 m, from identity.
    Icp {
        /// Source PLY cloud.
        #[arg(long)]
        source: PathBuf,
        /// Target PLY cloud.
        #[arg(long)]
        target: PathBuf,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// The renderer's ray caster on every pixel-centre ray of camera.json's two cameras (one line per camera).
    Raycast {
        /// The PLY mesh (e.g. the Open3D benchmark's mesh200k.ply).
        #[arg(long)]
        mesh: PathBuf,
        /// The cameras (the Open3D benchmark's camera.json: `kinect_nfov_640x576`, `hd_1280x720`).
        #[arg(long)]
        camera: PathBuf,
        /// Ray-casting backend (`embree` needs libembree3-3).
        #[arg(long, value_parser = library_enum(&RaycastBackend::ALL, RaycastBackend::name),
              default_value = RaycastBackend::default().name())]
        backend: RaycastBackend,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// One noisy three-view capture of the default scene (NFOV depth + IR + 720p colour per view).
    Capture {
        /// Ray-casting backend (`embree` needs libembree3-3).
        #[arg(long, value_parser = library_enum(&RaycastBackend::ALL, RaycastBackend::name),
              default_value = RaycastBackend::default().name())]
        backend: RaycastBackend,
        /// Colour pixels rendered: `registered` (only those the depth points read: eval's and train's
        /// captures) or `full` (every pixel: generate's).
        #[arg(long, default_value = "registered", value_parser = color_coverage)]
        color: sensor_model::ColorCoverage,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// The learned detector `fcaf3d-lychee` on one stitched cloud (default: the default eval's first scene).
    #[command(name = "fcaf3d-lychee")]
    Fcaf3dLychee(LearnedBench),
    /// The learned detector `fcaf3d` (FCAF3D) on one stitched cloud, as `bench fcaf3d-lychee`.
    Fcaf3d(LearnedBench),
    /// The learned detector `tr3d` (TR3D) on one stitched cloud, as `bench fcaf3d-lychee`.
    Tr3d(LearnedBench),
    /// The learned detector `votenet` (VoteNet) on one stitched cloud, as `bench fcaf3d-lychee`.
    Votenet(LearnedBench),
    /// One 3×3×3 submanifold sparse convolution, forward + backward: the fused op against composed candle ops.
    SparseConv {
        /// Voxels of the seeded surface-like test tensor (1 cm voxels).
        #[arg(long, default_value_t = 4900)]
        voxels: usize,
        /// Channels in and out.
        #[arg(long, default_value_t = 64)]
        channels: usize,
        /// Timed runs per variant (after one warm-up).
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
}

/// The options of a benchmark on one PLY cloud (`voxel`, `sor`).
#[derive(clap::Args)]
pub struct CloudBench {
    /// The PLY cloud.
    #[arg(long)]
    input: PathBuf,
    /// Timed runs (after one warm-up).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    let what = args.what;
    use lychee_sim::bench;
    let line = match what {
        What::Scene { runs, threads } => {
            serde_json::to_string(&bench::bench_scene(&RunContext::new(Scenario::load("paper")?)?, runs, threads)?)?
        }
        What::Capture { backend, color, runs, threads } => {
            let mut scenario = Scenario::load("paper")?;
            scenario.sensor.raycaster = backend;
            serde_json::to_string(&bench::bench_capture(&RunContext::new(scenario)?, color, runs, threads)?)?
        }
        What::Voxel(CloudBench { input, runs, threads }) => {
            serde_json::to_string(&bench::bench_voxel(&input, runs, threads)?)?
        }
        What::Sor(CloudBench { input, runs, threads }) => {
            serde_json::to_string(&bench::bench_sor(&input, runs, threads)?)?
        }
        What::Fcaf3dLychee(b) => learned_bench(lychee_sim::detectors::LEARNED_NAME, b)?,
        What::Fcaf3d(b) => learned_bench(lychee_sim::detectors::FCAF3D_NAME, b)?,
        What::Tr3d(b) => learned_bench(lychee_sim::detectors::TR3D_NAME, b)?,
        What::Votenet(b) => learned_bench(lychee_sim::detectors::VOTENET_NAME, b)?,
        What::SparseConv { voxels, channels, runs, threads } => {
            serde_json::to_string(&bench::bench_sparse_conv(voxels, channels, runs, threads)?)?
        }
        What::Icp { source, target, runs, threads } => {
            serde_json::to_string(&bench::bench_icp(&source, &target, runs, threads)?)?
        }
        What::Raycast { mesh, camera, backend, runs, threads } => {
            bench::bench_raycast(&mesh, &camera, backend, runs, threads)?
                .iter()
                .map(serde_json::to_string)
                .collect::<Result<Vec<_>, _>>()?
                .join("\n")
        }
    };
    println!("{line}");
    Ok(())
}

/// `--color`: a colour coverage by name.
fn color_coverage(name: &str) -> Result<sensor_model::ColorCoverage, String> {
    sensor_model::ColorCoverage::from_name(name)
        .ok_or_else(|| format!("unknown colour coverage `{name}` ({})", sensor_model::ColorCoverage::NAMES))
}

/// The options of a learned detector's bench.
#[derive(clap::Args)]
pub struct LearnedBench {
    /// A stitched cloud in the base frame (PLY); default: captured from the default scenario.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Weights (default: the shipped ones).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Timed runs (after one warm-up).
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// The JSON line of learned model `name`'s bench.
fn learned_bench(name: &str, b: LearnedBench) -> Result<String> {
    let ctx = RunContext::new(Scenario::load("paper")?)?;
    let line =
        lychee_sim::bench::bench_learned(&ctx, name, b.input.as_deref(), b.weights.as_deref(), b.runs, b.threads)?;
    Ok(serde_json::to_string(&line)?)
}
