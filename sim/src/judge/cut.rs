//! The cutting end effector and the cut test (ARCHITECTURE.md, "Scoring": the end effector closes at the detected
//! point; success if its jaws sever the MFBB cut segment and touch no fruit).
//!
//! The end effector is a pair of scissor jaws. For one [`CutRequest`] (a picking point and an estimated stem
//! direction) the jaws come in perpendicular to the estimated stem and close at the point; the test is then
//! made against the *true* geometry handed in (a [`SceneMesh`] and its [`Target`]s, possibly a swayed copy):
//!
//! - **severed**: the MFBB (the target's `mfbb_instance` faces) crosses the blade plane inside the capture
//!   region and nowhere else under the jaws, i.e. the stem lies wholly between the jaws when they close;
//! - **within_cut_segment**: the blade slab lies strictly between the two ends of the target's cut segment
//!   along the blade normal, and the cut segment crosses the blade plane inside the capture region;
//! - **touched_fruit**: a jaw volume (the swept blades or the jaw body, each a cuboid) intersects a fruit
//!   triangle of any cluster — parry's cuboid-vs-triangle test.
//!
//! Only the closing pose is tested: the approach path is not swept, and leaves, twigs and fruit stalks are
//! taken to be pushed aside by the jaws (the paper's failures came from fruit and branches in the way; a
//! stiff-branch check would need the branch radii the mesh does not carry).

use glam::{Mat3, Quat, Vec2, Vec3};
use parry3d::math::Pose;
use parry3d::query::intersection_test;
use parry3d::shape::{Cuboid, Triangle};
use scenes::{Organ, SceneMesh, Target};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A scissor-type lychee cutting end effector. Lengths in metres; sizes are full sizes, not half-extents.
///
/// Defaults are estimates for a compact scissor cutter on a 6-DOF arm: `docs/reference/lychee.md` gives the
/// across-stem tolerance as about half the capture width, 5–10 mm, so the opening is 20 mm; the blades are
/// 30 mm long, 1.5 mm thick stainless steel, 6 mm wide; the pivot and actuator housing behind them is
/// 40 × 32 × 16 mm. None of these come from a measured device.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EndEffector {
    /// Gap between the open jaws, across the approach direction (the capture width), metres. Default 0.020.
    pub opening_m: f32,
    /// Blade length along the approach direction, metres; the blades are centred on the closing point, so the
    /// stem must lie within ±half of it along the approach. Default 0.030.
    pub blade_length_m: f32,
    /// Blade thickness along the stem, metres. Default 0.0015.
    pub blade_thickness_m: f32,
    /// Width of each blade beside the gap (across the approach direction), metres. Default 0.006.
    pub blade_width_m: f32,
    /// Full sizes of the jaw body behind the blades `[along the approach, across it, along the stem]`, metres.
    /// Default `[0.040, 0.032, 0.016]`.
    pub jaw_body_size_m: [f32; 3],
}

impl Default for EndEffector {
    fn default() -> Self {
        Self {
            opening_m: 0.020,
            blade_length_m: 0.030,
            blade_thickness_m: 0.0015,
            blade_width_m: 0.006,
            jaw_body_size_m: [0.040, 0.032, 0.016],
        }
    }
}

impl EndEffector {
    /// Checks that every size is a positive, finite length.
    pub fn validate(&self) -> Result<(), CutError> {
        let [body_len, body_width, body_height] = self.jaw_body_size_m;
        for (field, v) in [
            ("opening_m", self.opening_m),
            ("blade_length_m", self.blade_length_m),
            ("blade_thickness_m", self.blade_thickness_m),
            ("blade_width_m", self.blade_width_m),
            ("jaw_body_size_m[0]", body_len),
            ("jaw_body_size_m[1]", body_width),
            ("jaw_body_size_m[2]", body_height),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CutError::InvalidEndEffector { field, reason: format!("{v} m is not a positive length") });
            }
        }
        Ok(())
    }

    /// Half-extents of the capture region in the blade plane `(along the approach, across it)`, metres.
    fn capture_half_m(&self) -> Vec2 {
        Vec2::new(0.5 * self.blade_length_m, 0.5 * self.opening_m)
    }

    /// Half-extents of the blades' footprint in the blade plane: the capture region plus the blades beside it.
    fn footprint_half_m(&self) -> Vec2 {
        Vec2::new(0.5 * self.blade_length_m, 0.5 * self.opening_m + self.blade_width_m)
    }

    /// The jaw volumes in the jaw frame: `(centre, half-extents)` of the swept blades and of the jaw body.
    fn volumes(&self) -> [(Vec3, Vec3); 2] {
        let [body_len, body_width, body_height] = self.jaw_body_size_m;
        let blades =
            (Vec3::ZERO, Vec3::new(self.footprint_half_m().x, self.footprint_half_m().y, 0.5 * self.blade_thickness_m));
        let body = (
            Vec3::new(-0.5 * self.blade_length_m - 0.5 * body_len, 0.0, 0.0),
            Vec3::new(0.5 * body_len, 0.5 * body_width, 0.5 * body_height),
        );
        [blades, body]
    }
}

/// One cut to try: a detection as the cut test reads it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CutRequest {
    /// Where the jaws close, `base`, metres.
    pub picking_point_in_base: Vec3,
    /// Estimated stem direction, `base` (any length but zero; its sign does not matter). `None`: the detector
    /// gave none, and the stem is assumed vertical (+z), the MFBB's mean direction.
    pub stem_axis_in_base: Option<Vec3>,
}

/// The jaws' pose at the cut, in `base`: a right-handed orthonormal frame at the closing point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JawFrame {
    /// The closing point (centre of the capture region), `base`, metres.
    pub origin_in_base: Vec3,
    /// Unit approach direction: from the arm base (the origin of `base`) towards the point, projected onto the
    /// plane perpendicular to the estimated stem.
    pub approach_in_base: Vec3,
    /// Unit direction across the opening, `stem × approach`: the jaws close along it.
    pub across_in_base: Vec3,
    /// Unit estimated stem direction: the blade plane's normal.
    pub stem_in_base: Vec3,
}

impl JawFrame {
    /// The frame for a request. When the point lies on the stem line through the arm base (no horizontal
    /// approach to project), the approach falls back to `base` +x, then +y, projected likewise.
    pub fn new(request: &CutRequest) -> Result<Self, CutError> {
        let p = request.picking_point_in_base;
        if !p.is_finite() {
            return Err(CutError::InvalidRequest { reason: format!("picking point {p} is not finite") });
        }
        let stem = match request.stem_axis_in_base {
            None => Vec3::Z,
            Some(s) => s
                .try_normalize()
                .ok_or_else(|| CutError::InvalidRequest { reason: format!("stem axis {s} is zero or not finite") })?,
        };
        let on_plane = |d: Vec3| (d - stem * d.dot(stem)).try_normalize();
        let approach = [p, Vec3::X, Vec3::Y]
            .into_iter()
            .find_map(|d| on_plane(d).filter(|_| (d - stem * d.dot(stem)).length() > 1e-6))
            .unwrap_or_else(|| scenes::primitives::any_perpendicular(stem));
        let across = stem.cross(approach).normalize_or(Vec3::Y);
        Ok(Self { origin_in_base: p, approach_in_base: approach, across_in_base: across, stem_in_base: stem })
    }

    /// A point of `base` in jaw coordinates `(along the approach, across, along the stem)`, metres.
    pub fn local(&self, p_in_base: Vec3) -> Vec3 {
        let q = p_in_base - self.origin_in_base;
        Vec3::new(q.dot(self.approach_in_base), q.dot(self.across_in_base), q.dot(self.stem_in_base))
    }

    /// The rotation `base_from_jaw` (columns: approach, across, stem).
    fn rotation(&self) -> Quat {
        Quat::from_mat3(&Mat3::from_cols(self.approach_in_base, self.across_in_base, self.stem_in_base))
    }
}

/// What one cut did, with the reasons.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CutOutcome {
    /// The target the cut was meant for: the one whose cut segment is nearest to the picking point.
    pub target_id: u32,
    /// The closing blades cut through that target's MFBB with the whole stem between the jaws.
    pub severed: bool,
    /// The cut lies inside the target's valid interval (its cut segment).
    pub within_cut_segment: bool,
    /// A jaw touched a fruit (of this or any other cluster).
    pub touched_fruit: bool,
    /// `severed && within_cut_segment && !touched_fruit`.
    pub success: bool,
}

/// What can go wrong in a cut test (bad input only: a miss is an outcome, not an error).
#[derive(Debug, Error)]
pub enum CutError {
    /// An end-effector size is impossible.
    #[error("invalid end effector `{field}`: {reason}")]
    InvalidEndEffector {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The request's point or direction is unusable.
    #[error("invalid cut request: {reason}")]
    InvalidRequest {
        /// What is wrong.
        reason: String,
    },
    /// There is no target to cut for.
    #[error("the scene has no targets")]
    NoTargets,
    /// parry could not test a jaw volume against a triangle.
    #[error("contact test failed: {reason}")]
    Contact {
        /// parry's message.
        reason: String,
    },
}

/// Tests one cut against the true geometry `mesh` and its `targets`.
pub fn evaluate_cut(
    end_effector: &EndEffector,
    mesh: &SceneMesh,
    targets: &[Target],
    request: &CutRequest,
) -> Result<CutOutcome, CutError> {
    Ok(evaluate_cuts(end_effector, mesh, targets, std::slice::from_ref(request))?[0])
}

/// Tests a batch of cuts (one per detection) against the same geometry; outcomes in request order.
pub fn evaluate_cuts(
    end_effector: &EndEffector,
    mesh: &SceneMesh,
    targets: &[Target],
    requests: &[CutRequest],
) -> Result<Vec<CutOutcome>, CutError> {
    end_effector.validate()?;
    if targets.is_empty() {
        return Err(CutError::NoTargets);
    }
    let frames = requests.iter().map(JawFrame::new).collect::<Result<Vec<_>, _>>()?;
    // Gathered once per batch: the fruit faces are what every cut checks contact against.
    let fruit_faces: Vec<[Vec3; 3]> = (0..mesh.triangles.len())
        .filter(|&f| mesh.face_organ.get(f) == Some(&Organ::Fruit))
        .filter_map(|f| face_vertices(mesh, f))
        .collect();
    frames
        .iter()
        .map(|frame| {
            let target = nearest_target(targets, frame.origin_in_base);
            let severed = severs(end_effector, mesh, target.mfbb_instance, frame);
            let within_cut_segment = within_cut_segment(end_effector, target, frame);
            let touched_fruit = touches_any(end_effector, frame, &fruit_faces)?;
            Ok(CutOutcome {
                target_id: target.id,
                severed,
                within_cut_segment,
                touched_fruit,
                success: severed && within_cut_segment && !touched_fruit,
            })
        })
        .collect()
}

/// Fraction of successful cuts, or `None` for no cuts.
pub fn success_rate(outcomes: &[CutOutcome]) -> Option<f64> {
    (!outcomes.is_empty()).then(|| outcomes.iter().filter(|o| o.success).count() as f64 / outcomes.len() as f64)
}

/// The target whose cut segment is nearest to `p` (ties: the first). `targets` is not empty.
fn nearest_target(targets: &[Target], p: Vec3) -> &Target {
    let distance = |t: &Target| {
        let [a, b] = t.cut_segment;
        let ab = b - a;
        let s = if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
        p.distance(a + ab * s)
    };
    targets.iter().fold(&targets[0], |best, t| if distance(t) < distance(best) { t } else { best })
}

/// The vertices of face `f`, or `None` when an index is out of range (a malformed mesh never panics).
fn face_vertices(mesh: &SceneMesh, f: usize) -> Option<[Vec3; 3]> {
    let t = mesh.triangles.get(f)?;
    Some(
        [mesh.vertices.get(t[0] as usize)?, mesh.vertices.get(t[1] as usize)?, mesh.vertices.get(t[2] as usize)?]
            .map(|v| *v),
    )
}

/// Where a triangle (in jaw coordinates) crosses the blade plane `w = 0`: the section's end points in
/// `(along the approach, across)`, or `None` when the triangle lies on one side.
fn plane_section(local: [Vec3; 3]) -> Option<[Vec2; 2]> {
    let above = local.map(|p| p.z >= 0.0);
    if above.iter().all(|&a| a) || above.iter().all(|&a| !a) {
        return None;
    }
    let mut ends = [Vec2::ZERO; 2];
    let mut n = 0;
    for (i, j) in [(0, 1), (1, 2), (2, 0)] {
        if above[i] != above[j] && n < 2 {
            // One end is ≥ 0 and the other < 0, so the denominator is never zero.
            let t = local[i].z / (local[i].z - local[j].z);
            ends[n] = local[i].truncate().lerp(local[j].truncate(), t);
            n += 1;
        }
    }
    (n == 2).then_some(ends)
}

fn inside(p: Vec2, half: Vec2) -> bool {
    p.x.abs() <= half.x && p.y.abs() <= half.y
}

/// Whether segment `a`–`b` meets the centred rectangle of half-extents `half` (Liang–Barsky clipping).
fn segment_meets_rect(a: Vec2, b: Vec2, half: Vec2) -> bool {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for (p, q) in [(-d.x, a.x + half.x), (d.x, half.x - a.x), (-d.y, a.y + half.y), (d.y, half.y - a.y)] {
        if p == 0.0 {
            if q < 0.0 {
                return false;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Whether the closing blades sever the MFBB `instance`: its section by the blade plane meets the blades'
/// footprint, and every part of the section under the footprint lies inside the capture region (a stem caught
/// under a blade, or reaching past the tips, is pushed or pinched rather than cut).
fn severs(ee: &EndEffector, mesh: &SceneMesh, instance: u32, frame: &JawFrame) -> bool {
    let (capture, footprint) = (ee.capture_half_m(), ee.footprint_half_m());
    let mut any = false;
    for f in 0..mesh.triangles.len() {
        if mesh.face_instance.get(f) != Some(&instance) {
            continue;
        }
        let Some(v) = face_vertices(mesh, f) else { continue };
        let Some([a, b]) = plane_section(v.map(|p| frame.local(p))) else { continue };
        if !segment_meets_rect(a, b, footprint) {
            continue;
        }
        if !(inside(a, capture) && inside(b, capture)) {
            return false;
        }
        any = true;
    }
    any
}

/// Whether the cut lies in the target's valid interval: the blade slab (thickness along the estimated stem)
/// separates the cut segment's two ends, and the segment crosses the blade plane inside the capture region.
fn within_cut_segment(ee: &EndEffector, target: &Target, frame: &JawFrame) -> bool {
    let [a, b] = target.cut_segment.map(|p| frame.local(p));
    let half_t = 0.5 * ee.blade_thickness_m;
    let (lo, hi) = (a.z.min(b.z), a.z.max(b.z));
    if !(lo <= -half_t && hi >= half_t) {
        return false;
    }
    let crossing = a.truncate().lerp(b.truncate(), a.z / (a.z - b.z));
    inside(crossing, ee.capture_half_m())
}

/// Whether a jaw volume intersects any of `faces` (in `base`).
fn touches_any(ee: &EndEffector, frame: &JawFrame, faces: &[[Vec3; 3]]) -> Result<bool, CutError> {
    let rotation = frame.rotation();
    let volumes = ee.volumes().map(|(centre, half)| {
        let pose = Pose::from_parts(frame.origin_in_base + rotation * centre, rotation);
        (pose, Cuboid::new(half), centre, half.length())
    });
    for face in faces {
        // Broad phase: skip triangles whose bounding sphere misses each cuboid's bounding sphere.
        let centroid = (face[0] + face[1] + face[2]) / 3.0;
        let reach = face.iter().map(|v| v.distance(centroid)).fold(0.0f32, f32::max);
        let local = frame.local(centroid);
        for (pose, cuboid, centre, radius) in &volumes {
            if local.distance(*centre) > radius + reach {
                continue;
            }
            let triangle = Triangle::new(face[0], face[1], face[2]);
            let hit = intersection_test(pose, cuboid, &Pose::IDENTITY, &triangle)
                .map_err(|e| CutError::Contact { reason: format!("{e:?}") })?;
            if hit.intersecting {
                return Ok(true);
            }
        }
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenes::{generate, SceneConfig};

    /// Generated scenes with their targets (natural occlusion, no views needed for the cut test).
    fn scenes(seeds: std::ops::Range<u64>) -> Vec<scenes::Scene> {
        let cfg = SceneConfig::default();
        seeds.map(|s| generate(&cfg, s, None, &[]).expect("scene")).collect()
    }

    fn truth(t: &Target) -> CutRequest {
        CutRequest { picking_point_in_base: t.picking_point, stem_axis_in_base: Some(t.stem_axis) }
    }

    #[test]
    fn ground_truth_cuts_all_succeed() {
        let ee = EndEffector::default();
        let mut n = 0;
        for scene in scenes(1..8) {
            let requests: Vec<CutRequest> = scene.targets.iter().map(truth).collect();
            let outcomes = evaluate_cuts(&ee, &scene.mesh, &scene.targets, &requests).expect("cuts");
            for (t, o) in scene.targets.iter().zip(&outcomes) {
                assert_eq!(o.target_id, t.id);
                assert!(o.success, "seed {} target {}: {o:?}", scene.seed, t.id);
            }
            assert_eq!(success_rate(&outcomes), Some(1.0));
            n += outcomes.len();
        }
        assert!(n >= 10, "only {n} targets");
    }

    #[test]
    fn cuts_5_cm_off_the_stem_all_miss() {
        let ee = EndEffector::default();
        let mut n = 0;
        for scene in scenes(1..8) {
            for t in &scene.targets {
                let side = scenes::primitives::any_perpendicular(t.stem_axis);
                let other = t.stem_axis.cross(side);
                let requests: Vec<CutRequest> = [side, -side, other, -other]
                    .iter()
                    .map(|d| CutRequest { picking_point_in_base: t.picking_point + *d * 0.05, ..truth(t) })
                    .collect();
                let outcomes = evaluate_cuts(&ee, &scene.mesh, &scene.targets, &requests).expect("cuts");
                for o in &outcomes {
                    assert!(!o.success && !o.severed, "seed {} target {}: {o:?}", scene.seed, t.id);
                }
                n += outcomes.len();
            }
        }
        assert!(n >= 40);
    }

    #[test]
    fn lateral_error_within_the_opening_still_cuts() {
        let ee = EndEffector::default();
        for scene in scenes(1..3) {
            for t in &scene.targets {
                let frame = JawFrame::new(&truth(t)).expect("frame");
                let at = |offset_m: f32| CutRequest {
                    picking_point_in_base: t.picking_point + frame.across_in_base * offset_m,
                    ..truth(t)
                };
                // Half the opening (10 mm) less the stem radius (≤ 4 mm) is room for 5 mm; 12 mm puts the
                // stem under a blade.
                let ok = evaluate_cut(&ee, &scene.mesh, &scene.targets, &at(0.005)).expect("cut");
                let off = evaluate_cut(&ee, &scene.mesh, &scene.targets, &at(0.012)).expect("cut");
                assert!(ok.success, "seed {} target {}: {ok:?}", scene.seed, t.id);
                assert!(!off.severed && !off.success, "seed {} target {}: {off:?}", scene.seed, t.id);
            }
        }
    }

    #[test]
    fn a_cut_at_the_fruit_misses() {
        let ee = EndEffector::default();
        for scene in scenes(1..4) {
            for t in &scene.targets {
                let (lo, hi) = scene.mesh.instance_bounds(t.fruit_instances[0]).expect("fruit faces");
                let request = CutRequest { picking_point_in_base: 0.5 * (lo + hi), ..truth(t) };
                let o = evaluate_cut(&ee, &scene.mesh, &scene.targets, &request).expect("cut");
                assert!(!o.success && o.touched_fruit, "seed {} target {}: {o:?}", scene.seed, t.id);
            }
        }
    }

    #[test]
    fn no_stem_estimate_means_vertical() {
        let frame =
            JawFrame::new(&CutRequest { picking_point_in_base: Vec3::new(1.0, 0.0, 0.3), stem_axis_in_base: None })
                .expect("frame");
        assert_eq!(frame.stem_in_base, Vec3::Z);
        // From the base towards the point, made horizontal; the jaws close along y.
        assert!((frame.approach_in_base - Vec3::X).length() < 1e-6);
        assert!((frame.across_in_base - Vec3::Y).length() < 1e-6);
        // A point straight above the base on a vertical stem still gets a frame.
        let above =
            JawFrame::new(&CutRequest { picking_point_in_base: Vec3::Z, stem_axis_in_base: None }).expect("frame");
        assert!(above.approach_in_base.dot(Vec3::Z).abs() < 1e-6 && above.approach_in_base.is_normalized());
    }

    #[test]
    fn bad_input_is_an_error() {
        let scene = &scenes(1..2)[0];
        let t = &scene.targets[0];
        let ok = truth(t);
        let bad_ee = EndEffector { opening_m: -0.01, ..EndEffector::default() };
        assert!(matches!(
            evaluate_cut(&bad_ee, &scene.mesh, &scene.targets, &ok),
            Err(CutError::InvalidEndEffector { field: "opening_m", .. })
        ));
        let nan_body = EndEffector { jaw_body_size_m: [0.04, f32::NAN, 0.01], ..EndEffector::default() };
        assert!(nan_body.validate().is_err());
        let ee = EndEffector::default();
        let nan = CutRequest { picking_point_in_base: Vec3::new(f32::NAN, 0.0, 0.3), ..ok };
        assert!(matches!(evaluate_cut(&ee, &scene.mesh, &scene.targets, &nan), Err(CutError::InvalidRequest { .. })));
        let zero_axis = CutRequest { stem_axis_in_base: Some(Vec3::ZERO), ..ok };
        assert!(matches!(
            evaluate_cut(&ee, &scene.mesh, &scene.targets, &zero_axis),
            Err(CutError::InvalidRequest { .. })
        ));
        assert!(matches!(evaluate_cut(&ee, &scene.mesh, &[], &ok), Err(CutError::NoTargets)));
        // An empty batch is no error; a malformed mesh is no panic.
        assert!(evaluate_cuts(&ee, &scene.mesh, &scene.targets, &[]).expect("empty").is_empty());
        let mut broken = scene.mesh.clone();
        broken.face_organ.truncate(10);
        broken.triangles.push([u32::MAX, 0, 1]);
        assert!(evaluate_cut(&ee, &broken, &scene.targets, &ok).is_ok());
        assert_eq!(success_rate(&[]), None);
    }

    #[test]
    #[ignore = "diagnostic printout"]
    fn print_ground_truth_success_over_many_seeds() {
        let ee = EndEffector::default();
        let (mut n, mut ok) = (0, 0);
        for scene in scenes(1..101) {
            let requests: Vec<CutRequest> = scene.targets.iter().map(truth).collect();
            for o in evaluate_cuts(&ee, &scene.mesh, &scene.targets, &requests).expect("cuts") {
                n += 1;
                ok += usize::from(o.success);
                if !o.success {
                    println!("seed {}: {o:?}", scene.seed);
                }
            }
        }
        println!("{ok} of {n} ground-truth cuts succeed");
    }

    #[test]
    fn end_effector_reads_from_toml_with_defaults() {
        let ee: EndEffector = toml::from_str("opening_m = 0.025").expect("toml");
        assert_eq!(ee, EndEffector { opening_m: 0.025, ..EndEffector::default() });
        assert!(toml::from_str::<EndEffector>("opening = 0.025").is_err());
    }
}
