//! What a cast finds.

use glam::Vec3;

/// A ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Distance from the ray origin along the unit direction, metres.
    pub distance_m: f32,
    /// Index of the triangle hit in the [`crate::SceneMesh`].
    pub triangle: u32,
    /// Unit geometric normal of that triangle, facing the ray origin.
    pub normal: Vec3,
}
