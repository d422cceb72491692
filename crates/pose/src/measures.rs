//! The Features measure (Eq. 4.1) and the RANSAC measure (Eq. 4.2).

use crate::ransac::{RansacConfig, estimate_planar_pose};
use dataset::{BearingPair, RelativePose};
use rand::Rng;

/// Eq. 4.1: `S_F = n_ij / (½ (F_i + F_j))`, the number of matches over the
/// mean number of features of the two images. 0 when both images have no
/// features (then there can be no matches either).
pub fn features_similarity(n_matches: usize, f_i: usize, f_j: usize) -> f64 {
    normalised_count(n_matches, f_i, f_j)
}

/// `count / (½ (f_i + f_j))`, 0 for `f_i + f_j = 0`.
fn normalised_count(count: usize, f_i: usize, f_j: usize) -> f64 {
    let mean = 0.5 * (f_i as f64 + f_j as f64);
    if mean > 0.0 { count as f64 / mean } else { 0.0 }
}

/// The RANSAC measure of one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacScore {
    /// `S_R`, Eq. 4.2.
    pub similarity: f64,
    /// The estimated pose (its θ is used by the pose-success evaluation);
    /// `None` when no model was found ("no model", to be counted).
    pub pose: Option<RelativePose>,
    /// Correspondences with Sampson distance `d < c` under the final model.
    pub inliers: usize,
    /// Number of correspondences `n_ij`.
    pub n: usize,
}

/// Eq. 4.2: `S_R = #inliers / (½ (F_i + F_j))`, the inliers of the planar
/// pose estimated by RANSAC + Cauchy IRLS ([`estimate_planar_pose`]).
///
/// The chapter writes the count as `Σ H(d_k − c)`, which literally counts
/// the *outliers*; we count inliers, `d_k < c`, which is what the text
/// means (docs/design.md §4.2). Fewer than three correspondences, or no model: `S_R = 0`
/// and no pose.
pub fn ransac_similarity(
    pairs: &[BearingPair],
    f_i: usize,
    f_j: usize,
    config: &RansacConfig,
    rng: &mut impl Rng,
) -> RansacScore {
    let estimate = estimate_planar_pose(pairs, config, rng);
    RansacScore {
        similarity: normalised_count(estimate.inliers, f_i, f_j),
        pose: estimate.fit.map(|fit| fit.pose),
        inliers: estimate.inliers,
        n: estimate.n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_pcg::Pcg64;

    #[test]
    fn features_similarity_by_hand() {
        assert_eq!(features_similarity(30, 100, 200), 0.2);
        assert_eq!(features_similarity(50, 50, 50), 1.0);
        assert_eq!(features_similarity(0, 0, 0), 0.0);
        assert_eq!(features_similarity(0, 10, 0), 0.0);
    }

    #[test]
    fn ransac_similarity_without_model_is_zero() {
        let b = dataset::Bearing::from_angles(0.0, 0.1);
        let pairs = [BearingPair { in_i: b, in_j: b }; 2];
        let mut rng = Pcg64::new(3, 4);
        let score = ransac_similarity(&pairs, 100, 100, &RansacConfig::default(), &mut rng);
        assert_eq!(score.similarity, 0.0);
        assert_eq!(score.pose, None);
        assert_eq!((score.inliers, score.n), (0, 2));
    }
}
