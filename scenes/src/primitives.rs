//! Geometry builders shared by the organ modules: swept tubes, deformed spheres and flat quads.
//!
//! Each returns a part in its own vertex numbering (`Part`), added to a [`crate::mesh::SceneMesh`] with its labels.

use glam::{Quat, Vec3};

/// A mesh part before it is labelled and added to a scene.
#[derive(Clone, Debug, Default)]
pub struct Part {
    /// Vertex positions, metres.
    pub vertices: Vec<Vec3>,
    /// Triangles, counter-clockwise from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl Part {
    /// Appends another part.
    pub fn append(&mut self, other: &Part) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(other.triangles.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }
}

/// A unit vector perpendicular to `axis` (any; stable for a given axis).
pub fn any_perpendicular(axis: Vec3) -> Vec3 {
    let helper = if axis.z.abs() < 0.9 { Vec3::Z } else { Vec3::X };
    axis.cross(helper).try_normalize().unwrap_or(Vec3::X)
}

/// A closed tube swept along `path` with a radius per path point, `sides` around, capped at both ends.
///
/// The cross-section frame is carried along the path by parallel transport, so the tube does not twist.
pub fn tube(path: &[Vec3], radii_m: &[f32], sides: usize) -> Part {
    let mut part = Part::default();
    if path.len() < 2 || radii_m.len() != path.len() || sides < 3 {
        return part;
    }
    let n = path.len();
    let tangent = |i: usize| -> Vec3 {
        let d = if i == 0 {
            path[1] - path[0]
        } else if i == n - 1 {
            path[n - 1] - path[n - 2]
        } else {
            path[i + 1] - path[i - 1]
        };
        d.try_normalize().unwrap_or(Vec3::Z)
    };
    let mut t_prev = tangent(0);
    let mut normal = any_perpendicular(t_prev);
    for i in 0..n {
        let t = tangent(i);
        // Parallel transport: rotate the previous frame by the rotation taking t_prev to t.
        normal = (Quat::from_rotation_arc(t_prev, t) * normal).normalize();
        t_prev = t;
        let binormal = t.cross(normal);
        for s in 0..sides {
            let a = s as f32 / sides as f32 * std::f32::consts::TAU;
            part.vertices.push(path[i] + (normal * a.cos() + binormal * a.sin()) * radii_m[i]);
        }
    }
    let ring = |i: usize, s: usize| (i * sides + s % sides) as u32;
    for i in 0..n - 1 {
        for s in 0..sides {
            let (a, b, c, d) = (ring(i, s), ring(i, s + 1), ring(i + 1, s), ring(i + 1, s + 1));
            part.triangles.push([a, b, d]);
            part.triangles.push([a, d, c]);
        }
    }
    let start = part.vertices.len() as u32;
    part.vertices.push(path[0]);
    part.vertices.push(path[n - 1]);
    for s in 0..sides {
        part.triangles.push([start, ring(0, s + 1), ring(0, s)]);
        part.triangles.push([start + 1, ring(n - 1, s), ring(n - 1, s + 1)]);
    }
    part
}

/// A unit icosphere subdivided `subdivisions` times (20·4ⁿ triangles), vertices on the unit sphere.
pub fn icosphere(subdivisions: u32) -> Part {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut vertices: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|v| Vec3::from_array(*v).normalize())
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoints = std::collections::HashMap::new();
        let mut mid = |a: u32, b: u32, vertices: &mut Vec<Vec3>| -> u32 {
            let key = (a.min(b), a.max(b));
            *midpoints.entry(key).or_insert_with(|| {
                vertices.push(((vertices[a as usize] + vertices[b as usize]) * 0.5).normalize());
                (vertices.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(triangles.len() * 4);
        for [a, b, c] in triangles {
            let ab = mid(a, b, &mut vertices);
            let bc = mid(b, c, &mut vertices);
            let ca = mid(c, a, &mut vertices);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    Part { vertices, triangles }
}

/// A flat quad with corners `origin`, `origin + u`, `origin + u + v`, `origin + v`, split into
/// `nu × nv` cells; `height(p)` displaces each vertex along `u × v` (for bumpy backdrops).
pub fn grid_quad(origin: Vec3, u: Vec3, v: Vec3, nu: usize, nv: usize, height: impl Fn(Vec3) -> f32) -> Part {
    let mut part = Part::default();
    let n = u.cross(v).try_normalize().unwrap_or(Vec3::Z);
    for j in 0..=nv {
        for i in 0..=nu {
            let p = origin + u * (i as f32 / nu as f32) + v * (j as f32 / nv as f32);
            part.vertices.push(p + n * height(p));
        }
    }
    let idx = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
    for j in 0..nv {
        for i in 0..nu {
            part.triangles.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            part.triangles.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
    part
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_counts_and_radius() {
        let s = icosphere(2);
        assert_eq!(s.triangles.len(), 320);
        assert!(s.vertices.iter().all(|v| (v.length() - 1.0).abs() < 1e-5));
    }

    #[test]
    fn tube_is_closed_and_at_radius() {
        let path = [Vec3::ZERO, Vec3::new(0.0, 0.0, 0.1), Vec3::new(0.02, 0.0, 0.2)];
        let t = tube(&path, &[0.01, 0.01, 0.005], 8);
        assert_eq!(t.triangles.len(), 2 * 8 * 2 + 2 * 8);
        // Ring vertices of the first ring lie at the radius from the first path point.
        for v in &t.vertices[0..8] {
            assert!((v.length() - 0.01).abs() < 1e-6);
        }
    }
}
