//! Crate-level tests: the vote against the formula, the kernels against each
//! other, the file format, and accuracy on the synthetic planar scene.

use std::f64::consts::TAU;
use std::sync::OnceLock;

use dataset::{RelativePose, WorldPose, wrap_angle};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use rayon::prelude::*;

use crate::synthetic::{SceneModel, ScenePair};
use crate::vote::Kernel;
use crate::*;

fn config(n_bins: u16) -> LutConfig {
    LutConfig {
        n_bins,
        ..LutConfig::default()
    }
}

fn random_correspondences(rng: &mut Pcg64, n_bins: u16, count: usize) -> Vec<BinnedCorrespondence> {
    (0..count)
        .map(|_| BinnedCorrespondence {
            a_i: rng.random_range(0..n_bins),
            a_j: rng.random_range(0..n_bins),
            z: rng.random_range(0..n_bins),
        })
        .collect()
}

/// A table with uneven random counts, so that every bin's `log h` differs.
fn random_table(n_bins: u16, seed: u64) -> LutTable {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut trainer = LutTrainer::new(&config(n_bins)).expect("valid config");
    for _ in 0..200 {
        let correspondences = random_correspondences(&mut rng, n_bins, 40);
        let pose = RelativePose::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
        trainer
            .add_pair(&correspondences, pose)
            .expect("bins in range");
    }
    trainer.finish(TrainingSetHash([seed as u8; 32]))
}

#[test]
fn add_pair_counts_by_hand() {
    let mut trainer = LutTrainer::new(&config(4)).expect("valid config");
    // w = 90°. θ = 100° → Θ = 1, φ = -80° ≡ 280° → Φ = 3.
    let pose = RelativePose::new(100f64.to_radians(), -80f64.to_radians());
    let c = BinnedCorrespondence {
        a_i: 1,
        a_j: 2,
        z: 3,
    };
    trainer.add_pair(&[c, c], pose).expect("bins in range");
    let table = trainer.finish(TrainingSetHash([0; 32]));
    // X = (1 − 3) mod 4 = 2, Y = (2 + 1 − 3) mod 4 = 0.
    assert_eq!(table.count(2, 0, 3), Some(2));
    assert_eq!(table.count(0, 2, 3), Some(0));
    assert_eq!(table.count(4, 0, 0), None);
    assert_eq!(table.header().pairs, 1);
    assert_eq!(table.header().correspondences, 2);
    // h = (count + 1) / (2 + 64).
    let expected_hit = (3f64 / 66.0).ln();
    let expected_miss = (1f64 / 66.0).ln();
    assert!((table.log_h(2, 0, 3).expect("in range") - expected_hit).abs() < 1e-12);
    assert!((table.log_h(1, 1, 1).expect("in range") - expected_miss).abs() < 1e-12);
    // Two counts in one of 64 cells, α = 1: 64 pseudo-counts of 66.
    let occupancy = table.occupancy();
    assert_eq!(occupancy.cells, 64);
    assert_eq!(occupancy.empty_cells, 63);
    assert_eq!(occupancy.median_count, 0);
    assert!((occupancy.smoothing_share - 64.0 / 66.0).abs() < 1e-12);
    assert!((occupancy.counts_per_cell - 2.0 / 64.0).abs() < 1e-12);
}

#[test]
fn world_pairs_under_the_baseline_cut_are_skipped() {
    let mut trainer = LutTrainer::new(&config(8)).expect("valid config");
    let c = [BinnedCorrespondence {
        a_i: 1,
        a_j: 2,
        z: 3,
    }];
    let at = |x_m: f64| WorldPose {
        x_m,
        y_m: 0.0,
        psi_rad: 0.0,
    };
    assert_eq!(trainer.add_world_pair(&c, &at(0.0), &at(0.05)), Ok(false));
    assert_eq!(trainer.add_world_pair(&c, &at(0.0), &at(0.5)), Ok(true));
    assert_eq!((trainer.pairs(), trainer.skipped_pairs()), (1, 1));
    assert_eq!(trainer.correspondences(), 1);
    // j straight ahead of i: φ = 0 → Φ = 0, θ = 0: X = 1, Y = 2.
    let table = trainer.finish(TrainingSetHash([0; 32]));
    assert_eq!(table.count(1, 2, 3), Some(1));
    assert_eq!(table.header().skipped_pairs, 1);
}

#[test]
fn trainer_refuses_bad_input() {
    let mut trainer = LutTrainer::new(&config(8)).expect("valid config");
    let bad = [BinnedCorrespondence {
        a_i: 8,
        a_j: 0,
        z: 0,
    }];
    assert!(matches!(
        trainer.add_pair(&bad, RelativePose::new(0.0, 0.0)),
        Err(LutError::BinOutOfRange { index: 0, .. })
    ));
    let nan = RelativePose {
        theta_rad: 0.0,
        phi_rad: f64::NAN,
    };
    assert!(matches!(
        trainer.add_pair(&[], nan),
        Err(LutError::NonFiniteAngle { what: "phi", .. })
    ));
    let other = LutTrainer::new(&LutConfig {
        alpha: 2.0,
        ..config(8)
    })
    .expect("valid config");
    assert!(matches!(
        trainer.merge(other),
        Err(LutError::MergeMismatch { field: "alpha", .. })
    ));
    assert!(LutTrainer::new(&config(1)).is_err());
}

/// Eq. 4.3 written out per pose on the table's fixed-point levels: the
/// integer sums must agree exactly.
fn direct_levels(table: &LutTable, correspondences: &[BinnedCorrespondence]) -> Vec<i32> {
    let n = table.n_bins();
    let mut grid = vec![0i32; usize::from(n) * usize::from(n)];
    for phi in 0..n {
        for theta in 0..n {
            let mut sum = 0i32;
            for c in correspondences {
                let x = (c.a_i + n - phi) % n;
                let y = (c.a_j + theta + n - phi) % n;
                sum += i32::from(table.level(x, y, c.z));
            }
            grid[usize::from(phi) * usize::from(n) + usize::from(theta)] = sum;
        }
    }
    grid
}

/// Eq. 4.3 in f64 on the exact `log h`.
fn direct_log_likelihood(table: &LutTable, correspondences: &[BinnedCorrespondence]) -> Vec<f64> {
    let n = table.n_bins();
    let mut grid = Vec::with_capacity(usize::from(n) * usize::from(n));
    for phi in 0..n {
        for theta in 0..n {
            grid.push(
                correspondences
                    .iter()
                    .map(|c| {
                        let (x, y) = ((c.a_i + n - phi) % n, (c.a_j + theta + n - phi) % n);
                        table.log_h(x, y, c.z).expect("bins in range")
                    })
                    .sum(),
            );
        }
    }
    grid
}

#[test]
fn quantised_table_is_within_half_a_level_of_log_h() {
    for n_bins in [2, 16] {
        let table = random_table(n_bins, 21);
        let half_level = 0.5 / table.scale;
        // The largest power of two that maps the range onto 0..=255: the
        // range spans more than 127.5 levels and at most 255.
        let range = (0..n_bins)
            .flat_map(|x| (0..n_bins).flat_map(move |y| (0..n_bins).map(move |z| (x, y, z))))
            .map(|(x, y, z)| table.log_h(x, y, z).expect("in range"))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        let levels = (range.1 - range.0) * table.scale;
        assert!(levels > 127.5 && levels <= 255.0, "{levels} levels");
        for x in 0..n_bins {
            for y in 0..n_bins {
                for z in 0..n_bins {
                    let exact = table.log_h(x, y, z).expect("in range");
                    let fixed = f64::from(table.level(x, y, z)) / table.scale + table.offset;
                    assert!(
                        (fixed - exact).abs() <= half_level * (1.0 + 1e-9),
                        "{fixed} vs {exact}"
                    );
                }
            }
        }
    }
}

#[test]
fn vote_matches_the_formula() {
    // 16 and 32 use the fixed-N kernels, 12 the dynamic one.
    for n_bins in [12, 16, 32] {
        let table = random_table(n_bins, u64::from(n_bins));
        let mut rng = Pcg64::seed_from_u64(3);
        for count in [0, 1, 7, 50] {
            let correspondences = random_correspondences(&mut rng, n_bins, count);
            let mut scratch = LutScratch::default();
            table
                .score_into(&correspondences, &mut scratch)
                .expect("bins in range");
            assert_eq!(
                scratch.levels(),
                direct_levels(&table, &correspondences),
                "N = {n_bins}"
            );
            let grid = table
                .log_likelihood(&correspondences)
                .expect("bins in range");
            let exact = direct_log_likelihood(&table, &correspondences);
            let tolerance = count as f64 * 0.5 / table.scale + 1e-9;
            for (got, want) in grid.iter().zip(&exact) {
                assert!((got - want).abs() <= tolerance, "{got} vs {want}");
            }
        }
    }
}

#[test]
fn all_kernels_agree_bit_for_bit() {
    let kernels = Kernel::all_available();
    for n_bins in [12, 16, 20, 64, 128] {
        let table = random_table(n_bins, 100 + u64::from(n_bins));
        let mut rng = Pcg64::seed_from_u64(4);
        // 257 fill one 16-bit block, 600 span three.
        for count in [0, 3, 50, 200, 257, 600] {
            let correspondences = random_correspondences(&mut rng, n_bins, count);
            let results: Vec<_> = kernels
                .iter()
                .map(|&kernel| {
                    let mut scratch = LutScratch::default();
                    let score = table
                        .score_with(kernel, &correspondences, &mut scratch)
                        .expect("bins in range");
                    (score, scratch.levels().to_vec())
                })
                .collect();
            let rotations: Vec<_> = kernels
                .iter()
                .map(|&kernel| {
                    table
                        .score_rotation_with(kernel, &correspondences, &mut LutScratch::default())
                        .expect("bins in range")
                })
                .collect();
            for r in &rotations[1..] {
                assert_eq!(r.theta_bin, rotations[0].theta_bin);
                assert_eq!(r.similarity.to_bits(), rotations[0].similarity.to_bits());
                assert_eq!(r.log_odds.to_bits(), rotations[0].log_odds.to_bits());
            }
            let (score_a, levels_a) = &results[0];
            for (score_b, levels_b) in &results[1..] {
                assert_eq!(levels_a, levels_b);
                assert_eq!(score_a.similarity.to_bits(), score_b.similarity.to_bits());
                assert_eq!(score_a.log_odds.to_bits(), score_b.log_odds.to_bits());
                assert_eq!(
                    (score_a.theta_bin, score_a.phi_bin),
                    (score_b.theta_bin, score_b.phi_bin)
                );
            }
        }
    }
}

/// `S_L` and λ by the textbook formulas in f64 with the standard library's
/// `exp`, from a log-likelihood grid.
fn reference_summary(values: &[f64]) -> (usize, f64, f64) {
    let (argmax, max) =
        values
            .iter()
            .copied()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (i, v)| {
                if v > best.1 { (i, v) } else { best }
            });
    let total: f64 = values.iter().map(|v| (v - max).exp()).sum();
    let similarity = 1.0 / total;
    let others: Vec<f64> = values
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != argmax)
        .map(|(_, &v)| v)
        .collect();
    let second = others.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let rest: f64 = others.iter().map(|v| (v - second).exp()).sum();
    let log_odds = max - (second + rest.ln());
    (argmax, similarity, log_odds)
}

#[test]
fn summary_by_hand() {
    let scale = 1024.0;
    let summary = |grid: &[i32]| {
        let s = crate::vote::summarise(2, grid, scale);
        let log_odds = s.log_odds(scale);
        (
            s.argmax,
            crate::vote::similarity_from_log_odds(log_odds),
            log_odds,
        )
    };
    let e = std::f64::consts::E;
    // logL = (0, 0, 0, 1) nats: S_L = e / (3 + e), λ = 1 − ln 3.
    let (argmax, similarity, log_odds) = summary(&[0, 0, 0, 1024]);
    assert_eq!(argmax, 3);
    assert!((similarity - e / (3.0 + e)).abs() < 1e-7);
    assert!((log_odds - (1.0 - 3f64.ln())).abs() < 1e-7);
    // A best pose 1000 nats ahead: S_L rounds to 1, λ = 1000 − ln 3 does not saturate.
    let (argmax, similarity, log_odds) = summary(&[-1_024_000, 0, -1_024_000, -1_024_000]);
    assert_eq!(argmax, 1);
    assert_eq!(similarity, 1.0);
    assert!((log_odds - (1000.0 - 3f64.ln())).abs() < 1e-9);
    // Ties: the first maximum wins, λ = −ln(1 + 2 e^{-1}) < 0.
    let (argmax, _, log_odds) = summary(&[-1024, 0, 0, -1024]);
    assert_eq!(argmax, 1);
    assert!((log_odds + (1.0 + 2.0 / e).ln()).abs() < 1e-6);
}

#[test]
fn exp_non_positive_is_accurate() {
    for i in 0..87_000 {
        let x = -(i as f32) * 1e-3;
        let expected = f64::from(x).exp();
        let got = f64::from(crate::vote::exp_non_positive(x));
        assert!(
            ((got - expected) / expected).abs() < 1.5e-7,
            "exp({x}) = {got}, expected {expected}"
        );
    }
    assert_eq!(crate::vote::exp_non_positive(0.0), 1.0);
    assert_eq!(crate::vote::exp_non_positive(-88.0), 0.0);
    assert_eq!(crate::vote::exp_non_positive(f32::NEG_INFINITY), 0.0);
}

#[test]
fn exp_tables_hold_the_nearest_f32() {
    use crate::vote::exp_tables::{HI, L5, L10, L15};
    for (table, per_step) in [
        (&HI, 1.0),
        (&L5, 1.0 / 32.0),
        (&L10, 1.0 / 1024.0),
        (&L15, 1.0 / 32768.0),
    ] {
        for (m, &entry) in table.iter().enumerate() {
            let exact = (-(m as f64) * per_step).exp();
            if per_step == 1.0 && m == 31 {
                assert_eq!(entry, 0.0, "HI[31] flushes");
            } else {
                // Nearest: within half an ulp of the f32 entry.
                let half_ulp = f64::from(f32::from_bits(entry.to_bits() + 1) - entry) / 2.0;
                assert!(
                    (f64::from(entry) - exact).abs() <= half_ulp,
                    "{m}: {entry} vs {exact}"
                );
            }
        }
    }
}

#[test]
fn level_exp_terms_are_within_their_bound_of_f64_exp() {
    let ulp = 2f64.powi(-24);
    for s in -16..=14 {
        let scale = f64::from(s).exp2();
        let exp = crate::vote::LevelExp::new(scale);
        // Two lookups and a product for up to 2⁵ levels per nat, three and
        // two up to 2¹⁰, four and three above: each entry and product
        // rounds once.
        let bound = if s <= 5 {
            3.0 * ulp
        } else if s <= 10 {
            5.0 * ulp
        } else {
            7.0 * ulp
        };
        let shift = -7;
        for d in 0..(31i32 << s.max(0)) + 100 {
            let x = f64::from(d) / scale;
            let got = f64::from(exp.term(shift - d, shift));
            let exact = (-x).exp();
            if x < 31.0 {
                let error = (got - exact).abs() / exact;
                assert!(error <= bound, "scale 2^{s}, d = {d}: {got} vs {exact}");
            } else {
                assert_eq!(got, 0.0, "scale 2^{s}, d = {d}: flushed at 31 nats");
                assert!(exact <= (-31f64).exp());
            }
        }
        // A value above the shift (the skipped maximum) gives 0, not garbage.
        assert_eq!(exp.term(shift + 5, shift), 0.0);
        assert_eq!(exp.term(-255 * 65_536, 0), 0.0);
    }
}

#[test]
fn zero_correspondences_give_the_uniform_posterior() {
    for n_bins in [16, 128] {
        let table = random_table(n_bins, 5);
        let score = table.score(&[]).expect("nothing to check");
        let cells = f64::from(n_bins) * f64::from(n_bins);
        assert!(
            (score.similarity * cells - 1.0).abs() < 1e-12,
            "{}",
            score.similarity
        );
        assert!((score.log_odds + (cells - 1.0).ln()).abs() < 1e-12);
        assert_eq!((score.theta_bin, score.phi_bin), (0, 0));
    }
}

#[test]
fn score_refuses_bins_of_another_table() {
    let table = random_table(16, 6);
    let c = [BinnedCorrespondence {
        a_i: 0,
        a_j: 16,
        z: 0,
    }];
    assert!(matches!(
        table.score(&c),
        Err(LutError::BinOutOfRange { n_bins: 16, .. })
    ));
    assert!(table.log_likelihood(&c).is_err());
}

#[test]
fn file_round_trip() {
    let table = random_table(12, 7);
    let bytes = table.to_bytes();
    assert_eq!(&bytes[..8], b"VSIMLUT\0");
    assert_eq!(bytes.len(), 100 + 8 * 12 * 12 * 12 + 4);
    let loaded = LutTable::from_bytes(&bytes).expect("valid file");
    assert_eq!(loaded, table);
}

/// A version 2 file (the same layout without the kernel field) reads as a
/// table without a kernel, with the same scores.
#[test]
fn a_version_two_file_reads_as_a_table_without_a_kernel() {
    let table = random_table(8, 9);
    let v3 = table.to_bytes();
    let mut v2 = v3[..92].to_vec();
    v2[8..12].copy_from_slice(&2u32.to_le_bytes());
    v2.extend_from_slice(&v3[100..v3.len() - 4]);
    let checksum = crc32fast::hash(&v2);
    v2.extend_from_slice(&checksum.to_le_bytes());
    let loaded = LutTable::from_bytes(&v2).expect("a version 2 file");
    assert_eq!(loaded, table);
}

#[test]
fn the_kernel_spreads_a_count_as_a_gaussian_and_keeps_the_total() {
    let n = 16u16;
    let width = TAU / f64::from(n);
    let config = LutConfig {
        n_bins: n,
        kernel_rad: width,
        ..LutConfig::default()
    };
    let mut trainer = LutTrainer::new(&config).expect("valid config");
    // X = A_i − Φ, Y = A_j + Θ − Φ with Θ = Φ = 0 (pose bin centres at
    // w/2): the count lands at (3, 5, 7).
    let pose = RelativePose::new(0.5 * width, 0.5 * width);
    let c = BinnedCorrespondence {
        a_i: 3,
        a_j: 5,
        z: 7,
    };
    trainer.add_pair(&[c; 10], pose).expect("bins in range");
    let table = trainer.finish(TrainingSetHash([1; 32]));
    assert_eq!(table.count(3, 5, 7), Some(10));
    // σ = one bin: weights exp(−d²/2) for d = −4..=4, normalised.
    let weight = |d: f64| (-0.5 * d * d).exp();
    let norm: f64 = (-4..=4).map(|d| weight(f64::from(d))).sum();
    let total = (10.0 + f64::from(n).powi(3)).ln();
    let smoothed =
        |dx: f64, dy: f64, dz: f64| 10.0 * weight(dx) * weight(dy) * weight(dz) / norm.powi(3);
    for (x, y, z, dx, dy, dz) in [
        (3, 5, 7, 0.0, 0.0, 0.0),
        (4, 5, 7, 1.0, 0.0, 0.0),
        (3, 3, 7, 0.0, 2.0, 0.0),
        (2, 6, 8, 1.0, 1.0, 1.0),
    ] {
        let expected = (smoothed(dx, dy, dz) + 1.0).ln() - total;
        let got = table.log_h(x, y, z).expect("in range");
        assert!(
            (got - expected).abs() < 1e-12,
            "({x}, {y}, {z}): {got} vs {expected}"
        );
    }
    // Five bins away (beyond 4σ) nothing arrives: only α.
    assert!((table.log_h(8, 5, 7).expect("in range") + total).abs() < 1e-12);
    let mass: f64 = (0..n)
        .flat_map(|x| (0..n).flat_map(move |y| (0..n).map(move |z| (x, y, z))))
        .map(|(x, y, z)| table.log_h(x, y, z).expect("in range").exp())
        .sum();
    assert!((mass - 1.0).abs() < 1e-9, "h sums to {mass}");
    let bytes = table.to_bytes();
    assert_eq!(LutTable::from_bytes(&bytes).expect("valid"), table);
    // A table with a kernel is not one without.
    assert!(
        table
            .check_matches(&LutConfig::lut16(), &TrainingSetHash([1; 32]))
            .is_err()
    );
}

#[test]
fn a_flipped_byte_is_detected() {
    let bytes = random_table(8, 8).to_bytes();
    // Every byte of the header and checksum, and a spread of count bytes.
    let positions = (0..100)
        .chain((100..bytes.len()).step_by(37))
        .chain(bytes.len() - 4..bytes.len());
    for position in positions {
        for mask in [0x01u8, 0x80] {
            let mut corrupt = bytes.clone();
            corrupt[position] ^= mask;
            let result = LutTable::from_bytes(&corrupt);
            assert!(
                result.is_err(),
                "flip {mask:#x} at byte {position} went unnoticed"
            );
            if position >= 12 {
                assert!(
                    matches!(result, Err(LutError::ChecksumMismatch { .. })),
                    "byte {position}: {result:?}"
                );
            }
        }
    }
    assert!(matches!(
        LutTable::from_bytes(&bytes[..50]),
        Err(LutError::FileLength { .. })
    ));
    assert!(matches!(
        LutTable::from_bytes(&bytes[..bytes.len() - 1]),
        Err(LutError::ChecksumMismatch { .. })
    ));
    // Version 1 (the 16-bit build) and unknown versions are refused too.
    for old in [1u8, 4] {
        let mut wrong_version = bytes.clone();
        wrong_version[8] = old;
        assert!(
            matches!(
                LutTable::from_bytes(&wrong_version),
                Err(LutError::UnsupportedVersion { found, expected: 3 }) if found == u32::from(old)
            ),
            "version {old}"
        );
    }
    let mut wrong_magic = bytes;
    wrong_magic[0] = b'X';
    assert!(matches!(
        LutTable::from_bytes(&wrong_magic),
        Err(LutError::BadMagic { .. })
    ));
}

#[test]
fn a_table_from_another_config_or_training_set_is_refused() {
    let table = random_table(16, 9);
    let hash = TrainingSetHash([9; 32]);
    assert_eq!(table.check_matches(&config(16), &hash), Ok(()));
    let field = |other: LutConfig| match table.check_matches(&other, &hash) {
        Err(LutError::ConfigMismatch { field, .. }) => field,
        result => panic!("expected ConfigMismatch, got {result:?}"),
    };
    assert_eq!(field(config(128)), "n_bins");
    assert_eq!(
        field(LutConfig {
            alpha: 0.5,
            ..config(16)
        }),
        "alpha"
    );
    assert_eq!(
        field(LutConfig {
            min_baseline_m: 0.2,
            ..config(16)
        }),
        "min_baseline_m"
    );
    assert_eq!(
        field(LutConfig {
            z_definition: ZDefinition::ElevationAtan2,
            ..config(16)
        }),
        "z_definition"
    );
    let error = table
        .check_matches(&config(16), &TrainingSetHash([1; 32]))
        .expect_err("another training set");
    assert!(matches!(error, LutError::TrainingSetMismatch { .. }));
    assert!(error.to_string().contains(&"09".repeat(32)), "{error}");
}

// ---- The synthetic planar scene (docs/design.md §2) -------------------------------

const TRAIN_SEED: u64 = 0x7ab1e;
const TEST_SEED: u64 = 0x7e57;

/// Pair `index` of a seeded stream: its own RNG, so the data do not depend
/// on the thread count.
fn scene_pair(model: &SceneModel, seed: u64, index: u64) -> ScenePair {
    let mut rng = Pcg64::seed_from_u64(seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    model.pair(&mut rng)
}

fn bin_scene(binning: &LutBinning, pair: &ScenePair) -> Vec<BinnedCorrespondence> {
    pair.bearings
        .iter()
        .map(|b| binning.bin_pair(b).expect("finite bearings"))
        .collect()
}

/// Trains on `pairs` synthetic pairs in parallel chunks of `chunk` pairs.
fn train_synthetic(config: &LutConfig, pairs: u64, chunk: u64) -> LutTable {
    let model = SceneModel::default();
    let trainers: Vec<LutTrainer> = (0..pairs.div_ceil(chunk))
        .into_par_iter()
        .map(|c| {
            let mut trainer = LutTrainer::new(config).expect("valid config");
            let binning = trainer.binning();
            for index in c * chunk..((c + 1) * chunk).min(pairs) {
                let pair = scene_pair(&model, TRAIN_SEED, index);
                let added = trainer
                    .add_world_pair(&bin_scene(&binning, &pair), &pair.pose_i, &pair.pose_j)
                    .expect("bins in range");
                assert!(added, "baselines are at least 0.3 m");
            }
            trainer
        })
        .collect();
    let mut trainers = trainers.into_iter();
    let mut total = trainers.next().expect("at least one chunk");
    for trainer in trainers {
        total.merge(trainer).expect("same config");
    }
    total.finish(TrainingSetHash([0x5e; 32]))
}

fn trained(n_bins: u16) -> &'static LutTable {
    static LUT16: OnceLock<LutTable> = OnceLock::new();
    static LUT128: OnceLock<LutTable> = OnceLock::new();
    match n_bins {
        16 => LUT16.get_or_init(|| train_synthetic(&config(16), 4_000, 500)),
        128 => LUT128.get_or_init(|| train_synthetic(&config(128), 20_000, 2_500)),
        _ => unreachable!("only the presets are trained"),
    }
}

#[test]
fn training_does_not_depend_on_chunking() {
    let config = config(16);
    let reference = train_synthetic(&config, 300, 300).to_bytes();
    for chunk in [1, 7, 64] {
        assert!(
            train_synthetic(&config, 300, chunk).to_bytes() == reference,
            "chunk {chunk}"
        );
    }
}

/// `cos z · sin x − sin z · sin y` (the planar constraint of docs/design.md §2).
fn constraint(x: f64, y: f64, z: f64) -> f64 {
    z.cos() * x.sin() - z.sin() * y.sin()
}

#[test]
fn table_mass_lies_on_the_epipolar_surface() {
    let table = trained(16);
    let n = 16u16;
    let w = TAU / f64::from(n);
    // A cell is on the surface if the constraint changes sign over a 5×5×5
    // lattice of points in it (corners included).
    let on_surface = |x: u16, y: u16, z: u16| {
        let mut signs = [false; 2];
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..5 {
                    let at = |bin: u16, step: i32| (f64::from(bin) + f64::from(step) / 4.0) * w;
                    let r = constraint(at(x, i), at(y, j), at(z, k));
                    signs[usize::from(r > 0.0)] = true;
                }
            }
        }
        signs[0] && signs[1]
    };
    let (mut surface_cells, mut surface_mass) = (0u64, 0u64);
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                if on_surface(x, y, z) {
                    surface_cells += 1;
                    surface_mass += table.count(x, y, z).expect("in range");
                }
            }
        }
    }
    let volume = surface_cells as f64 / f64::from(n).powi(3);
    let mass = surface_mass as f64 / table.header().correspondences as f64;
    eprintln!(
        "LUT16 surface cells: {:.3} of the volume, {:.3} of the mass",
        volume, mass
    );
    // 60 % of the correspondences are inliers on the surface, up to the
    // binning of x and y (±1 bin) and 0.3° noise; outliers fall on it in
    // proportion to its volume. So the surface must hold much more than its
    // volume share and more than the outliers alone could put there.
    assert!(mass > 0.4 * volume + 0.3, "mass {mass}, volume {volume}");
    assert!(mass > 2.0 * volume, "mass {mass}, volume {volume}");
}

struct Accuracy {
    ml_bin_rate: f64,
    theta_bin_rate: f64,
    phi_bin_rate: f64,
    within_one_bin_rate: f64,
    mean_signed_theta_error_bins: f64,
    near_pairs: usize,
}

fn accuracy(table: &LutTable, pairs: u64) -> Accuracy {
    let binning = table.binning();
    let model = SceneModel::default();
    let w = binning.bin_width_rad();
    let n = i32::from(table.n_bins());
    let (mut exact, mut near, mut error_sum) = (0usize, 0usize, 0.0);
    let mut scratch = LutScratch::default();
    let (mut theta_hits, mut phi_hits) = (0usize, 0usize);
    for index in 0..pairs {
        let pair = scene_pair(&model, TEST_SEED, index);
        let score = table
            .score_into(&bin_scene(&binning, &pair), &mut scratch)
            .expect("bins in range");
        let truth = binning.pose_bin(&pair.truth).expect("finite pose");
        if (score.theta_bin, score.phi_bin) == (truth.theta_bin, truth.phi_bin) {
            exact += 1;
        }
        theta_hits += usize::from(score.theta_bin == truth.theta_bin);
        phi_hits += usize::from(score.phi_bin == truth.phi_bin);
        let bin_distance = |a: u16, b: u16| {
            let d = (i32::from(a) - i32::from(b)).rem_euclid(n);
            d.min(n - d)
        };
        if bin_distance(score.theta_bin, truth.theta_bin) <= 1
            && bin_distance(score.phi_bin, truth.phi_bin) <= 1
        {
            near += 1;
            error_sum += wrap_angle(score.pose.theta_rad - pair.truth.theta_rad);
        }
    }
    Accuracy {
        ml_bin_rate: exact as f64 / pairs as f64,
        theta_bin_rate: theta_hits as f64 / pairs as f64,
        phi_bin_rate: phi_hits as f64 / pairs as f64,
        within_one_bin_rate: near as f64 / pairs as f64,
        mean_signed_theta_error_bins: error_sum / near as f64 / w,
        near_pairs: near,
    }
}

#[test]
fn ml_bin_contains_the_true_pose_without_half_bin_bias() {
    for (n_bins, pairs) in [(16u16, 2_000u64), (128, 1_000)] {
        let a = accuracy(trained(n_bins), pairs);
        eprintln!(
            "LUT{n_bins}: ML bin holds the true pose for {:.3} of {pairs} pairs (Θ bin {:.3}, \
             Φ bin {:.3}), within one bin {:.3}; mean signed theta error {:+.4} bins over {} pairs",
            a.ml_bin_rate,
            a.theta_bin_rate,
            a.phi_bin_rate,
            a.within_one_bin_rate,
            a.mean_signed_theta_error_bins,
            a.near_pairs
        );
        assert!(a.ml_bin_rate > 0.5, "LUT{n_bins}: {}", a.ml_bin_rate);
        assert!(
            a.within_one_bin_rate > 0.9,
            "LUT{n_bins}: {}",
            a.within_one_bin_rate
        );
        assert!(
            a.mean_signed_theta_error_bins.abs() < 0.1,
            "LUT{n_bins}: half-bin bias {}",
            a.mean_signed_theta_error_bins
        );
    }
}

#[test]
fn similarity_is_bounded_and_log_odds_orders_as_similarity() {
    let table = trained(16);
    let binning = table.binning();
    let model = SceneModel::default();
    let cells = 256.0;
    let mut scores = Vec::new();
    let mut scratch = LutScratch::default();
    for index in 0..300u64 {
        let pair = scene_pair(&model, TEST_SEED + 1, index);
        // Keep 0 to 49 correspondences, so that weak and strong pairs mix.
        let kept = (index % 50) as usize;
        let correspondences = &bin_scene(&binning, &pair)[..kept];
        let score = table
            .score_into(correspondences, &mut scratch)
            .expect("bins in range");
        assert!(score.similarity >= (1.0 - 1e-12) / cells && score.similarity <= 1.0);
        let grid = table
            .log_likelihood(correspondences)
            .expect("bins in range");
        let (argmax, similarity, log_odds) = reference_summary(&grid);
        assert_eq!(
            argmax,
            usize::from(score.phi_bin) * 16 + usize::from(score.theta_bin)
        );
        assert!(
            (score.similarity - similarity).abs() <= 1e-6 * similarity,
            "{score:?} vs {similarity}"
        );
        assert!(
            (score.log_odds - log_odds).abs() < 1e-5,
            "{score:?} vs {log_odds}"
        );
        scores.push(score);
    }
    let unsaturated: Vec<&LutScore> = scores
        .iter()
        .filter(|s| s.similarity < 1.0 - 1e-9)
        .collect();
    assert!(unsaturated.len() > 50, "{} unsaturated", unsaturated.len());
    for a in &unsaturated {
        for b in &unsaturated {
            if a.similarity < b.similarity {
                assert!(a.log_odds < b.log_odds, "{a:?} vs {b:?}");
            }
        }
    }
}

/// `log_evidence` written from its definition on the f64 grid of
/// `log_likelihood`: `ln((1/N²) Σ_b exp(logL_b))`, and for no
/// correspondences 0 (every pose has likelihood 1).
#[test]
fn log_evidence_matches_its_definition() {
    let mut rng = Pcg64::seed_from_u64(37);
    for n_bins in [16u16, 128] {
        let table = random_table(n_bins, 5);
        let empty = table.score(&[]).expect("valid");
        assert!(empty.log_evidence.abs() < 1e-9, "{empty:?}");
        for count in [1usize, 4, 40, 400] {
            let c = random_correspondences(&mut rng, n_bins, count);
            let grid = table.log_likelihood(&c).expect("valid bins");
            let max = grid.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let expected = max + grid.iter().map(|v| (v - max).exp()).sum::<f64>().ln()
                - 2.0 * f64::from(n_bins).ln();
            let got = table.score(&c).expect("valid").log_evidence;
            // The kernels sum the other poses' terms with f32 exponentials.
            assert!(
                (got - expected).abs() < 1e-6 * (1.0 + expected.abs()),
                "N = {n_bins}, n = {count}: {got} vs {expected}"
            );
        }
    }
}

/// The rotation posterior from the f64 grid of `log_likelihood`, written
/// straight from its definition: per Θ, ln Σ_Φ exp(logL); then the share.
fn rotation_reference(table: &LutTable, c: &[BinnedCorrespondence]) -> (usize, f64, f64) {
    let n = usize::from(table.n_bins());
    let grid = table.log_likelihood(c).expect("valid bins");
    let lse = |v: &[f64]| {
        let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
    };
    let marginals: Vec<f64> = (0..n)
        .map(|theta| lse(&(0..n).map(|phi| grid[phi * n + theta]).collect::<Vec<_>>()))
        .collect();
    let best = (0..n)
        .max_by(|&a, &b| marginals[a].total_cmp(&marginals[b]).then(b.cmp(&a)))
        .expect("bins");
    let others: Vec<f64> = (0..n)
        .filter(|&t| t != best)
        .map(|t| marginals[t])
        .collect();
    let log_odds = marginals[best] - lse(&others);
    (best, (marginals[best] - lse(&marginals)).exp(), log_odds)
}

#[test]
fn rotation_posterior_matches_its_definition() {
    let mut rng = Pcg64::seed_from_u64(31);
    for n_bins in [16u16, 128] {
        let table = random_table(n_bins, 9);
        // No correspondences: every rotation has mass 1/N.
        let empty = table
            .score_rotation_into(&[], &mut LutScratch::default())
            .expect("valid");
        assert!((empty.similarity * f64::from(n_bins) - 1.0).abs() < 1e-9);
        assert!((empty.log_odds + (f64::from(n_bins) - 1.0).ln()).abs() < 1e-9);
        for count in [1usize, 5, 50, 300] {
            let c = random_correspondences(&mut rng, n_bins, count);
            let got = table
                .score_rotation_into(&c, &mut LutScratch::default())
                .expect("valid");
            let (best, similarity, log_odds) = rotation_reference(&table, &c);
            assert_eq!(
                usize::from(got.theta_bin),
                best,
                "N = {n_bins}, n = {count}"
            );
            assert!(
                (got.similarity - similarity).abs() < 1e-5,
                "{} vs {similarity}",
                got.similarity
            );
            assert!(
                (got.log_odds - log_odds).abs() < 1e-4 * (1.0 + log_odds.abs()),
                "{} vs {log_odds}",
                got.log_odds
            );
            assert!(got.similarity >= 1.0 / f64::from(n_bins) - 1e-12 && got.similarity <= 1.0);
        }
    }
}

/// The level of `(x, y, z)` by the quantisation rule of `LutTable`, from
/// the exact `log h`, its offset and scale: `−round((offset − log h) · scale)`.
fn naive_level(table: &LutTable, x: u16, y: u16, z: u16) -> f64 {
    let log_h = table.log_h(x, y, z).expect("in range");
    -((table.offset - log_h) * table.scale).round()
}

#[test]
fn every_kernel_matches_a_naive_f64_vote_on_the_quantised_table() {
    let mut rng = Pcg64::seed_from_u64(41);
    for n_bins in [16u16, 20, 128] {
        let table = random_table(n_bins, 300 + u64::from(n_bins));
        let n = n_bins;
        // The stored levels follow the rule, wherever the layout puts them.
        for _ in 0..2_000 {
            let (x, y, z) = (
                rng.random_range(0..n),
                rng.random_range(0..n),
                rng.random_range(0..n),
            );
            assert_eq!(
                f64::from(table.level(x, y, z)),
                naive_level(&table, x, y, z)
            );
        }
        for count in [1usize, 50, 300] {
            let c = random_correspondences(&mut rng, n_bins, count);
            // Eq. 4.3 per pose, in f64, on the quantised values.
            let mut naive = Vec::with_capacity(usize::from(n) * usize::from(n));
            for phi in 0..n {
                for theta in 0..n {
                    naive.push(
                        c.iter()
                            .map(|c| {
                                let x = (c.a_i + n - phi) % n;
                                let y = (c.a_j + theta + n - phi) % n;
                                naive_level(&table, x, y, c.z) / table.scale + table.offset
                            })
                            .sum::<f64>(),
                    );
                }
            }
            let exact = direct_log_likelihood(&table, &c);
            for kernel in Kernel::all_available() {
                let mut scratch = LutScratch::default();
                table
                    .score_with(kernel, &c, &mut scratch)
                    .expect("bins in range");
                for (i, &level) in scratch.levels().iter().enumerate() {
                    let got = table.log_likelihood_of(level, count);
                    // Only f64 rounding of the naive sum separates them.
                    assert!(
                        (got - naive[i]).abs() <= 1e-9 * (1.0 + naive[i].abs()),
                        "{kernel:?} N = {n_bins}, {count}: {got} vs {}",
                        naive[i]
                    );
                    // And each term is within half a level of log h.
                    let rounding = count as f64 * 0.5 / table.scale;
                    assert!((got - exact[i]).abs() <= rounding * (1.0 + 1e-9) + 1e-9);
                }
            }
        }
    }
}

/// What the 16-bit table of format version 1 gave: `log h` rounded to the
/// largest power-of-two scale that maps its range onto 0..=32767, the vote
/// in f64 and the textbook summary.
fn sixteen_bit_summary(table: &LutTable, c: &[BinnedCorrespondence]) -> (usize, f64, f64, f64) {
    let n = table.n_bins();
    let log_h = |x, y, z| table.log_h(x, y, z).expect("in range");
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                lo = lo.min(log_h(x, y, z));
                hi = hi.max(log_h(x, y, z));
            }
        }
    }
    let scale = (32767.0 / (hi - lo))
        .log2()
        .floor()
        .clamp(-16.0, 14.0)
        .exp2();
    let mut grid = Vec::with_capacity(usize::from(n) * usize::from(n));
    for phi in 0..n {
        for theta in 0..n {
            grid.push(
                c.iter()
                    .map(|c| {
                        let (x, y) = ((c.a_i + n - phi) % n, (c.a_j + theta + n - phi) % n);
                        ((log_h(x, y, c.z) - hi) * scale).round() / scale + hi
                    })
                    .sum::<f64>(),
            );
        }
    }
    let (argmax, similarity, log_odds) = reference_summary(&grid);
    (argmax, similarity, log_odds, scale)
}

#[test]
fn eight_bit_rounding_against_the_sixteen_bit_table() {
    for (n_bins, pairs) in [(16u16, 300u64), (128, 60)] {
        let table = trained(n_bins);
        let binning = table.binning();
        let model = SceneModel::default();
        let mut scratch = LutScratch::default();
        let (mut max_dl, mut sum_dl, mut max_ds, mut sum_ds, mut same_bin) =
            (0f64, 0.0, 0f64, 0.0, 0);
        let mut scale16 = 0.0;
        for index in 0..pairs {
            let pair = scene_pair(&model, TEST_SEED + 2, index);
            let c = bin_scene(&binning, &pair);
            let score = table.score_into(&c, &mut scratch).expect("bins in range");
            let (argmax, similarity, log_odds, scale) = sixteen_bit_summary(table, &c);
            scale16 = scale;
            let dl = (score.log_odds - log_odds).abs();
            let ds = (score.similarity - similarity).abs();
            (max_dl, sum_dl) = (max_dl.max(dl), sum_dl + dl);
            (max_ds, sum_ds) = (max_ds.max(ds), sum_ds + ds);
            let bin =
                usize::from(score.phi_bin) * usize::from(n_bins) + usize::from(score.theta_bin);
            same_bin += usize::from(bin == argmax);
            // Each of the n terms of every pose moves by at most half a
            // level of either table, and λ moves by at most twice that.
            let bound = 2.0 * c.len() as f64 * (0.5 / table.scale + 0.5 / scale) + 1e-6;
            assert!(
                dl <= bound,
                "LUT{n_bins} pair {index}: |Δλ| = {dl} > {bound}"
            );
        }
        eprintln!(
            "LUT{n_bins}, 8-bit (scale {}) vs 16-bit (scale {scale16}) over {pairs} pairs: \
             |Δλ| max {max_dl:.4} mean {:.4} nats, |ΔS_L| max {max_ds:.2e} mean {:.2e}, \
             same ML bin {same_bin}/{pairs}",
            table.scale,
            sum_dl / pairs as f64,
            sum_ds / pairs as f64
        );
    }
}

#[test]
fn the_score_pose_is_the_best_bins_centre() {
    let mut rng = Pcg64::seed_from_u64(51);
    for n_bins in [4u16, 16, 20, 128] {
        let table = random_table(n_bins, 500 + u64::from(n_bins));
        let binning = table.binning();
        for _ in 0..20 {
            let c = random_correspondences(&mut rng, n_bins, 10);
            let score = table.score(&c).expect("bins in range");
            let centre = binning.pose_bin_centre(PoseBin {
                theta_bin: score.theta_bin,
                phi_bin: score.phi_bin,
            });
            assert_eq!(score.pose.theta_rad.to_bits(), centre.theta_rad.to_bits());
            assert_eq!(score.pose.phi_rad.to_bits(), centre.phi_rad.to_bits());
        }
    }
}

/// Every kernel's levels against [`direct_levels`], and its score against
/// the portable kernel's, bit for bit.
fn check_every_kernel(table: &LutTable, c: &[BinnedCorrespondence], what: &str) -> LutScore {
    let want = direct_levels(table, c);
    let mut scores = Vec::new();
    for kernel in Kernel::all_available() {
        let mut scratch = LutScratch::default();
        let score = table
            .score_with(kernel, c, &mut scratch)
            .expect("bins in range");
        assert!(scratch.levels() == want, "{kernel:?} levels, {what}");
        scores.push((kernel, score));
    }
    let (_, first) = scores[0];
    for (kernel, score) in &scores[1..] {
        assert_eq!(
            (score.theta_bin, score.phi_bin),
            (first.theta_bin, first.phi_bin),
            "{kernel:?} bin, {what}"
        );
        assert_eq!(
            score.log_odds.to_bits(),
            first.log_odds.to_bits(),
            "{kernel:?}, {what}"
        );
        assert_eq!(score.similarity.to_bits(), first.similarity.to_bits());
    }
    first
}

#[test]
fn lut128_shifts_at_the_edges_match_the_formula_in_every_kernel() {
    // Rows that wrap within a block of four, both grid halves wrapping,
    // D = 0 (aligned), and the first and last slabs (the padding).
    let table = random_table(128, 77);
    let mut c = Vec::new();
    for z in [0, 127, 64] {
        for a_i in [0u16, 1, 2, 3, 4, 125, 126, 127] {
            for d in [0u16, 1, 63, 64, 65, 127] {
                c.push(BinnedCorrespondence {
                    a_i,
                    a_j: (a_i + d) % 128,
                    z,
                });
            }
        }
    }
    for count in [1, 2, 47, c.len()] {
        check_every_kernel(&table, &c[..count], &format!("{count} at the edges"));
    }
}

#[test]
fn lut128_planted_maxima_are_found_first_in_every_kernel() {
    // Each table has three trained cells in one slab: two tied for the
    // lowest cost, one just above. One correspondence on that slab makes
    // its shifted slab the grid: the maximum is at two poses (in Φ-blocks,
    // lanes and halves chosen at random), the runner-up at a third, every
    // other pose one level lower; the score must take the first maximum.
    let n = 128u16;
    let mut rng = Pcg64::seed_from_u64(78);
    for trial in 0..8 {
        let mut trainer = LutTrainer::new(&config(n)).expect("valid config");
        let origin = trainer.binning().pose_bin_centre(PoseBin {
            theta_bin: 0,
            phi_bin: 0,
        });
        let z = rng.random_range(0..n);
        let mut cells = Vec::new();
        for count in [40, 40, 30] {
            let (x, y) = (rng.random_range(0..n), rng.random_range(0..n));
            if cells.contains(&(x, y)) {
                continue;
            }
            cells.push((x, y));
            // At pose bin (0, 0): X = A_i, Y = A_j.
            let planted = BinnedCorrespondence { a_i: x, a_j: y, z };
            trainer
                .add_pair(&vec![planted; count], origin)
                .expect("bins in range");
        }
        let table = trainer.finish(TrainingSetHash([trial; 32]));
        let (a_i, a_j) = (rng.random_range(0..n), rng.random_range(0..n));
        let one = BinnedCorrespondence { a_i, a_j, z };
        // Once, and with the same correspondence three times and an
        // untrained slab's (which adds a constant).
        let other = BinnedCorrespondence {
            a_i: 5,
            a_j: 9,
            z: (z + 1) % n,
        };
        for c in [vec![one], vec![one, other, one, one]] {
            let score = check_every_kernel(&table, &c, &format!("trial {trial}"));
            let levels = direct_levels(&table, &c);
            let max = levels.iter().copied().max().expect("N² levels");
            let first = levels.iter().position(|&l| l == max).expect("holds it");
            let bin = usize::from(score.phi_bin) * usize::from(n) + usize::from(score.theta_bin);
            assert_eq!(bin, first, "trial {trial}: the first maximum");
            let ties = levels.iter().filter(|&&l| l == max).count();
            assert_eq!(ties, 2, "trial {trial}: two tied maxima");
            // Tied: λ = −ln(1 + Σ others / e^{max}) < 0.
            assert!(score.log_odds < 0.0, "trial {trial}: {}", score.log_odds);
        }
    }
}

/// (algorithm version, BLAKE3 of seeded tables and their scores). The
/// scores are hashed rounded to 1e-9, so that the kernels' last bits (which
/// agree anyway, `all_kernels_agree_bit_for_bit`) cannot matter. After a
/// deliberate change: bump `ALGORITHM_VERSION`, run this test, and store
/// the hash it prints.
const FINGERPRINT: (u32, &str) = (
    3,
    "b01fb3918d594701536b0fdfc2ffbcf1c418c6db0255938ed6090d04be9c9566",
);

#[test]
fn output_changes_come_with_an_algorithm_version_bump() {
    let mut hasher = blake3::Hasher::new();
    let mut text = String::new();
    for n_bins in [16u16, 32] {
        let table = random_table(n_bins, 11);
        hasher.update(&table.to_bytes());
        let mut rng = Pcg64::seed_from_u64(12);
        for count in [0usize, 3, 12, 60] {
            let score = table
                .score(&random_correspondences(&mut rng, n_bins, count))
                .expect("bins in range");
            let round = |v: f64| (v * 1e9).round();
            text.push_str(&format!(
                "{n_bins} {count} {} {} {} {} {} {}\n",
                score.theta_bin,
                score.phi_bin,
                round(score.similarity),
                round(score.log_odds),
                round(score.log_evidence),
                round(score.pose.theta_rad)
            ));
        }
    }
    hasher.update(text.as_bytes());
    let hash = hasher.finalize().to_hex().to_string();
    assert_eq!(
        (ALGORITHM_VERSION, hash.as_str()),
        FINGERPRINT,
        "the LUT's output or version changed: bump lut::ALGORITHM_VERSION if the output \
         changed, and store ({ALGORITHM_VERSION}, \"{hash}\") as FINGERPRINT\n{text}"
    );
}

/// Each vote kernel this CPU has is among those the tests run
/// ([`Kernel::all_available`]): one test per instruction set, ignored where
/// the CPU lacks it, failing where it has it but the kernel is not run.
macro_rules! kernel_is_tested {
    ($test:ident, $kernel:expr, $has:meta, $lacks:literal) => {
        #[test]
        #[cfg_attr(not($has), ignore = $lacks)]
        fn $test() {
            let tested = Kernel::all_available();
            assert!(
                tested.contains(&$kernel),
                "{:?} is not tested: {tested:?}",
                $kernel
            );
        }
    };
}
#[cfg(target_arch = "x86_64")]
kernel_is_tested!(
    the_avx2_kernel_is_tested,
    Kernel::Avx2,
    cpu_has = "avx2",
    "the CPU has no AVX2"
);
#[cfg(target_arch = "x86_64")]
kernel_is_tested!(
    the_avx512_kernel_is_tested,
    Kernel::Avx512,
    all(
        cpu_has = "avx512f",
        cpu_has = "avx512bw",
        cpu_has = "avx512dq"
    ),
    "the CPU has no AVX-512F/BW/DQ"
);
#[cfg(target_arch = "x86_64")]
kernel_is_tested!(
    the_avx512_vbmi_kernel_is_tested,
    Kernel::Avx512Vbmi,
    all(
        cpu_has = "avx512f",
        cpu_has = "avx512bw",
        cpu_has = "avx512dq",
        cpu_has = "avx512vbmi"
    ),
    "the CPU has no AVX-512 VBMI"
);

/// The cases of the terms' bit-for-bit tests: for every scale 2^s of
/// s = −16..=14 (so every digit count of `LevelExp`), the levels below a
/// shift of −3 by every difference up to past the flush to zero, then
/// large ones and values above the shift (the skipped maximum).
pub(crate) fn term_cases() -> impl Iterator<Item = (i32, crate::vote::LevelExp, i32, Vec<i32>)> {
    (-16..=14).map(|s| {
        let exp = crate::vote::LevelExp::new(f64::from(s).exp2());
        let shift = -3;
        let limit = (31i32 << s.max(0)) + 40;
        let values: Vec<i32> = (0..limit)
            .map(|d| shift - d)
            .chain([shift + 1, shift + 200, 0, -255 * 65_536, -(1 << 24)])
            .collect();
        (s, exp, shift, values)
    })
}

/// The AVX2 lookups of the summary's terms give `LevelExp::term`'s bits, at
/// every scale (so every digit count), for differences up to past the
/// flush to zero and beyond, and for lengths with and without a tail.
#[cfg(target_arch = "x86_64")]
#[test]
#[cfg_attr(not(cpu_has = "avx2"), ignore = "the CPU has no AVX2")]
fn avx2_terms_are_level_exp_terms_bit_for_bit() {
    use crate::vote::fill_terms_avx2;
    assert!(std::arch::is_x86_feature_detected!("avx2"));
    for (s, exp, shift, values) in term_cases() {
        for len in [values.len(), values.len() - 3] {
            let mut got = vec![0f32; len];
            // SAFETY: AVX2 was detected above.
            unsafe { fill_terms_avx2(exp, &values[..len], &mut got, shift) };
            for (&v, &got) in values.iter().zip(&got) {
                let want = exp.term(v, shift);
                assert_eq!(got.to_bits(), want.to_bits(), "scale 2^{s}, level {v}");
            }
        }
    }
}
