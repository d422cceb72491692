//! The extractor's output on a fixture (the graf image), hashed and stored
//! beside the extractor version it belongs to: an output change without a
//! bump of `features::EXTRACTOR_VERSION` fails here, so a cache of old
//! features cannot be served as new ones.
//!
//! The detector gives the same bits on its portable and AVX2 paths (integer
//! box sums, no fused multiply-add), so the hash is the same on every x86-64
//! machine.

use features::{EXTRACTOR_VERSION, SurfConfig};

/// (extractor version, BLAKE3 of the features of graf1.png with the default
/// configuration, not wrapped and wrapped). After a deliberate change: bump
/// the version, run this test, and store the hash it prints.
const FINGERPRINT: (u32, &str) = (
    2,
    "cd3eecef97b7bb7f41d8acb46828dcf03140a0fe14f38a7af77e54a6b9624c23",
);

#[test]
fn output_changes_come_with_an_extractor_version_bump() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/graf/graf1.png");
    let image = image::open(path).expect("the graf fixture").to_luma8();
    let mut hasher = blake3::Hasher::new();
    for wrap in [false, true] {
        let found = features::extract(&image, &SurfConfig::default(), wrap).expect("extracts");
        assert!(found.len() > 100, "{} features", found.len());
        hasher.update(&found.to_bytes());
    }
    let hash = hasher.finalize().to_hex().to_string();
    assert_eq!(
        (EXTRACTOR_VERSION, hash.as_str()),
        FINGERPRINT,
        "the extractor's output or version changed: bump features::EXTRACTOR_VERSION if the \
         output changed, and store ({EXTRACTOR_VERSION}, \"{hash}\") as FINGERPRINT"
    );
}
