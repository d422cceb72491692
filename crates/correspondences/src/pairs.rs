//! Pair lists (docs/design.md §5, "Pairs"): all pairs, a seeded uniform sample, and the
//! every-k-th image subset for FAB-MAP.

use dataset::{ImageId, PairId};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::CorrespondenceError;

/// The images sorted by id, duplicates removed.
fn canonical_images(images: &[ImageId]) -> Vec<ImageId> {
    let mut sorted = images.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    sorted
}

/// The number of unordered pairs of `n` images, `n(n−1)/2`.
pub fn pair_count(n: usize) -> u64 {
    let n = n as u64;
    n * n.saturating_sub(1) / 2
}

/// Every unordered pair of the (deduplicated) images, sorted by `(lo, hi)`.
pub fn all_pairs(images: &[ImageId]) -> Vec<PairId> {
    let sorted = canonical_images(images);
    let mut out = Vec::with_capacity(pair_count(sorted.len()) as usize);
    for (k, &lo) in sorted.iter().enumerate() {
        for &hi in &sorted[k + 1..] {
            out.push(PairId::new(lo, hi).expect("deduplicated ids are distinct"));
        }
    }
    out
}

/// A uniform integer in `0..bound` (`bound > 0`) by Lemire's multiply-shift
/// with rejection: unbiased, and portable because it uses only `next_u64`.
fn uniform_below(rng: &mut Pcg64, bound: u64) -> u64 {
    let threshold = bound.wrapping_neg() % bound;
    loop {
        let m = u128::from(rng.next_u64()) * u128::from(bound);
        if (m as u64) >= threshold {
            return (m >> 64) as u64;
        }
    }
}

/// A uniform sample without replacement of exactly `⌊fraction · n(n−1)/2⌋`
/// (the product taken in f64) of the unordered pairs of the (deduplicated)
/// images, sorted by `(lo, hi)`. docs/design.md §5: `fraction = 0.1`, a fixed seed.
///
/// Selection sampling (Knuth, TAOCP vol. 2, §3.4.2, Algorithm S): the pairs
/// are visited in canonical order and the `t`-th (from 0) is taken with
/// probability `(needed) / (M − t)`, decided by an exact integer draw from a
/// `Pcg64` seeded with `seed`. Every subset of the target size is equally
/// likely, the output comes sorted, and the same seed gives the same pairs on
/// every machine (no floating point after the size is fixed).
pub fn sample_pairs(
    images: &[ImageId],
    fraction: f64,
    seed: u64,
) -> Result<Vec<PairId>, CorrespondenceError> {
    if !(0.0..=1.0).contains(&fraction) {
        return Err(CorrespondenceError::InvalidConfig {
            field: "fraction",
            value: fraction.to_string(),
            expected: "a number in [0, 1]",
        });
    }
    let sorted = canonical_images(images);
    let total = pair_count(sorted.len());
    let mut needed = (fraction * total as f64).floor() as u64;
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = Vec::with_capacity(needed as usize);
    let mut remaining = total;
    'outer: for (k, &lo) in sorted.iter().enumerate() {
        for &hi in &sorted[k + 1..] {
            if needed == 0 {
                break 'outer;
            }
            if uniform_below(&mut rng, remaining) < needed {
                out.push(PairId::new(lo, hi).expect("deduplicated ids are distinct"));
                needed -= 1;
            }
            remaining -= 1;
        }
    }
    Ok(out)
}

/// Every `k`-th image in the given order, starting with the first: the
/// FAB-MAP subset (`k = 10` in the chapter). The order is the caller's
/// (capture order), not sorted.
pub fn every_kth(images: &[ImageId], k: usize) -> Result<Vec<ImageId>, CorrespondenceError> {
    if k == 0 {
        return Err(CorrespondenceError::InvalidConfig {
            field: "k",
            value: k.to_string(),
            expected: "a step of at least 1",
        });
    }
    Ok(images.iter().copied().step_by(k).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(n: u32) -> Vec<ImageId> {
        (0..n).map(ImageId).collect()
    }

    #[test]
    fn all_pairs_of_four_by_hand() {
        let p: Vec<(u32, u32)> = all_pairs(&[ImageId(3), ImageId(1), ImageId(2), ImageId(0)])
            .iter()
            .map(|p| (p.lo().0, p.hi().0))
            .collect();
        assert_eq!(p, vec![(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]);
    }

    #[test]
    fn sample_size_is_floor_of_fraction() {
        // 100 images: 4950 pairs, 10 % = 495 exactly; 101 images: 5050 → 505;
        // 7 images: 21 pairs, ⌊2.1⌋ = 2.
        for (n, want) in [(100, 495), (101, 505), (7, 2), (1, 0), (0, 0)] {
            let s = sample_pairs(&ids(n), 0.1, 42).expect("valid fraction");
            assert_eq!(s.len(), want, "n = {n}");
            assert!(s.windows(2).all(|w| w[0] < w[1]), "sorted and distinct");
        }
    }

    #[test]
    fn sample_at_the_chapter_scale_has_the_exact_size() {
        // 5147 images: 5147 · 5146 / 2 = 13 243 231 pairs; 10 % = 1 324 323.1.
        let s = sample_pairs(&ids(5147), 0.1, 2008).expect("valid");
        assert_eq!(pair_count(5147), 13_243_231);
        assert_eq!(s.len(), 1_324_323);
        assert!(s.windows(2).all(|w| w[0] < w[1]), "sorted and distinct");
        assert!(s.iter().all(|p| p.hi().0 < 5147));
    }

    #[test]
    fn sample_of_a_tiny_set_by_hand() {
        // 5 images: 10 pairs, half of them = 5, all canonical and distinct.
        let s = sample_pairs(&ids(5), 0.5, 3).expect("valid");
        assert_eq!(s.len(), 5);
        assert!(s.windows(2).all(|w| w[0] < w[1]));
        assert!(s.iter().all(|p| p.lo() < p.hi() && p.hi().0 < 5));
        // 0.95 of 10 = 9.5 → 9: exactly one pair is left out.
        let s = sample_pairs(&ids(5), 0.95, 3).expect("valid");
        assert_eq!(s.len(), 9);
        assert_eq!(
            all_pairs(&ids(5)).iter().filter(|p| !s.contains(p)).count(),
            1
        );
    }

    #[test]
    fn sample_whole_and_empty() {
        assert_eq!(
            sample_pairs(&ids(9), 1.0, 1).expect("valid"),
            all_pairs(&ids(9))
        );
        assert!(sample_pairs(&ids(9), 0.0, 1).expect("valid").is_empty());
        assert!(sample_pairs(&ids(9), 1.5, 1).is_err());
        assert!(sample_pairs(&ids(9), f64::NAN, 1).is_err());
    }

    #[test]
    fn sample_is_reproducible_and_seed_dependent() {
        let a = sample_pairs(&ids(200), 0.1, 7).expect("valid");
        let b = sample_pairs(&ids(200), 0.1, 7).expect("valid");
        let c = sample_pairs(&ids(200), 0.1, 8).expect("valid");
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn sample_is_loosely_uniform() {
        // 60 images → 1770 pairs; over 400 seeded draws of 177 pairs each,
        // every pair is expected 40 times. Group the pairs into 10 bins of
        // 177 consecutive pairs (expected 7080 hits each) and bound Pearson's
        // chi-square (9 degrees of freedom: mean 9, the 0.999 quantile is 27.9).
        let n_pairs = 1770usize;
        let all = all_pairs(&ids(60));
        let mut bins = [0u64; 10];
        for seed in 0..400u64 {
            for p in sample_pairs(&ids(60), 0.1, seed).expect("valid") {
                let k = all.binary_search(&p).expect("sampled pairs are pairs");
                bins[k * 10 / n_pairs] += 1;
            }
        }
        let expected = 400.0 * 177.0 / 10.0;
        let chi2: f64 = bins
            .iter()
            .map(|&o| (o as f64 - expected).powi(2) / expected)
            .sum();
        assert!(chi2 < 27.9, "chi-square {chi2} for bins {bins:?}");
    }

    #[test]
    fn every_tenth_keeps_caller_order() {
        let imgs: Vec<ImageId> = (0..25).rev().map(ImageId).collect();
        let sub = every_kth(&imgs, 10).expect("k > 0");
        assert_eq!(sub, vec![ImageId(24), ImageId(14), ImageId(4)]);
        assert!(every_kth(&imgs, 0).is_err());
    }
}
