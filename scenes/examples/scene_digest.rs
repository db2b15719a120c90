//! Prints a digest (FNV-1a of the PLY bytes and of the targets) per seed and level, and the median time per
//! scene: `cargo run --release -p scenes --example scene_digest -- [SEEDS]`. Two builds that print the same
//! digests generate the same scenes; used to check that a speed-up changes no output.

use scenes::occlusion::RangeViewpoint;
use scenes::{generate, primary_picking_point, OcclusionLevel, SceneConfig, Viewpoint};

fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

fn main() {
    let seeds: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    let cfg = SceneConfig::default();
    let levels = [None, Some(OcclusionLevel::Unobstructed), Some(OcclusionLevel::Slight), Some(OcclusionLevel::Severe)];
    let mut times = Vec::new();
    let mut all = 0xcbf2_9ce4_8422_2325u64;
    for seed in 0..seeds {
        let t = primary_picking_point(&cfg, seed);
        let eyes = RangeViewpoint::capture_like(t, 0.6, 3.0);
        let views: Vec<&dyn Viewpoint> = eyes.iter().map(|v| v as &dyn Viewpoint).collect();
        for level in levels {
            let start = std::time::Instant::now();
            let scene = generate(&cfg, seed, level, &views).expect("scene");
            times.push(start.elapsed().as_secs_f64());
            let mesh = fnv(&scenes::export::scene_ply_bytes(&scene.mesh));
            let truth = fnv(format!("{:?} {:?}", scene.targets, scene.sun_direction).as_bytes());
            all = (all ^ mesh ^ truth.rotate_left(17)).wrapping_mul(0x0100_0000_01b3);
            let ratio = scene.primary().and_then(|p| p.occlusion.as_ref()).map_or(-1.0, |o| o.ratio);
            if std::env::var_os("ORGANS").is_some() {
                let counts: Vec<(String, usize)> = scenes::Organ::ALL
                    .iter()
                    .map(|o| (o.name().to_string(), scene.mesh.face_organ.iter().filter(|&&f| f == *o).count()))
                    .collect();
                println!("{counts:?}");
            }
            println!(
                "seed {seed} {:?}: mesh {mesh:016x} truth {truth:016x} tris {} ratio {ratio:.4}",
                level.map(|l| l.name()),
                scene.mesh.num_triangles()
            );
        }
    }
    times.sort_by(f64::total_cmp);
    println!(
        "all {all:016x}  median {:.1} ms  min {:.1} ms over {} scenes",
        times[times.len() / 2] * 1e3,
        times[0] * 1e3,
        times.len()
    );
}
