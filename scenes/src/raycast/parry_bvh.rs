//! parry3d's BVH over the scene triangles: the reference ray caster (the former default of the renderers and of
//! the occlusion and box measurements, kept as the oracle the [`super::bvh`] caster is tested against, and as
//! the renderers' `parry` backend).

use glam::Vec3;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;

use super::hit::RayHit;
use crate::error::SceneError;
use crate::mesh::SceneMesh;

/// An acceleration structure over a [`SceneMesh`]'s triangles (all of them, or a chosen subset).
pub struct SceneRaycaster {
    /// `None` for an empty subset: every cast misses.
    trimesh: Option<TriMesh>,
    /// Mesh face index of each BVH triangle, for a subset; `None` when the BVH holds every face in order.
    faces: Option<Vec<u32>>,
}

impl SceneRaycaster {
    /// Builds the BVH. Fails on a mesh without triangles.
    pub fn new(mesh: &SceneMesh) -> Result<Self, SceneError> {
        if mesh.triangles.is_empty() {
            return Err(SceneError::EmptyMesh);
        }
        let trimesh = TriMesh::new(mesh.vertices.clone(), mesh.triangles.clone())
            .map_err(|e| SceneError::Mesh { reason: format!("{e:?}") })?;
        Ok(Self { trimesh: Some(trimesh), faces: None })
    }

    /// Builds the BVH over the faces `keep(face)` selects only; hits still name mesh face indices. A ray
    /// that could meet a left-out face gets a wrong answer, so the caller must keep every face its rays can
    /// reach (occlusion measurement keeps the faces near its view rays, [`crate::occlusion::OcclusionRays`]).
    /// The BVH build dominates scene generation; a subset of a few thousand faces builds in a fraction of the
    /// time. An empty subset is allowed: every cast misses.
    pub fn over_faces(mesh: &SceneMesh, keep: impl Fn(usize) -> bool) -> Result<Self, SceneError> {
        let faces: Vec<u32> = (0..mesh.triangles.len()).filter(|&f| keep(f)).map(|f| f as u32).collect();
        if faces.is_empty() {
            return Ok(Self { trimesh: None, faces: Some(faces) });
        }
        // Compact the vertices: the triangle test only sees their values, which are copied exactly.
        let mut remap = vec![u32::MAX; mesh.vertices.len()];
        let mut vertices = Vec::new();
        let triangles: Vec<[u32; 3]> = faces
            .iter()
            .map(|&f| {
                mesh.triangles[f as usize].map(|v| {
                    let r = &mut remap[v as usize];
                    if *r == u32::MAX {
                        *r = vertices.len() as u32;
                        vertices.push(mesh.vertices[v as usize]);
                    }
                    *r
                })
            })
            .collect();
        let trimesh = TriMesh::new(vertices, triangles).map_err(|e| SceneError::Mesh { reason: format!("{e:?}") })?;
        Ok(Self { trimesh: Some(trimesh), faces: Some(faces) })
    }

    /// Number of triangles in the BVH.
    pub fn num_triangles(&self) -> usize {
        self.trimesh.as_ref().map_or(0, |t| t.indices().len())
    }

    /// First hit along `origin + t·dir_unit` for `0 ≤ t ≤ max_distance_m` (no back-face culling).
    pub fn cast(&self, origin: Vec3, dir_unit: Vec3, max_distance_m: f32) -> Option<RayHit> {
        let ray = Ray::new(origin, dir_unit);
        // `solid = false`: a camera inside a leaf's hull still sees the leaf's surface.
        let hit = self.trimesh.as_ref()?.cast_local_ray_and_get_normal(&ray, max_distance_m, false)?;
        let triangle = match &self.faces {
            Some(faces) => faces[hit.subshape as usize],
            None => hit.subshape,
        };
        let n = hit.normal;
        let normal = if n.dot(dir_unit) > 0.0 { -n } else { n };
        Some(RayHit { distance_m: hit.time_of_impact, triangle, normal })
    }
}
