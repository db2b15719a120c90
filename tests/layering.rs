//! ARCHITECTURE.md's layering, checked: `detector` and `learned` (the real-robot stack) depend on none of the
//! simulator crates, `learned` sits on `detector` and never the other way, the simulator crates depend only on
//! the ones the table allows, and the foundation `interchange` on none of ours.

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
fn robot_stack_depends_on_no_simulator_crate() {
    for krate in ["detector", "detector/learned"] {
        let deps = deps_of(krate);
        for sim in ["scenes", "sensor_model", "sim"] {
            assert!(!deps.iter().any(|d| d == sim), "{krate} must not depend on {sim}");
        }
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
        ("detector/learned", vec!["interchange", "detector"]),
    ];
    for (krate, ok) in allowed {
        for d in deps_of(krate) {
            if ["interchange", "scenes", "sensor_model", "sim", "detector", "learned"].contains(&d.as_str()) {
                assert!(ok.contains(&d.as_str()), "{krate} may not depend on {d}");
            }
        }
    }
}
