//! The `lychee-sim` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use lychee_sim::evaluate::{evaluate_with_figures, prepare_output_dir, write_outputs_with_figures, RunContext};
use lychee_sim::scenario::Scenario;
use scenes::OcclusionLevel;

#[derive(Parser)]
#[command(name = "lychee-sim", version, about = "Simulator and evaluator for lychee picking-point perception")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate scenes at every requested occlusion level, capture, detect and score them.
    Eval {
        /// Scenario: `paper` (embedded) or a TOML file.
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// Scenes per requested level (default: the scenario's).
        #[arg(long)]
        scenes_per_level: Option<usize>,
        /// Run seed (default: the scenario's).
        #[arg(long)]
        seed: Option<u64>,
        /// Detector: `geometric`, `fcaf3d-lychee` (learned; docs/learned-detector.md) or `cmd:"PROGRAM ARGS"` (an
        /// external program per scene; docs/eval.md, "External detectors").
        #[arg(long)]
        detector: Option<String>,
        /// Weights of `fcaf3d-lychee` (`.safetensors`, with its `.json` beside it; default: the shipped ones).
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Wind between the captures and the cut: calm, breeze, gusty (default: the scenario's).
        #[arg(long)]
        wind: Option<String>,
        /// Output folder for report.json, report.md and timing.json.
        #[arg(long, default_value = "out/eval")]
        out: PathBuf,
        /// A small run (the scenario's quick_scenes_per_level) for smoke tests.
        #[arg(long)]
        quick: bool,
        /// No progress bar.
        #[arg(long)]
        no_progress: bool,
    },
    /// Generate one scene and write scene.ply, targets.json and views.json.
    Scene {
        /// Scene seed.
        #[arg(long)]
        seed: u64,
        /// Requested occlusion level of the primary target (`unobstructed`, `slight`, `severe`); none: natural.
        #[arg(long)]
        occlusion: Option<String>,
        /// Scenario: `paper` (embedded) or a TOML file.
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Also write preview.png: the colour camera's view from the frontal capture pose.
        #[arg(long)]
        preview: bool,
    },
    /// Render one capture of a scene folder's view or of a PLY mesh from a pose.
    Render {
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
        /// Depth mode: nfov-unbinned, nfov-binned, wfov-binned, wfov-unbinned, or passive-ir (no depth, IR from
        /// ambient light only).
        #[arg(long, default_value = "nfov-unbinned")]
        mode: String,
        /// Colour resolution: 720p, 1080p, 1440p, 1536p (4:3), 2160p or 3072p (4:3).
        #[arg(long, default_value = "720p")]
        color_resolution: String,
        /// Draw the device's factory calibration from this seed (around the reference device); absent: the
        /// reference device.
        #[arg(long)]
        device_seed: Option<u64>,
        /// Sensor noise: none (exact geometry), indoor or sunlight.
        #[arg(long, default_value = "indoor")]
        noise: String,
        /// Noise seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Renderer: raycast (parry, CPU) or wgpu (rasteriser; lavapipe without a GPU).
        #[arg(long, default_value = "raycast")]
        renderer: String,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Detect picking points in PLY clouds or capture folders; writes detections.json.
    Detect {
        /// PLY clouds (one frame) or capture folders (depth.png, color.png, calibration.json, flange_pose.json).
        #[arg(long, num_args = 1.., required = true)]
        input: Vec<PathBuf>,
        /// Hand-eye estimate for capture folders: JSON with `flange_from_depth` (4×4 row-major), or calibrate's
        /// handeye_report.json.
        #[arg(long)]
        hand_eye: Option<PathBuf>,
        /// Detector: `geometric` or `fcaf3d-lychee`.
        #[arg(long, default_value = "geometric")]
        detector: String,
        /// Weights of `fcaf3d-lychee` (default: the shipped ones).
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Scenario whose [pipeline] parameters apply (`paper` or a TOML file).
        #[arg(long, default_value = "paper")]
        scenario: String,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Simulated hand-eye calibration: render a checkerboard from N arm poses, detect its corners, run
    /// Zhang's calibration and the paper's closed-loop eq. (1) (and Tsai–Lenz); writes handeye_report.json.
    Calibrate {
        /// Number of board views N_c.
        #[arg(long, default_value_t = 16)]
        poses: usize,
        /// Seed of the poses, noise and board measurement.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// No sensor noise, exact encoders and board pose (the images still alias).
        #[arg(long)]
        noise_free: bool,
        /// Output folder.
        #[arg(long, default_value = "out/calibrate")]
        out: PathBuf,
    },
    /// Time a stage; prints one JSON line.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Train the learned Fcaf3d-lychee detector on scenes generated in-process (cached in OUT/samples) or read
    /// from a generated set (--from-set), with validation F1 per epoch; writes OUT/fcaf3d-lychee.safetensors
    /// (best epoch), checkpoints for --resume, history.json, training_curve.svg and training_curve.png.
    Train {
        #[command(flatten)]
        args: TrainArgs,
        /// Continue an interrupted run in OUT (same options).
        #[arg(long)]
        resume: bool,
        /// Stop after this many epochs of this invocation (continue later with --resume).
        #[arg(long)]
        stop_after: Option<usize>,
    },
    /// The paper's Table 2 on our data (voxels none vs 1 cm, SE off/on, layer 4 at 2×) and the plain FCAF3D
    /// row of Table 1, each trained with the same recipe on the same scenes, scored on held-out test scenes;
    /// prints the table and writes OUT/ablation.json and OUT/ablation.md.
    Ablate {
        #[command(flatten)]
        args: TrainArgs,
        /// Held-out test scenes every row is scored on.
        #[arg(long, default_value_t = 30)]
        test_scenes: usize,
        /// Only these rows (comma-separated: fcaf3d-lychee, no-voxel, no-se, layer4-2x, fcaf3d-plain).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
    },
    /// Write a synthetic training set: per scene the three captures (colour, DEPTH16, IR16, calibrations, arm
    /// poses), the labelled stitched cloud and ground truth, plus mmdetection3d, COCO-keypoint and YOLO-pose
    /// layouts and a manifest with checksums. Resumable; shardable (docs/datasets.md).
    Generate {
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
    },
    /// Build a sharded training set's info files, COCO and YOLO files and manifest once every shard is done.
    Merge {
        /// The set's folder (the shards' common --out).
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate N scenes per requested level and report how the primaries' measured occlusion lands.
    SceneStats {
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
    },
}

/// The options `train` and `ablate` share.
#[derive(clap::Args)]
struct TrainArgs {
    /// Scenario whose scenes, sensor and pipeline produce the training clouds (`paper` or a TOML file).
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// Model preset: `cpu` (documented light config), `paper` or `fcaf3d`.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Turn the squeeze-excitation blocks off (the paper's ablation).
    #[arg(long)]
    no_se: bool,
    /// Turn the auxiliary organ segmentation head off (its labels come from the simulator).
    #[arg(long)]
    no_aux_seg: bool,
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
fn train_options(args: TrainArgs) -> Result<(RunContext, lychee_sim::train::TrainOptions)> {
    let scenario = Scenario::load(&args.scenario)?;
    let mut model = detector::fcaf3d::Fcaf3dConfig::preset(&args.preset).context("--preset")?;
    model.se = !args.no_se;
    if args.no_aux_seg {
        model.seg_classes = 0;
    }
    let epochs = args.epochs;
    let mut recipe = detector::fcaf3d::TrainConfig {
        epochs,
        batch_size: args.batch_size,
        lr: args.lr,
        seed: args.seed.unwrap_or(scenario.seed),
        ..Default::default()
    };
    // FCAF3D's milestones (after epochs 8 and 11 of 12), scaled to the requested length.
    recipe.lr_milestones = [8usize, 11].iter().map(|&m| (m * epochs).div_ceil(12)).filter(|&m| m < epochs).collect();
    if args.no_augment {
        recipe.augmentation = detector::fcaf3d::Augmentation::none();
    }
    let ctx = RunContext::new(scenario)?;
    let opts = lychee_sim::train::TrainOptions {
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

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Eval { scenario, scenes_per_level, seed, detector, weights, wind, out, quick, no_progress } => {
            let mut scenario = Scenario::load(&scenario)?;
            if scenario.mix.is_some() {
                bail!("scenario `{}` has a [mix] section, which only `generate` uses: eval scores one cultivar, wind and ambient per run", scenario.name);
            }
            if let Some(w) = wind {
                if sim::wind::WindPreset::from_name(&w).is_none() {
                    bail!("unknown --wind `{w}` (calm, breeze, gusty)");
                }
                scenario.physics.wind = w;
            }
            if let Some(d) = detector {
                scenario.detector.name = d;
            }
            if weights.is_some() {
                scenario.detector.weights = weights;
            }
            let n = match (scenes_per_level, quick) {
                (Some(0), _) => bail!("--scenes-per-level must be at least 1"),
                (Some(n), _) => n,
                (None, true) => scenario.quick_scenes_per_level,
                (None, false) => scenario.scenes_per_level,
            };
            let seed = seed.unwrap_or(scenario.seed);
            let ctx = RunContext::new(scenario)?;
            prepare_output_dir(&out)?;
            eprintln!(
                "lychee-sim eval: scenario `{}`, seed {seed}, {n} scenes per level, {} levels, wind `{}`, {} threads",
                ctx.scenario.name,
                ctx.scenario.levels.len(),
                ctx.scenario.physics.wind,
                rayon::current_num_threads()
            );
            let (report, timing, calibrations, figures) = evaluate_with_figures(&ctx, seed, n, !no_progress)?;
            write_outputs_with_figures(&out, &report, &timing, &calibrations, Some(&figures))?;
            println!("{}", report.table());
            let e = &report.loc_error_m;
            println!(
                "localisation error of TPs (mm, x/y/z): mean {:.1}/{:.1}/{:.1}, std {:.1}/{:.1}/{:.1}, p95 |e| {:.1}/{:.1}/{:.1}; within ±15 mm: {:.1} %",
                e.mean[0] * 1e3, e.mean[1] * 1e3, e.mean[2] * 1e3,
                e.std[0] * 1e3, e.std[1] * 1e3, e.std[2] * 1e3,
                e.p95_abs[0] * 1e3, e.p95_abs[1] * 1e3, e.p95_abs[2] * 1e3,
                e.within_15mm * 100.0
            );
            println!(
                "{} ({} scenes in {:.1} s); wrote {}/report.json, report.md, report.html, figures/, timing.json",
                report.accuracy_definition,
                timing.scenes,
                timing.total_s,
                out.display()
            );
            Ok(())
        }
        Command::Bench { what } => bench_command(what),
        Command::Calibrate { poses, seed, noise_free, out } => {
            let mut cfg = sim::calibration::CalibrationConfig::with_poses(poses);
            if noise_free {
                cfg = cfg.noise_free();
            }
            let started = std::time::Instant::now();
            let report = sim::calibration::run_calibration(&sim::arm::Arm::aubo_i5(), &cfg, seed)?;
            let path = report.write_report(&out)?;
            println!(
                "X̂ (eq. 1, {} of {} views): rotation error {:.3}°, translation error {:.2} mm, reprojection RMS {:.3} px; {}: {:.3}°, {:.2} mm; {:.1} s → {}",
                report.views_used,
                report.views_requested,
                report.rotation_error_deg,
                report.translation_error_mm,
                report.reprojection_rms_px,
                report.classic.method,
                report.classic.rotation_error_deg,
                report.classic.translation_error_mm,
                started.elapsed().as_secs_f64(),
                path.display()
            );
            Ok(())
        }
        Command::Render {
            scene,
            view,
            mesh,
            pose,
            mode,
            color_resolution,
            device_seed,
            noise,
            seed,
            renderer,
            out,
        } => {
            use lychee_sim::render_cmd::{device_calibration, output_files, render, RenderInput, RendererKind};
            let kind = RendererKind::from_name(&renderer)
                .with_context(|| format!("unknown --renderer `{renderer}` (raycast, wgpu)"))?;
            let input = match (scene, mesh, pose) {
                (Some(dir), None, _) => RenderInput::SceneView { dir, view },
                (None, Some(mesh), Some(pose)) => RenderInput::MeshPose { mesh, pose },
                _ => bail!("give --scene DIR [--view K], or --mesh FILE.ply --pose FILE.json"),
            };
            let calibration = device_calibration(&mode, &color_resolution, device_seed)?;
            let noise = sensor_model::NoiseConfig::from_name(&noise)
                .with_context(|| format!("unknown --noise `{noise}` (none, indoor, sunlight)"))?;
            render(&input, &calibration, &noise, seed, kind, &out)?;
            println!("wrote {}/{}", out.display(), output_files(&calibration).join(", "));
            Ok(())
        }
        Command::Detect { input, hand_eye, detector, weights, scenario, out } => {
            if detector != "geometric" && detector != lychee_sim::detectors::LEARNED_NAME {
                bail!(
                    "unknown detector `{detector}` (`detect` runs `geometric` or `{}`)",
                    lychee_sim::detectors::LEARNED_NAME
                );
            }
            let ctx = RunContext::new(Scenario::load(&scenario)?)?;
            let chosen = lychee_sim::detectors::SceneDetector::from_name(
                &detector,
                ctx.scenario.detector.timeout(),
                weights.as_deref(),
            )?;
            let (dets, frame) = lychee_sim::detect_cmd::detect(&input, hand_eye.as_deref(), &ctx.pipeline, &chosen)?;
            let mut bytes = Vec::new();
            detector::write_detections_json(&dets, &mut bytes)?;
            scenes::export::write_atomic(&out, &bytes)?;
            println!("{} detections ({:?} frame) → {}", dets.len(), frame, out.display());
            Ok(())
        }
        Command::Train { args, resume, stop_after } => {
            let (ctx, mut opts) = train_options(args)?;
            opts.resume = resume;
            opts.stop_after_epochs = stop_after;
            let history = lychee_sim::train::train(&ctx, &opts)?;
            if let Some(best) = history.iter().max_by(|a, b| a.val_f1.total_cmp(&b.val_f1)) {
                println!(
                    "best epoch {}: validation F1 {:.3} at score ≥ {:.2} → {}",
                    best.epoch,
                    best.val_f1,
                    best.val_threshold,
                    opts.out.join("fcaf3d-lychee.safetensors").display()
                );
            }
            Ok(())
        }
        Command::Ablate { args, test_scenes, only } => {
            if test_scenes == 0 {
                bail!("--test-scenes must be at least 1");
            }
            let (ctx, base) = train_options(args)?;
            let opts = lychee_sim::train::ablate::AblateOptions { base, test_scenes, only };
            let results = lychee_sim::train::ablate::ablate(&ctx, &opts)?;
            print!("{}", lychee_sim::train::ablate::table(&results));
            println!("→ {}", opts.base.out.join("ablation.json").display());
            Ok(())
        }
        Command::Generate { scenario, count, seed, shard, jpeg, threads, out, no_progress } => {
            generate_command(&scenario, count, seed, shard.as_deref(), jpeg, threads, out, no_progress)
        }
        Command::Merge { out } => {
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
        Command::SceneStats { per_level, seed, scenario, json } => {
            scene_stats_command(per_level, seed, &scenario, json)
        }
        Command::Scene { seed, occlusion, scenario, out, preview } => {
            let level = match occlusion.as_deref() {
                None => None,
                Some(name) => match OcclusionLevel::from_name(name) {
                    Some(OcclusionLevel::Hidden) | None => {
                        bail!("unknown occlusion level `{name}` (unobstructed, slight, severe)")
                    }
                    Some(l) => Some(l),
                },
            };
            let ctx = RunContext::new(Scenario::load(&scenario)?)?;
            lychee_sim::scene_export::write_scene(&ctx, seed, level, preview, &out)
                .with_context(|| format!("scene --seed {seed}"))?;
            let extra = if preview { ", preview.png" } else { "" };
            println!("wrote {}/scene.ply, scene.obj, scene.mtl, targets.json, views.json{extra}", out.display());
            Ok(())
        }
    }
}

#[derive(Subcommand)]
enum BenchWhat {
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
    Voxel {
        /// The PLY cloud.
        #[arg(long)]
        input: PathBuf,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// `remove_statistical_outlier(20, 2.0)` on a PLY cloud.
    Sor {
        /// The PLY cloud.
        #[arg(long)]
        input: PathBuf,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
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
        /// Ray-casting backend: `parry` (default) or `embree` (needs libembree3-3).
        #[arg(long, default_value = "parry")]
        backend: String,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// One noisy three-view capture of the default scene (NFOV depth + IR + 720p colour per view).
    Capture {
        /// Ray-casting backend: `parry` (default) or `embree` (needs libembree3-3).
        #[arg(long, default_value = "parry")]
        backend: String,
        /// Timed runs (after one warm-up).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// The learned detector on one stitched cloud (default: the default eval's first scene).
    Fcaf3d {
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
    },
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

fn bench_command(what: BenchWhat) -> Result<()> {
    use lychee_sim::bench;
    let line = match what {
        BenchWhat::Scene { runs, threads } => {
            serde_json::to_string(&bench::bench_scene(&RunContext::new(Scenario::load("paper")?)?, runs, threads)?)?
        }
        BenchWhat::Capture { backend, runs, threads } => {
            // RunContext::new rejects an unknown backend name.
            let mut scenario = Scenario::load("paper")?;
            scenario.sensor.raycaster = backend;
            serde_json::to_string(&bench::bench_capture(&RunContext::new(scenario)?, runs, threads)?)?
        }
        BenchWhat::Voxel { input, runs, threads } => {
            serde_json::to_string(&bench::bench_voxel(&input, runs, threads)?)?
        }
        BenchWhat::Sor { input, runs, threads } => serde_json::to_string(&bench::bench_sor(&input, runs, threads)?)?,
        BenchWhat::Fcaf3d { input, weights, runs, threads } => {
            let ctx = RunContext::new(Scenario::load("paper")?)?;
            serde_json::to_string(&bench::bench_fcaf3d(&ctx, input.as_deref(), weights.as_deref(), runs, threads)?)?
        }
        BenchWhat::SparseConv { voxels, channels, runs, threads } => {
            serde_json::to_string(&bench::bench_sparse_conv(voxels, channels, runs, threads)?)?
        }
        BenchWhat::Icp { source, target, runs, threads } => {
            serde_json::to_string(&bench::bench_icp(&source, &target, runs, threads)?)?
        }
        BenchWhat::Raycast { mesh, camera, backend, runs, threads } => {
            let backend = sensor_model::RaycastBackend::from_name(&backend)
                .with_context(|| format!("unknown --backend `{backend}` ({})", sensor_model::RaycastBackend::NAMES))?;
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

fn scene_stats_command(per_level: usize, seed: Option<u64>, scenario: &str, json: Option<PathBuf>) -> Result<()> {
    if per_level == 0 {
        bail!("--per-level must be at least 1");
    }
    let scenario = Scenario::load(scenario)?;
    let seed = seed.unwrap_or(scenario.seed);
    let ctx = RunContext::new(scenario)?;
    eprintln!("lychee-sim scene-stats: scenario `{}`, seed {seed}, {per_level} scenes per level", ctx.scenario.name);
    let stats = lychee_sim::scene_stats::scene_stats(&ctx, seed, per_level)?;
    print!("{}", lychee_sim::scene_stats::stats_table(&stats));
    if let Some(path) = json {
        let mut bytes = serde_json::to_vec_pretty(&stats)?;
        bytes.push(b'\n');
        scenes::export::write_atomic(&path, &bytes)?;
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn generate_command(
    scenario: &str,
    count: u64,
    seed: Option<u64>,
    shard: Option<&str>,
    jpeg: bool,
    threads: Option<usize>,
    out: PathBuf,
    no_progress: bool,
) -> Result<()> {
    use lychee_sim::generate::{generate, shard::Shard, GenerateOptions};
    if count == 0 {
        bail!("--count must be at least 1");
    }
    if threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let shard = match shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env()?.unwrap_or(Shard::WHOLE),
    };
    let scenario = Scenario::load(scenario)?;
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

/// Keeps glibc's heap from fragmenting over long runs (`eval`, `generate`, `train`, `ablate`; unless `MALLOC_ARENA_MAX` / `MALLOC_MMAP_THRESHOLD_` are
/// set): at most one arena per core (glibc allows 8 per core, and scene-sized buffers freed on other threads
/// fragment them), and a fixed 256 KiB mmap threshold (glibc raises its threshold each time a mapped buffer is
/// freed, up to 32 MiB, after which the multi-megabyte images and meshes of every scene land in the arenas).
/// `generate`'s peak RSS crept 330 → 377 MB over 60 scenes with glibc's defaults and stays flat with both
/// (docs/reliability.md).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn tune_malloc() {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    // SAFETY: mallopt only sets allocator parameters; it runs before any other thread exists (right after
    // parsing the command line).
    unsafe {
        if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
            libc::mallopt(libc::M_ARENA_MAX, i32::try_from(cores).unwrap_or(i32::MAX));
        }
        if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none() {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 256 * 1024);
        }
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn tune_malloc() {}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Only the long runs of many scenes: one-shot commands and `bench` keep glibc's defaults, whose dynamic mmap
    // threshold reuses a freed large buffer instead of mapping (and faulting in) a new one — the fixed 256 KiB
    // threshold made `voxel_down_sample` on 300k points 35 % slower (7.7 → 10.6 ms, 2 threads).
    if matches!(
        cli.command,
        Command::Eval { .. } | Command::Generate { .. } | Command::Train { .. } | Command::Ablate { .. }
    ) {
        tune_malloc();
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes.
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            ExitCode::FAILURE
        }
    }
}
