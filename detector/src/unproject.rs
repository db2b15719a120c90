//! Back-projection of a depth image and registration of colour onto its points.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

use rayon::prelude::*;

use crate::capture_frame::{instance_of_label, CaptureFrame};
use crate::error::DetectorError;
use crate::point_cloud::PointCloud;
use interchange::{register_depth_pixel, LensCache, RationalLens, RegisteredPoint};

/// Minimum z-buffer tolerance, metres.
const ZBUFFER_MIN_TOLERANCE_M: f64 = 0.01;
/// Range-proportional part of the z-buffer tolerance.
const ZBUFFER_RELATIVE_TOLERANCE: f64 = 0.02;
/// Tables kept by [`UnprojectionTable::shared`] (a run sees one depth lens per device calibration).
const SHARED_TABLES_LEN: usize = 4;

/// The normalised ray `[x/z, y/z]` of every pixel of one lens, row-major; NaN where the lens cannot unproject.
///
/// Building it is the expensive part of back-projection; build it once per lens and reuse it for every frame.
#[derive(Clone, Debug)]
pub struct UnprojectionTable {
    lens: RationalLens,
    xy: Vec<[f32; 2]>,
}

impl UnprojectionTable {
    /// Unprojects every pixel centre of `lens` (rows in parallel).
    pub fn new(lens: &RationalLens) -> Result<Self, DetectorError> {
        crate::error::check_lens(lens, "depth_lens")?;
        let width = lens.width as usize;
        let xy = (0..lens.height as usize)
            .into_par_iter()
            .flat_map_iter(|j| {
                (0..width).map(move |i| match lens.unproject(i as f64, j as f64) {
                    Some([x, y]) => [x as f32, y as f32],
                    None => [f32::NAN; 2],
                })
            })
            .collect();
        Ok(Self { lens: *lens, xy })
    }

    /// The table of `lens` from a process-wide cache, built on first use: every capture of a run shares its
    /// depth lens, and building the table (a Newton solve per pixel) cost more than the back-projection itself.
    /// A poisoned lock only costs the caching.
    pub fn shared(lens: &RationalLens) -> Result<Arc<Self>, DetectorError> {
        static SHARED: LensCache<UnprojectionTable> = LensCache::new(SHARED_TABLES_LEN);
        SHARED.get_or_try_build(lens, Self::new)
    }

    /// The lens this table was built for.
    pub fn lens(&self) -> &RationalLens {
        &self.lens
    }

    /// The normalised ray of pixel `(i, j)`, or `None` outside the image or where the lens cannot unproject.
    pub fn xy(&self, i: u32, j: u32) -> Option<[f32; 2]> {
        if i >= self.lens.width || j >= self.lens.height {
            return None;
        }
        let xy = self.xy[(j as usize) * (self.lens.width as usize) + i as usize];
        xy[0].is_finite().then_some(xy)
    }
}

/// Back-projects every valid depth pixel and gives it the colour the colour camera saw there.
///
/// Output points are in the DEPTH camera frame (metres), in row-major depth-pixel order. Points that fall outside
/// the colour image or in the colour camera's occlusion shadow get no colour and are dropped. When the frame has
/// [`CaptureFrame::instance_labels`], each point's pixel label goes into [`PointCloud::instances`]
/// (see [`crate::capture_frame::instance_of_label`]); otherwise the cloud has no instances.
pub fn depth_to_point_cloud(frame: &CaptureFrame) -> Result<PointCloud, DetectorError> {
    frame.validate()?;
    let table = UnprojectionTable::shared(&frame.depth_lens)?;
    depth_to_point_cloud_with_table(frame, &table)
}

/// [`depth_to_point_cloud`] with a prebuilt table for `frame.depth_lens` (errors when the table is for another lens).
pub fn depth_to_point_cloud_with_table(
    frame: &CaptureFrame,
    table: &UnprojectionTable,
) -> Result<PointCloud, DetectorError> {
    frame.validate()?;
    if table.lens != frame.depth_lens {
        return Err(DetectorError::InvalidLens {
            lens: "depth_lens",
            reason: "the unprojection table was built for a different lens".into(),
        });
    }
    let depth_lens = &frame.depth_lens;
    let color_lens = &frame.color_lens;
    let (cw, ch) = (color_lens.width as i64, color_lens.height as i64);

    // Pass 1: back-project and register each point to its colour pixel.
    let samples: Vec<Option<(usize, RegisteredPoint)>> = frame
        .depth_mm
        .par_iter()
        .zip(table.xy.par_iter())
        .enumerate()
        .map(|(depth_pixel, (&d_mm, &xy))| {
            register_depth_pixel(xy, d_mm, &frame.color_from_depth, color_lens).map(|r| (depth_pixel, r))
        })
        .collect();

    // Pass 2: z-buffer over colour pixels. Each point is splatted over a square of colour pixels about as wide as
    // its depth pixel's footprint in the colour image, so a near surface leaves no gaps through which points behind
    // it would look visible when the colour image is finer than the depth image.
    let footprint_px = color_lens.fx / depth_lens.fx;
    let splat_radius = ((0.5 * footprint_px).ceil() as i64).clamp(1, 4);
    let zbuffer: Vec<AtomicU32> = (0..(cw * ch) as usize).map(|_| AtomicU32::new(f32::INFINITY.to_bits())).collect();
    samples.par_iter().flatten().for_each(|(_, s)| {
        // Positive f32 bit patterns order like the floats, so an integer min is a depth min (and order-free).
        let bits = (s.z_in_color_m as f32).to_bits();
        let (i0, j0) = ((s.color_pixel as i64) % cw, (s.color_pixel as i64) / cw);
        for j in (j0 - splat_radius).max(0)..=(j0 + splat_radius).min(ch - 1) {
            for i in (i0 - splat_radius).max(0)..=(i0 + splat_radius).min(cw - 1) {
                zbuffer[(j * cw + i) as usize].fetch_min(bits, Ordering::Relaxed);
            }
        }
    });

    // Pass 3: keep the points the colour camera sees. The tolerance lets through points of the same surface that
    // share a colour pixel with a slightly nearer one (slanted surfaces, ToF noise of a few mm to ~1 % of range,
    // splatting), while occluders that cast the ~32 mm baseline's shadows sit centimetres in front.
    let mut cloud = PointCloud::with_capacity(samples.len() / 2);
    let mut instances = Vec::new();
    for (depth_pixel, s) in samples.iter().flatten() {
        let nearest_m = f64::from(f32::from_bits(zbuffer[s.color_pixel].load(Ordering::Relaxed)));
        let tolerance_m = ZBUFFER_MIN_TOLERANCE_M.max(ZBUFFER_RELATIVE_TOLERANCE * s.z_in_color_m);
        if s.z_in_color_m <= nearest_m + tolerance_m {
            let c = &frame.color_rgb[3 * s.color_pixel..3 * s.color_pixel + 3];
            cloud.push(s.p_in_depth_m.as_vec3(), [c[0], c[1], c[2]]);
            if let Some(labels) = &frame.instance_labels {
                instances.push(instance_of_label(labels[*depth_pixel]));
            }
        }
    }
    // `push` leaves the optional arrays empty; the labels are attached once, at the end.
    if frame.instance_labels.is_some() {
        cloud = cloud.with_instances(instances)?;
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture_frame::tests::flat_wall_frame;
    use nalgebra::{Isometry3, Translation3};

    #[test]
    fn flat_wall_recovers_depth_and_colour() {
        let frame = flat_wall_frame(40, 30, 1234, [200, 30, 40]);
        let cloud = depth_to_point_cloud(&frame).expect("cloud");
        assert_eq!(cloud.len(), 40 * 30);
        for (p, c) in cloud.positions.iter().zip(&cloud.colors) {
            assert!((p.z - 1.234).abs() < 1e-6);
            assert_eq!(*c, [200, 30, 40]);
        }
        // Row-major order: the first point is the top-left pixel (x < 0, y < 0 in OpenCV's frame).
        assert!(cloud.positions[0].x < 0.0 && cloud.positions[0].y < 0.0);
        assert!(cloud.positions[39].x > 0.0 && cloud.positions[39].y < 0.0);
    }

    #[test]
    fn the_shared_table_is_built_once_per_lens_and_equals_a_fresh_one() {
        let lens = flat_wall_frame(40, 30, 1000, [0, 0, 0]).depth_lens;
        let (a, b) =
            (UnprojectionTable::shared(&lens).expect("table"), UnprojectionTable::shared(&lens).expect("table"));
        assert!(Arc::ptr_eq(&a, &b));
        let fresh = UnprojectionTable::new(&lens).expect("table");
        assert_eq!(
            a.xy.iter().map(|p| p.map(f32::to_bits)).collect::<Vec<_>>(),
            fresh.xy.iter().map(|p| p.map(f32::to_bits)).collect::<Vec<_>>()
        );
        let other = RationalLens { fx: lens.fx * 1.5, ..lens };
        assert!(!Arc::ptr_eq(&a, &UnprojectionTable::shared(&other).expect("table")));
    }

    #[test]
    fn invalid_pixels_and_out_of_image_points_are_dropped() {
        let mut frame = flat_wall_frame(40, 30, 1000, [10, 20, 30]);
        frame.depth_mm[0] = 0;
        frame.depth_mm[5] = 0;
        // Shift the colour camera by half the wall's width: points now off its image get no colour.
        frame.color_from_depth = Isometry3::from_parts(Translation3::new(-0.5, 0.0, 0.0), Default::default());
        let cloud = depth_to_point_cloud(&frame).expect("cloud");
        assert!(!cloud.is_empty() && cloud.len() < 40 * 30 - 2);
        let all = depth_to_point_cloud(&flat_wall_frame(40, 30, 1000, [10, 20, 30])).expect("cloud");
        assert_eq!(all.len(), 40 * 30);
    }

    #[test]
    fn occluded_points_get_no_colour() {
        // A near patch in the middle of the depth image, a far wall elsewhere; the colour camera is offset sideways,
        // so part of the wall next to the patch lies in its shadow.
        let mut frame = flat_wall_frame(60, 60, 2000, [100, 100, 100]);
        for j in 20..40 {
            for i in 20..40 {
                frame.depth_mm[j * 60 + i] = 500;
            }
        }
        frame.color_from_depth = Isometry3::from_parts(Translation3::new(-0.1, 0.0, 0.0), Default::default());
        let cloud = depth_to_point_cloud(&frame).expect("cloud");
        let near = cloud.positions.iter().filter(|p| p.z < 1.0).count();
        assert_eq!(near, 400, "the near patch is fully visible");
        let far = cloud.len() - near;
        // 3200 wall points: ~180 leave the colour image (3 columns), ~180 lie in the 9-pixel-wide shadow.
        assert!((2600..=2870).contains(&far), "wall points kept: {far}");
    }

    #[test]
    fn pixel_labels_become_point_instances() {
        let mut frame = flat_wall_frame(40, 30, 1000, [10, 20, 30]);
        assert!(depth_to_point_cloud(&frame).expect("cloud").instances.is_none());
        let labels: Vec<u32> = (0..40 * 30).map(|i| if i % 7 == 0 { u32::MAX } else { i / 40 }).collect();
        frame.instance_labels = Some(labels.clone());
        frame.depth_mm[3] = 0;
        let cloud = depth_to_point_cloud(&frame).expect("cloud");
        let instances = cloud.instances.as_ref().expect("instances");
        assert_eq!(instances.len(), cloud.len());
        // Row-major order with pixel 3 missing: point k is pixel k, then k + 1 after it.
        let pixel_of = |k: usize| if k < 3 { k } else { k + 1 };
        for (k, &inst) in instances.iter().enumerate() {
            let label = labels[pixel_of(k)];
            assert_eq!(inst, if label == u32::MAX { -1 } else { label as i32 });
        }
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let mut frame = flat_wall_frame(8, 6, 1000, [1, 2, 3]);
        frame.depth_mm.truncate(10);
        assert!(matches!(depth_to_point_cloud(&frame), Err(DetectorError::ImageSizeMismatch { .. })));
    }
}
