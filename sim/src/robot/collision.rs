//! Collision check of the AUBO i5's links and the Azure Kinect on its flange against the canopy.
//!
//! The arm is a chain of capsules, one per link between successive joint frames of the forward
//! kinematics ([`Arm::joint_frames`]), plus boxes rigidly on the flange: the camera housing, placed by
//! the hand-eye transform `flange_from_depth`, and the bracket that holds it ([`ArmCollisionModel`]).
//! The scene's faces are split once per scene into a parry [`TriMesh`] of *obstacles* and one of *soft*
//! faces ([`CanopyCollider`]):
//!
//! - obstacles: trunk, scaffolds and shoots ([`Organ::Branch`]), the orchard floor, the background
//!   canopy wall, and every cluster's MFBB, fruit stalks and fruit — the primary target's as well: the
//!   camera stays ≥ 0.45 m from its picking point, so touching its cluster is a real fault (a caller that
//!   sends the cutter in can exempt instances, [`CanopyCollider::with_exempt_instances`]);
//! - soft: leaves ([`Organ::Leaf`]). A leaflet or leaf stalk bends away from a slow arm without harm, so
//!   a leaf contact is reported ([`CollisionReport::leaf_contacts`]) but is not a collision; brushing
//!   through foliage is how such arms work in a canopy.
//!
//! A part *collides* when it comes within [`ArmCollisionModel::safety_margin_m`] (default 0: touching)
//! of an obstacle face; clearances are measured up to [`ArmCollisionModel::clearance_query_m`]. The test
//! is solid part against triangle, so a face crossing a capsule counts wherever it lies inside it. It
//! cannot see a part wholly inside a closed obstacle (a 45–75 mm capsule inside a trunk of 60–90 mm radius):
//! [`check_motion`] steps finer than any part is thick, so a motion cannot get there unseen. Self
//! collision is not modelled (the capture poses come from IK within the joint limits).
//!
//! ```
//! use sim::robot::arm::Arm;
//! use sim::planning::capture_poses::READY_JOINTS_RAD;
//! use sim::robot::collision::{check_configuration, ArmCollisionModel, CanopyCollider};
//! use sim::hand_eye::nominal_flange_from_depth;
//! let arm = Arm::aubo_i5();
//! let model = ArmCollisionModel::aubo_i5_with_azure_kinect(&nominal_flange_from_depth());
//! let canopy = CanopyCollider::new(&scenes::SceneMesh::new());
//! let report = check_configuration(&arm, &model, &canopy, &READY_JOINTS_RAD);
//! assert!(!report.colliding && report.min_clearance_m.is_none());
//! ```

use std::collections::{BTreeMap, BTreeSet};

use glam::{Quat, Vec3};
use nalgebra::{Isometry3, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::math::Pose;
use parry3d::query::{distance, intersection_test};
use parry3d::shape::{Capsule, Cuboid, Shape, TriMesh};
use scenes::{Organ, SceneMesh};
use serde::Serialize;

use crate::robot::arm::{Arm, N_JOINTS};

/// Radius of the base capsule (base plate up to joint 1's frame), m. Estimate: the AUBO i5 base is
/// about as wide as the UR5's Ø 149 mm, which the arm copies in size; rounded up to Ø 150 mm.
pub const AUBO_I5_BASE_RADIUS_M: f64 = 0.075;

/// Radius of the shoulder capsule (joint 1's frame to joint 2's, along the joint-2 axis), m.
/// Estimate: the joint 2 housing of the AUBO i5 is about Ø 120 mm (datasheet drawing, not measured).
pub const AUBO_I5_SHOULDER_RADIUS_M: f64 = 0.060;

/// Radius of the upper-arm capsule (joint 2 to joint 3, a2 = 0.408 m), m. The tube is thinner than the
/// joint housings at its ends; the capsule keeps the housings' Ø 120 mm end to end (conservative).
pub const AUBO_I5_UPPER_ARM_RADIUS_M: f64 = 0.060;

/// Radius of the forearm capsule (joint 3 to joint 4, a3 = 0.376 m), m. Estimate for the Ø ~100 mm
/// forearm tube and joint 4 housing; the elbow housing is already inside the upper arm's end cap.
pub const AUBO_I5_FORE_ARM_RADIUS_M: f64 = 0.050;

/// Radius of the two wrist capsules (joint 4 to 5, d5 = 0.1025 m; joint 5 to the flange, d6 = 0.094 m),
/// m. Estimate: the i5's wrist joint housings are about Ø 90 mm.
pub const AUBO_I5_WRIST_RADIUS_M: f64 = 0.045;

/// Outer size of the Azure Kinect DK housing `[width, height, depth]`, m: 103 × 39 × 126 mm (Microsoft's
/// hardware specification). Width runs along the image rows (x_depth), height along the columns
/// (y_depth), depth along the optical axis (z_depth), back from the front face.
pub const AZURE_KINECT_SIZE_M: [f64; 3] = [0.103, 0.039, 0.126];

/// Radius of the adapter plate on the flange that the camera bracket starts from, m (an estimate: the
/// i5's ISO 9409-1-50 flange is Ø 63 mm; the plate is Ø 80 mm).
pub const BRACKET_PLATE_RADIUS_M: f64 = 0.040;

/// Thickness of the bracket plate along the flange z axis, m (an estimate: 15 mm aluminium).
pub const BRACKET_THICKNESS_M: f64 = 0.015;

/// Default [`ArmCollisionModel::clearance_query_m`], m: clearances up to 5 cm are measured.
pub const DEFAULT_CLEARANCE_QUERY_M: f64 = 0.05;

/// A capsule of the collision model between two points fixed in joint frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinkCapsule {
    /// Part name used in reports (`"upper_arm"`, …).
    pub name: String,
    /// Frame of the first end: 0 is `base`, `k` in 1..=6 is joint `k`'s frame (`Arm::joint_frames()[k − 1]`).
    pub from_frame: usize,
    /// First end in that frame, m.
    pub from_point_m: [f64; 3],
    /// Frame of the second end (same numbering).
    pub to_frame: usize,
    /// Second end in that frame, m.
    pub to_point_m: [f64; 3],
    /// Capsule radius, m.
    pub radius_m: f64,
}

impl LinkCapsule {
    /// A capsule of radius `radius_m` between the origins of frames `from_frame` and `to_frame`.
    #[must_use]
    pub fn between_frames(name: &str, from_frame: usize, to_frame: usize, radius_m: f64) -> Self {
        Self { name: name.to_string(), from_frame, from_point_m: [0.0; 3], to_frame, to_point_m: [0.0; 3], radius_m }
    }
}

/// A box of the collision model rigidly attached to the flange.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlangeBox {
    /// Part name used in reports (`"camera"`, `"bracket"`).
    pub name: String,
    /// Pose of the box centre and axes in the flange frame.
    pub flange_from_box: Isometry3<f64>,
    /// Half-extents along the box axes, m (half sizes, not full sizes).
    pub half_extents_m: [f64; 3],
}

/// The arm and its tool as capsules and boxes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ArmCollisionModel {
    /// One capsule per link.
    pub links: Vec<LinkCapsule>,
    /// Boxes on the flange (camera housing, bracket).
    pub flange_boxes: Vec<FlangeBox>,
    /// A part collides when it comes this close to an obstacle face, m (default 0: only touching counts).
    pub safety_margin_m: f64,
    /// Clearances are measured up to this distance, m; farther obstacles report no clearance
    /// (default [`DEFAULT_CLEARANCE_QUERY_M`]). Larger values cost time: more faces are candidates.
    pub clearance_query_m: f64,
}

impl ArmCollisionModel {
    /// The AUBO i5's links (capsules between successive joint-frame origins with the radii of the
    /// `AUBO_I5_*_RADIUS_M` constants), an Azure Kinect DK housing placed by `flange_from_depth` and the
    /// bracket between the flange and the housing.
    ///
    /// The housing's front face is the depth camera's image plane (z_depth = 0) and the optical axis
    /// runs through the face's centre; the real depth camera sits some 15 mm off centre and a few mm
    /// behind the glass, which the 103 mm width makes immaterial here. The bracket is one box in the
    /// flange frame, [`BRACKET_THICKNESS_M`] thick in front of the flange face, spanning the flange
    /// plate ([`BRACKET_PLATE_RADIUS_M`]) and the foot of the housing's centre on the flange plane.
    #[must_use]
    pub fn aubo_i5_with_azure_kinect(flange_from_depth: &Isometry3<f64>) -> Self {
        let links = vec![
            LinkCapsule::between_frames("base", 0, 1, AUBO_I5_BASE_RADIUS_M),
            LinkCapsule::between_frames("shoulder", 1, 2, AUBO_I5_SHOULDER_RADIUS_M),
            LinkCapsule::between_frames("upper_arm", 2, 3, AUBO_I5_UPPER_ARM_RADIUS_M),
            LinkCapsule::between_frames("fore_arm", 3, 4, AUBO_I5_FORE_ARM_RADIUS_M),
            LinkCapsule::between_frames("wrist1", 4, 5, AUBO_I5_WRIST_RADIUS_M),
            LinkCapsule::between_frames("wrist2", 5, 6, AUBO_I5_WRIST_RADIUS_M),
        ];
        let [w, h, d] = AZURE_KINECT_SIZE_M;
        let depth_from_housing = Isometry3::translation(0.0, 0.0, -0.5 * d);
        let flange_from_housing = flange_from_depth * depth_from_housing;
        let c = flange_from_housing.translation.vector;
        let r = BRACKET_PLATE_RADIUS_M;
        let (x0, x1) = ((-r).min(c.x), r.max(c.x));
        let (y0, y1) = ((-r).min(c.y), r.max(c.y));
        let bracket = FlangeBox {
            name: "bracket".to_string(),
            flange_from_box: Isometry3::translation(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * BRACKET_THICKNESS_M),
            half_extents_m: [0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * BRACKET_THICKNESS_M],
        };
        let camera = FlangeBox {
            name: "camera".to_string(),
            flange_from_box: flange_from_housing,
            half_extents_m: [0.5 * w, 0.5 * h, 0.5 * d],
        };
        Self {
            links,
            flange_boxes: vec![camera, bracket],
            safety_margin_m: 0.0,
            clearance_query_m: DEFAULT_CLEARANCE_QUERY_M,
        }
    }

    /// The same model with safety margin `safety_margin_m` (m, clamped at ≥ 0).
    #[must_use]
    pub fn with_safety_margin_m(mut self, safety_margin_m: f64) -> Self {
        self.safety_margin_m = safety_margin_m.max(0.0);
        self
    }

    /// The same model measuring clearances up to `clearance_query_m` (m, clamped at ≥ 0).
    #[must_use]
    pub fn with_clearance_query_m(mut self, clearance_query_m: f64) -> Self {
        self.clearance_query_m = clearance_query_m.max(0.0);
        self
    }

    /// Every part placed at joints `joints_rad`, links first, in model order.
    #[must_use]
    pub fn placed_parts(&self, arm: &Arm, joints_rad: &[f64; 6]) -> Vec<PlacedPart> {
        let frames = arm.joint_frames(joints_rad);
        let frame = |k: usize| if k == 0 { Isometry3::identity() } else { frames[(k - 1).min(N_JOINTS - 1)] };
        let mut parts = Vec::with_capacity(self.links.len() + self.flange_boxes.len());
        for link in &self.links {
            let a = frame(link.from_frame) * nalgebra::Point3::from(link.from_point_m);
            let b = frame(link.to_frame) * nalgebra::Point3::from(link.to_point_m);
            parts.push(PlacedPart {
                name: link.name.clone(),
                pose: Pose::IDENTITY,
                shape: PartShape::Capsule(Capsule::new(to_vec3(&a.coords), to_vec3(&b.coords), link.radius_m as f32)),
            });
        }
        let base_from_flange = frames[N_JOINTS - 1];
        for b in &self.flange_boxes {
            parts.push(PlacedPart {
                name: b.name.clone(),
                pose: to_pose(&(base_from_flange * b.flange_from_box)),
                shape: PartShape::Cuboid(Cuboid::new(Vec3::from_array(b.half_extents_m.map(|v| v as f32)))),
            });
        }
        parts
    }

    /// An upper bound on how far any point of the model lies from joint `joint` (0-based) and its
    /// axis, m: the lengths of the links beyond it plus the largest tool extent. [`check_motion`] uses
    /// it to bound how far a point moves for a joint step.
    #[must_use]
    pub fn reach_beyond_joint_m(&self, arm: &Arm, joint: usize) -> f64 {
        let chain: f64 = arm.joints.iter().skip(joint + 1).map(|j| j.a_prev_m.abs() + j.d_m.abs()).sum();
        let capsule_extent = self
            .links
            .iter()
            .map(|l| l.radius_m + norm3(&l.from_point_m).max(norm3(&l.to_point_m)))
            .fold(0.0, f64::max);
        let box_extent = self
            .flange_boxes
            .iter()
            .map(|b| b.flange_from_box.translation.vector.norm() + norm3(&b.half_extents_m))
            .fold(0.0, f64::max);
        chain + capsule_extent.max(box_extent) + self.safety_margin_m
    }
}

/// A part of the model placed in `base` (parry types, f32).
#[derive(Clone, Debug)]
pub struct PlacedPart {
    /// Part name.
    pub name: String,
    /// Pose of the shape in `base` (identity for capsules, whose end points are already in `base`).
    pub pose: Pose,
    /// The shape.
    pub shape: PartShape,
}

/// The shape of a placed part.
#[derive(Clone, Debug)]
pub enum PartShape {
    /// A link capsule (end points in `base`).
    Capsule(Capsule),
    /// A box on the flange (in its own frame, placed by [`PlacedPart::pose`]).
    Cuboid(Cuboid),
}

impl PlacedPart {
    fn shape(&self) -> &dyn Shape {
        match &self.shape {
            PartShape::Capsule(c) => c,
            PartShape::Cuboid(c) => c,
        }
    }

    /// Axis-aligned bounds in `base`.
    #[must_use]
    pub fn aabb(&self) -> Aabb {
        match &self.shape {
            PartShape::Capsule(c) => c.aabb(&self.pose),
            PartShape::Cuboid(c) => c.aabb(&self.pose),
        }
    }
}

/// Whether faces of `organ` are soft (leaves): reported on contact, never a collision.
#[must_use]
pub fn is_soft(organ: Organ) -> bool {
    organ == Organ::Leaf
}

/// Faces of one class as a parry mesh, with each triangle's labels.
#[derive(Clone)]
struct FaceSet {
    mesh: TriMesh,
    organ: Vec<Organ>,
    instance: Vec<u32>,
    face: Vec<u32>,
}

impl FaceSet {
    fn build(mesh: &SceneMesh, faces: &[usize]) -> Option<Self> {
        let vertices: Vec<Vec3> = mesh.vertices.clone();
        let mut indices = Vec::with_capacity(faces.len());
        let (mut organ, mut instance, mut face) = (Vec::new(), Vec::new(), Vec::new());
        for &f in faces {
            indices.push(mesh.triangles[f]);
            organ.push(mesh.face_organ[f]);
            instance.push(mesh.face_instance[f]);
            face.push(f as u32);
        }
        let mesh = TriMesh::new(vertices, indices).ok()?;
        Some(Self { mesh, organ, instance, face })
    }
}

/// The scene's faces split into obstacles and soft faces, each with a bounding-volume hierarchy; build
/// once per scene (a ~100k-face scene takes tens of milliseconds) and check many configurations.
#[derive(Clone, Default)]
pub struct CanopyCollider {
    obstacles: Option<FaceSet>,
    soft: Option<FaceSet>,
}

impl std::fmt::Debug for CanopyCollider {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanopyCollider")
            .field("obstacle_faces", &self.num_obstacle_faces())
            .field("soft_faces", &self.num_soft_faces())
            .finish()
    }
}

impl CanopyCollider {
    /// Every face of `mesh`: leaves soft, all else obstacles (see the module docs).
    #[must_use]
    pub fn new(mesh: &SceneMesh) -> Self {
        Self::with_exempt_instances(mesh, &BTreeSet::new())
    }

    /// As [`CanopyCollider::new`], leaving out the faces of the `exempt` instances altogether (e.g. the
    /// target cluster, for a cutter that must reach it).
    ///
    /// Faces with an out-of-range vertex index, a non-finite vertex or missing labels are skipped (a
    /// malformed mesh never panics).
    #[must_use]
    pub fn with_exempt_instances(mesh: &SceneMesh, exempt: &BTreeSet<u32>) -> Self {
        let (mut hard, mut soft) = (Vec::new(), Vec::new());
        for (f, t) in mesh.triangles.iter().enumerate() {
            let (Some(&organ), Some(&instance)) = (mesh.face_organ.get(f), mesh.face_instance.get(f)) else {
                continue;
            };
            let valid = t.iter().all(|&v| mesh.vertices.get(v as usize).is_some_and(|p| p.is_finite()));
            if !valid || exempt.contains(&instance) {
                continue;
            }
            if is_soft(organ) {
                soft.push(f);
            } else {
                hard.push(f);
            }
        }
        Self { obstacles: FaceSet::build(mesh, &hard), soft: FaceSet::build(mesh, &soft) }
    }

    /// A canopy with nothing in it.
    #[must_use]
    pub fn empty() -> Self {
        Self::default()
    }

    /// Number of obstacle faces.
    #[must_use]
    pub fn num_obstacle_faces(&self) -> usize {
        self.obstacles.as_ref().map_or(0, |s| s.face.len())
    }

    /// Number of soft (leaf) faces.
    #[must_use]
    pub fn num_soft_faces(&self) -> usize {
        self.soft.as_ref().map_or(0, |s| s.face.len())
    }
}

/// A part of the arm touching (or, for obstacles, coming within the safety margin of) a scene object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Contact {
    /// The part of the model (`"upper_arm"`, `"camera"`, …).
    pub part: String,
    /// What it touches.
    pub organ: Organ,
    /// The object's instance id in the scene mesh.
    pub instance: u32,
    /// The lowest-numbered face of that instance found in contact (index into the scene mesh).
    pub face: u32,
    /// Distance between part and face, m (0 when they touch or overlap).
    pub distance_m: f64,
}

/// The result of checking one configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollisionReport {
    /// Whether any part collides with an obstacle (leaves do not count).
    pub colliding: bool,
    /// Obstacle contacts: one per (part, instance), in part order, then instance.
    pub hits: Vec<Contact>,
    /// Leaf contacts (not collisions): one per (part, instance).
    pub leaf_contacts: Vec<Contact>,
    /// Smallest distance from any part to an obstacle face, m; `None` when none lies within
    /// [`ArmCollisionModel::clearance_query_m`] (and the safety margin).
    pub min_clearance_m: Option<f64>,
    /// The contact at that smallest distance.
    pub nearest: Option<Contact>,
}

/// Checks the arm at joints `joints_rad` against `canopy` (see the module docs for what counts).
#[must_use]
pub fn check_configuration(
    arm: &Arm,
    model: &ArmCollisionModel,
    canopy: &CanopyCollider,
    joints_rad: &[f64; 6],
) -> CollisionReport {
    check_parts(model, canopy, &model.placed_parts(arm, joints_rad))
}

fn check_parts(model: &ArmCollisionModel, canopy: &CanopyCollider, parts: &[PlacedPart]) -> CollisionReport {
    let margin = model.safety_margin_m.max(0.0);
    let reach = margin.max(model.clearance_query_m) as f32;
    let mut hits: BTreeMap<(usize, u32), Contact> = BTreeMap::new();
    let mut leaves: BTreeMap<(usize, u32), Contact> = BTreeMap::new();
    let mut nearest: Option<Contact> = None;
    let mut candidates: Vec<u32> = Vec::new();
    for (p, part) in parts.iter().enumerate() {
        let aabb = part.aabb();
        if let Some(set) = &canopy.obstacles {
            let query = aabb.loosened(reach);
            candidates.clear();
            candidates.extend(set.mesh.bvh().intersect_aabb(&query));
            // Sorted, so "the first face" of an instance and ties of the nearest are deterministic.
            candidates.sort_unstable();
            for &id in &candidates {
                let triangle = set.mesh.triangle(id);
                // An unsupported shape pair counts as touching (never the case for capsules and boxes).
                let d = distance(&part.pose, part.shape(), &Pose::IDENTITY, &triangle).map_or(0.0, |r| r.distance);
                let d = f64::from(d.max(0.0));
                if d > f64::from(reach) {
                    continue;
                }
                let i = id as usize;
                let contact = || Contact {
                    part: part.name.clone(),
                    organ: set.organ[i],
                    instance: set.instance[i],
                    face: set.face[i],
                    distance_m: d,
                };
                if nearest.as_ref().is_none_or(|n| d < n.distance_m) {
                    nearest = Some(contact());
                }
                if d <= margin {
                    hits.entry((p, set.instance[i])).or_insert_with(contact);
                }
            }
        }
        if let Some(set) = &canopy.soft {
            candidates.clear();
            candidates.extend(set.mesh.bvh().intersect_aabb(&aabb));
            candidates.sort_unstable();
            for &id in &candidates {
                let i = id as usize;
                if leaves.contains_key(&(p, set.instance[i])) {
                    continue;
                }
                let triangle = set.mesh.triangle(id);
                let touching = intersection_test(&part.pose, part.shape(), &Pose::IDENTITY, &triangle)
                    .map_or(true, |r| r.intersecting);
                if touching {
                    leaves.insert(
                        (p, set.instance[i]),
                        Contact {
                            part: part.name.clone(),
                            organ: set.organ[i],
                            instance: set.instance[i],
                            face: set.face[i],
                            distance_m: 0.0,
                        },
                    );
                }
            }
        }
    }
    let hits: Vec<Contact> = hits.into_values().collect();
    CollisionReport {
        colliding: !hits.is_empty(),
        hits,
        leaf_contacts: leaves.into_values().collect(),
        min_clearance_m: nearest.as_ref().map(|n| n.distance_m),
        nearest,
    }
}

/// How finely [`check_motion`] samples a joint-space motion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MotionCheckOptions {
    /// Largest joint step between samples, rad (default 1°).
    pub max_joint_step_rad: f64,
    /// Largest displacement of any point of the model between samples, m (default 0.01 m, a bound:
    /// the real displacements are smaller). It must stay below the thinnest part (the 39 mm camera
    /// height, the 15 mm bracket plate) so no thin branch slips between two samples.
    pub max_cartesian_step_m: f64,
}

impl Default for MotionCheckOptions {
    fn default() -> Self {
        Self { max_joint_step_rad: 1f64.to_radians(), max_cartesian_step_m: 0.01 }
    }
}

/// The result of checking a joint-space motion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MotionReport {
    /// Samples the motion was split into, end points included (`steps + 1`).
    pub samples_planned: usize,
    /// Samples checked (fewer than planned when the check stopped at the first collision).
    pub samples_checked: usize,
    /// Whether any checked sample collides.
    pub colliding: bool,
    /// Path parameter s ∈ [0, 1] of the first colliding sample (`q = from + s·(to − from)`).
    pub first_collision_s: Option<f64>,
    /// The report of that sample.
    pub first_collision: Option<CollisionReport>,
    /// Smallest clearance over the checked samples, m (`None`: nothing within the query distance).
    pub min_clearance_m: Option<f64>,
    /// Leaf contacts over the checked samples: one per (part, instance), first occurrence.
    pub leaf_contacts: Vec<Contact>,
}

/// Number of steps [`check_motion`] splits the move from `from_rad` to `to_rad` into: enough that no
/// joint moves more than `opts.max_joint_step_rad` and — by the bound Σ |Δq_i|·R_i with R_i from
/// [`ArmCollisionModel::reach_beyond_joint_m`] — no point of the model more than
/// `opts.max_cartesian_step_m` per step; at least 1.
#[must_use]
pub fn motion_steps(
    arm: &Arm,
    model: &ArmCollisionModel,
    from_rad: &[f64; 6],
    to_rad: &[f64; 6],
    opts: &MotionCheckOptions,
) -> usize {
    let mut largest = 0.0f64;
    let mut sweep_m = 0.0;
    for i in 0..N_JOINTS {
        let d = (to_rad[i] - from_rad[i]).abs();
        largest = largest.max(d);
        sweep_m += d * model.reach_beyond_joint_m(arm, i);
    }
    let by_joint = largest / opts.max_joint_step_rad.max(1e-6);
    let by_point = sweep_m / opts.max_cartesian_step_m.max(1e-6);
    let steps = by_joint.max(by_point).ceil();
    if steps.is_finite() {
        (steps as usize).max(1)
    } else {
        1
    }
}

/// Checks the straight joint-space motion `from_rad → to_rad` — the path of [`crate::planning::timing::JointMove`],
/// whose synchronised profile only changes the timing along it — at [`motion_steps`] + 1 evenly
/// spaced samples, end points included, stopping at the first colliding sample.
#[must_use]
pub fn check_motion(
    arm: &Arm,
    model: &ArmCollisionModel,
    canopy: &CanopyCollider,
    from_rad: &[f64; 6],
    to_rad: &[f64; 6],
    opts: &MotionCheckOptions,
) -> MotionReport {
    let steps = motion_steps(arm, model, from_rad, to_rad, opts);
    let mut report = MotionReport {
        samples_planned: steps + 1,
        samples_checked: 0,
        colliding: false,
        first_collision_s: None,
        first_collision: None,
        min_clearance_m: None,
        leaf_contacts: Vec::new(),
    };
    let mut leaves: BTreeSet<(String, u32)> = BTreeSet::new();
    for k in 0..=steps {
        let s = k as f64 / steps as f64;
        let q: [f64; 6] = std::array::from_fn(|i| from_rad[i] + s * (to_rad[i] - from_rad[i]));
        let r = check_configuration(arm, model, canopy, &q);
        report.samples_checked += 1;
        if let Some(c) = r.min_clearance_m {
            report.min_clearance_m = Some(report.min_clearance_m.map_or(c, |m| m.min(c)));
        }
        for leaf in &r.leaf_contacts {
            if leaves.insert((leaf.part.clone(), leaf.instance)) {
                report.leaf_contacts.push(leaf.clone());
            }
        }
        if r.colliding {
            report.colliding = true;
            report.first_collision_s = Some(s);
            report.first_collision = Some(r);
            break;
        }
    }
    report
}

fn to_vec3(v: &Vector3<f64>) -> Vec3 {
    Vec3::new(v.x as f32, v.y as f32, v.z as f32)
}

fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    let rotation = Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize();
    Pose::from_parts(to_vec3(&iso.translation.vector), rotation)
}

fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::hand_eye::nominal_flange_from_depth;
    use crate::planning::capture_poses::READY_JOINTS_RAD;
    use scenes::Material;

    /// Adds an axis-aligned box (12 outward triangles) of `organ` to `mesh` as a new instance.
    pub(crate) fn add_box(mesh: &mut SceneMesh, center: Vec3, half: Vec3, organ: Organ) -> u32 {
        let material = mesh.add_material(Material::new([120, 90, 60], 0.3));
        let instance = mesh.face_instance.iter().max().map_or(0, |m| m + 1);
        let corners: Vec<Vec3> = (0..8)
            .map(|i| {
                let s = Vec3::new(
                    if i & 1 == 0 { -1.0 } else { 1.0 },
                    if i & 2 == 0 { -1.0 } else { 1.0 },
                    if i & 4 == 0 { -1.0 } else { 1.0 },
                );
                center + half * s
            })
            .collect();
        let faces = [
            [0, 2, 1],
            [1, 2, 3], // −z
            [4, 5, 6],
            [5, 7, 6], // +z
            [0, 1, 4],
            [1, 5, 4], // −y
            [2, 6, 3],
            [3, 6, 7], // +y
            [0, 4, 2],
            [2, 4, 6], // −x
            [1, 3, 5],
            [3, 7, 5], // +x
        ];
        mesh.add_part(&corners, &faces, organ, instance, material);
        instance
    }

    /// A flat leaf-like square (two triangles) in the plane through `center` normal to `normal_axis`.
    pub(crate) fn add_sheet(mesh: &mut SceneMesh, center: Vec3, half: f32, organ: Organ) -> u32 {
        let material = mesh.add_material(Material::new([40, 120, 40], 0.5));
        let instance = mesh.face_instance.iter().max().map_or(0, |m| m + 1);
        let v = [
            center + Vec3::new(0.0, -half, -half),
            center + Vec3::new(0.0, half, -half),
            center + Vec3::new(0.0, half, half),
            center + Vec3::new(0.0, -half, half),
        ];
        mesh.add_part(&v, &[[0, 1, 2], [0, 2, 3]], organ, instance, material);
        instance
    }

    fn model() -> ArmCollisionModel {
        ArmCollisionModel::aubo_i5_with_azure_kinect(&nominal_flange_from_depth())
    }

    fn v(p: nalgebra::Point3<f64>) -> Vec3 {
        Vec3::new(p.x as f32, p.y as f32, p.z as f32)
    }

    #[test]
    fn model_places_the_capsules_on_the_joint_frames_and_the_camera_on_the_mount() {
        let arm = Arm::aubo_i5();
        let m = model();
        let parts = m.placed_parts(&arm, &READY_JOINTS_RAD);
        let names: Vec<&str> = parts.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["base", "shoulder", "upper_arm", "fore_arm", "wrist1", "wrist2", "camera", "bracket"]);
        let frames = arm.joint_frames(&READY_JOINTS_RAD);
        let PartShape::Capsule(upper) = &parts[2].shape else { panic!("capsule") };
        assert!((upper.segment.a - to_vec3(&frames[1].translation.vector)).length() < 1e-6);
        assert!((upper.segment.b - to_vec3(&frames[2].translation.vector)).length() < 1e-6);
        assert!(((upper.segment.b - upper.segment.a).length() - 0.408).abs() < 1e-5);
        // The camera box's front face centre is the depth camera's optical centre.
        let base_from_depth = frames[5] * nominal_flange_from_depth();
        let PartShape::Cuboid(cam) = &parts[6].shape else { panic!("cuboid") };
        assert!((cam.half_extents - Vec3::new(0.0515, 0.0195, 0.063)).length() < 1e-6);
        let front = parts[6].pose * Vec3::new(0.0, 0.0, cam.half_extents.z);
        assert!((front - to_vec3(&base_from_depth.translation.vector)).length() < 1e-5);
        // The bracket spans the flange plate and reaches under the housing.
        let b = &m.flange_boxes[1];
        assert!((b.half_extents_m[0] - 0.5 * (0.040 + 0.050)).abs() < 1e-12);
        assert!((b.flange_from_box.translation.vector.z - 0.0075).abs() < 1e-12);
    }

    #[test]
    fn empty_canopy_reports_nothing() {
        let arm = Arm::aubo_i5();
        let r = check_configuration(&arm, &model(), &CanopyCollider::empty(), &READY_JOINTS_RAD);
        assert!(!r.colliding && r.hits.is_empty() && r.leaf_contacts.is_empty() && r.nearest.is_none());
    }

    #[test]
    fn link_inside_a_branch_is_a_collision_and_a_leaf_is_not() {
        let arm = Arm::aubo_i5();
        let frames = arm.joint_frames(&READY_JOINTS_RAD);
        let mid = nalgebra::center(
            &nalgebra::Point3::from(frames[1].translation.vector),
            &nalgebra::Point3::from(frames[2].translation.vector),
        );
        // A 4 cm branch running through the middle of the upper arm.
        let mut mesh = SceneMesh::new();
        let branch = add_box(&mut mesh, v(mid), Vec3::new(0.02, 0.3, 0.02), Organ::Branch);
        let canopy = CanopyCollider::new(&mesh);
        assert_eq!((canopy.num_obstacle_faces(), canopy.num_soft_faces()), (12, 0));
        let r = check_configuration(&arm, &model(), &canopy, &READY_JOINTS_RAD);
        assert!(r.colliding);
        assert!(
            r.hits.iter().any(|h| h.part == "upper_arm" && h.organ == Organ::Branch && h.instance == branch),
            "{r:?}"
        );
        assert_eq!(r.min_clearance_m, Some(0.0));

        // A leaf in the same place is a contact, not a collision.
        let mut mesh = SceneMesh::new();
        let leaf = add_sheet(&mut mesh, v(mid), 0.05, Organ::Leaf);
        let r = check_configuration(&arm, &model(), &CanopyCollider::new(&mesh), &READY_JOINTS_RAD);
        assert!(!r.colliding && r.hits.is_empty());
        assert!(r.leaf_contacts.iter().any(|c| c.part == "upper_arm" && c.instance == leaf), "{r:?}");

        // An exempt instance is not seen at all.
        let mut mesh = SceneMesh::new();
        let fruit = add_box(&mut mesh, v(mid), Vec3::splat(0.015), Organ::Fruit);
        let exempt = BTreeSet::from([fruit]);
        let r = check_configuration(
            &arm,
            &model(),
            &CanopyCollider::with_exempt_instances(&mesh, &exempt),
            &READY_JOINTS_RAD,
        );
        assert!(!r.colliding);
    }

    #[test]
    fn clearance_and_safety_margin() {
        let arm = Arm::aubo_i5();
        let base_from_depth = arm.forward_kinematics(&READY_JOINTS_RAD) * nominal_flange_from_depth();
        // A branch 3 cm in front of the camera's front face, across the view.
        let ahead = base_from_depth * nalgebra::Point3::new(0.0, 0.0, 0.03 + 0.01);
        let mut mesh = SceneMesh::new();
        add_box(&mut mesh, v(ahead), Vec3::new(0.01, 0.3, 0.01), Organ::Branch);
        let canopy = CanopyCollider::new(&mesh);
        let r = check_configuration(&arm, &model(), &canopy, &READY_JOINTS_RAD);
        assert!(!r.colliding);
        let c = r.min_clearance_m.expect("within 5 cm");
        assert!((c - 0.03).abs() < 2e-3, "{c}");
        assert_eq!(r.nearest.as_ref().map(|n| n.part.as_str()), Some("camera"));
        let strict = model().with_safety_margin_m(0.04);
        assert!(check_configuration(&arm, &strict, &canopy, &READY_JOINTS_RAD).colliding);
        let short = model().with_clearance_query_m(0.02);
        assert_eq!(check_configuration(&arm, &short, &canopy, &READY_JOINTS_RAD).min_clearance_m, None);
    }

    #[test]
    fn motion_check_catches_an_obstacle_crossed_only_mid_motion() {
        let arm = Arm::aubo_i5();
        let m = model();
        let from = READY_JOINTS_RAD;
        let mut to = READY_JOINTS_RAD;
        to[0] += 0.6;
        let mut mid = READY_JOINTS_RAD;
        mid[0] += 0.3;
        // A thin twig (2 cm) where the camera passes half-way, far from both end poses.
        let cam_mid =
            arm.forward_kinematics(&mid) * nominal_flange_from_depth() * nalgebra::Point3::new(0.0, 0.0, -0.06);
        let mut mesh = SceneMesh::new();
        add_box(&mut mesh, v(cam_mid), Vec3::new(0.01, 0.01, 0.2), Organ::Branch);
        let canopy = CanopyCollider::new(&mesh);
        assert!(!check_configuration(&arm, &m, &canopy, &from).colliding);
        assert!(!check_configuration(&arm, &m, &canopy, &to).colliding);
        let opts = MotionCheckOptions::default();
        let r = check_motion(&arm, &m, &canopy, &from, &to, &opts);
        assert!(r.colliding, "{r:?}");
        let s = r.first_collision_s.expect("collides");
        assert!(s > 0.05 && s < 0.5, "{s}");
        let hit = r.first_collision.as_ref().map(|c| c.hits[0].organ);
        assert_eq!(hit, Some(Organ::Branch));
        assert!(r.samples_checked < r.samples_planned);
        // The step bound: joint 1 turns 0.6 rad with ~1.2 m of arm and tool beyond it.
        assert!(r.samples_planned > 60, "{}", r.samples_planned);
        // The reverse motion meets it too, from the other side.
        let back = check_motion(&arm, &m, &canopy, &to, &from, &opts);
        assert!(back.colliding && back.first_collision_s.is_some_and(|s| s > 0.0 && s < 1.0));
        // Same inputs, same report.
        assert_eq!(r, check_motion(&arm, &m, &canopy, &from, &to, &opts));
        // A motion that stays still is one step and two samples.
        assert_eq!(motion_steps(&arm, &m, &from, &from, &opts), 1);
    }

    #[test]
    fn malformed_faces_are_skipped() {
        let mut mesh = SceneMesh::new();
        add_box(&mut mesh, Vec3::new(5.0, 0.0, 0.0), Vec3::splat(0.1), Organ::Branch);
        mesh.triangles.push([0, 1, 999]);
        mesh.face_organ.push(Organ::Branch);
        mesh.face_instance.push(7);
        mesh.face_material.push(0);
        mesh.triangles.push([0, 1, 2]); // no labels
        let canopy = CanopyCollider::new(&mesh);
        assert_eq!(canopy.num_obstacle_faces(), 12);
    }
}
