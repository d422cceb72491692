//! The four similarity measures of the chapter behind one abstraction.
//!
//! A configured [`MeasureKind`] becomes a [`Measure`] in one place,
//! [`build`], which trains what the measure learns from the training run.
//! A measure scores either each evaluation pair from its correspondences
//! ([`PairMeasure`]: Features, RANSAC, the LUT posteriors) or a sequence of
//! images over its own pairs ([`SequenceMeasure`]: FAB-MAP); the scoring
//! stage turns both into the same
//! [`MeasureScores`](crate::stages::scoring::MeasureScores), which the evaluation
//! and the report treat alike. The label of a measure is its kind's
//! ([`MeasureKind::label`]).
//!
//! A new measure is one file here and one arm of [`MeasureKind`] and of
//! [`build`].

pub mod fabmap;
pub mod features;
pub mod lut;
pub mod ransac;

use anyhow::Result;
use correspondences::Match;
use dataset::{BearingPair, Dataset, ImageId, PairId};

use crate::cache::{Cache, CacheKey};
use crate::config::{EvalConfig, MeasureKind};
use crate::stages::StageLog;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::training_stage::{self, HeatMap, SweepResult, TrainingData};

/// What a measure says about one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairScore {
    /// The value pairs are ranked by (for the LUT the log-odds λ, which
    /// orders as `S_L` does without saturating).
    pub rank_score: f64,
    /// The chapter's similarity (`S_F`, `S_R`, `S_L`, FAB-MAP's
    /// `p(L_j | Z_i)`).
    pub similarity: f64,
    /// The estimated rotation θ, for measures that estimate poses; `None`
    /// when the pair gave no model.
    pub theta_rad: Option<f64>,
}

/// The correspondences of one pair and what the measures need of its images.
pub struct PairInput<'a> {
    /// The pair.
    pub pair: PairId,
    /// Its matches (keypoint indices in `pair.lo()` and `pair.hi()`).
    pub matches: &'a [Match],
    /// The features of every image.
    pub features: &'a ImageFeatures,
}

impl PairInput<'_> {
    /// `F_i` and `F_j`.
    pub fn feature_counts(&self) -> (usize, usize) {
        (
            self.features.per_image[self.pair.lo().index()].len(),
            self.features.per_image[self.pair.hi().index()].len(),
        )
    }

    /// The matches as bearing pairs, into a reused buffer.
    pub fn bearing_pairs_into(&self, out: &mut Vec<BearingPair>) {
        let (bi, bj) = (
            &self.features.bearings[self.pair.lo().index()],
            &self.features.bearings[self.pair.hi().index()],
        );
        out.clear();
        out.extend(self.matches.iter().map(|m| BearingPair {
            in_i: bi[m.i as usize],
            in_j: bj[m.j as usize],
        }));
    }
}

/// A measure that scores one pair from its correspondences.
pub trait PairMeasure: Sync {
    /// Whether the measure estimates θ (for the pose-success evaluation).
    fn estimates_pose(&self) -> bool;
    /// Whether the similarity is a probability, whose calibration the
    /// report measures (the LUT posteriors; not `S_F` or `S_R`).
    fn similarity_is_probability(&self) -> bool {
        false
    }
    /// A key over everything the measure's scores depend on besides the
    /// correspondences (its configuration, a trained table).
    fn key(&self) -> CacheKey;
    /// Adjusts the scores of all pairs together, after each was scored
    /// alone (the same-place probability's prior); what it chose, if
    /// anything.
    fn adjust(&self, _scores: &mut [PairScore]) -> Option<PriorChoice> {
        None
    }
    /// The same measure under the run's seed plus `k`, for a measure whose
    /// poses depend on a seed (RANSAC): the pose table shows their spread.
    fn reseeded(&self, _k: u64) -> Option<Box<dyn PairMeasure>> {
        None
    }
    /// Scores one pair.
    fn score(&self, input: &PairInput<'_>) -> PairScore;
}

/// What a sequence measure scored: its own pairs and the time per query.
pub struct SequenceScores {
    /// Every pair of the sequence, canonical order.
    pub pairs: Vec<PairId>,
    /// Each pair's score.
    pub scores: Vec<PairScore>,
    /// Time per query image, microseconds.
    pub query_times_us: Vec<f64>,
}

/// What a sequence measure reads.
pub struct SequenceInputs<'a> {
    /// The dataset (its training runs are learned from).
    pub dataset: &'a Dataset,
    /// The images in the order they are visited.
    pub sequence: &'a [ImageId],
    /// Every image's features.
    pub features: &'a ImageFeatures,
    /// Where results are cached.
    pub cache: &'a Cache,
}

/// A measure that visits a sequence of images in order and scores every
/// pair of it (FAB-MAP: each image against the places before it).
pub trait SequenceMeasure: Sync {
    /// Whether the similarity is a probability (see
    /// [`PairMeasure::similarity_is_probability`]).
    fn similarity_is_probability(&self) -> bool;
    /// Scores the sequence (or loads its scores).
    fn score_sequence(
        &self,
        inputs: &SequenceInputs<'_>,
        log: &mut StageLog,
    ) -> Result<SequenceScores>;
}

/// How a measure scores.
pub enum Scorer {
    /// Each evaluation pair from its correspondences.
    Pairwise(Box<dyn PairMeasure>),
    /// A sequence of images over its own pairs.
    Sequence(Box<dyn SequenceMeasure>),
}

/// A configured measure with what it learned.
pub struct Measure {
    /// What the configuration asked for.
    pub kind: MeasureKind,
    /// How it scores.
    pub scorer: Scorer,
}

impl Measure {
    /// The name in tables and figures.
    pub fn label(&self) -> String {
        self.kind.label()
    }
}

/// The prior of a same-place probability: the training run's, and the
/// one its probabilities use.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PriorChoice {
    /// P(same place) of the training run's pairs.
    pub training: f64,
    /// P(same place) the probabilities use (the training run's, or fitted
    /// to the evaluated pairs).
    pub used: f64,
}

/// What training chose that the report shows besides the scores.
#[derive(Default)]
pub struct Learned {
    /// The RANSAC threshold sweep, if RANSAC ran with candidates.
    pub ransac_sweep: Option<SweepResult>,
    /// The RANSAC measure as trained (the report draws its inliers).
    pub ransac: Option<ransac::RansacMeasure>,
    /// Each LUT table trained (one per N), with its file in the cache.
    pub lut_tables: Vec<(::lut::LutTable, String)>,
    /// The first table's log-likelihood on one training pair.
    pub heat_map: Option<HeatMap>,
}

/// Builds the measure of `kind`: trains (or loads) what it learns from the
/// training run, and records in `learned` what the report shows of it.
pub fn build(
    kind: MeasureKind,
    config: &EvalConfig,
    training: &TrainingData<'_>,
    learned: &mut Learned,
    log: &mut StageLog,
) -> Result<Measure> {
    let scorer = match kind {
        MeasureKind::Features => Scorer::Pairwise(Box::new(features::FeaturesMeasure)),
        MeasureKind::Ransac => {
            let sweep = training_stage::choose_threshold(
                &config.ransac,
                training.dataset.camera.pixel_angle_rad(),
                config.seed,
                training,
                log,
            )?;
            let mut estimator = config.ransac.estimator.clone();
            if let Some(sweep) = &sweep {
                estimator.threshold_rad = sweep.chosen_rad;
            }
            let measure = ransac::RansacMeasure {
                config: estimator,
                seed: config.seed,
            };
            learned.ransac_sweep = sweep;
            learned.ransac = Some(measure.clone());
            Scorer::Pairwise(Box::new(measure))
        }
        MeasureKind::Lut { bins, posterior } => {
            let measure = training_stage::lut_measure(config, bins, posterior, training, log)?;
            if learned.lut_tables.iter().all(|(t, _)| t.n_bins() != bins) {
                let file = training_stage::lut_table_file(&measure.table_key);
                eprintln!(
                    "LUT{bins} table (for `eval pose --lut`): {}",
                    training.cache.root().join(&file).display()
                );
                if learned.lut_tables.is_empty() {
                    learned.heat_map = training_stage::heat_map(training, &measure.table)?;
                }
                learned.lut_tables.push((measure.table.clone(), file));
            }
            Scorer::Pairwise(Box::new(measure))
        }
        MeasureKind::Fabmap => Scorer::Sequence(Box::new(fabmap::FabmapMeasure {
            config: config.fabmap.clone(),
            protocol: config.fabmap_protocol.clone(),
        })),
    };
    Ok(Measure { kind, scorer })
}
