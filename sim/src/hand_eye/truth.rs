//! Hand-eye transform of the Azure Kinect on the AUBO i5 flange: the true `flange_from_depth` (X) and
//! the error measures of an estimate X̂.
//!
//! The true X stays inside the simulator; the pipeline only ever sees the X̂ that the simulated
//! calibration ([`crate::hand_eye`], the paper's eq. 1) estimates from rendered checkerboard views.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Depth-camera offset from the flange axis, m (the Azure Kinect's depth camera sits off the
/// centre of its housing, and the bracket holds the housing beside the flange axis).
pub const NOMINAL_DEPTH_OFF_AXIS_M: f64 = 0.05;

/// Depth-camera optical centre in front of the flange face, along the flange z axis, m.
pub const NOMINAL_DEPTH_STANDOFF_FROM_FLANGE_M: f64 = 0.07;

/// The true hand-eye transform X = `flange_from_depth` of the simulated Azure Kinect mount.
///
/// The depth camera's optical axis (+z_depth) is parallel to the flange z axis (out of the flange
/// face), and the camera is rolled +90° about it: x_depth = +y_flange, y_depth = −x_flange. The
/// roll puts an upright camera at q6 ≈ ±π/2 on the AUBO i5, so both wrist configurations stay
/// inside the ±3.05 rad limit of joint 6 (an unrolled mount needs q6 ≈ 0 or π, and π is out of
/// range). Its optical centre is [`NOMINAL_DEPTH_STANDOFF_FROM_FLANGE_M`] = 0.07 m in front of the
/// flange face and [`NOMINAL_DEPTH_OFF_AXIS_M`] = 0.05 m off the flange axis along +x_flange =
/// −y_depth, i.e. above the flange axis when the image is upright. These are plausible bracket
/// dimensions, not measured ones.
#[must_use]
pub fn nominal_flange_from_depth() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(NOMINAL_DEPTH_OFF_AXIS_M, 0.0, NOMINAL_DEPTH_STANDOFF_FROM_FLANGE_M),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    )
}

/// Angle of the relative rotation between two poses' orientations, rad (in [0, π]).
#[must_use]
pub fn rotation_error_rad(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

/// Distance between two poses' origins, m.
#[must_use]
pub fn translation_error_m(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_mount_looks_along_flange_z() {
        let x = nominal_flange_from_depth();
        let z_depth_in_flange = x.rotation * Vector3::z();
        assert!((z_depth_in_flange - Vector3::z()).norm() < 1e-15);
        let t = x.translation.vector;
        assert!((t.z - 0.07).abs() < 1e-15);
        assert!((Vector3::new(t.x, t.y, 0.0).norm() - 0.05).abs() < 1e-15);
    }
}
