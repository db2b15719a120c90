//! Training and validation scenes for `lychee-sim train`: generated in-process exactly as `eval` generates its
//! scenes (scene → three captures → the paper's pipeline), from seeds disjoint from eval's, and cached on disk
//! (`OUT/samples/`) so that epochs, resumes and ablations reuse them.
//!
//! Per scene: `SPLIT_NNNNN.ply` (the stitched, filtered, voxelised cloud in `base`, binary PLY) and
//! `SPLIT_NNNNN.json` (seed, requested level, every target's picking point and measured level; written
//! last, so a scene whose JSON exists is complete); with [`CloudInput::Stitched`] (the "no voxel
//! downsampling" ablation) also `SPLIT_NNNNN.stitched.ply`, the cloud before the pipeline's voxel grid.
//!
//! [`load_set`] reads the same samples from a set `lychee-sim generate` exported instead.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use detector::{PlyFormat, PointCloud};
use learned::fcaf3d::TrainSample;
use scenes::OcclusionLevel;
use sensor_model::ColorCoverage;

use crate::metrics::ScoredTarget;
use crate::runner::{calibrate, capture_scene, RunContext};

/// Which set a scene belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Scenes the network is trained on.
    Train,
    /// Scenes the score threshold and the best epoch are chosen on.
    Val,
    /// Held-out scenes `ablate` reports on (chosen on nothing).
    Test,
}

impl Split {
    /// `train` or `val`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Val => "val",
            Self::Test => "test",
        }
    }

    /// The seed of scene `index` of this split: disjoint from `eval`'s (`eval/scene`) for any run seed.
    #[must_use]
    pub fn scene_seed(self, run_seed: u64, index: u64) -> u64 {
        let label = match self {
            Self::Train => "train/scene",
            Self::Val => "train/val",
            Self::Test => "train/test",
        };
        scenes::rng::derive_seed(run_seed, index, label)
    }
}

/// Which cloud of the pipeline the network is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CloudInput {
    /// The paper's: stitched, filtered and voxel-downsampled at the scenario's voxel size (1 cm).
    Voxelised,
    /// Stitched and filtered, no voxel downsampling (the network's own 1 cm voxelisation keeps the first
    /// point of each voxel instead of the centroid).
    Stitched,
}

/// One target of a cached scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleTarget {
    /// Ground-truth picking point, `base`, metres.
    pub picking_point: [f32; 3],
    /// Measured occlusion level; `None`: hidden (no box, not scored).
    pub level: Option<String>,
}

/// The JSON record of a cached scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// Scene seed.
    pub seed: u64,
    /// Requested level of the primary target.
    pub requested: String,
    /// Every target of the scene.
    pub targets: Vec<SampleTarget>,
    /// The robot took no close views of the scene (not aimed): its cloud is empty and no PLY is cached.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub no_cloud: bool,
}

/// A cached scene: its cloud and record.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The stitched, voxelised cloud in `base`.
    pub cloud: PointCloud,
    /// Its seed, level and targets.
    pub record: SampleRecord,
}

impl Sample {
    /// The training sample: the cloud and a box of `box_size_m` (the model's [`learned::fcaf3d::Fcaf3dConfig::train_box`]) on
    /// every scored (not hidden) target.
    #[must_use]
    pub fn train_sample(&self, box_size_m: [f32; 3]) -> TrainSample {
        // A scene without a cloud (not aimed) has nothing to learn: no boxes either.
        let picks: Vec<[f32; 3]> = self
            .record
            .targets
            .iter()
            .filter(|t| t.level.is_some() && !self.cloud.is_empty())
            .map(|t| t.picking_point)
            .collect();
        TrainSample::from_cloud(&self.cloud, &picks, box_size_m)
    }

    /// The targets as the scorer sees them (no cut test: `cut_success` false).
    #[must_use]
    pub fn scored_targets(&self) -> Vec<ScoredTarget> {
        self.record
            .targets
            .iter()
            .map(|t| ScoredTarget {
                picking_point: Vec3::from_array(t.picking_point),
                level: t.level.as_deref().and_then(OcclusionLevel::from_name),
                cut_success: false,
            })
            .collect()
    }
}

fn paths(dir: &Path, split: Split, index: usize, input: CloudInput) -> (PathBuf, PathBuf) {
    let stem = format!("{}_{index:05}", split.name());
    let ply = match input {
        CloudInput::Voxelised => format!("{stem}.ply"),
        CloudInput::Stitched => format!("{stem}.stitched.ply"),
    };
    (dir.join(ply), dir.join(format!("{stem}.json")))
}

/// Reads a cached scene; `None` when it is not (completely) there.
fn read_cached(dir: &Path, split: Split, index: usize, seed: u64, input: CloudInput) -> Result<Option<Sample>> {
    let (ply, json) = paths(dir, split, index, input);
    let Ok(text) = std::fs::read_to_string(&json) else {
        return Ok(None);
    };
    let record: SampleRecord =
        serde_json::from_str(&text).with_context(|| format!("{}: not a sample record", json.display()))?;
    if record.no_cloud && record.seed == seed {
        return Ok(Some(Sample { cloud: PointCloud::default(), record }));
    }
    if !ply.is_file() {
        return Ok(None);
    }
    if record.seed != seed {
        anyhow::bail!(
            "{}: scene seed {} but this run needs {seed} (another --seed? use another --out)",
            json.display(),
            record.seed
        );
    }
    let cloud = detector::read_ply(&ply).with_context(|| format!("cached sample {}", ply.display()))?;
    Ok(Some(Sample { cloud, record }))
}

/// The scenes `0..count` of `split` with the cloud `input`, from the cache in `dir` or generated (in
/// parallel) and cached. The requested level cycles over the scenario's levels. `on_scene` is called once per
/// scene (progress).
pub fn load_or_generate(
    ctx: &RunContext,
    run_seed: u64,
    split: Split,
    count: usize,
    input: CloudInput,
    dir: &Path,
    on_scene: &(dyn Fn() + Sync),
) -> Result<Vec<Sample>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let levels = ctx.scenario.requested_levels();
    if levels.is_empty() {
        anyhow::bail!("the scenario requests no occlusion levels");
    }
    // The hand-eye estimates eval would use, cached between runs.
    let estimates = crate::runner::hand_eye_estimates(&calibrate(ctx, run_seed, false)?)?;
    let thresholds = &ctx.scenario.scene.occlusion;
    (0..count)
        .into_par_iter()
        .map(|index| {
            let seed = split.scene_seed(run_seed, index as u64);
            if let Some(s) = read_cached(dir, split, index, seed, input)? {
                on_scene();
                return Ok(s);
            }
            let requested = levels[index % levels.len()];
            let x_hat = &estimates[index % estimates.len()];
            let mut captured = capture_scene(ctx, seed, requested, x_hat, ColorCoverage::Registered)?;
            // Organ labels for the auxiliary segmentation, as a generated set's cloud.ply has them.
            crate::organ_labels::label_organs(&captured.scene.mesh, &mut captured.out.cloud_in_base)?;
            crate::organ_labels::label_organs(&captured.scene.mesh, &mut captured.out.stitched_in_base)?;
            let targets = captured
                .scene
                .targets
                .iter()
                .map(|t| {
                    let ratio = t.occlusion.as_ref().map_or(1.0, |o| o.ratio);
                    let level = Some(thresholds.level(ratio)).filter(|&l| l != OcclusionLevel::Hidden);
                    SampleTarget {
                        picking_point: t.picking_point.to_array(),
                        level: level.map(|l| l.name().to_string()),
                    }
                })
                .collect();
            let no_cloud = captured.out.cloud_in_base.is_empty();
            let record = SampleRecord { seed, requested: requested.name().to_string(), targets, no_cloud };
            let (ply, json) = paths(dir, split, index, CloudInput::Voxelised);
            let write = |cloud: &PointCloud, path: &Path| -> Result<()> {
                let mut bytes = Vec::new();
                detector::write_ply_to(cloud, &mut bytes, PlyFormat::BinaryLittleEndian)?;
                Ok(interchange::write_atomic(path, &bytes)?)
            };
            // An empty cloud has no PLY (readers refuse 0 points): the record says so.
            if !no_cloud {
                write(&captured.out.cloud_in_base, &ply)?;
                if input == CloudInput::Stitched {
                    write(&captured.out.stitched_in_base, &paths(dir, split, index, input).0)?;
                }
            }
            interchange::write_atomic(&json, (serde_json::to_string_pretty(&record)? + "\n").as_bytes())?;
            on_scene();
            let cloud = match input {
                CloudInput::Voxelised => captured.out.cloud_in_base,
                CloudInput::Stitched => captured.out.stitched_in_base,
            };
            Ok(Sample { cloud, record })
        })
        .collect()
}

/// The complete scenes of a set `lychee-sim generate` wrote to `dir` (`dir/scenes/NNNNNN/scene.json`), in
/// index order, as the in-process path builds them: the set's `cloud.ply` is the pipeline's stitched, filtered
/// cloud, voxelised here with the scenario's voxel size as the pipeline does for [`CloudInput::Voxelised`] (the
/// same centroids, bit for bit) and used as is for [`CloudInput::Stitched`]; every target of `targets.json`
/// with its level from the measured ratio and the scenario's thresholds. Files are checked against the SHA-256
/// sums of `scene.json`; incomplete scenes (no `scene.json` yet) are skipped. `on_scene` is called per scene.
pub fn load_set(ctx: &RunContext, dir: &Path, input: CloudInput, on_scene: &(dyn Fn() + Sync)) -> Result<Vec<Sample>> {
    use crate::generate::manifest::{SceneRecord, SCENE_RECORD_FORMAT};
    let scenes_dir = dir.join("scenes");
    let indices = crate::generate::complete_scene_indices(dir)?;
    let thresholds = &ctx.scenario.scene.occlusion;
    let voxel_size_m = ctx.scenario.pipeline.voxel_size_m;
    indices
        .into_par_iter()
        .map(|index| {
            let scene_json = scenes_dir.join(format!("{index:06}")).join("scene.json");
            let record = SceneRecord::read(&scene_json)
                .with_context(|| format!("{}: not a scene record", scene_json.display()))?;
            if record.format != SCENE_RECORD_FORMAT {
                anyhow::bail!("{}: format `{}`, expected `{SCENE_RECORD_FORMAT}`", scene_json.display(), record.format);
            }
            // A scene file as generate wrote it (its SHA-256 recorded in scene.json).
            let read = |name: &str| record.read_file(dir, &format!("{}/{name}", crate::generate::scene_dir(index)));
            let ply_rel = format!("{}/cloud.ply", crate::generate::scene_dir(index));
            let ply = read("cloud.ply")?;
            // A scene the robot could not aim at has a cloud of 0 points, which PLY readers refuse.
            let stitched = if record.points == 0 {
                PointCloud::default()
            } else {
                detector::read_ply_from(std::io::Cursor::new(ply), &dir.join(&ply_rel).display().to_string())?
            };
            let cloud = match input {
                CloudInput::Voxelised => detector::voxel_down_sample(&stitched, voxel_size_m)?,
                CloudInput::Stitched => stitched,
            };
            let targets: Vec<scenes::TargetRecord> = serde_json::from_slice(&read("targets.json")?)
                .with_context(|| format!("{}/targets.json: not a target list", crate::generate::scene_dir(index)))?;
            let targets = targets
                .iter()
                .map(|t| {
                    let level = Some(thresholds.level(t.occlusion_ratio)).filter(|&l| l != OcclusionLevel::Hidden);
                    SampleTarget { picking_point: t.picking_point, level: level.map(|l| l.name().to_string()) }
                })
                .collect();
            on_scene();
            Ok(Sample {
                cloud,
                record: SampleRecord {
                    seed: record.seed,
                    requested: record.requested_level.clone(),
                    targets,
                    no_cloud: record.points == 0,
                },
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{generate, scene_level, scene_seed, shard::Shard, GenerateOptions};

    /// One small scene: one or two clusters, one hand-eye calibration of 8 board views, no wind; the map is
    /// surveyed to 2 cm, so the robot aims at every scene.
    const SCENARIO: &str =
        "name = \"samples-test\"\nlevels = [\"slight\"]\nscenes_per_level = 1\nquick_scenes_per_level = 1\n\
[scene]\nclusters_min = 1\nclusters_max = 2\n[hand_eye]\nposes = 8\ncalibrations = 1\n[physics]\nwind = \"calm\"\n\
[capture.approach]\nsurvey_error_m = 0.02\n";

    #[test]
    fn train_samples_from_a_generated_set_match_the_in_process_ones() {
        let scenario = crate::scenario::Scenario::from_toml_str(SCENARIO, "test").expect("scenario");
        let ctx = RunContext::new(scenario).expect("context");
        let dir = tempfile::tempdir().expect("temp dir");
        let run_seed = 3;
        let opts = GenerateOptions {
            count: 1,
            run_seed,
            shard: Shard::new(0, 1).expect("shard"),
            jpeg: false,
            threads: Some(2),
            out: dir.path().to_path_buf(),
            progress: false,
        };
        generate(&ctx, &opts).expect("generate");
        let from_set = load_set(&ctx, dir.path(), CloudInput::Voxelised, &|| {}).expect("load set");
        assert_eq!(from_set.len(), 1);

        // The same scene through the in-process path: generate's seed, level and hand-eye estimate.
        let x_hat =
            calibrate(&ctx, run_seed, false).expect("calibrate")[0].flange_from_depth().expect("a rigid transform");
        let level = scene_level(&ctx.scenario.requested_levels(), 0).expect("level");
        let captured =
            capture_scene(&ctx, scene_seed(run_seed, 0), level, &x_hat, ColorCoverage::Registered).expect("capture");
        let (a, b) = (&from_set[0].cloud, &captured.out.cloud_in_base);
        assert!(!b.is_empty());
        assert_eq!(a.positions, b.positions, "voxelised positions differ");
        assert_eq!(a.colors, b.colors, "voxelised colours differ");
        let thresholds = &ctx.scenario.scene.occlusion;
        let want: Vec<SampleTarget> = captured
            .scene
            .targets
            .iter()
            .map(|t| {
                let level = Some(thresholds.level(t.occlusion.as_ref().map_or(1.0, |o| o.ratio)))
                    .filter(|&l| l != OcclusionLevel::Hidden);
                SampleTarget { picking_point: t.picking_point.to_array(), level: level.map(|l| l.name().to_string()) }
            })
            .collect();
        assert_eq!(from_set[0].record.targets, want);
        assert_eq!(from_set[0].record.seed, scene_seed(run_seed, 0));
        // The boxes the network is trained on.
        assert_eq!(
            from_set[0].train_sample(detector::DEFAULT_BOX_SIZE_M).boxes.len(),
            want.iter().filter(|t| t.level.is_some()).count()
        );
    }

    /// The picking-point assigner on the scenes `train --from-set` really uses: every box of a generated
    /// training set (stitched clouds of the simulator, voxelised as `train` does) gets at least
    /// `MIN_POSITIVES_PER_BOX` positive locations over the head levels of the shipped configuration, some of them
    /// on the finest level, and its organ labels reach the segmentation targets.
    #[test]
    fn every_box_of_a_generated_training_set_gets_enough_positives() {
        use learned::fcaf3d::assigner::seg_labels;
        use learned::fcaf3d::{assign_for, voxelize_kept, Fcaf3d, Fcaf3dConfig};
        const MIN_POSITIVES_PER_BOX: usize = 8;
        let scenario = crate::scenario::Scenario::from_toml_str(
            &SCENARIO.replace("[\"slight\"]", "[\"unobstructed\", \"slight\", \"severe\"]"),
            "test",
        )
        .expect("scenario");
        let ctx = RunContext::new(scenario).expect("context");
        let dir = tempfile::tempdir().expect("temp dir");
        let opts = GenerateOptions {
            count: 6,
            run_seed: 17,
            shard: Shard::new(0, 1).expect("shard"),
            jpeg: true,
            threads: None,
            out: dir.path().to_path_buf(),
            progress: false,
        };
        generate(&ctx, &opts).expect("generate");
        let samples = load_set(&ctx, dir.path(), CloudInput::Voxelised, &|| {}).expect("load set");
        let config = Fcaf3dConfig::cpu();
        let model = Fcaf3d::new(config.clone()).expect("model");
        let mut per_box_all = Vec::new();
        for sample in &samples {
            let ts = sample.train_sample(detector::DEFAULT_BOX_SIZE_M);
            assert_eq!(
                ts.labels.len(),
                ts.points.len(),
                "scene seed {}: the set's cloud must carry organ labels",
                sample.record.seed
            );
            if ts.boxes.is_empty() {
                continue;
            }
            let points: Vec<(u32, [f32; 3])> = ts.points.iter().map(|p| (0, *p)).collect();
            let (xs, kept) = voxelize_kept(&points, &ts.colors, config.voxel_m).expect("voxels");
            let levels = model.forward(&xs, &learned::sparse::CoordinateManager::new(), false).expect("forward");
            let targets = assign_for(&config, &levels, std::slice::from_ref(&ts.boxes)).expect("assign");
            // Positives per box on the finest level (which sets the detections' precision) and on all levels.
            let count = |levels: &[learned::fcaf3d::LevelTargets]| {
                let mut per_box = vec![0usize; ts.boxes.len()];
                for b in levels.iter().flat_map(|t| t.box_index.iter().flatten()) {
                    per_box[*b as usize] += 1;
                }
                per_box
            };
            let (finest, per_box) = (count(&targets[..1]), count(&targets));
            eprintln!(
                "scene seed {}: positives per box {per_box:?}, on the finest level {finest:?}",
                sample.record.seed
            );
            assert!(
                finest.iter().all(|&n| n >= 1),
                "scene seed {}: a box without finest-level positives: {finest:?}",
                sample.record.seed
            );
            assert!(
                per_box.iter().all(|&n| n >= MIN_POSITIVES_PER_BOX),
                "scene seed {}: positives per box {per_box:?}",
                sample.record.seed
            );
            let voxel_labels: Vec<i32> = kept.iter().map(|&i| ts.labels[i]).collect();
            let seg = seg_labels(&levels[0], xs.coords.coords(), &voxel_labels, config.seg_classes);
            let mfbb = scenes::Organ::Mfbb.code();
            assert!(seg.contains(&mfbb), "scene seed {}: no finest-level cell is labelled MFBB", sample.record.seed);
            per_box_all.extend(per_box);
        }
        assert!(per_box_all.len() >= 6, "only {} boxes", per_box_all.len());
    }
}
