//! Correspondences between image pairs: pair lists, a fast brute-force
//! descriptor matcher, and a chunked on-disk store of the matches of millions
//! of pairs.
//!
//! * Pair lists (docs/design.md §5): [`all_pairs`] for the training run,
//!   [`sample_pairs`] (a seeded uniform 10 % sample without replacement of
//!   all pairs of the evaluation run) and [`every_kth`] (FAB-MAP's subset).
//! * Matching (docs/design.md §3; chapter §4.2.1: the `n_ij` point correspondences
//!   behind Eq. 4.1 and every later measure): inputs are two
//!   [`DescriptorSet`]s (row-major f32 descriptors, e.g. `surf32`), output the
//!   one-to-one [`Match`]es that pass Lowe's ratio test (0.8) and the mutual
//!   check, see [`match_descriptors`] for the exact semantics (ties, fewer
//!   than two candidates). The chapter does not say how it matched; these
//!   rules are the spec's. [`match_descriptors_naive`] is the exact reference
//!   the fast path is tested against. The fast path's first pass
//!   ([`FirstPass`]) runs on 16-bit quantised descriptors (AVX-512 VNNI,
//!   or AVX-VNNI on CPUs without AVX-512; the default), on 8-bit ones
//!   (Intel AMX tiles, AVX-512 VNNI or AVX-VNNI) or in f32 (AVX-512,
//!   AVX2+FMA or portable, chosen at run time, and where the CPU lacks
//!   VNNI), with exact re-checks of every close decision;
//!   for one image matched against many, [`PreparedDescriptors`] prepares
//!   it once and [`match_prepared`] gives the same matches.
//! * Storage: [`CorrespondenceStore`] keeps the matches of a pair list in
//!   checksummed, memory-mapped chunk files under a folder named by the
//!   [`StoreKey`] hash; interrupted runs resume and corrupt chunks are redone.
//!   This module does file I/O by design: it is the cache the `eval` binary
//!   uses. [`CorrespondenceStore::fill`] matches a chunk's pairs in parallel
//!   (rayon) and reports each finished pair to a caller-supplied callback,
//!   for the binary's progress bar ([`CorrespondenceStore::pending_pairs`]
//!   is its total).
//!
//! ```
//! use correspondences::{DescriptorSet, MatchConfig, match_descriptors};
//!
//! // Two 2-d descriptors per image; row 0 ↔ row 1 and row 1 ↔ row 0.
//! let a = [1.0f32, 0.0, 0.0, 1.0];
//! let b = [0.0f32, 0.9, 0.9, 0.0];
//! let a = DescriptorSet::new(&a, 2, None)?;
//! let b = DescriptorSet::new(&b, 2, None)?;
//! let m = match_descriptors(&a, &b, &MatchConfig::default())?;
//! assert_eq!(m.iter().map(|m| (m.i, m.j)).collect::<Vec<_>>(), [(0, 1), (1, 0)]);
//! assert!((m[0].distance - 0.1).abs() < 1e-6);
//! # Ok::<(), correspondences::CorrespondenceError>(())
//! ```

mod kernel;
mod matcher;
mod pairs;
mod store;

/// The version of the matcher's output: bump it whenever
/// [`match_descriptors`] gives other matches for the same descriptors and
/// configuration (stores of matches are keyed by it, through
/// [`StoreKey`]). `tests/fingerprint.rs` holds the hash of its output on
/// seeded descriptors.
pub const MATCHER_VERSION: u32 = 1;

pub use kernel::first_pass_in_use;
pub use matcher::{
    DescriptorSet, FirstPass, Match, MatchConfig, PreparedDescriptors, exact_distance_sq,
    match_descriptors, match_descriptors_naive, match_prepared,
};
pub use pairs::{all_pairs, every_kth, pair_count, sample_pairs};
pub use store::{
    CHUNK_FORMAT_VERSION, CorrespondenceStore, DEFAULT_PAIRS_PER_CHUNK, FillReport, MatchesView,
    StoreKey, hash_pairs,
};

use std::path::PathBuf;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum CorrespondenceError {
    /// A configuration value is out of range.
    #[error("invalid {field} = {value}: expected {expected}")]
    InvalidConfig {
        /// The field's name.
        field: &'static str,
        /// The offending value.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// Descriptors must have at least one dimension.
    #[error("descriptor dimension is 0: expected at least 1")]
    ZeroDimension,
    /// The data length is not a multiple of the dimension.
    #[error("{len} descriptor values are not a whole number of rows of {dim}")]
    RaggedDescriptors {
        /// Number of values.
        len: usize,
        /// Descriptor dimension.
        dim: usize,
    },
    /// A descriptor value is NaN or infinite.
    #[error("descriptor row {row}, component {col} is not finite: expected a finite value")]
    NonFiniteDescriptor {
        /// Row of the value.
        row: usize,
        /// Component of the value.
        col: usize,
    },
    /// The Laplacian signs do not have one entry per row.
    #[error("{len} Laplacian signs for {rows} descriptors: expected one per descriptor")]
    LaplacianLength {
        /// Number of signs.
        len: usize,
        /// Number of rows.
        rows: usize,
    },
    /// The two sets have different descriptor lengths.
    #[error("descriptor dimensions differ: {first} and {second}")]
    DimensionMismatch {
        /// Dimension of the first set.
        first: usize,
        /// Dimension of the second set.
        second: usize,
    },
    /// Laplacian gating was asked for but a set has no signs.
    #[error("laplacian_gating is on but a descriptor set has no Laplacian signs")]
    MissingLaplacian,
    /// The pair list given to the store does not hash to the key's pair hash.
    #[error("pair list hash {found} does not match the store key's {expected}")]
    PairListMismatch {
        /// Hash of the given list (hex).
        found: String,
        /// Hash in the key (hex).
        expected: String,
    },
    /// A pair index past the end of the store's pair list.
    #[error("pair index {index} out of range: the store holds {len} pairs")]
    PairIndexOutOfRange {
        /// The index asked for.
        index: u64,
        /// The number of pairs.
        len: u64,
    },
    /// The chunk holding a pair is not (validly) on disk yet.
    #[error("chunk {chunk} is not filled: run fill() first")]
    ChunkNotFilled {
        /// The chunk's index.
        chunk: u64,
    },
    /// A pair has more matches than a chunk's u32 offsets can hold.
    #[error("chunk {chunk} would hold {records} match records: expected at most 2^32 − 1")]
    ChunkTooLarge {
        /// The chunk's index.
        chunk: u64,
        /// Its record count.
        records: u64,
    },
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}
