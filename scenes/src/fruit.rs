//! Lychee fruit: an ovoid to heart-shaped body with tubercle relief, and its ripeness colour.

use glam::{Quat, Vec3};
use rand::Rng;

use crate::primitives::{icosphere, Part};

/// Shape of one fruit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FruitShape {
    /// Equatorial radius, metres.
    pub radius_m: f32,
    /// Length:diameter ratio along the hanging axis (1 = round).
    pub elongation: f32,
    /// How much narrower the lower (distal) half is, 0–0.2 (a heart shape at the high end).
    pub taper: f32,
    /// Tubercle relief amplitude as a fraction of the radius.
    pub relief: f32,
}

/// A fruit mesh centred at `center`, its long axis along `hang_dir` (unit, from the stalk through the fruit).
pub fn fruit_mesh(shape: &FruitShape, center: Vec3, hang_dir: Vec3, phase: f32) -> Part {
    let mut part = icosphere(2);
    let rot = Quat::from_rotation_arc(Vec3::NEG_Z, hang_dir);
    for v in &mut part.vertices {
        // Local frame: -z points away from the stalk (the distal end).
        let distal = (-v.z).max(0.0);
        let taper = 1.0 - shape.taper * distal;
        // Tubercles: a small periodic relief over the skin.
        let bumps = 1.0 + shape.relief * ((v.x * 9.0 + phase).sin() * (v.y * 9.0 - phase).sin() * (v.z * 9.0).cos());
        let local = Vec3::new(v.x * taper, v.y * taper, v.z * shape.elongation) * shape.radius_m * bumps;
        *v = center + rot * local;
    }
    part
}

/// sRGB skin colour for a ripeness in 0 (light green) … 1 (red), with per-fruit variation
/// (ranges from `docs/reference/lychee.md`).
pub fn skin_color(ripeness: f32, rng: &mut impl Rng) -> [u8; 3] {
    let ripe = [rng.random_range(150.0..210.0), rng.random_range(20.0..60.0), rng.random_range(30.0..70.0)];
    let unripe = [rng.random_range(110.0..160.0), rng.random_range(140.0..180.0), rng.random_range(50.0..90.0)];
    let t = ripeness.clamp(0.0, 1.0);
    let mix = |i: usize| (unripe[i] * (1.0 - t) + ripe[i] * t).round().clamp(0.0, 255.0) as u8;
    [mix(0), mix(1), mix(2)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SceneConfig;
    use crate::materials::Material;
    use crate::materials::{FRUIT_ANY, FRUIT_RIPE, FRUIT_UNRIPE};
    use rand::SeedableRng;

    #[test]
    fn fruit_has_the_requested_size() {
        let shape = FruitShape { radius_m: 0.016, elongation: 1.1, taper: 0.0, relief: 0.0 };
        let p = fruit_mesh(&shape, Vec3::new(1.0, 0.0, 0.5), Vec3::NEG_Z, 0.0);
        let zmax = p.vertices.iter().map(|v| v.z).fold(f32::MIN, f32::max);
        let xmax = p.vertices.iter().map(|v| v.x).fold(f32::MIN, f32::max);
        assert!((zmax - (0.5 + 0.016 * 1.1)).abs() < 1e-4);
        assert!((xmax - 1.016).abs() < 1e-3);
    }

    /// Shapes drawn as the cluster generator draws them, for `cfg`'s ranges.
    fn shapes(cfg: &SceneConfig, n: usize) -> Vec<FruitShape> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        (0..n)
            .map(|_| FruitShape {
                radius_m: 0.5 * rng.random_range(cfg.fruit_diameter_min_m..=cfg.fruit_diameter_max_m),
                elongation: rng.random_range(1.0..=cfg.fruit_elongation_max),
                taper: rng.random_range(0.0..0.15),
                relief: rng.random_range(0.01..0.03),
            })
            .collect()
    }

    /// The 'Feizixiao' preset's fruit ranges (assets/cultivars/feizixiao.toml) on the default config.
    fn feizixiao() -> SceneConfig {
        let text = include_str!("../../assets/cultivars/feizixiao.toml");
        let mut cfg = SceneConfig::default();
        for line in text.lines().map(|l| l.split('#').next().unwrap_or("").trim()).filter(|l| !l.is_empty()) {
            let (key, value) = line.split_once('=').expect("key = value");
            let v: f64 = value.trim().parse().expect("a number");
            match key.trim() {
                "fruit_diameter_min_m" => cfg.fruit_diameter_min_m = v as f32,
                "fruit_diameter_max_m" => cfg.fruit_diameter_max_m = v as f32,
                "fruit_elongation_max" => cfg.fruit_elongation_max = v as f32,
                _ => {}
            }
        }
        assert!(cfg.fruit_diameter_min_m > SceneConfig::default().fruit_diameter_min_m, "feizixiao has larger fruit");
        cfg
    }

    /// Directed edges of a closed, consistently oriented surface: each appears once and its reverse once.
    fn is_watertight(p: &Part) -> bool {
        let mut edges = std::collections::HashMap::new();
        for t in &p.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0u32) += 1;
            }
        }
        edges.iter().all(|(&(a, b), &c)| c == 1 && edges.get(&(b, a)) == Some(&1))
    }

    fn signed_volume(p: &Part) -> f32 {
        p.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| p.vertices[i as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn fruit_is_a_closed_outward_surface() {
        let center = Vec3::new(0.9, 0.1, 0.2);
        for (k, shape) in shapes(&SceneConfig::default(), 50).iter().enumerate() {
            let dir = Vec3::new(0.3, -0.2, -1.0).normalize();
            let p = fruit_mesh(shape, center, dir, k as f32 * 0.1);
            assert!(is_watertight(&p), "fruit {k}: open or inconsistently wound");
            // Outward winding: positive enclosed volume, near the ellipsoid's.
            let v = signed_volume(&Part {
                vertices: p.vertices.iter().map(|&q| q - center).collect(),
                triangles: p.triangles.clone(),
            });
            let ellipsoid = 4.0 / 3.0 * std::f32::consts::PI * shape.radius_m.powi(3) * shape.elongation;
            assert!(v > 0.7 * ellipsoid && v < 1.1 * ellipsoid, "fruit {k}: volume {v} vs {ellipsoid}");
        }
    }

    #[test]
    fn fruit_size_stays_in_the_cultivar_range() {
        for (name, cfg) in [("huaizhi", SceneConfig::default()), ("feizixiao", feizixiao())] {
            for (k, shape) in shapes(&cfg, 200).iter().enumerate() {
                let p = fruit_mesh(shape, Vec3::ZERO, Vec3::NEG_Z, 1.3);
                // Diameter across the hanging axis (z here) and length along it.
                let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
                for &v in &p.vertices {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
                let d = hi - lo;
                let diameter = d.x.max(d.y);
                let length = d.z;
                // Relief (≤ 3 %) may push the skin slightly beyond the nominal size.
                let tol = 1.0 + 2.0 * shape.relief;
                assert!(
                    diameter >= cfg.fruit_diameter_min_m / tol && diameter <= cfg.fruit_diameter_max_m * tol,
                    "{name} fruit {k}: diameter {diameter}"
                );
                let ratio = length / diameter;
                assert!(ratio >= 0.9 && ratio <= cfg.fruit_elongation_max * 1.1, "{name} fruit {k}: L:D {ratio}");
            }
        }
    }

    #[test]
    fn tubercle_relief_is_bounded() {
        for relief in [0.0, 0.01, 0.03] {
            let shape = FruitShape { radius_m: 0.016, elongation: 1.0, taper: 0.0, relief };
            let p = fruit_mesh(&shape, Vec3::ZERO, Vec3::NEG_Z, 0.7);
            let dev: Vec<f32> = p.vertices.iter().map(|v| v.length() / 0.016 - 1.0).collect();
            let max = dev.iter().fold(0.0f32, |m, d| m.max(d.abs()));
            assert!(max <= relief + 1e-5, "relief {relief}: deviation {max}");
            if relief > 0.0 {
                // The tubercles are really there: the skin deviates by a good part of the amplitude.
                assert!(max > 0.5 * relief, "relief {relief}: deviation only {max}");
            }
        }
    }

    #[test]
    fn skin_colour_follows_ripeness() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let m = |c: [u8; 3]| Material::new(c, 0.4);
        for _ in 0..500 {
            assert!(FRUIT_RIPE.contains(&m(skin_color(1.0, &mut rng))));
            assert!(FRUIT_UNRIPE.contains(&m(skin_color(0.0, &mut rng))));
            let t = rng.random_range(0.0..1.0f32);
            assert!(FRUIT_ANY.contains(&m(skin_color(t, &mut rng))));
            // Out-of-range ripeness is clamped, never extrapolated.
            assert!(FRUIT_RIPE.contains(&m(skin_color(1.7, &mut rng))));
        }
        // Redder as it ripens: red minus green grows.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let redness = |t: f32, rng: &mut rand_chacha::ChaCha8Rng| {
            (0..200)
                .map(|_| {
                    let c = skin_color(t, rng);
                    f32::from(c[0]) - f32::from(c[1])
                })
                .sum::<f32>()
        };
        assert!(redness(0.0, &mut rng) < redness(0.5, &mut rng));
        assert!(redness(0.5, &mut rng) < redness(1.0, &mut rng));
    }
}
