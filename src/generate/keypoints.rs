//! 2-D picking-point labels of the colour images: COCO keypoints (`coco/{train,val}.json`) and YOLO-pose
//! (`yolo/images/{split}/`, `yolo/labels/{split}/*.txt`, `yolo/data.yaml`).
//!
//! Each target's picking point is projected into each colour image through the colour camera (rational lens,
//! pose `base_from_depth · depth_from_color` of the true camera). Its visibility flag is the occlusion
//! measurement's test (ARCHITECTURE.md, "Occlusion") applied to the picking point itself from that view: 2 when it
//! lies inside the depth camera's image, mask and range and the ray from the depth camera meets nothing before
//! it but the target's own MFBB; 1 when that fails but the point is inside the colour image; targets whose
//! point falls outside the colour image get no label. The box is the projected picking-point box (ARCHITECTURE.md, "Ground truth")
//! (axis-aligned in `base`), clipped to the image.
//!
//! Pixel coordinates: COCO and YOLO use pixel corners (the top-left pixel spans 0..1); the lens model uses
//! pixel centres, so `x = u + 0.5`.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use glam::Vec3;
use nalgebra::Point3;
use serde::Serialize;

use scenes::{BvhRaycaster, SceneMesh, Target};
use sensor_model::PosedCamera;

use super::manifest::{KeypointRecord, SceneRecord};

/// The picking points of `targets` in the colour image of `camera` (the true depth-camera pose and its
/// calibration), with the picking-point box (ARCHITECTURE.md, "Ground truth") of full sizes `box_size_m` (base x, y, z).
pub fn view_keypoints(
    mesh: &SceneMesh,
    raycaster: &BvhRaycaster,
    camera: &PosedCamera,
    targets: &[Target],
    box_size_m: [f32; 3],
) -> Vec<KeypointRecord> {
    let lens = &camera.device.color_lens;
    let color_from_base = camera.base_from_color().inverse();
    let project = |p: Vec3| -> Option<[f64; 2]> {
        let q = color_from_base * Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
        lens.project([q.x, q.y, q.z])
    };
    let (w, h) = (f64::from(lens.width), f64::from(lens.height));
    let half = Vec3::from_array(box_size_m) * 0.5;
    targets
        .iter()
        .filter_map(|t| {
            let uv = project(t.picking_point).filter(|uv| lens.contains_pixel(*uv))?;
            let visible = scenes::occlusion::sample_visible(mesh, raycaster, camera, t.mfbb_instance, t.picking_point);
            let (mut lo, mut hi) = ([uv[0], uv[1]], [uv[0], uv[1]]);
            for k in 0..8 {
                let s = Vec3::new(
                    if k & 1 == 0 { -1.0 } else { 1.0 },
                    if k & 2 == 0 { -1.0 } else { 1.0 },
                    if k & 4 == 0 { -1.0 } else { 1.0 },
                );
                if let Some(c) = project(t.picking_point + s * half) {
                    lo = [lo[0].min(c[0]), lo[1].min(c[1])];
                    hi = [hi[0].max(c[0]), hi[1].max(c[1])];
                }
            }
            let x0 = (lo[0] + 0.5).clamp(0.0, w);
            let y0 = (lo[1] + 0.5).clamp(0.0, h);
            let x1 = (hi[0] + 0.5).clamp(0.0, w);
            let y1 = (hi[1] + 0.5).clamp(0.0, h);
            Some(KeypointRecord {
                target_id: t.id,
                xy_px: [uv[0] + 0.5, uv[1] + 0.5],
                v: if visible { 2 } else { 1 },
                bbox_px: [x0, y0, x1 - x0, y1 - y0],
            })
        })
        .collect()
}

/// One image's YOLO-pose label file: a line `0 cx cy w h px py v` per keypoint, every value normalised to
/// the image (0–1), exactly 8 columns.
pub fn yolo_label(keypoints: &[KeypointRecord], width: u32, height: u32) -> String {
    let (w, h) = (f64::from(width), f64::from(height));
    let n = |x: f64, d: f64| (x / d).clamp(0.0, 1.0);
    keypoints
        .iter()
        .map(|k| {
            let [x, y, bw, bh] = k.bbox_px;
            format!(
                "0 {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {}\n",
                n(x + bw * 0.5, w),
                n(y + bh * 0.5, h),
                n(bw, w),
                n(bh, h),
                n(k.xy_px[0], w),
                n(k.xy_px[1], h),
                k.v
            )
        })
        .collect()
}

/// `yolo/data.yaml` (ultralytics pose). No `path` key: ultralytics then resolves `train`/`val` against the
/// folder holding this file.
pub const YOLO_DATA_YAML: &str =
    "# lychee-sim training set, YOLO-pose (ultralytics): one keypoint, the MFBB picking point.\n\
# Image folders are relative to this file's folder; labels are in ../labels/<split> beside images/.\n\
train: images/train\n\
val: images/val\n\
kpt_shape: [1, 3]\n\
flip_idx: [0]\n\
names:\n  0: picking_point\n";

#[derive(Serialize)]
struct CocoImage {
    id: u64,
    file_name: String,
    width: u32,
    height: u32,
}

#[derive(Serialize)]
struct CocoAnnotation {
    id: u64,
    image_id: u64,
    category_id: u64,
    keypoints: [f64; 3],
    num_keypoints: u32,
    bbox: [f64; 4],
    area: f64,
    iscrowd: u8,
}

#[derive(Serialize)]
struct CocoCategory {
    id: u64,
    name: &'static str,
    supercategory: &'static str,
    keypoints: [&'static str; 1],
    skeleton: [[u32; 2]; 0],
}

#[derive(Serialize)]
struct CocoInfo {
    description: &'static str,
    version: String,
    /// The OKS sigma to evaluate the one keypoint with (pycocotools `params.kpt_oks_sigmas`).
    kpt_oks_sigmas: [f64; 1],
}

#[derive(Serialize)]
struct Coco {
    info: CocoInfo,
    images: Vec<CocoImage>,
    annotations: Vec<CocoAnnotation>,
    categories: Vec<CocoCategory>,
}

/// Suggested OKS sigma of the picking point (a small, sharp keypoint; COCO's eyes use 0.025).
pub const PICKING_POINT_OKS_SIGMA: f64 = 0.025;

/// `coco/{split}.json` of `records` (in order): images are the colour images (paths relative to the set's
/// root), ids numbered from 1 in scene, view, target order.
pub fn coco_json<'a>(records: impl Iterator<Item = &'a SceneRecord>) -> Result<Vec<u8>> {
    let mut images = Vec::new();
    let mut annotations = Vec::new();
    for r in records {
        for view in &r.views {
            let image_id = images.len() as u64 + 1;
            images.push(CocoImage {
                id: image_id,
                file_name: view.image.clone(),
                width: view.width,
                height: view.height,
            });
            for k in &view.keypoints {
                let [_, _, w, h] = k.bbox_px;
                annotations.push(CocoAnnotation {
                    id: annotations.len() as u64 + 1,
                    image_id,
                    category_id: 1,
                    keypoints: [k.xy_px[0], k.xy_px[1], f64::from(k.v)],
                    num_keypoints: u32::from(k.v > 0),
                    bbox: k.bbox_px,
                    area: w * h,
                    iscrowd: 0,
                });
            }
        }
    }
    let coco = Coco {
        info: CocoInfo {
            description: "lychee-sim synthetic set: MFBB picking points in the colour images",
            version: env!("CARGO_PKG_VERSION").to_string(),
            kpt_oks_sigmas: [PICKING_POINT_OKS_SIGMA],
        },
        images,
        annotations,
        categories: vec![CocoCategory {
            id: 1,
            name: "picking_point",
            supercategory: "lychee",
            keypoints: ["picking_point"],
            skeleton: [],
        }],
    };
    let mut bytes = serde_json::to_vec_pretty(&coco).context("COCO json")?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// Counts of labels per visibility flag over `records` (for the summary line).
pub fn visibility_counts<'a>(records: impl Iterator<Item = &'a SceneRecord>) -> BTreeMap<u8, usize> {
    let mut m = BTreeMap::new();
    for k in records.flat_map(|r| r.views.iter()).flat_map(|v| v.keypoints.iter()) {
        *m.entry(k.v).or_default() += 1;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yolo_lines_have_eight_normalised_columns() {
        let k = KeypointRecord { target_id: 0, xy_px: [640.0, 360.0], v: 2, bbox_px: [630.0, 340.0, 20.0, 40.0] };
        let text = yolo_label(&[k], 1280, 720);
        let cols: Vec<f64> = text.split_whitespace().map(|c| c.parse().expect("number")).collect();
        assert_eq!(cols.len(), 8);
        assert!(cols.iter().all(|&c| (0.0..=2.0).contains(&c)));
        assert!((cols[1] - 0.5).abs() < 1e-6 && (cols[2] - 0.5).abs() < 1e-6 && cols[7] == 2.0);
    }
}
