//! The `fabmap` and `pose` commands as a user runs them.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    // At run time (cargo sets it for the tests it runs), so that a test
    // binary reused from a build folder shared by several checkouts reads
    // this checkout's files.
    Path::new(&std::env::var_os("CARGO_MANIFEST_DIR").expect("run by cargo"))
        .join("../fabmap/tests/fixtures/fabmap")
        .join(name)
}

fn matrix(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .expect("matrix file")
        .lines()
        .map(|l| {
            l.split_whitespace()
                .map(|v| v.parse().expect("number"))
                .collect()
        })
        .collect()
}

#[test]
fn fabmap_command_reproduces_openfabmap() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (out, tree) = (dir.path().join("matrix.txt"), dir.path().join("tree.csv"));
    let status = Command::new(env!("CARGO_BIN_EXE_eval"))
        .args(["fabmap", "--train-bow"])
        .arg(fixture("train_bow.txt"))
        .arg("--test-bow")
        .arg(fixture("test_bow.txt"))
        .arg("--out")
        .arg(&out)
        .arg("--tree-out")
        .arg(&tree)
        .status()
        .expect("runs");
    assert!(status.success());
    let (ours, reference) = (matrix(&out), matrix(&fixture("fabmap2_all_full.txt")));
    assert_eq!(ours.len(), reference.len());
    for (a, b) in ours.iter().zip(&reference) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-9, "{x} vs {y}");
        }
    }
    let tree_text = std::fs::read_to_string(&tree).expect("tree");
    assert_eq!(
        tree_text,
        std::fs::read_to_string(fixture("chow_liu_tree.csv")).expect("fixture")
    );
}

#[test]
fn malformed_bag_of_words_names_the_file_and_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.txt");
    std::fs::write(&bad, "# V=300 images=2\n1 2\n5 3\n").expect("write");
    let output = Command::new(env!("CARGO_BIN_EXE_eval"))
        .args(["fabmap", "--train-bow"])
        .arg(&bad)
        .arg("--test-bow")
        .arg(fixture("test_bow.txt"))
        .arg("--out")
        .arg(dir.path().join("m.txt"))
        .output()
        .expect("runs");
    assert!(!output.status.success());
    let message = String::from_utf8_lossy(&output.stderr);
    assert!(
        message.contains("bad.txt") && message.contains("line 3"),
        "{message}"
    );
    assert!(!dir.path().join("m.txt").exists(), "no output on error");
}

/// Landmarks around two cameras: i at the origin facing +x, j one metre
/// ahead (phi = 0) turned by `theta`; bearings computed by hand from the
/// geometry. Returns the CSV text and the bearing pairs.
fn hand_made_scene(theta: f64) -> (String, Vec<dataset::BearingPair>) {
    let mut csv = String::from("pair,ai,ei,aj,ej\n");
    let mut pairs = Vec::new();
    for k in 0..24 {
        let angle = k as f64 * 0.7 + 0.1;
        let (x, y, z) = (
            3.0 * angle.cos() + 0.5,
            2.5 * angle.sin(),
            0.4 * ((k % 5) as f64 - 2.0),
        );
        let (ai, ei) = (y.atan2(x), z.atan2(x.hypot(y)));
        // In j's frame: translate by (1, 0), rotate by -theta.
        let (dx, dy) = (x - 1.0, y);
        let (xj, yj) = (
            theta.cos() * dx + theta.sin() * dy,
            -theta.sin() * dx + theta.cos() * dy,
        );
        let (aj, ej) = (yj.atan2(xj), z.atan2(xj.hypot(yj)));
        csv.push_str(&format!("p1,{ai},{ei},{aj},{ej}\n"));
        pairs.push(dataset::BearingPair {
            in_i: dataset::Bearing::from_angles(ai, ei),
            in_j: dataset::Bearing::from_angles(aj, ej),
        });
    }
    (csv, pairs)
}

#[test]
fn pose_command_recovers_a_hand_made_pose() {
    // The estimate must come back to the geometric truth.
    let theta: f64 = 0.3;
    let (csv, _) = hand_made_scene(theta);
    let dir = tempfile::tempdir().expect("tempdir");
    let (input, out) = (dir.path().join("in.csv"), dir.path().join("out.csv"));
    std::fs::write(&input, csv).expect("write");
    let status = Command::new(env!("CARGO_BIN_EXE_eval"))
        .args(["pose", "--input"])
        .arg(&input)
        .arg("--output")
        .arg(&out)
        .status()
        .expect("runs");
    assert!(status.success());
    let text = std::fs::read_to_string(&out).expect("output");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("pair,theta,phi,inliers,n,similarity"));
    let fields: Vec<&str> = lines.next().expect("one row").split(',').collect();
    let (theta_est, phi_est): (f64, f64) = (
        fields[1].parse().expect("theta"),
        fields[2].parse().expect("phi"),
    );
    assert!((theta_est - theta).abs() < 1e-6, "theta {theta_est}");
    assert!(phi_est.abs() < 1e-6, "phi {phi_est}");
    assert_eq!((fields[3], fields[4]), ("24", "24"));
}

#[test]
fn pose_command_adds_the_lut_columns() {
    // A LUT16 trained on the scene's own correspondences at the true pose
    // must put its best bin at that pose (θ = 0.3 lies in the bin centred at
    // 0.5 · 2π/16 ≈ 0.196).
    let theta: f64 = 0.3;
    let (csv, pairs) = hand_made_scene(theta);
    let config = lut::LutConfig::lut16();
    let mut trainer = lut::LutTrainer::new(&config).expect("valid");
    let binning = trainer.binning();
    let binned: Vec<_> = pairs
        .iter()
        .map(|p| binning.bin_pair(p).expect("finite"))
        .collect();
    for _ in 0..20 {
        trainer
            .add_pair(&binned, dataset::RelativePose::new(theta, 0.0))
            .expect("in range");
    }
    let table = trainer.finish(lut::TrainingSetHash([1; 32]));
    let dir = tempfile::tempdir().expect("tempdir");
    let (input, table_path, out) = (
        dir.path().join("in.csv"),
        dir.path().join("t.lut"),
        dir.path().join("out.csv"),
    );
    std::fs::write(&input, csv).expect("write");
    std::fs::write(&table_path, table.to_bytes()).expect("write");
    let status = Command::new(env!("CARGO_BIN_EXE_eval"))
        .args(["pose", "--input"])
        .arg(&input)
        .arg("--lut")
        .arg(&table_path)
        .arg("--output")
        .arg(&out)
        .status()
        .expect("runs");
    assert!(status.success());
    let text = std::fs::read_to_string(&out).expect("output");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("pair,theta,phi,inliers,n,similarity,lut_theta,lut_phi,lut_similarity,lut_logodds")
    );
    let fields: Vec<&str> = lines.next().expect("one row").split(',').collect();
    let lut_theta: f64 = fields[6].parse().expect("lut_theta");
    let width = std::f64::consts::TAU / 16.0;
    assert!(
        (lut_theta - 0.5 * width).abs() < 1e-12,
        "lut_theta {lut_theta}"
    );
    let similarity: f64 = fields[8].parse().expect("similarity");
    assert!((1.0 / 256.0..=1.0).contains(&similarity));
}
