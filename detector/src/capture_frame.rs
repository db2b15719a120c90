//! One capture as it comes off the robot: depth, colour, both calibrations and the flange pose.

use nalgebra::Isometry3;

use crate::error::DetectorError;
use interchange::RationalLens;

/// One RGB-D capture with its calibration and the arm pose it was taken at.
#[derive(Clone, Debug)]
pub struct CaptureFrame {
    /// DEPTH16 image, row-major `depth_lens.width × depth_lens.height`, millimetres along the optical axis z;
    /// 0 marks an invalid pixel.
    pub depth_mm: Vec<u16>,
    /// Intrinsics and distortion of the depth camera.
    pub depth_lens: RationalLens,
    /// RGB8 colour image, row-major `color_lens.width × color_lens.height × 3`.
    pub color_rgb: Vec<u8>,
    /// Intrinsics and distortion of the colour camera.
    pub color_lens: RationalLens,
    /// Extrinsics: maps points in the depth camera frame to the colour camera frame.
    pub color_from_depth: Isometry3<f64>,
    /// The flange pose in the arm base frame, from the controller's forward kinematics of the measured joints.
    pub base_from_flange: Isometry3<f64>,
    /// Optional per-depth-pixel instance labels, row-major like `depth_mm` ([`NO_INSTANCE_LABEL`] = none).
    ///
    /// Only a simulator has them (its ground truth); a real capture has `None`. The pipeline never looks at
    /// them: back-projection copies each kept pixel's label into [`crate::PointCloud::instances`] and the
    /// filters carry it along, so evaluation can tell which stitched point came from which object.
    pub instance_labels: Option<Vec<u32>>,
}

/// The value of [`CaptureFrame::instance_labels`] for a pixel that belongs to no object.
pub const NO_INSTANCE_LABEL: u32 = u32::MAX;

/// The point-cloud instance of a pixel label: the label as `i32`, or −1 for [`NO_INSTANCE_LABEL`] (and for any
/// label above `i32::MAX`, which no scene uses).
#[inline]
pub fn instance_of_label(label: u32) -> i32 {
    i32::try_from(label).unwrap_or(-1)
}

impl CaptureFrame {
    /// Checks that both lenses are valid, the images (and labels, when present) have the sizes the lenses say,
    /// and the transforms are finite.
    pub fn validate(&self) -> Result<(), DetectorError> {
        crate::error::check_lens(&self.depth_lens, "depth_lens")?;
        crate::error::check_lens(&self.color_lens, "color_lens")?;
        check_size("depth_mm", self.depth_mm.len(), &self.depth_lens, 1)?;
        check_size("color_rgb", self.color_rgb.len(), &self.color_lens, 3)?;
        if let Some(labels) = &self.instance_labels {
            check_size("instance_labels", labels.len(), &self.depth_lens, 1)?;
        }
        check_finite("color_from_depth", &self.color_from_depth)?;
        check_finite("base_from_flange", &self.base_from_flange)
    }
}

fn check_size(image: &'static str, found: usize, lens: &RationalLens, channels: usize) -> Result<(), DetectorError> {
    let expected = (lens.width as usize) * (lens.height as usize) * channels;
    if found == expected {
        Ok(())
    } else {
        Err(DetectorError::ImageSizeMismatch {
            image,
            expected,
            found,
            width: lens.width,
            height: lens.height,
            channels,
        })
    }
}

/// Errors when a transform holds a NaN or infinity (a rotation quaternion far from unit counts as non-finite too).
pub(crate) fn check_finite(name: &'static str, a_from_b: &Isometry3<f64>) -> Result<(), DetectorError> {
    let q = a_from_b.rotation.coords;
    let t = a_from_b.translation.vector;
    let finite = q.iter().chain(t.iter()).all(|c| c.is_finite());
    if finite && (q.norm() - 1.0).abs() < 1e-6 {
        Ok(())
    } else {
        Err(DetectorError::NonFiniteTransform { name })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small synthetic frame: a wall at `depth_mm` in front of a distortion-free camera, colour `rgb`
    /// everywhere, identical colour and depth cameras.
    pub(crate) fn flat_wall_frame(width: u32, height: u32, depth_mm: u16, rgb: [u8; 3]) -> CaptureFrame {
        let f = f64::from(width);
        let lens = RationalLens::pinhole(
            width,
            height,
            f,
            f,
            f64::from(width - 1) / 2.0,
            f64::from(height - 1) / 2.0,
            f64::INFINITY,
        );
        let n = (width * height) as usize;
        CaptureFrame {
            depth_mm: vec![depth_mm; n],
            depth_lens: lens,
            color_rgb: rgb.iter().copied().cycle().take(3 * n).collect(),
            color_lens: lens,
            color_from_depth: Isometry3::identity(),
            base_from_flange: Isometry3::identity(),
            instance_labels: None,
        }
    }

    /// The labels' whole path through the pipeline (back-projection, colour filter, outlier removal, stitching,
    /// voxels): here, beside the field they start from.
    #[test]
    fn instance_labels_survive_the_pipeline() {
        use crate::pipeline::{filter_view, run_pipeline, PipelineConfig};
        use crate::stitch::stitch;
        use crate::unproject::depth_to_point_cloud;
        let (w, h) = (64u32, 48u32);
        // Left half of the image is instance 5, right half 9, the top row nothing.
        let labels: Vec<u32> = (0..w * h)
            .map(|k| match (k % w, k / w) {
                (_, 0) => NO_INSTANCE_LABEL,
                (i, _) if i < w / 2 => 5,
                _ => 9,
            })
            .collect();
        let mut red = flat_wall_frame(w, h, 1000, [200, 40, 50]);
        red.instance_labels = Some(labels.clone());
        // A view the colour filter empties entirely, between two that keep points.
        let mut green = flat_wall_frame(w, h, 1000, [40, 200, 50]);
        green.instance_labels = Some(labels);
        let config = PipelineConfig::default();
        let views: Vec<(crate::PointCloud, Isometry3<f64>)> = [&red, &green, &red]
            .iter()
            .map(|f| {
                let cloud = depth_to_point_cloud(f).expect("cloud");
                (filter_view(&cloud, &config).expect("filters"), Isometry3::identity())
            })
            .collect();
        assert!(views[1].0.is_empty() && !views[0].0.is_empty());
        let stitched = stitch(&views);
        let instances = stitched.instances.as_ref().expect("labels kept through the stitch");
        assert_eq!(instances.len(), stitched.len());
        for (p, &inst) in stitched.positions.iter().zip(instances) {
            // Image columns run with depth-frame x; the top row (y < 0) had no label.
            let expected = if p.y < -23.0 / 64.0 {
                -1
            } else if p.x < 0.0 {
                5
            } else {
                9
            };
            assert_eq!(inst, expected, "point {p}");
        }
        let out = run_pipeline(&[red.clone(), green, red], &Isometry3::identity(), &config).expect("pipeline");
        let voxel_instances = out.cloud_in_base.instances.as_ref().expect("labels kept through the voxels");
        assert_eq!(voxel_instances.len(), out.cloud_in_base.len());
        assert!(voxel_instances.iter().all(|i| [-1, 5, 9].contains(i)));
        assert!(voxel_instances.contains(&5) && voxel_instances.contains(&9));
    }

    #[test]
    fn validate_catches_size_mismatch() {
        let mut frame = flat_wall_frame(8, 6, 1000, [200, 30, 40]);
        assert!(frame.validate().is_ok());
        frame.color_rgb.pop();
        assert!(matches!(frame.validate(), Err(DetectorError::ImageSizeMismatch { image: "color_rgb", .. })));
        let mut frame = flat_wall_frame(8, 6, 1000, [200, 30, 40]);
        frame.depth_mm.push(0);
        assert!(matches!(frame.validate(), Err(DetectorError::ImageSizeMismatch { image: "depth_mm", .. })));
        let mut frame = flat_wall_frame(8, 6, 1000, [200, 30, 40]);
        frame.instance_labels = Some(vec![7; 8 * 6 - 1]);
        assert!(matches!(frame.validate(), Err(DetectorError::ImageSizeMismatch { image: "instance_labels", .. })));
        frame.instance_labels = Some(vec![7; 8 * 6]);
        assert!(frame.validate().is_ok());
        let mut frame = flat_wall_frame(8, 6, 1000, [200, 30, 40]);
        frame.base_from_flange.translation.vector.x = f64::NAN;
        assert!(matches!(frame.validate(), Err(DetectorError::NonFiniteTransform { .. })));
    }
}
