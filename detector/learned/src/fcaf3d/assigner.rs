//! FCAF3D's target assignment (Rukhovich et al. 2022, sec. 3.3), adapted for picking-point boxes.
//!
//! Per ground-truth box: the candidates are the locations (cell centres, [`location_m`]) strictly inside it;
//! its level is found walking from the finest head level to coarser ones while the next level still holds at
//! least `min_locations` candidates (FCAF3D's rule; the finest level when none does); of that level's
//! candidates it keeps the `top_k` best by centerness ([`centerness`]); a location chosen by several boxes goes
//! to the smallest (ties: the higher centerness, then the lower box index).
//!
//! Why `min_locations` = 4 rather than FCAF3D's 27 for picking points: a 2 × 2 × 4 cm box holds at most 2
//! cell centres of the stride-2 level (1 × 1 × 2) and at most 1 of any coarser level, so with 27 (or any
//! N ≥ 3) every box stays on the finest level, as it must; 4 keeps that margin while letting boxes of ≥ 8 cm
//! (other classes, or larger boxes in an ablation) move up a level as in FCAF3D. With a finest level of
//! stride 2 a box gets positives whenever one of its ≤ 2 cells is occupied, which the generative neck makes
//! likely: every stride-2 child of an occupied stride-4 cell is a location.

use super::boxes::{centerness, distance2, Aabb};
use super::config::{Fcaf3dConfig, Target};
use super::neck_head::{location_m, LevelOutput};
use crate::error::LearnedError;

/// The targets of one head level, per row of its coordinates.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LevelTargets {
    /// The assigned box or picking point, as an index into its sample's list; `None` for background.
    pub box_index: Vec<Option<u32>>,
    /// Centerness targets in (0, 1] for positives, 0 for background.
    pub center_targets: Vec<f32>,
    /// Box targets ([`assign`]): face distances `[x−, x+, y−, y+, z−, z+]`, metres (> 0 for positives, 0 for
    /// background); empty for picking-point targets.
    pub face_targets_m: Vec<[f32; 6]>,
    /// Picking-point targets ([`assign_points`]): the offset from the location to the point, metres (0 for
    /// background); empty for box targets.
    pub offset_targets_m: Vec<[f32; 3]>,
    /// TR3D's targets ([`assign_nearest`]): the offset from the location to the box centre and the box size
    /// `[dx, dy, dz, size_x, size_y, size_z]`, metres (0 for background); empty for the others.
    pub center_size_targets_m: Vec<[f32; 6]>,
    /// Organ class per row for the auxiliary segmentation (the majority label of the input voxels in the
    /// row's cell; −1: unlabelled or no input voxel, ignored); empty when not supervised.
    pub seg_labels: Vec<i32>,
}

impl LevelTargets {
    /// Rows assigned to a box.
    pub fn positive_rows(&self) -> Vec<u32> {
        (0..self.box_index.len() as u32).filter(|&r| self.box_index[r as usize].is_some()).collect()
    }
}

/// Per sample, per level: `(row, location in metres)`.
type LocationsBySample = Vec<Vec<Vec<(u32, [f32; 3])>>>;

/// Assigns `boxes[b]` (the boxes of sample `b`, metres) to the locations of the head levels `levels` (finest
/// first, as [`super::Fcaf3d::forward`] returns them) at voxel size `voxel_m`. Returns one [`LevelTargets`]
/// per level.
pub fn assign(
    levels: &[LevelOutput],
    boxes: &[Vec<Aabb>],
    voxel_m: f32,
    min_locations: usize,
    top_k: usize,
) -> Result<Vec<LevelTargets>, LearnedError> {
    // Locations per level, grouped by sample: (row, location).
    let mut by_sample: LocationsBySample = vec![vec![Vec::new(); levels.len()]; boxes.len()];
    for (l, level) in levels.iter().enumerate() {
        for (r, c) in level.coords.coords().iter().enumerate() {
            let b = c[0] as usize;
            if b >= boxes.len() {
                return Err(LearnedError::Sparse {
                    operation: "assign",
                    reason: format!("sample {b} has no box list ({} given)", boxes.len()),
                });
            }
            by_sample[b][l].push((r as u32, location_m(c, level.stride, voxel_m)));
        }
    }
    let mut targets: Vec<LevelTargets> = levels
        .iter()
        .map(|l| LevelTargets {
            box_index: vec![None; l.coords.len()],
            center_targets: vec![0.0; l.coords.len()],
            face_targets_m: vec![[0.0; 6]; l.coords.len()],
            ..LevelTargets::default()
        })
        .collect();
    // Per location, the volume of the box that holds it (for the smallest-box rule).
    let mut held_volume: Vec<Vec<f32>> = levels.iter().map(|l| vec![f32::INFINITY; l.coords.len()]).collect();
    for (b, sample_boxes) in boxes.iter().enumerate() {
        for (j, gt) in sample_boxes.iter().enumerate() {
            let inside: Vec<Vec<(u32, [f32; 6])>> = by_sample[b]
                .iter()
                .map(|locs| {
                    locs.iter()
                        .filter(|(_, p)| gt.contains_strictly(*p))
                        .map(|&(r, p)| (r, gt.face_distances(p)))
                        .collect()
                })
                .collect();
            let mut level = 0;
            while level + 1 < inside.len()
                && inside[level + 1].len() >= min_locations
                && inside[level].len() >= min_locations
            {
                level += 1;
            }
            let mut cands: Vec<(f32, u32, [f32; 6])> =
                inside[level].iter().map(|&(r, d)| (centerness(&d), r, d)).collect();
            cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            cands.truncate(top_k);
            let vol = gt.volume();
            let t = &mut targets[level];
            for (ctr, r, d) in cands {
                let r = r as usize;
                let held = held_volume[level][r];
                if vol < held || (vol == held && ctr > t.center_targets[r]) {
                    held_volume[level][r] = vol;
                    t.box_index[r] = Some(j as u32);
                    t.center_targets[r] = ctr;
                    t.face_targets_m[r] = d;
                }
            }
        }
    }
    Ok(targets)
}

/// The targets of `config`'s supervision for `boxes[b]` (the boxes of sample `b`): [`assign`] for
/// [`Target::Box`], [`assign_points`] on the boxes' centres (the picking points) for [`Target::Point`].
pub fn assign_for(
    config: &Fcaf3dConfig,
    levels: &[LevelOutput],
    boxes: &[Vec<Aabb>],
) -> Result<Vec<LevelTargets>, LearnedError> {
    match config.target {
        Target::Box => assign(levels, boxes, config.voxel_m, config.assigner_min_locations, config.assigner_top_k),
        Target::Point { positive_radius_m, sigma_m } => {
            let points: Vec<Vec<[f32; 3]>> = boxes.iter().map(|bs| bs.iter().map(|b| b.center_m).collect()).collect();
            assign_points(levels, &points, config.voxel_m, positive_radius_m, sigma_m)
        }
        Target::NearestBox { level } => assign_nearest(levels, boxes, config.voxel_m, level, config.assigner_top_k),
    }
}

/// TR3D's assignment (`TR3DHead._get_targets`): every box goes to head level `level` (its class's
/// `label2level`); there, the `top_k` locations of its sample nearest its centre are its candidates (ties by
/// row), and a location that is a candidate of several boxes goes to the one whose centre is nearest (ties:
/// the lower index). Unlike FCAF3D's, a positive need not lie inside its box. Centerness targets are 1 on
/// positives (TR3D has no centerness; the loss does not read them).
pub fn assign_nearest(
    levels: &[LevelOutput],
    boxes: &[Vec<Aabb>],
    voxel_m: f32,
    level: usize,
    top_k: usize,
) -> Result<Vec<LevelTargets>, LearnedError> {
    let Some(on) = levels.get(level) else {
        return Err(LearnedError::Sparse {
            operation: "assign_nearest",
            reason: format!("head level {level} of {}", levels.len()),
        });
    };
    let mut targets: Vec<LevelTargets> = levels
        .iter()
        .map(|l| LevelTargets {
            box_index: vec![None; l.coords.len()],
            center_targets: vec![0.0; l.coords.len()],
            center_size_targets_m: vec![[0.0; 6]; l.coords.len()],
            ..LevelTargets::default()
        })
        .collect();
    let mut rows_of: Vec<Vec<(u32, [f32; 3])>> = vec![Vec::new(); boxes.len()];
    for (r, c) in on.coords.coords().iter().enumerate() {
        let Some(sample) = rows_of.get_mut(c[0] as usize) else {
            return Err(LearnedError::Sparse {
                operation: "assign_nearest",
                reason: format!("sample {} has no box list ({} given)", c[0], boxes.len()),
            });
        };
        sample.push((r as u32, location_m(c, on.stride, voxel_m)));
    }
    let t = &mut targets[level];
    let mut held = vec![f32::INFINITY; t.box_index.len()];
    for (sample_boxes, rows) in boxes.iter().zip(&rows_of) {
        for (j, gt) in sample_boxes.iter().enumerate() {
            let mut cands: Vec<(f32, u32, [f32; 3])> =
                rows.iter().map(|&(r, p)| (distance2(p, gt.center_m), r, p)).collect();
            cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            cands.truncate(top_k);
            for (d, r, p) in cands {
                let r = r as usize;
                if d < held[r] {
                    held[r] = d;
                    t.box_index[r] = Some(j as u32);
                    t.center_targets[r] = 1.0;
                    let c = gt.center_m;
                    let s = gt.size_m;
                    t.center_size_targets_m[r] = [c[0] - p[0], c[1] - p[1], c[2] - p[2], s[0], s[1], s[2]];
                }
            }
        }
    }
    Ok(targets)
}

/// Picking-point assignment: on every level, the locations within `max(radius_m, stride · voxel_m)` of one of
/// sample `b`'s picking points `points[b]` (metres) are its positives, the nearest point winning (ties: the
/// lower index); the centerness target is `exp(−d² / 2σ²)` of the distance `d` and the regression target the
/// offset to the point. The finest level gives the detections' precision; the coarser levels' positives train
/// the class scores by which the neck prunes generated voxels ([`super::neck_head`]).
pub fn assign_points(
    levels: &[LevelOutput],
    points: &[Vec<[f32; 3]>],
    voxel_m: f32,
    radius_m: f32,
    sigma_m: f32,
) -> Result<Vec<LevelTargets>, LearnedError> {
    let inv_two_sigma2 = 1.0 / (2.0 * sigma_m * sigma_m);
    levels
        .iter()
        .map(|level| {
            let n = level.coords.len();
            let mut t = LevelTargets {
                box_index: vec![None; n],
                center_targets: vec![0.0; n],
                offset_targets_m: vec![[0.0; 3]; n],
                ..LevelTargets::default()
            };
            let r = radius_m.max(level.stride as f32 * voxel_m);
            let r2 = r * r;
            for (row, c) in level.coords.coords().iter().enumerate() {
                let Some(sample) = points.get(c[0] as usize) else {
                    return Err(LearnedError::Sparse {
                        operation: "assign_points",
                        reason: format!("sample {} has no point list ({} given)", c[0], points.len()),
                    });
                };
                let p = location_m(c, level.stride, voxel_m);
                let mut best: Option<(f32, usize)> = None;
                for (j, q) in sample.iter().enumerate() {
                    let d2: f32 = (0..3).map(|a| (q[a] - p[a]) * (q[a] - p[a])).sum();
                    if d2 <= r2 && best.is_none_or(|(b, _)| d2 < b) {
                        best = Some((d2, j));
                    }
                }
                if let Some((d2, j)) = best {
                    let q = sample[j];
                    t.box_index[row] = Some(j as u32);
                    t.center_targets[row] = (-d2 * inv_two_sigma2).exp().max(1e-6);
                    t.offset_targets_m[row] = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                }
            }
            Ok(t)
        })
        .collect()
}

/// The segmentation labels of a level's rows: per row the majority organ label (ties to the smaller) of the
/// input voxels (stride 1, `input_coords`, labels `input_labels`, −1 unlabelled) inside its cell; −1 where
/// none is labelled.
pub fn seg_labels(level: &LevelOutput, input_coords: &[[i32; 4]], input_labels: &[i32], classes: usize) -> Vec<i32> {
    let s = level.stride;
    let mut votes: std::collections::HashMap<[i32; 4], Vec<u32>> = std::collections::HashMap::new();
    for (c, &l) in input_coords.iter().zip(input_labels) {
        if l < 0 || l as usize >= classes {
            continue;
        }
        let cell = [c[0], c[1].div_euclid(s) * s, c[2].div_euclid(s) * s, c[3].div_euclid(s) * s];
        votes.entry(cell).or_insert_with(|| vec![0; classes])[l as usize] += 1;
    }
    level
        .coords
        .coords()
        .iter()
        .map(|c| {
            votes.get(c).map_or(-1, |v| {
                let best = v.iter().enumerate().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(&a.0))).map_or(0, |(k, _)| k);
                best as i32
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fcaf3d::scene::{synthetic_scene, SceneConfig};
    use crate::fcaf3d::{voxelize, Fcaf3d, Fcaf3dConfig};
    use crate::sparse::CoordinateManager;

    /// Every picking-point box of a generated training set gets at least one positive location, with
    /// centerness targets in (0, 1] and positive face distances.
    #[test]
    fn fcaf3d_assigner_gives_every_picking_box_a_positive() {
        let config = Fcaf3dConfig {
            channels: [8, 8, 8, 8],
            stem_channels: 8,
            head_channels: 8,
            prune_count: 2000,
            ..Fcaf3dConfig::cpu()
        };
        let model = Fcaf3d::new(config.clone()).expect("model");
        let mut n_boxes = 0;
        for seed in 0..12 {
            let scene =
                synthetic_scene(&SceneConfig { n_clusters: 1 + (seed as usize % 5), ..SceneConfig::default() }, seed)
                    .expect("scene");
            let points: Vec<(u32, [f32; 3])> = scene.points.iter().map(|p| (0, *p)).collect();
            let xs = voxelize(&points, &scene.colors, config.voxel_m).expect("voxels");
            let levels = model.forward(&xs, &CoordinateManager::new(), false).expect("forward");
            let targets = assign(
                &levels,
                std::slice::from_ref(&scene.boxes),
                config.voxel_m,
                config.assigner_min_locations,
                config.assigner_top_k,
            )
            .expect("assign");
            let mut per_box = vec![0usize; scene.boxes.len()];
            for t in &targets {
                for (r, b) in t.box_index.iter().enumerate() {
                    if let Some(b) = b {
                        per_box[*b as usize] += 1;
                        assert!(
                            t.center_targets[r] > 0.0 && t.center_targets[r] <= 1.0,
                            "centerness {}",
                            t.center_targets[r]
                        );
                        assert!(t.face_targets_m[r].iter().all(|&d| d > 0.0), "{:?}", t.face_targets_m[r]);
                    } else {
                        assert_eq!(t.center_targets[r], 0.0);
                    }
                }
            }
            // Picking-point boxes all go to the finest (stride-2) level.
            assert!(targets[1..].iter().all(|t| t.box_index.iter().all(Option::is_none)));
            if per_box.contains(&0) {
                for (j, b) in scene.boxes.iter().enumerate() {
                    let inside =
                        xs.coords.coords().iter().filter(|c| b.contains_strictly(location_m(c, 1, 0.01))).count();
                    let l0 = levels[0]
                        .coords
                        .coords()
                        .iter()
                        .filter(|c| b.contains_strictly(location_m(c, 2, 0.01)))
                        .count();
                    eprintln!(
                        "box {j} {b:?}: {inside} input voxels inside, {l0} level-0 locations; level sizes {:?}",
                        levels.iter().map(|l| l.coords.len()).collect::<Vec<_>>()
                    );
                }
            }
            assert!(per_box.iter().all(|&n| n >= 1), "seed {seed}: positives per box {per_box:?}");
            n_boxes += per_box.len();
        }
        assert!(n_boxes >= 30, "{n_boxes} boxes");
    }

    #[test]
    fn tr3d_assigner_takes_the_nearest_locations_of_one_level() {
        let config = Fcaf3dConfig::tr3d(
            &Fcaf3dConfig { channels: [8, 8, 8, 8], stem_channels: 8, head_channels: 8, ..Fcaf3dConfig::cpu() },
            0,
        );
        let model = Fcaf3d::new(config.clone()).expect("model");
        let scene = synthetic_scene(&SceneConfig { n_clusters: 3, ..SceneConfig::default() }, 4).expect("scene");
        let points: Vec<(u32, [f32; 3])> = scene.points.iter().map(|p| (0, *p)).collect();
        let xs = voxelize(&points, &scene.colors, config.voxel_m).expect("voxels");
        let levels = model.forward(&xs, &CoordinateManager::new(), false).expect("forward");
        assert_eq!(levels.iter().map(|l| l.stride).collect::<Vec<_>>(), vec![16, 32]);
        let t = assign_for(&config, &levels, std::slice::from_ref(&scene.boxes)).expect("assign");
        assert!(t[1].box_index.iter().all(Option::is_none), "every box on level 0");
        let mut per_box = vec![0usize; scene.boxes.len()];
        for (r, b) in t[0].box_index.iter().enumerate() {
            let Some(b) = b else { continue };
            per_box[*b as usize] += 1;
            let p = location_m(&levels[0].coords.coords()[r], 16, 0.01);
            let d = t[0].center_size_targets_m[r];
            let c = scene.boxes[*b as usize].center_m;
            assert!((0..3).all(|a| (p[a] + d[a] - c[a]).abs() < 1e-5));
            assert_eq!(&d[3..], &scene.boxes[*b as usize].size_m[..]);
        }
        // Boxes far apart each get their six; boxes sharing locations split them.
        assert!(per_box.iter().sum::<usize>() <= 6 * per_box.len() && per_box.contains(&6), "{per_box:?}");
    }

    #[test]
    fn fcaf3d_assigner_gives_shared_locations_to_the_smallest_box() {
        let config = Fcaf3dConfig { channels: [8, 8, 8, 8], stem_channels: 8, head_channels: 8, ..Fcaf3dConfig::cpu() };
        let model = Fcaf3d::new(config.clone()).expect("model");
        let points: Vec<(u32, [f32; 3])> =
            (0..1000).map(|i| (0, [0.001 * (i % 100) as f32, 0.002 * (i / 100) as f32, 0.05])).collect();
        let xs = voxelize(&points, &vec![[100, 100, 100]; points.len()], 0.01).expect("voxels");
        let levels = model.forward(&xs, &CoordinateManager::new(), false).expect("forward");
        let big = Aabb { center_m: [0.05, 0.01, 0.05], size_m: [0.1, 0.1, 0.1] };
        let small = Aabb { center_m: [0.05, 0.01, 0.05], size_m: [0.04, 0.04, 0.04] };
        let t = assign(&levels, &[vec![big, small]], 0.01, 27, 18).expect("assign");
        let p = &t[0];
        let inner: Vec<_> = (0..p.box_index.len())
            .filter(|&r| small.contains_strictly(location_m(&levels[0].coords.coords()[r], 2, 0.01)))
            .collect();
        assert!(!inner.is_empty());
        assert!(inner.iter().all(|&r| p.box_index[r] != Some(0)), "a location inside both went to the larger box");
    }
}
