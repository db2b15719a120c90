//! The shipped weights of every learned model keep their quality: the whole chain (scenes, captures, the
//! paper's pipeline, the network with its shipped threshold, eval's matching) on one fixed set of scenes must
//! reach an overall F1 of at least the model's floor. A broken or replaced checkpoint, or a change of the
//! simulator or the pipeline that quietly degrades what a network sees, fails here.

use std::process::Command;

/// Each model's floor on the overall F1 of the fixed scenes: no more than 0.05 below what its shipped weights
/// measure on them (docs/learned-detector.md), so that a regression of a few targets fails.
const FLOORS: [(&str, f64); 4] = [("fcaf3d-lychee", 0.83), ("fcaf3d", 0.61), ("tr3d", 0.2), ("votenet", 0.18)];

/// Run seed of the fixed scenes: not the default eval's 2023, so the floor is not measured on the scenes the
/// README's figures come from.
const SEED: &str = "4242";

#[test]
fn fcaf3d_lychee_keeps_its_f1_floor_on_the_fixed_scenes() {
    keeps_its_floor("fcaf3d-lychee");
}

#[test]
fn fcaf3d_keeps_its_f1_floor_on_the_fixed_scenes() {
    keeps_its_floor("fcaf3d");
}

#[test]
fn tr3d_keeps_its_f1_floor_on_the_fixed_scenes() {
    keeps_its_floor("tr3d");
}

#[test]
fn votenet_keeps_its_f1_floor_on_the_fixed_scenes() {
    keeps_its_floor("votenet");
}

/// Evaluates `model` with its shipped weights on the fixed scenes and checks its floor ([`FLOORS`]).
fn keeps_its_floor(model: &str) {
    let floor = FLOORS.iter().find(|(m, _)| *m == model).map(|&(_, f)| f).expect("a floor for every model");
    let root = env!("CARGO_MANIFEST_DIR");
    let paper = std::fs::read_to_string(format!("{root}/assets/scenarios/paper.toml")).expect("paper.toml");
    // The paper scenario, four scenes per level, one hand-eye calibration (the cost of a cold cache), aimed by
    // the oracle: the floor is the weights', and the approach's misses (`not_aimed`) are no detector's doing.
    let scenario = paper
        .replace("scenes_per_level = 30", "scenes_per_level = 4")
        .replace("calibrations = 3", "calibrations = 1")
        .replace("aim = \"approach\"", "aim = \"oracle\"");
    assert!(
        scenario.contains("scenes_per_level = 4")
            && scenario.contains("calibrations = 1")
            && scenario.contains("aim = \"oracle\""),
        "paper.toml changed shape"
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("floor.toml");
    std::fs::write(&file, scenario).expect("write scenario");
    let out = dir.path().join("out");
    let run = Command::new(env!("CARGO_BIN_EXE_lychee-sim"))
        .args(["eval", "--detector", model, "--no-progress", "--seed", SEED, "--scenario"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .env("LYCHEE_SIM_CACHE_DIR", dir.path().join("cache"))
        .output()
        .expect("run lychee-sim");
    assert!(run.status.success(), "eval failed: {}", String::from_utf8_lossy(&run.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report.json")).expect("JSON");
    let overall = &report["overall"];
    let f1 = overall["f1"].as_f64().expect("overall.f1");
    let targets = overall["targets"].as_u64().expect("overall.targets");
    eprintln!(
        "{model} on {} fixed scenes: {targets} targets, TP {} FP {} FN {}, F1 {f1:.3}",
        report["scenes"], overall["tp"], overall["fp"], overall["fn"]
    );
    assert!(targets >= 20, "only {targets} scored targets: too few to hold a floor");
    assert!(
        f1 >= floor,
        "{model}: overall F1 {f1:.3} fell below the floor {floor} (TP {} FP {} FN {})",
        overall["tp"],
        overall["fp"],
        overall["fn"]
    );
}
