//! The top K ranked pairs: the confusion matrix of Table 4.1 and the links of
//! the connectivity graphs (Fig. 4.2–4.4), with K scaled to the run's size.

use serde::{Deserialize, Serialize};

use crate::{HomeId, MetricsError, Ranking};

/// K for `pairs_here` evaluated pairs, scaled from the chapter's
/// `k_chapter` of `pairs_chapter` (docs/design.md §5: K = 30 000 of about 1.3·10⁶
/// pairs): `round(k_chapter · pairs_here / pairs_chapter)`, halves rounded
/// up, and at least 1 when both `k_chapter` and `pairs_here` are positive,
/// so a tiny run still shows a matrix. Exact integer arithmetic.
///
/// Errors: [`MetricsError::ZeroChapterPairs`] if `pairs_chapter` is 0.
pub fn scaled_k(
    k_chapter: usize,
    pairs_chapter: usize,
    pairs_here: usize,
) -> Result<usize, MetricsError> {
    if pairs_chapter == 0 {
        return Err(MetricsError::ZeroChapterPairs);
    }
    let numerator = k_chapter as u128 * pairs_here as u128;
    let chapter = pairs_chapter as u128;
    let k = (2 * numerator + chapter) / (2 * chapter);
    // Only a K beyond usize (pairs_here far above the chapter's) saturates.
    let k = usize::try_from(k).unwrap_or(usize::MAX);
    Ok(if k_chapter > 0 && pairs_here > 0 {
        k.max(1)
    } else {
        k
    })
}

/// How the cut at rank K fell on a tie block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TieCut {
    /// Rank (0-based) of the cut block's first pair.
    pub block_start: u32,
    /// Pairs in the cut block.
    pub block_len: u32,
    /// Pairs of the block inside the top K.
    pub taken: u32,
}

/// Confusion matrix of the top K pairs (Table 4.1): rows and columns are the
/// homes.
///
/// The diagonal counts same-home links; a cross-home link between homes a
/// and b is counted once and shown symmetrically, in both `(a, b)` and
/// `(b, a)` (so the matrix sums to more than K when there are cross-home
/// links; [`ConfusionMatrix::links`] is K).
///
/// When rank K falls inside a tie block the block is cut in the ranking's
/// pessimistic order: its cross-home pairs are taken first, then its
/// same-home pairs, each in input order; `tie_cut` records such a cut. So the
/// matrix always holds exactly `min(K, pairs)` links.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfusionMatrix {
    /// Number of homes (rows and columns).
    pub homes: usize,
    /// K as asked.
    pub k: usize,
    /// Row-major counts, `homes × homes`.
    pub counts: Vec<u64>,
    /// Set when rank K cuts a tie block.
    pub tie_cut: Option<TieCut>,
}

impl ConfusionMatrix {
    /// Links between homes `a` and `b` (symmetric).
    pub fn get(&self, a: HomeId, b: HomeId) -> u64 {
        self.counts[usize::from(a.0) * self.homes + usize::from(b.0)]
    }

    /// The matrix as rows, for tables.
    pub fn rows(&self) -> Vec<Vec<u64>> {
        self.counts
            .chunks(self.homes.max(1))
            .map(<[u64]>::to_vec)
            .collect()
    }

    /// Same-home links (the diagonal, TP_home).
    pub fn same_home_links(&self) -> u64 {
        (0..self.homes)
            .map(|h| self.counts[h * self.homes + h])
            .sum()
    }

    /// Cross-home links, each counted once (FP_home).
    pub fn cross_home_links(&self) -> u64 {
        (0..self.homes)
            .flat_map(|a| (a + 1..self.homes).map(move |b| (a, b)))
            .map(|(a, b)| self.counts[a * self.homes + b])
            .sum()
    }

    /// All links in the matrix: `min(K, pairs)`.
    pub fn links(&self) -> u64 {
        self.same_home_links() + self.cross_home_links()
    }
}

/// How a link's drawing intensity is derived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkIntensity {
    /// By score, min-max normalised over the drawn links: the best link 1,
    /// the lowest drawn 0 (all 1 if all scores are equal). The chapter's
    /// choice ("the colour intensity indicates the height of the similarity
    /// value"); needs finite scores among the drawn links.
    Score,
    /// By rank: `(K' − r) / K'` for the K' drawn links and the rank `r` of
    /// the link's tie block's first pair, so the best link has 1, tied links
    /// share a value, and every drawn link has more than 0. Comparable
    /// across measures whose score scales differ.
    Rank,
}

/// One link of a connectivity graph.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Link {
    /// Index of the pair in the slice the ranking was built from.
    pub pair_index: u32,
    /// Drawing intensity in `[0, 1]`, 1 for the strongest.
    pub intensity: f64,
}

impl Ranking<'_> {
    /// How rank `k` cuts a tie block, if it does.
    fn tie_cut(&self, k: usize) -> Option<TieCut> {
        let taken = k.min(self.len());
        let block = self.block_at(taken.checked_sub(1)?)?;
        (block.end() as usize > taken).then(|| TieCut {
            block_start: block.start,
            block_len: block.len,
            taken: (taken - block.start as usize) as u32,
        })
    }

    /// The confusion matrix of the top `k` pairs (Table 4.1) over `homes`
    /// homes; see [`ConfusionMatrix`] for the counting and the tie cut.
    ///
    /// Errors: [`MetricsError::HomeOutOfRange`] if a top-K pair names a home
    /// `>= homes`.
    pub fn confusion(&self, k: usize, homes: usize) -> Result<ConfusionMatrix, MetricsError> {
        let mut counts = vec![0u64; homes * homes];
        let pairs = self.pairs();
        for &index in &self.order()[..k.min(self.len())] {
            let pair = &pairs[index as usize];
            let (a, b) = (usize::from(pair.home_i.0), usize::from(pair.home_j.0));
            for home in [a, b] {
                if home >= homes {
                    return Err(MetricsError::HomeOutOfRange {
                        pair_index: index as usize,
                        home: home as u16,
                        homes,
                    });
                }
            }
            counts[a * homes + b] += 1;
            if a != b {
                counts[b * homes + a] += 1;
            }
        }
        Ok(ConfusionMatrix {
            homes,
            k,
            counts,
            tie_cut: self.tie_cut(k),
        })
    }

    /// The top `k` links of a connectivity graph (Fig. 4.2–4.4), best first,
    /// with the same pessimistic cut of a tie block as
    /// [`Ranking::confusion`]. Drawing them is the caller's.
    ///
    /// Errors: [`MetricsError::NonFiniteScore`] for [`LinkIntensity::Score`]
    /// when a drawn link's score is infinite.
    pub fn top_links(&self, k: usize, intensity: LinkIntensity) -> Result<Vec<Link>, MetricsError> {
        let drawn = &self.order()[..k.min(self.len())];
        let pairs = self.pairs();
        match intensity {
            LinkIntensity::Score => {
                for &index in drawn {
                    let score = pairs[index as usize].score;
                    if !score.is_finite() {
                        return Err(MetricsError::NonFiniteScore {
                            pair_index: index as usize,
                            score,
                        });
                    }
                }
                let (Some(&best), Some(&worst)) = (drawn.first(), drawn.last()) else {
                    return Ok(Vec::new());
                };
                let high = pairs[best as usize].score;
                let low = pairs[worst as usize].score;
                let span = high - low;
                Ok(drawn
                    .iter()
                    .map(|&index| Link {
                        pair_index: index,
                        intensity: if span > 0.0 {
                            (pairs[index as usize].score - low) / span
                        } else {
                            1.0
                        },
                    })
                    .collect())
            }
            LinkIntensity::Rank => {
                let count = drawn.len() as f64;
                let mut links = Vec::with_capacity(drawn.len());
                for block in self.blocks() {
                    let start = block.start as usize;
                    if start >= drawn.len() {
                        break;
                    }
                    let value = (count - start as f64) / count;
                    let end = (block.end() as usize).min(drawn.len());
                    links.extend(drawn[start..end].iter().map(|&index| Link {
                        pair_index: index,
                        intensity: value,
                    }));
                }
                Ok(links)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ScoredPair;

    fn link(score: f64, a: u16, b: u16) -> ScoredPair {
        ScoredPair {
            score,
            home_i: HomeId(a),
            home_j: HomeId(b),
            pose_correct: None,
        }
    }

    #[test]
    fn scaled_k_reproduces_the_chapter_ratios() {
        // The chapter's own scale gives its K back.
        assert_eq!(scaled_k(30_000, 1_300_000, 1_300_000), Ok(30_000));
        // A tenth of the pairs (FAB-MAP's case) gives a tenth of K.
        assert_eq!(scaled_k(30_000, 1_300_000, 130_000), Ok(3_000));
        // 30 000 · 1000 / 1.3e6 = 23.08 → 23; 30 000 · 1050 / 1.3e6 = 24.23 → 24.
        assert_eq!(scaled_k(30_000, 1_300_000, 1_000), Ok(23));
        assert_eq!(scaled_k(30_000, 1_300_000, 1_050), Ok(24));
        // 1 · 3 / 2 = 1.5 rounds up to 2.
        assert_eq!(scaled_k(1, 2, 3), Ok(2));
        // Tiny runs keep at least one link; no pairs, no links.
        assert_eq!(scaled_k(30_000, 1_300_000, 10), Ok(1));
        assert_eq!(scaled_k(30_000, 1_300_000, 0), Ok(0));
        assert_eq!(scaled_k(1, 0, 5), Err(MetricsError::ZeroChapterPairs));
    }

    /// Three homes; ranks (score): 0:(9) 0-0, 1:(8) 1-1, 2:(7) 0-2, 3:(6) 2-2,
    /// 4:(5) 2-0, 5:(4) 1-2.
    fn three_homes() -> Vec<ScoredPair> {
        vec![
            link(6.0, 2, 2),
            link(9.0, 0, 0),
            link(5.0, 2, 0),
            link(8.0, 1, 1),
            link(4.0, 1, 2),
            link(7.0, 0, 2),
        ]
    }

    #[test]
    fn confusion_of_the_top_five_by_hand() {
        let pairs = three_homes();
        let ranking = Ranking::new(&pairs).expect("valid");
        let matrix = ranking.confusion(5, 3).expect("homes in range");
        // Top 5: 0-0, 1-1, 0-2, 2-2, 2-0 → diagonal 1, 1, 1; 0↔2 twice.
        assert_eq!(matrix.rows(), [vec![1, 0, 2], vec![0, 1, 0], vec![2, 0, 1]]);
        assert_eq!(matrix.get(HomeId(2), HomeId(0)), 2);
        assert_eq!(matrix.cross_home_links(), 2);
        assert_eq!(matrix.same_home_links(), 3);
        assert_eq!(matrix.links(), 5);
        assert_eq!(matrix.tie_cut, None);
    }

    #[test]
    fn k_larger_than_the_pairs_takes_them_all() {
        let pairs = three_homes();
        let ranking = Ranking::new(&pairs).expect("valid");
        let matrix = ranking.confusion(100, 3).expect("homes in range");
        assert_eq!(matrix.links(), 6);
        assert_eq!(matrix.rows(), [vec![1, 0, 2], vec![0, 1, 1], vec![2, 1, 1]]);
        assert_eq!(matrix.tie_cut, None);
        assert_eq!(matrix.k, 100);
    }

    #[test]
    fn a_cut_tie_block_gives_its_cross_home_pairs_first() {
        // Block at 5.0 of three pairs: 0-0 (input 1), 0-1 (input 2), 1-1 (input 3).
        let pairs = [
            link(9.0, 1, 1),
            link(5.0, 0, 0),
            link(5.0, 0, 1),
            link(5.0, 1, 1),
        ];
        let ranking = Ranking::new(&pairs).expect("valid");
        let matrix = ranking.confusion(3, 2).expect("homes in range");
        // Top 3: 1-1 (9.0), then the block's cross pair 0-1, then 0-0 (input order).
        assert_eq!(matrix.rows(), [vec![1, 1], vec![1, 1]]);
        assert_eq!(
            matrix.tie_cut,
            Some(TieCut {
                block_start: 1,
                block_len: 3,
                taken: 2
            })
        );
    }

    #[test]
    fn confusion_of_empty_input_and_of_k_zero_is_all_zero() {
        let ranking = Ranking::new(&[]).expect("valid");
        let matrix = ranking.confusion(30, 2).expect("no pairs");
        assert_eq!(matrix.counts, [0, 0, 0, 0]);
        assert_eq!(matrix.tie_cut, None);
        let pairs = three_homes();
        let ranking = Ranking::new(&pairs).expect("valid");
        assert_eq!(ranking.confusion(0, 3).expect("valid").links(), 0);
    }

    #[test]
    fn a_home_beyond_the_matrix_is_an_error() {
        let pairs = three_homes();
        let ranking = Ranking::new(&pairs).expect("valid");
        assert_eq!(
            ranking.confusion(3, 2),
            Err(MetricsError::HomeOutOfRange {
                pair_index: 5,
                home: 2,
                homes: 2
            })
        );
    }

    #[test]
    fn link_intensities_by_score_and_by_rank() {
        // Scores 9, 5, 5, 1 (inputs 0..4): by score (s − 1) / 8.
        let pairs = [
            link(9.0, 0, 0),
            link(5.0, 0, 0),
            link(5.0, 0, 1),
            link(1.0, 1, 1),
        ];
        let ranking = Ranking::new(&pairs).expect("valid");
        let by_score = ranking.top_links(4, LinkIntensity::Score).expect("finite");
        let got: Vec<(u32, f64)> = by_score
            .iter()
            .map(|l| (l.pair_index, l.intensity))
            .collect();
        assert_eq!(got, [(0, 1.0), (2, 0.5), (1, 0.5), (3, 0.0)]);
        // By rank over 4 links: rank 0 → 1, tied block at rank 1 → 3/4, rank 3 → 1/4.
        let by_rank = ranking.top_links(4, LinkIntensity::Rank).expect("always");
        let got: Vec<(u32, f64)> = by_rank
            .iter()
            .map(|l| (l.pair_index, l.intensity))
            .collect();
        assert_eq!(got, [(0, 1.0), (2, 0.75), (1, 0.75), (3, 0.25)]);
        // The top 2 cut the tied block: the cross-home pair comes first.
        let top2 = ranking.top_links(2, LinkIntensity::Rank).expect("always");
        let got: Vec<(u32, f64)> = top2.iter().map(|l| (l.pair_index, l.intensity)).collect();
        assert_eq!(got, [(0, 1.0), (2, 0.5)]);
        let equal = ranking.top_links(1, LinkIntensity::Score).expect("finite");
        assert_eq!(equal[0].intensity, 1.0);
    }

    #[test]
    fn score_intensity_rejects_infinite_scores() {
        let pairs = [link(f64::INFINITY, 0, 0), link(1.0, 0, 0)];
        let ranking = Ranking::new(&pairs).expect("valid");
        assert!(matches!(
            ranking.top_links(2, LinkIntensity::Score),
            Err(MetricsError::NonFiniteScore { pair_index: 0, .. })
        ));
        assert_eq!(
            ranking.top_links(2, LinkIntensity::Rank).map(|l| l.len()),
            Ok(2)
        );
        assert_eq!(ranking.top_links(0, LinkIntensity::Score), Ok(Vec::new()));
    }
}
