//! The simulated robot: AUBO i5 kinematics, capture poses, hand-eye calibration error, joint encoder
//! noise, and capture episodes that render a scene through `sensor_model` from the three arm poses.

pub mod episode;
pub mod error;
pub mod hand_eye;
pub mod judge;
pub mod planning;
pub mod robot;
pub mod world;

pub use error::SimError;
