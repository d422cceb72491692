//! Not in the chapter: the probability that two images show the **same
//! place**, by Bayes over two hypotheses (the chapter's §4.5 open questions:
//! the unmatched features, and a similarity that asks whether the images
//! overlap at all). The derivation and its assumptions are in the project's
//! `docs/measures.md`.
//!
//! * **H1, same place.** The pose `(Θ, Φ)` is uniform over the N² bins and
//!   each correspondence is drawn from the LUT: `p(ξ | H1) = (1/N²) Σ_b
//!   Π_k h(X_k, Y_k, Z_k)`, which is [`LutScore::log_evidence`].
//! * **H0, another place.** Every correspondence is a chance match, drawn
//!   independently of any pose from `p0(A_i, A_j, Z) = h0(D, Z) / N` with
//!   `D = (A_j − A_i) mod N`: the azimuth in image i carries nothing, the
//!   relative azimuth and the elevations are learned from training pairs
//!   that are not the same place ([`ChanceTrainer`]).
//! * **The match count.** Of the `m = min(F_i, F_j)` features that could
//!   match, `K` did: `K | m ~ BetaBinomial(m, a, b)` with its own `(a, b)`
//!   under each hypothesis, fitted by maximum likelihood on the training
//!   pairs ([`BetaBinomial::fit`]). This is how the unmatched features
//!   enter: `m − K` failures of the same trials.
//! * **Prior.** `P(H1)` is the share of same-place pairs in the training
//!   run.
//!
//! The posterior log-odds is the sum `ln P(H1)/P(H0) + ln p(K | m, H1)/p(K |
//! m, H0) + ln p(ξ | K, H1)/p(ξ | K, H0)`, each term reported apart
//! ([`SamePlaceScore`]).

use std::collections::BTreeMap;

use crate::binning::check_bins_below;
use crate::{BinnedCorrespondence, LutBinning, LutError, LutScore};

/// The chance-match histogram `h0(D, Z)` over the N² cells of relative
/// azimuth and z, from training pairs that are not the same place.
///
/// Counts are integers, so (as for [`LutTrainer`](crate::LutTrainer)) the
/// result does not depend on the order of the pairs or on how they are
/// split between trainers.
#[derive(Clone, Debug, PartialEq)]
pub struct ChanceTrainer {
    n_bins: u16,
    /// `counts[D · N + Z]`.
    counts: Vec<u64>,
    correspondences: u64,
}

impl ChanceTrainer {
    /// An empty histogram for correspondences binned by `binning`.
    pub fn new(binning: &LutBinning) -> Self {
        let n = usize::from(binning.n_bins());
        Self {
            n_bins: binning.n_bins(),
            counts: vec![0; n * n],
            correspondences: 0,
        }
    }

    /// Adds the correspondences of one ordered pair that is not the same
    /// place.
    pub fn add_pair(&mut self, correspondences: &[BinnedCorrespondence]) -> Result<(), LutError> {
        check_bins_below(self.n_bins, correspondences)?;
        let n = usize::from(self.n_bins);
        for c in correspondences {
            let d = (usize::from(c.a_j) + n - usize::from(c.a_i)) % n;
            self.counts[d * n + usize::from(c.z)] += 1;
        }
        self.correspondences += correspondences.len() as u64;
        Ok(())
    }

    /// Adds another trainer's counts.
    pub fn merge(&mut self, other: &ChanceTrainer) {
        assert_eq!(self.n_bins, other.n_bins, "chance trainers of one binning");
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            *mine += theirs;
        }
        self.correspondences += other.correspondences;
    }

    /// Correspondences added so far.
    pub fn correspondences(&self) -> u64 {
        self.correspondences
    }

    /// `ln p0(A_i, A_j, Z) = ln h0(D, Z) − ln N` per cell `D · N + Z`, with
    /// `h0 = (count + α) / Σ(count + α)`.
    fn log_pmf(&self, alpha: f64) -> Vec<f64> {
        let n = f64::from(self.n_bins);
        let total = self.correspondences as f64 + alpha * n * n;
        self.counts
            .iter()
            .map(|&c| (c as f64 + alpha).ln() - total.ln() - n.ln())
            .collect()
    }
}

/// The Beta-binomial distribution of a match count: `K` of `m` trials, the
/// success probability drawn from `Beta(a, b)` (over-dispersed: pairs
/// differ in how much they see of each other).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BetaBinomial {
    /// `a > 0`.
    pub a: f64,
    /// `b > 0`.
    pub b: f64,
}

/// `ln B(x, y) = lnΓ(x) + lnΓ(y) − lnΓ(x + y)`.
fn ln_beta(x: f64, y: f64) -> f64 {
    libm::lgamma(x) + libm::lgamma(y) - libm::lgamma(x + y)
}

/// `ln C(m, k)`.
fn ln_binomial(m: u64, k: u64) -> f64 {
    libm::lgamma(m as f64 + 1.0) - libm::lgamma(k as f64 + 1.0) - libm::lgamma((m - k) as f64 + 1.0)
}

impl BetaBinomial {
    /// `ln P(K = k | m) = ln C(m, k) + ln B(k + a, m − k + b) − ln B(a, b)`;
    /// −∞ for `k > m`.
    pub fn log_pmf(&self, k: u64, m: u64) -> f64 {
        if k > m {
            return f64::NEG_INFINITY;
        }
        ln_binomial(m, k) + ln_beta(k as f64 + self.a, (m - k) as f64 + self.b)
            - ln_beta(self.a, self.b)
    }

    /// The maximum-likelihood `(a, b)` of weighted samples `(k, m) → count`
    /// (every `k ≤ m`), searched over the mean `a / (a + b)` and the
    /// precision `a + b` (each in turn, by golden sections, until neither
    /// moves). Fails with fewer than two samples or when every sample is
    /// all-or-nothing in the same way (no finite maximum).
    pub fn fit(samples: &BTreeMap<(u64, u64), u64>) -> Result<Self, LutError> {
        let total: u64 = samples.values().sum();
        if total < 2 {
            return Err(LutError::TooFewSamples {
                what: "match-count samples",
                count: total,
            });
        }
        // ln L = Σ w [ln B(k + a, m − k + b) − ln B(a, b)] + const: three
        // one-dimensional histograms make each evaluation cheap.
        let mut successes: BTreeMap<u64, u64> = BTreeMap::new();
        let mut failures: BTreeMap<u64, u64> = BTreeMap::new();
        let mut trials: BTreeMap<u64, u64> = BTreeMap::new();
        for (&(k, m), &w) in samples {
            *successes.entry(k).or_default() += w;
            *failures.entry(m - k).or_default() += w;
            *trials.entry(m).or_default() += w;
        }
        if successes.keys().all(|&k| k == 0) || failures.keys().all(|&f| f == 0) {
            return Err(LutError::TooFewSamples {
                what: "match-count samples with both matches and unmatched features",
                count: total,
            });
        }
        let log_likelihood = |a: f64, b: f64| -> f64 {
            let sum = |h: &BTreeMap<u64, u64>, shift: f64| -> f64 {
                h.iter()
                    .map(|(&v, &w)| w as f64 * libm::lgamma(v as f64 + shift))
                    .sum()
            };
            sum(&successes, a) + sum(&failures, b) - sum(&trials, a + b)
                + total as f64 * (libm::lgamma(a + b) - libm::lgamma(a) - libm::lgamma(b))
        };
        // Parameters: logit of the mean, log of the precision.
        let of = |u: f64, v: f64| {
            let mean = 1.0 / (1.0 + (-u).exp());
            let precision = v.exp();
            (mean * precision, (1.0 - mean) * precision)
        };
        let value = |u: f64, v: f64| {
            let (a, b) = of(u, v);
            log_likelihood(a, b)
        };
        let pooled: f64 = {
            let (k, m) = samples.iter().fold((0.0, 0.0), |(k, m), (&(ki, mi), &w)| {
                (k + (ki * w) as f64, m + (mi * w) as f64)
            });
            (k / m).clamp(1e-6, 1.0 - 1e-6)
        };
        let (mut u, mut v) = ((pooled / (1.0 - pooled)).ln(), 1.0);
        for _ in 0..60 {
            let (u0, v0) = (u, v);
            u = golden_section_max(|x| value(x, v), u - 4.0, u + 4.0);
            v = golden_section_max(|x| value(u, x), (v - 4.0).max(-12.0), (v + 4.0).min(16.0));
            if (u - u0).abs() < 1e-9 && (v - v0).abs() < 1e-9 {
                break;
            }
        }
        let (a, b) = of(u, v);
        Ok(Self { a, b })
    }
}

/// The argmax of a unimodal function on `[lo, hi]` by golden sections, to
/// 1e-10 of the interval.
fn golden_section_max(f: impl Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (lo, hi);
    let mut x1 = hi - ratio * (hi - lo);
    let mut x2 = lo + ratio * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > 1e-10 * (1.0 + hi.abs().max(lo.abs())) {
        if f1 < f2 {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + ratio * (hi - lo);
            f2 = f(x2);
        } else {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - ratio * (hi - lo);
            f1 = f(x1);
        }
    }
    0.5 * (lo + hi)
}

/// Upper edges of the half-octave bins of a feature count; the last bin is
/// open.
const FEATURE_BIN_EDGES: [usize; 9] = [32, 45, 64, 91, 128, 181, 256, 362, 512];

/// Bins per feature count.
const FEATURE_BINS: usize = FEATURE_BIN_EDGES.len() + 1;

/// The cell of a pair by the bins of its smaller and larger feature count,
/// `lo · FEATURE_BINS + hi`.
fn count_cell(features_i: usize, features_j: usize) -> usize {
    let bin = |n: usize| FEATURE_BIN_EDGES.partition_point(|&edge| edge <= n);
    bin(features_i.min(features_j)) * FEATURE_BINS + bin(features_i.max(features_j))
}

/// Match counts of training pairs by feature-count cell, `(K, m) → pairs`
/// with `m = min(F_i, F_j)`; mergeable and order-free.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MatchCountSamples {
    cells: BTreeMap<usize, BTreeMap<(u64, u64), u64>>,
}

impl MatchCountSamples {
    /// Adds one pair with `matches` of `min(features_i, features_j)`
    /// possible.
    pub fn add(&mut self, matches: usize, features_i: usize, features_j: usize) {
        let m = features_i.min(features_j) as u64;
        let k = (matches as u64).min(m);
        let cell = self.cells.entry(count_cell(features_i, features_j));
        *cell.or_default().entry((k, m)).or_default() += 1;
    }

    /// Adds another set's samples.
    pub fn merge(&mut self, other: &MatchCountSamples) {
        for (&cell, counts) in &other.cells {
            let mine = self.cells.entry(cell).or_default();
            for (&key, &w) in counts {
                *mine.entry(key).or_default() += w;
            }
        }
    }

    /// Pairs added so far.
    pub fn pairs(&self) -> u64 {
        self.cells.values().flat_map(|c| c.values()).sum()
    }
}

/// The law of the match count `K | F_i, F_j`: a Beta-binomial over `m =
/// min(F_i, F_j)` trials for each cell of the two feature counts'
/// half-octave bins. Chance matches are not a fixed share of the smaller
/// image's features: an image with few features finds proportionally more
/// of them in a rich one, so one law for all pairs would read a poor
/// image's chance matches as evidence. Cells with too few training pairs
/// have no law: the training run cannot say how counts behave there.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MatchCountModel {
    /// Per cell `lo · FEATURE_BINS + hi`, its law, if the cell had enough
    /// training pairs.
    laws: Vec<Option<BetaBinomial>>,
    /// Per cell, the training pairs it was fitted on (0 where it has no law).
    pub pairs: Vec<u64>,
}

impl MatchCountModel {
    /// Fits every cell with at least `min_pairs` pairs whose law has a
    /// finite maximum (not all without matches, not all matched); the
    /// others get no law. For a short training run that can be every cell:
    /// then the count is no evidence anywhere.
    pub fn fit(samples: &MatchCountSamples, min_pairs: u64) -> Self {
        let mut laws: Vec<Option<BetaBinomial>> = vec![None; FEATURE_BINS * FEATURE_BINS];
        let mut pairs = vec![0; FEATURE_BINS * FEATURE_BINS];
        for (&cell, counts) in &samples.cells {
            let total: u64 = counts.values().sum();
            if total >= min_pairs
                && let Ok(law) = BetaBinomial::fit(counts)
            {
                laws[cell] = Some(law);
                pairs[cell] = total;
            }
        }
        Self { laws, pairs }
    }

    /// `ln P(K = matches | F_i, F_j)`, or `None` where the cell has no law.
    pub fn log_pmf(&self, matches: usize, features_i: usize, features_j: usize) -> Option<f64> {
        let m = features_i.min(features_j) as u64;
        let law = self.laws[count_cell(features_i, features_j)]?;
        Some(law.log_pmf((matches as u64).min(m), m))
    }
}

/// Cells of the match-count law with fewer training pairs than this have
/// no law.
pub const MIN_PAIRS_PER_COUNT_CELL: u64 = 200;

/// What the same-place model learns on the training run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SamePlaceTrainer {
    chance: Option<ChanceTrainer>,
    same_counts: MatchCountSamples,
    other_counts: MatchCountSamples,
}

impl SamePlaceTrainer {
    /// An empty trainer for correspondences binned by `binning`.
    pub fn new(binning: &LutBinning) -> Self {
        Self {
            chance: Some(ChanceTrainer::new(binning)),
            ..Self::default()
        }
    }

    /// Adds one training pair: its correspondences in both orders (i to j,
    /// j to i), its feature counts, and whether it is the same place.
    pub fn add_pair(
        &mut self,
        forward: &[BinnedCorrespondence],
        backward: &[BinnedCorrespondence],
        features_i: usize,
        features_j: usize,
        same_place: bool,
    ) -> Result<(), LutError> {
        if same_place {
            self.same_counts.add(forward.len(), features_i, features_j);
        } else {
            self.other_counts.add(forward.len(), features_i, features_j);
            let chance = self.chance.as_mut().expect("made by new");
            chance.add_pair(forward)?;
            chance.add_pair(backward)?;
        }
        Ok(())
    }

    /// Adds another trainer's samples.
    pub fn merge(&mut self, other: &SamePlaceTrainer) {
        if let (Some(mine), Some(theirs)) = (self.chance.as_mut(), other.chance.as_ref()) {
            mine.merge(theirs);
        }
        self.same_counts.merge(&other.same_counts);
        self.other_counts.merge(&other.other_counts);
    }

    /// Fits the model; `alpha` smooths the chance histogram as the LUT's α
    /// smooths its table. Fails without enough pairs of either kind.
    pub fn finish(self, alpha: f64) -> Result<SamePlaceModel, LutError> {
        let chance = self.chance.expect("made by new");
        let (same, other) = (self.same_counts.pairs(), self.other_counts.pairs());
        if same == 0 || other == 0 {
            return Err(LutError::TooFewSamples {
                what: "training pairs of one kind (the same place, or another place): a longer \
                       training run must have both",
                count: same.min(other),
            });
        }
        Ok(SamePlaceModel {
            n_bins: chance.n_bins,
            chance_log_pmf: chance.log_pmf(alpha),
            same_counts: MatchCountModel::fit(&self.same_counts, MIN_PAIRS_PER_COUNT_CELL),
            other_counts: MatchCountModel::fit(&self.other_counts, MIN_PAIRS_PER_COUNT_CELL),
            log_prior_odds: (same as f64 / other as f64).ln(),
            fit: None,
            same_pairs: same,
            other_pairs: other,
            chance_correspondences: chance.correspondences,
        })
    }
}

/// The learned same-place model: `h0`, the two match-count laws and the
/// prior.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SamePlaceModel {
    n_bins: u16,
    /// `ln p0` per correspondence cell `D · N + Z`.
    chance_log_pmf: Vec<f64>,
    /// `K | F_i, F_j` under H1.
    pub same_counts: MatchCountModel,
    /// `K | F_i, F_j` under H0.
    pub other_counts: MatchCountModel,
    /// `ln P(H1) / P(H0)`.
    pub log_prior_odds: f64,
    /// The held-out calibration of the two likelihood ratios: their
    /// weights (1 for the plain product of independent terms, below 1
    /// where the correspondences or the count carry less independent
    /// evidence than the model assumes) and the bias added to the prior
    /// ([`SamePlaceModel::with_fit`]); `None` for the plain model.
    pub fit: Option<HeldOutFit>,
    /// Same-place training pairs.
    pub same_pairs: u64,
    /// Other training pairs.
    pub other_pairs: u64,
    /// Correspondences in the chance histogram (both orders).
    pub chance_correspondences: u64,
}

/// The same-place probability of one pair and its three terms (nats).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamePlaceScore {
    /// `P(H1 | ξ, K, m)`.
    pub probability: f64,
    /// Its logit, `prior + bias + w_count · count + w_evidence ·
    /// bayes_factor` of the terms below and the model's held-out fit (the
    /// plain sum without one): ranks without saturating.
    pub log_odds: f64,
    /// `ln P(H1) / P(H0)`.
    pub log_prior_odds: f64,
    /// `ln p(K | F_i, F_j, H1) / p(K | F_i, F_j, H0)`, 0 where the training
    /// run had too few pairs with such feature counts.
    pub log_count_ratio: f64,
    /// `ln p(ξ | K, H1) / p(ξ | K, H0)`.
    pub log_bayes_factor: f64,
}

impl SamePlaceModel {
    /// The model calibrated by a fit on held-out pairs ([`fit_weights`]):
    /// `logit P = prior + bias + w_count · count + w_evidence ·
    /// bayes_factor`.
    pub fn with_fit(self, fit: HeldOutFit) -> Self {
        Self {
            fit: Some(fit),
            ..self
        }
    }

    /// `ln P(H1) / P(H0)` of the training run plus the held-out bias: what
    /// a pair's log-odds adds to its weighted likelihood ratios.
    pub fn intercept(&self) -> f64 {
        self.log_prior_odds + self.fit.map_or(0.0, |f| f.bias())
    }

    /// N of the binning the model was trained for.
    pub fn n_bins(&self) -> u16 {
        self.n_bins
    }

    /// `ln p0` of every correspondence, summed.
    pub fn chance_log_likelihood(
        &self,
        correspondences: &[BinnedCorrespondence],
    ) -> Result<f64, LutError> {
        check_bins_below(self.n_bins, correspondences)?;
        let n = usize::from(self.n_bins);
        Ok(correspondences
            .iter()
            .map(|c| {
                let d = (usize::from(c.a_j) + n - usize::from(c.a_i)) % n;
                self.chance_log_pmf[d * n + usize::from(c.z)]
            })
            .sum())
    }

    /// The same-place probability of a pair from its LUT score (same
    /// correspondences, a table of the same N), its correspondences and its
    /// two feature counts.
    pub fn score(
        &self,
        lut: &LutScore,
        correspondences: &[BinnedCorrespondence],
        features_i: usize,
        features_j: usize,
    ) -> Result<SamePlaceScore, LutError> {
        // Where either law is unknown, the count is no evidence either way.
        let k = correspondences.len();
        let log_count_ratio = self
            .same_counts
            .log_pmf(k, features_i, features_j)
            .zip(self.other_counts.log_pmf(k, features_i, features_j))
            .map_or(0.0, |(same, other)| same - other);
        let log_bayes_factor = lut.log_evidence - self.chance_log_likelihood(correspondences)?;
        let (bias, w_count, w_evidence) = self.fit.map_or((0.0, 1.0, 1.0), |f| {
            (f.bias(), f.count_weight, f.evidence_weight)
        });
        let log_odds =
            self.log_prior_odds + bias + w_count * log_count_ratio + w_evidence * log_bayes_factor;
        Ok(SamePlaceScore {
            probability: 1.0 / (1.0 + (-log_odds).exp()),
            log_odds,
            log_prior_odds: self.log_prior_odds,
            log_count_ratio,
            log_bayes_factor,
        })
    }
}

/// One held-out training pair for [`fit_weights`]: its two log
/// likelihood ratios under a model that did not see it, and whether it is
/// the same place.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOutPair {
    /// `ln p(K | m, H1) / p(K | m, H0)`.
    pub log_count_ratio: f64,
    /// `ln p(ξ | K, H1) / p(ξ | K, H0)`.
    pub log_bayes_factor: f64,
    /// The truth.
    pub same_place: bool,
}

/// A logistic calibration of the two likelihood ratios, fitted on held-out
/// pairs ([`fit_weights`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeldOutFit {
    /// The fitted intercept `b`.
    pub intercept: f64,
    /// `ln` of the held-out pairs' own odds of the same place.
    pub held_out_log_odds: f64,
    /// `w_count`.
    pub count_weight: f64,
    /// `w_evidence`.
    pub evidence_weight: f64,
}

impl HeldOutFit {
    /// What the intercept adds to a prior: `b` minus the held-out pairs'
    /// own log-odds, so that a prior other than theirs can be used.
    pub fn bias(&self) -> f64 {
        self.intercept - self.held_out_log_odds
    }
}

/// The logistic regression `logit P = b + w_count · count + w_evidence ·
/// bayes_factor` of held-out pairs' labels, by maximum likelihood (concave:
/// a damped Newton's method from `b` = the pairs' log-odds, no weight).
/// Fails without pairs of both kinds.
pub fn fit_weights(held_out: &[HeldOutPair]) -> Result<HeldOutFit, LutError> {
    let same = held_out.iter().filter(|p| p.same_place).count() as u64;
    let other = held_out.len() as u64 - same;
    if same == 0 || other == 0 {
        return Err(LutError::TooFewSamples {
            what: "held-out pairs of both kinds (same place and not)",
            count: same.min(other),
        });
    }
    let held_out_log_odds = (same as f64 / other as f64).ln();
    let features = |p: &HeldOutPair| [1.0, p.log_count_ratio, p.log_bayes_factor];
    let logit = |w: &[f64; 3], x: &[f64; 3]| w[0] * x[0] + w[1] * x[1] + w[2] * x[2];
    let log_likelihood = |w: &[f64; 3]| -> f64 {
        held_out
            .iter()
            .map(|p| {
                let z = logit(w, &features(p));
                // ln σ(±z) = −softplus(∓z).
                -crate::vote::softplus(if p.same_place { -z } else { z })
            })
            .sum()
    };
    // Each Newton step halved until the likelihood rises (a full step can
    // overshoot where σ saturates).
    let mut w = [held_out_log_odds, 0.0, 0.0];
    let mut current = log_likelihood(&w);
    for _ in 0..200 {
        let mut gradient = [0.0f64; 3];
        let mut hessian = [[0.0f64; 3]; 3];
        for p in held_out {
            let x = features(p);
            let probability = 1.0 / (1.0 + (-logit(&w, &x)).exp());
            let residual = f64::from(u8::from(p.same_place)) - probability;
            let curvature = probability * (1.0 - probability);
            for a in 0..3 {
                gradient[a] += residual * x[a];
                for b in 0..3 {
                    hessian[a][b] += curvature * x[a] * x[b];
                }
            }
        }
        // A tiny ridge keeps a degenerate term from making H singular.
        let ridge = 1e-9 * (hessian[0][0] + hessian[1][1] + hessian[2][2]) + 1e-12;
        for (a, row) in hessian.iter_mut().enumerate() {
            row[a] += ridge;
        }
        let Some(mut step) = solve3(&hessian, &gradient) else {
            break;
        };
        let mut improved = false;
        for _ in 0..60 {
            let candidate = [w[0] + step[0], w[1] + step[1], w[2] + step[2]];
            let value = log_likelihood(&candidate);
            if value >= current {
                w = candidate;
                current = value;
                improved = true;
                break;
            }
            step = step.map(|s| s / 2.0);
        }
        if !improved || step.iter().all(|s| s.abs() < 1e-10) {
            break;
        }
    }
    Ok(HeldOutFit {
        intercept: w[0],
        held_out_log_odds,
        count_weight: w[1],
        evidence_weight: w[2],
    })
}

/// The log prior odds of the same place that fits a set of pairs, without
/// their labels (Saerens, Latinne and Decaestecker 2002, "Adjusting the
/// outputs of a classifier to new a priori probabilities"): given each
/// pair's log-likelihood ratio `ℓ_i` (its posterior log-odds minus the
/// prior's), the prior π is the fixed point of the EM update `π ← mean_i
/// σ(ℓ_i + logit π)`, found from `initial_log_odds`. The training run's
/// prior describes pairs of one home; a set of pairs from several homes, or
/// from a longer run, holds fewer same-place pairs. Deterministic: the mean
/// is summed in the order given. Returns `initial_log_odds` for no pairs.
pub fn adapt_prior(log_likelihood_ratios: &[f64], initial_log_odds: f64) -> f64 {
    if log_likelihood_ratios.is_empty() {
        return initial_log_odds;
    }
    let n = log_likelihood_ratios.len() as f64;
    let mut log_odds = initial_log_odds;
    for _ in 0..10_000 {
        let prior: f64 = log_likelihood_ratios
            .iter()
            .map(|&l| 1.0 / (1.0 + (-(l + log_odds)).exp()))
            .sum::<f64>()
            / n;
        // Keep the prior strictly inside (0, 1) so its logit stays finite.
        let prior = prior.clamp(1e-12, 1.0 - 1e-12);
        let next = (prior / (1.0 - prior)).ln();
        let converged = (next - log_odds).abs() < 1e-10;
        log_odds = next;
        if converged {
            break;
        }
    }
    log_odds
}

/// `x` with `m x = v` by Cramer's rule; `None` if `m` is singular.
fn solve3(m: &[[f64; 3]; 3], v: &[f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(m);
    if d == 0.0 || !d.is_finite() {
        return None;
    }
    let column = |c: usize| {
        let mut replaced = *m;
        for (row, &value) in replaced.iter_mut().zip(v) {
            row[c] = value;
        }
        det(&replaced) / d
    };
    Some([column(0), column(1), column(2)])
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Beta, Binomial, Distribution};
    use rand_pcg::Pcg64;

    use super::*;
    use crate::synthetic::SceneModel;
    use crate::{LutConfig, LutTrainer, TrainingSetHash};

    #[test]
    fn beta_binomial_by_hand_and_normalised() {
        // Beta(1, 1) is uniform: every count of m trials has 1 / (m + 1).
        let uniform = BetaBinomial { a: 1.0, b: 1.0 };
        for k in [0, 3, 10] {
            assert!((uniform.log_pmf(k, 10) + 11f64.ln()).abs() < 1e-10);
        }
        assert_eq!(uniform.log_pmf(11, 10), f64::NEG_INFINITY);
        let law = BetaBinomial { a: 0.7, b: 3.2 };
        let total: f64 = (0..=30).map(|k| law.log_pmf(k, 30).exp()).sum();
        assert!((total - 1.0).abs() < 1e-10, "{total}");
    }

    #[test]
    fn fit_recovers_the_law_it_was_drawn_from() {
        let mut rng = Pcg64::seed_from_u64(41);
        let truth = Beta::new(2.0, 30.0).expect("valid");
        let mut samples: BTreeMap<(u64, u64), u64> = BTreeMap::new();
        for _ in 0..20_000 {
            let m: u64 = rng.random_range(50..400);
            let p = truth.sample(&mut rng);
            let k = Binomial::new(m, p).expect("valid").sample(&mut rng);
            *samples.entry((k, m)).or_default() += 1;
        }
        let fitted = BetaBinomial::fit(&samples).expect("enough samples");
        let mean = fitted.a / (fitted.a + fitted.b);
        assert!((mean - 2.0 / 32.0).abs() < 0.002, "{fitted:?}");
        assert!((fitted.a + fitted.b - 32.0).abs() < 3.0, "{fitted:?}");
        // The maximum: nudging either parameter lowers the likelihood.
        let log_likelihood = |law: BetaBinomial| -> f64 {
            samples
                .iter()
                .map(|(&(k, m), &w)| w as f64 * law.log_pmf(k, m))
                .sum()
        };
        let best = log_likelihood(fitted);
        for (da, db) in [(1.01, 1.0), (0.99, 1.0), (1.0, 1.01), (1.0, 0.99)] {
            let nudged = BetaBinomial {
                a: fitted.a * da,
                b: fitted.b * db,
            };
            assert!(log_likelihood(nudged) < best);
        }
    }

    #[test]
    fn fit_refuses_what_has_no_maximum() {
        let none_match = BTreeMap::from([((0, 50), 1), ((0, 60), 1)]);
        assert!(BetaBinomial::fit(&none_match).is_err());
        assert!(BetaBinomial::fit(&BTreeMap::new()).is_err());
        let empty = MatchCountModel::fit(&MatchCountSamples::default(), 1);
        assert_eq!(empty.log_pmf(3, 100, 100), None);
    }

    #[test]
    fn fit_weights_recovers_the_weights_the_labels_were_drawn_with() {
        let mut rng = Pcg64::seed_from_u64(59);
        let (prior, truth) = (-1.5, (0.6, 0.25));
        // Labels drawn with intercept `prior` and the two weights.
        let held_out: Vec<HeldOutPair> = (0..40_000)
            .map(|_| {
                let count: f64 = rng.random_range(-6.0..8.0);
                let evidence: f64 = rng.random_range(-30.0..40.0);
                let z = prior + truth.0 * count + truth.1 * evidence;
                let same_place = rng.random_range(0.0..1.0) < 1.0 / (1.0 + (-z).exp());
                HeldOutPair {
                    log_count_ratio: count,
                    log_bayes_factor: evidence,
                    same_place,
                }
            })
            .collect();
        let fit = fit_weights(&held_out).expect("both kinds");
        assert!((fit.intercept - prior).abs() < 0.1, "{fit:?}");
        assert!((fit.count_weight - truth.0).abs() < 0.05, "{fit:?}");
        assert!((fit.evidence_weight - truth.1).abs() < 0.01, "{fit:?}");
        let same = held_out.iter().filter(|p| p.same_place).count() as f64;
        let odds = same / (held_out.len() as f64 - same);
        assert!((fit.held_out_log_odds - odds.ln()).abs() < 1e-12);
        assert!(fit_weights(&held_out[..0]).is_err());
    }

    #[test]
    fn count_cells_by_hand() {
        // Half-octave bins: 0..32 is bin 0, 32..45 bin 1, …, 512.. bin 9.
        assert_eq!(count_cell(10, 31), 0);
        assert_eq!(count_cell(31, 32), 1);
        assert_eq!(count_cell(300, 100), 4 * FEATURE_BINS + 7);
        assert_eq!(count_cell(5000, 600), 9 * FEATURE_BINS + 9);
    }

    #[test]
    fn count_model_fits_each_cell_and_no_other() {
        // Poor images (40 features) find 20 % of theirs by chance in rich
        // ones (300), rich pairs 5 %: one law could not hold both.
        let mut rng = Pcg64::seed_from_u64(61);
        let mut samples = MatchCountSamples::default();
        for (features, share) in [((40, 300), 0.2), ((300, 300), 0.05)] {
            for _ in 0..2_000 {
                let p = Beta::new(40.0 * share, 40.0 * (1.0 - share))
                    .expect("valid")
                    .sample(&mut rng);
                let m = features.0.min(features.1) as u64;
                let k = Binomial::new(m, p).expect("valid").sample(&mut rng);
                samples.add(k as usize, features.0, features.1);
            }
        }
        let model = MatchCountModel::fit(&samples, 200);
        let mean = |f_i, f_j| -> f64 {
            let m = usize::min(f_i, f_j);
            (0..=m)
                .map(|k| k as f64 * model.log_pmf(k, f_i, f_j).expect("fitted").exp())
                .sum::<f64>()
                / m as f64
        };
        assert!((mean(40, 300) - 0.2).abs() < 0.01, "{}", mean(40, 300));
        assert!((mean(300, 300) - 0.05).abs() < 0.005, "{}", mean(300, 300));
        // (40, 40) had no pairs: no law.
        assert_eq!(model.pairs[count_cell(40, 40)], 0);
        assert_eq!(model.log_pmf(3, 40, 40), None);
    }

    #[test]
    fn adapt_prior_recovers_the_share_of_a_mixture() {
        // Scores from two Gaussian classes of known means and unit variance:
        // the exact log-likelihood ratio is ℓ = μ x − μ² / 2 (class 1 at μ,
        // class 0 at 0), so EM on ℓ alone must find the share of class 1.
        let mut rng = Pcg64::seed_from_u64(67);
        let normal = rand_distr::Normal::new(0.0, 1.0).expect("valid");
        let (mu, share) = (3.0, 0.08);
        let ratios: Vec<f64> = (0..200_000)
            .map(|_| {
                let class_one = rng.random_range(0.0..1.0) < share;
                let x = normal.sample(&mut rng) + if class_one { mu } else { 0.0 };
                mu * x - mu * mu / 2.0
            })
            .collect();
        // Started from the wrong prior (0.3), it ends near 0.08.
        let adapted = adapt_prior(&ratios, (0.3f64 / 0.7).ln());
        let prior = 1.0 / (1.0 + (-adapted).exp());
        assert!((prior - share).abs() < 0.005, "{prior}");
        assert_eq!(adapt_prior(&[], 0.25), 0.25);
    }

    #[test]
    fn chance_histogram_by_hand() {
        let binning = LutBinning::new(&LutConfig {
            n_bins: 4,
            ..LutConfig::default()
        })
        .expect("valid");
        let mut chance = ChanceTrainer::new(&binning);
        let c = BinnedCorrespondence {
            a_i: 3,
            a_j: 1,
            z: 2,
        };
        chance.add_pair(&[c, c]).expect("in range");
        // D = (1 − 3) mod 4 = 2: cell 2 · 4 + 2 holds both.
        assert_eq!(chance.counts[10], 2);
        let log_pmf = chance.log_pmf(1.0);
        // h0 = (2 + 1) / (2 + 16), over N = 4 values of A_i.
        assert!((log_pmf[10] - (3.0f64 / 18.0 / 4.0).ln()).abs() < 1e-12);
        let total: f64 = log_pmf.iter().map(|l| 4.0 * l.exp()).sum();
        assert!(
            (total - 1.0).abs() < 1e-12,
            "p0 sums to 1 over the N³ cells"
        );
        let out = BinnedCorrespondence { z: 4, ..c };
        assert!(chance.add_pair(&[out]).is_err());
    }

    /// A LUT16 and a same-place model trained on the synthetic scene:
    /// same-place pairs are scene pairs, other pairs are all outliers.
    fn trained() -> (crate::LutTable, SamePlaceModel, LutBinning) {
        let config = LutConfig::lut16();
        let mut lut = LutTrainer::new(&config).expect("valid");
        let binning = lut.binning();
        let mut same_place = SamePlaceTrainer::new(&binning);
        let scene = SceneModel::default();
        let chance = SceneModel {
            outlier_fraction: 1.0,
            correspondences: 12,
            ..scene
        };
        let mut rng = Pcg64::seed_from_u64(43);
        for index in 0..3_000 {
            let same = index % 3 == 0;
            let pair = if same { scene } else { chance }.pair(&mut rng);
            let forward: Vec<_> = pair
                .bearings
                .iter()
                .map(|b| binning.bin_pair(b).expect("finite"))
                .collect();
            let swapped: Vec<dataset::BearingPair> = pair
                .bearings
                .iter()
                .map(|b| dataset::BearingPair {
                    in_i: b.in_j,
                    in_j: b.in_i,
                })
                .collect();
            let backward: Vec<_> = swapped
                .iter()
                .map(|b| binning.bin_pair(b).expect("finite"))
                .collect();
            lut.add_world_pair(&forward, &pair.pose_i, &pair.pose_j)
                .expect("in range");
            let features = 150 + index % 50;
            same_place
                .add_pair(&forward, &backward, features, features + 20, same)
                .expect("in range");
        }
        let model = same_place.finish(1.0).expect("both kinds");
        (lut.finish(TrainingSetHash([3; 32])), model, binning)
    }

    #[test]
    fn score_matches_its_definition() {
        let (table, model, binning) = trained();
        let mut rng = Pcg64::seed_from_u64(47);
        let pair = SceneModel::default().pair(&mut rng);
        let c: Vec<_> = pair
            .bearings
            .iter()
            .map(|b| binning.bin_pair(b).expect("finite"))
            .collect();
        let score = model
            .score(&table.score(&c).expect("valid"), &c, 200, 180)
            .expect("valid");
        // ln p(ξ | H1) from the log-likelihood grid, ln p(ξ | H0) from h0.
        let grid = table.log_likelihood(&c).expect("valid");
        let max = grid.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let evidence = max + grid.iter().map(|v| (v - max).exp()).sum::<f64>().ln() - 256f64.ln();
        let chance: f64 = c
            .iter()
            .map(|c| {
                let d = (usize::from(c.a_j) + 16 - usize::from(c.a_i)) % 16;
                model.chance_log_pmf[d * 16 + usize::from(c.z)]
            })
            .sum();
        assert!((score.log_bayes_factor - (evidence - chance)).abs() < 1e-9);
        let k = c.len();
        let counts = model.same_counts.log_pmf(k, 200, 180).expect("fitted")
            - model.other_counts.log_pmf(k, 200, 180).expect("fitted");
        assert!((score.log_count_ratio - counts).abs() < 1e-12);
        assert!(
            (model.log_prior_odds - 0.5f64.ln()).abs() < 1e-3,
            "1 in 3 pairs"
        );
        // No held-out fit: the plain sum.
        let sum = score.log_prior_odds + score.log_count_ratio + score.log_bayes_factor;
        assert!((score.log_odds - sum).abs() < 1e-12);
        assert!((score.probability - 1.0 / (1.0 + (-sum).exp())).abs() < 1e-15);
        // No training pair had 10 features: the count is no evidence.
        let unseen = model
            .score(&table.score(&c).expect("valid"), &c, 10, 10)
            .expect("valid");
        assert_eq!(unseen.log_count_ratio, 0.0);
    }

    #[test]
    fn tells_scene_pairs_from_chance_pairs() {
        let (table, model, binning) = trained();
        let mut rng = Pcg64::seed_from_u64(53);
        let bayes_factor = |model_of: SceneModel, rng: &mut Pcg64| -> f64 {
            let pair = model_of.pair(rng);
            let c: Vec<_> = pair
                .bearings
                .iter()
                .map(|b| binning.bin_pair(b).expect("finite"))
                .collect();
            model
                .score(&table.score(&c).expect("valid"), &c, 150, 150)
                .expect("valid")
                .log_bayes_factor
        };
        // The same number of correspondences either way, so only their
        // geometry tells the pairs apart.
        let scene = SceneModel {
            correspondences: 12,
            ..SceneModel::default()
        };
        let chance = SceneModel {
            outlier_fraction: 1.0,
            ..scene
        };
        let trials = 200;
        let scene_positive = (0..trials)
            .filter(|_| bayes_factor(scene, &mut rng) > 0.0)
            .count();
        let chance_negative = (0..trials)
            .filter(|_| bayes_factor(chance, &mut rng) < 0.0)
            .count();
        assert!(
            scene_positive > trials * 9 / 10,
            "{scene_positive} of {trials}"
        );
        assert!(
            chance_negative > trials * 9 / 10,
            "{chance_negative} of {trials}"
        );
    }
}
