//! The crate's one error type.

use crate::config::ZDefinition;

/// Everything that can go wrong in the LUT stage. Each variant carries the
/// offending value and what was expected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LutError {
    /// A configuration field is out of its range.
    #[error("LutConfig.{field} = {value} is out of range: expected {expected}")]
    InvalidConfig {
        /// The field's name in `LutConfig`.
        field: &'static str,
        /// The offending value, printed.
        value: String,
        /// The accepted range, in words.
        expected: &'static str,
    },
    /// An angle that must be binned is NaN or infinite.
    #[error("{what} = {value_rad} rad is not finite: expected a finite angle")]
    NonFiniteAngle {
        /// Which angle (azimuth, elevation, theta, phi).
        what: &'static str,
        /// The offending value, radians.
        value_rad: f64,
    },
    /// A binned correspondence does not fit the table or trainer it is used with
    /// (it was binned with another number of bins).
    #[error(
        "correspondence {index} has bins (a_i {a_i}, a_j {a_j}, z {z}): expected all below N = {n_bins}"
    )]
    BinOutOfRange {
        /// Position of the correspondence in the slice.
        index: usize,
        /// Its azimuth bin in image i.
        a_i: u16,
        /// Its azimuth bin in image j.
        a_j: u16,
        /// Its z bin.
        z: u16,
        /// The number of bins of the table or trainer.
        n_bins: u16,
    },
    /// A pair has more correspondences than one vote can sum without overflow.
    #[error("{count} correspondences in one pair: expected at most {max}")]
    TooManyCorrespondences {
        /// Correspondences given.
        count: usize,
        /// The most a vote takes.
        max: usize,
    },
    /// A model cannot be fitted from the samples it was given.
    #[error("cannot fit the model: {count} {what}")]
    TooFewSamples {
        /// What is missing, in words.
        what: &'static str,
        /// How many there were.
        count: u64,
    },
    /// Two trainers with different configurations cannot be merged.
    #[error("cannot merge trainers: {field} is {this} here but {other} in the other trainer")]
    MergeMismatch {
        /// The differing configuration field.
        field: &'static str,
        /// Value in the trainer merged into, printed.
        this: String,
        /// Value in the trainer being merged, printed.
        other: String,
    },
    /// A loaded table was trained with another configuration than the one in use.
    #[error(
        "the LUT table was trained with {field} = {table}, but the configuration asks for {config}: retrain the table"
    )]
    ConfigMismatch {
        /// The differing configuration field.
        field: &'static str,
        /// The table's value, printed.
        table: String,
        /// The configuration's value, printed.
        config: String,
    },
    /// A loaded table was trained on another training set.
    #[error(
        "the LUT table was trained on training set {table}, expected {expected}: retrain the table"
    )]
    TrainingSetMismatch {
        /// The table's training-set hash, hex.
        table: String,
        /// The expected training-set hash, hex.
        expected: String,
    },
    /// The bytes are too short or too long for a table file.
    #[error("LUT file has {actual} bytes: expected {expected}")]
    FileLength {
        /// Bytes found.
        actual: usize,
        /// Bytes the header implies (or the minimum header size).
        expected: usize,
    },
    /// The bytes do not start with the table file's magic.
    #[error("not a LUT table file: magic {found:?}, expected {expected:?}")]
    BadMagic {
        /// The first bytes found.
        found: [u8; 8],
        /// The magic of a LUT table file.
        expected: [u8; 8],
    },
    /// The file was written in another format version.
    #[error("LUT file format version {found}: expected {expected}")]
    UnsupportedVersion {
        /// Version found in the file.
        found: u32,
        /// The version this build reads.
        expected: u32,
    },
    /// The checksum does not match the content: the file is corrupt.
    #[error("LUT file is corrupt: CRC-32 {found:#010x} stored, {computed:#010x} computed")]
    ChecksumMismatch {
        /// The checksum stored in the file.
        found: u32,
        /// The checksum of the content.
        computed: u32,
    },
    /// The file's z-definition tag is unknown.
    #[error("LUT file names z definition tag {found}: expected one of {expected:?}")]
    UnknownZDefinition {
        /// The tag found.
        found: u32,
        /// The known definitions.
        expected: [ZDefinition; 2],
    },
    /// The file's counts do not add up to the correspondence count in its header.
    #[error("LUT file counts sum to {sum}, but the header says {header} correspondences")]
    CountMismatch {
        /// Sum of the stored counts.
        sum: u64,
        /// Correspondence count in the header.
        header: u64,
    },
}
