//! The arm: its DH kinematics, the URDF it is checked against and its XML reader, collision geometry and joint encoders.

pub mod arm;
pub mod collision;
pub mod dh;
pub mod encoder;
pub mod urdf;
pub mod xml;
