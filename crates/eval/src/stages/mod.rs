//! The pipeline's stages as the main job runs them, each with its caching
//! and progress reporting. The work itself is done by the stage crates.

pub mod dataset_stage;
pub mod fabmap_stage;
pub mod features_stage;
pub mod matching_stage;
pub mod realism;
pub mod scoring;
pub mod training_stage;

use std::time::Instant;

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
