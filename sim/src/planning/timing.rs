//! When things happen in an episode: the arm moves in joint space from the ready pose through the
//! capture poses (frontal → left45 → right45), settles and exposes at each, then the pipeline runs and the
//! arm approaches the cut. Times are seconds from the episode start (the arm at rest in the ready pose).
//!
//! Each move is a straight line in joint space with one synchronised trapezoidal velocity profile: a
//! path parameter s(t) ∈ [0, 1] accelerates, cruises and decelerates, and every joint follows
//! `q(t) = q_from + s(t)·Δq`, so all joints start and stop together and no joint exceeds its speed
//! or acceleration limit (the limits of s are the tightest over the joints).
//!
//! ```
//! use sim::robot::arm::Arm;
//! use sim::planning::timing::{JointMove, TimingConfig};
//! let arm = Arm::aubo_i5();
//! let m = JointMove::plan(&arm, &[0.0; 6], &[0.5, 0.0, 0.0, 0.0, 0.0, 0.0], &TimingConfig::default(), 0.0);
//! assert!(m.duration_s > 0.0);
//! assert!(m.joint_speeds_rad_s(0.5 * m.duration_s)[0] <= 0.5 * arm.max_speed_rad_s[0] + 1e-12);
//! ```

use crate::planning::capture_poses::{CapturePose, READY_JOINTS_RAD};
use crate::robot::arm::{Arm, N_JOINTS};

/// Default joint acceleration limit, rad/s², for every joint. AUBO publishes no joint acceleration
/// figure for the i5; this is an estimate: half the 5 rad/s² that MoveIt configurations of comparable
/// 5-kg cobots (UR5) use for time parametrisation, as a camera-carrying move near the canopy is gentle.
pub const DEFAULT_MAX_ACCEL_RAD_S2: f64 = 2.5;

/// Timing settings of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct TimingConfig {
    /// Fraction of each joint's speed limit (`Arm::max_speed_rad_s`) the moves may use, in (0, 1]
    /// (default 0.5: a cautious speed override near the canopy).
    pub speed_scale: f64,
    /// Joint acceleration limits, rad/s² (default [`DEFAULT_MAX_ACCEL_RAD_S2`] for all joints).
    pub max_accel_rad_s2: [f64; N_JOINTS],
    /// Wait after the arm stops before the camera exposes, s (default 0.3 s: the arm's residual
    /// vibration and the camera mount's ring-down die out).
    pub settle_s: f64,
    /// Depth exposure, s (default 12.8 ms, the Azure Kinect NFOV modes' exposure). A capture's time
    /// stamp is the middle of its exposure.
    pub exposure_s: f64,
    /// How long one capture holds the arm still after it settled, s (default 1/30 s: one frame period
    /// at 30 fps, exposure plus readout).
    pub frame_period_s: f64,
    /// Stitching, filtering and detection after the last capture before the arm moves to the cut, s
    /// (default 1.0 s, an estimate for the pipeline on the robot's computer; the arm waits still).
    pub perception_s: f64,
    /// Final straight-in approach of the cutter to the picking point after the joint move to the
    /// approach pose, s (default 2.0 s: about 0.2 m at a cautious 0.1 m/s).
    pub final_approach_s: f64,
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self {
            speed_scale: 0.5,
            max_accel_rad_s2: [DEFAULT_MAX_ACCEL_RAD_S2; N_JOINTS],
            settle_s: 0.3,
            exposure_s: 0.0128,
            frame_period_s: 1.0 / 30.0,
            perception_s: 1.0,
            final_approach_s: 2.0,
        }
    }
}

impl TimingConfig {
    /// Checks the ranges: speed scale in (0, 1], accelerations finite and positive, durations finite and
    /// non-negative, exposure within the frame period. Returns the first bad field and its value.
    pub fn validate(&self) -> Result<(), (&'static str, f64)> {
        if !(self.speed_scale > 0.0 && self.speed_scale <= 1.0) {
            return Err(("speed_scale", self.speed_scale));
        }
        if let Some(&a) = self.max_accel_rad_s2.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
            return Err(("max_accel_rad_s2", a));
        }
        for (field, v) in [
            ("settle_s", self.settle_s),
            ("exposure_s", self.exposure_s),
            ("frame_period_s", self.frame_period_s),
            ("perception_s", self.perception_s),
            ("final_approach_s", self.final_approach_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((field, v));
            }
        }
        if self.exposure_s > self.frame_period_s {
            return Err(("exposure_s", self.exposure_s));
        }
        Ok(())
    }
}

/// One synchronised joint-space move with a trapezoidal (or, for short moves, triangular) profile of
/// the path parameter s.
#[derive(Clone, Debug, PartialEq)]
pub struct JointMove {
    /// Start joints, rad.
    pub from_rad: [f64; N_JOINTS],
    /// End joints, rad.
    pub to_rad: [f64; N_JOINTS],
    /// When the move starts, s from the episode start.
    pub start_s: f64,
    /// How long the move takes, s (0 when the joints do not change).
    pub duration_s: f64,
    /// Duration of the acceleration phase (equal to that of the deceleration phase), s.
    pub accel_phase_s: f64,
    /// Largest rate of the path parameter, 1/s (reached at the end of the acceleration phase).
    pub peak_rate_1_s: f64,
}

impl JointMove {
    /// Plans the fastest synchronised move from `from_rad` to `to_rad` within `cfg.speed_scale` × the
    /// arm's speed limits and `cfg.max_accel_rad_s2`, starting at `start_s`.
    #[must_use]
    pub fn plan(arm: &Arm, from_rad: &[f64; 6], to_rad: &[f64; 6], cfg: &TimingConfig, start_s: f64) -> Self {
        // Limits of s: joint i moves |Δq_i|·ṡ, so ṡ ≤ v_i/|Δq_i| and s̈ ≤ a_i/|Δq_i|; the tightest joint rules.
        let mut rate_max = f64::INFINITY;
        let mut accel_max = f64::INFINITY;
        for i in 0..N_JOINTS {
            let d = (to_rad[i] - from_rad[i]).abs();
            if d > 0.0 {
                rate_max = rate_max.min(arm.max_speed_rad_s[i] * cfg.speed_scale / d);
                accel_max = accel_max.min(cfg.max_accel_rad_s2[i] / d);
            }
        }
        let (duration_s, accel_phase_s, peak_rate_1_s) = if !rate_max.is_finite() {
            (0.0, 0.0, 0.0) // no joint moves
        } else if rate_max * rate_max / accel_max >= 1.0 {
            // Triangle: the speed limit is never reached; s = 1/2 at the peak.
            let t_a = (1.0 / accel_max).sqrt();
            (2.0 * t_a, t_a, accel_max * t_a)
        } else {
            let t_a = rate_max / accel_max;
            (1.0 / rate_max + t_a, t_a, rate_max)
        };
        Self { from_rad: *from_rad, to_rad: *to_rad, start_s, duration_s, accel_phase_s, peak_rate_1_s }
    }

    /// When the move ends, s from the episode start.
    #[must_use]
    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }

    /// Path rate ṡ at episode time `t_s`, 1/s (zero outside the move).
    #[must_use]
    pub fn path_rate_1_s(&self, t_s: f64) -> f64 {
        let t = t_s - self.start_s;
        if self.duration_s <= 0.0 || t <= 0.0 || t >= self.duration_s {
            return 0.0;
        }
        let accel = if self.accel_phase_s > 0.0 { self.peak_rate_1_s / self.accel_phase_s } else { 0.0 };
        if t < self.accel_phase_s {
            accel * t
        } else if t > self.duration_s - self.accel_phase_s {
            accel * (self.duration_s - t)
        } else {
            self.peak_rate_1_s
        }
    }

    /// Path parameter s at episode time `t_s` (0 before the move, 1 after it).
    #[must_use]
    pub fn path_parameter(&self, t_s: f64) -> f64 {
        let t = t_s - self.start_s;
        if self.duration_s <= 0.0 || t >= self.duration_s {
            return 1.0;
        }
        if t <= 0.0 {
            return 0.0;
        }
        let (t_a, v) = (self.accel_phase_s, self.peak_rate_1_s);
        let accel = if t_a > 0.0 { v / t_a } else { 0.0 };
        if t < t_a {
            0.5 * accel * t * t
        } else if t > self.duration_s - t_a {
            let r = self.duration_s - t;
            1.0 - 0.5 * accel * r * r
        } else {
            0.5 * v * t_a + v * (t - t_a)
        }
    }

    /// Joints at episode time `t_s`, rad.
    #[must_use]
    pub fn joints_rad(&self, t_s: f64) -> [f64; 6] {
        let s = self.path_parameter(t_s);
        std::array::from_fn(|i| self.from_rad[i] + s * (self.to_rad[i] - self.from_rad[i]))
    }

    /// Absolute joint speeds at episode time `t_s`, rad/s.
    #[must_use]
    pub fn joint_speeds_rad_s(&self, t_s: f64) -> [f64; 6] {
        let rate = self.path_rate_1_s(t_s);
        std::array::from_fn(|i| rate * (self.to_rad[i] - self.from_rad[i]).abs())
    }
}

/// The time line of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSchedule {
    /// The joint moves in order: ready → each capture pose, then last capture → approach pose.
    pub moves: Vec<JointMove>,
    /// Time stamp of each capture (middle of its exposure), s from the episode start, in pose order.
    pub capture_times_s: Vec<f64>,
    /// When the cutter closes at the picking point, s from the episode start.
    pub cut_time_s: f64,
}

/// Schedules an episode: from [`READY_JOINTS_RAD`] through the joints of `poses`, then to
/// `approach_rad` (the arm pose from which the cutter goes straight in; `None` re-uses the first
/// capture's joints, as the cut approaches along the frontal view).
///
/// Capture k: move, then `settle_s`, then the exposure (time stamp at its middle); the arm leaves
/// `frame_period_s` after the exposure started. After the last capture: `perception_s`, the joint move
/// to the approach pose, `final_approach_s`, and the cut.
#[must_use]
pub fn schedule_episode(
    arm: &Arm,
    poses: &[CapturePose],
    approach_rad: Option<&[f64; 6]>,
    cfg: &TimingConfig,
) -> EpisodeSchedule {
    let mut t = 0.0;
    let mut at = READY_JOINTS_RAD;
    let mut moves = Vec::with_capacity(poses.len() + 1);
    let mut capture_times_s = Vec::with_capacity(poses.len());
    for pose in poses {
        let m = JointMove::plan(arm, &at, &pose.joints_rad, cfg, t);
        let exposure_start_s = m.end_s() + cfg.settle_s;
        capture_times_s.push(exposure_start_s + 0.5 * cfg.exposure_s);
        t = exposure_start_s + cfg.frame_period_s;
        at = pose.joints_rad;
        moves.push(m);
    }
    t += cfg.perception_s;
    let approach = approach_rad.copied().or_else(|| poses.first().map(|p| p.joints_rad)).unwrap_or(at);
    let m = JointMove::plan(arm, &at, &approach, cfg, t);
    let cut_time_s = m.end_s() + cfg.final_approach_s;
    moves.push(m);
    EpisodeSchedule { moves, capture_times_s, cut_time_s }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand_eye::nominal_flange_from_depth;
    use crate::planning::capture_poses::{plan_capture_poses, CapturePlanConfig, DEFAULT_TARGET_IN_BASE_M};

    fn default_poses(arm: &Arm) -> Vec<CapturePose> {
        let [x, y, z] = DEFAULT_TARGET_IN_BASE_M;
        plan_capture_poses(
            arm,
            nalgebra::Point3::new(x, y, z),
            &nominal_flange_from_depth(),
            &CapturePlanConfig::default(),
        )
        .expect("default plan is reachable")
    }

    /// Samples every move densely and checks the speed and acceleration limits and continuity.
    fn check_limits(arm: &Arm, m: &JointMove, cfg: &TimingConfig) {
        let n = 2000;
        let dt = m.duration_s / n as f64;
        let mut prev = m.joints_rad(m.start_s);
        assert_eq!(prev, m.from_rad);
        for k in 0..=n {
            let t = m.start_s + k as f64 * dt;
            let v = m.joint_speeds_rad_s(t);
            for (i, (vi, vmax)) in v.iter().zip(&arm.max_speed_rad_s).enumerate() {
                assert!(*vi <= vmax * cfg.speed_scale * (1.0 + 1e-12), "joint {i} at {t}: {vi}");
            }
            let q = m.joints_rad(t);
            for ((qi, pi), vmax) in q.iter().zip(&prev).zip(&arm.max_speed_rad_s) {
                // Finite-difference speed stays within the limit too (the profile is continuous).
                assert!((qi - pi).abs() <= vmax * cfg.speed_scale * dt * (1.0 + 1e-9) + 1e-12);
            }
            prev = q;
        }
        for (a, b) in m.joints_rad(m.end_s()).iter().zip(&m.to_rad) {
            assert!((a - b).abs() < 1e-12);
        }
        // Acceleration: the rate ramps at peak/accel_phase, which must respect every joint's limit.
        if m.accel_phase_s > 0.0 {
            let s_accel = m.peak_rate_1_s / m.accel_phase_s;
            for i in 0..6 {
                let a = s_accel * (m.to_rad[i] - m.from_rad[i]).abs();
                assert!(a <= cfg.max_accel_rad_s2[i] * (1.0 + 1e-12), "joint {i} accel {a}");
            }
        }
    }

    #[test]
    fn default_schedule_increases_and_respects_limits() {
        let arm = Arm::aubo_i5();
        let poses = default_poses(&arm);
        let cfg = TimingConfig::default();
        let s = schedule_episode(&arm, &poses, None, &cfg);
        assert_eq!(s.capture_times_s.len(), 3);
        assert_eq!(s.moves.len(), 4);
        let mut last = 0.0;
        for &t in s.capture_times_s.iter().chain(std::iter::once(&s.cut_time_s)) {
            assert!(t > last, "{:?} then {}", s.capture_times_s, s.cut_time_s);
            last = t;
        }
        // Each capture comes at least the settle time after its move ends.
        for (m, &t) in s.moves.iter().zip(&s.capture_times_s) {
            assert!(t >= m.end_s() + cfg.settle_s);
        }
        for m in &s.moves {
            check_limits(&arm, m, &cfg);
        }
    }

    #[test]
    fn longer_moves_take_longer() {
        let arm = Arm::aubo_i5();
        let cfg = TimingConfig::default();
        let from = [0.0; 6];
        let mut last = 0.0;
        for d in [0.01, 0.1, 0.3, 1.0, 2.0] {
            let m = JointMove::plan(&arm, &from, &[d, 0.5 * d, 0.0, 0.0, 0.0, -d], &cfg, 0.0);
            assert!(m.duration_s > last, "Δ {d}: {} ≤ {last}", m.duration_s);
            last = m.duration_s;
            check_limits(&arm, &m, &cfg);
        }
        // A long move cruises at the slowest joint's scaled limit (joint 1: 150°/s × 0.5).
        let m = JointMove::plan(&arm, &from, &[2.0, 0.0, 0.0, 0.0, 0.0, 0.0], &cfg, 0.0);
        let peak = m.joint_speeds_rad_s(0.5 * m.duration_s)[0];
        assert!((peak - arm.max_speed_rad_s[0] * cfg.speed_scale).abs() < 1e-12, "{peak}");
        // No motion: no time.
        assert_eq!(JointMove::plan(&arm, &from, &from, &cfg, 1.0).duration_s, 0.0);
    }

    #[test]
    fn config_validation_names_the_field() {
        assert!(TimingConfig::default().validate().is_ok());
        let bad = TimingConfig { speed_scale: 1.5, ..TimingConfig::default() };
        assert_eq!(bad.validate().map_err(|e| e.0), Err("speed_scale"));
        let bad = TimingConfig { settle_s: f64::NAN, ..TimingConfig::default() };
        assert_eq!(bad.validate().map_err(|e| e.0), Err("settle_s"));
    }
}
