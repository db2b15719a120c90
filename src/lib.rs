//! lychee-sim: scenario loading, the evaluation loop, scoring, reports and scene export.
//!
//! The stages live in their own crates — `scenes` (procedural trees, ground truth, occlusion),
//! `sensor_model` (Azure Kinect DK), `sim` (arm, hand-eye, episodes) and `detector` (the real-robot
//! perception stack, which depends on none of the others). This crate wires them together.

pub mod bench;
pub mod detect_cmd;
pub mod detectors;
pub mod evaluate;
pub mod external_detector;
pub mod generate;
pub mod metrics;
pub mod organ_labels;
pub mod progress;
pub mod provenance;
pub mod render_cmd;
pub mod report;
pub mod rerun_recording;
pub mod runner;
pub mod scenario;
pub mod scene_export;
pub mod scene_stats;
pub mod train;

/// The crate version (`lychee-sim --version`, the Python package's `__version__`).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// An error and its causes on one line, as the CLI prints them: `what: why: why of why`.
#[must_use]
pub fn error_line(e: &anyhow::Error) -> String {
    e.chain().map(ToString::to_string).collect::<Vec<_>>().join(": ")
}
