//! `lychee-sim calibrate`: the simulated hand-eye calibration (paper eq. (1)), written as
//! handeye_report.json (docs/sensor.md).

use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args)]
pub struct Args {
    /// Number of board views N_c.
    #[arg(long, default_value_t = 16)]
    poses: usize,
    /// Seed of the poses, noise and board measurement.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// No sensor noise, exact encoders and board pose (the images still alias).
    #[arg(long)]
    noise_free: bool,
    /// Output folder.
    #[arg(long, default_value = "out/calibrate")]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let Args { poses, seed, noise_free, out } = args;
    let mut cfg = sim::hand_eye::HandEyeConfig::with_poses(poses);
    if noise_free {
        cfg = cfg.noise_free();
    }
    let started = std::time::Instant::now();
    let report = sim::hand_eye::run_hand_eye_calibration(&sim::robot::arm::Arm::aubo_i5(), &cfg, seed)?;
    let path = report.write_report(&out)?;
    println!(
        "X̂ (eq. 1, {} of {} views): rotation error {:.3}°, translation error {:.2} mm, reprojection RMS {:.3} px; {}: {:.3}°, {:.2} mm; {:.1} s → {}",
        report.views_used,
        report.views_requested,
        report.rotation_error_deg,
        report.translation_error_mm,
        report.reprojection_rms_px,
        report.classic.method,
        report.classic.rotation_error_deg,
        report.classic.translation_error_mm,
        started.elapsed().as_secs_f64(),
        path.display()
    );
    Ok(())
}
