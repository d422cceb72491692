//! The generator's output on a tiny fixture, hashed and stored beside the
//! generator version it belongs to: an output change without a bump of
//! `homesim::GENERATOR_VERSION` fails here (and so cannot silently reuse a
//! cache of old images).
//!
//! The rendering is scalar floating-point code without FMA contraction, so
//! the bytes are the same on every x86-64 machine (and are checked across
//! thread counts in `scenario.rs`).

use homesim::{GENERATOR_VERSION, HomesimConfig, Scenario};

/// (generator version, blake3 of the fixture's output). After a deliberate
/// change: bump the version, run this test, and store the hash it prints.
const FINGERPRINT: (u32, &str) = (
    4,
    "3632a27d587d37a317f335ec588fdc3cc31643230d7867178cb4e78c64ef0f4b",
);

#[test]
fn output_changes_come_with_a_generator_version_bump() {
    let mut config = HomesimConfig::tiny();
    for run in &mut config.runs {
        run.images = Some(3);
    }
    let scenario = Scenario::generate(&config).expect("the tiny config generates");
    let mut hasher = blake3::Hasher::new();
    for (r, run) in scenario.runs().iter().enumerate() {
        for (k, shot) in run.images.iter().enumerate() {
            let p = shot.recorded_pose;
            for v in [shot.t_s, p.x_m, p.y_m, p.psi_rad] {
                hasher.update(&v.to_le_bytes());
            }
            hasher.update(shot.room.as_deref().unwrap_or("").as_bytes());
            hasher.update(scenario.render(r, k).as_raw());
        }
    }
    let hash = hasher.finalize().to_hex().to_string();
    assert_eq!(
        (GENERATOR_VERSION, hash.as_str()),
        FINGERPRINT,
        "the generator's output or version changed: bump homesim::GENERATOR_VERSION if the \
         output changed, and store ({GENERATOR_VERSION}, \"{hash}\") as FINGERPRINT"
    );
}
