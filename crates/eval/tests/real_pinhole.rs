//! The pinhole model on real images, which the project cannot ship (KITTI
//! is CC BY-NC-SA): a car's forward camera on a nearly straight road. The
//! whole chain (the pinhole bearings, SURF, matching, the planar RANSAC)
//! runs on frames 10 apart (about 12 m). The true calibration must fit the
//! pairs' epipolar geometry better than a wrong one (a focal length 25 %
//! off, no tilt), its poses must follow KITTI's ground truth, and mirrored
//! images must put the translation on the wrong side (the handedness). Run with the files in place:
//!
//! ```sh
//! KITTI_SAMPLE_DIR=/path/to/sample cargo test --release -p eval --test real_pinhole -- --ignored
//! ```
//!
//! The folder holds `calib.txt` (the first line: the left camera's 3 × 4
//! projection matrix, with or without the `P0:` label), `poses.txt` (one 3 ×
//! 4 camera-to-world matrix per frame, row by row) and `image_l/000000.png`,
//! `000010.png`, `000020.png`, `000030.png` (e.g. KITTI odometry sequence
//! 06, as github.com/Gongsta/vSLAM-py ships it in `KITTI_sequence_1/`).

use std::path::PathBuf;

use dataset::{BearingPair, CameraModel, ImageId, PairId, Pinhole, wrap_angle};

fn sample_dir() -> PathBuf {
    PathBuf::from(
        std::env::var_os("KITTI_SAMPLE_DIR")
            .expect("set KITTI_SAMPLE_DIR to a folder with calib.txt, poses.txt and image_l/"),
    )
}

fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace()
        .filter(|t| !t.ends_with(':'))
        .map(|t| t.parse().expect("a number"))
        .collect()
}

/// KITTI's camera frame has x right, y down, z forward. The planar pose of
/// frame j in frame i, in the robot frame (x forward = z, y left = −x):
/// θ = atan2(−r13, r33) of `R_iᵀ R_j`, φ = atan2(−t_x, t_z) of `R_iᵀ (t_j − t_i)`.
fn planar_truth(pose_i: &[f64], pose_j: &[f64]) -> (f64, f64) {
    let r = |p: &[f64], row: usize, col: usize| p[row * 4 + col];
    let rel = |col: usize, row: usize| -> f64 {
        (0..3).map(|k| r(pose_i, k, row) * r(pose_j, k, col)).sum()
    };
    let (r13, r33) = (rel(2, 0), rel(2, 2));
    let d: Vec<f64> = (0..3).map(|k| r(pose_j, k, 3) - r(pose_i, k, 3)).collect();
    let t: Vec<f64> = (0..3)
        .map(|row| (0..3).map(|k| r(pose_i, k, row) * d[k]).sum())
        .collect();
    ((-r13).atan2(r33), (-t[0]).atan2(t[2]))
}

/// For each consecutive pair of `images`: RANSAC's inliers and pose.
fn poses_of(
    images: &[image::GrayImage],
    camera: &CameraModel,
) -> Vec<(usize, usize, dataset::RelativePose)> {
    let found: Vec<features::Features> = images
        .iter()
        .map(|i| features::extract(i, &features::SurfConfig::default(), false).expect("features"))
        .collect();
    let ransac = pose::RansacConfig {
        threshold_rad: 2.0 * camera.pixel_angle_rad(),
        ..pose::RansacConfig::default()
    };
    (0..found.len() - 1)
        .map(|a| {
            let (fa, fb) = (&found[a], &found[a + 1]);
            let set_a = correspondences::DescriptorSet::new(fa.descriptors(), fa.dim(), None)
                .expect("descriptors");
            let set_b = correspondences::DescriptorSet::new(fb.descriptors(), fb.dim(), None)
                .expect("descriptors");
            let matches = correspondences::match_descriptors(
                &set_a,
                &set_b,
                &correspondences::MatchConfig::default(),
            )
            .expect("matches");
            let (ba, bb) = (fa.bearings(camera), fb.bearings(camera));
            let pairs: Vec<BearingPair> = matches
                .iter()
                .map(|m| BearingPair {
                    in_i: ba[m.i as usize],
                    in_j: bb[m.j as usize],
                })
                .collect();
            let id = PairId::new(ImageId(a as u32), ImageId(a as u32 + 1)).expect("distinct");
            let estimate = pose::estimate_planar_pose(&pairs, &ransac, &mut pose::pair_rng(1, id));
            let pose = estimate.fit.expect("a pose").pose;
            (pairs.len(), estimate.inliers, pose)
        })
        .collect()
}

#[test]
#[ignore = "needs KITTI sample images: set KITTI_SAMPLE_DIR and run with --ignored"]
fn the_true_calibration_fits_real_pairs_best_and_follows_the_ground_truth() {
    let dir = sample_dir();
    let calib = std::fs::read_to_string(dir.join("calib.txt")).expect("calib.txt");
    let p = numbers(calib.lines().next().expect("a P0 line"));
    let poses: Vec<Vec<f64>> = std::fs::read_to_string(dir.join("poses.txt"))
        .expect("poses.txt")
        .lines()
        .map(numbers)
        .collect();
    let frames = [0usize, 10, 20, 30];
    let images: Vec<image::GrayImage> = frames
        .iter()
        .map(|k| {
            image::open(dir.join(format!("image_l/{k:06}.png")))
                .expect("a frame")
                .to_luma8()
        })
        .collect();
    let (width, height) = images[0].dimensions();
    // The car moves in a plane tilted to the camera's: the camera looks down
    // by the elevation of its own motion in its frame (about 1.3°), which
    // the planar model must know (`pitch_deg` in dataset.toml).
    let last = &poses[frames[frames.len() - 1]];
    let pitch = -(-last[7]).atan2(last[11]);
    let pinhole = |fx: f64, fy: f64, pitch: f64| {
        CameraModel::Pinhole(
            Pinhole::new(width, height, fx, fy, p[2], p[6], 0.0, 0.0, 0.0)
                .and_then(|c| c.with_pitch(pitch))
                .expect("intrinsics"),
        )
    };
    let inliers = |results: &[(usize, usize, dataset::RelativePose)]| -> usize {
        results.iter().map(|r| r.1).sum()
    };
    let truth = poses_of(&images, &pinhole(p[0], p[5], pitch));
    let mirrored_images: Vec<image::GrayImage> = images
        .iter()
        .map(image::imageops::flip_horizontal)
        .collect();
    let mirrored = poses_of(&mirrored_images, &pinhole(p[0], p[5], pitch));
    let longer = poses_of(&images, &pinhole(1.25 * p[0], 1.25 * p[5], pitch));
    let level = poses_of(&images, &pinhole(p[0], p[5], 0.0));
    eprintln!(
        "pitch {:.2}°; inliers: calibration {}, mirrored {}, focal ×1.25 {}, level {}",
        pitch.to_degrees(),
        inliers(&truth),
        inliers(&mirrored),
        inliers(&longer),
        inliers(&level)
    );
    // A wrong focal length or a level camera fits fewer matches. Mirrored
    // images fit as well (a mirrored scene is rigid too), but their poses
    // turn the wrong way: the translation's side flips.
    for wrong in [&longer, &level] {
        assert!(
            inliers(&truth) > inliers(wrong),
            "the true calibration fits best"
        );
    }
    let side_error = |results: &[(usize, usize, dataset::RelativePose)]| -> f64 {
        results
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let (_, phi) = planar_truth(&poses[frames[k]], &poses[frames[k + 1]]);
                wrap_angle(r.2.phi_rad - phi).abs()
            })
            .sum()
    };
    eprintln!(
        "summed φ error: images {:.4}, mirrored {:.4}",
        side_error(&truth),
        side_error(&mirrored)
    );
    assert!(
        side_error(&truth) < side_error(&mirrored),
        "the handedness is right"
    );
    for (k, (n, found, pose)) in truth.iter().enumerate() {
        let (theta, phi) = planar_truth(&poses[frames[k]], &poses[frames[k + 1]]);
        eprintln!(
            "frames {}–{}: {found} of {n} matches fit; θ {:.4} (truth {theta:.4}), φ {:.4} (truth {phi:.4})",
            frames[k],
            frames[k + 1],
            pose.theta_rad,
            pose.phi_rad
        );
        assert!(found * 2 >= *n, "most matches fit one planar pose");
        // Forward motion with a narrow camera trades rotation for sideways
        // translation, so the two are checked to about 1°.
        assert!(wrap_angle(pose.theta_rad - theta).abs() < 0.02, "θ");
        assert!(wrap_angle(pose.phi_rad - phi).abs() < 0.02, "φ");
    }
}

#[test]
fn the_planar_truth_of_kitti_poses_by_hand() {
    // Frame j 2 m ahead and 0.1 m to the right of frame i, turned left by
    // 0.05 rad about the down axis: θ = +0.05 (counter-clockwise from
    // above), φ = atan2(−0.1, 2).
    let identity = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let (s, c) = 0.05f64.sin_cos();
    // j's z axis (third column) turns towards −x: to the left.
    let turned = [c, 0.0, -s, 0.1, 0.0, 1.0, 0.0, 0.0, s, 0.0, c, 2.0];
    let (theta, phi) = planar_truth(&identity, &turned);
    assert!((theta - 0.05).abs() < 1e-12, "{theta}");
    assert!((phi - (-0.1f64).atan2(2.0)).abs() < 1e-12, "{phi}");
}
