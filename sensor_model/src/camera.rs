//! A depth camera (with its colour camera) posed in the arm base frame: a [`DeviceCalibration`] and its
//! `base_from_depth` pose.

use glam::Vec3;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::device::DeviceCalibration;
use crate::mask::IlluminationMask;

/// A depth camera (with its colour camera) posed in the arm base frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedCamera {
    /// The device's calibration.
    pub device: DeviceCalibration,
    /// Pose of the depth camera: maps points in `depth` to `base`, metres.
    pub base_from_depth: Isometry3<f64>,
}

impl PosedCamera {
    /// A posed camera.
    pub fn new(calibration: DeviceCalibration, base_from_depth: Isometry3<f64>) -> Self {
        Self { device: calibration, base_from_depth }
    }

    /// A camera at `eye_in_base` looking at `target_in_base`, with image "up" (−y) as close as possible to
    /// `up_in_base`. `None` when the eye and target coincide or the view direction is parallel to `up`.
    pub fn looking_at(
        calibration: DeviceCalibration,
        eye_in_base: [f64; 3],
        target_in_base: [f64; 3],
        up_in_base: [f64; 3],
    ) -> Option<Self> {
        let eye = Vector3::from(eye_in_base);
        let z = (Vector3::from(target_in_base) - eye).try_normalize(1e-12)?;
        let up = Vector3::from(up_in_base);
        // OpenCV frame, right-handed: x (right) = y × z with y ≈ −up, i.e. x = z × up; then y = z × x.
        let x = z.cross(&up).try_normalize(1e-12)?;
        let y = z.cross(&x);
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
        let base_from_depth =
            Isometry3::from_parts(Translation3::from(eye), UnitQuaternion::from_rotation_matrix(&rot));
        Some(Self { device: calibration, base_from_depth })
    }

    /// `base_from_color = base_from_depth · depth_from_color`.
    pub fn base_from_color(&self) -> Isometry3<f64> {
        self.base_from_depth * self.device.depth_from_color()
    }

    /// The illumination mask of this camera's depth mode and image size.
    pub fn illumination_mask(&self) -> IlluminationMask {
        IlluminationMask::for_lens(self.device.depth_mode, &self.device.depth_lens)
    }

    /// Where a point in `base` lands in the depth image: `(u, v, z_m)`, or `None` behind the camera or
    /// outside the lens model's valid radius. The pixel may be outside the image.
    pub fn project_from_base(&self, p_in_base: [f64; 3]) -> Option<([f64; 2], f64)> {
        let p_in_depth = self.base_from_depth.inverse_transform_point(&Point3::from(p_in_base));
        let uv = self.device.depth_lens.project([p_in_depth.x, p_in_depth.y, p_in_depth.z])?;
        Some((uv, p_in_depth.z))
    }
}

impl scenes::Viewpoint for PosedCamera {
    /// The depth camera's focal point in `base`.
    fn origin_in_base(&self) -> Vec3 {
        let t = self.base_from_depth.translation.vector;
        Vec3::new(t.x as f32, t.y as f32, t.z as f32)
    }

    /// True when `p_in_base` projects (through the rational lens) inside the depth image and its illumination
    /// mask, and its depth **z along the optical axis** lies in `[min_range_m, max_range_m]`.
    ///
    /// The range is tested on z, not along the ray, because the Azure Kinect's operating range is specified
    /// for the depth value it reports, which is z (DEPTH16).
    fn sees(&self, p_in_base: Vec3) -> bool {
        let p = [f64::from(p_in_base.x), f64::from(p_in_base.y), f64::from(p_in_base.z)];
        let Some((uv, z)) = self.project_from_base(p) else {
            return false;
        };
        let cal = &self.device;
        z >= cal.min_range_m
            && z <= cal.max_range_m
            && cal.depth_lens.contains_pixel(uv)
            && self.illumination_mask().contains(uv[0], uv[1])
    }

    fn image_size_px(&self) -> [u32; 2] {
        [self.device.depth_lens.width, self.device.depth_lens.height]
    }

    fn project_px(&self, p_in_base: Vec3) -> Option<[f32; 2]> {
        let p = [f64::from(p_in_base.x), f64::from(p_in_base.y), f64::from(p_in_base.z)];
        self.project_from_base(p).map(|(uv, _)| [uv[0] as f32, uv[1] as f32])
    }

    fn pixel_ray_in_base(&self, u: f32, v: f32) -> Option<Vec3> {
        let [x, y] = self.device.depth_lens.unproject(f64::from(u), f64::from(v))?;
        let d = self.base_from_depth.rotation * Vector3::new(x, y, 1.0).normalize();
        Some(Vec3::new(d.x as f32, d.y as f32, d.z as f32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color_resolution::ColorResolution;
    use crate::reference::*;
    use interchange::RationalLens;
    use scenes::Viewpoint;

    #[test]
    fn viewpoint_pixel_rays_and_projection_agree() {
        let cam =
            PosedCamera::looking_at(DeviceCalibration::reference(), [0.0, 0.0, 0.5], [1.0, 0.0, 0.5], [0.0, 0.0, 1.0])
                .expect("pose");
        assert_eq!(cam.image_size_px(), [640, 576]);
        for (u, v) in [(320.0f32, 288.0f32), (10.0, 20.0), (600.0, 500.0)] {
            let d = cam.pixel_ray_in_base(u, v).expect("ray");
            assert!((d.length() - 1.0).abs() < 1e-5);
            let p = cam.origin_in_base() + d * 1.3;
            let [pu, pv] = cam.project_px(p).expect("projects");
            assert!((pu - u).abs() < 1e-2 && (pv - v).abs() < 1e-2, "({u}, {v}) → ({pu}, {pv})");
        }
    }

    #[test]
    fn nfov_unbinned_intrinsics_match_real_devices() {
        let lens = DeviceCalibration::reference().depth_lens;
        assert_eq!((lens.width, lens.height), (640, 576));
        assert!((lens.fx - 504.5).abs() < 0.5 && (lens.fy - 504.5).abs() < 0.5);
        assert!((321.0..=333.0).contains(&lens.cx), "cx {}", lens.cx);
        assert!((326.0..=349.0).contains(&lens.cy), "cy {}", lens.cy);
        let color = DeviceCalibration::reference().color_lens;
        assert_eq!((color.width, color.height), (1280, 720));
        assert!((color.fx - 607.0).abs() < 1.0 && (color.cx - 637.0).abs() < 1.0 && (color.cy - 368.0).abs() < 1.0);
    }

    #[test]
    fn lens_round_trip_over_whole_image_below_1e_6_px() {
        let cal = DeviceCalibration::reference();
        for lens in [cal.depth_lens, cal.color_lens] {
            let mut worst = 0.0f64;
            for j in 0..lens.height {
                for i in 0..lens.width {
                    let (u, v) = (f64::from(i), f64::from(j));
                    let xy = lens.unproject(u, v).unwrap_or_else(|| panic!("unproject ({u}, {v}) failed"));
                    let uv = lens.project([xy[0], xy[1], 1.0]).expect("projects back");
                    worst = worst.max((uv[0] - u).abs()).max((uv[1] - v).abs());
                }
            }
            assert!(worst < 1e-6, "worst round-trip error {worst} px for {}×{}", lens.width, lens.height);
        }
    }

    #[test]
    fn nfov_field_of_view_needs_the_rational_distortion() {
        let lens = DeviceCalibration::reference().depth_lens;
        let [h, v] = lens.field_of_view_rad().expect("fov").map(f64::to_degrees);
        assert!((h - 75.0).abs() < 2.5, "horizontal FOV {h}°");
        assert!((v - 65.0).abs() < 2.5, "vertical FOV {v}°");
        let pinhole = RationalLens { k: [0.0; 6], p1: 0.0, p2: 0.0, ..lens };
        let [hp, vp] = pinhole.field_of_view_rad().expect("fov").map(f64::to_degrees);
        println!("FOV rational {h:.2}° × {v:.2}°, pinhole {hp:.2}° × {vp:.2}°");
        assert!((hp - 64.8).abs() < 0.5, "pinhole horizontal FOV {hp}°");
        assert!((vp - 59.5).abs() < 0.8, "pinhole vertical FOV {vp}°");
    }

    #[test]
    fn color_from_depth_tilts_depth_axis_down_in_color_frame() {
        let cal = DeviceCalibration::reference();
        let axis = cal.color_from_depth.rotation * Vector3::z();
        assert!(axis.y > 0.09 && axis.y < 0.11, "depth axis in colour frame {axis:?}");
        let t = cal.color_from_depth.translation.vector;
        assert!((t.norm() - 0.0323).abs() < 0.001);
        let id = cal.color_from_depth * cal.depth_from_color();
        assert!(id.translation.vector.norm() < 1e-12 && id.rotation.angle() < 1e-12);
    }

    #[test]
    fn sdk_blob_order_swaps_p1_and_p2() {
        let mut params = [0.0; 14];
        params[12] = 2.0;
        params[13] = 1.0;
        let n = NormalisedIntrinsics::from_sdk_parameters(&params, 1.74);
        assert_eq!((n.p1, n.p2), (1.0, 2.0));
    }

    #[test]
    fn every_mode_has_a_consistent_lens() {
        for mode in DepthMode::ALL {
            let cal = DeviceCalibration::reference_for_mode(mode);
            cal.validate().expect("valid");
            assert_eq!([cal.depth_lens.width, cal.depth_lens.height], mode.resolution_px());
            assert_eq!(DepthMode::from_name(mode.name()), Some(mode));
            let centre = cal.depth_lens.unproject(cal.depth_lens.cx, cal.depth_lens.cy).expect("centre");
            assert!(centre[0].abs() < 1e-3 && centre[1].abs() < 1e-3);
        }
    }

    #[test]
    fn passive_ir_has_the_wide_lens_no_range_and_sees_nothing() {
        let cal = DeviceCalibration::reference_for_mode(DepthMode::PassiveIr);
        cal.validate().expect("valid");
        assert_eq!(cal.depth_lens, DeviceCalibration::reference_for_mode(DepthMode::WfovUnbinned).depth_lens);
        assert_eq!((cal.min_range_m, cal.max_range_m), (0.0, 0.0));
        assert!(!DepthMode::PassiveIr.has_depth() && DepthMode::ALL.iter().all(|m| m.has_depth()));
        assert_eq!(DepthMode::from_name("passive-ir"), Some(DepthMode::PassiveIr));
        for mode in DepthMode::ALL_WITH_PASSIVE_IR {
            assert!(DepthMode::NAMES.contains(mode.name()));
        }
        let cam =
            PosedCamera::looking_at(cal.clone(), [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]).expect("pose");
        assert!(!cam.sees(Vec3::new(1.0, 0.0, 1.0)), "no depth, so no depth point is seen");
        let bad = DeviceCalibration { max_range_m: 2.0, ..cal };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn every_color_resolution_has_a_consistent_lens() {
        let cal = DeviceCalibration::reference();
        assert_eq!(cal.color_resolution, ColorResolution::R720p);
        assert_eq!(ColorResolution::R720p.calibration_size_px(), COLOR_720P_CALIBRATION_SIZE_PX);
        assert_eq!(ColorResolution::R720p.crop_px(), COLOR_720P_CROP_PX);
        assert_eq!(ColorResolution::R720p.resolution_px(), COLOR_720P_SIZE_PX);
        for r in ColorResolution::ALL {
            let c = cal.clone().with_color_resolution(r);
            c.validate().expect("valid");
            let lens = c.color_lens;
            assert_eq!([lens.width, lens.height], r.resolution_px(), "{}", r.name());
            assert_eq!(c.color_resolution, r);
            // Principal point inside the image, near its centre; focal length scales with the width.
            let (w, h) = (f64::from(lens.width), f64::from(lens.height));
            assert!(lens.cx > 0.45 * w && lens.cx < 0.55 * w && lens.cy > 0.45 * h && lens.cy < 0.55 * h, "{lens:?}");
            assert!((lens.fx / w - 607.0 / 1280.0).abs() < 1e-9, "{}: fx {}", r.name(), lens.fx);
            // The same camera: the centre of the image looks along the same ray at every resolution.
            let xy = lens.unproject(lens.cx, lens.cy).expect("centre");
            assert!(xy[0].abs() < 1e-6 && xy[1].abs() < 1e-6);
            let [hfov, vfov] = lens.field_of_view_rad().expect("fov").map(f64::to_degrees);
            let four_by_three = r.is_four_by_three();
            assert!((hfov - 90.0).abs() < 4.0, "{}: {hfov}°", r.name());
            // 16:9 is a vertical crop of 4:3: the same width of view, less height.
            assert!(if four_by_three { vfov > 70.0 } else { (vfov - 59.0).abs() < 4.0 }, "{}: {vfov}°", r.name());
        }
    }

    #[test]
    fn reference_1080p_intrinsics_match_real_devices() {
        let lens = DeviceCalibration::reference().with_color_resolution(ColorResolution::R1080p).color_lens;
        assert_eq!((lens.width, lens.height), (1920, 1080));
        assert!((904.0..=918.0).contains(&lens.fx) && (904.0..=918.0).contains(&lens.fy), "{lens:?}");
        assert!((953.0..=959.0).contains(&lens.cx), "cx {}", lens.cx);
        assert!((543.0..=555.0).contains(&lens.cy), "cy {}", lens.cy);
        // Derived directly from the normalised calibration too, not only through the 720p lens.
        let r = ColorResolution::R1080p;
        let direct = REFERENCE_COLOR_INTRINSICS.to_lens(r.calibration_size_px(), r.crop_px(), r.resolution_px());
        assert!((direct.cx - lens.cx).abs() < 1e-9 && (direct.cy - lens.cy).abs() < 1e-9);
        assert!((direct.fx - lens.fx).abs() < 1e-9);
    }

    fn camera_at_origin_looking_along_x() -> PosedCamera {
        PosedCamera::looking_at(DeviceCalibration::reference(), [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0])
            .expect("valid pose")
    }

    #[test]
    fn looking_at_builds_an_opencv_frame() {
        let cam = camera_at_origin_looking_along_x();
        let r = cam.base_from_depth.rotation;
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12, "z forward");
        assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-12, "y down");
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12, "x right");
    }

    #[test]
    fn sees_is_false_behind_outside_and_beyond_range() {
        let cam = camera_at_origin_looking_along_x();
        assert!(cam.sees(Vec3::new(2.0, 0.0, 1.0)), "straight ahead at 2 m");
        assert!(!cam.sees(Vec3::new(-2.0, 0.0, 1.0)), "behind");
        assert!(!cam.sees(Vec3::new(2.0, 3.0, 1.0)), "outside the image (56° to the side)");
        assert!(!cam.sees(Vec3::new(5.0, 0.0, 1.0)), "beyond 3.86 m");
        assert!(!cam.sees(Vec3::new(0.3, 0.0, 1.0)), "nearer than 0.5 m");
        // Pixel (40, 40) is inside the image but in the mask's cut-off top-left corner; (5, 300) is inside both.
        let at_pixel = |u: f64, v: f64| {
            let xy = cam.device.depth_lens.unproject(u, v).expect("unprojects");
            let p = cam.base_from_depth * Point3::new(2.0 * xy[0], 2.0 * xy[1], 2.0);
            Vec3::new(p.x as f32, p.y as f32, p.z as f32)
        };
        assert!(!cam.sees(at_pixel(40.0, 40.0)), "cut-off corner");
        assert!(cam.sees(at_pixel(5.0, 300.0)), "left edge of the middle rows");
        assert!((cam.origin_in_base() - Vec3::new(0.0, 0.0, 1.0)).length() < 1e-6);
    }
}
