//! `deploy/generate-indexed-job.yaml` against the Kubernetes API's own schema: `kubernetes-validate` (PyPI; it
//! bundles the OpenAPI-derived JSON schemas of each Kubernetes release) in strict mode, which rejects fields
//! the API does not have. Run with `LYCHEE_SIM_PYTHON` (default `python3`); skipped, with a message, where
//! that Python lacks the package, and failing instead under `CI` (`.ci/run` installs it).

use std::path::Path;
use std::process::{Command, Output};

/// `backoffLimitPerIndex` is GA from 1.33; 1.37 is the newest schema the pinned package bundles.
const VERSIONS: [&str; 2] = ["1.33.0", "1.37.0"];

fn python() -> String {
    std::env::var("LYCHEE_SIM_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// `kubernetes-validate --strict -k VERSION FILE`, or `None` where the package is not installed.
fn validate(file: &Path, version: &str) -> Option<Output> {
    let probe = Command::new(python()).args(["-c", "import kubernetes_validate"]).output();
    if !probe.is_ok_and(|o| o.status.success()) {
        let why = format!("{} has no kubernetes_validate (pip install kubernetes-validate)", python());
        assert!(std::env::var_os("CI").is_none(), "the manifest check cannot run under CI: {why}");
        eprintln!("skipping the Kubernetes schema check: {why}");
        return None;
    }
    let out = Command::new(python())
        .args(["-m", "kubernetes_validate", "--strict", "-k", version])
        .arg(file)
        .output()
        .expect("run kubernetes_validate");
    Some(out)
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

#[test]
fn the_indexed_job_matches_the_kubernetes_api_schema() {
    let job = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/generate-indexed-job.yaml");
    for version in VERSIONS {
        let Some(out) = validate(&job, version) else { return };
        assert!(out.status.success(), "the Indexed Job fails the {version} schema:\n{}", text(&out));
        assert!(text(&out).contains("passed for resource job/lychee-generate"), "{}", text(&out));
    }
}

#[test]
fn a_misspelt_field_fails_the_check() {
    // The check must be able to fail: the same Job with one field name changed.
    let job = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/generate-indexed-job.yaml"))
        .expect("read the Job");
    assert!(job.contains("backoffLimitPerIndex:"));
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("deploy_manifests");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let bad = dir.join("misspelt-job.yaml");
    std::fs::write(&bad, job.replace("backoffLimitPerIndex:", "backofLimitPerIndex:")).expect("write");
    let Some(out) = validate(&bad, VERSIONS[1]) else { return };
    assert!(!out.status.success(), "a Job with an unknown field passed:\n{}", text(&out));
    assert!(text(&out).contains("backofLimitPerIndex"), "{}", text(&out));
}
