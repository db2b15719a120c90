//! Paired bootstrap statistics of test scenes: a row's per-scene counts, the 95 % interval of its F1, and the
//! paired interval of two rows' difference on the same scenes (`ablate` and `compare`).

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::metrics::SceneMatch;

/// One test scene's overall counts for a row: what the paired bootstrap of two rows resamples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneCounts {
    /// The scene's seed (two rows are paired scene by scene).
    pub seed: u64,
    /// True positives.
    pub tp: usize,
    /// False positives, attributed or not.
    pub fp: usize,
    /// False negatives.
    #[serde(rename = "fn")]
    pub fn_: usize,
}

impl SceneCounts {
    /// The overall counts of `m`, a match of the scene `seed`.
    #[must_use]
    pub fn of(seed: u64, m: &SceneMatch) -> Self {
        Self {
            seed,
            tp: m.tp.values().map(Vec::len).sum(),
            fp: m.fp.values().sum::<usize>() + m.fp_unattributed,
            fn_: m.fn_.values().sum(),
        }
    }
}

/// Resamples behind each bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// F1 of summed counts: 2 TP / (2 TP + FP + FN), 0 without any.
fn f1_of(counts: impl Iterator<Item = SceneCounts>) -> f64 {
    let (mut tp, mut fp, mut fn_) = (0usize, 0usize, 0usize);
    for c in counts {
        tp += c.tp;
        fp += c.fp;
        fn_ += c.fn_;
    }
    let d = 2 * tp + fp + fn_;
    if d == 0 {
        0.0
    } else {
        (2 * tp) as f64 / d as f64
    }
}

/// Percentiles 2.5 and 97.5 of `stat` over [`BOOTSTRAP_RESAMPLES`] resamples (with replacement) of `n` scene
/// indices; deterministic in `seed`.
fn bootstrap_ci95(n: usize, seed: u64, stat: impl Fn(&[usize]) -> f64) -> [f64; 2] {
    if n == 0 {
        return [0.0; 2];
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut idx = vec![0usize; n];
    let mut stats: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            for i in &mut idx {
                *i = rng.random_range(0..n);
            }
            stat(&idx)
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let at = |q: f64| stats[((q * (stats.len() - 1) as f64).round() as usize).min(stats.len() - 1)];
    [at(0.025), at(0.975)]
}

/// The 95 % bootstrap interval of the overall F1 of `scenes`.
#[must_use]
pub fn f1_ci95(scenes: &[SceneCounts]) -> [f64; 2] {
    bootstrap_ci95(scenes.len(), BOOTSTRAP_SEED, |idx| f1_of(idx.iter().map(|&i| scenes[i])))
}

/// F1 of `row` minus F1 of `base` on the same test scenes, with its paired 95 % bootstrap interval (the same
/// resampled scenes for both); `None` unless both were tested on the same scene seeds.
#[must_use]
pub fn paired_f1_difference(row: &[SceneCounts], base: &[SceneCounts]) -> Option<(f64, [f64; 2])> {
    if row.len() != base.len() || row.iter().zip(base).any(|(a, b)| a.seed != b.seed) {
        return None;
    }
    let diff = |idx: &[usize]| f1_of(idx.iter().map(|&i| row[i])) - f1_of(idx.iter().map(|&i| base[i]));
    let all: Vec<usize> = (0..row.len()).collect();
    Some((diff(&all), bootstrap_ci95(row.len(), BOOTSTRAP_SEED, diff)))
}

/// Fixed, so that an interval is reproducible from the row files alone.
const BOOTSTRAP_SEED: u64 = 0x0ab1_a710;

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(seed: u64, tp: usize, fp: usize, fn_: usize) -> SceneCounts {
        SceneCounts { seed, tp, fp, fn_ }
    }

    #[test]
    fn intervals_hold_the_estimate_and_a_row_does_not_differ_from_itself() {
        let a: Vec<_> = (0..40).map(|i| scene(i, 3, usize::from(i % 3 == 0), usize::from(i % 5 == 0))).collect();
        let f1 = f1_of(a.iter().copied());
        let ci = f1_ci95(&a);
        assert!(ci[0] < f1 && f1 < ci[1], "{ci:?} around {f1}");
        assert_eq!(f1_ci95(&a), ci, "deterministic");
        assert_eq!(paired_f1_difference(&a, &a), Some((0.0, [0.0, 0.0])));
        // One more miss in every scene: a difference whose whole interval is below zero.
        let b: Vec<_> = a.iter().map(|c| SceneCounts { fn_: c.fn_ + 1, ..*c }).collect();
        let (d, ci) = paired_f1_difference(&b, &a).expect("same scenes");
        assert!(d < 0.0 && ci[1] < 0.0, "{d} {ci:?}");
        // Other scenes are not paired.
        let c: Vec<_> = a.iter().map(|s| SceneCounts { seed: s.seed + 1, ..*s }).collect();
        assert_eq!(paired_f1_difference(&c, &a), None);
    }
}
