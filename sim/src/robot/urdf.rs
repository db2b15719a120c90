//! A minimal reader of URDF serial chains (revolute and fixed joints: `origin` xyz/rpy, `axis`,
//! `limit`), its forward kinematics with plain 4 × 4 homogeneous matrices, and the conversion of a
//! chain to the modified-DH joints [`crate::robot::arm::Arm`] computes with.
//!
//! Only what a kinematic chain needs is read: `<robot>`, its `<joint>` elements and their
//! `<parent>`, `<child>`, `<origin>`, `<axis>` and `<limit>`; links, visuals, collisions, inertials,
//! transmissions and text are skipped. The XML is read by [`crate::robot::xml`].
//!
//! ```
//! use sim::robot::arm::Arm;
//! use sim::robot::urdf::{UrdfChain, AUBO_I5_URDF};
//! let chain = UrdfChain::parse(AUBO_I5_URDF)?;
//! let arm = Arm::from_urdf_str(AUBO_I5_URDF)?;
//! let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
//! let from_matrices = chain.forward_kinematics(&q);
//! let from_dh = arm.forward_kinematics(&q).to_homogeneous();
//! assert!((from_matrices - from_dh).norm() < 1e-12);
//! # Ok::<(), sim::robot::arm::ArmError>(())
//! ```

use std::collections::HashSet;

use nalgebra::{Matrix3, Matrix4, Unit, Vector3};

use crate::robot::dh::DhJoint;
use crate::robot::xml::{parse_xml, XmlElement};

/// A URDF robot description that could not be parsed, is not a serial chain, or has no modified-DH form.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("URDF: {reason}")]
pub struct UrdfError {
    /// What is wrong, with the line, joint or element named.
    pub reason: String,
}

impl From<crate::robot::xml::XmlError> for UrdfError {
    fn from(e: crate::robot::xml::XmlError) -> Self {
        UrdfError { reason: e.to_string() }
    }
}

/// The AUBO i5 as a URDF chain, written from the joint-origin table of
/// `docs/reference/robot-physics-gpu.md` ("AUBO i5 kinematics", from AuboRobot/aubo_robot's
/// `aubo_i5.urdf`): origins, axes and the ±3.05 rad limits are the vendor file's; the velocities are
/// the datasheet figures of `assets/robots/aubo_i5.toml` (150°/s joints 1–3, 180°/s joints 4–6).
/// Links carry no geometry. It is the independent description the DH table is tested against; the file is
/// `assets/robots/aubo_i5.urdf`.
pub const AUBO_I5_URDF: &str = include_str!("../../../assets/robots/aubo_i5.urdf");

/// Tolerance of the geometric tests of the DH conversion (parallel axes, points on lines), m or
/// unitless: far above f64 round-off of arm-sized chains, far below any real offset.
const GEOMETRY_EPS: f64 = 1e-9;

/// One revolute joint of a URDF chain, with the fixed joints before it folded into its origin.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfJoint {
    /// The joint's `name`.
    pub name: String,
    /// The link it hangs from (`<parent link>`); for a joint after fixed joints, the parent of the first of them.
    pub parent_link: String,
    /// The link it moves (`<child link>`).
    pub child_link: String,
    /// `prev_from_joint` at zero joint angle as a homogeneous matrix (metres): the previous revolute
    /// joint's child link (or the root link) to this joint's frame — the product of the `<origin>`s
    /// (translation `xyz`, then the rotation `Rz(yaw)·Ry(pitch)·Rx(roll)` of `rpy`) of any fixed joints
    /// in between and of this joint.
    pub prev_from_joint: Matrix4<f64>,
    /// Rotation axis in the joint frame (`<axis xyz>`, normalised; URDF's default is x).
    pub axis: Unit<Vector3<f64>>,
    /// Lower limit, rad (`<limit lower>`, URDF default 0).
    pub lower_rad: f64,
    /// Upper limit, rad (`<limit upper>`, URDF default 0).
    pub upper_rad: f64,
    /// Speed limit, rad/s (`<limit velocity>`, required).
    pub velocity_rad_s: f64,
}

/// A serial chain of revolute joints read from a URDF: from the root link to the child link of the
/// last revolute joint (the flange).
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfChain {
    /// The root link (the arm's `base` frame).
    pub root_link: String,
    /// The child link of the last revolute joint (the arm's `flange` frame).
    pub flange_link: String,
    /// The revolute joints from the root outwards.
    pub joints: Vec<UrdfJoint>,
}

/// A `<joint>` as written, before the chain is assembled.
struct RawJoint {
    name: String,
    kind: String,
    parent: String,
    child: String,
    origin: Matrix4<f64>,
    axis: Vector3<f64>,
    lower: f64,
    upper: f64,
    velocity: Option<f64>,
}

fn urdf_error(reason: String) -> UrdfError {
    UrdfError { reason }
}

/// Reads `n` finite numbers separated by whitespace from attribute `key` of `element` (or `default`).
fn numbers<const N: usize>(
    element: Option<&XmlElement>,
    key: &str,
    default: [f64; N],
    joint: &str,
) -> Result<[f64; N], UrdfError> {
    let Some(text) = element.and_then(|e| e.attribute(key)) else {
        return Ok(default);
    };
    let values: Vec<f64> = text
        .split_whitespace()
        .map(str::parse::<f64>)
        .collect::<Result<_, _>>()
        .map_err(|_| urdf_error(format!("joint `{joint}`: `{key}` = \"{text}\" is not {N} numbers")))?;
    let array: [f64; N] = values
        .try_into()
        .map_err(|_| urdf_error(format!("joint `{joint}`: `{key}` = \"{text}\" is not {N} numbers")))?;
    if array.iter().any(|v| !v.is_finite()) {
        return Err(urdf_error(format!("joint `{joint}`: `{key}` = \"{text}\" is not finite")));
    }
    Ok(array)
}

/// One number attribute of `<limit>` (or `default` when absent).
fn limit_value(limit: Option<&XmlElement>, key: &str, joint: &str) -> Result<Option<f64>, UrdfError> {
    Ok(if limit.and_then(|l| l.attribute(key)).is_some() {
        Some(numbers::<1>(limit, key, [0.0], joint)?[0])
    } else {
        None
    })
}

/// The homogeneous matrix of a URDF `<origin>`: translation `xyz`, rotation `Rz(y)·Ry(p)·Rx(r)` of
/// `rpy` = (r, p, y), written out element by element (independent of the quaternion code of `arm`).
#[must_use]
pub fn origin_matrix(xyz_m: [f64; 3], rpy_rad: [f64; 3]) -> Matrix4<f64> {
    let (sr, cr) = rpy_rad[0].sin_cos();
    let (sp, cp) = rpy_rad[1].sin_cos();
    let (sy, cy) = rpy_rad[2].sin_cos();
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    homogeneous(&(rz * ry * rx), &Vector3::from(xyz_m))
}

/// The homogeneous matrix of a rotation by `angle_rad` about the unit `axis` (Rodrigues' formula).
#[must_use]
pub fn axis_angle_matrix(axis: &Unit<Vector3<f64>>, angle_rad: f64) -> Matrix4<f64> {
    let (s, c) = angle_rad.sin_cos();
    let k = Matrix3::new(0.0, -axis.z, axis.y, axis.z, 0.0, -axis.x, -axis.y, axis.x, 0.0);
    homogeneous(&(Matrix3::identity() + k * s + k * k * (1.0 - c)), &Vector3::zeros())
}

fn homogeneous(r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::<f64>::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    m
}

fn column(m: &Matrix4<f64>, j: usize) -> Vector3<f64> {
    Vector3::new(m[(0, j)], m[(1, j)], m[(2, j)])
}

impl UrdfChain {
    /// Reads the chain of a URDF document: the `<robot>`'s joints from its root link (the one link
    /// that is a parent but never a child) outwards, following at each link the child joint whose
    /// subtree holds the most revolute joints (the first in document order on a tie), up to the last
    /// revolute joint. Fixed joints before it are folded into the next revolute joint's origin;
    /// whatever follows it (a `tool0` frame, gripper fingers) is ignored.
    ///
    /// # Errors
    /// [`UrdfError`] for malformed XML, a root element other than `<robot>`, a joint without a
    /// name, type, parent or child, non-numeric `xyz`/`rpy`/limits, a zero axis, a revolute joint
    /// without `<limit velocity>`, no single root link, no revolute joint, or a joint type other than
    /// `revolute` or `fixed` on the chain (continuous, prismatic, planar and floating joints are not
    /// modelled).
    pub fn parse(text: &str) -> Result<UrdfChain, UrdfError> {
        let robot = parse_xml(text)?;
        if robot.name != "robot" {
            return Err(urdf_error(format!("the root element is <{}>, not <robot>", robot.name)));
        }
        let raw = robot.children.iter().filter(|e| e.name == "joint").map(raw_joint).collect::<Result<Vec<_>, _>>()?;
        let children: HashSet<&str> = raw.iter().map(|j| j.child.as_str()).collect();
        let mut roots: Vec<&str> = Vec::new();
        for j in &raw {
            if !children.contains(j.parent.as_str()) && !roots.contains(&j.parent.as_str()) {
                roots.push(&j.parent);
            }
        }
        let root = match roots.as_slice() {
            [root] => root.to_string(),
            [] => return Err(urdf_error("no root link: the joints form no tree (or there are none)".to_string())),
            many => return Err(urdf_error(format!("more than one root link: {}", many.join(", ")))),
        };

        // Walk down from the root, preferring the branch with the most revolute joints.
        let mut path: Vec<&RawJoint> = Vec::new();
        let mut link = root.as_str();
        let mut visited: HashSet<&str> = HashSet::new();
        while visited.insert(link) {
            let mut best: Option<(&RawJoint, usize)> = None;
            for j in raw.iter().filter(|j| j.parent == link) {
                let n = revolute_below(&raw, j, &mut HashSet::new());
                if best.is_none_or(|(_, m)| n > m) {
                    best = Some((j, n));
                }
            }
            let Some((j, _)) = best else { break };
            path.push(j);
            link = &j.child;
        }
        let Some(last) = path.iter().rposition(|j| j.kind == "revolute") else {
            return Err(urdf_error(format!("no revolute joint below the root link `{root}`")));
        };
        path.truncate(last + 1);

        let mut joints = Vec::new();
        let mut pending = Matrix4::<f64>::identity();
        let mut pending_parent: Option<&str> = None;
        for j in path {
            match j.kind.as_str() {
                "fixed" => {
                    pending *= j.origin;
                    pending_parent.get_or_insert(j.parent.as_str());
                }
                "revolute" => {
                    let Some(velocity) = j.velocity else {
                        return Err(urdf_error(format!("joint `{}`: revolute joint without <limit velocity>", j.name)));
                    };
                    let axis = Unit::try_new(j.axis, GEOMETRY_EPS)
                        .ok_or_else(|| urdf_error(format!("joint `{}`: the axis is zero", j.name)))?;
                    joints.push(UrdfJoint {
                        name: j.name.clone(),
                        parent_link: pending_parent.take().unwrap_or(j.parent.as_str()).to_string(),
                        child_link: j.child.clone(),
                        prev_from_joint: pending * j.origin,
                        axis,
                        lower_rad: j.lower,
                        upper_rad: j.upper,
                        velocity_rad_s: velocity,
                    });
                    pending = Matrix4::<f64>::identity();
                }
                other => {
                    return Err(urdf_error(format!(
                        "joint `{}`: type `{other}` is not supported (revolute or fixed only)",
                        j.name
                    )))
                }
            }
        }
        let flange_link = joints.last().map(|j| j.child_link.clone()).unwrap_or_default();
        Ok(UrdfChain { root_link: root, flange_link, joints })
    }

    /// `base_from_link` of every revolute joint's child link at joint angles `q_rad` (one per joint;
    /// missing angles count as 0), by plain homogeneous-matrix products:
    /// `T = Π_k prev_from_joint_k · Rot(axis_k, q_k)`.
    #[must_use]
    pub fn link_frames(&self, q_rad: &[f64]) -> Vec<Matrix4<f64>> {
        let mut t = Matrix4::<f64>::identity();
        self.joints
            .iter()
            .enumerate()
            .map(|(k, j)| {
                t = t * j.prev_from_joint * axis_angle_matrix(&j.axis, q_rad.get(k).copied().unwrap_or(0.0));
                t
            })
            .collect()
    }

    /// `base_from_flange` at joint angles `q_rad` as a homogeneous matrix (see [`UrdfChain::link_frames`]).
    #[must_use]
    pub fn forward_kinematics(&self, q_rad: &[f64]) -> Matrix4<f64> {
        self.link_frames(q_rad).last().copied().unwrap_or_else(Matrix4::identity)
    }

    /// The chain as modified (Craig) DH joints with the same forward kinematics: the joint axes are
    /// taken as lines in the base frame at zero angles; DH frame k has its z on axis k and its x on
    /// the common normal from axis k to axis k + 1 (the cross product of the axes where they meet; for
    /// parallel axes the normal through the foot of the previous normal, so d_k = 0 there); the last DH
    /// frame is the flange link. The base frame's x axis plays the previous normal of joint 1.
    ///
    /// # Errors
    /// [`UrdfError`] when the chain is empty, when the flange link's z axis is not the last joint
    /// axis through its origin (modified DH would need a tool transform, which `Arm` does not carry),
    /// or when the base frame's x axis does not meet the first joint axis at a right angle (it would
    /// need a base transform).
    pub fn to_dh(&self) -> Result<Vec<DhJoint>, UrdfError> {
        let n = self.joints.len();
        if n == 0 {
            return Err(urdf_error("the chain has no joints".to_string()));
        }
        // Joint axes as lines (point, unit direction) in the base frame at q = 0.
        let frames = self.link_frames(&[]);
        let lines: Vec<(Vector3<f64>, Vector3<f64>)> = frames
            .iter()
            .zip(&self.joints)
            .map(|(f, j)| {
                let r = f.fixed_view::<3, 3>(0, 0).into_owned();
                (column(f, 3), (r * j.axis.into_inner()).normalize())
            })
            .collect();
        let flange = frames[n - 1];

        // DH frames D_0 (the base) … D_n (the flange) as homogeneous matrices.
        let mut dh_frames = vec![Matrix4::<f64>::identity()];
        // Foot on axis 1 of the previous normal (the base x axis): the closest point to that line.
        let mut foot = closest_points(&Vector3::zeros(), &Vector3::x(), &lines[0].0, &lines[0].1)
            .map_or(lines[0].0, |(_, on_axis)| on_axis);
        let mut prev_x = Vector3::x();
        for k in 0..n {
            let (p, z) = lines[k];
            let (origin, x) = if k + 1 == n {
                let (flange_origin, flange_x, flange_z) = (column(&flange, 3), column(&flange, 0), column(&flange, 2));
                let off_axis = (flange_origin - p) - z * z.dot(&(flange_origin - p));
                if flange_z.dot(&z) < 1.0 - GEOMETRY_EPS || off_axis.norm() > GEOMETRY_EPS {
                    return Err(urdf_error(format!(
                        "the flange link `{}` is not on the last joint's axis with z along it: modified DH \
                         would need a tool transform",
                        self.flange_link
                    )));
                }
                (flange_origin, flange_x)
            } else {
                let (q, w) = lines[k + 1];
                match closest_points(&p, &z, &q, &w) {
                    Some((on_this, on_next)) => {
                        let normal = on_next - on_this;
                        let x = if normal.norm() > GEOMETRY_EPS { normal.normalize() } else { z.cross(&w).normalize() };
                        foot = on_next;
                        (on_this, x)
                    }
                    None => {
                        // Parallel axes: any normal will do; the one through the previous foot keeps d_k = 0.
                        let origin = foot;
                        let to_next = q - origin;
                        let normal = to_next - z * z.dot(&to_next);
                        let x = if normal.norm() > GEOMETRY_EPS { normal.normalize() } else { prev_x };
                        foot = origin + normal;
                        (origin, x)
                    }
                }
            };
            let x = (x - z * z.dot(&x)).normalize();
            prev_x = x;
            let r = Matrix3::from_columns(&[x, z.cross(&x), z]);
            dh_frames.push(homogeneous(&r, &origin));
        }

        let mut joints = Vec::with_capacity(n);
        for (k, j) in self.joints.iter().enumerate() {
            let m = dh_frames[k].try_inverse().unwrap_or_else(Matrix4::identity) * dh_frames[k + 1];
            let (x, z, t) = (column(&m, 0), column(&m, 2), column(&m, 3));
            // z_k in frame k−1 is RotX(α)·ẑ = (0, −sin α, cos α); x_k is RotX(α)·RotZ(θ)·x̂.
            let alpha = (-z.y).atan2(z.z);
            let (sa, ca) = alpha.sin_cos();
            let dh = DhJoint {
                name: j.name.clone(),
                alpha_prev_rad: alpha,
                a_prev_m: t.x,
                d_m: -t.y * sa + t.z * ca,
                theta_offset_rad: (x.y * ca + x.z * sa).atan2(x.x),
            };
            let residual = (dh.prev_from_this(0.0).to_homogeneous() - m).norm();
            if residual > 1e-9 {
                let why = if k == 0 {
                    "the root frame's x axis does not meet the first joint axis at a right angle (a base transform would be needed)"
                } else {
                    "the joint frame has no modified-DH form"
                };
                return Err(urdf_error(format!("joint `{}`: {why} (residual {residual:.2e})", j.name)));
            }
            joints.push(dh);
        }
        Ok(joints)
    }
}

/// The closest points `(on line a, on line b)` of the lines `pa + s·da` and `pb + t·db` (unit
/// directions), or `None` when they are parallel.
fn closest_points(
    pa: &Vector3<f64>,
    da: &Vector3<f64>,
    pb: &Vector3<f64>,
    db: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let b = da.dot(db);
    let denom = 1.0 - b * b;
    if da.cross(db).norm() < GEOMETRY_EPS || denom <= 0.0 {
        return None;
    }
    let w0 = pa - pb;
    let (d, e) = (da.dot(&w0), db.dot(&w0));
    let s = (b * e - d) / denom;
    let t = (e - b * d) / denom;
    Some((pa + da * s, pb + db * t))
}

/// Revolute joints in the subtree that starts with joint `j` (itself included).
fn revolute_below<'a>(raw: &'a [RawJoint], j: &'a RawJoint, seen: &mut HashSet<&'a str>) -> usize {
    if !seen.insert(&j.child) {
        return 0; // a cycle in a malformed file: count nothing twice
    }
    let own = usize::from(j.kind == "revolute");
    own + raw.iter().filter(|c| c.parent == j.child).map(|c| revolute_below(raw, c, seen)).max().unwrap_or(0)
}

fn raw_joint(e: &XmlElement) -> Result<RawJoint, UrdfError> {
    let name = e.attribute("name").ok_or_else(|| urdf_error("a <joint> has no `name`".to_string()))?.to_string();
    let kind = e.attribute("type").ok_or_else(|| urdf_error(format!("joint `{name}` has no `type`")))?.to_string();
    let link_of = |tag: &str| -> Result<String, UrdfError> {
        e.child(tag)
            .and_then(|c| c.attribute("link"))
            .map(str::to_string)
            .ok_or_else(|| urdf_error(format!("joint `{name}` has no <{tag} link=\"…\">")))
    };
    let (parent, child) = (link_of("parent")?, link_of("child")?);
    let origin = e.child("origin");
    let xyz = numbers(origin, "xyz", [0.0; 3], &name)?;
    let rpy = numbers(origin, "rpy", [0.0; 3], &name)?;
    let axis = numbers(e.child("axis"), "xyz", [1.0, 0.0, 0.0], &name)?;
    let limit = e.child("limit");
    Ok(RawJoint {
        lower: limit_value(limit, "lower", &name)?.unwrap_or(0.0),
        upper: limit_value(limit, "upper", &name)?.unwrap_or(0.0),
        velocity: limit_value(limit, "velocity", &name)?,
        origin: origin_matrix(xyz, rpy),
        axis: Vector3::from(axis),
        name,
        kind,
        parent,
        child,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::arm::{Arm, ArmError};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_q(lower: &[f64], upper: &[f64], rng: &mut ChaCha8Rng) -> Vec<f64> {
        lower.iter().zip(upper).map(|(&lo, &hi)| rng.random_range(lo..=hi)).collect()
    }

    #[test]
    fn xml_reader_handles_urdf_syntax() {
        let doc = parse_xml(
            "<?xml version='1.0'?>\n<!DOCTYPE robot [ <!ENTITY x 'y'> ]>\n<!-- a <comment> -->\
             <robot name='r &amp; &#x41;'><link name=\"a\"><visual><![CDATA[<not a tag>]]></visual></link>\
             text<joint name = \"j\" type='fixed'/></robot>",
        )
        .expect("valid");
        assert_eq!(doc.name, "robot");
        assert_eq!(doc.attribute("name"), Some("r & A"));
        assert_eq!(doc.children.len(), 2);
        assert_eq!(doc.children[0].child("visual").map(|v| v.children.len()), Some(0));
        assert_eq!(doc.children[1].attribute("type"), Some("fixed"));
        for bad in
            ["<robot>", "<robot></link>", "<a/><b/>", "<robot name='x>", "<robot name=x/>", "", "<r a='&bogus;'/>"]
        {
            assert!(parse_xml(bad).is_err(), "{bad:?}");
        }
        let err = parse_xml("<robot>\n<joint>\n</robot>").expect_err("mismatched");
        assert!(err.to_string().contains("line 3"), "{err}");
    }

    #[test]
    fn aubo_urdf_chain_matches_the_dh_table() {
        // The issue's independent check: FK by homogeneous matrices from the URDF joint origins
        // against the modified-DH FK of `assets/robots/aubo_i5.toml`.
        let chain = UrdfChain::parse(AUBO_I5_URDF).expect("valid");
        assert_eq!(chain.root_link, "base_link");
        assert_eq!(chain.flange_link, "wrist3_Link");
        assert_eq!(chain.joints.len(), 6);
        let arm = Arm::aubo_i5();
        let at_zero = chain.forward_kinematics(&[0.0; 6]);
        assert!((column(&at_zero, 3) - Vector3::new(0.0, -0.2155, 1.0085)).norm() < 1e-12);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..500 {
            let q = random_q(&arm.lower_limits_rad, &arm.upper_limits_rad, &mut rng);
            let qa: [f64; 6] = std::array::from_fn(|i| q[i]);
            let urdf = chain.link_frames(&q);
            let dh = arm.joint_frames(&qa);
            // Every joint frame, not only the flange: the URDF link frames are the DH frames up to a
            // translation along the joint axis and a turn about it, so compare the axes and the flange.
            for (k, (u, d)) in urdf.iter().zip(&dh).enumerate() {
                let z_urdf = column(u, 2);
                let z_dh = d.rotation * Vector3::z();
                assert!((z_urdf - z_dh).norm() < 1e-12, "axis {k}");
                let off = column(u, 3) - d.translation.vector;
                assert!((off - z_dh * z_dh.dot(&off)).norm() < 1e-12, "frame {k} origin off the axis");
            }
            assert!((urdf[5] - dh[5].to_homogeneous()).norm() < 1e-12, "{q:?}");
        }
    }

    #[test]
    fn arm_from_aubo_urdf_equals_the_toml_arm() {
        let from_urdf = Arm::from_urdf_str(AUBO_I5_URDF).expect("valid");
        let arm = Arm::aubo_i5();
        assert_eq!(from_urdf.lower_limits_rad, arm.lower_limits_rad);
        assert_eq!(from_urdf.upper_limits_rad, arm.upper_limits_rad);
        for (a, b) in from_urdf.max_speed_rad_s.iter().zip(&arm.max_speed_rad_s) {
            assert!((a - b).abs() < 1e-12);
        }
        assert_eq!(from_urdf.joints[0].name, "shoulder_joint");
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for _ in 0..500 {
            let q: [f64; 6] =
                std::array::from_fn(|i| rng.random_range(arm.lower_limits_rad[i]..=arm.upper_limits_rad[i]));
            let d = (from_urdf.forward_kinematics(&q).to_homogeneous() - arm.forward_kinematics(&q).to_homogeneous())
                .norm();
            assert!(d < 1e-12, "{q:?}: {d}");
        }
        // And through a file.
        let path = std::env::temp_dir().join(format!("sim-urdf-test-{}.urdf", std::process::id()));
        std::fs::write(&path, AUBO_I5_URDF).expect("temp file");
        let read = Arm::from_urdf(&path);
        let _ = std::fs::remove_file(&path);
        assert_eq!(read.expect("valid"), from_urdf);
        assert!(matches!(Arm::from_urdf("/nonexistent/arm.urdf"), Err(ArmError::Urdf { .. })));
    }

    /// A 6R chain with skew, intersecting, parallel and coincident axes, fixed joints before, between
    /// and after the revolute ones, and a branch (a camera) that must not be followed.
    const ODD_URDF: &str = r#"<robot name="odd">
      <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
        <origin xyz="0.1 0 0" rpy="0.2 0 0"/></joint>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="2"/></joint>
      <joint name="camera" type="fixed"><parent link="l1"/><child link="cam"/><origin xyz="0 0.3 0"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="0.05 0.1 0.2" rpy="0.3 -0.4 0.5"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2"/></joint>
      <joint name="spacer" type="fixed"><parent link="l2"/><child link="l2b"/><origin xyz="0.3 0 0" rpy="0 0.1 0"/></joint>
      <joint name="j3" type="revolute"><parent link="l2b"/><child link="l3"/>
        <origin xyz="0 0.02 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="2"/></joint>
      <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
        <origin xyz="0.25 0.03 -0.01" rpy="0 0 0.7"/><axis xyz="-1 0 0"/><limit lower="-2" upper="2" velocity="3"/></joint>
      <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/>
        <origin xyz="0.1 0 0"/><axis xyz="1 0 0"/><limit lower="-2" upper="2" velocity="3"/></joint>
      <joint name="j6" type="revolute"><parent link="l5"/><child link="l6"/>
        <origin xyz="0.04 0.05 0.06" rpy="1 0.2 -0.3"/><axis xyz="0 0 2"/><limit lower="-2" upper="2" velocity="3"/></joint>
      <joint name="tool0" type="fixed"><parent link="l6"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>
    </robot>"#;

    #[test]
    fn dh_conversion_reproduces_an_odd_chain() {
        let chain = UrdfChain::parse(ODD_URDF).expect("valid");
        assert_eq!(chain.root_link, "world");
        assert_eq!(chain.flange_link, "l6");
        let names: Vec<&str> = chain.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["j1", "j2", "j3", "j4", "j5", "j6"]);
        assert_eq!(chain.joints[0].parent_link, "world", "the mount is folded into j1");
        let arm = Arm::from_urdf_str(ODD_URDF).expect("expressible");
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..300 {
            let q = random_q(&arm.lower_limits_rad, &arm.upper_limits_rad, &mut rng);
            let qa: [f64; 6] = std::array::from_fn(|i| q[i]);
            let d = (chain.forward_kinematics(&q) - arm.forward_kinematics(&qa).to_homogeneous()).norm();
            assert!(d < 1e-12, "{q:?}: {d}");
        }
    }

    #[test]
    fn unsupported_chains_are_errors() {
        let prismatic = ODD_URDF.replacen(r#"name="j3" type="revolute""#, r#"name="j3" type="prismatic""#, 1);
        let err = Arm::from_urdf_str(&prismatic).expect_err("prismatic");
        assert!(err.to_string().contains("prismatic"), "{err}");
        // The base's x axis misses joint 1: a base transform would be needed.
        let offset = ODD_URDF.replacen(r#"xyz="0.1 0 0" rpy="0.2 0 0""#, r#"xyz="0.1 0.2 0" rpy="0.2 0 0""#, 1);
        let err = Arm::from_urdf_str(&offset).expect_err("base offset");
        assert!(err.to_string().contains("base transform"), "{err}");
        // The last joint turns about the flange's x axis: a tool transform would be needed.
        let tool = ODD_URDF.replacen(r#"<axis xyz="0 0 2"/>"#, r#"<axis xyz="1 0 0"/>"#, 1);
        let err = Arm::from_urdf_str(&tool).expect_err("flange off axis");
        assert!(err.to_string().contains("tool transform"), "{err}");
        let five = AUBO_I5_URDF.replacen(
            r#"type="revolute">
    <parent link="wrist2_Link"/>"#,
            r#"type="fixed">
    <parent link="wrist2_Link"/>"#,
            1,
        );
        assert!(matches!(Arm::from_urdf_str(&five), Err(ArmError::JointCount { found: 5, .. })));
        let no_velocity = AUBO_I5_URDF.replacen(r#" velocity="2.6179938779914944""#, "", 1);
        assert!(matches!(Arm::from_urdf_str(&no_velocity), Err(ArmError::Urdf { .. })));
        let bad_number = AUBO_I5_URDF.replacen(r#"xyz="0 0 0.122""#, r#"xyz="0 zero 0.122""#, 1);
        assert!(matches!(Arm::from_urdf_str(&bad_number), Err(ArmError::Urdf { .. })));
        let swapped = AUBO_I5_URDF.replacen(r#"lower="-3.05" upper="3.05""#, r#"lower="3.05" upper="-3.05""#, 1);
        assert!(matches!(Arm::from_urdf_str(&swapped), Err(ArmError::InvalidLimits { joint: 0, .. })));
        assert!(matches!(Arm::from_urdf_str("<model/>"), Err(ArmError::Urdf { .. })));
    }
}
