//! Which colour pixels a capture renders: all of them, or only those its depth points will read.
//!
//! Back-projection reads the colour image only at the pixels the valid depth pixels register to
//! ([`interchange::register_depth_pixel`]): about a quarter of a 720p image in a tree scene. A run that
//! consumes captures only through the point cloud (an evaluation, a training set) renders colour — primary and
//! sun-shadow rays — there alone; a run that writes or shows the image renders it whole.

use interchange::{register_depth_pixel, RationalLens};
use nalgebra::Isometry3;

/// Which colour pixels a capture renders.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColorCoverage {
    /// Every pixel: for images that are written or shown.
    #[default]
    Full,
    /// Only the pixels that valid depth pixels register to, each the same bytes as in a full render; the
    /// others are black (0, 0, 0). Back-projection reads nothing else.
    Registered,
}

impl ColorCoverage {
    /// The names [`Self::from_name`] accepts, for messages.
    pub const NAMES: &'static str = "full, registered";

    /// The coverage called `name` (`full`, `registered`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "full" => Some(Self::Full),
            "registered" => Some(Self::Registered),
            _ => None,
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Full => "full",
            Self::Registered => "registered",
        }
    }
}

/// Per colour pixel (row-major over `color_lens`), whether a valid pixel of `depth_mm` registers to it.
/// `xy_in_depth` holds each depth pixel's `lens.unproject` (`[NaN; 2]` where it fails), rounded to `f32` as
/// back-projection tables it.
pub fn registered_color_pixels(
    depth_mm: &[u16],
    xy_in_depth: &[[f64; 2]],
    color_from_depth: &Isometry3<f64>,
    color_lens: &RationalLens,
) -> Vec<bool> {
    let mut wanted = vec![false; color_lens.num_pixels()];
    for (&d_mm, &[x, y]) in depth_mm.iter().zip(xy_in_depth) {
        if let Some(r) = register_depth_pixel([x as f32, y as f32], d_mm, color_from_depth, color_lens) {
            wanted[r.color_pixel] = true;
        }
    }
    wanted
}
