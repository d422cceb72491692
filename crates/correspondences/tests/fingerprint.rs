//! The matcher's output on seeded descriptors, hashed and stored beside the
//! matcher version it belongs to (an output change without a bump of
//! `correspondences::MATCHER_VERSION` fails here), and the store key's
//! coverage of the matcher's configuration.
//!
//! Matches and their distances are exact (an f64 sum rounded to f32,
//! whichever first pass ran), so the hash is the same on every machine.

use correspondences::{
    DescriptorSet, FirstPass, MATCHER_VERSION, MatchConfig, StoreKey, match_descriptors,
};
use dataset::{ImageId, PairId};
use rand::{RngExt, SeedableRng};

/// (matcher version, BLAKE3 of the matches). After a deliberate change:
/// bump the version, run this test, and store the hash it prints.
const FINGERPRINT: (u32, &str) = (
    1,
    "6a390a3231b8a2d55e52b07c3698e3267433eb3f6a7b8e4b1d8bdc37f7aef814",
);

/// `rows` unit descriptors of dimension 32; the first `shared` are noisy
/// copies of `base`'s first rows (when given).
fn descriptors(rng: &mut rand_pcg::Pcg64, rows: usize, base: Option<(&[f32], usize)>) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * 32);
    for r in 0..rows {
        let mut row: Vec<f32> = match base {
            Some((base, shared)) if r < shared => base[r * 32..(r + 1) * 32]
                .iter()
                .map(|v| v + rng.random_range(-0.02..0.02))
                .collect(),
            _ => (0..32).map(|_| rng.random_range(-1.0..1.0)).collect(),
        };
        let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        row.iter_mut().for_each(|v| *v /= norm);
        out.extend(row);
    }
    out
}

#[test]
fn output_changes_come_with_a_matcher_version_bump() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(20_101);
    let a = descriptors(&mut rng, 300, None);
    let b = descriptors(&mut rng, 280, Some((&a, 120)));
    let signs_a: Vec<bool> = (0..300).map(|k| k % 3 != 0).collect();
    let signs_b: Vec<bool> = (0..280).map(|k| k % 3 != 0).collect();
    let mut hasher = blake3::Hasher::new();
    for (gating, first_pass) in [
        (false, FirstPass::default()),
        (true, FirstPass::default()),
        (true, FirstPass::F32),
    ] {
        let config = MatchConfig {
            laplacian_gating: gating,
            first_pass,
            ..MatchConfig::default()
        };
        let set_a = DescriptorSet::new(&a, 32, gating.then_some(signs_a.as_slice())).expect("a");
        let set_b = DescriptorSet::new(&b, 32, gating.then_some(signs_b.as_slice())).expect("b");
        let matches = match_descriptors(&set_a, &set_b, &config).expect("matches");
        assert!(matches.len() > 60, "{} matches", matches.len());
        for m in &matches {
            hasher.update(&m.i.to_le_bytes());
            hasher.update(&m.j.to_le_bytes());
            hasher.update(&m.distance.to_bits().to_le_bytes());
        }
    }
    let hash = hasher.finalize().to_hex().to_string();
    assert_eq!(
        (MATCHER_VERSION, hash.as_str()),
        FINGERPRINT,
        "the matcher's output or version changed: bump correspondences::MATCHER_VERSION if the \
         output changed, and store ({MATCHER_VERSION}, \"{hash}\") as FINGERPRINT"
    );
}

/// Every field of the configuration that changes the matches changes the
/// store key; the first pass, which only changes the speed, does not.
#[test]
fn the_store_key_covers_every_field_that_changes_the_matches() {
    let pairs = [PairId::new(ImageId(0), ImageId(1)).expect("distinct")];
    let base = MatchConfig::default();
    let key = |config: MatchConfig| StoreKey::new([1; 32], config, &pairs).digest();
    let changed = [
        MatchConfig {
            ratio: base.ratio * 0.9,
            ..base
        },
        MatchConfig {
            mutual_check: !base.mutual_check,
            ..base
        },
        MatchConfig {
            laplacian_gating: !base.laplacian_gating,
            ..base
        },
    ];
    for config in changed {
        assert_ne!(key(config), key(base), "{config:?}");
    }
    assert_eq!(
        key(MatchConfig {
            first_pass: FirstPass::F32,
            ..base
        }),
        key(base)
    );
    assert_ne!(
        StoreKey::new([2; 32], base, &pairs).digest(),
        key(base),
        "the features"
    );
    let other_pairs = [PairId::new(ImageId(0), ImageId(2)).expect("distinct")];
    assert_ne!(
        StoreKey::new([1; 32], base, &other_pairs).digest(),
        key(base),
        "the pairs"
    );
}
