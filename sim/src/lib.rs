//! The simulated robot: AUBO i5 kinematics, capture poses, hand-eye calibration error, joint encoder
//! noise, and capture episodes that render a scene through `sensor_model` from the three arm poses.

pub mod arm;
pub mod capture_poses;
pub mod collision;
pub mod cut;
pub mod dh;
pub mod encoder;
pub mod episode;
pub mod error;
pub mod hand_eye;
pub mod physics;
pub mod planning;
pub mod stitch_error;
pub mod timing;
pub mod urdf;
pub mod wind;

pub use error::SimError;
