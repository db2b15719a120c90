//! One joint of a serial arm in the modified (Craig) Denavit–Hartenberg convention: the parameters `arm`
//! computes with and `urdf` converts a chain into.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// One joint in the modified (Craig) Denavit–Hartenberg convention:
/// `prev_from_this = RotX(alpha_prev_rad) · TransX(a_prev_m) · RotZ(q + theta_offset_rad) · TransZ(d_m)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DhJoint {
    /// Joint name (from the URDF, snake case).
    pub name: String,
    /// α_{i−1}: twist about the previous x axis, rad.
    pub alpha_prev_rad: f64,
    /// a_{i−1}: link length along the previous x axis, m.
    pub a_prev_m: f64,
    /// d_i: offset along this joint's z axis, m.
    pub d_m: f64,
    /// θ offset added to the joint angle, rad (the joint reads 0 where θ_i = offset).
    pub theta_offset_rad: f64,
}

impl DhJoint {
    /// The transform `prev_from_this` of this joint at joint angle `q_rad`.
    #[must_use]
    pub fn prev_from_this(&self, q_rad: f64) -> Isometry3<f64> {
        // RotX and TransX commute, as do RotZ and TransZ: each pair is one isometry.
        let rot_x_trans_x = Isometry3::from_parts(
            Translation3::new(self.a_prev_m, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha_prev_rad),
        );
        let rot_z_trans_z = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.d_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q_rad + self.theta_offset_rad),
        );
        rot_x_trans_x * rot_z_trans_z
    }
}
