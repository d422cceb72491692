//! The pipeline's stages as the main job runs them, each with its caching
//! and progress reporting. The work itself is done by the stage crates.

pub mod dataset_stage;
pub mod evaluation;
pub mod features_stage;
pub mod ground_truth;
pub mod matching_stage;
pub mod realism;
pub mod scoring;
pub mod training_stage;

use std::time::Instant;

use serde::Serialize;

/// How a stage's output came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Provenance {
    /// Everything was computed in this run.
    Computed,
    /// Everything came from the cache.
    FromCache,
    /// Part came from the cache, `computed` items were computed.
    Partly {
        /// Items computed in this run.
        computed: u64,
        /// Items in all.
        total: u64,
    },
}

impl Provenance {
    /// The provenance of one output: from the cache or computed.
    pub fn from_cache(from_cache: bool) -> Self {
        if from_cache {
            Provenance::FromCache
        } else {
            Provenance::Computed
        }
    }

    /// The provenance of `total` items of which `computed` were computed now.
    pub fn of_counts(computed: u64, total: u64) -> Self {
        if computed == 0 {
            Provenance::FromCache
        } else if computed == total {
            Provenance::Computed
        } else {
            Provenance::Partly { computed, total }
        }
    }
}

/// One finished stage: its name, provenance and wall time.
#[derive(Clone, Debug)]
pub struct StageRecord {
    /// The stage's name.
    pub name: String,
    /// Computed, from cache, or partly.
    pub provenance: Provenance,
    /// Wall-clock time, seconds.
    pub seconds: f64,
}

/// The log of the stages of one run: prints a one-line summary per stage
/// and keeps the times for `timings.json`.
#[derive(Default)]
pub struct StageLog {
    /// The stages in the order they finished.
    pub records: Vec<StageRecord>,
}

impl StageLog {
    /// Starts timing a stage.
    pub fn start(&self) -> Instant {
        Instant::now()
    }

    /// Records and prints a finished stage.
    pub fn finish(&mut self, name: &str, started: Instant, provenance: Provenance) {
        let seconds = started.elapsed().as_secs_f64();
        let what = match provenance {
            Provenance::Computed => "computed".to_string(),
            Provenance::FromCache => "from cache".to_string(),
            Provenance::Partly { computed, total } => {
                format!("computed {computed} of {total}, rest from cache")
            }
        };
        eprintln!("{name:>14}: {what} ({seconds:.1} s)");
        self.records.push(StageRecord {
            name: name.to_string(),
            provenance,
            seconds,
        });
    }

    /// Whether every stage so far came from the cache.
    pub fn all_from_cache(&self) -> bool {
        self.records
            .iter()
            .all(|r| r.provenance == Provenance::FromCache)
    }
}

/// Pairs timed per measure, and for matching, for Table 4.3.
pub const TIMED_PAIRS: usize = 2000;

/// Time per pair of one measure (or of matching), measured in the run.
#[derive(Clone, Debug, Serialize)]
pub struct PerPairTiming {
    /// What was timed.
    pub label: String,
    /// Pairs timed.
    pub pairs: u64,
    /// Mean time per pair, microseconds.
    pub mean_us: f64,
    /// Median time per pair, microseconds.
    pub median_us: f64,
}

impl PerPairTiming {
    /// The mean and median of per-pair times in microseconds.
    pub fn of(label: &str, times_us: &[f64]) -> Self {
        let mut sorted = times_us.to_vec();
        sorted.sort_by(f64::total_cmp);
        let median = match sorted.len() {
            0 => 0.0,
            n if n % 2 == 1 => sorted[n / 2],
            n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
        };
        Self {
            label: label.to_string(),
            pairs: sorted.len() as u64,
            mean_us: sorted.iter().sum::<f64>() / sorted.len().max(1) as f64,
            median_us: median,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_median_by_hand() {
        let t = PerPairTiming::of("x", &[4.0, 1.0, 3.0, 2.0]);
        assert_eq!((t.pairs, t.mean_us, t.median_us), (4, 2.5, 2.5));
        let t = PerPairTiming::of("x", &[5.0, 1.0, 3.0]);
        assert_eq!(t.median_us, 3.0);
        assert_eq!(PerPairTiming::of("x", &[]).pairs, 0);
    }
}
