//! Occlusion control through the real capture cameras: over 100 seeds per level, at least 95 % of the
//! primary targets are *measured* in the requested bucket, and the label is the measurement.

use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;
use lychee_sim::scene_stats::scene_stats;

#[test]
fn requested_levels_land_in_their_buckets() {
    let ctx = RunContext::new(Scenario::load("paper").expect("paper")).expect("context");
    let stats = scene_stats(&ctx, 11, 100).expect("scene stats");
    assert_eq!(stats.len(), 3);
    let t = ctx.scenario.scene.occlusion;
    for s in &stats {
        assert_eq!(s.scenes, 100);
        assert!(s.in_bucket >= 0.95, "{}: only {:.1} % in bucket", s.requested, s.in_bucket * 100.0);
        let (lo, hi) = t.interval(scenes::OcclusionLevel::from_name(&s.requested).expect("level"));
        // The median lies inside the bucket: the controller aims inside, not at an edge.
        assert!(s.ratio_quantiles[2] >= lo && s.ratio_quantiles[2] < hi);
    }
}
