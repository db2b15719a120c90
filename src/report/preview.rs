//! Preview images of one evaluated scene for the report: the frontal colour image, the frontal depth image
//! colour-mapped (turbo, invalid pixels black), and the stitched cloud with the ground truth and the
//! detections, from which [`crate::report::plots::top_view_svg`] draws a top view.
//!
//! Only the scenes the report shows carry a preview (the first scene of each requested level), so memory stays
//! bounded whatever the number of scenes.

use anyhow::{Context, Result};
use glam::Vec3;
use image::ImageEncoder as _;
use scenes::OcclusionLevel;

use crate::metrics::{DetectionOutcome, ScoredDetection, ScoredTarget};

/// An 8-bit sRGB image, row-major `(height, width, 3)`.
#[derive(Clone, Debug, Default)]
pub struct RgbImage {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Pixels, row-major `(height, width, 3)`.
    pub rgb: Vec<u8>,
}

/// What the report shows of one scene.
#[derive(Clone, Debug, Default)]
pub struct ScenePreview {
    /// The level requested for the scene's primary target (`None` only for a default value).
    pub requested: Option<OcclusionLevel>,
    /// The scene seed.
    pub seed: u64,
    /// The frontal capture's colour image.
    pub color: RgbImage,
    /// The frontal capture's depth image, DEPTH16 (mm of z, 0 = invalid): width px.
    pub depth_width: u32,
    /// Depth image height, px.
    pub depth_height: u32,
    /// Depth pixels, row-major `(height, width)`, millimetres, 0 = invalid.
    pub depth_mm: Vec<u16>,
    /// The stitched, filtered, voxel-downsampled cloud the detector saw, metres, `base`.
    pub cloud_in_base: Vec<Vec3>,
    /// Its colours, sRGB, one per point.
    pub cloud_colors: Vec<[u8; 3]>,
    /// The scene's targets as scored.
    pub targets: Vec<ScoredTarget>,
    /// The detections with what the matching at the headline radius made of each.
    pub detections: Vec<(ScoredDetection, DetectionOutcome)>,
}

impl ScenePreview {
    /// Takes the preview of a scene from its frontal capture (the one named `frontal`, else the first) and the
    /// pipeline's cloud. Targets and detections are filled in once the scene is matched.
    pub fn from_capture(
        requested: OcclusionLevel,
        seed: u64,
        frontal: &sensor_model::capture::Capture,
        cloud_in_base: &detector::PointCloud,
    ) -> Self {
        let color_lens = &frontal.device.color_lens;
        let depth_lens = &frontal.device.depth_lens;
        Self {
            requested: Some(requested),
            seed,
            color: RgbImage { width: color_lens.width, height: color_lens.height, rgb: frontal.color_rgb.clone() },
            depth_width: depth_lens.width,
            depth_height: depth_lens.height,
            depth_mm: frontal.depth_mm.clone(),
            cloud_in_base: cloud_in_base.positions.clone(),
            cloud_colors: cloud_in_base.colors.clone(),
            targets: Vec::new(),
            detections: Vec::new(),
        }
    }

    /// The colour image as PNG, scaled down (aspect kept) to at most `max_width` px wide.
    pub fn color_png(&self, max_width: u32) -> Result<Vec<u8>> {
        let img = image::RgbImage::from_raw(self.color.width, self.color.height, self.color.rgb.clone())
            .context("preview: colour buffer does not match its size")?;
        let img = if self.color.width > max_width && max_width > 0 {
            let h = ((self.color.height as u64 * max_width as u64) / self.color.width as u64).max(1) as u32;
            image::imageops::resize(&img, max_width, h, image::imageops::FilterType::Triangle)
        } else {
            img
        };
        encode_png(img.width(), img.height(), img.as_raw())
    }

    /// The valid depth range the colour map spans, mm: the 1st and 99th percentiles of the valid pixels
    /// (`None` when no pixel is valid).
    pub fn depth_range_mm(&self) -> Option<(u16, u16)> {
        let mut valid: Vec<u16> = self.depth_mm.iter().copied().filter(|&d| d > 0).collect();
        if valid.is_empty() {
            return None;
        }
        valid.sort_unstable();
        let at = |q: f64| valid[((q * (valid.len() - 1) as f64).round() as usize).min(valid.len() - 1)];
        let (lo, hi) = (at(0.01), at(0.99));
        Some((lo, hi.max(lo + 1)))
    }

    /// The depth image colour-mapped with turbo over [`Self::depth_range_mm`] (near: blue, far: red), invalid
    /// pixels black, as PNG at full resolution.
    pub fn depth_png(&self) -> Result<Vec<u8>> {
        let n = self.depth_width as usize * self.depth_height as usize;
        if self.depth_mm.len() != n {
            anyhow::bail!("preview: depth buffer has {} pixels, its size says {n}", self.depth_mm.len());
        }
        let (lo, hi) = self.depth_range_mm().unwrap_or((0, 1));
        let mut rgb = Vec::with_capacity(3 * n);
        for &d in &self.depth_mm {
            if d == 0 {
                rgb.extend_from_slice(&[0, 0, 0]);
            } else {
                let t = (f64::from(d) - f64::from(lo)) / (f64::from(hi) - f64::from(lo));
                rgb.extend_from_slice(&turbo(t));
            }
        }
        encode_png(self.depth_width, self.depth_height, &rgb)
    }
}

/// Encodes an RGB8 buffer as PNG (deterministic: same pixels, same bytes).
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .context("preview: PNG encoding")?;
    Ok(out)
}

/// Google's turbo colour map at `t` in [0, 1] (clamped): the polynomial fit of Mikhailov (2019).
pub fn turbo(t: f64) -> [u8; 3] {
    let x = t.clamp(0.0, 1.0);
    let poly = |c: [f64; 6]| c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
    let r = poly([0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943]);
    let g = poly([0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604]);
    let b = poly([0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973]);
    let q = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_runs_blue_to_red() {
        // Turbo runs dark blue → blue → green → yellow → red → dark red.
        let near = turbo(0.15);
        let far = turbo(0.9);
        assert!(near[2] > near[0], "near end is bluish: {near:?}");
        assert!(far[0] > far[2], "far end is reddish: {far:?}");
        assert_eq!(turbo(-1.0), turbo(0.0));
        assert_eq!(turbo(2.0), turbo(1.0));
    }

    #[test]
    fn depth_png_blackens_invalid_pixels() {
        let p = ScenePreview {
            depth_width: 2,
            depth_height: 2,
            depth_mm: vec![0, 500, 1000, 1500],
            ..ScenePreview::default()
        };
        let png = p.depth_png().expect("png");
        let img = image::load_from_memory(&png).expect("decode").to_rgb8();
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
        assert_ne!(img.get_pixel(1, 0).0, [0, 0, 0]);
        assert_eq!(p.depth_png().expect("png"), png, "deterministic");
        let bad = ScenePreview { depth_width: 3, ..p };
        assert!(bad.depth_png().is_err());
    }
}
