//! What the episode is scored by besides the detector: the simulated cut and the stitching error.

pub mod cut;
pub mod stitch_error;
