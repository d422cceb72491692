//! The ranking every metric reads: pairs sorted by score, descending, grouped
//! into tie blocks, with ties broken pessimistically (docs/design.md §5).

use serde::{Deserialize, Serialize};

use crate::MetricsError;

/// Index of a home in the evaluation (0-based, in the order the caller lists
/// the homes; it indexes the rows and columns of the confusion matrix).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct HomeId(pub u16);

/// One evaluated image pair as the metrics see it.
///
/// 16 bytes, so 1.3 million pairs fit in 21 MB; the metrics borrow the slice
/// and never copy it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredPair {
    /// Similarity score of the measure; higher means more similar. Must not
    /// be NaN; ±infinity are allowed (e.g. "no model" as `-inf`).
    pub score: f64,
    /// Home of the pair's first image.
    pub home_i: HomeId,
    /// Home of the pair's second image.
    pub home_j: HomeId,
    /// Whether the measure's estimated rotation is within the pose-success
    /// threshold of the ground truth (see [`pose_success`]); `None` when the
    /// measure estimated no pose for this pair (no model, a measure without
    /// poses, or a cross-home pair, which has no ground truth).
    pub pose_correct: Option<bool>,
}

impl ScoredPair {
    /// Both images come from the same home: a positive of home recognition
    /// (Eq. 4.7).
    pub fn same_home(&self) -> bool {
        self.home_i == self.home_j
    }

    /// A hit of the pose-success criterion: same home and a correct pose.
    pub fn pose_hit(&self) -> bool {
        self.same_home() && self.pose_correct == Some(true)
    }

    /// Whether this pair counts as correct under `criterion`.
    pub fn is_correct(&self, criterion: Criterion) -> bool {
        match criterion {
            Criterion::Home => self.same_home(),
            Criterion::Pose => self.pose_hit(),
        }
    }
}

/// Whether an estimated rotation counts as a successful pose (docs/design.md §5,
/// chapter §4.4.1): `|wrap(theta_est − theta_gt)| < threshold_rad`.
pub fn pose_success(theta_est_rad: f64, theta_gt_rad: f64, threshold_rad: f64) -> bool {
    dataset::wrap_angle(theta_est_rad - theta_gt_rad).abs() < threshold_rad
}

/// What makes a ranked pair correct.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Home recognition (Eq. 4.6–4.9): correct iff both images are from the
    /// same home.
    Home,
    /// Pose success: correct iff same home and the pose is correct; every
    /// other pair is a false alarm. Denominators stay those of home
    /// recognition (P_home, N_home), as in the chapter.
    Pose,
}

impl std::fmt::Display for Criterion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Criterion::Home => "home-recognition",
            Criterion::Pose => "pose-success",
        })
    }
}

/// A maximal run of ranked pairs with exactly equal scores.
///
/// Two scores are tied iff they compare equal as `f64` (so `0.0` and `-0.0`
/// are tied; there is no tolerance). A tie block is one step of every ROC
/// curve and is never split by a threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TieBlock {
    /// Rank (0-based position in [`Ranking::order`]) of the block's first pair.
    pub start: u32,
    /// Number of pairs in the block (at least 1).
    pub len: u32,
    /// The common score.
    pub score: f64,
    /// Same-home pairs in the block.
    pub home_positives: u32,
    /// Pose hits in the block.
    pub pose_hits: u32,
}

impl TieBlock {
    /// Correct pairs in the block under `criterion`.
    pub fn correct(&self, criterion: Criterion) -> u32 {
        match criterion {
            Criterion::Home => self.home_positives,
            Criterion::Pose => self.pose_hits,
        }
    }

    /// Incorrect pairs (false alarms) in the block under `criterion`.
    pub fn incorrect(&self, criterion: Criterion) -> u32 {
        self.len - self.correct(criterion)
    }

    /// Rank one past the block's last pair.
    pub fn end(&self) -> u32 {
        self.start + self.len
    }
}

/// The pairs sorted by score, descending, in tie blocks; built once and read
/// by every metric.
///
/// Order inside a tie block is pessimistic for home recognition: the block's
/// cross-home pairs come first, then its same-home pairs, each group in input
/// order. Metrics that depend on the order inside a block (the top-K cut,
/// the links) use this order; the others (ROC, onset) use only the block
/// counts, which makes them pessimistic for either criterion: a tie block
/// that holds an incorrect pair ends a run of correct pairs before the block.
#[derive(Debug, Clone)]
pub struct Ranking<'a> {
    pairs: &'a [ScoredPair],
    order: Vec<u32>,
    blocks: Vec<TieBlock>,
    home_positives: u64,
    pose_hits: u64,
}

/// Maps a score to a `u64` whose ascending order is the score's descending
/// order (IEEE total order, with `-0.0` folded onto `0.0`).
fn descending_key(score: f64) -> u64 {
    let bits = (score + 0.0).to_bits();
    let ascending = if bits >> 63 == 1 {
        !bits
    } else {
        bits | (1 << 63)
    };
    !ascending
}

impl<'a> Ranking<'a> {
    /// Sorts `pairs` (one `O(n log n)` sort, single-threaded so the result
    /// cannot depend on the thread count).
    ///
    /// Errors: a NaN score, or more than `u32::MAX` pairs.
    pub fn new(pairs: &'a [ScoredPair]) -> Result<Self, MetricsError> {
        let max = u32::MAX as usize;
        if pairs.len() > max {
            return Err(MetricsError::TooManyPairs {
                pairs: pairs.len(),
                max,
            });
        }
        let mut keys = Vec::with_capacity(pairs.len());
        for (index, pair) in pairs.iter().enumerate() {
            if pair.score.is_nan() {
                return Err(MetricsError::NanScore { index });
            }
            // Secondary key: cross-home (0) before same-home (1), then input order.
            let secondary = (u64::from(pair.same_home()) << 32) | index as u64;
            keys.push((descending_key(pair.score), secondary));
        }
        keys.sort_unstable();

        let mut order = Vec::with_capacity(pairs.len());
        let mut blocks: Vec<TieBlock> = Vec::new();
        let mut home_positives = 0u64;
        let mut pose_hits = 0u64;
        let mut previous_key = None;
        for (rank, &(key, secondary)) in keys.iter().enumerate() {
            let index = (secondary & u64::from(u32::MAX)) as u32;
            let pair = &pairs[index as usize];
            order.push(index);
            if previous_key != Some(key) {
                previous_key = Some(key);
                blocks.push(TieBlock {
                    start: rank as u32,
                    len: 0,
                    score: pair.score + 0.0,
                    home_positives: 0,
                    pose_hits: 0,
                });
            }
            let block = blocks
                .last_mut()
                .expect("a block was pushed for the first key");
            block.len += 1;
            let positive = pair.same_home();
            let hit = pair.pose_hit();
            block.home_positives += u32::from(positive);
            block.pose_hits += u32::from(hit);
            home_positives += u64::from(positive);
            pose_hits += u64::from(hit);
        }
        Ok(Ranking {
            pairs,
            order,
            blocks,
            home_positives,
            pose_hits,
        })
    }

    /// The pairs this ranking was built from.
    pub fn pairs(&self) -> &'a [ScoredPair] {
        self.pairs
    }

    /// Indices into [`Ranking::pairs`], best first (pessimistic inside tie blocks).
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// The tie blocks, best first.
    pub fn blocks(&self) -> &[TieBlock] {
        &self.blocks
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// P_home: same-home pairs among the evaluated pairs (Eq. 4.7 counted
    /// over the sampled pairs, docs/design.md §5).
    pub fn positives(&self) -> u64 {
        self.home_positives
    }

    /// N_home: cross-home pairs among the evaluated pairs (Eq. 4.9 counted
    /// over the sampled pairs, docs/design.md §5).
    pub fn negatives(&self) -> u64 {
        self.order.len() as u64 - self.home_positives
    }

    /// Correct pairs under `criterion` (P_home, or the number of pose hits).
    pub fn correct(&self, criterion: Criterion) -> u64 {
        match criterion {
            Criterion::Home => self.home_positives,
            Criterion::Pose => self.pose_hits,
        }
    }

    /// The onset (Table 4.2): the number of correct pairs ranked above the
    /// first incorrect one, with pessimistic ties: the correct pairs of the
    /// tie block that holds the first incorrect pair are not counted. With
    /// no incorrect pair at all it is the number of correct pairs.
    pub fn onset(&self, criterion: Criterion) -> u64 {
        let mut onset = 0u64;
        for block in &self.blocks {
            if block.incorrect(criterion) > 0 {
                break;
            }
            onset += u64::from(block.correct(criterion));
        }
        onset
    }

    /// The tie block holding rank `rank` (0-based), if the rank exists.
    pub fn block_at(&self, rank: usize) -> Option<&TieBlock> {
        if rank >= self.order.len() {
            return None;
        }
        let after = self.blocks.partition_point(|b| b.start as usize <= rank);
        self.blocks.get(after - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn pair(score: f64, same_home: bool) -> ScoredPair {
        ScoredPair {
            score,
            home_i: HomeId(0),
            home_j: HomeId(if same_home { 0 } else { 1 }),
            pose_correct: if same_home { Some(true) } else { None },
        }
    }

    #[test]
    fn ranks_by_descending_score_with_negatives_first_in_ties() {
        // Input order:      0     1     2     3     4
        let pairs = [
            pair(0.5, true),
            pair(0.9, false),
            pair(0.5, false),
            pair(-1.0, true),
            pair(0.9, true),
        ];
        let ranking = Ranking::new(&pairs).expect("valid pairs");
        // 0.9 block: the negative (1) first, then 4; 0.5 block: negative 2, then 0.
        assert_eq!(ranking.order(), &[1, 4, 2, 0, 3]);
        let starts: Vec<u32> = ranking.blocks().iter().map(|b| b.start).collect();
        assert_eq!(starts, [0, 2, 4]);
        let lens: Vec<u32> = ranking.blocks().iter().map(|b| b.len).collect();
        assert_eq!(lens, [2, 2, 1]);
        assert_eq!(ranking.positives(), 3);
        assert_eq!(ranking.negatives(), 2);
        assert_eq!(ranking.block_at(3).map(|b| b.start), Some(2));
        assert_eq!(ranking.block_at(5), None);
    }

    #[test]
    fn zero_and_negative_zero_are_tied_and_infinities_sort_at_the_ends() {
        let pairs = [
            pair(f64::NEG_INFINITY, true),
            pair(-0.0, true),
            pair(f64::INFINITY, true),
            pair(0.0, false),
        ];
        let ranking = Ranking::new(&pairs).expect("valid pairs");
        assert_eq!(ranking.order(), &[2, 3, 1, 0]);
        assert_eq!(ranking.blocks().len(), 3);
        assert_eq!(ranking.blocks()[1].len, 2);
    }

    #[test]
    fn a_scored_pair_takes_sixteen_bytes() {
        assert_eq!(std::mem::size_of::<ScoredPair>(), 16);
    }

    #[test]
    fn nan_score_is_rejected_with_its_index() {
        let pairs = [pair(1.0, true), pair(f64::NAN, false)];
        assert_eq!(
            Ranking::new(&pairs).err(),
            Some(MetricsError::NanScore { index: 1 })
        );
    }

    #[test]
    fn onset_counts_positives_above_the_first_negative() {
        // Ranks: + + + - + : onset 3.
        let pairs = [
            pair(5.0, true),
            pair(4.0, true),
            pair(3.0, true),
            pair(2.0, false),
            pair(1.0, true),
        ];
        let ranking = Ranking::new(&pairs).expect("valid pairs");
        assert_eq!(ranking.onset(Criterion::Home), 3);
    }

    #[test]
    fn tied_block_with_a_negative_ends_the_run_before_the_block() {
        // + (5) then a tied block {+, +, -} at 4: the block's positives do not count.
        let pairs = [
            pair(5.0, true),
            pair(4.0, true),
            pair(4.0, false),
            pair(4.0, true),
            pair(3.0, true),
        ];
        let ranking = Ranking::new(&pairs).expect("valid pairs");
        assert_eq!(ranking.onset(Criterion::Home), 1);
        // A tied block with a negative at the very top gives onset 0.
        let top = [pair(9.0, true), pair(9.0, false), pair(1.0, true)];
        let ranking = Ranking::new(&top).expect("valid pairs");
        assert_eq!(ranking.onset(Criterion::Home), 0);
    }

    #[test]
    fn tied_block_of_positives_counts_whole() {
        // {+, +, +} tied at 4, then -, then +: onset 3.
        let pairs = [
            pair(4.0, true),
            pair(4.0, true),
            pair(4.0, true),
            pair(3.0, false),
            pair(2.0, true),
        ];
        let ranking = Ranking::new(&pairs).expect("valid pairs");
        assert_eq!(ranking.onset(Criterion::Home), 3);
    }

    #[test]
    fn onset_of_all_positive_all_negative_and_empty_input() {
        let all_pos = [pair(1.0, true), pair(2.0, true), pair(2.0, true)];
        assert_eq!(
            Ranking::new(&all_pos)
                .expect("valid")
                .onset(Criterion::Home),
            3
        );
        let all_neg = [pair(1.0, false), pair(2.0, false)];
        assert_eq!(
            Ranking::new(&all_neg)
                .expect("valid")
                .onset(Criterion::Home),
            0
        );
        let empty = Ranking::new(&[]).expect("valid");
        assert!(empty.is_empty());
        assert_eq!(empty.onset(Criterion::Home), 0);
        assert_eq!(empty.onset(Criterion::Pose), 0);
    }

    #[test]
    fn pose_onset_treats_wrong_poses_as_false_alarms() {
        let mut wrong_pose = pair(3.0, true);
        wrong_pose.pose_correct = Some(false);
        let mut no_pose = pair(1.0, true);
        no_pose.pose_correct = None;
        // Ranks: hit(4), wrong pose(3), hit(2), no pose(1).
        let pairs = [pair(4.0, true), wrong_pose, pair(2.0, true), no_pose];
        let ranking = Ranking::new(&pairs).expect("valid pairs");
        assert_eq!(ranking.onset(Criterion::Home), 4);
        assert_eq!(ranking.onset(Criterion::Pose), 1);
        assert_eq!(ranking.correct(Criterion::Pose), 2);
    }

    #[test]
    fn a_correct_pose_across_homes_is_not_a_hit() {
        let mut cross = pair(1.0, false);
        cross.pose_correct = Some(true);
        assert!(!cross.pose_hit());
    }

    #[test]
    fn pose_success_wraps_the_angle_difference() {
        // 3.0 and -3.0 rad differ by 2π − 6 ≈ 0.283 rad after wrapping.
        assert!(pose_success(3.0, -3.0, 0.5));
        assert!(!pose_success(0.0, 0.6, 0.5));
        assert!(pose_success(0.0, -0.49, 0.5));
        // The threshold is strict.
        assert!(!pose_success(0.5, 0.0, 0.5));
    }
}
