//! The fast matcher against the naive reference, and hand-made semantics cases.

use correspondences::{
    CorrespondenceError, DescriptorSet, Match, MatchConfig, match_descriptors,
    match_descriptors_naive,
};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn uniform(rng: &mut Pcg64) -> f32 {
    (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32
}

fn random_rows(rng: &mut Pcg64, rows: usize, dim: usize, unit: bool) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * dim);
    for _ in 0..rows {
        let mut row: Vec<f32> = (0..dim).map(|_| uniform(rng) * 2.0 - 1.0).collect();
        if unit {
            let n = row.iter().map(|x| x * x).sum::<f32>().sqrt();
            row.iter_mut().for_each(|x| *x /= n);
        }
        out.extend(row);
    }
    out
}

/// `b` shares noisy copies (each component moved by at most 0.025) of some
/// rows of `a`, in shuffled order, and has random distractors. Also returns
/// the `(i, j)` of the rows of `a` copied exactly once.
fn related_sets_with_truth(
    seed: u64,
    ra: usize,
    rb: usize,
    dim: usize,
    unit: bool,
) -> (Vec<f32>, Vec<f32>, Vec<(u32, u32)>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let a = random_rows(&mut rng, ra, dim, unit);
    let mut b = random_rows(&mut rng, rb, dim, unit);
    let mut copies: Vec<Vec<u32>> = vec![Vec::new(); ra];
    if ra > 0 {
        for j in (0..rb).filter(|j| j % 2 == 0) {
            let i = (rng.next_u32() as usize) % ra;
            copies[i].push(j as u32);
            for k in 0..dim {
                b[j * dim + k] = a[i * dim + k] + 0.05 * (uniform(&mut rng) - 0.5);
            }
        }
    }
    let once = copies
        .iter()
        .enumerate()
        .filter(|(_, c)| c.len() == 1)
        .map(|(i, c)| (i as u32, c[0]))
        .collect();
    (a, b, once)
}

fn related_sets(seed: u64, ra: usize, rb: usize, dim: usize, unit: bool) -> (Vec<f32>, Vec<f32>) {
    let (a, b, _) = related_sets_with_truth(seed, ra, rb, dim, unit);
    (a, b)
}

fn assert_same(fast: &[Match], naive: &[Match], what: &str) {
    let pf: Vec<(u32, u32)> = fast.iter().map(|m| (m.i, m.j)).collect();
    let pn: Vec<(u32, u32)> = naive.iter().map(|m| (m.i, m.j)).collect();
    assert_eq!(pf, pn, "{what}: matched pairs differ");
    for (f, n) in fast.iter().zip(naive) {
        assert!(
            (f.distance - n.distance).abs() <= 1e-5,
            "{what}: {f:?} vs {n:?}"
        );
    }
}

fn direct_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

fn configs() -> [MatchConfig; 3] {
    [
        MatchConfig::default(),
        MatchConfig {
            mutual_check: false,
            ..MatchConfig::default()
        },
        MatchConfig {
            ratio: 1.0,
            ..MatchConfig::default()
        },
    ]
}

#[test]
fn fast_equals_naive_on_random_descriptors() {
    let sizes = [
        (0, 0),
        (0, 5),
        (5, 0),
        (1, 1),
        (1, 2),
        (2, 1),
        (2, 7),
        (7, 2),
        (7, 7),
        (17, 33),
        (500, 500),
    ];
    let mut total_matches = 0;
    for dim in [32, 64, 128, 1, 7] {
        for (k, &(ra, rb)) in sizes.iter().enumerate() {
            for unit in [false, true] {
                let (a, b, once) = related_sets_with_truth(1000 + k as u64, ra, rb, dim, unit);
                let sa = DescriptorSet::new(&a, dim, None).expect("valid set");
                let sb = DescriptorSet::new(&b, dim, None).expect("valid set");
                for config in configs() {
                    let fast = match_descriptors(&sa, &sb, &config).expect("valid");
                    let naive = match_descriptors_naive(&sa, &sb, &config).expect("valid");
                    let what = format!("dim {dim}, {ra}×{rb}, unit {unit}, {config:?}");
                    assert_same(&fast, &naive, &what);
                    for m in &fast {
                        let d = direct_distance(
                            &a[m.i as usize * dim..(m.i as usize + 1) * dim],
                            &b[m.j as usize * dim..(m.j as usize + 1) * dim],
                        );
                        assert!((m.distance - d).abs() <= 1e-5, "{what}: {m:?} vs {d}");
                    }
                    if dim >= 32 && rb >= 2 {
                        // A row copied once lies within 0.025·√dim of its
                        // copy, far closer than any random row (≈ 0.8·√dim, or
                        // ≈ 1.4 when unit): it must be matched to it.
                        let got: Vec<(u32, u32)> = fast.iter().map(|m| (m.i, m.j)).collect();
                        for t in &once {
                            assert!(got.contains(t), "{what}: true match {t:?} missing");
                        }
                    }
                    total_matches += fast.len();
                }
            }
        }
    }
    assert!(total_matches > 0);
}

#[test]
fn fast_equals_naive_with_exact_and_near_ties() {
    // b holds every row of a twice (exact ties: no row passes the ratio
    // test) and a shifted by one float step (near ties below the kernel's
    // rounding error); a also holds duplicate rows (column ties).
    let dim = 32;
    let mut rng = Pcg64::seed_from_u64(77);
    let mut a = random_rows(&mut rng, 40, dim, true);
    a.extend_from_within(0..10 * dim);
    let mut b = a.clone();
    b.extend(a.iter().map(|x| x.next_up()));
    b.extend_from_within(0..20 * dim);
    let sa = DescriptorSet::new(&a, dim, None).expect("valid");
    let sb = DescriptorSet::new(&b, dim, None).expect("valid");
    for config in configs() {
        let fast = match_descriptors(&sa, &sb, &config).expect("valid");
        let naive = match_descriptors_naive(&sa, &sb, &config).expect("valid");
        assert_same(&fast, &naive, &format!("{config:?}"));
    }
    // Rows exactly duplicated in b (its first 20 rows appear twice) tie.
    let exact = match_descriptors(&sa, &sb, &MatchConfig::default()).expect("valid");
    assert!(exact.iter().all(|m| m.i >= 20 && m.i < 40), "{exact:?}");
}

#[test]
fn fast_equals_naive_with_gating() {
    let dim = 32;
    let (a, b) = related_sets(5, 300, 280, dim, true);
    let mut rng = Pcg64::seed_from_u64(6);
    let la: Vec<bool> = (0..300).map(|_| rng.next_u32() % 2 == 0).collect();
    let lb: Vec<bool> = (0..280).map(|_| rng.next_u32() % 2 == 0).collect();
    let sa = DescriptorSet::new(&a, dim, Some(&la)).expect("valid");
    let sb = DescriptorSet::new(&b, dim, Some(&lb)).expect("valid");
    let config = MatchConfig {
        laplacian_gating: true,
        ..MatchConfig::default()
    };
    let fast = match_descriptors(&sa, &sb, &config).expect("valid");
    let naive = match_descriptors_naive(&sa, &sb, &config).expect("valid");
    assert_same(&fast, &naive, "gated");
    assert!(!fast.is_empty());
    assert!(fast.iter().all(|m| la[m.i as usize] == lb[m.j as usize]));
    assert!(fast.windows(2).all(|w| w[0].i < w[1].i), "sorted by i");
}

/// Runs both matchers on 1-d descriptors and checks they agree.
fn both(a: &[f32], b: &[f32], config: &MatchConfig) -> Vec<(u32, u32)> {
    let sa = DescriptorSet::new(a, 1, None).expect("valid");
    let sb = DescriptorSet::new(b, 1, None).expect("valid");
    let fast = match_descriptors(&sa, &sb, config).expect("valid");
    let naive = match_descriptors_naive(&sa, &sb, config).expect("valid");
    assert_same(&fast, &naive, "hand case");
    fast.iter().map(|m| (m.i, m.j)).collect()
}

fn ratio(r: f32) -> MatchConfig {
    MatchConfig {
        ratio: r,
        ..MatchConfig::default()
    }
}

#[test]
fn ratio_test_is_strict_on_distances() {
    // d1 = 1, d2 = 2: passes at 0.8 and 0.51; at exactly 0.5, 1 < 0.5·2 fails.
    assert_eq!(both(&[0.0], &[1.0, 2.0], &ratio(0.8)), [(0, 0)]);
    assert_eq!(both(&[0.0], &[1.0, 2.0], &ratio(0.51)), [(0, 0)]);
    assert!(both(&[0.0], &[1.0, 2.0], &ratio(0.5)).is_empty());
    // On distances, not squares: d1 = 3, d2 = 4 gives 0.75 (squares: 0.5625).
    assert_eq!(both(&[0.0], &[3.0, 4.0], &ratio(0.76)), [(0, 0)]);
    assert!(both(&[0.0], &[3.0, 4.0], &ratio(0.74)).is_empty());
    let m = match_descriptors(
        &DescriptorSet::new(&[0.0], 1, None).expect("valid"),
        &DescriptorSet::new(&[3.0, 4.0], 1, None).expect("valid"),
        &ratio(0.8),
    )
    .expect("valid");
    assert_eq!(m[0].distance, 3.0);
}

#[test]
fn ties_and_too_few_candidates_fail_the_ratio_test() {
    // Two candidates at equal distance: d1 = d2, never < ratio·d2.
    assert!(both(&[0.0], &[-1.0, 1.0], &ratio(1.0)).is_empty());
    assert!(both(&[0.0], &[1.0, 1.0, 5.0], &ratio(0.8)).is_empty());
    // One candidate only: rejected.
    assert!(both(&[0.0], &[1.0], &ratio(1.0)).is_empty());
    assert!(both(&[0.0, 3.0, 7.0], &[1.0], &MatchConfig::default()).is_empty());
    // Empty sets.
    assert!(both(&[], &[1.0, 2.0], &MatchConfig::default()).is_empty());
    assert!(both(&[1.0, 2.0], &[], &MatchConfig::default()).is_empty());
    assert!(both(&[], &[], &MatchConfig::default()).is_empty());
}

#[test]
fn mutual_check_drops_a_row_that_is_not_its_match_s_nearest() {
    // a0 = 0 → b0 = 4 (d 4, next 6: ratio 0.67); a1 = 5.5 → b1 = 6 (0.5 vs 1.5).
    // b0's nearest row is a1 (1.5 < 4), so the mutual check drops a0 → b0.
    let (a, b) = ([0.0, 5.5], [4.0, 6.0, 20.0]);
    assert_eq!(both(&a, &b, &MatchConfig::default()), [(1, 1)]);
    let no_mutual = MatchConfig {
        mutual_check: false,
        ..MatchConfig::default()
    };
    assert_eq!(both(&a, &b, &no_mutual), [(0, 0), (1, 1)]);
}

#[test]
fn results_are_one_to_one_and_column_ties_go_to_the_lowest_row() {
    let no_mutual = MatchConfig {
        mutual_check: false,
        ..MatchConfig::default()
    };
    // Both rows pick b0 = 2; a1 = 1 is closer (1 < 2).
    assert_eq!(both(&[0.0, 1.0], &[2.0, 10.0], &no_mutual), [(1, 0)]);
    assert_eq!(
        both(&[0.0, 1.0], &[2.0, 10.0], &MatchConfig::default()),
        [(1, 0)]
    );
    // a0 = 1 and a1 = 3 are both at distance 1 from b0 = 2: the lowest row wins.
    assert_eq!(both(&[1.0, 3.0], &[2.0, 10.0], &no_mutual), [(0, 0)]);
    assert_eq!(
        both(&[1.0, 3.0], &[2.0, 10.0], &MatchConfig::default()),
        [(0, 0)]
    );
    // Duplicate rows of a: the first copy wins the column.
    assert_eq!(
        both(&[1.0, 1.0], &[1.5, 9.0], &MatchConfig::default()),
        [(0, 0)]
    );
}

#[test]
fn laplacian_gating_compares_only_equal_signs() {
    let a = [0.0f32];
    let b = [0.1f32, 1.0, 3.0];
    let gated = MatchConfig {
        laplacian_gating: true,
        ..MatchConfig::default()
    };
    let run = |la: &[bool], lb: &[bool], config: &MatchConfig| -> Vec<(u32, u32)> {
        let sa = DescriptorSet::new(&a, 1, Some(la)).expect("valid");
        let sb = DescriptorSet::new(&b, 1, Some(lb)).expect("valid");
        let fast = match_descriptors(&sa, &sb, config).expect("valid");
        let naive = match_descriptors_naive(&sa, &sb, config).expect("valid");
        assert_same(&fast, &naive, "gating");
        fast.iter().map(|m| (m.i, m.j)).collect()
    };
    // Ungated: b0 at 0.1 against b1 at 1. Gated (b0 has the other sign): b1
    // at 1 against b2 at 3.
    assert_eq!(
        run(&[true], &[false, true, true], &MatchConfig::default()),
        [(0, 0)]
    );
    assert_eq!(run(&[true], &[false, true, true], &gated), [(0, 1)]);
    // Only one candidate of the same sign: rejected.
    assert!(run(&[true], &[false, false, true], &gated).is_empty());
}

#[test]
fn invalid_inputs_are_errors() {
    assert!(matches!(
        DescriptorSet::new(&[1.0, 2.0, 3.0], 2, None),
        Err(CorrespondenceError::RaggedDescriptors { len: 3, dim: 2 })
    ));
    assert!(matches!(
        DescriptorSet::new(&[1.0, f32::NAN], 1, None),
        Err(CorrespondenceError::NonFiniteDescriptor { row: 1, col: 0 })
    ));
    assert!(matches!(
        DescriptorSet::new(&[], 0, None),
        Err(CorrespondenceError::ZeroDimension)
    ));
    assert!(matches!(
        DescriptorSet::new(&[1.0, 2.0], 1, Some(&[true])),
        Err(CorrespondenceError::LaplacianLength { len: 1, rows: 2 })
    ));
    let a = DescriptorSet::new(&[1.0, 2.0], 2, None).expect("valid");
    let b = DescriptorSet::new(&[1.0, 2.0], 1, None).expect("valid");
    assert!(matches!(
        match_descriptors(&a, &b, &MatchConfig::default()),
        Err(CorrespondenceError::DimensionMismatch {
            first: 2,
            second: 1
        })
    ));
    let gated = MatchConfig {
        laplacian_gating: true,
        ..MatchConfig::default()
    };
    assert!(matches!(
        match_descriptors(&a, &a, &gated),
        Err(CorrespondenceError::MissingLaplacian)
    ));
    for bad in [0.0, -0.5, 1.01, f32::NAN] {
        let err = ratio(bad).validate().expect_err("out of range");
        assert!(err.to_string().contains("ratio"), "{err}");
    }
}

#[test]
fn config_round_trips_and_rejects_unknown_fields() {
    let c: MatchConfig = serde_json::from_str(r#"{"ratio": 0.7}"#).expect("partial config");
    assert_eq!(c, ratio(0.7));
    assert!(serde_json::from_str::<MatchConfig>(r#"{"ratoi": 0.7}"#).is_err());
    // A config that names no first pass takes the default one (the two
    // defaults are one choice), and names parse in snake case.
    let c: MatchConfig = serde_json::from_str("{}").expect("empty config");
    assert_eq!(c.first_pass, correspondences::FirstPass::default());
    assert_eq!(c.first_pass, correspondences::FirstPass::Bf16);
    let c: MatchConfig = serde_json::from_str(r#"{"first_pass": "int16"}"#).expect("a named pass");
    assert_eq!(c.first_pass, correspondences::FirstPass::Int16);
}
