//! Ray casting against a scene mesh.
//!
//! Two acceleration structures give the same first hits: [`BvhRaycaster`] (an obvhs PLOC BVH2 with our own
//! packet traversal) and [`SceneRaycaster`] (parry3d's BVH, the reference). Both test triangles with
//! the one routine of [`triangle`], whose arithmetic is parry's, operation for operation, so a label and a
//! rendered pixel agree on what was hit whichever structure found it.

pub mod bvh;
mod packet;
#[cfg(target_arch = "x86_64")]
mod packet_avx2;
pub mod parry_bvh;
pub mod triangle;

use glam::Vec3;

pub use bvh::BvhRaycaster;
pub use parry_bvh::SceneRaycaster;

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
