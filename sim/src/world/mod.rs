//! The world the arm works in: the clusters' sway and the wind that drives it.

pub mod physics;
pub mod wind;
