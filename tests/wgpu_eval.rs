//! `eval --renderer wgpu` end to end: the rasteriser renders every episode (on lavapipe where there is no
//! GPU), and its scores agree with the ray caster's within one TP and one FP at every level, on the same
//! scenes. Under `CI` a machine without a Vulkan adapter fails the test instead of skipping it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lychee-sim-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn eval(renderer: &str, out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lychee-sim"))
        .args(["eval", "--quick", "--no-progress", "--seed", "7", "--renderer", renderer, "--out"])
        .arg(out)
        .env("LYCHEE_SIM_CACHE_DIR", out.join("cache"))
        .output()
        .expect("run lychee-sim")
}

fn report(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("report.json")).expect("report.json");
    serde_json::from_str(&text).expect("report.json is JSON")
}

#[test]
fn wgpu_eval_scores_within_one_of_the_ray_caster_at_every_level() {
    let (ray_out, wgpu_out) = (out_dir("eval-raycast"), out_dir("eval-wgpu"));
    let wgpu = eval("wgpu", &wgpu_out);
    let stderr = String::from_utf8_lossy(&wgpu.stderr);
    if !wgpu.status.success() && stderr.contains("no wgpu adapter") {
        assert!(std::env::var_os("CI").is_none(), "CI has no Vulkan adapter (install mesa-vulkan-drivers): {stderr}");
        eprintln!("skipped: no Vulkan adapter on this machine ({stderr})");
        return;
    }
    assert!(wgpu.status.success(), "eval --renderer wgpu failed: {stderr}");
    let ray = eval("raycast", &ray_out);
    assert!(ray.status.success(), "eval --renderer raycast failed: {}", String::from_utf8_lossy(&ray.stderr));
    let (ray, wgpu) = (report(&ray_out), report(&wgpu_out));
    assert_eq!(wgpu["renderer"], "wgpu", "the report names its renderer");
    assert!(ray.get("renderer").is_none(), "the ray caster's report keeps its keys");
    assert_eq!(ray["scenes"], wgpu["scenes"]);
    for level in ["unobstructed", "slight", "severe"] {
        for count in ["tp", "fp"] {
            let (a, b) = (&ray["levels"][level][count], &wgpu["levels"][level][count]);
            let (a, b) = (a.as_i64().expect("count"), b.as_i64().expect("count"));
            assert!((a - b).abs() <= 1, "{level} {count}: ray caster {a}, wgpu {b}");
        }
        assert!(ray["levels"][level]["targets"].as_i64() > Some(0), "{level} has targets");
    }
    let _ = std::fs::remove_dir_all(&ray_out);
    let _ = std::fs::remove_dir_all(&wgpu_out);
}
