//! Compound pinnate lychee leaves: a leaf stalk (rachis) with 2–4 pairs of lanceolate leaflets, each a real
//! outline polygon with midrib curvature, droop and a slight V fold (not an alpha-textured card).
//!
//! Blades are two-sided: the upper surface and, [`LEAF_THICKNESS_M`] below it, the underside with its own
//! winding, so a camera looking up at a leaf sees the grey-green underside and one looking down the dark top.

/// Blade thickness: how far the underside lies below the upper surface, metres (real leaflets ≈ 0.2–0.4 mm).
pub const LEAF_THICKNESS_M: f32 = 0.0003;

/// A compound leaf's geometry: leaf stalk, upper blade surfaces and their undersides.
#[derive(Clone, Debug, Default)]
pub struct CompoundLeaf {
    /// The leaf stalk (rachis) tube.
    pub stalk: Part,
    /// Upper surfaces of all leaflets, facing their upper-side normal.
    pub upper: Part,
    /// Undersides of all leaflets: the upper surfaces moved down by [`LEAF_THICKNESS_M`], winding reversed.
    pub lower: Part,
    /// Leaflet pairs (2–4).
    pub pairs: u32,
    /// One upper-surface part per leaflet, in pair order (left, right).
    pub leaflets: Vec<Part>,
}

impl CompoundLeaf {
    /// Stalk, upper and lower surfaces in one part (for collision tests).
    pub fn merged(&self) -> Part {
        let mut p = self.stalk.clone();
        p.append(&self.upper);
        p.append(&self.lower);
        p
    }
}

/// The underside of a one-sided surface: every vertex moved by `thickness_m` against its (area-weighted) vertex
/// normal, triangles wound the other way so they face away from the upper side.
pub fn underside(upper: &Part, thickness_m: f32) -> Part {
    let mut normals = vec![Vec3::ZERO; upper.vertices.len()];
    for t in &upper.triangles {
        let [a, b, c] = t.map(|i| upper.vertices[i as usize]);
        let n = (b - a).cross(c - a);
        for &i in t {
            normals[i as usize] += n;
        }
    }
    Part {
        vertices: upper
            .vertices
            .iter()
            .zip(&normals)
            .map(|(&v, n)| v - n.try_normalize().unwrap_or(Vec3::ZERO) * thickness_m)
            .collect(),
        triangles: upper.triangles.iter().map(|&[a, b, c]| [a, c, b]).collect(),
    }
}

use glam::{Quat, Vec3};
use rand::Rng;

use crate::primitives::{any_perpendicular, tube, Part};

/// One leaflet blade: a lanceolate outline along a drooping midrib.
///
/// `base` is where the leaflet stalk meets the blade, `dir` the blade's initial direction (unit), `up` the
/// blade's upper-side normal (unit, roughly perpendicular to `dir`).
pub fn leaflet(base: Vec3, dir: Vec3, up: Vec3, length_m: f32, width_m: f32, droop_rad: f32, fold: f32) -> Part {
    const STEPS: usize = 8;
    let side = dir.cross(up).try_normalize().unwrap_or_else(|| any_perpendicular(dir));
    let mut part = Part::default();
    let mut p = base;
    let mut d = dir;
    let step = length_m / STEPS as f32;
    let bend = Quat::from_axis_angle(side, -droop_rad / STEPS as f32);
    for i in 0..=STEPS {
        let t = i as f32 / STEPS as f32;
        // Lanceolate: widest a third of the way along, pointed at both ends.
        let half_w = 0.5 * width_m * (std::f32::consts::PI * t.powf(0.75)).sin().max(0.0);
        let n = side.cross(d).try_normalize().unwrap_or(up);
        let lift = n * (fold * half_w);
        part.vertices.push(p);
        part.vertices.push(p + side * half_w + lift);
        part.vertices.push(p - side * half_w + lift);
        p += d * step;
        d = (bend * d).normalize();
    }
    for i in 0..STEPS as u32 {
        let (m0, r0, l0) = (3 * i, 3 * i + 1, 3 * i + 2);
        let (m1, r1, l1) = (m0 + 3, r0 + 3, l0 + 3);
        part.triangles.extend_from_slice(&[[m0, r0, r1], [m0, r1, m1], [m0, m1, l1], [m0, l1, l0]]);
    }
    part
}

/// A whole compound leaf from its attachment point `base` along `dir` (unit), `length_m` long.
pub fn compound_leaf(base: Vec3, dir: Vec3, length_m: f32, rng: &mut impl Rng) -> CompoundLeaf {
    let pairs = rng.random_range(2..=3u32) + u32::from(rng.random_bool(0.1));
    let droop = rng.random_range(0.1..0.5f32);
    // Leaf plane: the blade faces up (towards +z) as far as the direction allows.
    let up0 = (Vec3::Z - dir * dir.z).try_normalize().unwrap_or_else(|| any_perpendicular(dir));
    let roll = Quat::from_axis_angle(dir, rng.random_range(-0.6..0.6f32));
    let up = roll * up0;
    let side = dir.cross(up).normalize();
    let rachis_len = length_m * 0.55;
    let bend = Quat::from_axis_angle(side, -droop * 0.5);
    let mid_dir = (bend * dir).normalize();
    let path = [base, base + dir * rachis_len * 0.5, base + dir * rachis_len * 0.5 + mid_dir * rachis_len * 0.5];
    let stalk = tube(&path, &[0.0018, 0.0015, 0.0010], 5);
    let leaflet_len = length_m * rng.random_range(0.45..0.6f32);
    let mut leaflets = Vec::new();
    for k in 0..pairs {
        let t = 0.3 + 0.7 * (k as f32 + 0.5) / pairs as f32;
        let s = t * 2.0; // position along the two-piece stalk path
        let (origin, along) =
            if s <= 1.0 { (path[0].lerp(path[1], s), dir) } else { (path[1].lerp(path[2], s - 1.0), mid_dir) };
        for sign in [-1.0f32, 1.0] {
            let angle = rng.random_range(0.7..1.1f32);
            let d = (Quat::from_axis_angle(up, sign * angle) * along).normalize();
            let len = leaflet_len * rng.random_range(0.8..1.0f32) * (0.8 + 0.2 * t);
            let width = len * rng.random_range(0.25..0.33f32);
            // Leaflet stalk of ~7 mm before the blade.
            leaflets.push(leaflet(origin + d * 0.007, d, up, len, width, droop, 0.15));
        }
    }
    let mut upper = Part::default();
    for l in &leaflets {
        upper.append(l);
    }
    let lower = underside(&upper, LEAF_THICKNESS_M);
    CompoundLeaf { stalk, upper, lower, pairs, leaflets }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn leaflet_spans_its_length() {
        let p = leaflet(Vec3::ZERO, Vec3::X, Vec3::Z, 0.1, 0.03, 0.0, 0.0);
        let xmax = p.vertices.iter().map(|v| v.x).fold(f32::MIN, f32::max);
        let ymax = p.vertices.iter().map(|v| v.y.abs()).fold(f32::MIN, f32::max);
        assert!((xmax - 0.1).abs() < 1e-5);
        assert!(ymax > 0.012 && ymax <= 0.015 + 1e-6);
        assert_eq!(p.triangles.len(), 32);
    }

    #[test]
    fn compound_leaf_has_pairs() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let leaf = compound_leaf(Vec3::ZERO, Vec3::X, 0.2, &mut rng);
        assert!(leaf.leaflets.len() >= 4 && leaf.leaflets.len() % 2 == 0 && leaf.leaflets.len() <= 8);
    }

    /// Unit normal of triangle `t` of `p`.
    fn face_normal(p: &Part, t: [u32; 3]) -> Vec3 {
        let [a, b, c] = t.map(|i| p.vertices[i as usize]);
        (b - a).cross(c - a).normalize()
    }

    #[test]
    fn leaflet_pairs_are_two_to_four() {
        let mut seen = [false; 5];
        for seed in 0..400 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let leaf = compound_leaf(Vec3::ZERO, Vec3::X, 0.18, &mut rng);
            assert!((2..=4).contains(&leaf.pairs), "seed {seed}: {} pairs", leaf.pairs);
            assert_eq!(leaf.leaflets.len() as u32, 2 * leaf.pairs);
            seen[leaf.pairs as usize] = true;
        }
        // 2–3 pairs usually, 4 rarely (lychee.md): every count occurs.
        assert!(seen[2] && seen[3] && seen[4]);
    }

    #[test]
    fn leaflet_outline_is_lanceolate() {
        let (len, width) = (0.1, 0.03);
        let p = leaflet(Vec3::ZERO, Vec3::X, Vec3::Z, len, width, 0.0, 0.0);
        // Half-width per station (vertex triples: midrib, right, left), pointed at both ends.
        let half: Vec<f32> = p.vertices.chunks(3).map(|c| c[1].distance(c[0])).collect();
        assert!(half[0] < 1e-6 && *half.last().expect("stations") < 0.25 * width);
        let widest = (0..half.len()).max_by(|&a, &b| half[a].total_cmp(&half[b])).expect("stations");
        assert!((2..=4).contains(&widest), "widest at station {widest} of {}", half.len() - 1);
        assert!(half.iter().all(|&h| h <= 0.5 * width + 1e-6));
        // Symmetric about the midrib.
        for c in p.vertices.chunks(3) {
            assert!((c[1].distance(c[0]) - c[2].distance(c[0])).abs() < 1e-6);
        }
    }

    #[test]
    fn leaflet_droops_by_its_angle() {
        let flat = leaflet(Vec3::ZERO, Vec3::X, Vec3::Z, 0.1, 0.03, 0.0, 0.0);
        let droop = 0.4;
        let drooped = leaflet(Vec3::ZERO, Vec3::X, Vec3::Z, 0.1, 0.03, droop, 0.0);
        let tip = |p: &Part| p.vertices[p.vertices.len() - 3];
        assert!(tip(&flat).z.abs() < 1e-6);
        assert!(tip(&drooped).z < -0.01, "tip at z = {}", tip(&drooped).z);
        // The midrib's last step points down by the droop angle (the last bend is applied after it).
        let n = drooped.vertices.len();
        let last = (drooped.vertices[n - 3] - drooped.vertices[n - 6]).normalize();
        let expected = droop * 7.0 / 8.0;
        assert!((last.z.asin() + expected).abs() < 1e-3, "end slope {} vs {}", -last.z.asin(), expected);
        // The blade stays on its length: the midrib is an arc of the same length.
        let arc: f32 =
            drooped.vertices.chunks(3).collect::<Vec<_>>().windows(2).map(|w| w[1][0].distance(w[0][0])).sum();
        assert!((arc - 0.1).abs() < 1e-4, "midrib length {arc}");
    }

    #[test]
    fn both_blade_sides_are_present_and_face_apart() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let leaf = compound_leaf(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.3).normalize(), 0.2, &mut rng);
        assert!(!leaf.stalk.triangles.is_empty());
        assert_eq!(leaf.upper.triangles.len(), leaf.lower.triangles.len());
        assert_eq!(leaf.upper.vertices.len(), leaf.lower.vertices.len());
        for (&tu, &tl) in leaf.upper.triangles.iter().zip(&leaf.lower.triangles) {
            let (nu, nl) = (face_normal(&leaf.upper, tu), face_normal(&leaf.lower, tl));
            if nu.is_finite() && nl.is_finite() {
                assert!(nu.dot(nl) < -0.9, "upper and lower faces must face apart");
            }
        }
        // The underside lies one blade thickness below the top, on the side away from the upper normal.
        for (t, &tu) in leaf.upper.triangles.iter().enumerate() {
            let nu = face_normal(&leaf.upper, tu);
            if !nu.is_finite() {
                continue;
            }
            let cu = tu.map(|i| leaf.upper.vertices[i as usize]).iter().sum::<Vec3>() / 3.0;
            let cl = leaf.lower.triangles[t].map(|i| leaf.lower.vertices[i as usize]).iter().sum::<Vec3>() / 3.0;
            let d = (cl - cu).dot(nu);
            assert!(d < 0.0 && d > -2.0 * LEAF_THICKNESS_M, "underside offset {d}");
        }
        // Blades face up overall (towards +z) for a leaf growing outwards.
        let up: Vec3 =
            leaf.upper.triangles.iter().map(|&t| face_normal(&leaf.upper, t)).filter(|n| n.is_finite()).sum();
        assert!(up.z > 0.0);
    }
}
