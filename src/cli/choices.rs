//! The command line's closed choices as `ValueEnum`s, so `--help` lists them and a wrong value is refused
//! while parsing. Each value's name is the name the library parses (`from_name`), checked by the tests below.

use clap::ValueEnum;

/// The name clap shows and parses for `value`, which is also the library's name for it.
pub fn name(value: &impl ValueEnum) -> String {
    value.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default()
}

/// `--wind`: the sway preset between the captures and the cut.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Wind {
    Calm,
    Breeze,
    Gusty,
}

/// `--occlusion`: the requested level of the primary target (`hidden` is measured, never requested).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Level {
    Unobstructed,
    Slight,
    Severe,
}

impl Level {
    /// The scene generator's level.
    pub fn occlusion_level(self) -> scenes::OcclusionLevel {
        match self {
            Level::Unobstructed => scenes::OcclusionLevel::Unobstructed,
            Level::Slight => scenes::OcclusionLevel::Slight,
            Level::Severe => scenes::OcclusionLevel::Severe,
        }
    }
}

/// `--noise`: the sensor-noise preset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Noise {
    /// Exact geometry.
    None,
    Indoor,
    Sunlight,
}

/// `--renderer`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Renderer {
    /// The ray caster (parry, CPU).
    Raycast,
    /// The rasteriser (Vulkan; lavapipe without a GPU).
    Wgpu,
}

/// `--backend`: the ray caster's backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// parry3d's BVH, one ray at a time (the reference).
    Parry,
    /// obvhs BVH2, packets of up to 64 rays; parry's hits.
    Bvh,
    /// Needs libembree3-3.
    Embree,
}

/// `--mode`: the depth mode (`passive-ir`: no depth, IR from ambient light only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DepthMode {
    NfovUnbinned,
    NfovBinned,
    WfovBinned,
    WfovUnbinned,
    PassiveIr,
}

/// `--color-resolution` (1536p and 3072p are 4:3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ColorResolution {
    #[value(name = "720p")]
    P720,
    #[value(name = "1080p")]
    P1080,
    #[value(name = "1440p")]
    P1440,
    #[value(name = "1536p")]
    P1536,
    #[value(name = "2160p")]
    P2160,
    #[value(name = "3072p")]
    P3072,
}

/// `--preset`: the learned detector's model size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// The documented light configuration for CPU training.
    Cpu,
    /// The paper's widths.
    Paper,
    /// FCAF3D's widths (layer 4 at 512).
    Fcaf3d,
}

/// `detect --detector`: the built-in detectors (`eval` also takes `cmd:"PROGRAM ARGS"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BuiltInDetector {
    Geometric,
    #[value(name = "fcaf3d-lychee")]
    Fcaf3dLychee,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names<T: ValueEnum>() -> Vec<String> {
        T::value_variants().iter().map(name).collect()
    }

    #[test]
    fn every_choice_is_a_name_the_library_parses() {
        for w in names::<Wind>() {
            assert!(sim::wind::WindPreset::from_name(&w).is_some(), "{w}");
        }
        for n in names::<Noise>() {
            assert!(sensor_model::NoiseConfig::from_name(&n).is_some(), "{n}");
        }
        for r in names::<Renderer>() {
            assert!(lychee_sim::render_cmd::RendererKind::from_name(&r).is_some(), "{r}");
        }
        for b in names::<Backend>() {
            assert!(sensor_model::RaycastBackend::from_name(&b).is_some(), "{b}");
        }
        assert_eq!(names::<DepthMode>().join(", "), sensor_model::DepthMode::NAMES);
        assert_eq!(names::<ColorResolution>().join(", "), sensor_model::ColorResolution::NAMES);
        for p in names::<Preset>() {
            assert!(learned::fcaf3d::Fcaf3dConfig::preset(&p).is_ok(), "{p}");
        }
        assert_eq!(names::<BuiltInDetector>(), ["geometric", lychee_sim::detectors::LEARNED_NAME]);
        for l in Level::value_variants() {
            assert_eq!(scenes::OcclusionLevel::from_name(&name(l)), Some(l.occlusion_level()));
        }
    }
}
