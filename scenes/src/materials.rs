//! Surface materials: visible albedo for the colour camera and 850 nm reflectance for the ToF signal.
//!
//! Each organ's material is drawn within a [`MaterialRange`] from `docs/reference/lychee.md` (sRGB albedo,
//! and the 850 nm reflectance marked [est] there), so the ranges are the one place to tune them.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// A surface's optical properties.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Diffuse albedo as sRGB 0–255 (what a white-balanced colour camera sees under full light).
    pub albedo_srgb: [u8; 3],
    /// Diffuse reflectance at the ToF illuminator's 850 nm, 0–1 (leaves ≈ 0.45, bark ≈ 0.25).
    pub nir_reflectance: f32,
}

impl Material {
    /// A material from an sRGB albedo and an 850 nm reflectance.
    pub fn new(albedo_srgb: [u8; 3], nir_reflectance: f32) -> Self {
        Self { albedo_srgb, nir_reflectance }
    }
}

/// The range an organ's material is drawn from: per-channel sRGB bounds (inclusive) and an 850 nm
/// reflectance interval `[min, max)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialRange {
    /// Smallest sRGB value per channel.
    pub srgb_min: [u8; 3],
    /// Largest sRGB value per channel.
    pub srgb_max: [u8; 3],
    /// 850 nm reflectance interval, 0–1.
    pub nir_reflectance: (f32, f32),
}

impl MaterialRange {
    /// Whether `m` lies inside the range.
    pub fn contains(&self, m: &Material) -> bool {
        (0..3).all(|i| (self.srgb_min[i]..=self.srgb_max[i]).contains(&m.albedo_srgb[i]))
            && (self.nir_reflectance.0..=self.nir_reflectance.1).contains(&m.nir_reflectance)
    }

    /// A material drawn uniformly and independently per channel inside the range.
    pub fn draw(&self, rng: &mut impl Rng) -> Material {
        let srgb = std::array::from_fn(|i| rng.random_range(self.srgb_min[i]..=self.srgb_max[i]));
        Material::new(srgb, rng.random_range(self.nir_reflectance.0..self.nir_reflectance.1))
    }
}

/// Bark of trunk, scaffolds and shoots: grey-black to grey-brown, 850 nm ≈ 0.2–0.3.
pub const BARK: MaterialRange =
    MaterialRange { srgb_min: [75, 70, 52], srgb_max: [120, 105, 100], nir_reflectance: (0.2, 0.3) };
/// Twigs (MFBB, lateral branchlets, pedicels): brownish red.
pub const TWIG: MaterialRange =
    MaterialRange { srgb_min: [120, 72, 45], srgb_max: [160, 95, 65], nir_reflectance: (0.22, 0.32) };
/// Leaf upper side: glossy dark green, 850 nm ≈ 0.4–0.5.
pub const LEAF_UPPER: MaterialRange =
    MaterialRange { srgb_min: [35, 70, 20], srgb_max: [70, 110, 45], nir_reflectance: (0.4, 0.5) };
/// Leaf underside: grey-green (lychee.md); a matte underside reflects a little more at 850 nm.
pub const LEAF_LOWER: MaterialRange =
    MaterialRange { srgb_min: [110, 130, 100], srgb_max: [140, 150, 120], nir_reflectance: (0.42, 0.52) };
/// Ripe fruit skin: dark to bright red, 850 nm ≈ 0.3–0.5.
pub const FRUIT_RIPE: MaterialRange =
    MaterialRange { srgb_min: [150, 20, 30], srgb_max: [210, 60, 70], nir_reflectance: (0.3, 0.5) };
/// Unripe fruit skin: light green.
pub const FRUIT_UNRIPE: MaterialRange =
    MaterialRange { srgb_min: [110, 140, 50], srgb_max: [160, 180, 90], nir_reflectance: (0.3, 0.5) };
/// Any fruit skin between unripe and ripe (the channel-wise hull of the two).
pub const FRUIT_ANY: MaterialRange =
    MaterialRange { srgb_min: [110, 20, 30], srgb_max: [210, 180, 90], nir_reflectance: (0.3, 0.5) };
/// Orchard floor: dry soil.
pub const SOIL: MaterialRange =
    MaterialRange { srgb_min: [95, 75, 50], srgb_max: [130, 100, 70], nir_reflectance: (0.25, 0.35) };

/// Bark material (correlated channels: grey with a brown tint).
pub fn bark_material(rng: &mut impl Rng) -> Material {
    let g = rng.random_range(70..=105u8);
    Material::new(
        [g + rng.random_range(5..=15), g, g.saturating_sub(rng.random_range(5..=18))],
        rng.random_range(0.2..0.3),
    )
}

/// Twig material of an MFBB and its fruit stalks.
pub fn twig_material(rng: &mut impl Rng) -> Material {
    TWIG.draw(rng)
}

/// Upper-side leaf material.
pub fn leaf_material(rng: &mut impl Rng) -> Material {
    LEAF_UPPER.draw(rng)
}

/// Underside leaf material.
pub fn leaf_underside_material(rng: &mut impl Rng) -> Material {
    LEAF_LOWER.draw(rng)
}

/// Soil material of the orchard floor.
pub fn soil_material(rng: &mut impl Rng) -> Material {
    SOIL.draw(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn organ_materials_stay_in_their_ranges() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for _ in 0..2000 {
            assert!(BARK.contains(&bark_material(&mut rng)));
            assert!(TWIG.contains(&twig_material(&mut rng)));
            assert!(LEAF_UPPER.contains(&leaf_material(&mut rng)));
            assert!(LEAF_LOWER.contains(&leaf_underside_material(&mut rng)));
            assert!(SOIL.contains(&soil_material(&mut rng)));
            for range in [FRUIT_RIPE, FRUIT_UNRIPE, FRUIT_ANY] {
                assert!(range.contains(&range.draw(&mut rng)));
            }
        }
    }

    #[test]
    fn ranges_match_the_reference() {
        // 850 nm: leaves reflect more than bark (lychee.md); every reflectance is a fraction.
        for r in [BARK, TWIG, LEAF_UPPER, LEAF_LOWER, FRUIT_RIPE, FRUIT_UNRIPE, SOIL] {
            assert!(
                0.0 < r.nir_reflectance.0 && r.nir_reflectance.0 < r.nir_reflectance.1 && r.nir_reflectance.1 <= 1.0
            );
            assert!((0..3).all(|i| r.srgb_min[i] <= r.srgb_max[i]));
        }
        assert!(LEAF_UPPER.nir_reflectance.0 >= BARK.nir_reflectance.1);
        // The two leaf sides are told apart by colour: the underside is lighter in every channel.
        assert!((0..3).all(|i| LEAF_LOWER.srgb_min[i] > LEAF_UPPER.srgb_max[i]));
        // Ripe skin is red (R ≫ G), unripe skin green (G > R).
        assert!(FRUIT_RIPE.srgb_min[0] > FRUIT_RIPE.srgb_max[1]);
        assert!(FRUIT_UNRIPE.srgb_min[1] > FRUIT_UNRIPE.srgb_min[0]);
    }
}
