//! External detectors: `eval --detector cmd:"PROGRAM ARGS"` runs any program once per scene on the
//! stitched, voxelised cloud and reads its picking points back (docs/eval.md, "External detectors").
//!
//! The contract, per scene (docs/eval.md, "External detectors", says what a program may rely on):
//! - a fresh temporary folder holds `cloud.ply` (binary little-endian PLY with exactly `x y z` float metres in
//!   the arm base frame and `red green blue` uchar: an [`ObservedCloud`], which has no truth to leak) and is
//!   where the program writes `detections.json`;
//! - the command line is split like a POSIX shell does (quotes, backslashes; no variables, globs or pipes);
//!   arguments naming an existing path relative to the caller's working folder are made absolute, since the
//!   program runs elsewhere; the placeholders `{input}` and `{output}` are replaced by the two paths, and when
//!   neither appears the two paths are appended as the last two arguments;
//! - the program's working folder is a second, empty temporary folder;
//! - its environment is the caller's without any `LYCHEE_SIM_*` variable, plus `LYCHEE_SIM_INPUT`,
//!   `LYCHEE_SIM_OUTPUT`, `LYCHEE_SIM_FRAME=base` and `LYCHEE_SIM_SCENE_ID`, an opaque per-scene name keyed
//!   by a secret drawn per run: it tells scenes apart but cannot rebuild one (the scene seed would);
//! - stdout and stderr are captured into unnamed files (not shown);
//! - the program must exit 0 within the time-out and leave a `detections.json` in the schema of
//!   [`detector::write_detections_json`] (an array of objects with `picking_point_in_base`,
//!   `box_center_in_base`, `box_size_m`, `score`, optional `stem_axis_in_base`); finite values, scores in (0, 1].
//!
//! Any failure — the program cannot start, exits non-zero, runs past the time-out (it is killed), writes no
//! file, or a malformed one — stops the eval with one line naming the scene seed, the command and the cause
//! (with the last lines of its stderr), and no report is written: a run never scores a silently broken detector.

use std::io::{Read, Seek};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use sha2::{Digest, Sha256};

use detector::{Detection, ObservedCloud};

/// The prefix that names an external detector in `--detector` and `[detector] name`.
pub const COMMAND_PREFIX: &str = "cmd:";

/// An external detector program.
#[derive(Clone, Debug, PartialEq)]
pub struct ExternalDetector {
    /// The command line as given (after `cmd:`), for messages and the report.
    pub command_line: String,
    /// The program and its arguments, split, placeholders not yet replaced.
    pub argv: Vec<String>,
    /// Wall-clock limit per scene.
    pub timeout: Duration,
    /// The secret of this run's scene ids ([`ExternalDetector::scene_id`]), drawn from the OS at parse time.
    scene_id_key: [u8; 32],
}

/// The environment variables an external program gets from us; every other `LYCHEE_SIM_*` is removed.
pub const PROGRAM_ENV: [&str; 4] = ["LYCHEE_SIM_INPUT", "LYCHEE_SIM_OUTPUT", "LYCHEE_SIM_FRAME", "LYCHEE_SIM_SCENE_ID"];

/// `arg` made absolute against `cwd` when it is a relative path to something that exists there (`argv[0]`
/// only when it has a `/`: a bare program name is looked up on `PATH`).
fn absolute_if_path(arg: String, is_program: bool, cwd: &Path) -> String {
    let p = Path::new(&arg);
    let looks_like_path = !is_program || arg.contains('/');
    if looks_like_path && p.is_relative() && !arg.is_empty() && cwd.join(p).exists() {
        if let Some(s) = cwd.join(p).to_str() {
            return s.to_string();
        }
    }
    arg
}

impl ExternalDetector {
    /// Parses `command_line` (the text after `cmd:`) with a per-scene `timeout`.
    pub fn parse(command_line: &str, timeout: Duration) -> Result<Self> {
        let argv = shlex::split(command_line)
            .with_context(|| format!("detector `cmd:{command_line}`: unbalanced quotes or a trailing backslash"))?;
        if argv.is_empty() {
            bail!("detector `cmd:` names no program (write `cmd:\"PROGRAM ARGS\"`)");
        }
        if timeout.is_zero() {
            bail!("detector `cmd:{command_line}`: the time-out must be positive");
        }
        let cwd = std::env::current_dir().context("the current folder cannot be read")?;
        let argv = argv.into_iter().enumerate().map(|(i, a)| absolute_if_path(a, i == 0, &cwd)).collect();
        Ok(Self { command_line: command_line.to_string(), argv, timeout, scene_id_key: rand::random() })
    }

    /// The opaque id of scene `scene_seed` in this run: 16 hex digits of SHA-256(run secret ‖ seed). Distinct
    /// scenes get distinct ids; without the secret, which never leaves this process, an id names no seed.
    pub fn scene_id(&self, scene_seed: u64) -> String {
        let digest = Sha256::new().chain_update(self.scene_id_key).chain_update(scene_seed.to_le_bytes()).finalize();
        digest[..8].iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Runs the program on `cloud_in_base` (scene `scene_seed`, which names the scene in our error messages
    /// only) and returns its detections.
    pub fn detect(&self, cloud_in_base: &ObservedCloud, scene_seed: u64) -> Result<Vec<Detection>> {
        let what = || format!("scene seed {scene_seed}: detector `cmd:{}`", self.command_line);
        let temp_dir = |prefix: &str| {
            tempfile::Builder::new()
                .prefix(prefix)
                .tempdir()
                .with_context(|| format!("{}: cannot create a temporary folder", what()))
        };
        let dir = temp_dir("lychee-sim-detector-")?;
        let work_dir = temp_dir("lychee-sim-detector-cwd-")?;
        let input = dir.path().join("cloud.ply");
        let output = dir.path().join("detections.json");
        cloud_in_base.write_ply(&input).with_context(what)?;
        let (input_s, output_s) = (path_str(&input)?, path_str(&output)?);
        let mut argv = self.argv.clone();
        let placeholders = argv.iter().any(|a| a.contains("{input}") || a.contains("{output}"));
        if placeholders {
            for a in argv.iter_mut().skip(1) {
                *a = a.replace("{input}", input_s).replace("{output}", output_s);
            }
        } else {
            argv.push(input_s.to_string());
            argv.push(output_s.to_string());
        }
        // Unnamed files, not pipes: a chatty program cannot block on a full pipe while we wait for it, and
        // nothing of them shows in a folder the program can list.
        let stdout = tempfile::tempfile().with_context(what)?;
        let mut stderr = tempfile::tempfile().with_context(what)?;
        let mut command = Command::new(&argv[0]);
        for (key, _) in std::env::vars_os() {
            if key.to_str().is_some_and(|k| k.starts_with("LYCHEE_SIM_")) {
                command.env_remove(key);
            }
        }
        let mut child = command
            .args(&argv[1..])
            .current_dir(work_dir.path())
            .env(PROGRAM_ENV[0], input_s)
            .env(PROGRAM_ENV[1], output_s)
            .env(PROGRAM_ENV[2], "base")
            .env(PROGRAM_ENV[3], self.scene_id(scene_seed))
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr.try_clone().with_context(what)?)
            .spawn()
            .with_context(|| format!("{}: cannot start `{}`", what(), argv[0]))?;
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().with_context(what)? {
                break status;
            }
            if start.elapsed() > self.timeout {
                // Best effort: the process may have exited between the poll and the kill.
                let _ = child.kill();
                let _ = child.wait();
                bail!(
                    "{}: no result within the time-out of {:.1} s (killed){}",
                    what(),
                    self.timeout.as_secs_f64(),
                    stderr_tail(&mut stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(5).max(start.elapsed() / 50).min(Duration::from_millis(50)));
        };
        if !status.success() {
            bail!("{}: exited with {status}{}", what(), stderr_tail(&mut stderr));
        }
        let file = std::fs::File::open(&output).with_context(|| {
            format!("{}: exited 0 but wrote no {}{}", what(), output.display(), stderr_tail(&mut stderr))
        })?;
        read_detections(std::io::BufReader::new(file)).with_context(what)
    }
}

/// Reads and checks an external detector's `detections.json` (the schema of [`detector::write_detections_json`];
/// finite values, positive box sizes, scores in (0, 1], unit stem axes). The entry point of the
/// `detections_json` fuzz target.
pub fn read_detections(r: impl std::io::Read) -> Result<Vec<Detection>> {
    let dets = detector::read_detections_json(r).context("malformed detections.json")?;
    validate_detections(&dets).context("detections.json")?;
    Ok(dets)
}

fn path_str(p: &Path) -> Result<&str> {
    p.to_str().with_context(|| format!("temporary path {} is not UTF-8", p.display()))
}

/// The last lines of the program's stderr, as a message suffix (empty when it wrote nothing).
fn stderr_tail(file: &mut std::fs::File) -> String {
    let mut bytes = Vec::new();
    // Best effort: a message without the tail beats no message.
    let _ = file.rewind().and_then(|()| file.read_to_end(&mut bytes));
    let text = String::from_utf8_lossy(&bytes);
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.is_empty() {
        return String::new();
    }
    format!("; stderr: {}", lines[lines.len().saturating_sub(3)..].join(" | "))
}

/// Rejects values the scoring cannot use: non-finite coordinates, scores outside (0, 1], bad box sizes, stem
/// axes that are not unit vectors. Every detector that is not ours passes through it.
pub fn validate_detections(dets: &[Detection]) -> Result<()> {
    for (i, d) in dets.iter().enumerate() {
        let finite = |v: &[f32; 3]| v.iter().all(|x| x.is_finite());
        if !finite(&d.picking_point_in_base) || !finite(&d.box_center_in_base) {
            bail!("detection {i}: non-finite coordinates");
        }
        if !(d.box_size_m.iter().all(|s| s.is_finite() && *s > 0.0)) {
            bail!("detection {i}: box_size_m must be positive");
        }
        if !(d.score.is_finite() && d.score > 0.0 && d.score <= 1.0) {
            bail!("detection {i}: score {} is outside (0, 1]", d.score);
        }
        if let Some(a) = d.stem_axis_in_base {
            let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
                bail!("detection {i}: stem_axis_in_base must be a unit vector");
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_splits_like_a_shell_and_rejects_empty_commands() {
        let d = ExternalDetector::parse(r#"python3 "my det.py" --radius 0.02"#, Duration::from_secs(5)).expect("parse");
        assert_eq!(d.argv, ["python3", "my det.py", "--radius", "0.02"]);
        assert!(ExternalDetector::parse("  ", Duration::from_secs(5)).is_err());
        assert!(ExternalDetector::parse("python3 'unclosed", Duration::from_secs(5)).is_err());
        assert!(ExternalDetector::parse("true", Duration::ZERO).is_err());
    }

    #[test]
    fn scene_ids_tell_scenes_apart_and_change_with_the_run() {
        let a = ExternalDetector::parse("true", Duration::from_secs(5)).expect("parse");
        let b = ExternalDetector::parse("true", Duration::from_secs(5)).expect("parse");
        let ids: std::collections::BTreeSet<String> = (0..100).map(|s| a.scene_id(s)).collect();
        assert_eq!(ids.len(), 100);
        assert!(ids.iter().all(|id| id.len() == 16 && id.chars().all(|c| c.is_ascii_hexdigit())));
        assert_eq!(a.scene_id(7), a.scene_id(7));
        assert_ne!(a.scene_id(7), b.scene_id(7), "the secret is drawn per run");
    }

    #[test]
    fn relative_paths_that_exist_are_made_absolute_and_names_are_not() {
        let d = ExternalDetector::parse(
            "python3 assets/detectors/centroid.py --lift 0.05 ./no/such",
            Duration::from_secs(5),
        )
        .expect("parse");
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        assert_eq!(d.argv[0], "python3");
        assert_eq!(Path::new(&d.argv[1]), root.join("assets/detectors/centroid.py"));
        assert_eq!(d.argv[2..], ["--lift", "0.05", "./no/such"]);
    }

    #[test]
    fn validate_rejects_unusable_detections() {
        let good = Detection::with_default_box([0.1, 0.2, 0.3], 0.5);
        assert!(validate_detections(std::slice::from_ref(&good)).is_ok());
        let mut d = good.clone();
        d.score = 0.0;
        assert!(validate_detections(&[d]).is_err());
        let mut d = good.clone();
        d.picking_point_in_base[1] = f32::NAN;
        assert!(validate_detections(&[d]).is_err());
        let mut d = good;
        d.stem_axis_in_base = Some([0.0, 0.0, 2.0]);
        assert!(validate_detections(&[d]).is_err());
    }
}
