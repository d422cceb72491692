//! The evaluation stage (chapter §4.4.1, docs/design.md §5): turns one measure's
//! scores of the evaluated image pairs into the chapter's numbers.
//!
//! * Input: a slice of [`ScoredPair`] (score, the two images' homes, and
//!   whether the estimated pose is correct, see [`pose_success`]), plus a
//!   [`MetricsConfig`].
//! * Output: a [`Ranking`] (sorted once, reused by every metric), from which
//!   come the top-K confusion matrix (Table 4.1, [`Ranking::confusion`]),
//!   the connectivity-graph links (Fig. 4.2–4.4, [`Ranking::top_links`]),
//!   the home-recognition and pose-success ROC curves (Eq. 4.6–4.9,
//!   Fig. 4.5–4.6, [`Ranking::roc`]) with their areas, zoom and read-outs,
//!   and the onset (Table 4.2, [`Ranking::onset`]) with a seeded bootstrap
//!   interval ([`Ranking::onset_interval`]). [`evaluate`] runs them all and
//!   returns a serialisable [`MetricsSummary`]; [`thin_curve`] shrinks a
//!   curve of a million steps for plotting.
//!
//! Choices the chapter leaves open, fixed here:
//! * Ties: pairs with equal scores form a tie block, which is one step of
//!   every ROC curve. Ties are pessimistic (docs/design.md §5): a block holding an
//!   incorrect pair ends a run of correct pairs before the block, and the
//!   order inside a block puts cross-home pairs first (then input order).
//! * Rank K cutting a tie block takes the block's pairs in that pessimistic
//!   order, so the confusion matrix holds exactly `min(K, pairs)` links and
//!   records the cut ([`TieCut`]).
//! * P_home and N_home are counted over the evaluated pairs, not over all
//!   pairs of the images (docs/design.md §5); the pose-success curve uses the same
//!   denominators, so its false-alarm rate can exceed 1.
//! * Areas, read-outs and the zoom follow the curve's straight segments (a
//!   mixed tie block is a diagonal step).
//!
//! Everything is single-threaded and pure (no I/O): on 1.3 million pairs
//! the suite takes a fraction of a second, dominated by the one sort.
//!
//! ```
//! use metrics::{evaluate, Criterion, HomeId, MetricsConfig, Poses, ScoredPair, TopK};
//!
//! let pair = |score, a, b| ScoredPair {
//!     score,
//!     home_i: HomeId(a),
//!     home_j: HomeId(b),
//!     pose_correct: None,
//! };
//! // Ranked: same home, same home, cross-home, same home.
//! let pairs = [pair(0.9, 0, 0), pair(0.2, 1, 1), pair(0.8, 1, 1), pair(0.5, 0, 1)];
//! let config = MetricsConfig { top_k: TopK::Fixed { k: 3 }, ..MetricsConfig::default() };
//! let eval = evaluate(&pairs, 2, Poses::NotEstimated, &config)?;
//! assert_eq!(eval.summary.home.onset.onset, 2);
//! assert_eq!(eval.summary.confusion.rows(), vec![vec![1, 1], vec![1, 1]]);
//! assert_eq!(eval.ranking.onset(Criterion::Home), 2);
//! // Positives win 2 of 3 comparisons with the negative: area 2/3.
//! let area = eval.home_roc.expect("both classes present").area();
//! assert!((area - 2.0 / 3.0).abs() < 1e-12);
//! # Ok::<(), metrics::MetricsError>(())
//! ```

mod bootstrap;
mod calibration;
mod config;
mod evaluate;
mod ranking;
mod roc;
mod topk;

pub use bootstrap::OnsetInterval;
pub use calibration::{Calibration, LOG_LOSS_EPSILON, ReliabilityBin, calibration};
pub use config::{MetricsConfig, TopK};
pub use evaluate::{CriterionSummary, Evaluation, MetricsSummary, Poses, evaluate};
pub use ranking::{Criterion, HomeId, Ranking, ScoredPair, TieBlock, pose_success};
pub use roc::{CurvePoint, RocCurve, RocPoint, thin_curve};
pub use topk::{ConfusionMatrix, Link, LinkIntensity, TieCut, scaled_k};

/// Errors of the metrics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// Calibration needs one outcome per prediction.
    #[error("calibration: {predictions} predictions for {outcomes} outcomes; expected one each")]
    LengthMismatch {
        /// Predictions given.
        predictions: usize,
        /// Outcomes given.
        outcomes: usize,
    },
    /// Calibration needs at least one pair and one bin.
    #[error("calibration: {pairs} pairs in {bins} bins; expected at least one of each")]
    EmptyCalibration {
        /// Pairs given.
        pairs: usize,
        /// Bins asked for.
        bins: usize,
    },
    /// A calibrated measure's prediction is not a probability.
    #[error("calibration: prediction {index} is {value}; expected a probability in [0, 1]")]
    NotAProbability {
        /// Index of the pair in the input.
        index: usize,
        /// The value given.
        value: f64,
    },
    /// A pair's score is NaN, which cannot be ranked.
    #[error("pair {index} has a NaN score; expected a number (±infinity is allowed)")]
    NanScore {
        /// Index of the pair in the input.
        index: usize,
    },
    /// More pairs than ranks can index.
    #[error("{pairs} pairs given; expected at most {max}")]
    TooManyPairs {
        /// Number of pairs given.
        pairs: usize,
        /// The limit (`u32::MAX`).
        max: usize,
    },
    /// A pair names a home outside the confusion matrix.
    #[error("pair {pair_index} names home {home}; expected a home below {homes}")]
    HomeOutOfRange {
        /// Index of the pair in the input.
        pair_index: usize,
        /// The home it names.
        home: u16,
        /// Number of homes of the matrix.
        homes: usize,
    },
    /// An ROC curve needs both positives and negatives.
    #[error(
        "the {criterion} ROC is undefined: {positives} positives and {negatives} negatives; \
         expected at least one of each"
    )]
    UndefinedRoc {
        /// The curve asked for.
        criterion: Criterion,
        /// P_home.
        positives: u64,
        /// N_home.
        negatives: u64,
    },
    /// Score-based link intensity met an infinite score.
    #[error(
        "pair {pair_index} has score {score}; score-based link intensity expects finite scores"
    )]
    NonFiniteScore {
        /// Index of the pair in the input.
        pair_index: usize,
        /// Its score.
        score: f64,
    },
    /// K cannot be scaled from a chapter with no pairs.
    #[error("pairs_chapter is 0; expected the chapter's number of pairs (at least 1)")]
    ZeroChapterPairs,
    /// A function argument is out of range.
    #[error("argument `{name}` is {value}; expected {expected}")]
    InvalidArgument {
        /// The argument's name.
        name: &'static str,
        /// Its value.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// A [`MetricsConfig`] field is out of range.
    #[error("config field `{field}` is {value}; expected {expected}")]
    InvalidConfig {
        /// The field's name.
        field: &'static str,
        /// Its value.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
}
