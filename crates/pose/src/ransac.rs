//! Robust estimation of the planar pose (docs/design.md §4.2), in separate pieces:
//! [`sample_three`] (sampler), [`crate::solve_minimal`] (solver),
//! inlier counting with early exit (scorer), [`required_trials`]
//! (termination), [`refine_irls`] (refinement), glued by
//! [`estimate_planar_pose`].

use crate::PoseError;
use crate::blocked::Blocked;
use crate::essential::{PlanarEssential, Prepared, prepare};
use crate::solver::{inverse_iteration_step, solve_minimal_prepared};
use dataset::{BearingPair, PairId, RelativePose};
use rand::{Rng, RngExt};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, TAU};

/// Size of a minimal sample of the planar three-point algorithm.
pub const SAMPLE_SIZE: usize = 3;

/// Change of `e` (max-abs over entries) below which IRLS has converged.
const IRLS_TOLERANCE: f64 = 1e-7;

/// Configuration of the RANSAC measure (docs/design.md §4.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RansacConfig {
    /// Inlier threshold `c` on the Sampson distance, radians; also the
    /// Cauchy scale of the IRLS refinement. In (0, π/2]. Default
    /// `2 · 2π / 1024 ≈ 0.01227` (2 pixels of a 1024-pixel-wide panorama);
    /// choose it on the training run with [`crate::sweep_threshold`].
    pub threshold_rad: f64,
    /// Probability of drawing at least one all-inlier sample that stops the
    /// adaptive trial count, in (0, 1). Default 0.99.
    pub confidence: f64,
    /// Cap on the number of RANSAC trials (minimal samples), ≥ 1.
    /// Default 500.
    pub max_trials: usize,
    /// Number of Cauchy IRLS steps after RANSAC, on all correspondences;
    /// 0 disables refinement. At most 1000. Default 10.
    pub irls_iterations: usize,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            threshold_rad: 2.0 * TAU / 1024.0,
            confidence: 0.99,
            max_trials: 500,
            irls_iterations: 10,
        }
    }
}

/// The most RANSAC trials a pair may be given: a million trials cost about
/// a second per pair, already more than any inlier ratio above 2 % needs.
pub const MAX_TRIALS_LIMIT: usize = 1_000_000;

impl RansacConfig {
    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), PoseError> {
        let invalid = |field: &'static str, value: String, expected: &'static str| {
            Err(PoseError::InvalidConfig {
                field,
                value,
                expected,
            })
        };
        if !(self.threshold_rad > 0.0 && self.threshold_rad <= FRAC_PI_2) {
            return invalid(
                "threshold_rad",
                self.threshold_rad.to_string(),
                "a finite angle in (0, π/2] radians",
            );
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return invalid(
                "confidence",
                self.confidence.to_string(),
                "a probability in (0, 1)",
            );
        }
        if self.max_trials == 0 || self.max_trials > MAX_TRIALS_LIMIT {
            return invalid(
                "max_trials",
                self.max_trials.to_string(),
                "from 1 to 1 000 000",
            );
        }
        if self.irls_iterations > 1000 {
            return invalid(
                "irls_iterations",
                self.irls_iterations.to_string(),
                "at most 1000",
            );
        }
        Ok(())
    }
}

/// The adaptive trial count: the number of minimal samples needed to draw at
/// least one all-inlier sample with probability `confidence`, given the
/// inlier ratio `w` and the sample size `s`:
/// `N = ⌈ln(1 − confidence) / ln(1 − w^s)⌉`, clamped to `[1, cap]`.
///
/// `w ≤ 0` (or not a number) gives `cap`; `w ≥ 1` gives 1. `confidence` is
/// taken as given (validated in [`RansacConfig::validate`]).
pub fn required_trials(
    inlier_ratio: f64,
    sample_size: usize,
    confidence: f64,
    cap: usize,
) -> usize {
    let cap = cap.max(1);
    if inlier_ratio.is_nan() || inlier_ratio <= 0.0 {
        return cap;
    }
    let all_inlier = inlier_ratio.min(1.0).powi(sample_size as i32);
    if all_inlier >= 1.0 {
        return 1;
    }
    // ln_1p keeps precision when w^s is tiny.
    let trials = (1.0 - confidence).ln() / (-all_inlier).ln_1p();
    if trials.is_nan() || trials >= cap as f64 {
        return cap;
    }
    (trials.ceil() as usize).clamp(1, cap)
}

/// Draws three distinct indices in `0..n` (`n ≥ 3`) uniformly.
pub fn sample_three(n: usize, rng: &mut impl Rng) -> [usize; 3] {
    debug_assert!(n >= SAMPLE_SIZE);
    let a = rng.random_range(0..n);
    let mut b = rng.random_range(0..n - 1);
    if b >= a {
        b += 1;
    }
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    let mut c = rng.random_range(0..n - 2);
    if c >= lo {
        c += 1;
    }
    if c >= hi {
        c += 1;
    }
    [a, b, c]
}

/// The inlier mask `d < threshold_rad` of a model over all correspondences.
pub fn inlier_mask(
    model: &PlanarEssential,
    pairs: &[BearingPair],
    threshold_rad: f64,
) -> Vec<bool> {
    let threshold_sq = threshold_rad * threshold_rad;
    pairs
        .iter()
        .map(|p| model.is_inlier(&Prepared::new(p), threshold_sq))
        .collect()
}

/// Cauchy IRLS refinement on all correspondences: each step solves the
/// weighted least-squares problem (smallest eigenvector of the weighted
/// normal matrix, tracked by one inverse-iteration step from the previous
/// estimate) with weights
/// `w_k = 1 / (|g_k|² (1 + d_k² / c²)) = 1 / (|g_k|² + r_k² / c²)`
/// from the previous model, so that `w_k r_k²` is the Cauchy-weighted
/// squared Sampson distance (scale `c = scale_rad`). Stops after
/// `iterations` steps or when `e` no longer changes. `None` when a step has
/// no unique solution.
pub fn refine_irls(
    model: &PlanarEssential,
    pairs: &[BearingPair],
    scale_rad: f64,
    iterations: usize,
) -> Option<PlanarEssential> {
    refine_irls_blocked(model, &Blocked::new(&prepare(pairs)), scale_rad, iterations)
}

fn refine_irls_blocked(
    model: &PlanarEssential,
    pairs: &Blocked,
    scale_rad: f64,
    iterations: usize,
) -> Option<PlanarEssential> {
    let inv_scale_sq = 1.0 / (scale_rad * scale_rad);
    let mut current = *model;
    for _ in 0..iterations {
        let normal = pairs.irls_normal_matrix(&current, inv_scale_sq);
        let next = inverse_iteration_step(normal, &current)?;
        // The least-squares sign is arbitrary; keep the previous orientation.
        let next = if dot(&next, &current) < 0.0 {
            next.negated()
        } else {
            next
        };
        let change = max_abs_diff(&next, &current);
        current = next;
        if change < IRLS_TOLERANCE {
            break;
        }
    }
    Some(current)
}

fn dot(a: &PlanarEssential, b: &PlanarEssential) -> f64 {
    let (a, b) = (a.entries(), b.entries());
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn max_abs_diff(a: &PlanarEssential, b: &PlanarEssential) -> f64 {
    let (a, b) = (a.entries(), b.entries());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// A fitted planar model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarFit {
    /// The essential matrix, sign fixed by cheirality.
    pub essential: PlanarEssential,
    /// The pose read off `essential`.
    pub pose: RelativePose,
}

/// The outcome of [`estimate_planar_pose`] for one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseEstimate {
    /// The model; `None` ("no model") for fewer than three correspondences or
    /// when every sample was degenerate.
    pub fit: Option<PlanarFit>,
    /// Correspondences with `d < c` under the final model (0 without model).
    pub inliers: usize,
    /// Number of correspondences.
    pub n: usize,
    /// RANSAC trials run (degenerate samples included).
    pub trials: usize,
    /// Trials whose sample was degenerate.
    pub degenerate_samples: usize,
}

/// RANSAC with the planar three-point solver, adaptive termination and Cauchy
/// IRLS refinement (docs/design.md §4.2).
///
/// Trials draw three distinct correspondences from the caller's `rng`; a
/// model scores the number of correspondences with Sampson distance `d < c`
/// (the best so far sets the adaptive trial count, [`required_trials`], at
/// most `max_trials`). The best model is refined by [`refine_irls`] on all
/// correspondences; the refined model is kept unless it has fewer inliers
/// than the RANSAC model (a choice of ours: IRLS minimises a smooth cost,
/// not the count). The sign of E is then fixed by cheirality over the final
/// inliers and the inliers are recounted.
///
/// "No model" only for fewer than three correspondences or when every
/// sample was degenerate: the first valid model is kept even if no
/// correspondence is within `c` of it.
///
/// The config is not validated here (see [`RansacConfig::validate`]).
pub fn estimate_planar_pose(
    pairs: &[BearingPair],
    config: &RansacConfig,
    rng: &mut impl Rng,
) -> PoseEstimate {
    let n = pairs.len();
    let mut estimate = PoseEstimate {
        fit: None,
        inliers: 0,
        n,
        trials: 0,
        degenerate_samples: 0,
    };
    if n < SAMPLE_SIZE {
        return estimate;
    }
    let prepared = prepare(pairs);
    let blocked = Blocked::new(&prepared);
    let threshold_sq = config.threshold_rad * config.threshold_rad;

    let mut best: Option<(PlanarEssential, usize)> = None;
    let mut needed = config.max_trials;
    while estimate.trials < needed {
        estimate.trials += 1;
        let [a, b, c] = sample_three(n, rng);
        let Some(model) = solve_minimal_prepared(&[prepared[a], prepared[b], prepared[c]]) else {
            estimate.degenerate_samples += 1;
            continue;
        };
        let must_beat = best.map_or(0, |(_, count)| count);
        let count = blocked.count_inliers(&model, threshold_sq, must_beat);
        // The first valid model is kept even with no inliers: "no model" is
        // reserved for too few correspondences and all-degenerate samples.
        if best.is_none() || count > must_beat {
            best = Some((model, count));
            needed = required_trials(
                count as f64 / n as f64,
                SAMPLE_SIZE,
                config.confidence,
                config.max_trials,
            );
        }
    }
    let Some((ransac_model, ransac_count)) = best else {
        return estimate;
    };

    let model = match refine_irls_blocked(
        &ransac_model,
        &blocked,
        config.threshold_rad,
        config.irls_iterations,
    ) {
        Some(refined) if blocked.count_inliers(&refined, threshold_sq, 0) >= ransac_count => {
            refined
        }
        _ => ransac_model,
    };
    let essential = model.with_cheirality_prepared(&prepared, threshold_sq);
    estimate.inliers = blocked.count_inliers(&essential, threshold_sq, 0);
    estimate.fit = Some(PlanarFit {
        essential,
        pose: essential.pose(),
    });
    estimate
}

/// SplitMix64's output function (Steele, Lea & Flood 2014), a bijective
/// mixer of 64-bit words.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A PCG64 seeded from `(run_seed, key)` through SplitMix64: independent of
/// the order or thread in which keys are processed.
fn keyed_rng(run_seed: u64, key: u64) -> Pcg64 {
    let base = splitmix64(run_seed ^ splitmix64(key));
    let words = [1u64, 2, 3, 4].map(|k| splitmix64(base.wrapping_add(k)));
    let state = (u128::from(words[0]) << 64) | u128::from(words[1]);
    let stream = (u128::from(words[2]) << 64) | u128::from(words[3]);
    Pcg64::new(state, stream)
}

/// The RNG of one pair (docs/design.md §4.2): a PCG64 derived from the run seed and
/// the pair's two image ids, so results do not depend on thread count or
/// order.
pub fn pair_rng(run_seed: u64, pair: PairId) -> Pcg64 {
    let key = (u64::from(pair.lo().0) << 32) | u64::from(pair.hi().0);
    keyed_rng(run_seed, key)
}

/// The RNG of a pair known only by a text label (the CSV command): as
/// [`pair_rng`], keyed by the 64-bit FNV-1a hash of the label's bytes.
pub fn label_rng(run_seed: u64, label: &str) -> Pcg64 {
    let hash = label.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    keyed_rng(run_seed, hash)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dataset::ImageId;

    #[test]
    fn required_trials_by_hand() {
        // w = 0.5, s = 3: ln(0.01) / ln(0.875) = -4.60517 / -0.133531 = 34.49 → 35.
        assert_eq!(required_trials(0.5, 3, 0.99, 500), 35);
        // w = 0.7: 0.343 → ln(0.01) / ln(0.657) = 10.96 → 11.
        assert_eq!(required_trials(0.7, 3, 0.99, 500), 11);
        // w = 0.4: 0.064 → ln(0.01) / ln(0.936) = 69.63 → 70.
        assert_eq!(required_trials(0.4, 3, 0.99, 500), 70);
        // w = 0.2: 0.008 → 573.4 → 574, above the cap.
        assert_eq!(required_trials(0.2, 3, 0.99, 500), 500);
        assert_eq!(required_trials(0.2, 3, 0.99, 1000), 574);
        // w = 0.9, s = 1, confidence 0.999: ln(0.001) / ln(0.1) = 3 exactly in
        // exact arithmetic; rounding may land just above, so 3 or 4.
        assert!((3..=4).contains(&required_trials(0.9, 1, 0.999, 500)));
        // w = 0.5, s = 2, confidence 0.75: ln(0.25) / ln(0.75) = 4.82 → 5.
        assert_eq!(required_trials(0.5, 2, 0.75, 500), 5);
        // Edge cases.
        assert_eq!(required_trials(1.0, 3, 0.99, 500), 1);
        assert_eq!(required_trials(0.0, 3, 0.99, 500), 500);
        assert_eq!(required_trials(f64::NAN, 3, 0.99, 500), 500);
        assert_eq!(required_trials(1e-9, 3, 0.99, 500), 500);
        assert_eq!(required_trials(0.999_999, 3, 0.99, 500), 1);
    }

    #[test]
    fn sample_three_is_distinct_and_covers_all_indices() {
        let mut rng = Pcg64::new(7, 11);
        let mut seen = [0usize; 5];
        for _ in 0..3000 {
            let [a, b, c] = sample_three(5, &mut rng);
            assert!(a != b && b != c && a != c, "{a} {b} {c}");
            for k in [a, b, c] {
                seen[k] += 1;
            }
        }
        // Each index is drawn with probability 3/5: 1800 of 3000 expected.
        for count in seen {
            assert!((1650..1950).contains(&count), "{seen:?}");
        }
        // n = 3 always draws a permutation of 0, 1, 2.
        let mut s = sample_three(3, &mut rng);
        s.sort_unstable();
        assert_eq!(s, [0, 1, 2]);
    }

    #[test]
    fn splitmix_matches_reference_values() {
        // SplitMix64 seeded with 0 (state advanced before mixing): the first
        // outputs of the reference generator (Vigna, splitmix64.c), computed
        // independently in Python.
        assert_eq!(splitmix64(0), 0xe220_a839_7b1d_cdaf);
        assert_eq!(splitmix64(0x9e37_79b9_7f4a_7c15), 0x6e78_9e6a_a1b9_65f4);
    }

    #[test]
    fn pair_rng_is_deterministic_and_keyed() {
        let p = PairId::new(ImageId(3), ImageId(9)).expect("distinct");
        let q = PairId::new(ImageId(9), ImageId(3)).expect("distinct");
        let r = PairId::new(ImageId(3), ImageId(10)).expect("distinct");
        let draw = |mut g: Pcg64| [g.next_u64(), g.next_u64()];
        assert_eq!(draw(pair_rng(1, p)), draw(pair_rng(1, q)));
        assert_ne!(draw(pair_rng(1, p)), draw(pair_rng(2, p)));
        assert_ne!(draw(pair_rng(1, p)), draw(pair_rng(1, r)));
        assert_eq!(draw(label_rng(5, "a-b")), draw(label_rng(5, "a-b")));
        assert_ne!(draw(label_rng(5, "a-b")), draw(label_rng(5, "a-c")));
    }

    #[test]
    fn too_few_correspondences_give_no_model() {
        let b = dataset::Bearing::from_angles(0.1, 0.2);
        let pair = BearingPair { in_i: b, in_j: b };
        let mut rng = Pcg64::new(1, 1);
        for n in 0..3 {
            let est = estimate_planar_pose(&vec![pair; n], &RansacConfig::default(), &mut rng);
            assert!(est.fit.is_none());
            assert_eq!((est.inliers, est.n, est.trials), (0, n, 0));
        }
        // Three identical correspondences: every sample is degenerate.
        let est = estimate_planar_pose(&[pair; 3], &RansacConfig::default(), &mut rng);
        assert!(est.fit.is_none());
        assert_eq!(est.trials, 500);
        assert_eq!(est.degenerate_samples, 500);
    }

    #[test]
    fn config_reads_from_toml_with_defaults_and_rejects_unknown_fields() {
        let config: RansacConfig =
            toml::from_str("threshold_rad = 0.02\nmax_trials = 100\n").expect("known fields");
        assert_eq!(config.threshold_rad, 0.02);
        assert_eq!(config.max_trials, 100);
        assert_eq!(config.confidence, 0.99);
        assert_eq!(config.irls_iterations, 10);
        // Default c: 2 pixels of 1024 over the full circle.
        assert!((RansacConfig::default().threshold_rad - 0.012_271_846_303_085_13).abs() < 1e-15);
        assert!(toml::from_str::<RansacConfig>("threshold = 0.02\n").is_err());
    }

    #[test]
    fn validate_names_the_field() {
        assert!(RansacConfig::default().validate().is_ok());
        let cases = [
            (
                RansacConfig {
                    threshold_rad: 0.0,
                    ..Default::default()
                },
                "threshold_rad",
            ),
            (
                RansacConfig {
                    threshold_rad: f64::NAN,
                    ..Default::default()
                },
                "threshold_rad",
            ),
            (
                RansacConfig {
                    confidence: 1.0,
                    ..Default::default()
                },
                "confidence",
            ),
            (
                RansacConfig {
                    max_trials: 0,
                    ..Default::default()
                },
                "max_trials",
            ),
            (
                RansacConfig {
                    irls_iterations: 5000,
                    ..Default::default()
                },
                "irls_iterations",
            ),
        ];
        for (config, name) in cases {
            match config.validate() {
                Err(PoseError::InvalidConfig { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }
}
