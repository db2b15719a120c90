//! Label consistency over many seeds and all three requested levels: every face carries an organ
//! and an instance; an instance belongs to exactly one organ and one object; every target's picking point lies
//! on its MFBB centreline, inside its cut segment, within 0.1 mm — checked against the stored segment and
//! against the MFBB mesh itself.

use std::collections::{HashMap, HashSet};

use glam::Vec3;
use scenes::occlusion::RangeViewpoint;
use scenes::{generate, primary_picking_point, OcclusionLevel, Organ, Scene, SceneConfig, Viewpoint};

fn eyes(t: Vec3) -> Vec<RangeViewpoint> {
    RangeViewpoint::capture_like(t, 0.6, 3.0).to_vec()
}

const TOLERANCE_M: f32 = 1e-4;

/// Distance of `p` from the segment `[a, b]` and its parameter along it (unclamped).
fn to_segment(p: Vec3, a: Vec3, b: Vec3) -> (f32, f32) {
    let ab = b - a;
    let t = (p - a).dot(ab) / ab.length_squared();
    (p.distance(a + ab * t.clamp(0.0, 1.0)), t)
}

fn check_scene(scene: &Scene, what: &str) {
    let m = &scene.mesh;
    let n = m.triangles.len();
    assert!(n > 0, "{what}: empty mesh");
    // Every face has an organ label, an instance id and a material.
    assert_eq!(m.face_organ.len(), n, "{what}: organ labels");
    assert_eq!(m.face_instance.len(), n, "{what}: instance ids");
    assert_eq!(m.face_material.len(), n, "{what}: materials");
    assert!(m.face_instance.iter().all(|&i| i != 0), "{what}: a face without an instance (id 0)");
    assert!(m.face_material.iter().all(|&k| (k as usize) < m.materials.len()), "{what}: dangling material");
    assert!(m.triangles.iter().flatten().all(|&v| (v as usize) < m.vertices.len()), "{what}: dangling vertex");
    // An instance belongs to one organ only.
    let mut organ_of: HashMap<u32, Organ> = HashMap::new();
    for (&inst, &organ) in m.face_instance.iter().zip(&m.face_organ) {
        let o = *organ_of.entry(inst).or_insert(organ);
        assert_eq!(o, organ, "{what}: instance {inst} is both {} and {}", o.name(), organ.name());
    }
    for organ in
        [Organ::Ground, Organ::Background, Organ::Branch, Organ::Mfbb, Organ::FruitStalk, Organ::Fruit, Organ::Leaf]
    {
        assert!(organ_of.values().any(|&o| o == organ), "{what}: no {} faces", organ.name());
    }
    // Targets: each object is claimed once, by one target, with the right organ.
    let mut claimed: HashSet<u32> = HashSet::new();
    assert_eq!(scene.targets.iter().filter(|t| t.primary).count(), 1, "{what}: primary targets");
    for t in &scene.targets {
        let owned = std::iter::once((t.mfbb_instance, Organ::Mfbb))
            .chain(t.fruit_instances.iter().map(|&i| (i, Organ::Fruit)))
            .chain(t.stalk_instances.iter().map(|&i| (i, Organ::FruitStalk)));
        for (inst, organ) in owned {
            assert!(claimed.insert(inst), "{what}: instance {inst} is claimed twice");
            assert_eq!(organ_of.get(&inst), Some(&organ), "{what}: target {} instance {inst}", t.id);
        }
        // Every fruit has its own pedicel (plus the laterals).
        assert!(t.stalk_instances.len() >= t.fruit_instances.len(), "{what}: target {} stalks", t.id);
    }
    // No instance of an MFBB, fruit or stalk goes unclaimed.
    for (&inst, &organ) in &organ_of {
        if matches!(organ, Organ::Mfbb | Organ::Fruit | Organ::FruitStalk) {
            assert!(claimed.contains(&inst), "{what}: {} instance {inst} belongs to no target", organ.name());
        }
    }

    for t in &scene.targets {
        let [a, b] = t.cut_segment;
        let len = a.distance(b);
        assert!(len > 0.01, "{what}: target {} cut segment of {len} m", t.id);
        // On the stored centreline, strictly inside the cut segment.
        let (d, s) = to_segment(t.picking_point, a, b);
        assert!(d <= TOLERANCE_M, "{what}: target {} picking point {d} m off the centreline", t.id);
        assert!(s > 0.0 && s < 1.0, "{what}: target {} picking point outside its cut segment (s = {s})", t.id);
        assert!(((b - a).normalize() - t.stem_axis).length() < 1e-4, "{what}: target {} stem axis", t.id);
        // The stored centreline is the MFBB mesh's axis: the mesh's vertices in the middle of the bare segment
        // lie at the MFBB radius from it, evenly around it (their mean is on the axis).
        let ring: Vec<Vec3> = m
            .triangles
            .iter()
            .zip(&m.face_instance)
            .filter(|(_, &i)| i == t.mfbb_instance)
            .flat_map(|(tri, _)| tri.iter().map(|&v| m.vertices[v as usize]))
            .filter(|&p| (0.25..0.75).contains(&to_segment(p, a, b).1))
            .collect();
        assert!(!ring.is_empty(), "{what}: target {}: no MFBB vertices along the cut segment", t.id);
        for &p in &ring {
            let (d, _) = to_segment(p, a, b);
            assert!(
                (d - t.mfbb_radius_m).abs() <= TOLERANCE_M,
                "{what}: target {} MFBB skin {d} m from the axis",
                t.id
            );
        }
        let mean = ring.iter().sum::<Vec3>() / ring.len() as f32;
        assert!(to_segment(mean, a, b).0 <= TOLERANCE_M, "{what}: target {} MFBB mesh off its centreline", t.id);
        // Nothing of the cluster (fruit, stalks) inside the cut segment's bare stem.
        for (tri, &inst) in m.triangles.iter().zip(&m.face_instance) {
            if t.fruit_instances.contains(&inst) || t.stalk_instances.contains(&inst) {
                for &v in tri {
                    let h = (m.vertices[v as usize] - a).dot(t.stem_axis);
                    assert!(h < 0.005, "{what}: target {} fruit/stalk {h} m above the junction", t.id);
                }
            }
        }
    }
}

#[test]
fn labels_are_consistent_over_seeds_and_levels() {
    let cfg = SceneConfig::default();
    let started = std::time::Instant::now();
    let mut scenes = 0;
    for seed in 0..30u64 {
        let e = eyes(primary_picking_point(&cfg, seed));
        let views: Vec<&dyn Viewpoint> = e.iter().map(|v| v as &dyn Viewpoint).collect();
        for level in [OcclusionLevel::Unobstructed, OcclusionLevel::Slight, OcclusionLevel::Severe] {
            let scene = generate(&cfg, seed, Some(level), &views).expect("scene");
            check_scene(&scene, &format!("seed {seed} {}", level.name()));
            scenes += 1;
        }
    }
    eprintln!("{scenes} scenes checked in {:.1} s", started.elapsed().as_secs_f32());
}
