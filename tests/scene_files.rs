//! `lychee-sim scene` writes the documented file contract: scene.ply with per-face label + instance,
//! targets.json and views.json, consistent with each other.

use std::process::Command;

#[test]
fn scene_command_writes_the_contract() {
    let dir = std::env::temp_dir().join(format!("lychee-sim-test-{}-scene", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_lychee-sim"))
        .args(["scene", "--seed", "3", "--occlusion", "slight", "--out"])
        .arg(&dir)
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let ply = std::fs::read(dir.join("scene.ply")).expect("scene.ply");
    let end = ply.windows(11).position(|w| w == b"end_header\n").expect("PLY header") + 11;
    let header = String::from_utf8_lossy(&ply[..end]);
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    assert!(header.contains("property int label") && header.contains("property int instance"));
    let count = |name: &str| -> usize {
        header
            .lines()
            .find_map(|l| l.strip_prefix(&format!("element {name} ")))
            .and_then(|n| n.parse().ok())
            .expect("element count")
    };
    let (nv, nf) = (count("vertex"), count("face"));
    // vertex: 3 floats; face: uchar + 3 int + label + instance + 3 uchar.
    assert_eq!(ply.len() - end, nv * 12 + nf * (1 + 12 + 4 + 4 + 3));
    let mut instances_with_label = std::collections::HashMap::new();
    for f in 0..nf {
        let at = end + nv * 12 + f * 24;
        let label = i32::from_le_bytes(ply[at + 13..at + 17].try_into().expect("4 bytes"));
        let instance = i32::from_le_bytes(ply[at + 17..at + 21].try_into().expect("4 bytes"));
        assert!((0..=6).contains(&label));
        instances_with_label.insert(instance, label);
    }

    let targets: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("targets.json")).expect("targets")).expect("targets.json");
    let targets = targets.as_array().expect("array");
    assert!((2..=6).contains(&targets.len()));
    assert_eq!(targets.iter().filter(|t| t["primary"] == true).count(), 1);
    for t in targets {
        for k in [
            "id",
            "picking_point",
            "stem_axis",
            "cut_segment",
            "mfbb_radius_m",
            "mfbb_instance",
            "occlusion_ratio",
            "occlusion_level",
            "visible_fraction_per_view",
        ] {
            assert!(t.get(k).is_some(), "target lacks `{k}`");
        }
        let mfbb = t["mfbb_instance"].as_i64().expect("int") as i32;
        assert_eq!(instances_with_label.get(&mfbb), Some(&3), "mfbb_instance must name MFBB faces");
        assert_eq!(t["visible_fraction_per_view"].as_array().map(|a| a.len()), Some(3));
    }
    let primary = targets.iter().find(|t| t["primary"] == true).expect("primary");
    assert_eq!(primary["occlusion_level"], "slight");

    let views: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("views.json")).expect("views")).expect("views.json");
    let views = views.as_array().expect("array");
    assert_eq!(views.len(), 3);
    for v in views {
        for k in [
            "base_from_depth",
            "width",
            "height",
            "fx",
            "fy",
            "cx",
            "cy",
            "k1",
            "k6",
            "p1",
            "p2",
            "min_range_m",
            "max_range_m",
        ] {
            assert!(v.get(k).is_some(), "view lacks `{k}`");
        }
        assert_eq!(v["width"], 640);
        assert_eq!(v["height"], 576);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_level_is_a_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_lychee-sim"))
        .args(["scene", "--seed", "1", "--occlusion", "medium", "--out", "/nonexistent/never"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("medium") && err.trim().lines().count() == 1, "{err}");
}

/// Without the `rerun` feature, `--rerun` fails before any work with one line naming the feature, and writes
/// nothing (`tests/rerun_recording.rs` covers the feature's build).
#[cfg(not(feature = "rerun"))]
#[test]
fn rerun_without_the_feature_is_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("lychee-sim-test-{}-scene-rerun", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rrd = dir.with_extension("rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_lychee-sim"))
        .args(["scene", "--seed", "3", "--out"])
        .arg(&dir)
        .arg("--rerun")
        .arg(&rrd)
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features rerun") && err.trim().lines().count() == 1, "{err}");
    assert!(!dir.exists() && !rrd.exists());
}
