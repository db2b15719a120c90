//! Reading meshes back: our own `scene.ply` or any triangle/polygon PLY mesh (ASCII or binary, either byte order),
//! so that `lychee-sim render` can image a scene folder or a user's mesh.

use std::path::Path;

use glam::Vec3;

use interchange::ply::{parse_header, Encoding, PropertyKind, ScalarType};

use crate::error::SceneError;
use crate::materials::Material;
use crate::mesh::SceneMesh;
use crate::organ::Organ;

/// 850 nm reflectance assumed for an organ when a PLY carries no NIR property (lychee.md ranges, mid-values).
pub fn default_nir_reflectance(organ: Organ) -> f32 {
    match organ {
        Organ::Leaf | Organ::Background => 0.45,
        Organ::Fruit => 0.4,
        Organ::Branch | Organ::Mfbb | Organ::FruitStalk => 0.25,
        Organ::Ground => 0.3,
    }
}

/// Reads a PLY mesh. Faces may be polygons (triangulated as fans); per-face `label` (organ code), `instance`
/// and `red green blue` are used when present, otherwise faces are `background`, instance 0, grey.
pub fn read_mesh_ply(path: &Path) -> Result<SceneMesh, SceneError> {
    let bytes = std::fs::read(path).map_err(|error| SceneError::Io { path: path.display().to_string(), error })?;
    parse_mesh_ply(&bytes).map_err(|reason| SceneError::Ply { path: path.display().to_string(), reason })
}

/// Parses PLY mesh bytes (see [`read_mesh_ply`]); errors say what is wrong.
pub fn parse_mesh_ply(bytes: &[u8]) -> Result<SceneMesh, String> {
    let header = parse_header(bytes)?;
    let big_endian = header.encoding == Encoding::BinaryBigEndian;
    let mut reader = Reader { bytes: &bytes[header.body_start..], pos: 0, big_endian, tokens: None };
    if header.encoding == Encoding::Ascii {
        let text = std::str::from_utf8(reader.bytes).map_err(|_| "ASCII body is not text")?;
        reader.tokens = Some(text.split_ascii_whitespace().collect());
    }
    let mut mesh = SceneMesh::new();
    let mut material_of: std::collections::HashMap<([u8; 3], Organ), u32> = Default::default();
    for e in &header.elements {
        for k in 0..e.count {
            let mut vals: Vec<(String, f64)> = Vec::new();
            let mut list: Option<(String, Vec<f64>)> = None;
            for p in &e.properties {
                match p.kind {
                    PropertyKind::Scalar(ty) => vals.push((p.name.clone(), reader.scalar(ty, &e.name, k)?)),
                    PropertyKind::List { count, item } => {
                        let n = reader.scalar(count, &e.name, k)? as usize;
                        let items = (0..n).map(|_| reader.scalar(item, &e.name, k)).collect::<Result<Vec<_>, _>>()?;
                        if p.name == "vertex_indices" || p.name == "vertex_index" {
                            list = Some((p.name.clone(), items));
                        }
                    }
                }
            }
            let get = |n: &str| vals.iter().find(|(k, _)| k == n).map(|(_, v)| *v);
            match e.name.as_str() {
                "vertex" => {
                    let (Some(x), Some(y), Some(z)) = (get("x"), get("y"), get("z")) else {
                        return Err("vertex element lacks x, y or z".into());
                    };
                    let v = Vec3::new(x as f32, y as f32, z as f32);
                    if !v.is_finite() {
                        return Err(format!("vertex {k} is not finite"));
                    }
                    mesh.vertices.push(v);
                }
                "face" => {
                    let (_, idx) = list.ok_or(format!("face {k} has no vertex_indices"))?;
                    let organ = get("label")
                        .and_then(|l| Organ::ALL.iter().copied().find(|o| o.code() == l as i32))
                        .unwrap_or(Organ::Background);
                    let instance = get("instance").map_or(0, |i| i.max(0.0) as u32);
                    let rgb = match (get("red"), get("green"), get("blue")) {
                        (Some(r), Some(g), Some(b)) => [r, g, b].map(|c| c.clamp(0.0, 255.0) as u8),
                        _ => [150, 150, 150],
                    };
                    let m = *material_of
                        .entry((rgb, organ))
                        .or_insert_with(|| mesh.add_material(Material::new(rgb, default_nir_reflectance(organ))));
                    let n = mesh.vertices.len();
                    let idx: Vec<u32> = idx.iter().map(|&i| i as u32).collect();
                    if idx.iter().any(|&i| i as usize >= n) {
                        return Err(format!(
                            "face {k} refers to a vertex beyond the {n} read (vertices must come first)"
                        ));
                    }
                    let tris: Vec<[u32; 3]> =
                        (1..idx.len().saturating_sub(1)).map(|j| [idx[0], idx[j], idx[j + 1]]).collect();
                    // Faces index the shared vertex array directly.
                    for t in tris {
                        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
                        if (b - a).cross(c - a).length_squared() < 1e-18 {
                            continue;
                        }
                        mesh.triangles.push(t);
                        mesh.face_organ.push(organ);
                        mesh.face_instance.push(instance);
                        mesh.face_material.push(m);
                    }
                }
                _ => {}
            }
        }
    }
    if mesh.triangles.is_empty() {
        return Err("the mesh has no (non-degenerate) faces".into());
    }
    Ok(mesh)
}

/// The body read in header order: ASCII tokens, or binary values of either byte order.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    big_endian: bool,
    tokens: Option<Vec<&'a str>>,
}

impl Reader<'_> {
    fn scalar(&mut self, ty: ScalarType, element: &str, index: usize) -> Result<f64, String> {
        if let Some(tokens) = &self.tokens {
            let t = tokens.get(self.pos).ok_or(format!("file ends inside {element} {index}"))?;
            self.pos += 1;
            return t.parse::<f64>().map_err(|_| format!("bad number `{t}` in {element} {index}"));
        }
        let n = ty.size();
        let b = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or(format!("truncated: file ends inside {element} {index} (byte {} of the body)", self.pos))?;
        self.pos += n;
        Ok(ty.decode(b, self.big_endian))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::scene_ply_bytes;

    #[test]
    fn our_scene_ply_reads_back() {
        let mut m = SceneMesh::new();
        let red = m.add_material(Material::new([200, 30, 40], 0.4));
        let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
        m.add_part(&tri, &[[0, 1, 2]], Organ::Fruit, 4, red);
        let back = parse_mesh_ply(&scene_ply_bytes(&m)).expect("reads");
        assert_eq!(back.vertices, m.vertices);
        assert_eq!(back.triangles, m.triangles);
        assert_eq!(back.face_organ, vec![Organ::Fruit]);
        assert_eq!(back.face_instance, vec![4]);
        assert_eq!(back.materials[0].albedo_srgb, [200, 30, 40]);
    }

    #[test]
    fn ascii_quads_are_triangulated() {
        let ply = b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let m = parse_mesh_ply(ply).expect("reads");
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn truncated_and_malformed_files_are_errors_not_panics() {
        let mut m = SceneMesh::new();
        let g = m.add_material(Material::new([9, 9, 9], 0.3));
        m.add_part(&[Vec3::ZERO, Vec3::X, Vec3::Y], &[[0, 1, 2]], Organ::Leaf, 1, g);
        let bytes = scene_ply_bytes(&m);
        for cut in 0..bytes.len() {
            assert!(parse_mesh_ply(&bytes[..cut]).is_err(), "cut at {cut} must fail");
        }
        assert!(parse_mesh_ply(b"not a ply\nend_header\n").is_err());
        assert!(parse_mesh_ply(b"ply\nformat binary_middle_endian 1.0\nend_header\n").is_err());
    }
}
