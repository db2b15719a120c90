//! The simulator's error type.

use thiserror::Error;

use crate::hand_eye::HandEyeError;
use crate::planning::capture_poses::CapturePlanError;

/// What can go wrong in an episode.
#[derive(Debug, Error)]
pub enum SimError {
    /// The capture poses could not be planned.
    #[error(transparent)]
    CapturePlan(#[from] CapturePlanError),
    /// Rendering failed.
    #[error(transparent)]
    Sensor(#[from] sensor_model::SensorError),
    /// The simulated hand-eye calibration failed.
    #[error(transparent)]
    Calibration(#[from] HandEyeError),
    /// A setting is impossible.
    #[error("invalid `{field}`: {reason}")]
    InvalidConfig {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}
