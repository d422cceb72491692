//! The LUT similarities (Eq. 4.5 and the posteriors beside it): a table
//! learned on the training run scores a pair's binned correspondences.

use anyhow::{Context, Result};
use rayon::prelude::*;

use super::{PairInput, PairMeasure, PairScore, PriorChoice};
use crate::cache::CacheKey;
use crate::config::{LutPosterior, SamePlacePrior};
use crate::stages::features_stage::ImageFeatures;

/// Every image's keypoints binned once (azimuth bin, elevation term), so
/// the per-pair work has no trigonometry but one `atan2` per correspondence.
pub fn bin_keypoints(
    binning: &lut::LutBinning,
    features: &ImageFeatures,
) -> Result<Vec<Vec<lut::KeypointBin>>> {
    features
        .bearings
        .par_iter()
        .map(|bearings| {
            bearings
                .iter()
                .map(|b| binning.keypoint(b))
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<Vec<_>, _>>()
        .context("binning keypoint bearings for the LUT")
}

/// A LUT measure: a trained table and the posterior its similarity is.
/// Every posterior is ranked by its log-odds, which orders as the posterior
/// does without saturating.
pub struct LutMeasure {
    /// The trained table.
    pub table: lut::LutTable,
    /// A key over the table's content.
    pub table_key: CacheKey,
    /// Each image's keypoints binned once (azimuth bin, elevation term).
    pub keypoint_bins: Vec<Vec<lut::KeypointBin>>,
    /// Which posterior is the similarity, with what it needs.
    pub similarity: LutSimilarity,
}

/// The posterior of a LUT measure ([`LutPosterior`]) with its settings.
pub enum LutSimilarity {
    /// Eq. 4.5, the best (θ, φ) bin.
    BestBin,
    /// The best rotation bin, φ summed out (`-rot`).
    BestRotation,
    /// The best rotation window `±half_width_rad` (`-win`).
    RotationWindow {
        /// δ, radians.
        half_width_rad: f64,
    },
    /// The same-place probability (`-same`).
    SamePlace {
        /// The trained model (boxed: it is much larger than the other
        /// variants).
        model: Box<lut::SamePlaceModel>,
        /// A key over its content.
        model_key: CacheKey,
        /// Where its prior comes from.
        prior: SamePlacePrior,
    },
}

impl LutSimilarity {
    /// The configuration's posterior.
    fn posterior(&self) -> LutPosterior {
        match self {
            LutSimilarity::BestBin => LutPosterior::BestBin,
            LutSimilarity::BestRotation => LutPosterior::BestRotation,
            LutSimilarity::RotationWindow { .. } => LutPosterior::RotationWindow,
            LutSimilarity::SamePlace { .. } => LutPosterior::SamePlace,
        }
    }
}

impl LutMeasure {
    /// The measure of a table, binning every image's keypoints once.
    pub fn new(
        table: lut::LutTable,
        table_key: CacheKey,
        similarity: LutSimilarity,
        features: &ImageFeatures,
    ) -> Result<Self> {
        let keypoint_bins = bin_keypoints(&table.binning(), features)?;
        Ok(Self {
            table,
            table_key,
            keypoint_bins,
            similarity,
        })
    }

    /// The binned correspondences of a pair, into a reused buffer.
    pub fn binned_into(&self, input: &PairInput<'_>, out: &mut Vec<lut::BinnedCorrespondence>) {
        let binning = self.table.binning();
        let (ki, kj) = (
            &self.keypoint_bins[input.pair.lo().index()],
            &self.keypoint_bins[input.pair.hi().index()],
        );
        out.clear();
        out.extend(
            input
                .matches
                .iter()
                .map(|m| binning.correspondence(&ki[m.i as usize], &kj[m.j as usize])),
        );
    }
}

impl PairMeasure for LutMeasure {
    fn estimates_pose(&self) -> bool {
        true
    }
    fn similarity_is_probability(&self) -> bool {
        true
    }
    fn key(&self) -> CacheKey {
        let posterior = self.similarity.posterior();
        match &self.similarity {
            LutSimilarity::BestBin | LutSimilarity::BestRotation => CacheKey::new(
                "measure-lut",
                lut::ALGORITHM_VERSION,
                &posterior,
                &[&self.table_key],
            ),
            LutSimilarity::RotationWindow { half_width_rad } => CacheKey::new(
                "measure-lut",
                lut::ALGORITHM_VERSION,
                &(posterior, half_width_rad),
                &[&self.table_key],
            ),
            LutSimilarity::SamePlace { model_key, .. } => CacheKey::new(
                "measure-lut",
                lut::ALGORITHM_VERSION,
                &posterior,
                &[&self.table_key, model_key],
            ),
        }
    }
    fn adjust(&self, scores: &mut [PairScore]) -> Option<PriorChoice> {
        let LutSimilarity::SamePlace { model, prior, .. } = &self.similarity else {
            return None;
        };
        let probability = |log_odds: f64| 1.0 / (1.0 + (-log_odds).exp());
        let training = model.log_prior_odds;
        let used = match prior {
            SamePlacePrior::Training => training,
            SamePlacePrior::Adapted => {
                let ratios: Vec<f64> = scores.iter().map(|s| s.rank_score - training).collect();
                let adapted = lut::adapt_prior(&ratios, training);
                for s in scores.iter_mut() {
                    s.rank_score += adapted - training;
                    s.similarity = probability(s.rank_score);
                }
                adapted
            }
        };
        Some(PriorChoice {
            training: probability(training),
            used: probability(used),
        })
    }
    fn score(&self, input: &PairInput<'_>) -> PairScore {
        thread_local! {
            static BUFFERS: std::cell::RefCell<(Vec<lut::BinnedCorrespondence>, lut::LutScratch)> =
                std::cell::RefCell::new((Vec::new(), lut::LutScratch::default()));
        }
        BUFFERS.with_borrow_mut(|(binned, scratch)| {
            self.binned_into(input, binned);
            match &self.similarity {
                LutSimilarity::BestBin => {
                    let score = self
                        .table
                        .score_into(binned, scratch)
                        .expect("bins made by the table's own binning are in range");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.similarity,
                        theta_rad: Some(score.pose.theta_rad),
                    }
                }
                LutSimilarity::BestRotation => {
                    let score = self
                        .table
                        .score_rotation_into(binned, scratch)
                        .expect("bins made by the table's own binning are in range");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.similarity,
                        theta_rad: Some(score.theta_rad),
                    }
                }
                LutSimilarity::RotationWindow { half_width_rad } => {
                    let score = self
                        .table
                        .score_window_into(binned, *half_width_rad, scratch)
                        .expect("the window was validated with the configuration");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.similarity,
                        theta_rad: Some(score.theta_rad),
                    }
                }
                LutSimilarity::SamePlace { model, .. } => {
                    let pose = self
                        .table
                        .score_into(binned, scratch)
                        .expect("bins made by the table's own binning are in range");
                    let (features_i, features_j) = input.feature_counts();
                    let score = model
                        .score(&pose, binned, features_i, features_j)
                        .expect("the model was trained for the table's binning");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.probability,
                        theta_rad: Some(pose.pose.theta_rad),
                    }
                }
            }
        })
    }
}
