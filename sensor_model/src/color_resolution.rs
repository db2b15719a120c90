//! The Azure Kinect DK colour camera's resolutions and the SDK's rule for deriving each one's intrinsics
//! from the one colour calibration.
//!
//! The factory calibration of the colour camera is stored normalised by a 4:3 calibration image. A 4:3 mode
//! (1536p, 3072p) uses that image whole, scaled to its size; a 16:9 mode is the 4:3 image of the same width,
//! cropped vertically by `(H_cal − H)/2` at the top and bottom: 720p is 1280×960 cropped by (0, 120), 1080p is
//! 1920×1440 cropped by (0, 180) \[spec\], and 1440p (2560×1920, (0, 240)) and 2160p (3840×2880, (0, 360)) follow
//! the same rule. Then `fx = fx_n·W_cal`, `cx = cx_n·W_cal − crop_x − 0.5`
//! ([`crate::NormalisedIntrinsics::to_lens`]).

use serde::{Deserialize, Serialize};

/// A colour camera resolution of the Azure Kinect DK.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ColorResolution {
    /// 1280×720 (16:9), the default.
    #[default]
    #[serde(rename = "720p")]
    R720p,
    /// 1920×1080 (16:9).
    #[serde(rename = "1080p")]
    R1080p,
    /// 2560×1440 (16:9).
    #[serde(rename = "1440p")]
    R1440p,
    /// 2048×1536 (4:3).
    #[serde(rename = "1536p")]
    R1536p,
    /// 3840×2160 (16:9).
    #[serde(rename = "2160p")]
    R2160p,
    /// 4096×3072 (4:3).
    #[serde(rename = "3072p")]
    R3072p,
}

impl ColorResolution {
    /// Every colour resolution, smallest first.
    pub const ALL: [ColorResolution; 6] = [
        ColorResolution::R720p,
        ColorResolution::R1080p,
        ColorResolution::R1440p,
        ColorResolution::R1536p,
        ColorResolution::R2160p,
        ColorResolution::R3072p,
    ];

    /// The names [`Self::from_name`] accepts, for error messages.
    pub const NAMES: &'static str = "720p, 1080p, 1440p, 1536p, 2160p, 3072p";

    /// The resolution's name on the command line, in scenarios and in `calibration.json` (`720p`, …).
    pub fn name(self) -> &'static str {
        match self {
            ColorResolution::R720p => "720p",
            ColorResolution::R1080p => "1080p",
            ColorResolution::R1440p => "1440p",
            ColorResolution::R1536p => "1536p",
            ColorResolution::R2160p => "2160p",
            ColorResolution::R3072p => "3072p",
        }
    }

    /// Parses [`Self::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }

    /// Image size `[width, height]`, pixels.
    pub fn resolution_px(self) -> [u32; 2] {
        match self {
            ColorResolution::R720p => [1280, 720],
            ColorResolution::R1080p => [1920, 1080],
            ColorResolution::R1440p => [2560, 1440],
            ColorResolution::R1536p => [2048, 1536],
            ColorResolution::R2160p => [3840, 2160],
            ColorResolution::R3072p => [4096, 3072],
        }
    }

    /// Whether the image is 4:3 (the whole calibration image) rather than a 16:9 crop of it.
    pub fn is_four_by_three(self) -> bool {
        let [w, h] = self.resolution_px();
        3 * w == 4 * h
    }

    /// Size `[W_cal, H_cal]` of the 4:3 calibration image this resolution's intrinsics are scaled to: the
    /// image's own width and `3/4` of it, pixels.
    pub fn calibration_size_px(self) -> [u32; 2] {
        let [w, _] = self.resolution_px();
        [w, w / 4 * 3]
    }

    /// Crop `[crop_x, crop_y]` from the calibration image to this resolution's image, pixels: `(0, 0)` for the
    /// 4:3 modes, half the height difference at the top for the 16:9 modes.
    pub fn crop_px(self) -> [u32; 2] {
        let [_, h] = self.resolution_px();
        let [_, h_cal] = self.calibration_size_px();
        [0, (h_cal - h) / 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crops_follow_the_sdk_rule_and_names_round_trip() {
        let expected = [
            (ColorResolution::R720p, [1280, 960], [0, 120]),
            (ColorResolution::R1080p, [1920, 1440], [0, 180]),
            (ColorResolution::R1440p, [2560, 1920], [0, 240]),
            (ColorResolution::R1536p, [2048, 1536], [0, 0]),
            (ColorResolution::R2160p, [3840, 2880], [0, 360]),
            (ColorResolution::R3072p, [4096, 3072], [0, 0]),
        ];
        for (r, cal, crop) in expected {
            assert_eq!(r.calibration_size_px(), cal, "{}", r.name());
            assert_eq!(r.crop_px(), crop, "{}", r.name());
            assert_eq!(ColorResolution::from_name(r.name()), Some(r));
            assert_eq!(serde_json::to_string(&r).expect("json"), format!("\"{}\"", r.name()));
            assert!(ColorResolution::NAMES.contains(r.name()));
        }
        assert_eq!(ColorResolution::from_name("4k"), None);
        assert_eq!(ColorResolution::default(), ColorResolution::R720p);
    }
}
