//! Not in the chapter: the bin-size-free rotation posterior of the `-win`
//! measures, the chapter's §4.5 question of "marginalising over all bins".
//!
//! Eq. 4.5 takes the posterior mass of one (θ, φ) bin and `LUT<N>-rot` the
//! mass of one θ bin, so both depend on the bin width `2π/N`: a LUT16 bin
//! holds eight LUT128 bins. Here the similarity is the posterior mass of a
//! rotation **window of fixed width** `[t − δ, t + δ]` (δ in radians, the
//! same for every N), with the translation direction summed out, at the
//! window position `t` that holds the most mass:
//!
//! `P_δ(ξ) = max_t ∫_{t−δ}^{t+δ} p(θ | ξ) dθ`,
//!
//! with `p(θ | ξ)` the rotation marginal of the LUT posterior
//! (`Σ_Φ p(Θ, Φ | ξ)`, uniform prior) spread uniformly over each θ bin. A
//! window covers whole bins and a fraction of the bins at its two ends; the
//! mass is piecewise linear in `t`, so its maximum is at a position where
//! one end of the window meets a bin edge, and those 2N positions are all
//! that is searched. The log-odds `ln P_δ − ln(1 − P_δ)` is computed from
//! the two masses each summed in log space, so it does not saturate.

use std::f64::consts::TAU;

/// The rotation window's result for one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LutWindowScore {
    /// The window's centre t, the rotation estimate, radians in `[-π, π)`.
    pub theta_rad: f64,
    /// `P_δ`: the posterior mass within `±δ` of `t`, in `[0, 1]`.
    pub similarity: f64,
    /// `ln P_δ − ln(1 − P_δ)`: orders as `P_δ` does without saturating.
    pub log_odds: f64,
}

/// Calls `visit(bin, fraction)` for each θ bin the window `[t − δ, t + δ]`
/// covers, with the fraction of the bin it covers (above 0), in order
/// around the circle.
fn for_each_weight(
    n: usize,
    centre_rad: f64,
    half_width_rad: f64,
    mut visit: impl FnMut(usize, f64),
) {
    let width = TAU / n as f64;
    // The window in bin units, its start in [0, n).
    let start = (centre_rad - half_width_rad).rem_euclid(TAU) / width;
    let end = start + 2.0 * half_width_rad / width;
    let mut bin = start.floor();
    while bin < end {
        let covered = (end.min(bin + 1.0) - start.max(bin)).clamp(0.0, 1.0);
        if covered > 0.0 {
            visit((bin as usize) % n, covered);
        }
        bin += 1.0;
    }
}

/// `ln Σ exp(v)` over the values, shifted by their maximum; −∞ for none.
fn log_sum_exp(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = values.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + values.map(|v| (v - max).exp()).sum::<f64>().ln()
}

/// `(ln of the mass inside, ln of the mass outside)` of the window at
/// `centre_rad`, from the per-bin log-marginals, each summed in log space.
fn window_log_masses(marginals: &[f64], centre_rad: f64, half_width_rad: f64) -> (f64, f64) {
    let n = marginals.len();
    let mut inside = [0.0f64; crate::MAX_BINS as usize];
    for_each_weight(n, centre_rad, half_width_rad, |bin, fraction| {
        inside[bin] += fraction;
    });
    let log_in = log_sum_exp(
        (0..n)
            .filter(|&b| inside[b] > 0.0)
            .map(|b| marginals[b] + inside[b].min(1.0).ln()),
    );
    let log_out = log_sum_exp(
        (0..n)
            .filter(|&b| inside[b] < 1.0)
            .map(|b| marginals[b] + (1.0 - inside[b]).ln()),
    );
    (log_in, log_out)
}

/// The window posterior from the per-θ-bin log-marginals (nats, up to a
/// constant; bin Θ spans `[Θ w, (Θ + 1) w)`, `w = 2π/N`) and the window's
/// half-width δ (radians, in `(0, π − w)` so that some mass is outside).
pub(crate) fn window_posterior(marginals: &[f64], half_width_rad: f64) -> LutWindowScore {
    let n = marginals.len();
    let width = TAU / n as f64;
    debug_assert!(half_width_rad > 0.0 && 2.0 * half_width_rad < TAU - width);
    let shift = marginals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mass: Vec<f64> = marginals.iter().map(|m| (m - shift).exp()).collect();
    let total: f64 = mass.iter().sum();
    // Every position where an end of the window meets a bin edge.
    let candidates: Vec<f64> = (0..n)
        .flat_map(|k| {
            let edge = k as f64 * width;
            [edge + half_width_rad, edge - half_width_rad]
        })
        .collect();
    let linear_in = |centre: f64| -> f64 {
        let mut sum = 0.0;
        for_each_weight(n, centre, half_width_rad, |bin, fraction| {
            sum += fraction * mass[bin];
        });
        sum
    };
    let in_masses: Vec<f64> = candidates.iter().map(|&t| linear_in(t)).collect();
    let best_in = in_masses.iter().copied().fold(0.0, f64::max);
    // Near the top the linear masses cannot tell windows apart (for a
    // peaked posterior every window holding the peak has mass 1 − ε with
    // ε below f64's resolution): there, compare the candidates near the
    // best in log space. Elsewhere the first best candidate is exact to
    // far below the rounding of its log-odds.
    let saturated = total - best_in < 1e-6 * total;
    let tolerance = if saturated { 1e-12 * total } else { 0.0 };
    let mut best: Option<(f64, f64)> = None;
    for (&centre, &in_mass) in candidates.iter().zip(&in_masses) {
        if in_mass < best_in - tolerance {
            continue;
        }
        let (log_in, log_out) = window_log_masses(marginals, centre, half_width_rad);
        let log_odds = log_in - log_out;
        if best.is_none_or(|(_, odds)| log_odds > odds) {
            best = Some((centre, log_odds));
        }
        if !saturated {
            break;
        }
    }
    let (centre, log_odds) = best.expect("the best candidate passes its own test");
    LutWindowScore {
        theta_rad: dataset::wrap_angle(centre),
        similarity: 1.0 / (1.0 + (-log_odds).exp()),
        log_odds,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mass of `[t − δ, t + δ]` by integrating the piecewise-constant
    /// density on a fine grid: straight from the definition.
    fn integrated_mass(marginals: &[f64], centre: f64, half_width: f64) -> f64 {
        let n = marginals.len();
        let width = TAU / n as f64;
        let max = marginals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let total: f64 = marginals.iter().map(|m| (m - max).exp()).sum();
        let steps = 20_000;
        let dx = 2.0 * half_width / steps as f64;
        (0..steps)
            .map(|s| {
                let x = (centre - half_width + (s as f64 + 0.5) * dx).rem_euclid(TAU);
                let bin = ((x / width) as usize).min(n - 1);
                (marginals[bin] - max).exp() / total * dx / width
            })
            .sum()
    }

    fn window_weights(n: usize, centre_rad: f64, half_width_rad: f64) -> Vec<(usize, f64)> {
        let mut weights = Vec::new();
        for_each_weight(n, centre_rad, half_width_rad, |bin, fraction| {
            weights.push((bin, fraction))
        });
        weights
    }

    #[test]
    fn weights_by_hand() {
        // N = 4 (w = 90°), window 45°..180°: half of bin 0, all of bin 1.
        let weights = window_weights(4, 112.5f64.to_radians(), 67.5f64.to_radians());
        assert_eq!(weights.len(), 2);
        assert_eq!(weights[0].0, 0);
        assert!((weights[0].1 - 0.5).abs() < 1e-12);
        assert_eq!(weights[1].0, 1);
        assert!((weights[1].1 - 1.0).abs() < 1e-12);
        // Across 0: -45°..45° is half of bin 3 and half of bin 0.
        let weights = window_weights(4, 0.0, 45f64.to_radians());
        let bins: Vec<usize> = weights.iter().map(|w| w.0).collect();
        assert_eq!(bins, vec![3, 0]);
        assert!(weights.iter().all(|w| (w.1 - 0.5).abs() < 1e-12));
    }

    #[test]
    fn uniform_posterior_gives_the_window_share() {
        for n in [16usize, 128] {
            let score = window_posterior(&vec![-3.0; n], 0.3);
            assert!((score.similarity - 0.6 / TAU).abs() < 1e-12, "{score:?}");
        }
    }

    #[test]
    fn matches_a_fine_search_of_the_definition() {
        let mut state = 12_345u64;
        let mut random = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for n in [16usize, 128] {
            for half_width in [0.05, 0.2, 0.7] {
                let marginals: Vec<f64> = (0..n).map(|_| 6.0 * random()).collect();
                let score = window_posterior(&marginals, half_width);
                let at_estimate = integrated_mass(&marginals, score.theta_rad, half_width);
                assert!(
                    (at_estimate - score.similarity).abs() < 1e-3,
                    "N = {n}, δ = {half_width}: {at_estimate} vs {score:?}"
                );
                // No other position holds more (a fine scan of the circle).
                let scan = (0..720)
                    .map(|k| integrated_mass(&marginals, k as f64 * TAU / 720.0, half_width))
                    .fold(0.0, f64::max);
                assert!(
                    scan <= score.similarity + 1e-3,
                    "N = {n}, δ = {half_width}: scan {scan} > {score:?}"
                );
            }
        }
    }

    #[test]
    fn a_peaked_posterior_does_not_saturate() {
        // One bin 60 nats above the rest: P_δ rounds to 1, the log-odds
        // stays finite and grows with the peak.
        let mut marginals = vec![0.0; 128];
        marginals[40] = 60.0;
        let a = window_posterior(&marginals, 0.2);
        marginals[40] = 80.0;
        let b = window_posterior(&marginals, 0.2);
        assert!(a.log_odds.is_finite() && b.log_odds > a.log_odds + 19.0);
        assert!(a.similarity > 1.0 - 1e-12);
        let centre = (40.5) * TAU / 128.0;
        assert!((dataset::wrap_angle(a.theta_rad - centre)).abs() < 0.2);
    }

    #[test]
    fn the_same_density_gives_the_same_mass_at_either_bin_count() {
        // A von Mises-like rotation posterior, discretised into 16 and into
        // 128 bins: one bin's mass differs eightfold, the window's does not.
        let density = |theta: f64| 8.0 * (theta - 1.0).cos();
        let marginals = |n: usize| -> Vec<f64> {
            let width = TAU / n as f64;
            (0..n)
                .map(|b| {
                    // ln of the bin's integral, by the midpoint rule.
                    let mass: f64 = (0..64)
                        .map(|s| density((b as f64 + (s as f64 + 0.5) / 64.0) * width).exp())
                        .sum::<f64>()
                        / 64.0;
                    mass.ln()
                })
                .collect()
        };
        let coarse = window_posterior(&marginals(16), TAU / 32.0);
        let fine = window_posterior(&marginals(128), TAU / 32.0);
        assert!(
            (coarse.similarity - fine.similarity).abs() < 0.02,
            "{coarse:?} vs {fine:?}"
        );
        assert!((coarse.theta_rad - 1.0).abs() < 0.1 && (fine.theta_rad - 1.0).abs() < 0.05);
    }
}
