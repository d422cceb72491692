//! The LUT measure (chapter §4.2.2, Eq. 4.3–4.5; docs/design.md §2 and §4.3): a
//! learned, non-parametric likelihood of one bearing correspondence given
//! the planar relative pose, stored as a lookup table and evaluated over all
//! N × N pose bins of a pair at once. `LUT128` is N = 128, `LUT16` N = 16.
//!
//! The chapter only summarises the method of its previous chapter; this
//! crate implements docs/design.md §4.3's reconstruction of it:
//!
//! * **Coordinates.** By docs/design.md §2 the fit of a correspondence to a pose
//!   `(θ, φ)` depends only on `x = a_i − φ`, `y = a_j + θ − φ` and
//!   `z = atan2(tan e_i, tan e_j)`: the planar epipolar constraint is
//!   `cos z · sin x − sin z · sin y = 0`. All three, and θ and φ, are binned
//!   into N bins of width `w = 2π/N` with `bin(α) = ⌊(α mod 2π)/w⌋`, so a pose
//!   shift is integer re-indexing ([`LutBinning`]).
//! * **Training** ([`LutTrainer`]): for every correspondence of every ordered
//!   training pair (mismatches included) with its ground-truth pose bin
//!   `(Θ, Φ)`, count one at `X = (A_i − Φ) mod N`, `Y = (A_j + Θ − Φ) mod N`,
//!   `Z`; skip baselines under `min_baseline_m`; smooth
//!   `h = (count + α) / Σ(count + α)` and store `log h` ([`LutTable`]).
//! * **Vote** (Eq. 4.3): `logL[Θ, Φ] = Σ_k log h[(A_ik − Φ) mod N,
//!   (A_jk + Θ − Φ) mod N, Z_k]` for all N² poses, with integer shifts and no
//!   trigonometry; the ML pose is the best bin's centre.
//! * **Similarity** (Eq. 4.4–4.5, uniform prior):
//!   `S_L = exp(max logL − logsumexp logL)`, and the log-odds
//!   `λ = max − log Σ_{b ≠ argmax} exp(logL_b)` to rank by ([`LutScore`]).
//!
//! Departure, for speed only: the vote adds `log h` in 8-bit fixed point
//! (256 levels over the table's range of `log h`, a power of two per nat:
//! 2⁻⁵ nats for the synthetic tables, so each term is within 2⁻⁶ nats) into
//! exact integer sums, because for N = 128 it reads N² = 16 KiB of table per
//! correspondence and the table (2 MiB) should stay near the core. Against
//! the 16-bit table of format version 1, λ moves by 0.06–0.11 nats on
//! average on the synthetic pairs (test
//! `eight_bit_rounding_against_the_sixteen_bit_table`). The sums do not
//! depend on the order of the correspondences or on the instruction set
//! (AVX-512, AVX2 or portable, chosen at run time).
//!
//! Inputs: binned correspondences ([`BinnedCorrespondence`], made once per
//! keypoint and correspondence by [`LutBinning`]) and, for training,
//! ground-truth poses. Outputs: a [`LutTable`] (with a versioned, checksummed
//! byte format; the caller does the file I/O) and per pair a [`LutScore`] or
//! the whole log-likelihood grid. The stage does no file I/O.
//!
//! ```
//! use dataset::{Bearing, BearingPair, RelativePose};
//! use lut::{LutConfig, LutTable, LutTrainer, TrainingSetHash};
//!
//! let config = LutConfig::lut16();
//! let mut trainer = LutTrainer::new(&config)?;
//! let binning = trainer.binning();
//! // One training pair: a landmark seen at azimuth 0.3 rad from i and 0.5 rad from j.
//! let pair = BearingPair {
//!     in_i: Bearing::from_angles(0.3, 0.2),
//!     in_j: Bearing::from_angles(0.5, 0.25),
//! };
//! let correspondences = [binning.bin_pair(&pair)?];
//! trainer.add_pair(&correspondences, RelativePose::new(0.1, 1.2))?;
//! let table = trainer.finish(TrainingSetHash([7; 32]));
//!
//! // Store and reload; a table for another configuration is refused.
//! let table = LutTable::from_bytes(&table.to_bytes())?;
//! table.check_matches(&config, &TrainingSetHash([7; 32]))?;
//! assert!(table.check_matches(&LutConfig::default(), &TrainingSetHash([7; 32])).is_err());
//!
//! // Per pair; reuse one scratch buffer per thread.
//! let mut scratch = lut::LutScratch::default();
//! let score = table.score_into(&correspondences, &mut scratch)?;
//! assert!(score.similarity >= 1.0 / 256.0 && score.similarity <= 1.0);
//! assert!(score.log_odds.is_finite());
//! # Ok::<(), lut::LutError>(())
//! ```

mod binning;
mod config;
mod error;
mod same_place;
mod table;
mod train;
mod vote;
mod window;

#[cfg(test)]
mod synthetic;
#[cfg(test)]
mod tests;

/// The version of the LUT's numbers: bump it whenever training or scoring
/// gives other tables or scores for the same inputs (caches of tables and
/// of LUT scores are keyed by it). A test in `tests.rs`
/// (`output_changes_come_with_an_algorithm_version_bump`) holds the hash of
/// the output on seeded inputs beside it.
pub const ALGORITHM_VERSION: u32 = 3;

pub use binning::{BinnedCorrespondence, KeypointBin, LutBinning, PoseBin};
pub use config::{LutConfig, MAX_BINS, ZDefinition};
pub use error::LutError;
pub use same_place::{
    BetaBinomial, ChanceTrainer, HeldOutFit, HeldOutPair, MIN_PAIRS_PER_COUNT_CELL,
    MatchCountModel, MatchCountSamples, SamePlaceModel, SamePlaceScore, SamePlaceTrainer,
    adapt_prior, fit_weights,
};
pub use table::{FORMAT_VERSION, LutHeader, LutTable, MAGIC, TableOccupancy, TrainingSetHash};
pub use train::LutTrainer;
pub use vote::{LutRotationScore, LutScore, LutScratch, MAX_CORRESPONDENCES, VoteKernel};
pub use window::LutWindowScore;
