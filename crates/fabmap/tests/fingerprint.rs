//! The vocabulary's output on seeded descriptors (which word each
//! descriptor is assigned to, for k-means and the modified sequential
//! clustering), hashed and stored beside `fabmap::ALGORITHM_VERSION`: an
//! output change without a bump fails here. Word ids, not centres, are
//! hashed, so the kernels' last bits cannot matter. (The inference is pinned
//! by openFABMAP's own outputs in `fixtures.rs`.)

use fabmap::{ALGORITHM_VERSION, VocabularyConfig, train_vocabulary};

/// (version, BLAKE3 of the word ids). After a deliberate change: bump the
/// version, run this test, and store the hash it prints.
const FINGERPRINT: (u32, &str) = (
    1,
    "f18da0f8958c361cab2f0744ea3ed49a9067d851cef30b2d1226bff38ec91834",
);

/// 600 descriptors of dimension 16 around 12 centres, from a fixed
/// splitmix64 stream.
fn descriptors() -> Vec<f32> {
    let mut state = 0x5eed_u64;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f32 / (1u64 << 53) as f32
    };
    let centres: Vec<f32> = (0..12 * 16).map(|_| next()).collect();
    (0..600)
        .flat_map(|k| {
            let centre = &centres[(k % 12) * 16..(k % 12 + 1) * 16];
            centre.iter().map(|c| c + 0.05 * next()).collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn output_changes_come_with_an_algorithm_version_bump() {
    let data = descriptors();
    let mut hasher = blake3::Hasher::new();
    for config in [
        VocabularyConfig::KMeans {
            k: 12,
            max_iterations: 50,
            tolerance: 1e-4,
        },
        VocabularyConfig::ModifiedSequential {
            cluster_radius: 0.3,
        },
    ] {
        let vocabulary = train_vocabulary(&data, 16, &config, 7).expect("a vocabulary");
        hasher.update(&(vocabulary.len() as u64).to_le_bytes());
        for image in data.chunks(16 * 50) {
            let words = vocabulary.quantise(image).expect("quantised");
            for word in words.words() {
                hasher.update(&word.0.to_le_bytes());
            }
        }
    }
    let hash = hasher.finalize().to_hex().to_string();
    assert_eq!(
        (ALGORITHM_VERSION, hash.as_str()),
        FINGERPRINT,
        "the vocabulary's output or version changed: bump fabmap::ALGORITHM_VERSION if the \
         output changed, and store ({ALGORITHM_VERSION}, \"{hash}\") as FINGERPRINT"
    );
}
