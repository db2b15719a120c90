//! The colour filter of the paper's eq. (2), and an HSV variant.

use serde::{Deserialize, Serialize};

use crate::error::DetectorError;
use crate::point_cloud::PointCloud;

/// Colour filter, eq. (2): keep a point when `R_s > σ1` and `G_s ≤ σ2`, channels normalised to 0..1 (value / 255).
///
/// It removes leaves and other green material and keeps the red fruit and the brownish stems.
///
/// Its keys are spelled as a scenario's `[pipeline]` table spells them (`color_sigma1_red`,
/// `color_sigma2_green`), where [`crate::PipelineConfig`] flattens it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ColorFilter {
    /// σ1: a point is kept only when its normalised red channel is strictly above this.
    #[serde(rename = "color_sigma1_red")]
    pub sigma1_red: f32,
    /// σ2: a point is kept only when its normalised green channel is at most this.
    #[serde(rename = "color_sigma2_green")]
    pub sigma2_green: f32,
}

impl Default for ColorFilter {
    /// σ1 = 0.35, σ2 = 0.45, the bench manifest's rule.
    fn default() -> Self {
        Self { sigma1_red: 0.35, sigma2_green: 0.45 }
    }
}

impl ColorFilter {
    /// Whether a point of colour `rgb` (sRGB 0..255) passes eq. (2).
    pub fn keep(&self, rgb: [u8; 3]) -> bool {
        let red = f32::from(rgb[0]) / 255.0;
        let green = f32::from(rgb[1]) / 255.0;
        red > self.sigma1_red && green <= self.sigma2_green
    }

    /// The points that pass, and their indices in `cloud` (ascending).
    pub fn apply(&self, cloud: &PointCloud) -> (PointCloud, Vec<usize>) {
        let indices: Vec<usize> =
            cloud.colors.iter().enumerate().filter(|(_, &c)| self.keep(c)).map(|(i, _)| i).collect();
        (cloud.select(&indices), indices)
    }
}

/// An HSV colour filter: keep a point whose hue lies in `[hue_min_deg, hue_max_deg]` and whose saturation and
/// value are at least `sat_min` and `val_min`.
///
/// HSV is computed from the sRGB bytes as they are (no linearisation), the usual hexcone model:
/// `V = max(R, G, B)`, `S = (max − min) / max` (0 for black), both in 0..1, and the hue in degrees, `[0, 360)`
/// (red 0°, yellow 60°, green 120°, cyan 180°, blue 240°, magenta 300°); a grey (`S = 0`) has hue 0°.
///
/// Hue bounds are in degrees within `0..=360`. When `hue_min_deg > hue_max_deg` the range wraps through 0°:
/// `340..20` keeps hues ≥ 340° or ≤ 20° (the reds). `0..360` keeps every hue. All bounds are inclusive.
///
/// ```
/// use detector::HsvFilter;
/// let reds = HsvFilter { hue_min_deg: 340.0, hue_max_deg: 20.0, sat_min: 0.4, val_min: 0.3 };
/// assert!(reds.keep([200, 40, 50])); // ripe lychee, hue ≈ 356°
/// assert!(!reds.keep([60, 140, 50])); // leaf, hue ≈ 113°
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HsvFilter {
    /// Lower hue bound, degrees (0..=360).
    pub hue_min_deg: f32,
    /// Upper hue bound, degrees (0..=360); below `hue_min_deg` the range wraps through 0°.
    pub hue_max_deg: f32,
    /// Minimum saturation, 0..1.
    pub sat_min: f32,
    /// Minimum value (brightness), 0..1.
    pub val_min: f32,
}

/// Hue (degrees, `[0, 360)`), saturation and value (0..1) of an sRGB colour, hexcone model.
pub fn rgb_to_hsv(rgb: [u8; 3]) -> (f32, f32, f32) {
    let [r, g, b] = rgb.map(|c| f32::from(c) / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let sat = if max > 0.0 { delta / max } else { 0.0 };
    if delta == 0.0 {
        return (0.0, sat, max);
    }
    let sector = if max == r {
        ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        (b - r) / delta + 2.0
    } else {
        (r - g) / delta + 4.0
    };
    // rem_euclid can round up to exactly 6.0 for tiny negative inputs: keep the hue below 360.
    let hue = (60.0 * sector) % 360.0;
    (hue, sat, max)
}

impl HsvFilter {
    /// Checks the bounds: hues within 0..=360, saturation and value within 0..=1, all finite.
    pub fn validate(&self) -> Result<(), DetectorError> {
        for (name, value, hi) in [
            ("hue_min_deg", self.hue_min_deg, 360.0),
            ("hue_max_deg", self.hue_max_deg, 360.0),
            ("sat_min", self.sat_min, 1.0),
            ("val_min", self.val_min, 1.0),
        ] {
            if !(0.0..=hi).contains(&value) {
                return Err(DetectorError::InvalidParameter {
                    name,
                    value: value.to_string(),
                    reason: if hi == 1.0 { "must be within 0..=1" } else { "must be within 0..=360 degrees" },
                });
            }
        }
        Ok(())
    }

    /// Whether a point of colour `rgb` (sRGB 0..255) passes.
    pub fn keep(&self, rgb: [u8; 3]) -> bool {
        let (hue, sat, val) = rgb_to_hsv(rgb);
        let hue_ok = if self.hue_min_deg <= self.hue_max_deg {
            hue >= self.hue_min_deg && hue <= self.hue_max_deg
        } else {
            hue >= self.hue_min_deg || hue <= self.hue_max_deg
        };
        hue_ok && sat >= self.sat_min && val >= self.val_min
    }

    /// The points that pass, and their indices in `cloud` (ascending).
    pub fn apply(&self, cloud: &PointCloud) -> (PointCloud, Vec<usize>) {
        let indices: Vec<usize> =
            cloud.colors.iter().enumerate().filter(|(_, &c)| self.keep(c)).map(|(i, _)| i).collect();
        (cloud.select(&indices), indices)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn keeps_red_and_brown_drops_green_and_dark() {
        let f = ColorFilter::default();
        assert!(f.keep([200, 40, 50])); // ripe lychee
        assert!(f.keep([140, 90, 60])); // lit stem
        assert!(!f.keep([60, 140, 50])); // leaf
        assert!(!f.keep([80, 20, 20])); // too dark: R_s = 0.31
        assert!(!f.keep([230, 200, 190])); // too much green
                                           // Boundaries: R_s must be strictly above σ1, G_s may equal σ2 (within u8 resolution).
        assert!(!f.keep([89, 0, 0])); // 89/255 = 0.349
        assert!(f.keep([90, 0, 0]));
        assert!(f.keep([255, 114, 0])); // 114/255 = 0.447
        assert!(!f.keep([255, 115, 0])); // 0.451
    }

    #[test]
    fn apply_returns_kept_indices() {
        let mut cloud = PointCloud::new();
        for (i, c) in [[200, 40, 50], [60, 140, 50], [150, 30, 40]].into_iter().enumerate() {
            cloud.push(Vec3::splat(i as f32), c);
        }
        let (kept, idx) = ColorFilter::default().apply(&cloud);
        assert_eq!(idx, vec![0, 2]);
        assert_eq!(kept.positions, vec![Vec3::splat(0.0), Vec3::splat(2.0)]);
    }

    #[test]
    fn hsv_of_primaries_and_greys() {
        let close = |rgb: [u8; 3], h: f32, s: f32, v: f32| {
            let (hh, ss, vv) = rgb_to_hsv(rgb);
            assert!((hh - h).abs() < 0.01 && (ss - s).abs() < 1e-6 && (vv - v).abs() < 1e-6, "{rgb:?}: {hh} {ss} {vv}");
        };
        close([255, 0, 0], 0.0, 1.0, 1.0);
        close([255, 255, 0], 60.0, 1.0, 1.0);
        close([0, 255, 0], 120.0, 1.0, 1.0);
        close([0, 255, 255], 180.0, 1.0, 1.0);
        close([0, 0, 255], 240.0, 1.0, 1.0);
        close([255, 0, 255], 300.0, 1.0, 1.0);
        close([255, 0, 1], 359.7647, 1.0, 1.0);
        close([128, 64, 0], 30.0, 1.0, 128.0 / 255.0);
        close([0, 0, 0], 0.0, 0.0, 0.0);
        close([90, 90, 90], 0.0, 0.0, 90.0 / 255.0);
        for r in (0..=255).step_by(5) {
            for g in (0..=255).step_by(15) {
                for b in (0..=255).step_by(15) {
                    let (h, s, v) = rgb_to_hsv([r as u8, g as u8, b as u8]);
                    assert!((0.0..360.0).contains(&h) && (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&v));
                }
            }
        }
    }

    #[test]
    fn hsv_filter_wraps_and_bounds_are_inclusive() {
        let reds = HsvFilter { hue_min_deg: 340.0, hue_max_deg: 20.0, sat_min: 0.4, val_min: 0.3 };
        assert!(reds.validate().is_ok());
        assert!(reds.keep([200, 40, 50])); // ripe lychee, hue ≈ 356°
        assert!(reds.keep([200, 60, 40])); // orange-red, hue ≈ 7.5°
        assert!(!reds.keep([60, 140, 50])); // leaf
        assert!(!reds.keep([200, 120, 40])); // hue 30°: outside
        assert!(!reds.keep([60, 10, 10])); // too dark: V = 0.235
        assert!(!reds.keep([200, 150, 150])); // too pale: S = 0.25
        assert!(!reds.keep([128, 128, 128])); // grey: S = 0
                                              // Inclusive bounds: pure yellow at exactly 60°, full saturation 1.0, value 1.0.
        let yellow = HsvFilter { hue_min_deg: 60.0, hue_max_deg: 60.0, sat_min: 1.0, val_min: 1.0 };
        assert!(yellow.keep([255, 255, 0]) && !yellow.keep([254, 255, 0]));
        let all = HsvFilter { hue_min_deg: 0.0, hue_max_deg: 360.0, sat_min: 0.0, val_min: 0.0 };
        assert!(all.keep([0, 0, 0]) && all.keep([1, 2, 3]) && all.keep([255, 0, 1]));

        let mut cloud = PointCloud::new();
        for (i, c) in [[60, 140, 50], [200, 40, 50], [10, 10, 200], [220, 30, 30]].into_iter().enumerate() {
            cloud.push(Vec3::splat(i as f32), c);
        }
        let (kept, idx) = reds.apply(&cloud);
        assert_eq!(idx, vec![1, 3]);
        assert_eq!(kept.colors, vec![[200, 40, 50], [220, 30, 30]]);

        for bad in [
            HsvFilter { hue_min_deg: -1.0, ..reds },
            HsvFilter { hue_max_deg: 361.0, ..reds },
            HsvFilter { sat_min: 1.5, ..reds },
            HsvFilter { val_min: f32::NAN, ..reds },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
