//! The labelled triangle soup every scene is made of.

use glam::Vec3;

use crate::materials::Material;
use crate::organ::Organ;

/// A triangle mesh in the arm base frame (metres) with per-face organ, instance and material.
///
/// Every face carries its labels, so instanced copies of prototypes (fruit, leaflets) never lose them.
#[derive(Clone, Debug, Default)]
pub struct SceneMesh {
    /// Vertex positions in `base`, metres.
    pub vertices: Vec<Vec3>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Organ of each triangle.
    pub face_organ: Vec<Organ>,
    /// Instance id of each triangle; unique per object in a scene.
    pub face_instance: Vec<u32>,
    /// Index into [`SceneMesh::materials`] of each triangle.
    pub face_material: Vec<u32>,
    /// The materials the faces refer to.
    pub materials: Vec<Material>,
}

impl SceneMesh {
    /// An empty mesh.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Adds a material and returns its index.
    pub fn add_material(&mut self, material: Material) -> u32 {
        self.materials.push(material);
        (self.materials.len() - 1) as u32
    }

    /// Appends a part given in its own vertex numbering, with one organ, instance and material for all of
    /// its faces. Degenerate (zero-area) triangles are dropped, so ray casting never sees them.
    pub fn add_part(&mut self, vertices: &[Vec3], triangles: &[[u32; 3]], organ: Organ, instance: u32, material: u32) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(vertices);
        for t in triangles {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            if (b - a).cross(c - a).length_squared() < 1e-18 {
                continue;
            }
            self.triangles.push([t[0] + base, t[1] + base, t[2] + base]);
            self.face_organ.push(organ);
            self.face_instance.push(instance);
            self.face_material.push(material);
        }
    }

    /// Removes every face of `instance` (vertices stay; they are harmless and keep indices stable).
    pub fn remove_instance(&mut self, instance: u32) {
        let keep: Vec<bool> = self.face_instance.iter().map(|&i| i != instance).collect();
        let mut k = keep.iter();
        self.triangles.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        self.face_organ.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        self.face_instance.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        self.face_material.retain(|_| *k.next().unwrap_or(&true));
    }

    /// Axis-aligned bounds `(min, max)` of the vertices used by faces of `instance`, if it has any.
    pub fn instance_bounds(&self, instance: u32) -> Option<(Vec3, Vec3)> {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        let mut any = false;
        for (t, &i) in self.triangles.iter().zip(&self.face_instance) {
            if i == instance {
                for &v in t {
                    let p = self.vertices[v as usize];
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
                any = true;
            }
        }
        any.then_some((lo, hi))
    }
}
