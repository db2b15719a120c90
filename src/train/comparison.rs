//! `lychee-sim compare`: the paper's Table 1 in simulation. Trained detectors and the geometric baseline are
//! scored on the scenes of one held-out set with eval's matching: per row precision, recall and F1 with 95 %
//! bootstrap intervals, overall and per occlusion level; each row's paired difference from Fcaf3d-lychee; and,
//! beside the paper's Table 1, the six pairwise orders of its four models and Kendall's τ.
//!
//! The rows are not trained here: each is a detector with its weights (chosen epoch and score threshold from
//! their own validation), so a comparison scores exactly the files that are shipped or named.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use scenes::OcclusionLevel;

use super::bootstrap::{f1_ci95, paired_f1_difference, SceneCounts, BOOTSTRAP_RESAMPLES};
use super::samples::{load_set, CloudInput};
use super::scene_detections;
use crate::detectors::{SceneDetector, FCAF3D_NAME, LEARNED_NAME, TR3D_NAME, VOTENET_NAME};
use crate::metrics::{match_scene, score, SceneMatch};
use crate::runner::RunContext;

/// `format` of a `comparison.json`.
pub const COMPARISON_FORMAT: &str = "lychee-sim comparison 1";

/// One row of a comparison: its label, the detector and the weights it loads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowSpec {
    /// The row's name in the tables (the paper's model names mark the rows compared with Table 1).
    pub label: String,
    /// A built-in detector name (`crate::detectors::BUILT_IN_NAMES`).
    pub detector: String,
    /// The learned detector's weights; `None`: the shipped ones.
    pub weights: Option<PathBuf>,
}

impl RowSpec {
    /// Parses `DETECTOR`, `LABEL=DETECTOR` or `LABEL=DETECTOR@WEIGHTS`.
    ///
    /// # Errors
    /// An empty label or detector.
    pub fn parse(text: &str) -> Result<Self> {
        let (label, rest) = text.split_once('=').unwrap_or((text, text));
        let (detector, weights) = match rest.split_once('@') {
            Some((d, w)) => (d, Some(PathBuf::from(w))),
            None => (rest, None),
        };
        if label.is_empty() || detector.is_empty() || weights.as_ref().is_some_and(|w| w.as_os_str().is_empty()) {
            anyhow::bail!("--row `{text}`: expected DETECTOR, LABEL=DETECTOR or LABEL=DETECTOR@WEIGHTS");
        }
        Ok(Self { label: label.to_string(), detector: detector.to_string(), weights })
    }
}

/// The label of the row whose Fcaf3d-lychee box-supervision variant separates architecture from supervision.
pub const BOX_SUPERVISION_ROW: &str = "fcaf3d-lychee-box";

/// The rows `compare` scores when none are named: the four models of Table 1 with their shipped weights and
/// the geometric baseline (the box-supervision row is not a detector name: give its weights with `--row`).
#[must_use]
pub fn default_rows() -> Vec<RowSpec> {
    [LEARNED_NAME, FCAF3D_NAME, TR3D_NAME, VOTENET_NAME, "geometric"]
        .iter()
        .map(|n| RowSpec { label: (*n).to_string(), detector: (*n).to_string(), weights: None })
        .collect()
}

/// One model's row of the paper's Table 1 (real captures), percent.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PaperRow {
    /// The model, by the name this simulator gives it.
    pub model: Cow<'static, str>,
    /// Precision, %.
    pub precision_pct: f64,
    /// Recall, %.
    pub recall_pct: f64,
    /// F1, %.
    pub f1_pct: f64,
}

/// Table 1 of "Fcaf3d-lychee" (P, R, F1 of the four detectors trained on the same real captures).
pub const PAPER_TABLE1: [PaperRow; 4] = [
    PaperRow { model: Cow::Borrowed(FCAF3D_NAME), precision_pct: 60.03, recall_pct: 66.67, f1_pct: 63.18 },
    PaperRow { model: Cow::Borrowed(VOTENET_NAME), precision_pct: 53.31, recall_pct: 61.11, f1_pct: 56.94 },
    PaperRow { model: Cow::Borrowed(TR3D_NAME), precision_pct: 63.12, recall_pct: 74.44, f1_pct: 68.31 },
    PaperRow { model: Cow::Borrowed(LEARNED_NAME), precision_pct: 83.39, recall_pct: 94.44, f1_pct: 88.57 },
];

/// A difference of two F1s on the same scenes with its paired 95 % bootstrap interval.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct PairedDifference {
    /// F1 of the first minus F1 of the second.
    pub difference: f64,
    /// Percentiles 2.5 and 97.5 over the same resampled scenes for both.
    pub ci95: [f64; 2],
}

impl PairedDifference {
    /// Whether the interval excludes zero.
    #[must_use]
    pub fn resolved(&self) -> bool {
        self.ci95[0] > 0.0 || self.ci95[1] < 0.0
    }
}

/// Counts and rates of one row at one level (or overall).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct RowFigures {
    /// True positives.
    pub tp: usize,
    /// False positives (overall: also those of scenes without a scored target).
    pub fp: usize,
    /// False negatives.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / targets.
    pub recall: f64,
    /// 2 TP / (2 TP + FP + FN).
    pub f1: f64,
    /// The 95 % bootstrap interval of the F1 over the test scenes.
    pub f1_ci95: [f64; 2],
}

impl RowFigures {
    fn new(s: &crate::metrics::LevelScore, f1_ci95: [f64; 2]) -> Self {
        Self { tp: s.tp, fp: s.fp, fn_: s.fn_, precision: s.precision, recall: s.recall, f1: s.f1, f1_ci95 }
    }
}

/// One scored row.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ComparisonRow {
    /// The row's label.
    pub label: String,
    /// The detector it runs.
    pub detector: String,
    /// The weights file it loaded, as named (`None`: the baseline).
    pub weights: Option<String>,
    /// SHA-256 of the weights and their configs (`crate::detectors::learned_detector_sha256`).
    pub weights_sha256: Option<String>,
    /// Trainable parameters (0 for the baseline).
    pub parameters: usize,
    /// Overall figures.
    pub overall: RowFigures,
    /// Overall figures on the scenes with a cloud only (the robot aimed): the detector's own share of the misses.
    pub aimed: RowFigures,
    /// Figures per scored occlusion level.
    pub levels: BTreeMap<String, RowFigures>,
    /// F1 unobstructed minus F1 severe.
    pub f1_drop_unobstructed_to_severe: f64,
    /// This row's F1 minus Fcaf3d-lychee's, overall (`None` for that row itself, or without it).
    pub difference_from_base: Option<PairedDifference>,
    /// The same per level.
    pub level_differences_from_base: BTreeMap<String, PairedDifference>,
}

/// One of the pairwise orders of Table 1's models: the one the paper ranks higher first.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PairwiseOrder {
    /// The model with the higher F1 in the paper.
    pub higher_in_paper: String,
    /// The other.
    pub lower_in_paper: String,
    /// The paper's F1 difference, percentage points.
    pub paper_f1_difference_pct: f64,
    /// The simulated F1 of the first minus the second, with its paired interval.
    pub simulated: PairedDifference,
    /// Whether the simulation orders them as the paper does (a positive difference).
    pub agrees: bool,
    /// Whether the paired interval excludes zero.
    pub resolved: bool,
}

/// A comparison: `comparison.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Comparison {
    /// [`COMPARISON_FORMAT`].
    pub format: String,
    /// The test set, as named.
    pub test_set: String,
    /// Its scenes.
    pub scenes: usize,
    /// Scenes without a cloud (the robot did not aim): their targets are every row's misses.
    pub scenes_without_cloud: usize,
    /// Match radius, metres.
    pub match_radius_m: f32,
    /// Resamples behind every interval.
    pub bootstrap_resamples: usize,
    /// The rows, in the order given.
    pub rows: Vec<ComparisonRow>,
    /// The paper's Table 1.
    pub paper_table1: Vec<PaperRow>,
    /// The pairwise orders of the Table 1 models that are rows here.
    pub pairwise: Vec<PairwiseOrder>,
    /// Kendall's τ between the paper's F1 order and the simulated one over those models (τ-a; `None` with fewer
    /// than two).
    pub kendall_tau: Option<f64>,
}

/// The pairwise orders of the rows labelled with Table 1's models, from their per-scene overall counts, and
/// Kendall's τ-a over them: a pair the simulation orders as the paper does counts +1, one it reverses −1, a tie
/// 0, over the number of pairs.
///
/// # Errors
/// Two such rows scored on other scenes.
pub fn pairwise_orders(rows: &[(&str, Vec<SceneCounts>)]) -> Result<(Vec<PairwiseOrder>, Option<f64>)> {
    let paper_rows: Vec<(&[SceneCounts], &PaperRow)> = PAPER_TABLE1
        .iter()
        .filter_map(|p| rows.iter().find(|(label, _)| *label == p.model).map(|(_, c)| (c.as_slice(), p)))
        .collect();
    let mut pairwise = Vec::new();
    let mut tau_sum = 0.0;
    for (k, &(a, p)) in paper_rows.iter().enumerate() {
        for &(b, q) in &paper_rows[k + 1..] {
            let ((hi, hp), (lo, lp)) = if p.f1_pct >= q.f1_pct { ((a, p), (b, q)) } else { ((b, q), (a, p)) };
            let (difference, ci95) = paired_f1_difference(hi, lo)
                .with_context(|| format!("rows {} and {} were scored on other scenes", hp.model, lp.model))?;
            let simulated = PairedDifference { difference, ci95 };
            if hp.f1_pct > lp.f1_pct && difference != 0.0 {
                tau_sum += if difference > 0.0 { 1.0 } else { -1.0 };
            }
            pairwise.push(PairwiseOrder {
                higher_in_paper: hp.model.to_string(),
                lower_in_paper: lp.model.to_string(),
                paper_f1_difference_pct: hp.f1_pct - lp.f1_pct,
                simulated,
                agrees: difference > 0.0,
                resolved: simulated.resolved(),
            });
        }
    }
    let tau = (!pairwise.is_empty()).then(|| tau_sum / pairwise.len() as f64);
    Ok((pairwise, tau))
}

/// One scene's counts at `level` (`None`: overall, as [`SceneCounts::of`]).
fn level_counts(seed: u64, m: &SceneMatch, level: Option<OcclusionLevel>) -> SceneCounts {
    match level {
        None => SceneCounts::of(seed, m),
        Some(l) => SceneCounts {
            seed,
            tp: m.tp.get(&l).map_or(0, Vec::len),
            fp: m.fp.get(&l).copied().unwrap_or(0),
            fn_: m.fn_.get(&l).copied().unwrap_or(0),
        },
    }
}

/// Scores `rows` on the complete scenes of the generated set `test_set`; writes `out/comparison.json`,
/// `out/comparison.md` and `out/ROW/test_scenes.json` (per-scene counts, overall).
///
/// # Errors
/// An unknown detector, unreadable weights, a set without a manifest, duplicate labels.
pub fn compare(ctx: &RunContext, test_set: &Path, rows: &[RowSpec], out: &Path) -> Result<Comparison> {
    if !test_set.join("manifest.json").is_file() {
        anyhow::bail!(
            "--test-from-set {}: no manifest.json, so the set is incomplete (run its `generate` command again to finish it)",
            test_set.display()
        );
    }
    for (i, r) in rows.iter().enumerate() {
        if rows[..i].iter().any(|o| o.label == r.label) {
            anyhow::bail!("--row: label `{}` is given twice", r.label);
        }
    }
    // Load every detector first, so a bad row fails before minutes of loading and scoring.
    let detectors: Vec<SceneDetector> = rows
        .iter()
        .map(|r| {
            SceneDetector::from_name(&r.detector, std::time::Duration::MAX, r.weights.as_deref())
                .with_context(|| format!("--row {}", r.label))
        })
        .collect::<Result<_>>()?;
    let test = load_set(ctx, test_set, CloudInput::Voxelised, &|| {}).context("--test-from-set")?;
    eprintln!("compare: {} test scenes from {}", test.len(), test_set.display());
    let radius_m = ctx.scenario.match_radius_m;
    let mut matches_of_rows = Vec::new();
    for (spec, det) in rows.iter().zip(&detectors) {
        let matches: Vec<SceneMatch> = test
            .par_iter()
            .map(|s| Ok(match_scene(&s.scored_targets(), &scene_detections(det, s)?, radius_m)))
            .collect::<Result<_>>()
            .with_context(|| format!("row {}", spec.label))?;
        let f1 = score(&matches).overall.f1;
        eprintln!("compare: row `{}` ({}): test F1 {f1:.3}", spec.label, spec.detector);
        matches_of_rows.push(matches);
    }
    let counts_at = |matches: &[SceneMatch], level: Option<OcclusionLevel>| -> Vec<SceneCounts> {
        test.iter().zip(matches).map(|(s, m)| level_counts(s.record.seed, m, level)).collect()
    };
    let base = rows.iter().position(|r| r.label == LEARNED_NAME);
    let mut results = Vec::new();
    for ((spec, det), matches) in rows.iter().zip(&detectors).zip(&matches_of_rows) {
        let sc = score(matches);
        let figures = |level: Option<OcclusionLevel>| {
            let s = level.map_or(&sc.overall, |l| &sc.levels[l.name()]);
            RowFigures::new(s, f1_ci95(&counts_at(matches, level)))
        };
        let aimed_matches: Vec<SceneMatch> =
            test.iter().zip(matches).filter(|(s, _)| !s.cloud.is_empty()).map(|(_, m)| m.clone()).collect();
        let aimed_counts: Vec<SceneCounts> = test
            .iter()
            .zip(matches)
            .filter(|(s, _)| !s.cloud.is_empty())
            .map(|(s, m)| SceneCounts::of(s.record.seed, m))
            .collect();
        let aimed = RowFigures::new(&score(&aimed_matches).overall, f1_ci95(&aimed_counts));
        let levels: BTreeMap<String, RowFigures> =
            OcclusionLevel::SCORED.iter().map(|&l| (l.name().to_string(), figures(Some(l)))).collect();
        let difference = |level: Option<OcclusionLevel>| -> Option<PairedDifference> {
            let b = base.filter(|&b| rows[b].label != spec.label)?;
            paired_f1_difference(&counts_at(matches, level), &counts_at(&matches_of_rows[b], level))
                .map(|(difference, ci95)| PairedDifference { difference, ci95 })
        };
        let row_out = out.join(&spec.label);
        std::fs::create_dir_all(&row_out).with_context(|| format!("creating {}", row_out.display()))?;
        interchange::write_atomic(
            &row_out.join("test_scenes.json"),
            (serde_json::to_string(&counts_at(matches, None))? + "\n").as_bytes(),
        )?;
        results.push(ComparisonRow {
            label: spec.label.clone(),
            detector: spec.detector.clone(),
            weights: match det {
                SceneDetector::Learned(..) => Some(
                    spec.weights
                        .clone()
                        .unwrap_or_else(|| PathBuf::from(format!("assets/models/{}-cpu.safetensors", spec.detector)))
                        .display()
                        .to_string(),
                ),
                _ => None,
            },
            weights_sha256: det.weights_sha256().map(str::to_string),
            parameters: match det {
                SceneDetector::Learned(d, _) => d.network.num_parameters(),
                _ => 0,
            },
            overall: figures(None),
            aimed,
            f1_drop_unobstructed_to_severe: levels[OcclusionLevel::Unobstructed.name()].f1
                - levels[OcclusionLevel::Severe.name()].f1,
            levels,
            difference_from_base: difference(None),
            level_differences_from_base: OcclusionLevel::SCORED
                .iter()
                .filter_map(|&l| difference(Some(l)).map(|d| (l.name().to_string(), d)))
                .collect(),
        });
    }
    let overall: Vec<(&str, Vec<SceneCounts>)> =
        rows.iter().zip(&matches_of_rows).map(|(r, m)| (r.label.as_str(), counts_at(m, None))).collect();
    let (pairwise, kendall_tau) = pairwise_orders(&overall)?;
    let comparison = Comparison {
        format: COMPARISON_FORMAT.to_string(),
        test_set: test_set.display().to_string(),
        scenes: test.len(),
        scenes_without_cloud: test.iter().filter(|s| s.cloud.is_empty()).count(),
        match_radius_m: radius_m,
        bootstrap_resamples: BOOTSTRAP_RESAMPLES,
        rows: results,
        paper_table1: PAPER_TABLE1.to_vec(),
        pairwise,
        kendall_tau,
    };
    interchange::write_atomic(
        &out.join("comparison.json"),
        (serde_json::to_string_pretty(&comparison)? + "\n").as_bytes(),
    )?;
    interchange::write_atomic(&out.join("comparison.md"), markdown(&comparison).as_bytes())?;
    Ok(comparison)
}

fn interval(ci: [f64; 2]) -> String {
    format!("{:.3}–{:.3}", ci[0], ci[1])
}

fn signed(d: &PairedDifference) -> String {
    format!("{:+.3} ({:+.3} to {:+.3})", d.difference, d.ci95[0], d.ci95[1])
}

/// The comparison's tables in Markdown: the rows (overall and per level, with intervals and the paired
/// difference from Fcaf3d-lychee), the paper's Table 1 beside the simulated figures, and the pairwise orders
/// with Kendall's τ. How `compare` prints it and how the docs render a kept `comparison.json`.
#[must_use]
pub fn markdown(c: &Comparison) -> String {
    let mut s = format!(
        "{} test scenes ({} without a cloud: the robot did not aim, so their targets are every row's misses); match radius {:.0} mm; 95 % intervals from {} bootstrap resamples of the scenes (differences: the same resamples for both rows).\n\n",
        c.scenes,
        c.scenes_without_cloud,
        c.match_radius_m * 1e3,
        c.bootstrap_resamples
    );
    s.push_str("| row | params | P | R | F1 (95 %) | ΔF1 vs fcaf3d-lychee (paired 95 %) | unobstructed | slight | severe | drop unobstructed → severe | F1 on aimed scenes (95 %) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in &c.rows {
        let lv = |l: OcclusionLevel| {
            r.levels.get(l.name()).map_or("–".to_string(), |f| format!("{:.3} ({})", f.f1, interval(f.f1_ci95)))
        };
        s.push_str(&format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} ({}) | {} | {} | {} | {} | {:+.3} | {:.3} ({}) |\n",
            r.label,
            r.parameters,
            r.overall.precision,
            r.overall.recall,
            r.overall.f1,
            interval(r.overall.f1_ci95),
            r.difference_from_base.as_ref().map_or("–".to_string(), signed),
            lv(OcclusionLevel::Unobstructed),
            lv(OcclusionLevel::Slight),
            lv(OcclusionLevel::Severe),
            r.f1_drop_unobstructed_to_severe,
            r.aimed.f1,
            interval(r.aimed.f1_ci95),
        ));
    }
    s.push_str("\nBeside the paper's Table 1 (real captures):\n\n| model | paper P % | paper R % | paper F1 % | simulated P % | simulated R % | simulated F1 % |\n|---|---:|---:|---:|---:|---:|---:|\n");
    for p in &c.paper_table1 {
        let sim = c.rows.iter().find(|r| r.label == p.model);
        let pct = |f: fn(&ComparisonRow) -> f64| sim.map_or("–".to_string(), |r| format!("{:.2}", 100.0 * f(r)));
        s.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.2} | {} | {} | {} |\n",
            p.model,
            p.precision_pct,
            p.recall_pct,
            p.f1_pct,
            pct(|r| r.overall.precision),
            pct(|r| r.overall.recall),
            pct(|r| r.overall.f1),
        ));
    }
    s.push_str("\n| pair (higher in the paper first) | paper ΔF1 (points) | simulated ΔF1 (paired 95 %) | same order | resolved |\n|---|---:|---:|---|---|\n");
    for p in &c.pairwise {
        s.push_str(&format!(
            "| {} > {} | {:+.2} | {} | {} | {} |\n",
            p.higher_in_paper,
            p.lower_in_paper,
            p.paper_f1_difference_pct,
            signed(&p.simulated),
            if p.agrees { "yes" } else { "no" },
            if p.resolved { "yes" } else { "no" },
        ));
    }
    let agree = c.pairwise.iter().filter(|p| p.agrees).count();
    let mut models: Vec<&str> =
        c.pairwise.iter().flat_map(|p| [p.higher_in_paper.as_str(), p.lower_in_paper.as_str()]).collect();
    models.sort_unstable();
    models.dedup();
    let resolved = c.pairwise.iter().filter(|p| p.resolved).count();
    s.push_str(&format!(
        "\nKendall's τ (paper against simulation, {} models): {}; {agree} of {} pairs in the paper's order, {resolved} resolved by their paired interval.\n",
        models.len(),
        c.kendall_tau.map_or("–".to_string(), |t| format!("{t:+.3}")),
        c.pairwise.len(),
    ));
    s
}

/// The Markdown of a kept `comparison.json` ([`markdown`]).
///
/// # Errors
/// When `record` is not a comparison of this format.
pub fn markdown_of_record(record: &serde_json::Value) -> Result<String> {
    let c = Comparison::deserialize(record).context("a comparison record")?;
    if c.format != COMPARISON_FORMAT {
        anyhow::bail!("a comparison record of format `{}`, not `{COMPARISON_FORMAT}`", c.format);
    }
    Ok(markdown(&c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_specs_parse_and_bad_ones_are_refused() {
        assert_eq!(
            RowSpec::parse("tr3d").expect("a detector"),
            RowSpec { label: "tr3d".into(), detector: "tr3d".into(), weights: None }
        );
        assert_eq!(
            RowSpec::parse("fcaf3d-lychee-box=fcaf3d-lychee@out/box/fcaf3d-lychee.safetensors")
                .expect("a labelled row"),
            RowSpec {
                label: "fcaf3d-lychee-box".into(),
                detector: "fcaf3d-lychee".into(),
                weights: Some("out/box/fcaf3d-lychee.safetensors".into())
            }
        );
        for bad in ["", "=tr3d", "a=", "a=tr3d@"] {
            assert!(RowSpec::parse(bad).is_err(), "{bad:?}");
        }
    }

    /// Scenes with `tp` of 10 targets found and no false positive.
    fn scenes(tp: usize) -> Vec<SceneCounts> {
        (0..30).map(|seed| SceneCounts { seed, tp, fp: 0, fn_: 10 - tp }).collect()
    }

    #[test]
    fn the_paper_order_gives_tau_one_and_its_reverse_minus_one() {
        // The paper: fcaf3d-lychee > tr3d > fcaf3d > votenet.
        let same = [("votenet", scenes(2)), ("fcaf3d", scenes(4)), ("tr3d", scenes(6)), ("fcaf3d-lychee", scenes(8))];
        let (pairs, tau) = pairwise_orders(&same).expect("same scenes");
        assert_eq!(pairs.len(), 6);
        assert_eq!(tau, Some(1.0));
        assert!(pairs.iter().all(|p| p.agrees && p.resolved), "{pairs:?}");
        let reversed =
            [("votenet", scenes(8)), ("fcaf3d", scenes(6)), ("tr3d", scenes(4)), ("fcaf3d-lychee", scenes(2))];
        assert_eq!(pairwise_orders(&reversed).expect("same scenes").1, Some(-1.0));
        // One swapped pair of four models: (5 − 1) / 6.
        let one_swap =
            [("votenet", scenes(4)), ("fcaf3d", scenes(2)), ("tr3d", scenes(6)), ("fcaf3d-lychee", scenes(8))];
        let (pairs, tau) = pairwise_orders(&one_swap).expect("same scenes");
        assert!((tau.expect("pairs") - 4.0 / 6.0).abs() < 1e-12);
        assert_eq!(pairs.iter().filter(|p| !p.agrees).count(), 1);
        // A tie is neither order and unresolved; rows without a paper model are left out.
        let tie = [("fcaf3d", scenes(5)), ("tr3d", scenes(5)), ("geometric", scenes(9))];
        let (pairs, tau) = pairwise_orders(&tie).expect("same scenes");
        assert_eq!((pairs.len(), tau), (1, Some(0.0)));
        assert!(!pairs[0].agrees && !pairs[0].resolved);
        assert_eq!(pairwise_orders(&[("geometric", scenes(5))]).expect("nothing").1, None);
    }
}
