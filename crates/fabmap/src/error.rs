//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong in the FAB-MAP stage. Each variant carries
/// the offending value and what was expected; text-format errors name the
/// 1-based line.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FabmapError {
    /// A bag-of-words text holds no line at all.
    #[error("bag-of-words text is empty: expected a header line `# V=<V> images=<n>`")]
    EmptyBowText,
    /// The first line is not `# V=<V> images=<n>`.
    #[error("line {line}: expected header `# V=<V> images=<n>`, found {found:?}")]
    BadBowHeader {
        /// 1-based line number.
        line: usize,
        /// The line as found.
        found: String,
    },
    /// The number of image lines differs from the header's `images=`.
    #[error("line {line}: header announces {expected} images, found {found} image lines")]
    ImageCountMismatch {
        /// The line where the mismatch shows: the first surplus line, or the header.
        line: usize,
        /// Image count announced by the header.
        expected: usize,
        /// Image lines found.
        found: usize,
    },
    /// A token on an image line is not a non-negative integer.
    #[error("line {line}: token {token:?} is not a word index (expected a non-negative integer)")]
    BadWordToken {
        /// 1-based line number.
        line: usize,
        /// The token as found.
        token: String,
    },
    /// A word index is not below the vocabulary size.
    #[error("line {line}: word {word} is out of range: expected < V = {vocabulary_size}")]
    WordOutOfRange {
        /// 1-based line number.
        line: usize,
        /// The offending word index.
        word: u64,
        /// The vocabulary size V.
        vocabulary_size: usize,
    },
    /// Word indices of a line are not ascending.
    #[error("line {line}: word {word} follows {previous}: expected ascending word indices")]
    UnsortedWords {
        /// 1-based line number.
        line: usize,
        /// The previous index on the line.
        previous: u32,
        /// The index that breaks the order.
        word: u32,
    },
    /// A word index appears twice on a line.
    #[error("line {line}: word {word} appears twice: expected each word at most once")]
    DuplicateWord {
        /// 1-based line number.
        line: usize,
        /// The repeated index.
        word: u32,
    },
    /// Two inputs disagree on the vocabulary size.
    #[error("{what} has vocabulary size {found}, expected {expected}")]
    VocabularyMismatch {
        /// Which input disagrees.
        what: &'static str,
        /// The vocabulary size it should have.
        expected: usize,
        /// The vocabulary size it has.
        found: usize,
    },
    /// A bag-of-words file's header announces another vocabulary size than
    /// the one it is used with.
    #[error("{what}, line {line}: header announces V = {found}, expected V = {expected}")]
    BowVocabularyMismatch {
        /// Which file.
        what: &'static str,
        /// The header's line (1).
        line: usize,
        /// The vocabulary size it must have.
        expected: usize,
        /// The vocabulary size its header announces.
        found: usize,
    },
    /// An image handed to inference holds a word outside the model's vocabulary.
    #[error("image holds word {word}: expected < V = {vocabulary_size}")]
    ImageWordOutOfRange {
        /// The offending word index.
        word: u32,
        /// The model's vocabulary size.
        vocabulary_size: usize,
    },
    /// Training needs at least one image.
    #[error("no training images: expected at least 1")]
    NoTrainingImages,
    /// The header's vocabulary or image count is beyond what the file or a
    /// FAB-MAP can hold.
    #[error("line {line}: {field}={found} is too large: at most {max}")]
    HeaderTooLarge {
        /// 1-based line number (the header's).
        line: usize,
        /// `V` or `images`.
        field: &'static str,
        /// The value given.
        found: usize,
        /// The largest accepted.
        max: usize,
    },
    /// A Chow-Liu tree over this many words would not fit in memory: it
    /// scores every pair of words.
    #[error(
        "a Chow-Liu tree over {found} words scores {pairs} word pairs; at most {max} words are supported"
    )]
    TreeTooLarge {
        /// The vocabulary size.
        found: usize,
        /// Word pairs it would score.
        pairs: u64,
        /// The largest vocabulary accepted.
        max: usize,
    },
    /// A Chow-Liu tree needs at least two words.
    #[error("vocabulary of {found} words: a Chow-Liu tree needs at least 2")]
    TooFewWords {
        /// The vocabulary size.
        found: usize,
    },
    /// The edges above the information bound do not connect every word.
    #[error(
        "Chow-Liu tree does not span: {kept} edges kept at lower_info_bound {lower_info_bound}, expected V - 1 = {expected}"
    )]
    TreeDoesNotSpan {
        /// Edges kept by Kruskal's rule.
        kept: usize,
        /// V - 1.
        expected: usize,
        /// The bound used.
        lower_info_bound: f64,
    },
    /// A tree given from parts is not a valid rooted tree.
    #[error("tree word {word}: {reason}")]
    InvalidTree {
        /// The word at fault.
        word: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A tree CSV cannot be read.
    #[error("tree CSV line {line}: {reason}")]
    BadTreeCsv {
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A name that is not one of the choices (e.g. a FAB-MAP version).
    #[error("unknown {what} {found:?}: expected one of {expected}")]
    UnknownChoice {
        /// What was being named.
        what: &'static str,
        /// The name given.
        found: String,
        /// The accepted names.
        expected: &'static str,
    },
    /// A configuration field is out of range.
    #[error("config field `{field}` = {value}: expected {expected}")]
    InvalidConfig {
        /// The field's name (dotted path).
        field: &'static str,
        /// The value found, printed.
        value: String,
        /// The allowed range.
        expected: &'static str,
    },
    /// Descriptor data whose length is not a multiple of the dimension.
    #[error("descriptor data of {len} values: expected a multiple of the dimension {dim}")]
    DescriptorShape {
        /// Number of f32 values given.
        len: usize,
        /// The descriptor dimension.
        dim: usize,
    },
    /// Fewer training descriptors than clusters requested.
    #[error("{found} training descriptors: expected at least k = {k}")]
    TooFewDescriptors {
        /// Clusters requested.
        k: usize,
        /// Descriptors given.
        found: usize,
    },
}
