//! ROC curves (Eq. 4.6–4.9) for home recognition and pose success, their
//! areas, the zoomed region of Fig. 4.5(b), and read-outs at a given recall
//! or false-alarm rate.

use serde::{Deserialize, Serialize};

use crate::{Criterion, MetricsError, Ranking};

/// One step of an ROC curve: every pair scoring at least `threshold` is
/// accepted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RocPoint {
    /// Lowest accepted score; `None` for the origin, where nothing is accepted.
    pub threshold: Option<f64>,
    /// Accepted correct pairs (TP_home, or pose hits).
    pub hits: u64,
    /// Accepted incorrect pairs (FP_home, or every accepted non-hit).
    pub false_alarms: u64,
    /// hits / P_home (Eq. 4.6).
    pub recall: f64,
    /// false_alarms / N_home (Eq. 4.8).
    pub false_alarm_rate: f64,
}

/// A point of a curve for plotting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Horizontal axis: false-alarm rate.
    pub false_alarm_rate: f64,
    /// Vertical axis: recall.
    pub recall: f64,
}

/// An ROC curve with one point per distinct score (tie block) plus the origin.
///
/// Between points the curve is a straight line, so a tie block that holds
/// both correct and incorrect pairs is a diagonal step; areas and read-outs
/// follow the same straight lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RocCurve {
    /// What counts as a hit.
    pub criterion: Criterion,
    /// Recall denominator P_home (Eq. 4.7 over the evaluated pairs), for both
    /// criteria.
    pub positives: u64,
    /// False-alarm denominator N_home (Eq. 4.9 over the evaluated pairs), for
    /// both criteria.
    pub negatives: u64,
    /// The steps, origin first; recall and false-alarm rate never decrease.
    pub points: Vec<RocPoint>,
}

impl Ranking<'_> {
    /// The ROC curve of `criterion`, Eq. 4.6–4.9, with the denominators of
    /// home recognition for both criteria (chapter §4.4.1).
    ///
    /// For [`Criterion::Pose`] every accepted pair that is not a hit is a
    /// false alarm, including same-home pairs with a wrong pose, so the
    /// false-alarm rate ends at (pairs − hits) / N_home, which can exceed 1,
    /// and recall ends at hits / P_home, which can stay below 1.
    ///
    /// Errors: [`MetricsError::UndefinedRoc`] when there are no positives or
    /// no negatives (a rate would divide by zero), including empty input.
    pub fn roc(&self, criterion: Criterion) -> Result<RocCurve, MetricsError> {
        let positives = self.positives();
        let negatives = self.negatives();
        if positives == 0 || negatives == 0 {
            return Err(MetricsError::UndefinedRoc {
                criterion,
                positives,
                negatives,
            });
        }
        let (p, n) = (positives as f64, negatives as f64);
        let mut points = Vec::with_capacity(self.blocks().len() + 1);
        points.push(RocPoint {
            threshold: None,
            hits: 0,
            false_alarms: 0,
            recall: 0.0,
            false_alarm_rate: 0.0,
        });
        let (mut hits, mut false_alarms) = (0u64, 0u64);
        for block in self.blocks() {
            hits += u64::from(block.correct(criterion));
            false_alarms += u64::from(block.incorrect(criterion));
            points.push(RocPoint {
                threshold: Some(block.score),
                hits,
                false_alarms,
                recall: hits as f64 / p,
                false_alarm_rate: false_alarms as f64 / n,
            });
        }
        Ok(RocCurve {
            criterion,
            positives,
            negatives,
            points,
        })
    }
}

/// Integral of `min(r(x), cap)` over `[xa, xb]` where `r` is linear from
/// `ra` to `rb`.
fn capped_trapezoid(xa: f64, xb: f64, ra: f64, rb: f64, cap: f64) -> f64 {
    let width = xb - xa;
    if ra <= cap && rb <= cap {
        0.5 * (ra + rb) * width
    } else if ra >= cap && rb >= cap {
        cap * width
    } else {
        // The line crosses the cap inside the interval.
        let xc = xa + (cap - ra) / (rb - ra) * width;
        let (below, above) = if ra < cap {
            (0.5 * (ra + cap) * (xc - xa), cap * (xb - xc))
        } else {
            (cap * (xc - xa), 0.5 * (cap + rb) * (xb - xc))
        };
        below + above
    }
}

impl RocCurve {
    /// The curve as plot points.
    pub fn curve_points(&self) -> Vec<CurvePoint> {
        self.points
            .iter()
            .map(|p| CurvePoint {
                false_alarm_rate: p.false_alarm_rate,
                recall: p.recall,
            })
            .collect()
    }

    /// `∫_0^fa_max min(recall(fa), recall_cap) dfa` by the trapezoid rule
    /// along the curve's straight segments.
    fn capped_area(&self, fa_max: f64, recall_cap: f64) -> f64 {
        let mut area = 0.0;
        for w in self.points.windows(2) {
            let (p, q) = (&w[0], &w[1]);
            let (x0, x1) = (p.false_alarm_rate, q.false_alarm_rate);
            if x0 >= fa_max {
                break;
            }
            if x1 <= x0 {
                continue; // vertical step: no width
            }
            let xb = x1.min(fa_max);
            let rb = p.recall + (q.recall - p.recall) * (xb - x0) / (x1 - x0);
            area += capped_trapezoid(x0, xb, p.recall, rb, recall_cap);
        }
        area
    }

    /// Area under the curve over false-alarm rates 0 to 1 (trapezoid rule,
    /// tie blocks as diagonal steps): 1 for a ranking with every correct
    /// pair first, 0 for the reverse. For home recognition it equals the
    /// probability that a random positive outscores a random negative, ties
    /// counting one half. A pose curve that passes false-alarm rate 1 is cut
    /// there.
    pub fn area(&self) -> f64 {
        self.capped_area(1.0, f64::INFINITY)
    }

    /// Partial area in the zoom box `[0, fa_max] × [0, recall_max]`
    /// (Fig. 4.5(b): 0.0003 × 0.10), normalised by the box's area: the
    /// integral of `min(recall, recall_max)` over `[0, fa_max]`, divided by
    /// `fa_max · recall_max`. 1 means recall reaches `recall_max` without a
    /// false alarm; 0 means no recall before `fa_max`.
    pub fn partial_area(&self, fa_max: f64, recall_max: f64) -> f64 {
        self.capped_area(fa_max, recall_max) / (fa_max * recall_max)
    }

    /// Recall at false-alarm rate `fa` (≥ 0): the highest recall of the
    /// curve at false-alarm rates up to `fa`, interpolated along a
    /// diagonal tie step.
    pub fn recall_at_false_alarm_rate(&self, fa: f64) -> f64 {
        let count = self.points.partition_point(|p| p.false_alarm_rate <= fa);
        let Some(i) = count.checked_sub(1) else {
            return 0.0; // fa < 0: nothing is accepted
        };
        let p = &self.points[i];
        match self.points.get(i + 1) {
            None => p.recall,
            Some(q) => {
                p.recall
                    + (q.recall - p.recall) * (fa - p.false_alarm_rate)
                        / (q.false_alarm_rate - p.false_alarm_rate)
            }
        }
    }

    /// False-alarm rate at which the curve first reaches `recall`,
    /// interpolated along a diagonal tie step (docs/design.md §6 quotes it at recall
    /// 0.07 for the pose curves). `None` if the curve never reaches it.
    pub fn false_alarm_rate_at_recall(&self, recall: f64) -> Option<f64> {
        let j = self.points.partition_point(|p| p.recall < recall);
        let q = self.points.get(j)?;
        let Some(i) = j.checked_sub(1) else {
            return Some(q.false_alarm_rate);
        };
        let p = &self.points[i];
        Some(
            p.false_alarm_rate
                + (q.false_alarm_rate - p.false_alarm_rate) * (recall - p.recall)
                    / (q.recall - p.recall),
        )
    }

    /// The part of the curve inside `[0, fa_max] × [0, recall_max]` for the
    /// zoomed plot (Fig. 4.5(b)), ending with the point where the curve
    /// leaves the box (on its edge), so the plotted line reaches the border.
    pub fn zoomed(&self, fa_max: f64, recall_max: f64) -> Vec<CurvePoint> {
        let inside = |p: &RocPoint| p.false_alarm_rate <= fa_max && p.recall <= recall_max;
        let mut out = Vec::new();
        for (i, q) in self.points.iter().enumerate() {
            if inside(q) {
                out.push(CurvePoint {
                    false_alarm_rate: q.false_alarm_rate,
                    recall: q.recall,
                });
                continue;
            }
            if let Some(p) = i.checked_sub(1).map(|k| &self.points[k]) {
                let t_fa = if q.false_alarm_rate > fa_max {
                    (fa_max - p.false_alarm_rate) / (q.false_alarm_rate - p.false_alarm_rate)
                } else {
                    1.0
                };
                let t_recall = if q.recall > recall_max {
                    (recall_max - p.recall) / (q.recall - p.recall)
                } else {
                    1.0
                };
                // Put the exit point exactly on the edge it crosses.
                out.push(if t_recall < t_fa {
                    CurvePoint {
                        false_alarm_rate: p.false_alarm_rate
                            + t_recall * (q.false_alarm_rate - p.false_alarm_rate),
                        recall: recall_max,
                    }
                } else {
                    CurvePoint {
                        false_alarm_rate: fa_max,
                        recall: (p.recall + t_fa * (q.recall - p.recall)).min(recall_max),
                    }
                });
            }
            break; // the curve is monotone: once out, it stays out
        }
        out
    }
}

/// Drops points of a monotone curve that lie within the tolerances of the
/// last kept point (both `|Δ false-alarm rate| ≤ fa_tolerance` and
/// `|Δ recall| ≤ recall_tolerance`), keeping the first and last points, so a
/// curve of a million steps plots as a few thousand without a visible
/// change: the thinned line stays within about one tolerance of the curve.
/// Choose the tolerances as a fraction of a pixel of each axis (e.g. of the
/// zoom box for [`RocCurve::zoomed`] points).
pub fn thin_curve(
    points: &[CurvePoint],
    fa_tolerance: f64,
    recall_tolerance: f64,
) -> Vec<CurvePoint> {
    let mut out: Vec<CurvePoint> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let keep = match out.last() {
            None => true,
            Some(last) => {
                i + 1 == points.len()
                    || (p.false_alarm_rate - last.false_alarm_rate).abs() > fa_tolerance
                    || (p.recall - last.recall).abs() > recall_tolerance
            }
        };
        if keep {
            out.push(*p);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{HomeId, ScoredPair};

    fn pair(score: f64, same_home: bool) -> ScoredPair {
        ScoredPair {
            score,
            home_i: HomeId(0),
            home_j: HomeId(u16::from(!same_home)),
            pose_correct: same_home.then_some(true),
        }
    }

    /// Six pairs, P = 4, N = 2: + (0.9), − (0.8), {+, +} (0.7), {+, −} (0.5).
    fn six() -> Vec<ScoredPair> {
        vec![
            pair(0.7, true),
            pair(0.5, false),
            pair(0.9, true),
            pair(0.5, true),
            pair(0.8, false),
            pair(0.7, true),
        ]
    }

    fn assert_close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    #[test]
    fn six_pair_roc_points_by_hand() {
        let pairs = six();
        let ranking = Ranking::new(&pairs).expect("valid");
        let roc = ranking.roc(Criterion::Home).expect("defined");
        let got: Vec<(Option<f64>, u64, u64, f64, f64)> = roc
            .points
            .iter()
            .map(|p| {
                (
                    p.threshold,
                    p.hits,
                    p.false_alarms,
                    p.false_alarm_rate,
                    p.recall,
                )
            })
            .collect();
        assert_eq!(
            got,
            [
                (None, 0, 0, 0.0, 0.0),
                (Some(0.9), 1, 0, 0.0, 0.25),
                (Some(0.8), 1, 1, 0.5, 0.25),
                (Some(0.7), 3, 1, 0.5, 0.75),
                (Some(0.5), 4, 2, 1.0, 1.0),
            ]
        );
    }

    #[test]
    fn six_pair_area_matches_the_mann_whitney_count() {
        // Of the 4 × 2 positive-negative pairs, positives win 4 and tie 1:
        // (4 + 0.5) / 8 = 0.5625.
        let pairs = six();
        let roc = Ranking::new(&pairs)
            .expect("valid")
            .roc(Criterion::Home)
            .expect("defined");
        assert_close(roc.area(), 0.5625);
    }

    #[test]
    fn six_pair_read_outs_by_hand() {
        let pairs = six();
        let roc = Ranking::new(&pairs)
            .expect("valid")
            .roc(Criterion::Home)
            .expect("defined");
        assert_close(roc.recall_at_false_alarm_rate(0.0), 0.25);
        assert_close(roc.recall_at_false_alarm_rate(0.25), 0.25);
        assert_close(roc.recall_at_false_alarm_rate(0.5), 0.75);
        // Halfway along the diagonal tie step (0.5, 0.75) → (1, 1).
        assert_close(roc.recall_at_false_alarm_rate(0.75), 0.875);
        assert_close(roc.recall_at_false_alarm_rate(1.0), 1.0);
        assert_eq!(roc.false_alarm_rate_at_recall(0.25), Some(0.0));
        assert_eq!(roc.false_alarm_rate_at_recall(0.5), Some(0.5));
        assert_close(
            roc.false_alarm_rate_at_recall(0.875).expect("reached"),
            0.75,
        );
        assert_eq!(roc.false_alarm_rate_at_recall(1.0), Some(1.0));
    }

    #[test]
    fn six_pair_zoom_clips_at_the_box_edge() {
        let pairs = six();
        let roc = Ranking::new(&pairs)
            .expect("valid")
            .roc(Criterion::Home)
            .expect("defined");
        let zoom = roc.zoomed(0.25, 0.5);
        let got: Vec<(f64, f64)> = zoom
            .iter()
            .map(|p| (p.false_alarm_rate, p.recall))
            .collect();
        assert_eq!(got, [(0.0, 0.0), (0.0, 0.25), (0.25, 0.25)]);
        // Area under min(recall, 0.5) on [0, 0.25] is 0.25 · 0.25, over the box 0.25 · 0.5.
        assert_close(roc.partial_area(0.25, 0.5), 0.5);
        // A box the curve leaves through its top: recall reaches 0.2 at fa 0.
        let top = roc.zoomed(0.25, 0.2);
        assert_eq!(
            top.last().map(|p| (p.false_alarm_rate, p.recall)),
            Some((0.0, 0.2))
        );
        assert_close(roc.partial_area(0.25, 0.2), 1.0);
    }

    #[test]
    fn thinning_keeps_the_ends_and_the_points_beyond_the_tolerance() {
        let point = |false_alarm_rate, recall| CurvePoint {
            false_alarm_rate,
            recall,
        };
        let curve = [
            point(0.0, 0.0),
            point(0.0, 0.05),
            point(0.0, 0.2),
            point(0.05, 0.25),
            point(0.5, 0.3),
            point(0.55, 0.3),
            point(1.0, 1.0),
        ];
        // Tolerance 0.1: (0, 0.05) is within it of (0, 0); (0, 0.2) is not;
        // (0.05, 0.25) is within it of (0, 0.2); (0.5, 0.3) is not; (0.55, 0.3)
        // is within it of (0.5, 0.3); the last point is always kept.
        let thinned = thin_curve(&curve, 0.1, 0.1);
        assert_eq!(
            thinned,
            [
                point(0.0, 0.0),
                point(0.0, 0.2),
                point(0.5, 0.3),
                point(1.0, 1.0)
            ]
        );
        assert_eq!(thin_curve(&curve, 0.0, 0.0), curve);
        assert_eq!(thin_curve(&[], 0.1, 0.1), []);
        assert_eq!(thin_curve(&curve[..1], 0.1, 0.1), curve[..1]);
    }

    #[test]
    fn perfect_and_reversed_rankings_have_area_one_and_zero() {
        let perfect = [
            pair(4.0, true),
            pair(3.0, true),
            pair(2.0, false),
            pair(1.0, false),
        ];
        let roc = Ranking::new(&perfect)
            .expect("valid")
            .roc(Criterion::Home)
            .expect("defined");
        assert_close(roc.area(), 1.0);
        assert_close(roc.partial_area(0.0003, 0.1), 1.0);
        let reversed = [
            pair(1.0, true),
            pair(2.0, true),
            pair(3.0, false),
            pair(4.0, false),
        ];
        let roc = Ranking::new(&reversed)
            .expect("valid")
            .roc(Criterion::Home)
            .expect("defined");
        assert_close(roc.area(), 0.0);
        assert_close(roc.partial_area(0.0003, 0.1), 0.0);
        assert_eq!(roc.false_alarm_rate_at_recall(0.5), Some(1.0));
    }

    #[test]
    fn one_tie_block_is_a_single_diagonal_step_with_area_one_half() {
        let pairs = [pair(1.0, true), pair(1.0, false), pair(1.0, true)];
        let roc = Ranking::new(&pairs)
            .expect("valid")
            .roc(Criterion::Home)
            .expect("defined");
        assert_eq!(roc.points.len(), 2);
        assert_close(roc.area(), 0.5);
    }

    #[test]
    fn roc_is_undefined_without_positives_or_negatives() {
        let all_pos = [pair(1.0, true), pair(2.0, true)];
        assert_eq!(
            Ranking::new(&all_pos)
                .expect("valid")
                .roc(Criterion::Home)
                .err(),
            Some(MetricsError::UndefinedRoc {
                criterion: Criterion::Home,
                positives: 2,
                negatives: 0
            })
        );
        let all_neg = [pair(1.0, false)];
        assert!(
            Ranking::new(&all_neg)
                .expect("valid")
                .roc(Criterion::Pose)
                .is_err()
        );
        assert!(
            Ranking::new(&[])
                .expect("valid")
                .roc(Criterion::Home)
                .is_err()
        );
    }

    #[test]
    fn pose_roc_counts_wrong_poses_as_false_alarms_over_n_home() {
        // Same six pairs, but the 0.9 positive has a wrong pose.
        let mut pairs = six();
        pairs[2].pose_correct = Some(false);
        let roc = Ranking::new(&pairs)
            .expect("valid")
            .roc(Criterion::Pose)
            .expect("defined");
        assert_eq!((roc.positives, roc.negatives), (4, 2));
        let got: Vec<(u64, u64, f64, f64)> = roc
            .points
            .iter()
            .map(|p| (p.hits, p.false_alarms, p.false_alarm_rate, p.recall))
            .collect();
        assert_eq!(
            got,
            [
                (0, 0, 0.0, 0.0),
                (0, 1, 0.5, 0.0),
                (0, 2, 1.0, 0.0),
                (2, 2, 1.0, 0.5),
                (3, 3, 1.5, 0.75),
            ]
        );
        // Cut at false-alarm rate 1: only the flat part counts.
        assert_close(roc.area(), 0.0);
        assert_eq!(roc.false_alarm_rate_at_recall(0.8), None);
        assert_eq!(roc.false_alarm_rate_at_recall(0.5), Some(1.0));
    }
}
