//! Choosing the inlier threshold `c` on the training run (docs/design.md §4.2).

use crate::PoseError;
use crate::essential::rotation_error_rad;
use crate::ransac::{RansacConfig, estimate_planar_pose, pair_rng};
use dataset::{BearingPair, PairId, RelativePose};
use rayon::prelude::*;
use std::f64::consts::PI;

/// One training pair: its correspondences and ground-truth pose.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingPair {
    /// The pair (keys its RNG).
    pub pair: PairId,
    /// The correspondences of the pair.
    pub correspondences: Vec<BearingPair>,
    /// The ground-truth relative pose.
    pub truth: RelativePose,
}

/// What one candidate `c` gives on the training pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct ThresholdRow {
    /// The candidate threshold, radians.
    pub threshold_rad: f64,
    /// Median over pairs of `|wrap(θ̂ − θ)|`, radians; a pair without model
    /// counts as π (the worst possible error).
    pub median_rotation_error_rad: f64,
    /// Mean of the same errors, radians.
    pub mean_rotation_error_rad: f64,
    /// Total inliers over total correspondences, in [0, 1].
    pub inlier_ratio: f64,
    /// Pairs for which no model was found.
    pub no_model: usize,
}

/// The sweep: one row per candidate, in the given order, and the chosen one.
#[derive(Clone, Debug, PartialEq)]
pub struct ThresholdSweep {
    /// One row per candidate.
    pub rows: Vec<ThresholdRow>,
    /// Index into `rows` of the chosen threshold ([`pick_threshold`]).
    pub chosen: usize,
}

impl ThresholdSweep {
    /// The chosen threshold, radians.
    pub fn chosen_threshold_rad(&self) -> f64 {
        self.rows[self.chosen].threshold_rad
    }
}

/// The rule to pick `c`: the smallest median rotation error; among equal
/// medians the smaller mean error; then the smaller `c` (a tighter
/// threshold separates pairs better when it estimates poses equally well).
/// `None` for no rows.
pub fn pick_threshold(rows: &[ThresholdRow]) -> Option<usize> {
    (0..rows.len()).min_by(|&a, &b| {
        let (ra, rb) = (&rows[a], &rows[b]);
        ra.median_rotation_error_rad
            .total_cmp(&rb.median_rotation_error_rad)
            .then(
                ra.mean_rotation_error_rad
                    .total_cmp(&rb.mean_rotation_error_rad),
            )
            .then(ra.threshold_rad.total_cmp(&rb.threshold_rad))
    })
}

/// Runs the RANSAC estimator on every training pair for every candidate
/// threshold (the rest of `base` unchanged; each pair's RNG from
/// `(run_seed, pair)`, so the result does not depend on the thread count)
/// and picks one by [`pick_threshold`].
///
/// Errors on no training pairs, no candidates, or a candidate (or `base`)
/// that does not validate.
pub fn sweep_threshold(
    training: &[TrainingPair],
    candidates_rad: &[f64],
    base: &RansacConfig,
    run_seed: u64,
) -> Result<ThresholdSweep, PoseError> {
    if training.is_empty() {
        return Err(PoseError::EmptyInput {
            what: "training pairs",
        });
    }
    if candidates_rad.is_empty() {
        return Err(PoseError::EmptyInput {
            what: "candidate thresholds",
        });
    }
    let mut rows = Vec::with_capacity(candidates_rad.len());
    for &threshold_rad in candidates_rad {
        let config = RansacConfig {
            threshold_rad,
            ..base.clone()
        };
        config.validate()?;
        let outcomes: Vec<(f64, usize, usize, bool)> = training
            .par_iter()
            .map(|t| {
                let mut rng = pair_rng(run_seed, t.pair);
                let estimate = estimate_planar_pose(&t.correspondences, &config, &mut rng);
                let error = estimate
                    .fit
                    .map_or(PI, |fit| rotation_error_rad(&fit.pose, &t.truth));
                (error, estimate.inliers, estimate.n, estimate.fit.is_none())
            })
            .collect();
        let mut errors: Vec<f64> = outcomes.iter().map(|o| o.0).collect();
        let inliers: usize = outcomes.iter().map(|o| o.1).sum();
        let total: usize = outcomes.iter().map(|o| o.2).sum();
        rows.push(ThresholdRow {
            threshold_rad,
            median_rotation_error_rad: median(&mut errors),
            mean_rotation_error_rad: errors.iter().sum::<f64>() / errors.len() as f64,
            inlier_ratio: if total > 0 {
                inliers as f64 / total as f64
            } else {
                0.0
            },
            no_model: outcomes.iter().filter(|o| o.3).count(),
        });
    }
    let chosen = pick_threshold(&rows).expect("at least one candidate");
    Ok(ThresholdSweep { rows, chosen })
}

/// The median of a non-empty slice (mean of the two middle values for an
/// even length); sorts the slice.
pub(crate) fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(threshold_rad: f64, median: f64, mean: f64) -> ThresholdRow {
        ThresholdRow {
            threshold_rad,
            median_rotation_error_rad: median,
            mean_rotation_error_rad: mean,
            inlier_ratio: 0.5,
            no_model: 0,
        }
    }

    #[test]
    fn pick_rule_by_hand() {
        assert_eq!(pick_threshold(&[]), None);
        let rows = [
            row(0.01, 0.2, 0.3),
            row(0.02, 0.1, 0.4),
            row(0.03, 0.15, 0.1),
        ];
        assert_eq!(pick_threshold(&rows), Some(1));
        // Equal medians: the smaller mean wins.
        let rows = [row(0.01, 0.1, 0.3), row(0.02, 0.1, 0.2)];
        assert_eq!(pick_threshold(&rows), Some(1));
        // Equal medians and means: the smaller c wins, whatever the order.
        let rows = [
            row(0.03, 0.1, 0.2),
            row(0.01, 0.1, 0.2),
            row(0.02, 0.1, 0.2),
        ];
        assert_eq!(pick_threshold(&rows), Some(1));
    }

    #[test]
    fn sweep_rejects_empty_and_invalid_input() {
        use dataset::{Bearing, ImageId};
        let b = Bearing::from_angles(0.0, 0.2);
        let training = [TrainingPair {
            pair: PairId::new(ImageId(0), ImageId(1)).expect("distinct"),
            correspondences: vec![BearingPair { in_i: b, in_j: b }; 3],
            truth: RelativePose::new(0.0, 0.0),
        }];
        let base = RansacConfig::default();
        assert!(matches!(
            sweep_threshold(&[], &[0.01], &base, 1),
            Err(PoseError::EmptyInput { .. })
        ));
        assert!(matches!(
            sweep_threshold(&training, &[], &base, 1),
            Err(PoseError::EmptyInput { .. })
        ));
        assert!(matches!(
            sweep_threshold(&training, &[0.01, -1.0], &base, 1),
            Err(PoseError::InvalidConfig {
                field: "threshold_rad",
                ..
            })
        ));
        // Three identical correspondences: no model, counted, error π.
        let sweep = sweep_threshold(&training, &[0.01], &base, 1).expect("valid input");
        assert_eq!(sweep.rows[0].no_model, 1);
        assert_eq!(sweep.rows[0].median_rotation_error_rad, PI);
        assert_eq!(sweep.chosen_threshold_rad(), 0.01);
    }

    #[test]
    fn median_by_hand() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
