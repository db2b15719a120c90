//! `lychee-sim generate`: synthetic training sets, streamed scene by scene (docs/datasets.md).
//!
//! Scene `i` (global index) gets the seed [`scene_seed`]`(run seed, i)` and the requested occlusion level
//! `levels[i % levels.len()]` of the scenario; it is built, captured from the three arm poses and run through
//! the perception pipeline exactly as `eval` does (same hand-eye estimates X̂, episode `i` using calibration
//! `i mod calibrations`), and its files are written as soon as it is done:
//!
//! ```text
//! DIR/scenes/NNNNNN/view_K/{color.png|color.jpg, depth.png, ir.png, calibration.json, intrinsic.json, view.json}
//! DIR/scenes/NNNNNN/{cloud.ply, targets.json, scene.json}      scene.json last: the scene is complete
//! DIR/mmdet3d/points/NNNNNN.bin
//! DIR/yolo/images/<split>/NNNNNN_view_K.<ext>, DIR/yolo/labels/<split>/NNNNNN_view_K.txt
//! ```
//!
//! YOLO's images are hard links to the scenes' colour images (copies only where the filesystem has no hard
//! links), so the set stores each image once.
//!
//! Every file is written to a temporary name and renamed. A scene whose `scene.json` exists, matches the run
//! (seed, scenario, image format) and whose files all match its checksums is skipped; any other scene is
//! removed and made again, so a killed run resumed with the same command ends with the bytes of an
//! uninterrupted one. Scenes are computed `threads` at a time (each with the whole pool for its rendering), so
//! memory stays bounded by a few scenes whatever `--count` is. Once the shard's scenes are done it writes
//! `shards/shard-I-of-N.json`; an unsharded run then builds the set-level files ([`merge::merge`]).

pub mod disk_usage;
pub mod keypoints;
pub mod layout;
pub mod manifest;
pub mod merge;
pub mod mmdet3d;
pub mod scene_data;
pub mod scene_maker;
pub mod shard;

pub use layout::{scene_dir, shard_manifest_path};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use image::{ExtendedColorType, ImageEncoder};
use rayon::prelude::*;
use serde::Serialize;

use interchange::capture_folder::{CALIBRATION_FILE, DEPTH_FILE, IR_FILE};
use scenes::OcclusionLevel;

use crate::evaluate::prepare_output_dir;
use crate::runner::{CapturedScene, RunContext};
use manifest::{
    sha256_hex, split_of, Box3dRecord, ScenarioId, SceneRecord, ShardManifest, ShardScene, ViewAnnotations,
};
pub use scene_maker::{scene_level, scene_seed, MadeScene, SceneMaker};
use shard::Shard;

/// JPEG quality of `--jpeg` colour images (0–100).
pub const JPEG_QUALITY: u8 = 95;

/// What `generate` is asked to do.
#[derive(Clone, Debug)]
pub struct GenerateOptions {
    /// Scenes in the whole set (all shards), at least 1.
    pub count: u64,
    /// Run seed.
    pub run_seed: u64,
    /// Which scenes this process makes.
    pub shard: Shard,
    /// Colour as JPEG (`color.jpg`, quality [`JPEG_QUALITY`]) instead of PNG.
    pub jpeg: bool,
    /// Worker threads (default: rayon's, i.e. `RAYON_NUM_THREADS` or all cores).
    pub threads: Option<usize>,
    /// The set's root folder.
    pub out: PathBuf,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct GenerateSummary {
    /// Scenes of this shard.
    pub scenes: usize,
    /// Scenes made by this run.
    pub generated: usize,
    /// Scenes found complete and skipped.
    pub skipped: usize,
    /// Worker threads.
    pub threads: usize,
    /// Whole run, seconds (calibration included).
    pub total_s: f64,
    /// Scene making only (after the hand-eye calibrations), seconds.
    pub scenes_s: f64,
    /// Scenes made per minute of `scenes_s`.
    pub scenes_per_minute: f64,
    /// The set-level files were written (unsharded runs).
    pub merged: bool,
    /// The whole set's size on disk, once merged.
    pub disk: Option<disk_usage::DiskUsage>,
    /// The commit the binary was built from ([`crate::provenance::COMMIT`]).
    pub commit: String,
}

/// The scenario's identity: its name and the SHA-256 of its canonical JSON (all fields, presets applied).
pub fn scenario_id(scenario: &crate::scenario::Scenario) -> Result<ScenarioId> {
    let json = serde_json::to_vec(scenario).context("serialising the scenario")?;
    Ok(ScenarioId { name: scenario.name.clone(), sha256: sha256_hex(&json) })
}

/// The indices of the scenes of the set at `dir` that are complete (`scenes/NNNNNN/scene.json` written),
/// ascending; an error when `dir` holds no set or no complete scene.
pub fn complete_scene_indices(dir: &Path) -> Result<Vec<u64>> {
    let scenes_dir = dir.join("scenes");
    let entries = std::fs::read_dir(&scenes_dir).with_context(|| {
        format!(
            "{} is not a generated set (no scenes/ folder; make one with `lychee-sim generate --out DIR`)",
            dir.display()
        )
    })?;
    let mut indices = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("listing {}", scenes_dir.display()))?;
        let name = e.file_name();
        let index = name.to_str().filter(|n| n.len() == 6).and_then(|n| n.parse::<u64>().ok());
        if let (Some(index), true) = (index, e.path().join("scene.json").is_file()) {
            indices.push(index);
        }
    }
    indices.sort_unstable();
    if indices.is_empty() {
        bail!("{} has no complete scenes (no scenes/NNNNNN/scene.json)", dir.display());
    }
    Ok(indices)
}

/// What a complete scene's record must say to be kept on resume.
struct Expected<'a> {
    scenario_full: &'a crate::scenario::Scenario,
    run_seed: u64,
    scenario: &'a ScenarioId,
    image_ext: &'static str,
    levels: &'a [OcclusionLevel],
}

impl Expected<'_> {
    /// The conditions scene `index` records: its `[mix]` draw, or none without `[mix]`.
    fn conditions(&self, index: u64) -> Option<crate::scenario::Conditions> {
        self.scenario_full.mix.is_some().then(|| self.scenario_full.scene_conditions(self.run_seed, index))
    }

    /// The record of scene `index` if it is complete and belongs to this run.
    fn complete_record(&self, root: &Path, index: u64) -> Option<SceneRecord> {
        let r = SceneRecord::read(&root.join(scene_dir(index)).join("scene.json"))?;
        let level = scene_level(self.levels, index).ok()?;
        let matches = r.format == manifest::SCENE_RECORD_FORMAT
            && r.index == index
            && r.seed == scene_seed(self.run_seed, index)
            && r.run_seed == self.run_seed
            && &r.scenario == self.scenario
            && r.image_ext == self.image_ext
            && r.requested_level == level.name()
            && r.conditions == self.conditions(index)
            && r.split == split_of(index);
        (matches && r.files_verify(root)).then_some(r)
    }
}

/// Runs `generate` for `opts.shard` of the set (see the module docs).
pub fn generate(ctx: &RunContext, opts: &GenerateOptions) -> Result<GenerateSummary> {
    if opts.count == 0 {
        bail!("--count must be at least 1");
    }
    let start = Instant::now();
    prepare_output_dir(&opts.out)?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = opts.threads {
        if n == 0 {
            bail!("--threads must be at least 1");
        }
        pool = pool.num_threads(n);
    }
    let pool = pool.build().context("cannot start the worker threads")?;
    pool.install(|| run_shard(ctx, opts, start))
}

fn run_shard(ctx: &RunContext, opts: &GenerateOptions, start: Instant) -> Result<GenerateSummary> {
    let root = opts.out.as_path();
    let scenario = scenario_id(&ctx.scenario)?;
    let levels = ctx.scenario.requested_levels();
    let image_ext = if opts.jpeg { "jpg" } else { "png" };
    let expected = Expected {
        scenario_full: &ctx.scenario,
        run_seed: opts.run_seed,
        scenario: &scenario,
        image_ext,
        levels: &levels,
    };
    let indices = opts.shard.indices(opts.count);

    let existing: Vec<(u64, Option<SceneRecord>)> =
        indices.par_iter().map(|&i| (i, expected.complete_record(root, i))).collect();
    let mut records: BTreeMap<u64, SceneRecord> = BTreeMap::new();
    let mut todo = Vec::new();
    for (i, r) in existing {
        match r {
            Some(r) => {
                records.insert(i, r);
            }
            None => todo.push(i),
        }
    }
    let skipped = records.len();

    let threads = rayon::current_num_threads();
    let mut scenes_start = Instant::now();
    if !todo.is_empty() {
        let maker = SceneMaker::new(ctx, opts.run_seed, opts.progress)?;
        scenes_start = Instant::now();
        let bar = crate::progress::bar(opts.progress, todo.len(), "scenes", "generate");
        // `threads` scenes in flight at a time: bounded memory, every core busy.
        for chunk in todo.chunks(threads.max(1)) {
            let done: Vec<Result<SceneRecord>> = chunk
                .par_iter()
                .map(|&index| {
                    let r = maker.make(ctx, index, None, |scene_ctx, made| {
                        write_scene(scene_ctx, root, made, &scenario, opts.jpeg)
                    });
                    bar.inc(1);
                    r
                })
                .collect();
            for r in done {
                let r = r?;
                records.insert(r.index, r);
            }
        }
        bar.finish_and_clear();
    }
    let scenes_s = scenes_start.elapsed().as_secs_f64();

    let shard_manifest = ShardManifest {
        format: manifest::SHARD_MANIFEST_FORMAT.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        run_seed: opts.run_seed,
        scenario,
        count: opts.count,
        image_ext: image_ext.into(),
        shard: opts.shard,
        scenes: records
            .values()
            .map(|r| Ok(ShardScene { index: r.index, record_sha256: sha256_hex(&r.to_bytes()?) }))
            .collect::<Result<_>>()?,
    };
    let path = root.join(shard_manifest_path(&opts.shard));
    interchange::create_parent_dir(&path)?;
    let mut bytes = serde_json::to_vec_pretty(&shard_manifest).context("shard manifest")?;
    bytes.push(b'\n');
    interchange::write_atomic(&path, &bytes)?;

    let merged = opts.shard.count == 1;
    let disk = if merged { Some(merge::merge(root)?.disk) } else { None };
    let generated = todo.len();
    let summary = GenerateSummary {
        scenes: indices.len(),
        generated,
        skipped,
        threads,
        total_s: start.elapsed().as_secs_f64(),
        scenes_s,
        scenes_per_minute: if scenes_s > 0.0 { generated as f64 * 60.0 / scenes_s } else { 0.0 },
        merged,
        disk,
        commit: crate::provenance::COMMIT.to_string(),
    };
    let timing = if merged {
        root.join("timing.json")
    } else {
        root.join(format!("shards/{}.timing.json", opts.shard.file_stem()))
    };
    interchange::write_atomic(&timing, &serde_json::to_vec_pretty(&summary).context("timing.json")?)?;
    Ok(summary)
}

/// Collects a scene's files: writes each atomically and keeps its checksum.
struct FileSet<'a> {
    root: &'a Path,
    files: BTreeMap<String, String>,
}

impl FileSet<'_> {
    fn put(&mut self, rel: String, bytes: &[u8]) -> Result<()> {
        let path = self.root.join(&rel);
        interchange::create_parent_dir(&path)?;
        interchange::write_atomic(&path, bytes)?;
        self.files.insert(rel, sha256_hex(bytes));
        Ok(())
    }

    /// `rel` as a second name of `existing` (already put): a hard link, so the set stores the bytes once, or a
    /// copy where the filesystem has no hard links. Either way `rel` holds `existing`'s bytes and checksum.
    fn put_link(&mut self, rel: String, existing: &str, bytes: &[u8]) -> Result<()> {
        let Some(sha) = self.files.get(existing).cloned() else { bail!("{existing} was not written before {rel}") };
        let path = self.root.join(&rel);
        interchange::create_parent_dir(&path)?;
        let tmp = path.with_extension("link.partial");
        let _ = std::fs::remove_file(&tmp);
        if std::fs::hard_link(self.root.join(existing), &tmp).is_ok() {
            std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))?;
            // rename() leaves both names when they already were links to one file.
            let _ = std::fs::remove_file(&tmp);
        } else {
            interchange::write_atomic(&path, bytes)?;
        }
        self.files.insert(rel, sha);
        Ok(())
    }

    fn put_json(&mut self, rel: String, value: &impl Serialize) -> Result<()> {
        let mut bytes = serde_json::to_vec_pretty(value).with_context(|| rel.clone())?;
        bytes.push(b'\n');
        self.put(rel, &bytes)
    }
}

/// `view.json`: the arm and camera poses of one capture. Matrices are 4×4 row-major, metres.
#[derive(Serialize)]
struct ViewFile {
    /// `frontal`, `left45` or `right45`.
    name: String,
    /// Capture time stamp from the episode start, s.
    time_s: f64,
    /// True joint angles, rad.
    joints_true_rad: [f64; 6],
    /// Joint angles the controller reported (with encoder noise), rad.
    joints_measured_rad: [f64; 6],
    /// Flange pose of the true joints.
    base_from_flange_true: [[f64; 4]; 4],
    /// Flange pose of the reported joints (what the robot knows).
    base_from_flange: [[f64; 4]; 4],
    /// True depth-camera pose (ground truth).
    base_from_depth_true: [[f64; 4]; 4],
    /// Depth-camera pose the pipeline used: `base_from_flange · flange_from_depth_estimate`.
    base_from_depth: [[f64; 4]; 4],
    /// The hand-eye estimate X̂ of the stitched cloud.
    flange_from_depth_estimate: [[f64; 4]; 4],
    /// True colour-camera pose (ground truth).
    base_from_color_true: [[f64; 4]; 4],
}

/// The colour image as JPEG (quality [`JPEG_QUALITY`]); PNG colour is the capture folder's own
/// (`Capture::color_png`).
fn jpeg_image(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    if rgb.len() != width as usize * height as usize * 3 {
        bail!("colour buffer does not match {width}×{height}");
    }
    let mut buf = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, JPEG_QUALITY)
        .write_image(rgb, width, height, ExtendedColorType::Rgb8)
        .context("encoding color.jpg")?;
    Ok(buf)
}

/// The labelled cloud's PLY bytes (formats.md: float xyz, uchar rgb, int label, int instance); an empty
/// cloud gets a header with 0 vertices.
fn cloud_ply(cloud: &detector::PointCloud) -> Result<Vec<u8>> {
    if cloud.is_empty() {
        let labelled = detector::PointCloud {
            normals: None,
            labels: Some(Vec::new()),
            instances: Some(Vec::new()),
            ..cloud.clone()
        };
        return Ok(
            detector::io::ply::ply_header(&labelled, detector::io::ply::PlyFormat::BinaryLittleEndian).into_bytes()
        );
    }
    let mut bytes = Vec::new();
    detector::io::ply::write_ply_to(cloud, &mut bytes, detector::io::ply::PlyFormat::BinaryLittleEndian)
        .context("cloud.ply")?;
    Ok(bytes)
}

/// Writes the files of scene `made` (made in `ctx`) under `root`; returns its record (already written, last).
fn write_scene(
    ctx: &RunContext,
    root: &Path,
    made: MadeScene,
    scenario: &ScenarioId,
    jpeg: bool,
) -> Result<SceneRecord> {
    let MadeScene {
        index,
        run_seed: seed_of_run,
        seed,
        requested: level,
        flange_from_depth_estimate: x_hat,
        captured,
        labelled_cloud,
        conditions,
    } = made;
    let x_hat = &x_hat;
    let split = split_of(index);
    let dir_rel = scene_dir(index);
    let dir = root.join(&dir_rel);
    // An incomplete scene: start it afresh, so no file of an earlier attempt survives.
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("cannot remove incomplete scene {}", dir.display()))?;
    }
    let ext = if jpeg { "jpg" } else { "png" };
    for other in ["png", "jpg"].into_iter().filter(|e| *e != ext) {
        let _ = std::fs::remove_file(root.join(format!("yolo/images/{split}/{index:06}_view_0.{other}")));
        for k in 1..8 {
            let _ = std::fs::remove_file(root.join(format!("yolo/images/{split}/{index:06}_view_{k}.{other}")));
        }
    }

    let CapturedScene { scene, poses, episode, aim, .. } = captured;

    let raycaster = scenes::BvhRaycaster::new(&scene.mesh)?;
    let box_size = detector::detection::DEFAULT_BOX_SIZE_M;
    let mut files = FileSet { root, files: BTreeMap::new() };
    let mut views = Vec::with_capacity(episode.captures.len());
    for (k, (c, pose)) in episode.captures.iter().zip(&poses).enumerate() {
        let cap = &c.capture;
        let cal = &cap.device;
        let view_rel = format!("{dir_rel}/view_{k}");
        let (d, col) = (&cal.depth_lens, &cal.color_lens);
        files.put(format!("{view_rel}/{DEPTH_FILE}"), &cap.depth_png()?)?;
        files.put(format!("{view_rel}/{IR_FILE}"), &cap.ir_png()?)?;
        let color = if jpeg { jpeg_image(col.width, col.height, &cap.color_rgb)? } else { cap.color_png()? };
        let image_rel = format!("{view_rel}/color.{ext}");
        files.put(image_rel.clone(), &color)?;
        files.put(format!("{view_rel}/{CALIBRATION_FILE}"), cal.to_json()?.as_bytes())?;
        files.put_json(
            format!("{view_rel}/intrinsic.json"),
            &interchange::open3d_intrinsic::Open3dIntrinsic::of_lens(d),
        )?;
        let camera = sensor_model::PosedCamera::new(cal.clone(), cap.base_from_depth);
        files.put_json(
            format!("{view_rel}/view.json"),
            &ViewFile {
                name: c.name.to_string(),
                time_s: c.time_s,
                joints_true_rad: pose.joints_rad,
                joints_measured_rad: c.joints_measured_rad,
                base_from_flange_true: interchange::rows_from_isometry(&ctx.arm.forward_kinematics(&pose.joints_rad)),
                base_from_flange: interchange::rows_from_isometry(&c.base_from_flange_measured),
                base_from_depth_true: interchange::rows_from_isometry(&cap.base_from_depth),
                base_from_depth: interchange::rows_from_isometry(&(c.base_from_flange_measured * x_hat)),
                flange_from_depth_estimate: interchange::rows_from_isometry(x_hat),
                base_from_color_true: interchange::rows_from_isometry(&camera.base_from_color()),
            },
        )?;
        let kps = keypoints::view_keypoints(&scene.mesh, &raycaster, &camera, &scene.targets, box_size);
        let stem = format!("{index:06}_view_{k}");
        let yolo_image = format!("yolo/images/{split}/{stem}.{ext}");
        files.put_link(yolo_image.clone(), &image_rel, &color)?;
        files.put(
            format!("yolo/labels/{split}/{stem}.txt"),
            keypoints::yolo_label(&kps, col.width, col.height).as_bytes(),
        )?;
        views.push(ViewAnnotations {
            name: c.name.to_string(),
            image: image_rel,
            yolo_image,
            width: col.width,
            height: col.height,
            keypoints: kps,
        });
    }

    // The stitched, filtered cloud with each point's organ and instance from the exact ray hits.
    let cloud = labelled_cloud;
    let n = cloud.len();
    files.put(format!("{dir_rel}/cloud.ply"), &cloud_ply(&cloud)?)?;
    files.put(mmdet3d::points_path(index), &mmdet3d::points_bin(&cloud.positions, &cloud.colors))?;

    // Ground truth as `lychee-sim scene` writes it: measured occlusion, per-view visible fractions and boxes.
    let cameras = sim::episode::posed_cameras(&ctx.episode.device, &poses);
    let records: Vec<scenes::TargetRecord> = scene
        .targets
        .iter()
        .map(|t| {
            let inst = t.cluster_instances();
            let boxes =
                cameras.iter().map(|c| scenes::occlusion::view_boxes(&scene.mesh, &raycaster, c, &inst)).collect();
            scenes::TargetRecord { boxes_per_view: boxes, ..t.record() }
        })
        .collect();
    files.put_json(format!("{dir_rel}/targets.json"), &records)?;

    // A scene the robot could not aim at has no views and no cloud: nothing in it is a target to learn.
    let boxes_3d = scene
        .targets
        .iter()
        .filter(|t| aim.aimed() && t.occlusion.as_ref().is_some_and(|o| o.level != OcclusionLevel::Hidden))
        .map(|t| Box3dRecord { target_id: t.id, bbox_3d: mmdet3d::bbox_3d(t.picking_point, box_size) })
        .collect();
    let measured = scene.primary().and_then(|t| t.occlusion.as_ref()).map_or(OcclusionLevel::Hidden, |o| o.level);
    let record = SceneRecord {
        format: manifest::SCENE_RECORD_FORMAT.into(),
        index,
        seed,
        run_seed: seed_of_run,
        scenario: scenario.clone(),
        requested_level: level.name().into(),
        measured_level: measured.name().into(),
        sky: scene.sky,
        split: split.into(),
        image_ext: ext.into(),
        conditions,
        points: n,
        boxes_3d,
        aim: Some(manifest::SceneAim::of(&aim)),
        views,
        files: files.files,
    };
    interchange::write_atomic(&dir.join("scene.json"), &record.to_bytes()?)?;
    Ok(record)
}
