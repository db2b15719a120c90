//! `lychee-sim detect` on files, as a user with real captures would run it: a scene's three views rendered
//! into capture folders, stitched with the hand-eye report of `lychee-sim calibrate`, and a PLY cloud;
//! plus the one-line errors of bad input.

use std::path::Path;

#[path = "common/cli.rs"]
mod cli;
use cli::{ok, run, s, tmp};

fn detections(path: &Path) -> Vec<serde_json::Value> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).expect("detections.json")).expect("JSON");
    let arr = v.as_array().expect("detections.json is an array").clone();
    for d in &arr {
        for key in ["picking_point_in_base", "box_center_in_base", "box_size_m", "score"] {
            assert!(d.get(key).is_some(), "detection lacks `{key}`: {d}");
        }
    }
    arr
}

#[test]
fn stitched_capture_folders_find_the_primary_picking_point() {
    let d = tmp("stitch");
    let scene = d.join("scene");
    ok(&["scene", "--seed", "3", "--occlusion", "unobstructed", "--out", s(&scene)]);
    let mut views = Vec::new();
    for k in 0..3 {
        let v = d.join(format!("view{k}"));
        ok(&[
            "render",
            "--scene",
            s(&scene),
            "--view",
            &k.to_string(),
            "--noise",
            "indoor",
            "--seed",
            "5",
            "--out",
            s(&v),
        ]);
        for f in
            ["depth.png", "color.png", "ir.png", "calibration.json", "intrinsic.json", "flange_pose.json", "points.ply"]
        {
            assert!(v.join(f).exists(), "render did not write {f}");
        }
        views.push(v);
    }
    let cal = d.join("cal");
    ok(&["calibrate", "--poses", "8", "--seed", "4", "--out", s(&cal)]);
    let out = d.join("detections.json");
    let report = cal.join("handeye_report.json");
    let mut args = vec!["detect", "--hand-eye", s(&report), "--out", s(&out), "--input"];
    args.extend(views.iter().map(|v| s(v)));
    ok(&args);
    let dets = detections(&out);
    let targets: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scene.join("targets.json")).expect("targets")).expect("JSON");
    let primary = targets.as_array().expect("array").iter().find(|t| t["primary"] == true).expect("a primary target");
    let p: Vec<f64> =
        primary["picking_point"].as_array().expect("point").iter().map(|v| v.as_f64().expect("number")).collect();
    let nearest = dets
        .iter()
        .map(|d| {
            let q: Vec<f64> = d["picking_point_in_base"]
                .as_array()
                .expect("point")
                .iter()
                .map(|v| v.as_f64().expect("number"))
                .collect();
            ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt()
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        nearest < 0.02,
        "no detection within 2 cm of the unobstructed primary picking point (nearest {nearest:.3} m, {} detections)",
        dets.len()
    );

    // The same views without the hand-eye estimate: a clear error, no output.
    let out2 = d.join("no-hand-eye.json");
    let mut args = vec!["detect", "--out", s(&out2), "--input"];
    args.extend(views.iter().map(|v| s(v)));
    let o = run(&args);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--hand-eye"));
    assert!(!out2.exists());

    // One view's cloud as PLY (depth-camera frame): detections in that frame.
    let out3 = d.join("ply.json");
    ok(&["detect", "--input", s(&views[0].join("points.ply")), "--out", s(&out3)]);
    detections(&out3);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_inputs_fail_with_one_line_and_write_nothing() {
    let d = tmp("bad");
    let out = d.join("detections.json");
    let missing = d.join("missing.ply");
    let truncated = d.join("truncated.ply");
    std::fs::write(&truncated, b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nproperty float y\nproperty float z\nend_header\n\x00\x00").expect("write");
    let not_ply = d.join("not.ply");
    std::fs::write(&not_ply, b"hello").expect("write");
    for input in [&missing, &truncated, &not_ply] {
        let o = run(&["detect", "--input", s(input), "--out", s(&out)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "detect on {} succeeded", input.display());
        assert_eq!(err.trim().lines().count(), 1, "not one line: {err}");
        assert!(err.starts_with("error:"), "{err}");
        assert!(!out.exists(), "output written for a failed run");
    }
    let _ = std::fs::remove_dir_all(&d);
}
