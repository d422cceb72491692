//! Calibration of a measure whose score is a probability (not in the
//! chapter): does "0.8" come true 80 % of the time? A reliability diagram
//! (predicted probability against the observed frequency of the event, in
//! equal-width bins), the Brier score `mean (p − y)²` and the log-loss
//! `mean −(y ln p + (1 − y) ln(1 − p))`.

use serde::Serialize;

use crate::MetricsError;

/// Predictions are clipped to `[ε, 1 − ε]` for the log-loss, so that one
/// certain mistake costs `ln(1/ε) ≈ 34.5` nats, not infinity.
pub const LOG_LOSS_EPSILON: f64 = 1e-15;

/// One bin of a reliability diagram.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReliabilityBin {
    /// Lower edge of the predicted probability (inclusive).
    pub from: f64,
    /// Upper edge (exclusive, except 1 for the last bin).
    pub to: f64,
    /// Pairs predicted in the bin.
    pub pairs: u64,
    /// Their mean predicted probability (`None` for an empty bin).
    pub mean_predicted: Option<f64>,
    /// The share of them for which the event holds.
    pub observed: Option<f64>,
}

/// The calibration of one probabilistic measure against one event.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Calibration {
    /// Pairs evaluated.
    pub pairs: u64,
    /// Pairs for which the event holds.
    pub events: u64,
    /// `mean (p − y)²`, in `[0, 1]`; 0 is perfect.
    pub brier: f64,
    /// `mean −(y ln p + (1 − y) ln(1 − p))`, nats, with `p` clipped to
    /// `[ε, 1 − ε]` ([`LOG_LOSS_EPSILON`]).
    pub log_loss: f64,
    /// The reliability diagram.
    pub bins: Vec<ReliabilityBin>,
}

impl Calibration {
    /// The largest `|observed − mean predicted|` over the bins with at least
    /// `min_pairs` pairs; `None` if no bin has that many.
    pub fn max_gap(&self, min_pairs: u64) -> Option<f64> {
        self.bins
            .iter()
            .filter(|b| b.pairs >= min_pairs)
            .filter_map(|b| Some((b.observed? - b.mean_predicted?).abs()))
            .reduce(f64::max)
    }
}

/// The calibration of `predicted` probabilities against `outcome`s
/// (index-aligned) in `bins` equal-width bins over `[0, 1]`. Fails if the
/// lengths differ, if there are no pairs or bins, or if a prediction is not
/// in `[0, 1]` (NaN included).
pub fn calibration(
    predicted: &[f64],
    outcome: &[bool],
    bins: usize,
) -> Result<Calibration, MetricsError> {
    if predicted.len() != outcome.len() {
        return Err(MetricsError::LengthMismatch {
            predictions: predicted.len(),
            outcomes: outcome.len(),
        });
    }
    if predicted.is_empty() || bins == 0 {
        return Err(MetricsError::EmptyCalibration {
            pairs: predicted.len(),
            bins,
        });
    }
    if let Some(k) = predicted.iter().position(|p| !(0.0..=1.0).contains(p)) {
        return Err(MetricsError::NotAProbability {
            index: k,
            value: predicted[k],
        });
    }
    let mut sums = vec![(0u64, 0.0f64, 0u64); bins];
    let (mut brier, mut log_loss, mut events) = (0.0, 0.0, 0u64);
    for (&p, &y) in predicted.iter().zip(outcome) {
        let bin = ((p * bins as f64) as usize).min(bins - 1);
        let entry = &mut sums[bin];
        entry.0 += 1;
        entry.1 += p;
        entry.2 += u64::from(y);
        let target = f64::from(u8::from(y));
        brier += (p - target) * (p - target);
        let clipped = p.clamp(LOG_LOSS_EPSILON, 1.0 - LOG_LOSS_EPSILON);
        log_loss -= if y {
            clipped.ln()
        } else {
            (1.0 - clipped).ln()
        };
        events += u64::from(y);
    }
    let n = predicted.len() as f64;
    Ok(Calibration {
        pairs: predicted.len() as u64,
        events,
        brier: brier / n,
        log_loss: log_loss / n,
        bins: sums
            .iter()
            .enumerate()
            .map(|(b, &(pairs, sum, hits))| ReliabilityBin {
                from: b as f64 / bins as f64,
                to: (b + 1) as f64 / bins as f64,
                pairs,
                mean_predicted: (pairs > 0).then(|| sum / pairs as f64),
                observed: (pairs > 0).then(|| hits as f64 / pairs as f64),
            })
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_hand() {
        // Four pairs: 0.1 (no), 0.15 (yes), 0.9 (yes), 1.0 (yes); 2 bins.
        let c = calibration(&[0.1, 0.15, 0.9, 1.0], &[false, true, true, true], 2).expect("valid");
        assert_eq!(c.pairs, 4);
        assert_eq!(c.events, 3);
        let brier = (0.01 + 0.7225 + 0.01 + 0.0) / 4.0;
        assert!((c.brier - brier).abs() < 1e-12);
        let log_loss = -(0.9f64.ln() + 0.15f64.ln() + 0.9f64.ln() + (1.0 - 1e-15f64).ln()) / 4.0;
        assert!((c.log_loss - log_loss).abs() < 1e-12);
        assert_eq!(c.bins[0].pairs, 2);
        assert!((c.bins[0].mean_predicted.expect("pairs") - 0.125).abs() < 1e-12);
        assert_eq!(c.bins[0].observed, Some(0.5));
        // 1.0 falls in the last bin.
        assert_eq!(c.bins[1].pairs, 2);
        assert_eq!(c.bins[1].observed, Some(1.0));
        assert!((c.max_gap(1).expect("bins") - 0.375).abs() < 1e-12);
        assert_eq!(c.max_gap(3), None);
    }

    #[test]
    fn a_certain_mistake_costs_the_clipped_log_loss() {
        let c = calibration(&[0.0], &[true], 10).expect("valid");
        assert!((c.log_loss - 1e15f64.ln()).abs() < 1e-9);
        assert_eq!(c.brier, 1.0);
        assert_eq!(c.bins[3].mean_predicted, None);
    }

    #[test]
    fn refuses_what_is_not_a_probability() {
        assert!(calibration(&[0.5, 1.2], &[true, false], 10).is_err());
        assert!(calibration(&[f64::NAN], &[true], 10).is_err());
        assert!(calibration(&[0.5], &[true, false], 10).is_err());
        assert!(calibration(&[], &[], 10).is_err());
    }
}
