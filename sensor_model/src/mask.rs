//! The illumination mask: the part of the depth image the ToF illuminator lights. Pixels outside read 0.
//!
//! NFOV modes: a hexagon with its top and bottom edges on the image's top and bottom borders and its left
//! and right vertices just outside the image, so the middle rows and columns are complete and the four
//! corners are cut off, as real NFOV depth images show. Its horizontal extent is the spec's 75° *field of
//! illumination* (FoI; the 640×576 crop itself spans 73.1° × 65.7° through the reference lens, like a real
//! device's factory calibration), measured by unprojecting the side vertices
//! (`sensor_model/tests/spec_validation.rs`). In pixel-*edge* coordinates (`x = u + 0.5`, `y = v + 0.5`, the
//! image spans `[0, W] × [0, H]`) the vertices are
//!
//! ```text
//! (0.2 W, 0)   (0.8 W, 0)   (1.014 W, 0.5 H)   (0.8 W, H)   (0.2 W, H)   (−0.014 W, 0.5 H)
//! ```
//!
//! For 640×576 each cut corner is a right triangle with legs 128 px (along the top/bottom edge) and about
//! 269 px (down the side), so about 19 % of the image is masked. WFOV modes: the circle inscribed in the
//! square image
//! (an approximation of the real circular mask).

use crate::reference::DepthMode;
use interchange::RationalLens;

/// Hexagon vertices as fractions of `(W, H)` in pixel-edge coordinates, clockwise on screen (y down).
pub const NFOV_HEXAGON_VERTICES_FRAC: [[f64; 2]; 6] =
    [[0.2, 0.0], [0.8, 0.0], [1.014, 0.5], [0.8, 1.0], [0.2, 1.0], [-0.014, 0.5]];

/// The shape of an illumination mask, in pixel-centre coordinates (`u`, `v` as the lens uses them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MaskShape {
    /// A convex hexagon, vertices clockwise on screen.
    Hexagon {
        /// Vertices `[u, v]`, pixels.
        vertices_px: [[f64; 2]; 6],
    },
    /// A disc.
    Circle {
        /// Centre `[u, v]`, pixels.
        centre_px: [f64; 2],
        /// Radius, pixels.
        radius_px: f64,
    },
}

/// The illumination mask of one depth mode at one image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IlluminationMask {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// The lit region.
    pub shape: MaskShape,
}

impl IlluminationMask {
    /// The mask of `mode` for an image of `width × height` pixels.
    pub fn for_mode(mode: DepthMode, width: u32, height: u32) -> Self {
        let (w, h) = (f64::from(width), f64::from(height));
        let shape = if mode.is_narrow() {
            MaskShape::Hexagon { vertices_px: NFOV_HEXAGON_VERTICES_FRAC.map(|[a, b]| [a * w - 0.5, b * h - 0.5]) }
        } else {
            MaskShape::Circle { centre_px: [0.5 * w - 0.5, 0.5 * h - 0.5], radius_px: 0.5 * w.min(h) }
        };
        Self { width, height, shape }
    }

    /// The mask of `mode` for `lens`'s image size.
    pub fn for_lens(mode: DepthMode, lens: &RationalLens) -> Self {
        Self::for_mode(mode, lens.width, lens.height)
    }

    /// Whether the point `(u, v)` (pixel-centre coordinates) is lit.
    pub fn contains(&self, u: f64, v: f64) -> bool {
        match self.shape {
            MaskShape::Hexagon { vertices_px } => (0..6).all(|i| {
                let a = vertices_px[i];
                let b = vertices_px[(i + 1) % 6];
                // Clockwise on screen with y down means the interior is on the right: cross ≥ 0.
                (b[0] - a[0]) * (v - a[1]) - (b[1] - a[1]) * (u - a[0]) >= 0.0
            }),
            MaskShape::Circle { centre_px, radius_px } => {
                let (du, dv) = (u - centre_px[0], v - centre_px[1]);
                du * du + dv * dv <= radius_px * radius_px
            }
        }
    }

    /// Whether pixel `(i, j)` (its centre) is lit.
    pub fn contains_pixel(&self, i: u32, j: u32) -> bool {
        self.contains(f64::from(i), f64::from(j))
    }

    /// Fraction of the image's pixels that are lit.
    pub fn lit_fraction(&self) -> f64 {
        let lit: usize = (0..self.height).map(|j| (0..self.width).filter(|&i| self.contains_pixel(i, j)).count()).sum();
        lit as f64 / (f64::from(self.width) * f64::from(self.height)).max(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nfov_mask_excludes_corners_and_includes_centre_and_middle_lines() {
        let m = IlluminationMask::for_mode(DepthMode::NfovUnbinned, 640, 576);
        for (i, j) in [(0, 0), (639, 0), (0, 575), (639, 575), (60, 60), (580, 520)] {
            assert!(!m.contains_pixel(i, j), "corner pixel ({i}, {j}) must be dark");
        }
        for (i, j) in [(320, 288), (0, 288), (639, 288), (320, 0), (320, 575), (200, 100)] {
            assert!(m.contains_pixel(i, j), "pixel ({i}, {j}) must be lit");
        }
        let f = m.lit_fraction();
        // Four cut corners of 128 × ~269 px: 18.7 % dark.
        assert!((f - 0.813).abs() < 0.01, "lit fraction {f}");
    }

    #[test]
    fn wfov_mask_is_a_disc() {
        let m = IlluminationMask::for_mode(DepthMode::WfovBinned, 512, 512);
        assert!(m.contains_pixel(256, 256) && m.contains_pixel(0, 256) && !m.contains_pixel(0, 0));
    }
}
