//! Shards of a training-set run: `--shard I/N` takes the global scene indices `i` with `i % N == I`, so N
//! independent workers (a Slurm array, a Kubernetes Indexed Job) build disjoint parts of one set with no
//! coordination.
//!
//! Without `--shard`, the shard comes from the environment, first match wins:
//! - Kubernetes Indexed Job: `JOB_COMPLETION_INDEX` (the index) with `LYCHEE_SIM_SHARD_COUNT` (the count:
//!   Kubernetes exports the index but not the completion count, so the Job sets it, see `deploy/`);
//! - Slurm array: `SLURM_ARRAY_TASK_ID` with `SLURM_ARRAY_TASK_COUNT`, or, where that is missing,
//!   `SLURM_ARRAY_TASK_MIN` / `SLURM_ARRAY_TASK_MAX` (index = id − min, count = max − min + 1; the array must
//!   be contiguous, `--array=0-(N-1)` or any `A-B` without a step).
//!
//! Neither: the whole set (`0/1`).

use serde::{Deserialize, Serialize};

/// One shard of `count` (`index < count`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard's index, `0..count`.
    pub index: u64,
    /// Number of shards, at least 1.
    pub count: u64,
}

/// Why a shard could not be named.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ShardError {
    /// `--shard` (or an environment variable) is not `I/N` with `0 ≤ I < N`.
    #[error("bad shard `{value}` from {source_name}: {reason}")]
    Invalid {
        /// The offending text.
        value: String,
        /// Where it came from (`--shard`, an environment variable).
        source_name: String,
        /// What is wrong.
        reason: String,
    },
}

impl Shard {
    /// The whole set as one shard.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` (`0 ≤ I < N`).
    pub fn parse(text: &str) -> Result<Self, ShardError> {
        let bad = |reason: &str| ShardError::Invalid {
            value: text.to_string(),
            source_name: "--shard".into(),
            reason: reason.to_string(),
        };
        let (i, n) = text.split_once('/').ok_or_else(|| bad("expected I/N, e.g. 0/4"))?;
        let index: u64 = i.trim().parse().map_err(|_| bad("I is not a non-negative integer"))?;
        let count: u64 = n.trim().parse().map_err(|_| bad("N is not a positive integer"))?;
        Self::new(index, count).map_err(|_| bad("needs 0 <= I < N"))
    }

    /// A checked shard.
    pub fn new(index: u64, count: u64) -> Result<Self, ShardError> {
        if count == 0 || index >= count {
            return Err(ShardError::Invalid {
                value: format!("{index}/{count}"),
                source_name: "arguments".into(),
                reason: "needs 0 <= I < N".into(),
            });
        }
        Ok(Self { index, count })
    }

    /// The shard named by the environment (see the module docs), `None` when no variable names one.
    pub fn from_env() -> Result<Option<Self>, ShardError> {
        Self::from_vars(|k| std::env::var(k).ok().filter(|v| !v.trim().is_empty()))
    }

    /// [`Shard::from_env`] over any variable lookup (for tests).
    pub fn from_vars(var: impl Fn(&str) -> Option<String>) -> Result<Option<Self>, ShardError> {
        let num = |name: &str| -> Result<Option<u64>, ShardError> {
            var(name)
                .map(|v| {
                    v.trim().parse::<u64>().map_err(|_| ShardError::Invalid {
                        value: v.clone(),
                        source_name: name.to_string(),
                        reason: "not a non-negative integer".into(),
                    })
                })
                .transpose()
        };
        let checked = |index: u64, count: u64, from: &str| {
            Self::new(index, count).map_err(|_| ShardError::Invalid {
                value: format!("{index}/{count}"),
                source_name: from.to_string(),
                reason: "needs 0 <= index < count".into(),
            })
        };
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let count = num("LYCHEE_SIM_SHARD_COUNT")?.ok_or_else(|| ShardError::Invalid {
                value: index.to_string(),
                source_name: "JOB_COMPLETION_INDEX".into(),
                reason: "set LYCHEE_SIM_SHARD_COUNT to the Job's completions (Kubernetes does not export it)".into(),
            })?;
            return checked(index, count, "JOB_COMPLETION_INDEX/LYCHEE_SIM_SHARD_COUNT").map(Some);
        }
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            if let Some(count) = num("SLURM_ARRAY_TASK_COUNT")? {
                let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
                return checked(id.saturating_sub(min), count, "SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT").map(Some);
            }
            let (min, max) = match (num("SLURM_ARRAY_TASK_MIN")?, num("SLURM_ARRAY_TASK_MAX")?) {
                (Some(min), Some(max)) if max >= min && id >= min => (min, max),
                _ => {
                    return Err(ShardError::Invalid {
                        value: id.to_string(),
                        source_name: "SLURM_ARRAY_TASK_ID".into(),
                        reason: "needs SLURM_ARRAY_TASK_COUNT or SLURM_ARRAY_TASK_MIN/MAX around it".into(),
                    })
                }
            };
            return checked(id - min, max - min + 1, "SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_MIN/MAX").map(Some);
        }
        Ok(None)
    }

    /// Whether global scene `index` belongs to this shard.
    pub fn contains(&self, index: u64) -> bool {
        index % self.count == self.index
    }

    /// The global scene indices of this shard among `0..total`, ascending.
    pub fn indices(&self, total: u64) -> Vec<u64> {
        (self.index..total).step_by(self.count as usize).collect()
    }

    /// `I/N`.
    pub fn label(&self) -> String {
        format!("{}/{}", self.index, self.count)
    }

    /// File-name form, `shard-I-of-N`.
    pub fn file_stem(&self) -> String {
        format!("shard-{}-of-{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn vars(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn parses_and_rejects_shard_strings() {
        assert_eq!(Shard::parse("1/4"), Ok(Shard { index: 1, count: 4 }));
        for bad in ["4/4", "1", "a/2", "0/0", "-1/3", "1/2/3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn shards_partition_the_indices() {
        let all: Vec<u64> = (0..3).flat_map(|i| Shard { index: i, count: 3 }.indices(10)).collect();
        let mut sorted = all.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
        assert_eq!(Shard { index: 2, count: 3 }.indices(10), vec![2, 5, 8]);
    }

    #[test]
    fn environment_names_the_shard() {
        assert_eq!(Shard::from_vars(vars(&[])), Ok(None));
        let k8s = vars(&[("JOB_COMPLETION_INDEX", "2"), ("LYCHEE_SIM_SHARD_COUNT", "5")]);
        assert_eq!(Shard::from_vars(k8s), Ok(Some(Shard { index: 2, count: 5 })));
        assert!(Shard::from_vars(vars(&[("JOB_COMPLETION_INDEX", "2")])).is_err());
        let slurm = vars(&[("SLURM_ARRAY_TASK_ID", "3"), ("SLURM_ARRAY_TASK_COUNT", "4")]);
        assert_eq!(Shard::from_vars(slurm), Ok(Some(Shard { index: 3, count: 4 })));
        let slurm =
            vars(&[("SLURM_ARRAY_TASK_ID", "11"), ("SLURM_ARRAY_TASK_MIN", "10"), ("SLURM_ARRAY_TASK_MAX", "13")]);
        assert_eq!(Shard::from_vars(slurm), Ok(Some(Shard { index: 1, count: 4 })));
        assert!(Shard::from_vars(vars(&[("SLURM_ARRAY_TASK_ID", "1")])).is_err());
        assert!(Shard::from_vars(vars(&[("SLURM_ARRAY_TASK_ID", "4"), ("SLURM_ARRAY_TASK_COUNT", "4")])).is_err());
    }
}
