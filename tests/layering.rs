//! ARCHITECTURE.md's layering, checked: `detector` (the real-robot stack) depends on none of the simulator crates,
//! the simulator crates only on the ones the table allows, and the foundation `interchange` on none of ours.

fn deps_of(krate: &str) -> Vec<String> {
    let path = format!("{}/{krate}/Cargo.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("crate manifest");
    let manifest: toml::Table = toml::from_str(&text).expect("valid manifest");
    let mut names = Vec::new();
    for section in ["dependencies", "dev-dependencies", "build-dependencies"] {
        if let Some(t) = manifest.get(section).and_then(|v| v.as_table()) {
            names.extend(t.keys().cloned());
        }
    }
    names
}

#[test]
fn detector_depends_on_no_simulator_crate() {
    let deps = deps_of("detector");
    for sim in ["scenes", "sensor_model", "sim"] {
        assert!(!deps.iter().any(|d| d == sim), "detector must not depend on {sim}");
    }
}

#[test]
fn simulator_crates_follow_the_table() {
    let allowed = [
        ("interchange", vec![]),
        ("scenes", vec!["interchange"]),
        ("sensor_model", vec!["interchange", "scenes"]),
        ("sim", vec!["interchange", "scenes", "sensor_model"]),
        ("detector", vec!["interchange"]),
    ];
    for (krate, ok) in allowed {
        for d in deps_of(krate) {
            if ["interchange", "scenes", "sensor_model", "sim", "detector"].contains(&d.as_str()) {
                assert!(ok.contains(&d.as_str()), "{krate} may not depend on {d}");
            }
        }
    }
}
