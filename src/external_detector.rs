//! External detectors: `eval --detector cmd:"PROGRAM ARGS"` runs any program once per scene on the
//! stitched, voxelised cloud and reads its picking points back (README, "External detectors").
//!
//! The contract, per scene:
//! - a fresh temporary folder holds `cloud.ply` (binary little-endian PLY: `x y z` float metres in the arm base
//!   frame, `red green blue` uchar) and is where the program writes `detections.json`;
//! - the command line is split like a POSIX shell does (quotes, backslashes; no variables, globs or pipes);
//!   the placeholders `{input}` and `{output}` are replaced by the two paths, and when neither appears the two
//!   paths are appended as the last two arguments;
//! - the environment also carries `LYCHEE_SIM_INPUT`, `LYCHEE_SIM_OUTPUT`, `LYCHEE_SIM_SCENE_SEED` and
//!   `LYCHEE_SIM_FRAME=base`; stdout and stderr are captured (not shown) and the working folder is ours;
//! - the program must exit 0 within the time-out and leave a `detections.json` in the schema of
//!   [`detector::write_detections_json`] (an array of objects with `picking_point_in_base`,
//!   `box_center_in_base`, `box_size_m`, `score`, optional `stem_axis_in_base`); finite values, scores in (0, 1].
//!
//! Any failure — the program cannot start, exits non-zero, runs past the time-out (it is killed), writes no
//! file, or a malformed one — stops the eval with one line naming the scene seed, the command and the cause
//! (with the last lines of its stderr), and no report is written: a run never scores a silently broken detector.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use detector::{Detection, PointCloud};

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
        Ok(Self { command_line: command_line.to_string(), argv, timeout })
    }

    /// Runs the program on `cloud_in_base` (scene `scene_seed`) and returns its detections.
    pub fn detect(&self, cloud_in_base: &PointCloud, scene_seed: u64) -> Result<Vec<Detection>> {
        let what = || format!("scene seed {scene_seed}: detector `cmd:{}`", self.command_line);
        let dir = tempfile::Builder::new()
            .prefix("lychee-sim-detector-")
            .tempdir()
            .with_context(|| format!("{}: cannot create a temporary folder", what()))?;
        let input = dir.path().join("cloud.ply");
        let output = dir.path().join("detections.json");
        detector::ply::write_ply(cloud_in_base, &input, detector::ply::PlyFormat::BinaryLittleEndian)
            .with_context(what)?;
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
        let stdout_path = dir.path().join("stdout.txt");
        let stderr_path = dir.path().join("stderr.txt");
        let mut child = Command::new(&argv[0])
            .args(&argv[1..])
            .env("LYCHEE_SIM_INPUT", input_s)
            .env("LYCHEE_SIM_OUTPUT", output_s)
            .env("LYCHEE_SIM_SCENE_SEED", scene_seed.to_string())
            .env("LYCHEE_SIM_FRAME", "base")
            .stdin(Stdio::null())
            // Files, not pipes: a chatty program cannot block on a full pipe while we wait for it.
            .stdout(std::fs::File::create(&stdout_path).with_context(what)?)
            .stderr(std::fs::File::create(&stderr_path).with_context(what)?)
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
                bail!("{}: no result within the time-out of {:.1} s (killed){}", what(), self.timeout.as_secs_f64(), stderr_tail(&stderr_path));
            }
            std::thread::sleep(Duration::from_millis(5).max(start.elapsed() / 50).min(Duration::from_millis(50)));
        };
        if !status.success() {
            bail!("{}: exited with {status}{}", what(), stderr_tail(&stderr_path));
        }
        let file = std::fs::File::open(&output)
            .with_context(|| format!("{}: exited 0 but wrote no {}{}", what(), output.display(), stderr_tail(&stderr_path)))?;
        read_detections(std::io::BufReader::new(file)).with_context(what)
    }
}

/// Reads and checks an external detector's `detections.json` (the schema of [`detector::write_detections_json`];
/// finite values, positive box sizes, scores in (0, 1], unit stem axes). The entry point of the
/// `detections_json` fuzz target.
pub fn read_detections(r: impl std::io::Read) -> Result<Vec<Detection>> {
    let dets = detector::read_detections_json(r).context("malformed detections.json")?;
    validate(&dets).context("detections.json")?;
    Ok(dets)
}

fn path_str(p: &Path) -> Result<&str> {
    p.to_str().with_context(|| format!("temporary path {} is not UTF-8", p.display()))
}

/// The last lines of the program's stderr, as a message suffix (empty when it wrote nothing).
fn stderr_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.is_empty() {
        return String::new();
    }
    format!("; stderr: {}", lines[lines.len().saturating_sub(3)..].join(" | "))
}

/// Rejects values the scoring cannot use: non-finite coordinates, scores outside (0, 1], bad box sizes.
fn validate(dets: &[Detection]) -> Result<()> {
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
        let d = ExternalDetector::parse(r#"python3 "my det.py" --radius 0.02"#, Duration::from_secs(5)).unwrap();
        assert_eq!(d.argv, ["python3", "my det.py", "--radius", "0.02"]);
        assert!(ExternalDetector::parse("  ", Duration::from_secs(5)).is_err());
        assert!(ExternalDetector::parse("python3 'unclosed", Duration::from_secs(5)).is_err());
        assert!(ExternalDetector::parse("true", Duration::ZERO).is_err());
    }

    #[test]
    fn validate_rejects_unusable_detections() {
        let good = Detection::with_default_box([0.1, 0.2, 0.3], 0.5);
        assert!(validate(&[good.clone()]).is_ok());
        let mut d = good.clone();
        d.score = 0.0;
        assert!(validate(&[d]).is_err());
        let mut d = good.clone();
        d.picking_point_in_base[1] = f32::NAN;
        assert!(validate(&[d]).is_err());
        let mut d = good;
        d.stem_axis_in_base = Some([0.0, 0.0, 2.0]);
        assert!(validate(&[d]).is_err());
    }
}
