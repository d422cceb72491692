//! The estimator's output on seeded synthetic pairs, hashed and stored
//! beside the estimator version it belongs to: an output change without a
//! bump of `pose::ESTIMATOR_VERSION` fails here, so cached RANSAC scores
//! cannot be served for a changed estimator.
//!
//! The poses are hashed rounded to 1e-6 rad (with the inlier and trial
//! counts), so that the linear algebra's last bits, which may differ
//! between SIMD paths, do not count.

use dataset::{ImageId, PairId};
use pose::synthetic::{SceneConfig, planar_pair};
use pose::{ESTIMATOR_VERSION, RansacConfig, estimate_planar_pose, pair_rng};
use rand::SeedableRng;

/// (estimator version, BLAKE3 of the rounded output). After a deliberate
/// change: bump the version, run this test, and store the hash it prints.
const FINGERPRINT: (u32, &str) = (
    1,
    "c2bc478c303a1aa99924e180217ea2decbdc47185c86740a470776624ac1cf29",
);

#[test]
fn output_changes_come_with_an_estimator_version_bump() {
    let mut scenes = rand_pcg::Pcg64::seed_from_u64(20_090_415);
    let scene = SceneConfig {
        n: 60,
        outlier_fraction: 0.4,
        noise_rad: 0.002,
        ..SceneConfig::default()
    };
    let mut text = String::new();
    for k in 0..24u32 {
        let pair = planar_pair(&scene, &mut scenes).expect("a scene");
        let id = PairId::new(ImageId(k), ImageId(k + 100)).expect("distinct");
        let estimate = estimate_planar_pose(
            &pair.correspondences,
            &RansacConfig::default(),
            &mut pair_rng(7, id),
        );
        let pose = estimate.fit.map(|fit| fit.pose);
        text.push_str(&format!(
            "{k} {} {} {:?}\n",
            estimate.inliers,
            estimate.trials,
            pose.map(|p| ((p.theta_rad * 1e6).round(), (p.phi_rad * 1e6).round()))
        ));
    }
    let hash = blake3::hash(text.as_bytes()).to_hex().to_string();
    assert_eq!(
        (ESTIMATOR_VERSION, hash.as_str()),
        FINGERPRINT,
        "the estimator's output or version changed: bump pose::ESTIMATOR_VERSION if the output \
         changed, and store ({ESTIMATOR_VERSION}, \"{hash}\") as FINGERPRINT\n{text}"
    );
}
