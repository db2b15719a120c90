//! `lychee-sim bench ...`: timings of the stages, each printed as one JSON line (`name`, `median_s`, ...,
//! `threads`), for side-by-side comparison with Open3D (`scripts/bench_vs_open3d.py` runs both). Medians of
//! repeated runs: these machines are noisy.

use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;

use scenes::OcclusionLevel;

use crate::runner::{build_scene, scene_seed, RunContext};

/// One benchmark's result line.
#[derive(Clone, Debug, Serialize)]
pub struct BenchLine {
    /// Benchmark name.
    pub name: String,
    /// Median wall time of one run, seconds.
    pub median_s: f64,
    /// Fastest run, seconds.
    pub min_s: f64,
    /// Runs timed (after one untimed warm-up).
    pub runs: usize,
    /// Size of the output (points kept, triangles, pixels), benchmark-specific.
    pub n_out: usize,
    /// Worker threads.
    pub threads: usize,
}

/// Times `runs` calls of `f` after one warm-up call; returns (median, min) seconds and the last output size.
pub fn time_median(runs: usize, mut f: impl FnMut() -> Result<usize>) -> Result<(f64, f64, usize)> {
    let mut n_out = f()?;
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        n_out = f()?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], times[0], n_out))
}

/// Runs `f` on a pool of `threads` workers (None: rayon's default).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<(T, usize)> {
    match threads {
        None => Ok((f(), rayon::current_num_threads())),
        Some(0) => anyhow::bail!("--threads must be at least 1"),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().context("thread pool")?;
            Ok((pool.install(f), n))
        }
    }
}

/// `bench scene`: one default scene (geometry, occlusion control and measurement, the capture plan's collision check) for a fixed set of seeds,
/// cycling through the three levels. `n_out` is the triangle count of the last scene.
pub fn bench_scene(ctx: &RunContext, runs: usize, threads: Option<usize>) -> Result<BenchLine> {
    let (r, threads) = with_threads(threads, || {
        let mut k = 0u64;
        time_median(runs, || {
            let level = OcclusionLevel::SCORED[(k % 3) as usize];
            let scene = build_scene(ctx, scene_seed(1, k), Some(level))?.scene;
            k += 1;
            Ok(scene.mesh.num_triangles())
        })
    })?;
    let (median_s, min_s, n_out) = r?;
    Ok(BenchLine { name: "scene".into(), median_s, min_s, runs, n_out, threads })
}

/// `bench capture`: one noisy three-view capture (NFOV depth + IR + 720p colour per view) of the default
/// scene, with colour rendered at the pixels `color` names. `n_out` is the number of valid depth pixels of
/// the three views.
pub fn bench_capture(
    ctx: &RunContext,
    color: sensor_model::ColorCoverage,
    runs: usize,
    threads: Option<usize>,
) -> Result<BenchLine> {
    let seed = scene_seed(1, 0);
    let crate::runner::BuiltScene { scene, poses, .. } = build_scene(ctx, seed, Some(OcclusionLevel::Slight))?;
    let config = sim::episode::EpisodeConfig { color_coverage: color, ..ctx.episode.clone() };
    let (r, threads) = with_threads(threads, || {
        time_median(runs, || {
            let e = sim::episode::Episode::run(&ctx.arm, &scene, &poses, &config, seed)?;
            Ok(e.captures.iter().map(|c| c.capture.depth_mm.iter().filter(|&&d| d > 0).count()).sum())
        })
    })?;
    let (median_s, min_s, n_out) = r?;
    let name = format!("capture_{}_{}", ctx.episode.sensor.raycaster.name(), color.name());
    Ok(BenchLine { name, median_s, min_s, runs, n_out, threads })
}

/// The line of a point-cloud benchmark (`voxel`, `sor`): `n_out` is the number of points kept.
fn cloud_line(name: &str, r: (f64, f64, usize), runs: usize, threads: usize) -> BenchLine {
    BenchLine { name: name.into(), median_s: r.0, min_s: r.1, runs, n_out: r.2, threads }
}

/// `bench voxel --input FILE`: `voxel_down_sample(0.01)` (Open3D semantics) on a PLY cloud.
pub fn bench_voxel(input: &std::path::Path, runs: usize, threads: Option<usize>) -> Result<BenchLine> {
    let cloud = detector::io::ply::read_ply(input)?;
    let (r, threads) =
        with_threads(threads, || time_median(runs, || Ok(detector::voxel_down_sample(&cloud, 0.01)?.len())))?;
    Ok(cloud_line("voxel_down_sample_0.01", r?, runs, threads))
}

/// `bench sor --input FILE`: `remove_statistical_outlier(20, 2.0)` (Open3D semantics) on a PLY cloud.
pub fn bench_sor(input: &std::path::Path, runs: usize, threads: Option<usize>) -> Result<BenchLine> {
    let cloud = detector::io::ply::read_ply(input)?;
    let (r, threads) = with_threads(threads, || {
        time_median(runs, || Ok(detector::remove_statistical_outlier(&cloud, 20, 2.0)?.0.len()))
    })?;
    Ok(cloud_line("remove_statistical_outlier_20_2.0", r?, runs, threads))
}

/// The line of `bench icp`.
#[derive(Clone, Debug, Serialize)]
pub struct IcpBenchLine {
    /// Benchmark name.
    pub name: String,
    /// Median wall time of one 30-iteration registration, seconds.
    pub median_s: f64,
    /// Fastest run, seconds.
    pub min_s: f64,
    /// Runs timed (after one warm-up).
    pub runs: usize,
    /// Inlier correspondences / source points at the result.
    pub fitness: f64,
    /// RMSE of the inlier correspondences, metres.
    pub rmse: f64,
    /// Iterations run.
    pub iterations: usize,
    /// The result `target_from_source`, 4×4 row-major.
    pub target_from_source: [[f64; 4]; 4],
    /// Worker threads.
    pub threads: usize,
}

/// `bench icp --source FILE --target FILE`: point-to-point ICP from identity, exactly 30 iterations,
/// maximum correspondence distance 0.02 m (as the Open3D benchmark does).
pub fn bench_icp(
    source: &std::path::Path,
    target: &std::path::Path,
    runs: usize,
    threads: Option<usize>,
) -> Result<IcpBenchLine> {
    let src = detector::io::ply::read_ply(source)?;
    let tgt = detector::io::ply::read_ply(target)?;
    let config = detector::IcpConfig { relative_fitness: 0.0, relative_rmse: 0.0, ..detector::IcpConfig::default() };
    let init = nalgebra::Isometry3::identity();
    let run = || detector::registration_icp(&src.positions, &tgt.positions, None, &init, &config);
    let (r, threads) = with_threads(threads, || -> Result<_> {
        let mut last = run()?;
        let mut times = Vec::with_capacity(runs.max(1));
        for _ in 0..runs.max(1) {
            let t = Instant::now();
            last = run()?;
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        Ok((times[times.len() / 2], times[0], last))
    })?;
    let (median_s, min_s, res) = r?;
    Ok(IcpBenchLine {
        name: "icp_point_to_point_30iter".into(),
        median_s,
        min_s,
        runs,
        fitness: res.fitness,
        rmse: res.inlier_rmse,
        iterations: res.iterations,
        target_from_source: interchange::rows_from_isometry(&res.target_from_source),
        threads,
    })
}

/// The cameras of the Open3D benchmark's `camera.json` that `bench raycast` times, in this order.
pub const RAYCAST_CAMERAS: [&str; 2] = ["kinect_nfov_640x576", "hd_1280x720"];

/// A camera of the ray-casting benchmark (`camera.json`): a pinhole lens in our pixel convention.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchCamera {
    /// Name under `cameras` in `camera.json`.
    pub name: String,
    /// Its lens (no distortion). `camera.json` puts pixel `(0, 0)`'s corner at the origin, we put its centre
    /// there, so the principal point is `camera.json`'s less half a pixel.
    pub lens: interchange::RationalLens,
}

impl BenchCamera {
    /// The unit ray directions of every pixel centre, row-major (v outer, u inner), camera frame (OpenCV axes):
    /// `d = normalize(((u-cx)/fx, (v-cy)/fy, 1))` in f64, then cast to f32. That is `camera.json`'s
    /// `(u+0.5-cx)/fx` of its own `cx`, bit for bit where its principal point is a whole or half pixel (the
    /// bench's are), so the rays are Open3D's.
    pub fn rays(&self) -> Vec<glam::Vec3> {
        let l = &self.lens;
        let mut out = Vec::with_capacity(l.num_pixels());
        for v in 0..l.height {
            for u in 0..l.width {
                let x = (f64::from(u) - l.cx) / l.fx;
                let y = (f64::from(v) - l.cy) / l.fy;
                let n = (x * x + y * y + 1.0).sqrt();
                out.push(glam::Vec3::new((x / n) as f32, (y / n) as f32, (1.0 / n) as f32));
            }
        }
        out
    }
}

/// Reads the cameras named in [`RAYCAST_CAMERAS`] from a `camera.json` (the Open3D benchmark's).
/// Errors are one line: unreadable file, malformed JSON, a missing camera or field, a non-identity pose.
pub fn read_bench_cameras(path: &std::path::Path) -> Result<Vec<BenchCamera>> {
    let p = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read camera file {p}"))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{p}: malformed JSON: {e}"))?;
    if let Some(pose) = v.get("pose_world_from_camera") {
        let m: [[f64; 4]; 4] = serde_json::from_value(pose.clone())
            .map_err(|e| anyhow::anyhow!("{p}: `pose_world_from_camera` is not a 4×4 matrix: {e}"))?;
        let identity = (0..4).all(|i| (0..4).all(|j| m[i][j] == if i == j { 1.0 } else { 0.0 }));
        if !identity {
            anyhow::bail!(
                "{p}: `pose_world_from_camera` is not the identity (bench raycast casts from the origin along +z)"
            );
        }
    }
    let cams = v.get("cameras").and_then(|c| c.as_object()).with_context(|| format!("{p}: no `cameras` object"))?;
    RAYCAST_CAMERAS
        .iter()
        .map(|&name| {
            let c = cams.get(name).with_context(|| format!("{p}: no camera `{name}` under `cameras`"))?;
            let num = |k: &str| {
                c.get(k)
                    .and_then(|x| x.as_f64())
                    .filter(|x| x.is_finite())
                    .with_context(|| format!("{p}: camera `{name}` lacks a numeric `{k}`"))
            };
            let size = |k: &str| {
                c.get(k)
                    .and_then(|x| x.as_u64())
                    .filter(|&x| x > 0)
                    .and_then(|x| u32::try_from(x).ok())
                    .with_context(|| format!("{p}: camera `{name}` lacks a positive integer `{k}`"))
            };
            let (width, height, fx, fy) = (size("width")?, size("height")?, num("fx")?, num("fy")?);
            if fx <= 0.0 || fy <= 0.0 {
                anyhow::bail!("{p}: camera `{name}` has a non-positive focal length");
            }
            let lens = interchange::RationalLens::pinhole(
                width,
                height,
                fx,
                fy,
                num("cx")? - 0.5,
                num("cy")? - 0.5,
                f64::INFINITY,
            );
            Ok(BenchCamera { name: name.to_string(), lens })
        })
        .collect()
}

/// The line of `bench raycast`, one per camera.
#[derive(Clone, Debug, Serialize)]
pub struct RaycastBenchLine {
    /// Benchmark name: `raycast_` + the camera name.
    pub name: String,
    /// Ray-casting backend: `parry` or `embree`.
    pub backend: String,
    /// Median wall time of casting all the camera's rays once, seconds (rays precomputed, BVH prebuilt).
    pub median_s: f64,
    /// Fastest run, seconds.
    pub min_s: f64,
    /// Runs timed (after one untimed warm-up).
    pub runs: usize,
    /// Rays per run (width × height).
    pub n_rays: usize,
    /// `n_rays / median_s`, rays per second.
    pub rays_per_s: f64,
    /// Rays that hit the mesh.
    pub n_hit: usize,
    /// Mean distance to the first hit over the rays that hit, metres (Open3D's `mean_t_hit`).
    pub mean_t_hit_m: f64,
    /// Triangles in the mesh.
    pub n_triangles: usize,
    /// Worker threads.
    pub threads: usize,
}

/// `bench raycast --mesh FILE.ply --camera FILE.json`: the renderer's ray caster ([`scenes::SceneRaycaster`],
/// parry3d BVH, no back-face culling, unbounded distance) on every pixel-centre ray of each camera of
/// [`RAYCAST_CAMERAS`] from the origin, parallel over bands of eight image rows traced in 8 × 8 tiles, as the
/// renderer traces them. Times the
/// casts only (the BVH is built once, untimed, like Open3D's `cast_rays` figure).
pub fn bench_raycast(
    mesh: &std::path::Path,
    camera: &std::path::Path,
    backend: scenes::RaycastBackend,
    runs: usize,
    threads: Option<usize>,
) -> Result<Vec<RaycastBenchLine>> {
    use rayon::prelude::*;
    use scenes::raycast::caster::{tile_order, PACKET_TILE};
    let cams = read_bench_cameras(camera)?;
    let mesh = scenes::import::read_mesh_ply(mesh)?;
    let raycaster = backend.build(&mesh)?;
    let n_triangles = mesh.triangles.len();
    let mut lines = Vec::with_capacity(cams.len());
    for cam in &cams {
        let rays = cam.rays();
        let w = cam.lens.width as usize;
        let mut t_hit: Vec<f32> = Vec::new();
        let (r, threads) = with_threads(threads, || {
            time_median(runs, || {
                let mut t = vec![f32::INFINITY; rays.len()];
                let band = w * PACKET_TILE;
                t.par_chunks_mut(band).zip(rays.par_chunks(band)).for_each(|(rows, dirs)| {
                    // A band of image rows through `cast_many` in 8 × 8 tiles, as the renderer traces them: the
                    // packet backends take each tile as coherent packets (bvh: one of 64 rays; Embree: four of 16).
                    let order: Vec<usize> = tile_order(w, dirs.len() / w).collect();
                    let tiled: Vec<glam::Vec3> = order.iter().map(|&k| dirs[k]).collect();
                    let mut hits = vec![None; tiled.len()];
                    raycaster.cast_many(glam::Vec3::ZERO, &tiled, f32::MAX, &mut hits);
                    for (&k, hit) in order.iter().zip(&hits) {
                        if let Some(hit) = hit {
                            rows[k] = hit.distance_m;
                        }
                    }
                });
                let n_hit = t.iter().filter(|x| x.is_finite()).count();
                t_hit = t;
                Ok(n_hit)
            })
        })?;
        let (median_s, min_s, n_hit) = r?;
        let sum: f64 = t_hit.iter().filter(|x| x.is_finite()).map(|&x| x as f64).sum();
        lines.push(RaycastBenchLine {
            name: format!("raycast_{}", cam.name),
            backend: backend.name().to_string(),
            median_s,
            min_s,
            runs,
            n_rays: rays.len(),
            rays_per_s: rays.len() as f64 / median_s,
            n_hit,
            mean_t_hit_m: if n_hit > 0 { sum / n_hit as f64 } else { f64::NAN },
            n_triangles,
            threads,
        });
    }
    Ok(lines)
}

/// The line of `bench sparse-conv`.
#[derive(Clone, Debug, Serialize)]
pub struct SparseConvBenchLine {
    /// Benchmark name.
    pub name: String,
    /// Median wall time of one fused forward + backward pass (`learned::sparse::sparse_conv`), seconds.
    pub median_s: f64,
    /// Fastest fused run, seconds.
    pub min_s: f64,
    /// Median wall time of the same pass from composed candle ops (`sparse_conv_composed`), seconds.
    pub composed_median_s: f64,
    /// Fastest composed run, seconds.
    pub composed_min_s: f64,
    /// `composed_median_s / median_s`: the fused op's speed-up.
    pub ratio: f64,
    /// Runs timed per variant (after one warm-up each), the variants alternating.
    pub runs: usize,
    /// Voxels (rows) of the tensor.
    pub voxels: usize,
    /// Channels in and out.
    pub channels: usize,
    /// Kernel-map pairs over the 27 offsets (≈ neighbours per voxel × voxels).
    pub pairs: usize,
    /// Achieved fused throughput: 3 × 2 × pairs × channels² FLOP (forward, data and weight gradients) / median.
    pub gflop_per_s: f64,
    /// Worker threads (rayon: the fused op's kernels, gemm inside candle's matmul).
    pub threads: usize,
    /// Threads of candle's own element-wise pool (`CANDLE_NUM_THREADS`; `--threads` sets it when unset).
    pub candle_threads: usize,
}

/// `bench sparse-conv`: one 3×3×3 submanifold sparse convolution `channels → channels`, forward + backward,
/// on `voxels` seeded surface-like voxels at 1 cm; fused custom op against the composed-ops oracle. The
/// kernel map is built once, outside the timing (a network pass caches it per level).
pub fn bench_sparse_conv(
    voxels: usize,
    channels: usize,
    runs: usize,
    threads: Option<usize>,
) -> Result<SparseConvBenchLine> {
    if voxels == 0 || channels == 0 {
        anyhow::bail!("--voxels and --channels must be at least 1");
    }
    // candle's element-wise ops run on a pool of their own, sized once from CANDLE_NUM_THREADS (default: all
    // cores); make it follow --threads so that `--threads 1` times one core. Set before any candle op runs.
    if let (Some(n), None) = (threads, std::env::var_os("CANDLE_NUM_THREADS")) {
        std::env::set_var("CANDLE_NUM_THREADS", n.to_string());
    }
    let candle_threads = std::env::var("CANDLE_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let case = learned::sparse::synthetic::ConvBenchCase::new(voxels, channels, 7)?;
    // The two variants alternate run by run (after one warm-up each), so that load from other processes on a
    // shared machine falls on both alike.
    let (r, threads) = with_threads(threads, || -> Result<_> {
        case.fused_step()?;
        case.composed_step()?;
        let (mut fused, mut composed) = (Vec::with_capacity(runs), Vec::with_capacity(runs));
        for _ in 0..runs.max(1) {
            let t = Instant::now();
            case.fused_step()?;
            fused.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            case.composed_step()?;
            composed.push(t.elapsed().as_secs_f64());
        }
        let median_min = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[0])
        };
        Ok((median_min(fused), median_min(composed)))
    })?;
    let ((median_s, min_s), (composed_median_s, composed_min_s)) = r?;
    let pairs = case.map.num_pairs();
    Ok(SparseConvBenchLine {
        name: "sparse_conv_k3_fwd_bwd".into(),
        median_s,
        min_s,
        composed_median_s,
        composed_min_s,
        ratio: composed_median_s / median_s,
        runs,
        voxels: case.map.n_in,
        channels,
        pairs,
        gflop_per_s: 6.0 * pairs as f64 * (channels * channels) as f64 / median_s / 1e9,
        threads,
        candle_threads,
    })
}

/// `bench fcaf3d-lychee|fcaf3d|tr3d|votenet`: learned model `name` ([`crate::detectors::LEARNED_NAMES`], weights
/// `weights` or the shipped ones) on one stitched cloud: `input` (a PLY in `base`) or, by default, the first
/// scene of the default eval (captured and run through the pipeline once, untimed). Times voxelisation, the
/// network in eval mode, inference and NMS; the line is `NAME_detect` (`-` as `_`), `n_out` the number of
/// input points.
pub fn bench_learned(
    ctx: &RunContext,
    name: &str,
    input: Option<&std::path::Path>,
    weights: Option<&std::path::Path>,
    runs: usize,
    threads: Option<usize>,
) -> Result<BenchLine> {
    let det = match crate::detectors::SceneDetector::from_name(name, ctx.scenario.detector.timeout(), weights)? {
        crate::detectors::SceneDetector::Learned(d, _) => d,
        _ => anyhow::bail!("bench {name}: not a learned detector"),
    };
    let cloud = match input {
        Some(path) => detector::io::ply::read_ply(path)?,
        None => {
            let estimates =
                crate::runner::hand_eye_estimates(&crate::runner::calibrate(ctx, ctx.scenario.seed, false)?)?;
            let x_hat = *estimates.first().context("no hand-eye calibration")?;
            {
                let (seed, level) = (scene_seed(ctx.scenario.seed, 0), OcclusionLevel::Unobstructed);
                crate::runner::capture_scene(ctx, seed, level, &x_hat, sensor_model::ColorCoverage::Registered)?
            }
            .out
            .cloud_in_base
        }
    };
    let cloud = detector::ObservedCloud::from_cloud(&cloud)?;
    let n = cloud.len();
    let (r, threads) = with_threads(threads, || {
        time_median(runs, || {
            det.detect(&cloud)?;
            Ok(n)
        })
    })?;
    let (median_s, min_s, n_out) = r?;
    Ok(BenchLine { name: format!("{}_detect", name.replace('-', "_")), median_s, min_s, runs, n_out, threads })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_camera_rays_are_unit_row_major_and_centred() {
        let lens = interchange::RationalLens::pinhole(4, 2, 2.0, 2.0, 1.5, 0.5, f64::INFINITY);
        let cam = BenchCamera { name: "c".into(), lens };
        let r = cam.rays();
        assert_eq!(r.len(), 8);
        for d in &r {
            assert!((d.length() - 1.0).abs() < 1e-6);
        }
        // Pixel (u=0, v=0): ((0-1.5)/2, (0-0.5)/2, 1) normalised; pixel (u=3, v=1) mirrors it.
        let (x, y) = (-0.75f64, -0.25f64);
        let n = (x * x + y * y + 1.0).sqrt();
        assert_eq!(r[0], glam::Vec3::new((x / n) as f32, (y / n) as f32, (1.0 / n) as f32));
        assert_eq!(r[7], glam::Vec3::new((-x / n) as f32, (-y / n) as f32, (1.0 / n) as f32));
    }
}
