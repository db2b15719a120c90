//! Matching detections to targets and scoring them, exactly as ARCHITECTURE.md's "Scoring" section.

use std::collections::BTreeMap;

use glam::Vec3;
use scenes::OcclusionLevel;
use serde::Serialize;

/// One target as the scorer sees it: where the picking point is and the level it is scored at
/// (`None`: hidden, kept out of the scored set).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoredTarget {
    /// Ground-truth picking point, `base`, metres.
    pub picking_point: Vec3,
    /// Measured level; `None` for hidden targets.
    pub level: Option<OcclusionLevel>,
    /// Whether a cut at one of the scene's detections severed this target's MFBB within its cut segment
    /// without touching fruit (`sim::judge::cut`, against the scene at the cut).
    pub cut_success: bool,
}

/// One detection as the scorer sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoredDetection {
    /// Detected picking point, `base`, metres.
    pub picking_point: Vec3,
    /// Confidence; matching goes by descending score.
    pub score: f32,
}

/// The outcome of matching one scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneMatch {
    /// Per scored level: true positives with their error `detected − truth` (metres, `base`).
    pub tp: BTreeMap<OcclusionLevel, Vec<Vec3>>,
    /// Per level: false positives attributed to it (the level of the nearest scored target).
    pub fp: BTreeMap<OcclusionLevel, usize>,
    /// False positives in a scene with no scored target (counted in the overall figures only).
    pub fp_unattributed: usize,
    /// Per level: missed targets.
    pub fn_: BTreeMap<OcclusionLevel, usize>,
    /// Per level: scored targets.
    pub targets: BTreeMap<OcclusionLevel, usize>,
    /// Per level: scored targets that were cut successfully (independent of the match radius).
    pub cut: BTreeMap<OcclusionLevel, usize>,
    /// Detections that matched a hidden target: neither TP nor FP (the target is not scored).
    pub matched_hidden: usize,
    /// What the matching made of each detection, in the order the detections were given.
    pub outcomes: Vec<DetectionOutcome>,
    /// Per detection, the target it matched (scored or hidden), by index into the scene's targets.
    pub matched_target: Vec<Option<usize>>,
}

/// What greedy matching made of one detection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DetectionOutcome {
    /// A true positive: it took a scored target of this level.
    Tp(OcclusionLevel),
    /// A false positive, attributed to the level of the nearest scored target (`None`: the scene has none).
    Fp(Option<OcclusionLevel>),
    /// It took a hidden target: neither TP nor FP.
    Hidden,
}

/// Greedy matching by descending score: a detection is a TP when an unmatched target lies within
/// `radius_m`; the nearest such target is taken. Matches to hidden targets are dropped (not scored);
/// detections with no target in reach are FPs; unmatched scored targets are FNs.
pub fn match_scene(targets: &[ScoredTarget], detections: &[ScoredDetection], radius_m: f32) -> SceneMatch {
    let mut out = SceneMatch::default();
    for t in targets {
        if let Some(l) = t.level {
            *out.targets.entry(l).or_default() += 1;
            if t.cut_success {
                *out.cut.entry(l).or_default() += 1;
            }
        }
    }
    let mut order: Vec<usize> = (0..detections.len()).collect();
    // Stable sort: ties keep the detector's order, so matching is deterministic.
    order.sort_by(|&a, &b| detections[b].score.total_cmp(&detections[a].score));
    let mut matched = vec![false; targets.len()];
    out.outcomes = vec![DetectionOutcome::Hidden; detections.len()];
    out.matched_target = vec![None; detections.len()];
    for &d in &order {
        let p = detections[d].picking_point;
        let nearest = (0..targets.len())
            .filter(|&t| !matched[t])
            .map(|t| (t, targets[t].picking_point.distance(p)))
            .filter(|&(_, dist)| dist <= radius_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match nearest {
            Some((t, _)) => {
                matched[t] = true;
                out.matched_target[d] = Some(t);
                match targets[t].level {
                    Some(l) => {
                        out.tp.entry(l).or_default().push(p - targets[t].picking_point);
                        out.outcomes[d] = DetectionOutcome::Tp(l);
                    }
                    None => out.matched_hidden += 1,
                }
            }
            None => {
                let owner = targets
                    .iter()
                    .filter_map(|t| t.level.map(|l| (l, t.picking_point.distance(p))))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                match owner {
                    Some((l, _)) => *out.fp.entry(l).or_default() += 1,
                    None => out.fp_unattributed += 1,
                }
                out.outcomes[d] = DetectionOutcome::Fp(owner.map(|(l, _)| l));
            }
        }
    }
    for (t, m) in targets.iter().zip(&matched) {
        if let (Some(l), false) = (t.level, *m) {
            *out.fn_.entry(l).or_default() += 1;
        }
    }
    out
}

/// Localisation error statistics of true positives, per axis `[x, y, z]` of `base`, metres.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LocError {
    /// Mean signed error.
    pub mean: [f64; 3],
    /// Standard deviation of the signed error (population).
    pub std: [f64; 3],
    /// 95th percentile of |error| (nearest rank).
    pub p95_abs: [f64; 3],
    /// Largest |error|.
    pub max_abs: [f64; 3],
    /// Fraction of TPs within ±0.015 m on all three axes (the paper's claim).
    pub within_15mm: f64,
}

impl LocError {
    /// Statistics of a set of error vectors (all zeros for an empty set).
    pub fn from_errors(errors: &[Vec3]) -> Self {
        if errors.is_empty() {
            return Self::default();
        }
        let n = errors.len() as f64;
        let axis = |i: usize| errors.iter().map(move |e| e.to_array()[i] as f64);
        let mut s = Self::default();
        for i in 0..3 {
            let mean = axis(i).sum::<f64>() / n;
            s.mean[i] = mean;
            s.std[i] = (axis(i).map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
            let mut abs: Vec<f64> = axis(i).map(f64::abs).collect();
            abs.sort_by(f64::total_cmp);
            let rank = ((0.95 * n).ceil() as usize).clamp(1, abs.len());
            s.p95_abs[i] = abs[rank - 1];
            s.max_abs[i] = abs[abs.len() - 1];
        }
        s.within_15mm = errors.iter().filter(|e| e.abs().max_element() <= 0.015).count() as f64 / n;
        s
    }
}

/// Detection counts and rates of one level (or overall).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LevelScore {
    /// Scored targets.
    pub targets: usize,
    /// True positives.
    pub tp: usize,
    /// False positives.
    pub fp: usize,
    /// False negatives.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
    /// Harmonic mean of precision and recall.
    pub f1: f64,
    /// TP / (TP + FP), as the paper's Table 3 computes "accuracy".
    pub accuracy: f64,
    /// Share of the scored targets that a cut at one of their scene's detections harvested (severed the MFBB
    /// within its cut segment, no fruit touched); independent of the match radius.
    pub cut_success: f64,
    /// Localisation error of the TPs.
    pub loc_error_m: LocError,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

impl LevelScore {
    /// Scores from counts and TP errors.
    pub fn new(targets: usize, fp: usize, fn_: usize, errors: &[Vec3]) -> Self {
        let tp = errors.len();
        let precision = ratio(tp, tp + fp);
        let recall = ratio(tp, tp + fn_);
        let f1 = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
        Self {
            targets,
            tp,
            fp,
            fn_,
            precision,
            recall,
            f1,
            accuracy: precision,
            cut_success: 0.0,
            loc_error_m: LocError::from_errors(errors),
        }
    }
}

/// Per-level and overall scores of a set of matched scenes.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Scores {
    /// Per scored level, by name.
    pub levels: BTreeMap<String, LevelScore>,
    /// All levels together (plus unattributed FPs).
    pub overall: LevelScore,
}

/// Adds up scene matches into per-level and overall scores.
pub fn score(matches: &[SceneMatch]) -> Scores {
    let mut levels = BTreeMap::new();
    let (mut all_t, mut all_fp, mut all_fn, mut all_err, mut all_cut) = (0, 0, 0, Vec::new(), 0);
    for l in OcclusionLevel::SCORED {
        let t: usize = matches.iter().map(|m| m.targets.get(&l).copied().unwrap_or(0)).sum();
        let fp: usize = matches.iter().map(|m| m.fp.get(&l).copied().unwrap_or(0)).sum();
        let fn_: usize = matches.iter().map(|m| m.fn_.get(&l).copied().unwrap_or(0)).sum();
        let err: Vec<Vec3> = matches.iter().flat_map(|m| m.tp.get(&l).cloned().unwrap_or_default()).collect();
        all_t += t;
        all_fp += fp;
        all_fn += fn_;
        all_err.extend_from_slice(&err);
        let cut: usize = matches.iter().map(|m| m.cut.get(&l).copied().unwrap_or(0)).sum();
        all_cut += cut;
        levels.insert(
            l.name().to_string(),
            LevelScore { cut_success: ratio(cut, t), ..LevelScore::new(t, fp, fn_, &err) },
        );
    }
    all_fp += matches.iter().map(|m| m.fp_unattributed).sum::<usize>();
    let overall = LevelScore { cut_success: ratio(all_cut, all_t), ..LevelScore::new(all_t, all_fp, all_fn, &all_err) };
    Scores { levels, overall }
}

/// One point of a precision–recall curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrPoint {
    /// Score threshold: detections scoring at least this are kept.
    pub threshold: f32,
    /// TP / (TP + FP) of the kept detections.
    pub precision: f64,
    /// TP / targets.
    pub recall: f64,
}

/// The precision–recall curve of detections `(score, is_tp)` against `targets` scored targets, sweeping the
/// score threshold down through every distinct score (one point each, highest threshold first).
///
/// Greedy matching takes detections by descending score, so a threshold keeps the matches of the kept
/// detections unchanged: the TP flags of one full [`match_scene`] hold at every threshold. Detections that took
/// a hidden target are left out by the caller, as they are neither TP nor FP.
pub fn pr_curve(detections: &[(f32, bool)], targets: usize) -> Vec<PrPoint> {
    let mut sorted = detections.to_vec();
    sorted.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut points = Vec::new();
    let (mut tp, mut kept) = (0usize, 0usize);
    for (i, &(score, is_tp)) in sorted.iter().enumerate() {
        kept += 1;
        tp += usize::from(is_tp);
        // Equal scores go in or out together: emit a point only after the last of a run.
        if sorted.get(i + 1).is_some_and(|next| next.0 == score) {
            continue;
        }
        points.push(PrPoint { threshold: score, precision: ratio(tp, kept), recall: ratio(tp, targets) });
    }
    points
}

/// Average precision of a curve from [`pr_curve`]: the area under precision over recall, with precision made
/// monotone (each point takes the best precision at its recall or higher), as in the PASCAL VOC all-point AP.
pub fn average_precision(curve: &[PrPoint]) -> f64 {
    let mut ap = 0.0;
    let mut prev_recall = 0.0;
    for (i, p) in curve.iter().enumerate() {
        let best = curve[i..].iter().map(|q| q.precision).fold(0.0, f64::max);
        ap += (p.recall - prev_recall).max(0.0) * best;
        prev_recall = prev_recall.max(p.recall);
    }
    ap
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(x: f32, level: Option<OcclusionLevel>) -> ScoredTarget {
        ScoredTarget { picking_point: Vec3::new(x, 0.0, 0.0), level, cut_success: false }
    }
    fn d(x: f32, score: f32) -> ScoredDetection {
        ScoredDetection { picking_point: Vec3::new(x, 0.0, 0.0), score }
    }

    #[test]
    fn hand_made_matches() {
        use OcclusionLevel::*;
        let targets = [t(0.0, Some(Unobstructed)), t(1.0, Some(Severe)), t(2.0, None), t(3.0, Some(Slight))];
        // 0.005 → TP at target 0; 0.01 (lower score) → target 0 taken, so FP (nearest scored: unobstructed);
        // 2.001 → matches the hidden target: ignored; 1.5 → FP attributed to severe (nearest scored 1.0);
        // target 1 and 3 missed.
        let dets = [d(0.01, 0.5), d(0.005, 0.9), d(2.001, 0.8), d(1.5, 0.7)];
        let m = match_scene(&targets, &dets, 0.02);
        assert_eq!(m.tp[&Unobstructed].len(), 1);
        assert!((m.tp[&Unobstructed][0].x - 0.005).abs() < 1e-6);
        assert_eq!(m.fp[&Unobstructed], 1);
        assert_eq!(m.fp[&Severe], 1);
        assert_eq!(m.matched_hidden, 1);
        assert_eq!(m.fn_[&Severe], 1);
        assert_eq!(m.fn_[&Slight], 1);
        let s = score(&[m]);
        let u = &s.levels["unobstructed"];
        assert_eq!((u.targets, u.tp, u.fp, u.fn_), (1, 1, 1, 0));
        assert!((u.precision - 0.5).abs() < 1e-12 && (u.recall - 1.0).abs() < 1e-12);
        assert!((u.f1 - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(u.accuracy, u.precision);
        // Levels add up to the overall counts.
        let o = &s.overall;
        assert_eq!((o.targets, o.tp, o.fp, o.fn_), (3, 1, 2, 2));
        // TP + FN = targets per level.
        for l in s.levels.values() {
            assert_eq!(l.tp + l.fn_, l.targets);
        }
    }

    #[test]
    fn cut_success_is_a_share_of_scored_targets() {
        use OcclusionLevel::*;
        let cut = |x: f32, level| ScoredTarget { cut_success: true, ..t(x, level) };
        // Hidden targets never count, cut or not; the rate ignores the match radius.
        let targets = [cut(0.0, Some(Slight)), t(1.0, Some(Slight)), cut(2.0, None), cut(3.0, Some(Severe))];
        let s = score(&[match_scene(&targets, &[], 0.02)]);
        assert!((s.levels["slight"].cut_success - 0.5).abs() < 1e-12);
        assert!((s.levels["severe"].cut_success - 1.0).abs() < 1e-12);
        assert_eq!(s.levels["unobstructed"].cut_success, 0.0);
        assert!((s.overall.cut_success - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn greedy_by_score_takes_the_best_first() {
        use OcclusionLevel::*;
        let targets = [t(0.0, Some(Slight))];
        let m = match_scene(&targets, &[d(0.015, 0.2), d(0.019, 0.9)], 0.02);
        // The higher-scored detection wins the target even though it is farther.
        assert!((m.tp[&Slight][0].x - 0.019).abs() < 1e-6);
        assert_eq!(m.fp[&Slight], 1);
    }

    #[test]
    fn loc_error_statistics() {
        let e = [Vec3::new(0.01, -0.02, 0.0), Vec3::new(-0.01, 0.0, 0.004)];
        let s = LocError::from_errors(&e);
        assert!(s.mean[0].abs() < 1e-9);
        assert!((s.std[0] - 0.01).abs() < 1e-7);
        assert!((s.max_abs[1] - 0.02).abs() < 1e-7);
        assert!((s.p95_abs[1] - 0.02).abs() < 1e-7);
        assert!((s.within_15mm - 0.5).abs() < 1e-12);
    }

    #[test]
    fn outcomes_follow_the_matching() {
        use OcclusionLevel::*;
        let targets = [t(0.0, Some(Unobstructed)), t(1.0, Some(Severe)), t(2.0, None)];
        let dets = [d(0.01, 0.5), d(0.005, 0.9), d(2.001, 0.8), d(1.5, 0.7)];
        let m = match_scene(&targets, &dets, 0.02);
        use DetectionOutcome::{Fp, Tp};
        assert_eq!(
            m.outcomes,
            vec![Fp(Some(Unobstructed)), Tp(Unobstructed), DetectionOutcome::Hidden, Fp(Some(Severe))]
        );
        let none = match_scene(&[t(0.0, None)], &[d(5.0, 1.0)], 0.02);
        assert_eq!(none.outcomes, vec![Fp(None)]);
    }

    #[test]
    fn pr_curve_sweeps_distinct_scores() {
        // Scores 0.9 (TP), 0.8 (FP), 0.8 (TP), 0.5 (FP) against 4 targets.
        let c = pr_curve(&[(0.8, false), (0.9, true), (0.5, false), (0.8, true)], 4);
        assert_eq!(c.len(), 3);
        assert_eq!((c[0].threshold, c[0].precision, c[0].recall), (0.9, 1.0, 0.25));
        assert!((c[1].precision - 2.0 / 3.0).abs() < 1e-12 && (c[1].recall - 0.5).abs() < 1e-12);
        assert!((c[2].precision - 0.5).abs() < 1e-12 && (c[2].recall - 0.5).abs() < 1e-12);
        // AP: 0.25 at precision 1, then 0.25 more at 2/3.
        assert!((average_precision(&c) - (0.25 + 0.25 * 2.0 / 3.0)).abs() < 1e-12);
        assert!(pr_curve(&[], 3).is_empty());
        assert_eq!(average_precision(&[]), 0.0);
    }

    #[test]
    fn empty_scores_are_zero_not_nan() {
        let s = score(&[SceneMatch::default()]);
        assert_eq!(s.overall.f1, 0.0);
        assert!(s.levels.values().all(|l| l.precision == 0.0 && l.recall == 0.0));
    }
}

/// Property tests of the matching and scoring invariants. Needs the root dev-dependency
/// `proptest = { version = "1", default-features = false, features = ["std"] }`.
#[cfg(test)]
mod proptests {
    use super::*;
    use proptest::prelude::*;

    /// Level codes 0..=2 are the scored levels, 3 a hidden target.
    fn level_of(code: u8) -> Option<OcclusionLevel> {
        OcclusionLevel::SCORED.get(usize::from(code)).copied()
    }

    /// Up to 8 targets and 10 detections in a 0.1 m cube, so that match radii of 0.005–0.06 m give every
    /// mix of contested, shared and out-of-reach targets.
    fn scene() -> impl Strategy<Value = (Vec<ScoredTarget>, Vec<ScoredDetection>, f32)> {
        let p = || (0.0f32..0.1, 0.0f32..0.1, 0.0f32..0.1).prop_map(|(x, y, z)| Vec3::new(x, y, z));
        let target = (p(), 0u8..4, any::<bool>()).prop_map(|(picking_point, code, cut_success)| ScoredTarget {
            picking_point,
            level: level_of(code),
            cut_success,
        });
        // Scores from a small set, so ties (kept in detector order) are common.
        let detection =
            (p(), 1u8..6).prop_map(|(picking_point, s)| ScoredDetection { picking_point, score: f32::from(s) / 5.0 });
        (prop::collection::vec(target, 0..8), prop::collection::vec(detection, 0..10), 0.005f32..0.06)
    }

    fn total<K>(m: &BTreeMap<K, usize>) -> usize {
        m.values().sum()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Per level TP + FN = scored targets; every detection is exactly one of TP, FP (attributed or not) or
        /// matched-hidden, so TP + FP = detections when no target is hidden; the per-detection outcomes agree
        /// with the counts; TPs lie within the radius; and no FP has an unmatched target within the radius
        /// (greedy matching would have taken it), so FN is bounded by the targets no FP reaches.
        #[test]
        fn match_scene_counts_add_up((targets, dets, radius) in scene()) {
            let m = match_scene(&targets, &dets, radius);
            let tp_total: usize = m.tp.values().map(Vec::len).sum();
            for l in OcclusionLevel::SCORED {
                let scored = targets.iter().filter(|t| t.level == Some(l)).count();
                let tp = m.tp.get(&l).map_or(0, Vec::len);
                let fn_ = m.fn_.get(&l).copied().unwrap_or(0);
                prop_assert_eq!(m.targets.get(&l).copied().unwrap_or(0), scored);
                prop_assert_eq!(tp + fn_, scored, "level {:?}", l);
                let cut = targets.iter().filter(|t| t.level == Some(l) && t.cut_success).count();
                prop_assert_eq!(m.cut.get(&l).copied().unwrap_or(0), cut);
                // Targets of this level that no FP detection reaches: only they can be missed.
                let fp_points: Vec<Vec3> = dets
                    .iter()
                    .zip(&m.outcomes)
                    .filter(|(_, o)| matches!(o, DetectionOutcome::Fp(_)))
                    .map(|(d, _)| d.picking_point)
                    .collect();
                let unreached = targets
                    .iter()
                    .filter(|t| t.level == Some(l))
                    .filter(|t| fp_points.iter().all(|p| t.picking_point.distance(*p) > radius))
                    .count();
                prop_assert!(fn_ <= unreached, "level {:?}: {} FN but only {} targets out of every FP's reach", l, fn_, unreached);
                let fp_outcomes = m.outcomes.iter().filter(|o| **o == DetectionOutcome::Fp(Some(l))).count();
                prop_assert_eq!(m.fp.get(&l).copied().unwrap_or(0), fp_outcomes);
                let tp_outcomes = m.outcomes.iter().filter(|o| **o == DetectionOutcome::Tp(l)).count();
                prop_assert_eq!(tp, tp_outcomes);
            }
            let fp_total = total(&m.fp) + m.fp_unattributed;
            prop_assert_eq!(m.outcomes.len(), dets.len());
            prop_assert_eq!(tp_total + fp_total + m.matched_hidden, dets.len());
            prop_assert_eq!(m.outcomes.iter().filter(|o| **o == DetectionOutcome::Hidden).count(), m.matched_hidden);
            prop_assert_eq!(m.outcomes.iter().filter(|o| **o == DetectionOutcome::Fp(None)).count(), m.fp_unattributed);
            if targets.iter().all(|t| t.level.is_some()) {
                prop_assert_eq!(m.matched_hidden, 0);
                prop_assert_eq!(tp_total + fp_total, dets.len());
            }
            if targets.iter().any(|t| t.level.is_some()) {
                prop_assert_eq!(m.fp_unattributed, 0);
            }
            prop_assert!(tp_total + m.matched_hidden <= targets.len().min(dets.len()));
            for e in m.tp.values().flatten() {
                prop_assert!(e.length() <= radius * (1.0 + 1e-6), "TP error {} beyond radius {}", e.length(), radius);
            }
        }

        /// Scoring several scenes: each level and the overall figures keep TP + FN = targets, the overall TP + FP
        /// equals the detections that did not take a hidden target, the levels add up to the overall, and the
        /// PR curve of the outcomes ends at the overall precision and recall.
        #[test]
        fn score_adds_up_over_scenes(scenes in prop::collection::vec(scene(), 1..4)) {
            let matches: Vec<SceneMatch> = scenes.iter().map(|(t, d, r)| match_scene(t, d, *r)).collect();
            let s = score(&matches);
            let (mut t_sum, mut tp_sum, mut fp_sum, mut fn_sum) = (0, 0, 0, 0);
            for l in s.levels.values() {
                prop_assert_eq!(l.tp + l.fn_, l.targets);
                t_sum += l.targets;
                tp_sum += l.tp;
                fp_sum += l.fp;
                fn_sum += l.fn_;
            }
            let o = &s.overall;
            prop_assert_eq!(o.tp + o.fn_, o.targets);
            prop_assert_eq!((o.targets, o.tp, o.fn_), (t_sum, tp_sum, fn_sum));
            let unattributed: usize = matches.iter().map(|m| m.fp_unattributed).sum();
            prop_assert_eq!(o.fp, fp_sum + unattributed);
            let scored_dets: usize = scenes.iter().zip(&matches).map(|((_, d, _), m)| d.len() - m.matched_hidden).sum();
            prop_assert_eq!(o.tp + o.fp, scored_dets);
            let flags: Vec<(f32, bool)> = scenes
                .iter()
                .zip(&matches)
                .flat_map(|((_, d, _), m)| d.iter().zip(&m.outcomes).filter(|(_, o)| **o != DetectionOutcome::Hidden).map(|(d, o)| (d.score, matches!(o, DetectionOutcome::Tp(_)))))
                .collect();
            let curve = pr_curve(&flags, o.targets);
            if let Some(last) = curve.last() {
                prop_assert!((last.precision - o.precision).abs() < 1e-12 && (last.recall - o.recall).abs() < 1e-12);
            } else {
                prop_assert_eq!(o.tp + o.fp, 0);
            }
            let ap = average_precision(&curve);
            prop_assert!((0.0..=1.0 + 1e-12).contains(&ap), "AP {}", ap);
            prop_assert!(ap <= o.recall + 1e-12 || o.targets == 0, "AP {} above the final recall {}", ap, o.recall);
        }
    }
}
