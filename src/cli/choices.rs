//! The command line's closed choices, parsed by the library's own types and names, so `--help` lists them, a
//! wrong value is refused while parsing, and no list of names is written twice.

use clap::builder::{PossibleValuesParser, TypedValueParser};

/// A clap parser for a library enum: `all` its values, `name` the library's name of each (the name scenarios
/// and files use).
pub fn library_enum<T>(all: &'static [T], name: fn(T) -> &'static str) -> impl TypedValueParser<Value = T>
where
    T: Copy + Send + Sync + 'static,
{
    PossibleValuesParser::new(all.iter().map(|&value| name(value))).try_map(move |given: String| {
        all.iter().copied().find(|&value| name(value) == given).ok_or_else(|| format!("unknown value `{given}`"))
    })
}

/// A clap parser for a library's named presets, `names`: the name is checked and handed on as given, for the
/// library's `from_name` to build.
pub fn library_name(names: &'static [&'static str]) -> PossibleValuesParser {
    PossibleValuesParser::new(names)
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// The names the command line offers for `--ARG` of the subcommand at `path` (`["bench", "raycast"]`).
    fn offered(path: &[&str], arg: &str) -> Vec<String> {
        let mut command = super::super::Cli::command();
        for name in path {
            command = command.find_subcommand(name).unwrap_or_else(|| panic!("no subcommand {name}")).clone();
        }
        let arg = command.get_arguments().find(|a| a.get_id() == arg).unwrap_or_else(|| panic!("no --{arg}"));
        let names: Vec<String> = arg.get_possible_values().iter().map(|v| v.get_name().to_string()).collect();
        for default in arg.get_default_values() {
            assert!(names.iter().any(|n| n.as_str() == default), "--{arg}'s default {default:?} is not offered");
        }
        names
    }

    #[test]
    fn every_choice_is_a_name_the_library_parses() {
        let wind = offered(&["eval"], "wind");
        assert_eq!(wind.len(), sim::world::wind::WindPreset::ALL.len());
        assert!(wind.iter().all(|w| sim::world::wind::WindPreset::from_name(w).is_some()), "{wind:?}");
        let levels = offered(&["scene"], "occlusion");
        assert!(levels.iter().all(|l| scenes::OcclusionLevel::from_name(l).is_some()), "{levels:?}");
        assert!(!levels.iter().any(|l| l == "hidden"), "hidden is measured, never requested");
        let noise = offered(&["render"], "noise");
        assert!(noise.iter().all(|n| sensor_model::NoiseConfig::from_name(n).is_some()), "{noise:?}");
        let renderers = offered(&["render"], "renderer");
        assert_eq!(renderers.join(", "), sensor_model::RendererKind::NAMES);
        assert_eq!(offered(&["render"], "mode").join(", "), sensor_model::DepthMode::NAMES);
        assert_eq!(offered(&["render"], "color_resolution").join(", "), sensor_model::ColorResolution::NAMES);
        for path in [&["bench", "raycast"][..], &["bench", "capture"][..]] {
            assert_eq!(offered(path, "backend").join(", "), scenes::RaycastBackend::NAMES);
        }
        let presets = offered(&["train"], "preset");
        assert!(presets.iter().all(|p| learned::fcaf3d::Fcaf3dConfig::preset(p).is_ok()), "{presets:?}");
        assert_eq!(offered(&["detect"], "detector"), lychee_sim::detectors::BUILT_IN_NAMES);
    }
}
