//! [`evaluate`]: the whole metric suite of one measure from one ranking.

use serde::{Deserialize, Serialize};

use crate::{
    ConfusionMatrix, Criterion, MetricsConfig, MetricsError, OnsetInterval, Ranking, RocCurve,
    ScoredPair,
};

/// Whether the measure estimates poses, i.e. whether the pose-success
/// metrics are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poses {
    /// RANSAC and LUT: `pose_correct` is filled in.
    Estimated,
    /// Features and FAB-MAP: no pose metrics.
    NotEstimated,
}

/// The numbers of one criterion (for summary.json and the tables).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriterionSummary {
    /// What counts as correct.
    pub criterion: Criterion,
    /// Correct pairs among the evaluated ones (P_home, or the pose hits).
    pub correct: u64,
    /// Onset (Table 4.2) with its bootstrap interval.
    pub onset: OnsetInterval,
    /// Area under the ROC curve up to false-alarm rate 1; `None` when the
    /// curve is undefined (no positives or no negatives).
    pub area: Option<f64>,
    /// Normalised partial area in the zoom box (Fig. 4.5(b)); `None` when
    /// the curve is undefined.
    pub zoom_partial_area: Option<f64>,
    /// False-alarm rate at `report_at_recall`; `None` when the curve is
    /// undefined or never reaches that recall.
    pub false_alarm_rate_at_recall: Option<f64>,
    /// Recall at `report_at_false_alarm_rate`; `None` when the curve is
    /// undefined.
    pub recall_at_false_alarm_rate: Option<f64>,
}

/// Every number of one measure's evaluation; no curves, no timings, so it
/// is small and reproducible.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsSummary {
    /// Evaluated pairs.
    pub pairs: u64,
    /// P_home (Eq. 4.7 over the evaluated pairs).
    pub positives: u64,
    /// N_home (Eq. 4.9 over the evaluated pairs).
    pub negatives: u64,
    /// Top-K confusion matrix (Table 4.1); its `k` is the resolved K.
    pub confusion: ConfusionMatrix,
    /// Home recognition.
    pub home: CriterionSummary,
    /// Pose success, for measures that estimate poses.
    pub pose: Option<CriterionSummary>,
}

/// Result of [`evaluate`]: the summary, plus the ranking and curves for
/// figures (full and zoomed ROC via [`RocCurve::zoomed`], links via
/// [`Ranking::top_links`]).
#[derive(Debug, Clone)]
pub struct Evaluation<'a> {
    /// The ranking every metric was read from.
    pub ranking: Ranking<'a>,
    /// The numbers.
    pub summary: MetricsSummary,
    /// Home-recognition ROC (Fig. 4.5); `None` when undefined.
    pub home_roc: Option<RocCurve>,
    /// Pose-success ROC (Fig. 4.6); `None` when undefined or not estimated.
    pub pose_roc: Option<RocCurve>,
}

fn summarise(
    ranking: &Ranking<'_>,
    criterion: Criterion,
    config: &MetricsConfig,
) -> Result<(CriterionSummary, Option<RocCurve>), MetricsError> {
    let onset = ranking.onset_interval(
        criterion,
        config.bootstrap_replicates,
        config.confidence,
        config.seed,
    )?;
    let roc = match ranking.roc(criterion) {
        Ok(roc) => Some(roc),
        Err(MetricsError::UndefinedRoc { .. }) => None,
        Err(other) => return Err(other),
    };
    let summary = CriterionSummary {
        criterion,
        correct: ranking.correct(criterion),
        onset,
        area: roc.as_ref().map(RocCurve::area),
        zoom_partial_area: roc
            .as_ref()
            .map(|r| r.partial_area(config.zoom_false_alarm_rate_max, config.zoom_recall_max)),
        false_alarm_rate_at_recall: roc
            .as_ref()
            .and_then(|r| r.false_alarm_rate_at_recall(config.report_at_recall)),
        recall_at_false_alarm_rate: roc
            .as_ref()
            .map(|r| r.recall_at_false_alarm_rate(config.report_at_false_alarm_rate)),
    };
    Ok((summary, roc))
}

/// Ranks `pairs` once and computes every metric of docs/design.md §5 from that
/// ranking: the top-K confusion matrix over `homes` homes (Table 4.1), the
/// ROC curves (Eq. 4.6–4.9) with their areas and read-outs, and the onsets
/// (Table 4.2) with bootstrap intervals, for home recognition and, if
/// `poses` is [`Poses::Estimated`], pose success.
///
/// Errors: an invalid `config`, a NaN score, or a home `>= homes` in the
/// top K.
pub fn evaluate<'a>(
    pairs: &'a [ScoredPair],
    homes: usize,
    poses: Poses,
    config: &MetricsConfig,
) -> Result<Evaluation<'a>, MetricsError> {
    config.validate()?;
    let ranking = Ranking::new(pairs)?;
    let k = config.top_k.resolve(pairs.len())?;
    let confusion = ranking.confusion(k, homes)?;
    let (home, home_roc) = summarise(&ranking, Criterion::Home, config)?;
    let (pose, pose_roc) = match poses {
        Poses::Estimated => {
            let (summary, roc) = summarise(&ranking, Criterion::Pose, config)?;
            (Some(summary), roc)
        }
        Poses::NotEstimated => (None, None),
    };
    let summary = MetricsSummary {
        pairs: ranking.len() as u64,
        positives: ranking.positives(),
        negatives: ranking.negatives(),
        confusion,
        home,
        pose,
    };
    Ok(Evaluation {
        ranking,
        summary,
        home_roc,
        pose_roc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{HomeId, TopK};

    fn pair(score: f64, a: u16, b: u16, pose_correct: Option<bool>) -> ScoredPair {
        ScoredPair {
            score,
            home_i: HomeId(a),
            home_j: HomeId(b),
            pose_correct,
        }
    }

    #[test]
    fn evaluate_collects_the_hand_computed_metrics() {
        // Ranks: 0-0 hit (6), 1-1 wrong pose (5), 0-1 (4), 1-1 hit (3), 0-0 no pose (2), 0-1 (1).
        let pairs = [
            pair(3.0, 1, 1, Some(true)),
            pair(6.0, 0, 0, Some(true)),
            pair(1.0, 0, 1, None),
            pair(5.0, 1, 1, Some(false)),
            pair(2.0, 0, 0, None),
            pair(4.0, 0, 1, None),
        ];
        let config = MetricsConfig {
            top_k: TopK::Fixed { k: 3 },
            bootstrap_replicates: 50,
            ..MetricsConfig::default()
        };
        let eval = evaluate(&pairs, 2, Poses::Estimated, &config).expect("valid");
        let s = &eval.summary;
        assert_eq!((s.pairs, s.positives, s.negatives), (6, 4, 2));
        assert_eq!(s.confusion.rows(), [vec![1, 1], vec![1, 1]]);
        assert_eq!(s.home.onset.onset, 2);
        assert_eq!(s.home.correct, 4);
        let pose = s.pose.as_ref().expect("poses estimated");
        assert_eq!(pose.onset.onset, 1);
        assert_eq!(pose.correct, 2);
        // Home ROC points (fa, recall): (0,0) (0,.25) (0,.5) (.5,.5) (.5,.75) (.5,1) (1,1):
        // area = 0.5 · 0.5 + 0.5 · 1 = 0.75.
        assert!((s.home.area.expect("defined") - 0.75).abs() < 1e-12);
        // Pose ROC: hits 1,1,1,2,2,2 and false alarms 0,1,2,2,3,4 over N = 2:
        // recall 0.25 up to fa 1; the recall 0.07 is reached at fa 0.
        assert_eq!(pose.false_alarm_rate_at_recall, Some(0.0));
        assert!((pose.area.expect("defined") - 0.25).abs() < 1e-12);
        assert!(eval.pose_roc.is_some());
        let none = evaluate(&pairs, 2, Poses::NotEstimated, &config).expect("valid");
        assert!(none.summary.pose.is_none() && none.pose_roc.is_none());
    }

    #[test]
    fn evaluate_of_empty_and_one_class_inputs_has_no_curves() {
        let config = MetricsConfig {
            bootstrap_replicates: 10,
            ..MetricsConfig::default()
        };
        let eval = evaluate(&[], 3, Poses::Estimated, &config).expect("valid");
        assert_eq!(eval.summary.pairs, 0);
        assert_eq!(eval.summary.confusion.links(), 0);
        assert_eq!(eval.summary.home.area, None);
        assert!(eval.home_roc.is_none());
        let all_same = [pair(1.0, 2, 2, Some(true)), pair(0.5, 1, 1, Some(true))];
        let eval = evaluate(&all_same, 3, Poses::Estimated, &config).expect("valid");
        assert_eq!(eval.summary.home.onset.onset, 2);
        assert_eq!(eval.summary.home.recall_at_false_alarm_rate, None);
        // Scaled K of 2 pairs rounds to 0, kept at 1.
        assert_eq!(eval.summary.confusion.k, 1);
        assert_eq!(eval.summary.confusion.get(HomeId(2), HomeId(2)), 1);
    }

    #[test]
    fn summary_round_trips_through_json() {
        let pairs = [
            pair(3.0, 1, 1, Some(true)),
            pair(2.0, 0, 1, None),
            pair(1.0, 0, 0, Some(false)),
        ];
        let config = MetricsConfig {
            bootstrap_replicates: 20,
            ..MetricsConfig::default()
        };
        let eval = evaluate(&pairs, 2, Poses::Estimated, &config).expect("valid");
        let text = serde_json::to_string(&eval.summary).expect("serialisable");
        let back: MetricsSummary = serde_json::from_str(&text).expect("deserialisable");
        assert_eq!(back, eval.summary);
    }

    #[test]
    fn evaluate_rejects_an_invalid_config() {
        let config = MetricsConfig {
            confidence: 0.0,
            ..MetricsConfig::default()
        };
        assert!(matches!(
            evaluate(&[], 1, Poses::NotEstimated, &config),
            Err(MetricsError::InvalidConfig {
                field: "confidence",
                ..
            })
        ));
    }
}
