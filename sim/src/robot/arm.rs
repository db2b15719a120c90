//! Serial-arm kinematics for the AUBO i5: modified (Craig) Denavit–Hartenberg forward kinematics,
//! the analytic geometric Jacobian and a numerical inverse kinematics (Levenberg–Marquardt on the
//! 6-D pose error, with deterministic restarts).
//!
//! Frames: `base` is the arm base (z up); `flange` is the tool flange (z out of the flange face).
//! Poses are `nalgebra::Isometry3<f64>` named `a_from_b`; joint vectors are in radians.
//!
//! ```
//! use sim::robot::arm::{Arm, IkOptions};
//! let arm = Arm::aubo_i5();
//! let base_from_flange = arm.forward_kinematics(&[0.0; 6]);
//! assert!((base_from_flange.translation.vector.z - 1.0085).abs() < 1e-12);
//! let q = arm.inverse_kinematics(&base_from_flange, &[0.1; 6], &IkOptions::default())?;
//! assert!(arm.pose_error(&base_from_flange, &q).0 < 1e-6);
//! # Ok::<(), sim::robot::arm::ArmError>(())
//! ```

use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

pub use crate::robot::dh::DhJoint;
use crate::robot::urdf::UrdfError;

/// The AUBO i5 description shipped in `assets/robots/aubo_i5.toml`, embedded at compile time.
pub const AUBO_I5_TOML: &str = include_str!("../../../assets/robots/aubo_i5.toml");

/// Number of joints of the arms this module models.
pub const N_JOINTS: usize = 6;

/// Fixed seed of the stream that draws the IK restart perturbations, so that IK is deterministic.
const IK_RESTART_SEED: u64 = 0x41_55_42_4f_5f_69_35; // "AUBO_i5"

/// Errors of arm descriptions and kinematics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    /// The robot description is not valid TOML or lacks a required key.
    #[error("robot description could not be parsed: {message}")]
    Parse {
        /// The TOML parser's message (with line and column).
        message: String,
    },
    /// The robot description does not have exactly six joints.
    #[error("robot description has {found} joints, expected {expected}")]
    JointCount {
        /// Joints found in the description.
        found: usize,
        /// Joints this module models.
        expected: usize,
    },
    /// A number in the robot description is NaN or infinite.
    #[error("joint {joint} ({name}): `{field}` = {value} is not finite")]
    NonFinite {
        /// Joint index, 0-based.
        joint: usize,
        /// Joint name.
        name: String,
        /// Key name in the description.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A joint's lower limit is not below its upper limit.
    #[error("joint {joint} ({name}): lower limit {lower_rad} rad is not below upper limit {upper_rad} rad")]
    InvalidLimits {
        /// Joint index, 0-based.
        joint: usize,
        /// Joint name.
        name: String,
        /// Lower limit, rad.
        lower_rad: f64,
        /// Upper limit, rad.
        upper_rad: f64,
    },
    /// A joint's speed limit is not positive.
    #[error("joint {joint} ({name}): speed limit {speed_deg_s} deg/s is not positive")]
    InvalidSpeed {
        /// Joint index, 0-based.
        joint: usize,
        /// Joint name.
        name: String,
        /// Speed limit as written, deg/s.
        speed_deg_s: f64,
    },
    /// An input of a kinematics call (goal pose or seed) holds NaN or infinite values.
    #[error("{what} is not finite")]
    NonFiniteInput {
        /// Which input.
        what: &'static str,
    },
    /// An [`IkOptions`] field is out of range.
    #[error("IK option `{field}` = {value} is out of range")]
    InvalidOptions {
        /// Field name.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A URDF robot description could not be read, is not a serial chain of six revolute joints, or
    /// its chain has no modified-DH equivalent (see [`Arm::from_urdf_str`]).
    #[error("URDF: {reason}")]
    Urdf {
        /// What is wrong, with the joint or element named.
        reason: String,
    },
    /// No IK attempt reached the tolerances within the joint limits.
    #[error(
        "IK did not converge after {attempts} attempts: best position error {best_position_error_m} m, \
         best rotation error {best_rotation_error_rad} rad"
    )]
    IkNotConverged {
        /// Attempts made (the seed plus the perturbed restarts).
        attempts: usize,
        /// Smallest final position error over the attempts, m.
        best_position_error_m: f64,
        /// Rotation error of that same attempt, rad.
        best_rotation_error_rad: f64,
    },
}

impl From<UrdfError> for ArmError {
    fn from(e: UrdfError) -> Self {
        ArmError::Urdf { reason: e.reason }
    }
}

/// A 6-DOF serial arm: its modified-DH chain, joint limits and joint speed limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// The chain from the base to the flange, joint 1 first.
    pub joints: Vec<DhJoint>,
    /// Lower joint limits, rad.
    pub lower_limits_rad: [f64; 6],
    /// Upper joint limits, rad.
    pub upper_limits_rad: [f64; 6],
    /// Joint speed limits, rad/s (datasheet figures for the AUBO i5).
    pub max_speed_rad_s: [f64; 6],
}

/// Options of [`Arm::inverse_kinematics`].
#[derive(Debug, Clone, PartialEq)]
pub struct IkOptions {
    /// Convergence tolerance on the flange position error, m.
    pub position_tolerance_m: f64,
    /// Convergence tolerance on the flange rotation error (angle of the residual rotation), rad.
    pub rotation_tolerance_rad: f64,
    /// Iteration cap of each attempt.
    pub max_iterations: usize,
    /// Number of restarts from perturbed seeds after the attempt from the seed itself.
    pub perturbed_restarts: usize,
    /// Largest per-joint perturbation of the restarts, rad; restart k of n perturbs each joint
    /// uniformly within ±(k+1)/n of this, so the early restarts stay near the seed.
    pub max_perturbation_rad: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance_m: 1e-6,
            rotation_tolerance_rad: 1e-6,
            max_iterations: 200,
            perturbed_restarts: 12,
            max_perturbation_rad: std::f64::consts::PI,
        }
    }
}

/// The TOML layout of a robot description (see `assets/robots/aubo_i5.toml`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArmFile {
    #[allow(dead_code)]
    name: String,
    #[allow(dead_code)]
    #[serde(default)]
    max_speed_source: Option<String>,
    joints: Vec<JointFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointFile {
    name: String,
    alpha_prev_rad: f64,
    a_prev_m: f64,
    d_m: f64,
    theta_offset_rad: f64,
    lower_limit_rad: f64,
    upper_limit_rad: f64,
    max_speed_deg_s: f64,
}

/// One IK attempt's outcome: final joints and errors.
struct Attempt {
    q_rad: [f64; 6],
    position_error_m: f64,
    rotation_error_rad: f64,
    converged: bool,
}

impl Arm {
    /// The AUBO i5, from the embedded `assets/robots/aubo_i5.toml`.
    #[must_use]
    pub fn aubo_i5() -> Arm {
        #[allow(clippy::expect_used)]
        Arm::from_toml_str(AUBO_I5_TOML).expect("the embedded AUBO i5 description is valid (tested)")
    }

    /// Parses a robot description in the layout of `assets/robots/aubo_i5.toml`.
    ///
    /// # Errors
    /// [`ArmError::Parse`] for malformed TOML or missing/unknown keys, [`ArmError::JointCount`]
    /// unless there are six joints, and [`ArmError::NonFinite`], [`ArmError::InvalidLimits`],
    /// [`ArmError::InvalidSpeed`] for bad values.
    pub fn from_toml_str(text: &str) -> Result<Arm, ArmError> {
        let file: ArmFile = toml::from_str(text).map_err(|e| ArmError::Parse { message: e.to_string() })?;
        if file.joints.len() != N_JOINTS {
            return Err(ArmError::JointCount { found: file.joints.len(), expected: N_JOINTS });
        }
        let mut arm = Arm {
            joints: Vec::with_capacity(N_JOINTS),
            lower_limits_rad: [0.0; 6],
            upper_limits_rad: [0.0; 6],
            max_speed_rad_s: [0.0; 6],
        };
        for (i, j) in file.joints.into_iter().enumerate() {
            let fields = [
                ("alpha_prev_rad", j.alpha_prev_rad),
                ("a_prev_m", j.a_prev_m),
                ("d_m", j.d_m),
                ("theta_offset_rad", j.theta_offset_rad),
                ("lower_limit_rad", j.lower_limit_rad),
                ("upper_limit_rad", j.upper_limit_rad),
                ("max_speed_deg_s", j.max_speed_deg_s),
            ];
            if let Some((field, value)) = fields.iter().find(|(_, v)| !v.is_finite()) {
                return Err(ArmError::NonFinite { joint: i, name: j.name, field, value: *value });
            }
            if j.lower_limit_rad >= j.upper_limit_rad {
                return Err(ArmError::InvalidLimits {
                    joint: i,
                    name: j.name,
                    lower_rad: j.lower_limit_rad,
                    upper_rad: j.upper_limit_rad,
                });
            }
            if j.max_speed_deg_s <= 0.0 {
                return Err(ArmError::InvalidSpeed { joint: i, name: j.name, speed_deg_s: j.max_speed_deg_s });
            }
            arm.lower_limits_rad[i] = j.lower_limit_rad;
            arm.upper_limits_rad[i] = j.upper_limit_rad;
            arm.max_speed_rad_s[i] = j.max_speed_deg_s.to_radians();
            arm.joints.push(DhJoint {
                name: j.name,
                alpha_prev_rad: j.alpha_prev_rad,
                a_prev_m: j.a_prev_m,
                d_m: j.d_m,
                theta_offset_rad: j.theta_offset_rad,
            });
        }
        Ok(arm)
    }

    /// Reads a URDF robot description from `path`: see [`Arm::from_urdf_str`].
    ///
    /// # Errors
    /// [`ArmError::Urdf`] when the file cannot be read, and those of [`Arm::from_urdf_str`].
    pub fn from_urdf(path: impl AsRef<std::path::Path>) -> Result<Arm, ArmError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ArmError::Urdf { reason: format!("cannot read {}: {e}", path.display()) })?;
        Arm::from_urdf_str(&text)
    }

    /// Builds the arm from a URDF serial chain of six revolute joints (origin `xyz`/`rpy`, `axis`,
    /// `limit` lower/upper/velocity; `fixed` joints between them are folded in), converted to the
    /// modified-DH chain this module computes with ([`crate::robot::urdf::UrdfChain::to_dh`]).
    ///
    /// Frames: `base` is the chain's root link; `flange` is the child link of the sixth revolute
    /// joint (fixed joints after it, e.g. a `tool0` frame, are not part of the flange, since `Arm`
    /// carries no tool transform). Speed limits are the URDF's `velocity`, rad/s.
    ///
    /// # Errors
    /// [`ArmError::Urdf`] for malformed XML, missing or non-numeric attributes, a chain that is not
    /// six revolute joints, or one that modified DH cannot express (a root frame whose x axis does
    /// not meet the first joint axis at a right angle, or a flange frame whose z axis is not the last
    /// joint axis); [`ArmError::InvalidLimits`] and [`ArmError::InvalidSpeed`] for bad limits.
    pub fn from_urdf_str(text: &str) -> Result<Arm, ArmError> {
        let chain = crate::robot::urdf::UrdfChain::parse(text)?;
        if chain.joints.len() != N_JOINTS {
            return Err(ArmError::JointCount { found: chain.joints.len(), expected: N_JOINTS });
        }
        let dh = chain.to_dh()?;
        let mut arm =
            Arm { joints: dh, lower_limits_rad: [0.0; 6], upper_limits_rad: [0.0; 6], max_speed_rad_s: [0.0; 6] };
        for (i, j) in chain.joints.iter().enumerate() {
            if j.lower_rad >= j.upper_rad {
                return Err(ArmError::InvalidLimits {
                    joint: i,
                    name: j.name.clone(),
                    lower_rad: j.lower_rad,
                    upper_rad: j.upper_rad,
                });
            }
            if !(j.velocity_rad_s > 0.0 && j.velocity_rad_s.is_finite()) {
                return Err(ArmError::InvalidSpeed {
                    joint: i,
                    name: j.name.clone(),
                    speed_deg_s: j.velocity_rad_s.to_degrees(),
                });
            }
            arm.lower_limits_rad[i] = j.lower_rad;
            arm.upper_limits_rad[i] = j.upper_rad;
            arm.max_speed_rad_s[i] = j.velocity_rad_s;
        }
        Ok(arm)
    }

    /// Every joint frame at `q_rad`: element `i` is `base_from_frame_{i+1}`, the modified-DH frame of
    /// joint `i + 1` (origin on that joint's axis, z along it), so the last element is
    /// `base_from_flange`. The link between joint `i` and joint `i + 1` runs between the origins of
    /// elements `i − 1` and `i` (the base origin for `i = 0`); [`crate::robot::collision`] puts its capsules there.
    #[must_use]
    pub fn joint_frames(&self, q_rad: &[f64; 6]) -> [Isometry3<f64>; 6] {
        let mut frames = [Isometry3::identity(); 6];
        let mut base_from_joint = Isometry3::identity();
        for (i, (joint, &q)) in self.joints.iter().zip(q_rad).enumerate().take(N_JOINTS) {
            base_from_joint *= joint.prev_from_this(q);
            frames[i] = base_from_joint;
        }
        frames
    }

    /// Forward kinematics: `base_from_flange` at joint angles `q_rad`
    /// (`T_1(q_1) · … · T_6(q_6)`, see [`DhJoint::prev_from_this`]).
    #[must_use]
    pub fn forward_kinematics(&self, q_rad: &[f64; 6]) -> Isometry3<f64> {
        self.joints
            .iter()
            .zip(q_rad)
            .fold(Isometry3::identity(), |base_from_prev, (joint, &q)| base_from_prev * joint.prev_from_this(q))
    }

    /// The geometric Jacobian at `q_rad`, in the base frame: rows 0–2 map joint rates (rad/s) to the
    /// flange origin's linear velocity (m/s), rows 3–5 to the flange's angular velocity (rad/s).
    #[must_use]
    pub fn jacobian(&self, q_rad: &[f64; 6]) -> Matrix6<f64> {
        self.forward_kinematics_and_jacobian(q_rad).1
    }

    /// `base_from_flange` and the geometric Jacobian (see [`Arm::jacobian`]) in one pass.
    #[must_use]
    pub fn forward_kinematics_and_jacobian(&self, q_rad: &[f64; 6]) -> (Isometry3<f64>, Matrix6<f64>) {
        let mut base_from_joint = Isometry3::identity();
        let mut axes_in_base = [Vector3::zeros(); 6];
        let mut origins_in_base = [Vector3::zeros(); 6];
        for (i, (joint, &q)) in self.joints.iter().zip(q_rad).enumerate() {
            base_from_joint *= joint.prev_from_this(q);
            // Joint i turns about the z axis of its own frame, through that frame's origin.
            axes_in_base[i] = base_from_joint.rotation * Vector3::z();
            origins_in_base[i] = base_from_joint.translation.vector;
        }
        let flange_in_base = base_from_joint.translation.vector;
        let mut jac = Matrix6::zeros();
        for i in 0..self.joints.len().min(N_JOINTS) {
            let z = axes_in_base[i];
            let v = z.cross(&(flange_in_base - origins_in_base[i]));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        (base_from_joint, jac)
    }

    /// Whether every joint of `q_rad` lies within its limits (inclusive).
    #[must_use]
    pub fn within_limits(&self, q_rad: &[f64; 6]) -> bool {
        (0..N_JOINTS).all(|i| q_rad[i] >= self.lower_limits_rad[i] && q_rad[i] <= self.upper_limits_rad[i])
    }

    /// Brings each joint within its limits: first by a whole number of turns when one fits (the
    /// flange pose is unchanged), otherwise by clamping to the nearer limit.
    #[must_use]
    pub fn wrap_and_clamp(&self, q_rad: &[f64; 6]) -> [f64; 6] {
        let tau = std::f64::consts::TAU;
        let mut out = *q_rad;
        for (i, qi) in out.iter_mut().enumerate() {
            let (lo, hi) = (self.lower_limits_rad[i], self.upper_limits_rad[i]);
            if *qi > hi {
                let wrapped = *qi - tau * ((*qi - hi) / tau).ceil();
                *qi = if wrapped >= lo { wrapped } else { hi };
            } else if *qi < lo {
                let wrapped = *qi + tau * ((lo - *qi) / tau).ceil();
                *qi = if wrapped <= hi { wrapped } else { lo };
            }
        }
        out
    }

    /// Flange pose error of `q_rad` against `base_from_flange_goal`: (position error in m, angle of
    /// the residual rotation in rad).
    #[must_use]
    pub fn pose_error(&self, base_from_flange_goal: &Isometry3<f64>, q_rad: &[f64; 6]) -> (f64, f64) {
        let e = pose_error_vector(base_from_flange_goal, &self.forward_kinematics(q_rad));
        (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm())
    }

    /// Numerical inverse kinematics: joint angles within the limits whose flange pose matches
    /// `base_from_flange_goal` to the tolerances of `opts`.
    ///
    /// Levenberg–Marquardt on the 6-D pose error (position in m, rotation vector in rad, both in
    /// the base frame) with the analytic geometric Jacobian. After every step each joint is brought
    /// within its limits ([`Arm::wrap_and_clamp`]); a step that does not lower the error is
    /// rejected and the damping raised. One attempt starts from `q_seed` (itself wrapped and
    /// clamped), then `opts.perturbed_restarts` more from a fixed set of perturbations of it (drawn
    /// from a fixed-seed stream, so the result is deterministic). Of the attempts that converge,
    /// the one nearest `q_seed` (Euclidean distance in joint space) is returned.
    ///
    /// # Errors
    /// [`ArmError::NonFiniteInput`] for a NaN/infinite goal or seed, [`ArmError::InvalidOptions`]
    /// for non-positive tolerances, and [`ArmError::IkNotConverged`] when no attempt converges
    /// (the goal is out of reach or needs joints beyond the limits).
    pub fn inverse_kinematics(
        &self,
        base_from_flange_goal: &Isometry3<f64>,
        q_seed: &[f64; 6],
        opts: &IkOptions,
    ) -> Result<[f64; 6], ArmError> {
        let goal_finite = base_from_flange_goal.translation.vector.iter().all(|v| v.is_finite())
            && base_from_flange_goal.rotation.coords.iter().all(|v| v.is_finite());
        if !goal_finite {
            return Err(ArmError::NonFiniteInput { what: "IK goal base_from_flange" });
        }
        if !q_seed.iter().all(|v| v.is_finite()) {
            return Err(ArmError::NonFiniteInput { what: "IK seed" });
        }
        for (field, value) in [
            ("position_tolerance_m", opts.position_tolerance_m),
            ("rotation_tolerance_rad", opts.rotation_tolerance_rad),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(ArmError::InvalidOptions { field, value });
            }
        }
        if !(opts.max_perturbation_rad >= 0.0 && opts.max_perturbation_rad.is_finite()) {
            return Err(ArmError::InvalidOptions { field: "max_perturbation_rad", value: opts.max_perturbation_rad });
        }

        let seed = self.wrap_and_clamp(q_seed);
        let mut rng = ChaCha8Rng::seed_from_u64(IK_RESTART_SEED);
        let n_restarts = opts.perturbed_restarts;
        let mut best: Option<([f64; 6], f64)> = None;
        let mut closest_miss: Option<(f64, f64)> = None;
        for k in 0..=n_restarts {
            let start = if k == 0 {
                seed
            } else {
                let scale = opts.max_perturbation_rad * k as f64 / n_restarts as f64;
                let mut q = seed;
                for qi in &mut q {
                    *qi += scale * rng.random_range(-1.0..=1.0);
                }
                self.wrap_and_clamp(&q)
            };
            let attempt = self.solve_from(base_from_flange_goal, &start, opts);
            if attempt.converged {
                let dist = joint_distance(&attempt.q_rad, &seed);
                if best.is_none_or(|(_, d)| dist < d) {
                    best = Some((attempt.q_rad, dist));
                }
            } else if closest_miss.is_none_or(|(p, _)| attempt.position_error_m < p) {
                closest_miss = Some((attempt.position_error_m, attempt.rotation_error_rad));
            }
        }
        match best {
            Some((q, _)) => Ok(q),
            None => {
                let (p, r) = closest_miss.unwrap_or((f64::INFINITY, f64::INFINITY));
                Err(ArmError::IkNotConverged {
                    attempts: n_restarts + 1,
                    best_position_error_m: p,
                    best_rotation_error_rad: r,
                })
            }
        }
    }

    /// One Levenberg–Marquardt run from `start` (already within the limits).
    fn solve_from(&self, goal: &Isometry3<f64>, start: &[f64; 6], opts: &IkOptions) -> Attempt {
        // Largest joint step per iteration, rad: keeps the linearisation honest far from the goal.
        const MAX_STEP_RAD: f64 = 0.5;
        const LAMBDA_MIN: f64 = 1e-12;
        const LAMBDA_MAX: f64 = 1e8;

        let converged = |e: &Vector6<f64>| {
            e.fixed_rows::<3>(0).norm() <= opts.position_tolerance_m
                && e.fixed_rows::<3>(3).norm() <= opts.rotation_tolerance_rad
        };
        let mut q = *start;
        let (pose, mut jac) = self.forward_kinematics_and_jacobian(&q);
        let mut e = pose_error_vector(goal, &pose);
        let mut cost = e.norm_squared();
        let mut lambda = 1e-3;
        for _ in 0..opts.max_iterations {
            if converged(&e) {
                break;
            }
            let jt = jac.transpose();
            let a = jt * jac + Matrix6::identity() * lambda;
            let g = jt * e;
            let Some(mut dq) = a.cholesky().map(|c| c.solve(&g)) else {
                lambda = (lambda * 10.0).min(LAMBDA_MAX);
                continue;
            };
            let step = dq.amax();
            if step > MAX_STEP_RAD {
                dq *= MAX_STEP_RAD / step;
            }
            let mut q_try = q;
            for (qi, dqi) in q_try.iter_mut().zip(dq.iter()) {
                *qi += dqi;
            }
            let q_try = self.wrap_and_clamp(&q_try);
            let (pose_try, jac_try) = self.forward_kinematics_and_jacobian(&q_try);
            let e_try = pose_error_vector(goal, &pose_try);
            let cost_try = e_try.norm_squared();
            if cost_try < cost {
                q = q_try;
                jac = jac_try;
                e = e_try;
                cost = cost_try;
                lambda = (lambda / 3.0).max(LAMBDA_MIN);
            } else {
                lambda *= 5.0;
                if lambda > LAMBDA_MAX {
                    break; // stuck: at a joint limit or a local minimum
                }
            }
        }
        Attempt {
            q_rad: q,
            position_error_m: e.fixed_rows::<3>(0).norm(),
            rotation_error_rad: e.fixed_rows::<3>(3).norm(),
            converged: converged(&e) && self.within_limits(&q),
        }
    }
}

/// The 6-D error that takes `current` to `goal`, in the base frame: position difference (m)
/// stacked over the rotation vector of `goal.rotation · current.rotation⁻¹` (rad).
fn pose_error_vector(goal: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = goal.translation.vector - current.translation.vector;
    let dw = (goal.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dw.x, dw.y, dw.z)
}

/// Euclidean distance between two joint vectors, rad.
fn joint_distance(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_q(arm: &Arm, rng: &mut ChaCha8Rng) -> [f64; 6] {
        let mut q = [0.0; 6];
        for (i, qi) in q.iter_mut().enumerate() {
            *qi = rng.random_range(arm.lower_limits_rad[i]..=arm.upper_limits_rad[i]);
        }
        q
    }

    #[test]
    fn embedded_description_parses() {
        let arm = Arm::from_toml_str(AUBO_I5_TOML).expect("valid");
        assert_eq!(arm.joints.len(), 6);
        assert_eq!(arm.lower_limits_rad, [-3.05; 6]);
        assert_eq!(arm.upper_limits_rad, [3.05; 6]);
        assert!((arm.max_speed_rad_s[0] - 150f64.to_radians()).abs() < 1e-15);
        assert!((arm.max_speed_rad_s[5] - 180f64.to_radians()).abs() < 1e-15);
        assert!((arm.joints[2].a_prev_m - 0.408).abs() < 1e-15);
    }

    #[test]
    fn fk_at_zero_matches_reference() {
        let arm = Arm::aubo_i5();
        let p = arm.forward_kinematics(&[0.0; 6]).translation.vector;
        assert!((p - Vector3::new(0.0, -0.2155, 1.0085)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn reach_is_a2_a3_d5() {
        let arm = Arm::aubo_i5();
        let reach = arm.joints[2].a_prev_m + arm.joints[3].a_prev_m + arm.joints[4].d_m;
        assert!((reach - 0.8865).abs() < 1e-12);
    }

    #[test]
    fn bad_descriptions_are_errors() {
        assert!(matches!(Arm::from_toml_str("not toml ["), Err(ArmError::Parse { .. })));
        let five = AUBO_I5_TOML.rsplit_once("[[joints]]").map(|(head, _)| head).expect("has joints");
        assert!(matches!(Arm::from_toml_str(five), Err(ArmError::JointCount { found: 5, expected: 6 })));
        let swapped = AUBO_I5_TOML.replacen("lower_limit_rad = -3.05", "lower_limit_rad = 3.5", 1);
        assert!(matches!(Arm::from_toml_str(&swapped), Err(ArmError::InvalidLimits { joint: 0, .. })));
        let nan = AUBO_I5_TOML.replacen("d_m = 0.122", "d_m = nan", 1);
        assert!(matches!(Arm::from_toml_str(&nan), Err(ArmError::NonFinite { joint: 0, field: "d_m", .. })));
        let slow = AUBO_I5_TOML.replacen("max_speed_deg_s = 150.0", "max_speed_deg_s = 0.0", 1);
        assert!(matches!(Arm::from_toml_str(&slow), Err(ArmError::InvalidSpeed { .. })));
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = Arm::aubo_i5();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let q = random_q(&arm, &mut rng);
            let (pose, jac) = arm.forward_kinematics_and_jacobian(&q);
            let h = 1e-7;
            for i in 0..6 {
                let mut qh = q;
                qh[i] += h;
                let e = pose_error_vector(&arm.forward_kinematics(&qh), &pose) / h;
                assert!((e - jac.column(i)).norm() < 1e-5, "column {i}: {e} vs {}", jac.column(i));
            }
        }
    }

    #[test]
    fn fk_ik_round_trip_over_random_joints() {
        let arm = Arm::aubo_i5();
        let opts = IkOptions::default();
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        let n = 250;
        for case in 0..n {
            let q_true = random_q(&arm, &mut rng);
            let goal = arm.forward_kinematics(&q_true);
            let mut seed = q_true;
            for s in &mut seed {
                *s += rng.random_range(-0.3..=0.3);
            }
            let q = arm
                .inverse_kinematics(&goal, &seed, &opts)
                .unwrap_or_else(|e| panic!("case {case}: q_true {q_true:?}: {e}"));
            assert!(arm.within_limits(&q));
            let (ep, er) = arm.pose_error(&goal, &q);
            assert!(ep <= 1e-6 && er <= 1e-6, "case {case}: {ep} m, {er} rad");
        }
    }

    #[test]
    fn ik_is_deterministic_and_prefers_the_seed_branch() {
        let arm = Arm::aubo_i5();
        let q_true = [0.3, -0.4, 1.2, 0.5, -1.0, 0.7];
        let goal = arm.forward_kinematics(&q_true);
        let seed = [0.32, -0.38, 1.18, 0.52, -0.98, 0.69];
        let a = arm.inverse_kinematics(&goal, &seed, &IkOptions::default()).expect("reachable");
        let b = arm.inverse_kinematics(&goal, &seed, &IkOptions::default()).expect("reachable");
        assert_eq!(a, b);
        assert!(joint_distance(&a, &q_true) < 1e-5, "{a:?}");
    }

    #[test]
    fn unreachable_goal_is_an_error() {
        let arm = Arm::aubo_i5();
        let goal = Isometry3::translation(2.0, 0.0, 0.5);
        let err = arm.inverse_kinematics(&goal, &[0.0; 6], &IkOptions::default()).expect_err("out of reach");
        assert!(matches!(err, ArmError::IkNotConverged { attempts: 13, .. }), "{err}");
        let nan_goal = Isometry3::translation(f64::NAN, 0.0, 0.5);
        assert!(matches!(
            arm.inverse_kinematics(&nan_goal, &[0.0; 6], &IkOptions::default()),
            Err(ArmError::NonFiniteInput { .. })
        ));
    }

    #[test]
    fn joint_frames_end_at_the_flange_and_start_on_the_joint_axes() {
        let arm = Arm::aubo_i5();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let q = random_q(&arm, &mut rng);
            let frames = arm.joint_frames(&q);
            let flange = arm.forward_kinematics(&q);
            assert!((frames[5].to_homogeneous() - flange.to_homogeneous()).norm() < 1e-12);
            // The Jacobian's columns are the joint axes z_i through the frame origins.
            let jac = arm.jacobian(&q);
            for (i, f) in frames.iter().enumerate() {
                let z = f.rotation * Vector3::z();
                assert!((z - jac.fixed_view::<3, 1>(3, i)).norm() < 1e-12, "axis {i}");
            }
        }
        // At q = 0 the arm stands straight up: joint 1 at the shoulder height d1, joint 2 offset d2.
        let f = arm.joint_frames(&[0.0; 6]);
        assert!((f[0].translation.vector - Vector3::new(0.0, 0.0, 0.122)).norm() < 1e-12);
        assert!((f[1].translation.vector - Vector3::new(0.0, -0.1215, 0.122)).norm() < 1e-12);
        assert!((f[3].translation.vector - Vector3::new(0.0, -0.1215, 0.906)).norm() < 1e-12);
    }

    #[test]
    fn wrap_and_clamp_keeps_the_pose_when_a_turn_fits() {
        let arm = Arm::aubo_i5();
        let q = [3.5, -3.5, 0.0, 10.0, 3.1, -3.1];
        let w = arm.wrap_and_clamp(&q);
        assert!(arm.within_limits(&w));
        assert!((w[0] - (3.5 - std::f64::consts::TAU)).abs() < 1e-12);
        assert!((w[1] - (-3.5 + std::f64::consts::TAU)).abs() < 1e-12);
        assert!((w[3] - (10.0 - 2.0 * std::f64::consts::TAU)).abs() < 1e-12);
        assert_eq!(w[4], 3.05);
        assert_eq!(w[5], -3.05);
    }
}
