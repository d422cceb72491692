//! The evaluation stage (docs/design.md §5): every measure's scores against
//! the ground truth, as the chapter reads them (home recognition, pose
//! success, the top links of Fig. 4.2–4.4) and as we add (room
//! recognition, pose success by distance, the calibration of
//! probabilities). It returns typed evaluations; the report only draws and
//! writes them.

use anyhow::{Context, Result, anyhow};
use dataset::{Dataset, PairId};
use metrics::{HomeId, Poses, RocCurve, ScoredPair};
use serde::Serialize;

use crate::measures::{PairScore, PriorChoice};
use crate::stages::PerPairTiming;
use crate::stages::ground_truth::{self, PairTruth};
use crate::stages::scoring::{MeasureScores, ScoredPairs};

/// One measure evaluated: its pairs, its numbers and its curves.
pub struct MeasureEvaluation {
    /// The measure's pairs with their scores and truth.
    pub measure: EvaluatedMeasure,
    /// Its numbers, as `summary.json` holds them.
    pub summary: MeasureSummary,
    /// Its ROC curves, thinned for drawing.
    pub curves: Curves,
    /// The top K links of the confusion matrix (Fig. 4.2–4.4).
    pub top_links: Vec<metrics::Link>,
    /// Its time per pair (Table 4.3).
    pub timing: PerPairTiming,
}

/// A measure's ROC curves as (false-alarm rate, recall) points, thinned to
/// about a thousandth of each axis of the range drawn; `None` where the
/// curve is undefined (or the measure has no poses, or no rooms).
pub struct Curves {
    /// Home recognition (Fig. 4.5a).
    pub home: Option<CurvePoints>,
    /// Home recognition up to the zoom's false-alarm rate and recall (Fig. 4.5b).
    pub home_zoom: Option<CurvePoints>,
    /// Pose success (Fig. 4.6), up to [`pose_zoom`].
    pub pose: Option<CurvePoints>,
    /// Room recognition within homes.
    pub room: Option<CurvePoints>,
}

/// A curve's (false-alarm rate, recall) points.
pub type CurvePoints = Vec<(f64, f64)>;

/// The (false-alarm rate, recall) range of the home-recognition zoom.
pub fn home_zoom(config: &metrics::MetricsConfig) -> (f64, f64) {
    (config.zoom_false_alarm_rate_max, config.zoom_recall_max)
}

/// The (false-alarm rate, recall) range of the pose-success curves.
pub fn pose_zoom(config: &metrics::MetricsConfig) -> (f64, f64) {
    (config.zoom_false_alarm_rate_max * 10.0, 0.2)
}

impl Curves {
    fn of(
        home: Option<&RocCurve>,
        pose: Option<&RocCurve>,
        room: Option<CurvePoints>,
        config: &metrics::MetricsConfig,
    ) -> Self {
        let zoomed = |roc: &RocCurve, (fa_max, recall_max): (f64, f64)| {
            thinned(&roc.zoomed(fa_max, recall_max), fa_max, recall_max)
        };
        Self {
            home: home.map(whole_curve),
            home_zoom: home.map(|roc| zoomed(roc, home_zoom(config))),
            pose: pose.map(|roc| zoomed(roc, pose_zoom(config))),
            room,
        }
    }
}

/// A whole ROC curve, thinned.
fn whole_curve(roc: &RocCurve) -> Vec<(f64, f64)> {
    thinned(&roc.curve_points(), 1.0, 1.0)
}

/// A curve thinned to about a thousandth of each axis, as plot points.
fn thinned(points: &[metrics::CurvePoint], x_range: f64, y_range: f64) -> Vec<(f64, f64)> {
    metrics::thin_curve(points, x_range / 1000.0, y_range / 1000.0)
        .iter()
        .map(|p| (p.false_alarm_rate, p.recall))
        .collect()
}

/// The evaluation of one measure, as `summary.json` holds it.
#[derive(Clone, Debug, Serialize)]
pub struct MeasureSummary {
    /// `Features`, `RANSAC`, `LUT128`, …
    pub label: String,
    /// The metrics (home recognition and pose success).
    pub metrics: metrics::MetricsSummary,
    /// Room recognition within homes, with room labels: the same metrics
    /// over the pairs of one home whose images both have a room, "correct"
    /// meaning the same room.
    pub rooms: Option<metrics::MetricsSummary>,
    /// Pairs for which the measure had no pose (too few correspondences or
    /// no model), for measures that estimate poses.
    pub pairs_without_pose: Option<u64>,
    /// Pose success of same-home pairs by camera distance, for measures
    /// that estimate poses.
    pub pose_by_distance: Option<Vec<PoseSuccessBin>>,
    /// Reliability, Brier score and log-loss, for measures whose
    /// similarity is a probability.
    pub calibration: Option<MeasureCalibration>,
    /// The prior of a same-place probability: the training run's, and the
    /// one used.
    pub same_place_prior: Option<PriorChoice>,
}

/// Evaluates one measure's scores. `evaluation_truth` is the ground truth
/// of the evaluation pairs; a sequence measure's own pairs get theirs here.
pub fn evaluate(
    scores: &MeasureScores,
    dataset: &Dataset,
    evaluation_truth: &[PairTruth],
    config: &metrics::MetricsConfig,
) -> Result<MeasureEvaluation> {
    let homes = ground_truth::home_names(dataset);
    let own_truth;
    let truth = match &scores.pairs {
        ScoredPairs::Evaluation => evaluation_truth,
        ScoredPairs::Own(pairs) => {
            own_truth = ground_truth::pair_truth(dataset, pairs);
            &own_truth
        }
    };
    let measure = EvaluatedMeasure::of(scores, truth, &homes, config)?;
    let label = &measure.label;
    let evaluation = metrics::evaluate(&measure.pairs, homes.len(), measure.poses, config)
        .map_err(|e| anyhow!("evaluating {label}: {e}"))?;
    let top_links = evaluation
        .ranking
        .top_links(evaluation.summary.confusion.k, config.link_intensity)
        .map_err(|e| anyhow!("links of {label}: {e}"))?;
    let (rooms, room_curve) = match &measure.room_pairs {
        Some(room_pairs) => {
            let rooms = ground_truth::room_names(dataset).len();
            let evaluation =
                metrics::evaluate(&room_pairs.pairs, rooms, Poses::NotEstimated, config)
                    .map_err(|e| anyhow!("evaluating {label} on rooms: {e}"))?;
            let curve = evaluation.home_roc.as_ref().map(whole_curve);
            (Some(evaluation.summary), curve)
        }
        None => (None, None),
    };
    let curves = Curves::of(
        evaluation.home_roc.as_ref(),
        evaluation.pose_roc.as_ref(),
        room_curve,
        config,
    );
    let summary = MeasureSummary {
        label: label.clone(),
        metrics: evaluation.summary,
        rooms,
        pose_by_distance: measure.pose_by_distance.clone(),
        pairs_without_pose: measure.pairs_without_pose,
        calibration: measure.calibration.clone(),
        same_place_prior: measure.prior,
    };
    Ok(MeasureEvaluation {
        measure,
        summary,
        curves,
        top_links,
        timing: scores.timing.clone(),
    })
}

/// One measure's pairs, ready for the metrics.
pub struct EvaluatedMeasure {
    /// `Features`, `RANSAC`, `LUT128`, …
    pub label: String,
    /// Whether pose success is evaluated.
    pub poses: Poses,
    /// Whether the pairs are the measure's own (a sequence measure's) rather
    /// than the evaluation pairs.
    pub own_pairs: bool,
    /// The evaluated pairs.
    pub pair_ids: Vec<PairId>,
    /// Their scores and correctness, index-aligned with `pair_ids`.
    pub pairs: Vec<ScoredPair>,
    /// The chapter's similarity of each pair.
    pub similarity: Vec<f64>,
    /// The estimated θ of each pair, where the measure estimated one.
    pub theta_rad: Vec<Option<f64>>,
    /// Room recognition within homes: the pairs of one home whose images
    /// both have a room, with room indices in place of home indices (and
    /// no pose correctness: pose success is the home tables'); `None`
    /// without room labels.
    pub room_pairs: Option<RoomPairs>,
    /// Pairs without a pose estimate (pose measures only).
    pub pairs_without_pose: Option<u64>,
    /// Pose success of same-home pairs by camera distance (pose measures only).
    pub pose_by_distance: Option<Vec<PoseSuccessBin>>,
    /// How well the similarity predicts "same home" and "same place", for
    /// measures whose similarity is a probability.
    pub calibration: Option<MeasureCalibration>,
    /// The prior of a same-place probability.
    pub prior: Option<PriorChoice>,
}

/// The upper ends of the distance bins of the pose-success table, metres
/// (the last bin is open).
pub const POSE_DISTANCE_BINS_M: [f64; 3] = [1.0, 2.0, 4.0];

/// Pose success of the same-home pairs whose cameras are in one distance bin.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PoseSuccessBin {
    /// Lower end of the bin, metres.
    pub from_m: f64,
    /// Upper end, metres (`None`: open).
    pub to_m: Option<f64>,
    /// Same-home pairs in the bin.
    pub pairs: u64,
    /// Of them, pairs whose estimated θ is within the pose-success threshold
    /// (a pair without a pose counts as a failure).
    pub correct: u64,
    /// The fewest and most correct pairs over the measure's seeds, for a
    /// measure estimated with several (RANSAC on small datasets).
    pub correct_over_seeds: Option<(u64, u64)>,
}

impl PoseSuccessBin {
    /// The bins of same-home pairs given as (distance, pose correct).
    pub fn table(pairs: impl Iterator<Item = (f64, bool)>) -> Vec<Self> {
        let mut bins: Vec<Self> = std::iter::once(0.0)
            .chain(POSE_DISTANCE_BINS_M)
            .enumerate()
            .map(|(k, from_m)| Self {
                from_m,
                to_m: POSE_DISTANCE_BINS_M.get(k).copied(),
                pairs: 0,
                correct: 0,
                correct_over_seeds: None,
            })
            .collect();
        for (distance, correct) in pairs {
            let k = POSE_DISTANCE_BINS_M
                .iter()
                .position(|&to| distance < to)
                .unwrap_or(POSE_DISTANCE_BINS_M.len());
            bins[k].pairs += 1;
            bins[k].correct += u64::from(correct);
        }
        bins
    }
}

/// The calibration of a probabilistic measure's similarity against the two
/// events it could be read as predicting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MeasureCalibration {
    /// Against "the two images are of the same home".
    pub same_home: metrics::Calibration,
    /// Against "same home, cameras within `same_place_radius_m`", over the
    /// pairs that are either that or another place (`MetricsConfig::same_place`).
    pub same_place: metrics::Calibration,
    /// The same-place calibration of the pairs within each home, then of
    /// the pairs across homes (`"across homes"`), where there are any.
    pub same_place_by_home: Vec<(String, metrics::Calibration)>,
}

/// One pair as the calibration sees it: its probability, the homes of its
/// two images and the distance between the cameras.
struct CalibratedPair {
    probability: f64,
    homes: (u16, u16),
    distance_m: f64,
}

impl MeasureCalibration {
    /// The calibration of the pairs' probabilities.
    fn of(
        pairs: &[CalibratedPair],
        home_names: &[String],
        config: &metrics::MetricsConfig,
    ) -> Result<Self> {
        let bins = config.calibration_bins;
        let same_home: Vec<bool> = pairs.iter().map(|p| p.homes.0 == p.homes.1).collect();
        let probabilities: Vec<f64> = pairs.iter().map(|p| p.probability).collect();
        let place = |keep: &dyn Fn(&CalibratedPair) -> bool| -> (Vec<f64>, Vec<bool>) {
            pairs
                .iter()
                .filter(|p| keep(p))
                .filter_map(|p| {
                    let event = config.same_place(p.homes.0 == p.homes.1, p.distance_m)?;
                    Some((p.probability, event))
                })
                .unzip()
        };
        let (place_probabilities, same_place) = place(&|_| true);
        let mut by_home = Vec::new();
        let groups = (0..home_names.len())
            .map(|h| (home_names[h].clone(), Some(h as u16)))
            .chain([("across homes".to_string(), None)]);
        for (name, home) in groups {
            let (p, event) = place(&|pair| match home {
                Some(h) => pair.homes == (h, h),
                None => pair.homes.0 != pair.homes.1,
            });
            if !p.is_empty() {
                by_home.push((name, metrics::calibration(&p, &event, bins)?));
            }
        }
        Ok(Self {
            same_home: metrics::calibration(&probabilities, &same_home, bins)?,
            same_place: metrics::calibration(&place_probabilities, &same_place, bins)?,
            same_place_by_home: by_home,
        })
    }
}

impl EvaluatedMeasure {
    /// A measure's scores with the ground truth of its pairs. The scores
    /// under further seeds (`scores.reseeded`) give the spread of the
    /// pose-success table.
    pub fn of(
        scores: &MeasureScores,
        truth: &[PairTruth],
        home_names: &[String],
        config: &metrics::MetricsConfig,
    ) -> Result<Self> {
        let pose_threshold_rad = config.pose_success_threshold_rad;
        let pairs: Vec<ScoredPair> = scores
            .scores
            .iter()
            .zip(truth)
            .map(|(s, t)| ScoredPair {
                score: s.rank_score,
                home_i: HomeId(t.home_i),
                home_j: HomeId(t.home_j),
                pose_correct: if scores.estimates_pose && t.home_i == t.home_j {
                    s.theta_rad.map(|theta| {
                        metrics::pose_success(theta, t.pose.theta_rad, pose_threshold_rad)
                    })
                } else {
                    None
                },
            })
            .collect();
        let room_pairs = room_pairs(pairs.iter().zip(truth).map(|(p, t)| {
            let rooms = (t.home_i == t.home_j).then_some((t.room_i, t.room_j));
            (p, rooms)
        }));
        let calibration = scores
            .similarity_is_probability
            .then(|| {
                let pairs: Vec<CalibratedPair> = scores
                    .scores
                    .iter()
                    .zip(truth)
                    .map(|(s, t)| CalibratedPair {
                        probability: s.similarity,
                        homes: (t.home_i, t.home_j),
                        distance_m: t.baseline_m,
                    })
                    .collect();
                MeasureCalibration::of(&pairs, home_names, config)
            })
            .transpose()
            .with_context(|| format!("calibrating {}", scores.label))?;
        let pose_table = |scores: &[PairScore]| {
            PoseSuccessBin::table(
                scores
                    .iter()
                    .zip(truth)
                    .filter(|(_, t)| t.home_i == t.home_j)
                    .map(|(s, t)| {
                        let correct = s.theta_rad.is_some_and(|theta| {
                            metrics::pose_success(theta, t.pose.theta_rad, pose_threshold_rad)
                        });
                        (t.baseline_m, correct)
                    }),
            )
        };
        let pose_by_distance = scores.estimates_pose.then(|| {
            let mut bins = pose_table(&scores.scores);
            if !scores.reseeded.is_empty() {
                let others: Vec<Vec<PoseSuccessBin>> =
                    scores.reseeded.iter().map(|s| pose_table(s)).collect();
                for (k, bin) in bins.iter_mut().enumerate() {
                    let counts = others.iter().map(|o| o[k].correct).chain([bin.correct]);
                    let (low, high) =
                        counts.fold((u64::MAX, 0), |(lo, hi), c| (lo.min(c), hi.max(c)));
                    bin.correct_over_seeds = Some((low, high));
                }
            }
            bins
        });
        Ok(Self {
            label: scores.label.clone(),
            pose_by_distance,
            poses: if scores.estimates_pose {
                Poses::Estimated
            } else {
                Poses::NotEstimated
            },
            own_pairs: matches!(scores.pairs, ScoredPairs::Own(_)),
            pair_ids: truth.iter().map(|t| t.pair).collect(),
            pairs,
            similarity: scores.scores.iter().map(|s| s.similarity).collect(),
            theta_rad: scores.scores.iter().map(|s| s.theta_rad).collect(),
            room_pairs,
            pairs_without_pose: scores.estimates_pose.then(|| {
                scores
                    .scores
                    .iter()
                    .filter(|s| s.theta_rad.is_none())
                    .count() as u64
            }),
            calibration,
            prior: scores.prior,
        })
    }
}

/// The pairs of room recognition (see [`EvaluatedMeasure::room_pairs`]).
#[derive(Clone, Debug)]
pub struct RoomPairs {
    /// The pairs, with room indices in place of home indices.
    pub pairs: Vec<ScoredPair>,
    /// The index of each among the measure's pairs.
    pub of_pair: Vec<usize>,
}

/// The room-recognition pairs of scored pairs, each given with its two
/// rooms when its images are of one home; `None` when no pair of one home
/// has rooms on both images.
fn room_pairs<'a>(
    pairs: impl Iterator<Item = (&'a ScoredPair, Option<(Option<u16>, Option<u16>)>)>,
) -> Option<RoomPairs> {
    let mut within = RoomPairs {
        pairs: Vec::new(),
        of_pair: Vec::new(),
    };
    for (k, (pair, rooms)) in pairs.enumerate() {
        if let Some((Some(i), Some(j))) = rooms {
            within.pairs.push(ScoredPair {
                home_i: HomeId(i),
                home_j: HomeId(j),
                pose_correct: None,
                ..*pair
            });
            within.of_pair.push(k);
        }
    }
    (!within.pairs.is_empty()).then_some(within)
}
