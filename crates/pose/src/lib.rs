//! Planar relative pose from bearing correspondences, and the two baseline
//! similarity measures of the chapter: Features (Eq. 4.1) and RANSAC
//! (Eq. 4.2), docs/design.md §2, §4.1, §4.2.
//!
//! * Input: the correspondences of one image pair as [`dataset::BearingPair`]s
//!   (unit bearings in both camera frames), the feature counts `F_i`, `F_j`,
//!   a [`RansacConfig`] and a caller-owned RNG (derive it per pair with
//!   [`pair_rng`] so results do not depend on threads).
//! * Output: [`RansacScore`] (similarity `S_R`, the estimated
//!   [`dataset::RelativePose`] or `None` for "no model", the inlier count) or
//!   [`PoseEstimate`] with the model, counts of trials and degenerate
//!   samples; [`features_similarity`] for `S_F`.
//!
//! Pieces (docs/design.md §2, §4.2), each usable on its own:
//! * [`PlanarEssential`]: `E = [[0,0,e13],[0,0,e23],[e31,e32,0]]` with
//!   `u_iᵀ E u_j = 0`, pose ↔ E, projection onto the planar-E manifold, the
//!   spherical Sampson distance, cheirality.
//! * [`solve_minimal`] (three rows, null vector) and [`solve_least_squares`]
//!   (weighted, smallest right singular vector via the 4×4 normal matrix).
//! * [`sample_three`], [`required_trials`] (adaptive termination),
//!   [`refine_irls`] (Cauchy IRLS), glued by [`estimate_planar_pose`].
//! * [`sweep_threshold`]: choose `c` on the training run.
//! * [`csv_io`]: parsing and writing for the `pose` command.
//! * [`synthetic`]: planar scenes with known pose for tests and benchmarks.
//!
//! Departures from the chapter: Eq. 4.2's `H(d − c)` literally counts
//! outliers; we count inliers `d < c` (docs/design.md §4.2). The three-point solver is
//! linear (docs/design.md §4.2), not a minimal two-point solver with the manifold
//! constraint.
//!
//! ```
//! use pose::synthetic::{SceneConfig, planar_pair, PIXEL_1024_RAD};
//! use pose::{RansacConfig, pair_rng, ransac_similarity, rotation_error_rad};
//! use dataset::{ImageId, PairId};
//!
//! let pair = PairId::new(ImageId(1), ImageId(2)).unwrap();
//! let mut rng = pair_rng(2024, pair);
//! let scene = planar_pair(
//!     &SceneConfig { n: 100, outlier_fraction: 0.4, noise_rad: 0.5 * PIXEL_1024_RAD, ..SceneConfig::default() },
//!     &mut rng,
//! ).unwrap();
//! let score = ransac_similarity(&scene.correspondences, 400, 400, &RansacConfig::default(), &mut rng);
//! let pose = score.pose.expect("60 inliers give a model");
//! assert!(rotation_error_rad(&pose, &scene.truth) < 0.01);
//! assert!(score.inliers >= 55 && score.inliers <= 65);
//! assert!((score.similarity - score.inliers as f64 / 400.0).abs() < 1e-15);
//! ```

mod blocked;
pub mod csv_io;
mod essential;
mod measures;
mod ransac;
mod solver;
mod sweep;
pub mod synthetic;

pub use csv_io::{
    PairCorrespondences, PoseCsvRow, estimate_csv_rows, read_correspondences_csv, write_pose_csv,
};
pub use essential::{PlanarEssential, direction_error_rad, rotation_error_rad};
pub use measures::{RansacScore, features_similarity, ransac_similarity};
pub use ransac::{
    PlanarFit, PoseEstimate, RansacConfig, SAMPLE_SIZE, estimate_planar_pose, inlier_mask,
    label_rng, pair_rng, refine_irls, required_trials, sample_three,
};
pub use solver::{solve_least_squares, solve_minimal};

/// The version of the estimator's output: bump it whenever
/// [`estimate_planar_pose`] (and so [`ransac_similarity`] and the
/// threshold sweep) gives other results for the same correspondences,
/// configuration and seed (caches of scores are keyed by it).
/// `tests/fingerprint.rs` holds the hash of its output on synthetic pairs.
pub const ESTIMATOR_VERSION: u32 = 1;
pub use sweep::{ThresholdRow, ThresholdSweep, TrainingPair, pick_threshold, sweep_threshold};

/// Errors of the pose crate.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// A configuration field is out of range.
    #[error("invalid config field `{field}` = {value}: expected {expected}")]
    InvalidConfig {
        /// The field's name.
        field: &'static str,
        /// The offending value.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// An input that must not be empty was empty.
    #[error("no {what} given: expected at least one")]
    EmptyInput {
        /// What was empty.
        what: &'static str,
    },
    /// The CSV header is not the expected one.
    #[error("CSV header is `{found}`: expected `{expected}`")]
    CsvHeader {
        /// The header found (empty for an empty file).
        found: String,
        /// The header expected.
        expected: &'static str,
    },
    /// A CSV field is missing, unparsable or out of range.
    #[error("CSV line {line}, field `{field}` = `{value}`: expected {expected}")]
    CsvField {
        /// 1-based line number (the header is line 1).
        line: u64,
        /// The column's name (or `row` for a wrong column count).
        field: &'static str,
        /// The offending text.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// The CSV could not be read (I/O, invalid UTF-8, ...).
    #[error("reading CSV{}: {message}", line.map_or(String::new(), |l| format!(" (line {l})")))]
    CsvRead {
        /// The line, when known.
        line: Option<u64>,
        /// The underlying error.
        message: String,
    },
    /// The CSV could not be written.
    #[error("writing CSV: {message}")]
    CsvWrite {
        /// The underlying error.
        message: String,
    },
}
