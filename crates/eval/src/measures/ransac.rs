//! Eq. 4.2: the inliers of the planar pose that RANSAC and the M-estimator
//! find (the planar three-point algorithm), over the mean feature count.

use dataset::BearingPair;

use super::{PairInput, PairMeasure, PairScore};
use crate::cache::CacheKey;

/// Eq. 4.2: inliers of the planar pose from RANSAC + IRLS over the mean
/// feature count; the RNG of each pair derives from (seed, pair).
#[derive(Clone)]
pub struct RansacMeasure {
    /// The estimator's settings (threshold chosen on the training run).
    pub config: pose::RansacConfig,
    /// The run's seed.
    pub seed: u64,
}

impl PairMeasure for RansacMeasure {
    fn estimates_pose(&self) -> bool {
        true
    }
    fn key(&self) -> CacheKey {
        CacheKey::new(
            "measure-ransac",
            pose::ESTIMATOR_VERSION,
            &(&self.config, self.seed),
            &[],
        )
    }
    fn reseeded(&self, k: u64) -> Option<Box<dyn PairMeasure>> {
        Some(Box::new(Self {
            seed: self.seed.wrapping_add(k),
            ..self.clone()
        }))
    }
    fn score(&self, input: &PairInput<'_>) -> PairScore {
        thread_local! {
            static BUFFER: std::cell::RefCell<Vec<BearingPair>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        BUFFER.with_borrow_mut(|pairs| {
            input.bearing_pairs_into(pairs);
            let (f_i, f_j) = input.feature_counts();
            let mut rng = pose::pair_rng(self.seed, input.pair);
            let score = pose::ransac_similarity(pairs, f_i, f_j, &self.config, &mut rng);
            PairScore {
                rank_score: score.similarity,
                similarity: score.similarity,
                theta_rad: score.pose.map(|p| p.theta_rad),
            }
        })
    }
}
