//! Training: the 3-D histogram of correspondences over `(X, Y, Z)` given the
//! ground-truth pose (docs/design.md §4.3).

use dataset::{RelativePose, WorldPose};

use crate::table::{LutHeader, LutTable, TrainingSetHash};
use crate::{BinnedCorrespondence, LutBinning, LutConfig, LutError};

/// Accumulates the training histogram, streaming over pairs.
///
/// Counts are integers, so the table does not depend on the order in which
/// pairs arrive or on how they are split between trainers: train chunks in
/// parallel (one trainer per chunk, e.g. with rayon's `fold`) and [`merge`]
/// the trainers. Each trainer holds `N³` 64-bit counts (16 MiB for N = 128),
/// so make chunks large.
///
/// [`merge`]: LutTrainer::merge
#[derive(Clone, Debug)]
pub struct LutTrainer {
    config: LutConfig,
    binning: LutBinning,
    /// `counts[(X · N + Y) · N + Z]`.
    counts: Vec<u64>,
    pairs: u64,
    correspondences: u64,
    skipped_pairs: u64,
}

impl LutTrainer {
    /// An empty trainer; fails if the configuration is invalid.
    pub fn new(config: &LutConfig) -> Result<Self, LutError> {
        let binning = LutBinning::new(config)?;
        let n = usize::from(config.n_bins);
        Ok(Self {
            config: *config,
            binning,
            counts: vec![0; n * n * n],
            pairs: 0,
            correspondences: 0,
            skipped_pairs: 0,
        })
    }

    /// The binning the correspondences must have been made with.
    pub fn binning(&self) -> LutBinning {
        self.binning
    }

    /// Adds every correspondence of one ordered training pair (mismatches
    /// included: that is how the table learns the outliers) at
    /// `X = (A_i − Φ) mod N`, `Y = (A_j + Θ − Φ) mod N`, `Z`, with
    /// `(Θ, Φ)` the bins of the ground-truth pose (docs/design.md §4.3).
    ///
    /// The baseline cut is not applied here (a relative pose has no scale):
    /// use [`add_world_pair`](Self::add_world_pair) or filter beforehand.
    pub fn add_pair(
        &mut self,
        correspondences: &[BinnedCorrespondence],
        ground_truth: RelativePose,
    ) -> Result<(), LutError> {
        self.binning.check_bins(correspondences)?;
        let pose = self.binning.pose_bin(&ground_truth)?;
        let n = usize::from(self.config.n_bins);
        let theta = usize::from(pose.theta_bin);
        let phi = usize::from(pose.phi_bin);
        for c in correspondences {
            let x = (usize::from(c.a_i) + n - phi) % n;
            let y = (usize::from(c.a_j) + theta + n - phi) % n;
            self.counts[(x * n + y) * n + usize::from(c.z)] += 1;
        }
        self.pairs += 1;
        self.correspondences += correspondences.len() as u64;
        Ok(())
    }

    /// Adds one ordered pair given the world poses of image i and image j, or
    /// skips it (returning `false`) when the baseline is below
    /// `min_baseline_m`. The ground truth is `RelativePose::from_world(i, j)`.
    pub fn add_world_pair(
        &mut self,
        correspondences: &[BinnedCorrespondence],
        pose_i: &WorldPose,
        pose_j: &WorldPose,
    ) -> Result<bool, LutError> {
        if pose_i.distance_m(pose_j) < self.config.min_baseline_m {
            self.skipped_pairs += 1;
            return Ok(false);
        }
        self.add_pair(correspondences, RelativePose::from_world(pose_i, pose_j))?;
        Ok(true)
    }

    /// Adds another trainer's counts to this one's; both must have the same
    /// configuration.
    pub fn merge(&mut self, other: LutTrainer) -> Result<(), LutError> {
        if let Some((field, this, other)) = self.config.first_difference(&other.config) {
            return Err(LutError::MergeMismatch { field, this, other });
        }
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            *mine += theirs;
        }
        self.pairs += other.pairs;
        self.correspondences += other.correspondences;
        self.skipped_pairs += other.skipped_pairs;
        Ok(())
    }

    /// Pairs added so far.
    pub fn pairs(&self) -> u64 {
        self.pairs
    }

    /// Correspondences added so far.
    pub fn correspondences(&self) -> u64 {
        self.correspondences
    }

    /// Pairs skipped by the baseline cut so far.
    pub fn skipped_pairs(&self) -> u64 {
        self.skipped_pairs
    }

    /// Smooths the histogram and builds the table; `training_hash` identifies
    /// the training set (the caller's stable hash of it), so that a table is
    /// never used with other training data by mistake.
    pub fn finish(self, training_hash: TrainingSetHash) -> LutTable {
        let header = LutHeader {
            n_bins: self.config.n_bins,
            alpha: self.config.alpha,
            min_baseline_m: self.config.min_baseline_m,
            z_definition: self.config.z_definition,
            kernel_rad: self.config.kernel_rad,
            training_hash,
            pairs: self.pairs,
            correspondences: self.correspondences,
            skipped_pairs: self.skipped_pairs,
        };
        LutTable::from_counts(header, self.counts)
    }
}
