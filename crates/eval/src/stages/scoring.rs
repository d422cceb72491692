//! The scoring stage: every measure on its pairs (the evaluation pairs, or
//! a sequence measure's own), parallel, deterministic and cached per
//! measure, with the time per pair of Table 4.3.

use std::time::Instant;

use anyhow::{Result, bail};
use dataset::{Dataset, PairId};
use rayon::prelude::*;

use crate::cache::{Cache, CacheKey, get_or_compute};
use crate::config::MeasureKind;
use crate::measures::{
    Measure, PairInput, PairMeasure, PairScore, PriorChoice, Scorer, SequenceInputs,
};
use crate::progress;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::matching_stage::{MatchedPairs, PairSets, matches_of};
use crate::stages::{PerPairTiming, Provenance, StageLog, TIMED_PAIRS};

/// Format version of the cached scores.
const SCORES_VERSION: u32 = 1;

/// Which pairs a measure's scores are of.
#[derive(Clone, Debug, PartialEq)]
pub enum ScoredPairs {
    /// The sampled evaluation pairs, in their order.
    Evaluation,
    /// A sequence measure's own pairs, canonical order.
    Own(Vec<PairId>),
}

/// Every pair's scores under one measure: what the evaluation reads.
pub struct MeasureScores {
    /// The measure's label.
    pub label: String,
    /// Whether it estimates θ.
    pub estimates_pose: bool,
    /// Whether its similarity is a probability.
    pub similarity_is_probability: bool,
    /// The prior of a same-place probability.
    pub prior: Option<PriorChoice>,
    /// The pairs scored.
    pub pairs: ScoredPairs,
    /// One score per pair, in the order of `pairs`.
    pub scores: Vec<PairScore>,
    /// The same measure's scores under further seeds, for a measure whose
    /// poses depend on one (RANSAC, `[ransac] pose_seeds`).
    pub reseeded: Vec<Vec<PairScore>>,
    /// Time per pair (per query image for a sequence measure).
    pub timing: PerPairTiming,
}

/// What the scoring stage reads.
pub struct ScoringInputs<'a> {
    /// The evaluation pairs' matches.
    pub evaluation: &'a MatchedPairs,
    /// What a sequence measure reads (the features are every measure's).
    pub sequence: SequenceInputs<'a>,
    /// Seeds a seeded measure's poses are estimated with.
    pub pose_seeds: usize,
}

impl<'a> ScoringInputs<'a> {
    /// The inputs of the measures of a run: the evaluation pairs' matches,
    /// FAB-MAP's sequence and the seeds of `sets`' protocol.
    pub fn new(
        evaluation: &'a MatchedPairs,
        sets: &'a PairSets,
        dataset: &'a Dataset,
        features: &'a ImageFeatures,
        cache: &'a Cache,
    ) -> Self {
        Self {
            evaluation,
            sequence: SequenceInputs {
                dataset,
                sequence: &sets.fabmap_sequence,
                features,
                cache,
            },
            pose_seeds: sets.protocol.ransac_pose_seeds,
        }
    }
}

/// The scores of the measure of `kind` among a run's, if it ran.
pub fn of_kind(scores: &[MeasureScores], kind: MeasureKind) -> Option<&[PairScore]> {
    let label = kind.label();
    (scores.iter())
        .find(|s| s.label == label)
        .map(|s| s.scores.as_slice())
}

/// Scores every pair of `measure` (or loads the scores) and times it.
pub fn score(
    measure: &Measure,
    inputs: &ScoringInputs<'_>,
    log: &mut StageLog,
) -> Result<MeasureScores> {
    let label = measure.label();
    match &measure.scorer {
        Scorer::Pairwise(pairwise) => {
            let (scores, prior) = score_pairs(&label, pairwise.as_ref(), inputs, log)?;
            let mut reseeded = Vec::new();
            for k in 1..inputs.pose_seeds as u64 {
                if let Some(other) = pairwise.reseeded(k) {
                    reseeded.push(score_pairs(&label, other.as_ref(), inputs, log)?.0);
                }
            }
            let times = time_measure(pairwise.as_ref(), inputs, TIMED_PAIRS)?;
            Ok(MeasureScores {
                timing: PerPairTiming::of(&label, &times),
                label,
                estimates_pose: pairwise.estimates_pose(),
                similarity_is_probability: pairwise.similarity_is_probability(),
                prior,
                pairs: ScoredPairs::Evaluation,
                scores,
                reseeded,
            })
        }
        Scorer::Sequence(sequence) => {
            let scored = sequence.score_sequence(&inputs.sequence, log)?;
            Ok(MeasureScores {
                timing: PerPairTiming::of(&format!("{label} query"), &scored.query_times_us),
                label,
                estimates_pose: false,
                similarity_is_probability: sequence.similarity_is_probability(),
                prior: None,
                pairs: ScoredPairs::Own(scored.pairs),
                scores: scored.scores,
                reseeded: Vec::new(),
            })
        }
    }
}

fn encode(scores: &[PairScore]) -> Vec<u8> {
    let mut out = Vec::with_capacity(scores.len() * 24);
    for s in scores {
        out.extend_from_slice(&s.rank_score.to_le_bytes());
        out.extend_from_slice(&s.similarity.to_le_bytes());
        // On disk only: NaN marks "no pose".
        out.extend_from_slice(&s.theta_rad.unwrap_or(f64::NAN).to_le_bytes());
    }
    out
}

fn decode(bytes: &[u8], expected: usize) -> Option<Vec<PairScore>> {
    if bytes.len() != expected * 24 {
        return None;
    }
    let f = |c: &[u8]| f64::from_le_bytes(c.try_into().expect("8 bytes"));
    Some(
        bytes
            .chunks_exact(24)
            .map(|c| {
                let theta = f(&c[16..24]);
                PairScore {
                    rank_score: f(&c[0..8]),
                    similarity: f(&c[8..16]),
                    theta_rad: (!theta.is_nan()).then_some(theta),
                }
            })
            .collect(),
    )
}

/// The cache key of a measure's scores on a store of matches: the
/// measure's own key and the store's (its label, its kind's, is for
/// display only).
pub fn scores_key(measure: &dyn PairMeasure, store_key: &CacheKey) -> CacheKey {
    CacheKey::new("scores", SCORES_VERSION, &(), &[&measure.key(), store_key])
}

/// Scores every evaluation pair under a pairwise measure, or loads the
/// scores; then adjusts them together ([`PairMeasure::adjust`]).
fn score_pairs(
    label: &str,
    measure: &dyn PairMeasure,
    inputs: &ScoringInputs<'_>,
    log: &mut StageLog,
) -> Result<(Vec<PairScore>, Option<PriorChoice>)> {
    let started = log.start();
    let MatchedPairs { store, key } = inputs.evaluation;
    let features = inputs.sequence.features;
    let path = inputs
        .sequence
        .cache
        .entry_dir("scores", &scores_key(measure, key))?
        .join("scores.bin");
    let n = store.pairs().len();
    let decode = |bytes: &[u8]| decode(bytes, n).ok_or_else(|| format!("not {n} pairs' scores"));
    let cached = get_or_compute(&path, &format!("{label} scores"), decode, || {
        let bar = progress::bar(label, n as u64, "pairs");
        let scores = (0..n)
            .into_par_iter()
            .map(|k| -> Result<PairScore> {
                let matches = matches_of(store, k)?;
                let input = PairInput {
                    pair: store.pairs()[k],
                    matches: &matches,
                    features,
                };
                let score = measure.score(&input);
                bar.inc(1);
                Ok(score)
            })
            .collect::<Result<Vec<_>>>()?;
        bar.finish_and_clear();
        if let Some(k) = scores.iter().position(|s| s.rank_score.is_nan()) {
            bail!("{label}: pair {k} got a NaN score");
        }
        let bytes = encode(&scores);
        Ok((scores, bytes))
    })?;
    log.finish(label, started, Provenance::from_cache(cached.from_cache));
    let mut scores = cached.value;
    let prior = measure.adjust(&mut scores);
    Ok((scores, prior))
}

/// Times `measure` single-threaded on up to `limit` pairs spread over the
/// evaluation pairs (Table 4.3: time per pair given the correspondences);
/// microseconds.
fn time_measure(
    measure: &dyn PairMeasure,
    inputs: &ScoringInputs<'_>,
    limit: usize,
) -> Result<Vec<f64>> {
    let store = &inputs.evaluation.store;
    let n = store.pairs().len();
    let step = (n / limit.max(1)).max(1);
    let mut times = Vec::new();
    for k in (0..n).step_by(step).take(limit) {
        let matches = matches_of(store, k)?;
        let input = PairInput {
            pair: store.pairs()[k],
            matches: &matches,
            features: inputs.sequence.features,
        };
        let started = Instant::now();
        let score = measure.score(&input);
        times.push(started.elapsed().as_secs_f64() * 1e6);
        std::hint::black_box(score);
    }
    Ok(times)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A measure whose key is given.
    struct Keyed(u32);

    impl PairMeasure for Keyed {
        fn estimates_pose(&self) -> bool {
            false
        }
        fn key(&self) -> CacheKey {
            CacheKey::new("keyed", 1, &self.0, &[])
        }
        fn score(&self, _input: &PairInput<'_>) -> PairScore {
            PairScore {
                rank_score: 0.0,
                similarity: 0.0,
                theta_rad: None,
            }
        }
    }

    /// The label is not an input of the key at all (a measure has none;
    /// its kind names it), so a renamed measure keeps its scores.
    #[test]
    fn the_scores_key_follows_the_measure_and_the_matches() {
        let store = CacheKey::of_bytes(b"store");
        let key = |m: &Keyed| scores_key(m, &store).as_str().to_string();
        assert_eq!(key(&Keyed(1)), key(&Keyed(1)));
        assert_ne!(key(&Keyed(1)), key(&Keyed(2)));
        assert_ne!(
            key(&Keyed(1)),
            scores_key(&Keyed(1), &CacheKey::of_bytes(b"other")).as_str()
        );
    }
}
