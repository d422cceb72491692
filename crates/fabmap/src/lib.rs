//! FAB-MAP, the chapter's fourth similarity measure (§4.4.3; docs/design.md §4.4):
//! appearance-only place recognition over bags of visual words, computed
//! exactly as openFABMAP computes it (Cummins and Newman 2008, 2009;
//! openFABMAP by Glover and Maddern).
//!
//! * Input: training and test images as bags of words ([`bow`]), either
//!   read from the fixture text format or made by quantising `surf32`
//!   descriptors with a [`vocabulary`] learnt on the training run.
//! * Stages: the Chow-Liu tree over the training words ([`chow_liu`]), the
//!   observation model, FAB-MAP 2.0 with its inverted index (or FAB-MAP 1.0
//!   with the mean-field new place, or the naive-Bayes model), and the
//!   sequential protocol "All": each test image is scored against the
//!   earlier ones, then added as a new place ([`inference`]).
//! * Output: per test image i, p(image i is at the place of image j), j < i,
//!   and p(new place), normalised and smoothed as openFABMAP does; also the
//!   unnormalised scores. [`mod@format`] writes them in openFABMAP's layouts.
//!
//! The chapter states no FAB-MAP equation (it uses the published method);
//! every formula here is openFABMAP's, documented in
//! `tests/fixtures/fabmap/README.md` and reproduced to 1e-9 or better on
//! those reference outputs.
//!
//! ```
//! use fabmap::{FabmapConfig, run_on_bow_text};
//!
//! // Two words that always occur together, and a third one.
//! let train = "# V=3 images=4\n0 1 2\n0 1\n\n\n";
//! let test = "# V=3 images=3\n0 1\n2\n0 1\n";
//! let out = run_on_bow_text(train, test, &FabmapConfig::default()).unwrap();
//! assert_eq!(out.tree.root().0, 0);
//! // Row 0: with an empty map the only hypothesis is a new place.
//! assert_eq!(out.rows[0].p_new_place, 1.0);
//! // Image 2 sees what image 0 saw: it matches image 0 better than image 1.
//! assert!(out.rows[2].p_map[0] > out.rows[2].p_map[1]);
//! assert!(out.matrix_text.starts_with("1 0 0\n"));
//! ```

pub mod bow;
pub mod chow_liu;
pub mod config;
pub mod error;
pub mod format;
pub mod inference;
pub mod vocabulary;

/// The version of the crate's numbers: bump it whenever the vocabulary,
/// the tree or the inference give other results for the same inputs (the
/// pipeline's FAB-MAP cache is keyed by it). The inference is pinned by
/// openFABMAP's outputs (`tests/fixtures.rs`); `tests/fingerprint.rs`
/// holds the hash of a seeded vocabulary's word assignments.
pub const ALGORITHM_VERSION: u32 = 1;

pub use bow::{BagOfWords, BowSet, MAX_VOCABULARY, WordId};
pub use chow_liu::{ChowLiuTree, MAX_TREE_VOCABULARY, train_chow_liu};
pub use config::FabmapConfig;
pub use error::FabmapError;
pub use format::{MatrixStyle, format_g, matrix_text};
pub use inference::{
    BayesModel, DetectorModel, Fabmap, Fabmap1, Fabmap2, FabmapVersion, ObservationModel,
    QueryScores, SequenceRow, normalise, run_sequence,
};
pub use vocabulary::{Vocabulary, VocabularyConfig, train_vocabulary};

/// Everything [`run_on_bow_text`] and [`run_on_bags`] compute.
#[derive(Clone, Debug)]
pub struct FabmapOutputs {
    /// The Chow-Liu tree trained on the training images.
    pub tree: ChowLiuTree,
    /// One row per test image.
    pub rows: Vec<SequenceRow>,
    /// The N x N probability matrix in the layout of `fabmap2_all_full.txt`.
    pub matrix_text: String,
    /// The unnormalised scores in the same layout (`*_loglik_full.txt`).
    pub log_likelihood_text: String,
    /// The tree in the layout of `chow_liu_tree.csv`.
    pub tree_csv_text: String,
}

/// openFABMAP's command-line workflow on bag-of-words texts (the fixture
/// format, see [`bow`]): parses both, then [`run_on_bags`]. Errors name
/// the offending line of the text.
pub fn run_on_bow_text(
    train: &str,
    test: &str,
    config: &FabmapConfig,
) -> Result<FabmapOutputs, FabmapError> {
    let training = BowSet::parse(train)?;
    let testing = BowSet::parse(test)?;
    testing.expect_vocabulary_size("test bag-of-words file", training.vocabulary_size())?;
    run_on_bags(&training, &testing, config)
}

/// Trains the Chow-Liu tree on `training` (also for the naive model, as
/// openFABMAP does), runs the `test` sequence with place addition "All"
/// (each image scored against the earlier ones, then added), and formats
/// the results. `config.version`, `model`, the detector and
/// `lower_info_bound` apply; the vocabulary settings do not.
pub fn run_on_bags(
    training: &BowSet,
    test: &BowSet,
    config: &FabmapConfig,
) -> Result<FabmapOutputs, FabmapError> {
    config.validate()?;
    if test.vocabulary_size() != training.vocabulary_size() {
        return Err(FabmapError::VocabularyMismatch {
            what: "test images",
            expected: training.vocabulary_size(),
            found: test.vocabulary_size(),
        });
    }
    let tree = train_chow_liu(training, config.lower_info_bound)?;
    let model = ObservationModel::new(tree.clone(), config.detector(), config.model)?;
    let mut fabmap = Fabmap::new(config.version, model, training.images())?;
    let rows = run_sequence(&mut fabmap, test.images())?;
    let probabilities: Vec<Vec<f64>> = rows.iter().map(SequenceRow::probability_row).collect();
    let scores: Vec<Vec<f64>> = rows.iter().map(SequenceRow::score_row).collect();
    Ok(FabmapOutputs {
        tree_csv_text: tree.to_csv(),
        tree,
        matrix_text: matrix_text(&probabilities, MatrixStyle::Full),
        log_likelihood_text: matrix_text(&scores, MatrixStyle::Full),
        rows,
    })
}
