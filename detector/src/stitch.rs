//! Stitching the views into the arm base frame, the paper's eqs. (4)–(7).

use nalgebra::Isometry3;

use crate::capture_frame::CaptureFrame;
use crate::point_cloud::PointCloud;

/// The depth camera's pose in the base frame for one capture, eqs. (5)–(6):
/// `base_from_depth_k = base_from_flange_k · flange_from_depth`, where `flange_from_depth` is the hand-eye
/// estimate X̂ and `base_from_flange_k` the controller's forward kinematics of the measured joints.
pub fn base_from_depth(frame: &CaptureFrame, flange_from_depth: &Isometry3<f64>) -> Isometry3<f64> {
    frame.base_from_flange * flange_from_depth
}

/// Maps each cloud from its depth frame into the base frame with its `base_from_depth` and returns the union,
/// eq. (7), views in the order given.
pub fn stitch(clouds_in_depth: &[(PointCloud, Isometry3<f64>)]) -> PointCloud {
    let mut cloud_in_base = PointCloud::with_capacity(clouds_in_depth.iter().map(|(c, _)| c.len()).sum());
    for (cloud_in_depth, base_from_depth) in clouds_in_depth {
        cloud_in_base.append(&cloud_in_depth.transform(base_from_depth));
    }
    cloud_in_base
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture_frame::tests::flat_wall_frame;
    use glam::Vec3;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn stitch_with_known_transforms() {
        let mut frame = flat_wall_frame(4, 4, 1000, [1, 2, 3]);
        frame.base_from_flange = Isometry3::from_parts(
            Translation3::new(1.0, 0.0, 0.5),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let flange_from_depth = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.1), UnitQuaternion::identity());
        let base_from_depth_0 = base_from_depth(&frame, &flange_from_depth);
        // A point 1 m in front of the camera: (0,0,1) → flange (0,0,1.1) → base (1,0,1.6).
        let p = base_from_depth_0 * nalgebra::Point3::new(0.0, 0.0, 1.0);
        assert!((p - nalgebra::Point3::new(1.0, 0.0, 1.6)).norm() < 1e-12);

        let mut a = PointCloud::new();
        a.push(Vec3::new(1.0, 0.0, 0.0), [10, 0, 0]);
        let mut b = PointCloud::new();
        b.push(Vec3::new(0.0, 0.0, 1.0), [0, 10, 0]);
        b.push(Vec3::new(1.0, 0.0, 1.0), [0, 0, 10]);
        let stitched = stitch(&[(a, Isometry3::identity()), (b, base_from_depth_0)]);
        assert_eq!(stitched.len(), 3);
        assert_eq!(stitched.positions[0], Vec3::new(1.0, 0.0, 0.0));
        assert!((stitched.positions[1] - Vec3::new(1.0, 0.0, 1.6)).length() < 1e-6);
        // x of the depth frame maps to +y of the base after the 90° turn about z.
        assert!((stitched.positions[2] - Vec3::new(1.0, 1.0, 1.6)).length() < 1e-6);
        assert_eq!(stitched.colors, vec![[10, 0, 0], [0, 10, 0], [0, 0, 10]]);
        assert!(stitch(&[]).is_empty());
    }
}
