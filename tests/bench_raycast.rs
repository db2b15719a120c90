//! `lychee-sim bench raycast` on the Open3D benchmark files (`$LYCHEE_SIM_BENCH_DATA`; not part of the
//! repository, see README, "Two commands on a fresh machine"): the JSON line of each camera and its hit count against Open3D's; plus the one-line errors of bad
//! camera files. Skipped, with a message, where the bench data is absent; under `CI` that fails instead.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Open3D 0.20's `cast_rays` hit counts on `mesh200k.ply` (docs/benchmarks.md).
const OPEN3D_HITS: [(&str, usize, u64); 2] =
    [("kinect_nfov_640x576", 368_640, 114_777), ("hd_1280x720", 921_600, 233_856)];

/// The bench data folder (`$LYCHEE_SIM_BENCH_DATA`, else its usual place beside the checkout), by the rule of the detector
/// crate's reference tests: absent, the test skips with the reason, and under `CI` fails unless the run
/// declares it has none (`LYCHEE_SIM_BENCH_DATA=none`, set and printed by `.ci/run`).
fn data_dir() -> Option<PathBuf> {
    let d = match std::env::var_os("LYCHEE_SIM_BENCH_DATA") {
        Some(d) if d == "none" => {
            println!("skipped: this run declares no Open3D bench data (LYCHEE_SIM_BENCH_DATA=none)");
            return None;
        }
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/bench/data"),
    };
    if d.join("mesh200k.ply").is_file() && d.join("camera.json").is_file() {
        return Some(d);
    }
    assert!(std::env::var_os("CI").is_none(), "{} (mesh200k.ply, camera.json) is missing under CI", d.display());
    println!("skipped: {} (mesh200k.ply, camera.json) is absent", d.display());
    None
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lychee-sim")).args(args).output().expect("run lychee-sim")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn bench_raycast_matches_open3d_hit_counts() {
    let Some(d) = data_dir() else { return };
    // The two pure-Rust backends: parry's BVH and the packet BVH (the same hits, so the same mean distance).
    let mut mean_t = Vec::new();
    for backend in ["parry", "bvh"] {
        let o = run(&[
            "bench",
            "raycast",
            "--mesh",
            s(&d.join("mesh200k.ply")),
            "--camera",
            s(&d.join("camera.json")),
            "--backend",
            backend,
            "--runs",
            "1",
        ]);
        assert!(o.status.success(), "bench raycast failed: {}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8(o.stdout).expect("utf-8");
        let lines: Vec<serde_json::Value> =
            stdout.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"))).collect();
        assert_eq!(lines.len(), 2, "one line per camera: {stdout}");
        for (line, (cam, n_rays, o3d_hits)) in lines.iter().zip(OPEN3D_HITS) {
            assert_eq!(line["name"], format!("raycast_{cam}"));
            assert_eq!(line["backend"], backend);
            for key in ["median_s", "min_s", "rays_per_s"] {
                let x = line[key].as_f64().unwrap_or_else(|| panic!("`{key}` is not a number: {line}"));
                assert!(x.is_finite() && x > 0.0, "`{key}` = {x}");
            }
            assert_eq!(line["runs"], 1);
            assert_eq!(line["n_rays"], n_rays);
            assert!(line["threads"].as_u64().is_some_and(|t| t >= 1), "{line}");
            let n_hit = line["n_hit"].as_u64().expect("n_hit");
            let diff = n_hit.abs_diff(o3d_hits) as f64;
            assert!(diff <= 0.001 * o3d_hits as f64, "{backend} {cam}: {n_hit} hits, Open3D {o3d_hits}");
            mean_t.push((n_hit, line["mean_t_hit_m"].as_f64().expect("mean_t_hit_m")));
        }
    }
    assert_eq!(mean_t[..2], mean_t[2..], "parry and bvh differ in hits or distances");
}

#[test]
fn bench_raycast_bad_camera_files_are_one_line_errors() {
    let Some(d) = data_dir() else { return };
    let dir = std::env::temp_dir().join(format!("lychee-sim-bench-raycast-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let kinect =
        r#""kinect_nfov_640x576": {"width": 640, "height": 576, "fx": 417.0, "fy": 452.0, "cx": 320.0, "cy": 288.0}"#;
    let no_fx = r#""kinect_nfov_640x576": {"width": 640, "height": 576, "fy": 452.0, "cx": 320.0, "cy": 288.0}"#;
    let cases = [
        ("malformed.json", "{\"cameras\": {".to_string(), "malformed JSON"),
        ("missing.json", format!("{{\"cameras\": {{{kinect}}}}}"), "no camera `hd_1280x720`"),
        ("field.json", format!("{{\"cameras\": {{{no_fx}}}}}"), "lacks a numeric `fx`"),
    ];
    for (name, text, want) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        let o = run(&["bench", "raycast", "--mesh", s(&d.join("mesh200k.ply")), "--camera", s(&p), "--runs", "1"]);
        assert!(!o.status.success(), "{name} must fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{name}: stderr lacks `{want}`: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: not one line: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
