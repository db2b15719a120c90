//! The errors of the simulated calibration.

use std::path::PathBuf;

/// Errors of the calibration.
#[derive(Debug, thiserror::Error)]
pub enum HandEyeError {
    /// A setting is out of range.
    #[error("calibration: invalid `{field}`: {reason}")]
    InvalidConfig {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Too few views survived planning and detection.
    #[error("calibration: {usable} usable views, at least {required} are needed")]
    TooFewViews {
        /// Views with a detected board.
        usable: usize,
        /// Views needed.
        required: usize,
    },
    /// A view lists another number of corners than the board has.
    #[error("calibration: view {view} has {found} corners, the board has {expected}")]
    PointCount {
        /// View index.
        view: usize,
        /// Corners given.
        found: usize,
        /// Corners of the board.
        expected: usize,
    },
    /// A numerical step failed (degenerate views or motions).
    #[error("calibration: degenerate input at the {stage} step")]
    Degenerate {
        /// Which step.
        stage: &'static str,
    },
    /// The report could not be written or read.
    #[error("calibration report `{path}`: {reason}")]
    Report {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// Rendering a board view failed.
    #[error(transparent)]
    Sensor(#[from] sensor_model::SensorError),
}
