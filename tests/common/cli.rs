//! Helpers of the tests that run the `lychee-sim` binary: run it, require success, a fresh folder per test.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `lychee-sim ARGS`.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lychee-sim")).args(args).output().expect("run lychee-sim")
}

/// Runs `lychee-sim ARGS` and fails the test, with its stderr, unless it succeeds.
pub fn ok(args: &[&str]) -> Output {
    let o = run(args);
    assert!(o.status.success(), "lychee-sim {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    o
}

/// An empty folder for the test `name` of this process.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lychee-sim-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// `p` as an argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}
