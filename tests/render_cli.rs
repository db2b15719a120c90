//! `lychee-sim render` with the sensor options: the passive-IR mode, the colour resolutions and a device drawn
//! by seed, plus the one-line errors of unknown names.

use std::path::Path;

#[path = "common/cli.rs"]
mod cli;
use cli::{ok, run, s, tmp};

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).expect("JSON")
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().expect("number")
}

#[test]
fn render_passive_ir_colour_resolutions_and_device_seeds() {
    let d = tmp("modes");
    let scene = d.join("scene");
    ok(&["scene", "--seed", "3", "--occlusion", "unobstructed", "--out", s(&scene)]);

    // Passive IR: no depth, an IR image of the ambient light, no point cloud.
    let passive = d.join("passive");
    let o = ok(&["render", "--scene", s(&scene), "--mode", "passive-ir", "--noise", "indoor", "--out", s(&passive)]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("ir.png") && !stdout.contains("points.ply"), "{stdout}");
    assert!(!passive.join("points.ply").exists());
    let depth = image::open(passive.join("depth.png")).expect("depth.png").into_luma16();
    assert_eq!(depth.dimensions(), (1024, 1024));
    assert!(depth.as_raw().iter().all(|&v| v == 0), "passive IR writes no depth");
    let ir = image::open(passive.join("ir.png")).expect("ir.png").into_luma16();
    assert_eq!(ir.dimensions(), (1024, 1024));
    let lit = ir.as_raw().iter().filter(|&&v| v > 0).count();
    assert!(lit > 1024 * 1024 / 4, "only {lit} pixels see ambient light");
    let cal = json(&passive.join("calibration.json"));
    assert_eq!(cal["depth_mode"], "passive-ir");
    assert_eq!((f(&cal["min_range_m"]), f(&cal["max_range_m"])), (0.0, 0.0));

    // A 1080p colour camera on the device of seed 7: calibration.json and intrinsic.json say so, and agree.
    let run_1080p = |out: &Path| {
        ok(&["render", "--scene", s(&scene), "--color-resolution", "1080p", "--device-seed", "7", "--out", s(out)]);
    };
    let (a, b) = (d.join("seed7a"), d.join("seed7b"));
    run_1080p(&a);
    run_1080p(&b);
    let color = image::open(a.join("color.png")).expect("color.png").into_rgb8();
    assert_eq!(color.dimensions(), (1920, 1080));
    assert!(a.join("points.ply").exists());
    let cal = json(&a.join("calibration.json"));
    assert_eq!(cal["color_resolution"], "1080p");
    assert_eq!(cal["depth_mode"], "nfov-unbinned");
    let c = &cal["color_camera"];
    assert_eq!((c["width_px"].as_u64(), c["height_px"].as_u64()), (Some(1920), Some(1080)));
    assert!((904.0..=918.0).contains(&f(&c["fx_px"])) && (953.0..=959.0).contains(&f(&c["cx_px"])), "{c}");
    assert!((543.0..=555.0).contains(&f(&c["cy_px"])), "{c}");
    let intrinsic = json(&a.join("intrinsic.json"));
    let m: Vec<f64> = intrinsic["intrinsic_matrix"].as_array().expect("matrix").iter().map(f).collect();
    let dc = &cal["depth_camera"];
    assert_eq!((m[0], m[4], m[6], m[7]), (f(&dc["fx_px"]), f(&dc["fy_px"]), f(&dc["cx_px"]), f(&dc["cy_px"])));
    assert_eq!(intrinsic["width"].as_u64(), Some(640));
    for name in ["calibration.json", "depth.png", "color.png"] {
        assert_eq!(std::fs::read(a.join(name)).ok(), std::fs::read(b.join(name)).ok(), "{name} differs between runs");
    }

    // Another seed is another device; no seed is the reference device, whose file has no colour-resolution key.
    let (other, reference) = (d.join("seed8"), d.join("reference"));
    ok(&["render", "--scene", s(&scene), "--color-resolution", "1080p", "--device-seed", "8", "--out", s(&other)]);
    ok(&["render", "--scene", s(&scene), "--out", s(&reference)]);
    let cal8 = json(&other.join("calibration.json"));
    assert_ne!(cal8["depth_camera"]["fx_px"], dc["fx_px"]);
    let reference_text = std::fs::read_to_string(reference.join("calibration.json")).expect("calibration.json");
    assert!(!reference_text.contains("color_resolution"), "a 720p file keeps the keys it always had");
    let reference_cal: serde_json::Value = serde_json::from_str(&reference_text).expect("JSON");
    assert_eq!(reference_cal["depth_camera"]["fx_px"].as_f64(), Some(504.5));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn render_names_unknown_modes_and_resolutions() {
    let d = tmp("errors");
    let pose = d.join("pose.json");
    std::fs::write(&pose, r#"{"base_from_depth": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#).expect("pose");
    let mesh = d.join("missing.ply");
    for (args, expected) in [
        (vec!["--mode", "nfov"], "passive-ir"),
        (vec!["--color-resolution", "4k"], "1536p"),
        (vec!["--mode", "passive-ir", "--noise", "none"], "ambient"),
    ] {
        let out = d.join("out");
        let mut all = vec!["render", "--mesh", s(&mesh), "--pose", s(&pose), "--out", s(&out)];
        all.extend(args.iter().copied());
        let o = run(&all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && stderr.contains(expected), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?} wrote output");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_camera_inside_a_leaf_fails_clearly_and_writes_nothing() {
    let dir = tmp("inside-leaf");
    // A leaf 5 cm in front of the lens fills the whole view, below the 0.5 m minimum range.
    let leaf = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
element face 2\nproperty list uchar int vertex_indices\nend_header\n-0.5 -0.5 0.05\n0.5 -0.5 0.05\n0.5 0.5 0.05\n-0.5 0.5 0.05\n3 0 1 2\n3 0 2 3\n";
    std::fs::write(dir.join("leaf.ply"), leaf).expect("mesh");
    std::fs::write(dir.join("pose.json"), "{\"base_from_depth\": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}")
        .expect("pose");
    let out = dir.join("out");
    let o = run(&["render", "--mesh", s(&dir.join("leaf.ply")), "--pose", s(&dir.join("pose.json")), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "succeeded");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("no valid depth pixel") && err.contains("nothing written"), "{err}");
    assert!(!out.exists() || std::fs::read_dir(&out).expect("list").next().is_none(), "files were written");
    let _ = std::fs::remove_dir_all(&dir);
}
