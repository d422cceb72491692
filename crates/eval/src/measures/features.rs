//! Eq. 4.1: `S_F = n_ij / (½ (F_i + F_j))`, the matches over the mean
//! feature count.

use super::{PairInput, PairMeasure, PairScore};
use crate::cache::CacheKey;

/// The Features measure; it has no settings and learns nothing.
pub struct FeaturesMeasure;

impl PairMeasure for FeaturesMeasure {
    fn estimates_pose(&self) -> bool {
        false
    }
    fn key(&self) -> CacheKey {
        CacheKey::new("measure-features", 1, &(), &[])
    }
    fn score(&self, input: &PairInput<'_>) -> PairScore {
        let (f_i, f_j) = input.feature_counts();
        let s = pose::features_similarity(input.matches.len(), f_i, f_j);
        PairScore {
            rank_score: s,
            similarity: s,
            theta_rad: None,
        }
    }
}
