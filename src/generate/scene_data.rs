//! A generated scene as arrays: the three close views' images and poses, the clouds with their labels and the
//! targets. The same fields come from a scene made in memory ([`SceneData::of_made`]) and from one `generate`
//! wrote to disk ([`SceneData::read`]); the Python package hands them over as numpy arrays.

use std::path::Path;

use anyhow::{bail, Context, Result};
use nalgebra::Isometry3;
use serde::Deserialize;

use interchange::capture_folder::{CalibrationRecord, CALIBRATION_FILE, DEPTH_FILE, IR_FILE};
use scenes::OcclusionLevel;

use super::layout::scene_dir;
use super::manifest::{SceneRecord, SCENE_RECORD_FORMAT};
use super::scene_maker::MadeScene;

/// One capture view.
pub struct ViewData {
    /// `frontal`, `left45` or `right45` (`approach` for an approach view).
    pub name: String,
    /// DEPTH16: millimetres of z along the depth optical axis, row-major, 0 = invalid (`depth.png`).
    pub depth_mm: Vec<u16>,
    /// Active IR, row-major (`ir.png`).
    pub ir: Vec<u16>,
    /// Colour, row-major RGB8 of the colour lens's size (`color.png`; decoded `color.jpg` in a JPEG set).
    pub color_rgb: Vec<u8>,
    /// The device's lenses and depth-to-colour extrinsics (`calibration.json`).
    pub calibration: CalibrationRecord,
    /// The depth camera's pose as the robot knows it: the controller's FK of the reported joints · X̂, 4×4
    /// row-major, metres, as `view.json` writes it (`base_from_depth`).
    pub base_from_depth: [[f64; 4]; 4],
}

/// One scene.
pub struct SceneData {
    /// Global index in the set.
    pub index: u64,
    /// Scene seed.
    pub seed: u64,
    /// Level requested for the primary target.
    pub requested_level: OcclusionLevel,
    /// The primary target's level measured from the views planned.
    pub measured_level: OcclusionLevel,
    /// The sky it was lit under.
    pub sky: scenes::Sky,
    /// Whether the robot aimed and took the close views (a scene not aimed has no views and empty clouds).
    pub aimed: bool,
    /// The close views, in capture order.
    pub views: Vec<ViewData>,
    /// The approach views the robot aimed from (none in a set read from disk: `generate` does not write them).
    pub approach_views: Vec<ViewData>,
    /// The cloud as detectors get it: the stitched cloud voxelised at the scenario's voxel size, with organ codes
    /// and instances voted per voxel (`detector::voxel_down_sample`).
    pub cloud: detector::PointCloud,
    /// The stitched, filtered cloud before voxels, labelled (`cloud.ply`).
    pub stitched: detector::PointCloud,
    /// The targets (`targets.json`; a scene made in memory has no per-view boxes).
    pub targets: Vec<scenes::TargetRecord>,
}

/// What `view.json` holds that [`ViewData`] needs.
#[derive(Deserialize)]
struct ViewPose {
    name: String,
    base_from_depth: [[f64; 4]; 4],
}

impl SceneData {
    /// The arrays of a scene made in memory, with its stitched cloud voxelised at `voxel_size_m`.
    pub fn of_made(made: MadeScene, voxel_size_m: f32) -> Result<Self> {
        let MadeScene { index, seed, requested, flange_from_depth_estimate: x_hat, captured, labelled_cloud, .. } =
            made;
        let view = |name: &str, capture: sensor_model::Capture, base_from_flange: Isometry3<f64>| ViewData {
            name: name.to_string(),
            calibration: capture.device.to_record(),
            depth_mm: capture.depth_mm,
            ir: capture.ir,
            color_rgb: capture.color_rgb,
            base_from_depth: interchange::rows_from_isometry(&(base_from_flange * x_hat)),
        };
        let measured_level =
            captured.scene.primary().and_then(|t| t.occlusion.as_ref()).map_or(OcclusionLevel::Hidden, |o| o.level);
        let targets = captured.scene.targets.iter().map(scenes::Target::record).collect();
        let approach_views =
            captured.approach.into_iter().map(|a| view("approach", a.capture, a.base_from_flange_believed)).collect();
        let views = captured
            .episode
            .captures
            .into_iter()
            .map(|c| view(c.name, c.capture, c.base_from_flange_measured))
            .collect();
        let cloud = detector::voxel_down_sample(&labelled_cloud, voxel_size_m)?;
        Ok(Self {
            index,
            seed,
            requested_level: requested,
            measured_level,
            sky: captured.scene.sky,
            aimed: captured.aim.aimed(),
            views,
            approach_views,
            cloud,
            stitched: labelled_cloud,
            targets,
        })
    }

    /// Reads scene `index` of the set `generate` wrote to `root`, each file checked against the SHA-256 of
    /// `scene.json`, with `cloud.ply` voxelised at `voxel_size_m` (that of the scenario the set was made with).
    pub fn read(root: &Path, index: u64, voxel_size_m: f32) -> Result<Self> {
        let scene_json = root.join(scene_dir(index)).join("scene.json");
        let record = SceneRecord::read(&scene_json)
            .with_context(|| format!("{}: missing or not a scene record", scene_json.display()))?;
        if record.format != SCENE_RECORD_FORMAT {
            bail!("{}: format `{}`, expected `{SCENE_RECORD_FORMAT}`", scene_json.display(), record.format);
        }
        let level = |name: &str| {
            OcclusionLevel::from_name(name).with_context(|| format!("{}: unknown level `{name}`", scene_json.display()))
        };
        let dir_rel = scene_dir(index);
        let mut views = Vec::with_capacity(record.views.len());
        for k in 0..record.views.len() {
            let view_rel = format!("{dir_rel}/view_{k}");
            let file = |name: &str| record.read_file(root, &format!("{view_rel}/{name}"));
            let calibration_path = root.join(&view_rel).join(CALIBRATION_FILE);
            let calibration = detector::io::capture_reader::parse_calibration_json(
                std::str::from_utf8(&file(CALIBRATION_FILE)?).context("calibration.json is not UTF-8")?,
                &calibration_path,
            )?;
            let (d, c) = (&calibration.depth_camera, &calibration.color_camera);
            let decode16 = |name: &str, what: &str| -> Result<Vec<u16>> {
                let path = root.join(&view_rel).join(name);
                Ok(detector::io::capture_reader::decode_luma16(&file(name)?, &path, (d.width, d.height), what)?)
            };
            let depth_mm = decode16(DEPTH_FILE, "calibration.json's depth_camera")?;
            let ir = decode16(IR_FILE, "calibration.json's depth_camera")?;
            let color_name = format!("color.{}", record.image_ext);
            let color_rgb = detector::io::capture_reader::decode_rgb8(
                &file(&color_name)?,
                &root.join(&view_rel).join(&color_name),
                (c.width, c.height),
                "calibration.json's color_camera",
            )?;
            let pose: ViewPose = serde_json::from_slice(&file("view.json")?)
                .with_context(|| format!("{view_rel}/view.json: not a view record"))?;
            interchange::isometry_from_rows(
                &pose.base_from_depth,
                interchange::frames::ROTATION_TOLERANCE,
                interchange::RotationFit::AsWritten,
            )
            .map_err(|reason| anyhow::anyhow!("{view_rel}/view.json: base_from_depth: {reason}"))?;
            views.push(ViewData {
                name: pose.name,
                depth_mm,
                ir,
                color_rgb,
                calibration,
                base_from_depth: pose.base_from_depth,
            });
        }
        let ply_rel = format!("{dir_rel}/cloud.ply");
        let ply = record.read_file(root, &ply_rel)?;
        // A scene the robot could not aim at has a cloud of 0 points, which PLY readers refuse.
        let stitched = if record.points == 0 {
            detector::PointCloud { labels: Some(Vec::new()), instances: Some(Vec::new()), ..Default::default() }
        } else {
            detector::read_ply_from(std::io::Cursor::new(ply), &root.join(&ply_rel).display().to_string())?
        };
        let cloud = detector::voxel_down_sample(&stitched, voxel_size_m)?;
        let targets: Vec<scenes::TargetRecord> =
            serde_json::from_slice(&record.read_file(root, &format!("{dir_rel}/targets.json"))?)
                .with_context(|| format!("{dir_rel}/targets.json: not a target list"))?;
        Ok(Self {
            index,
            seed: record.seed,
            requested_level: level(&record.requested_level)?,
            measured_level: level(&record.measured_level)?,
            sky: record.sky,
            aimed: record.aim.as_ref().is_none_or(|a| a.aimed),
            views,
            approach_views: Vec::new(),
            cloud,
            stitched,
            targets,
        })
    }
}
