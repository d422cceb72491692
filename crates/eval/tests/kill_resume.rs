//! A run killed (SIGKILL) at seeded moments, in whatever stage it is then,
//! and started again on the same cache ends with the same `summary.json`
//! bytes as a run that was never interrupted: writes are atomic, damaged
//! or partial entries are recomputed, the report folder is swapped in
//! whole.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use rand::{RngExt, SeedableRng};

fn eval_command(cache: &Path, reports: &Path) -> Command {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ci.toml");
    let mut command = Command::new(env!("CARGO_BIN_EXE_eval"));
    command
        .arg(&config)
        .arg("--cache-dir")
        .arg(cache)
        .arg("--reports-dir")
        .arg(reports)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    command
}

fn run_to_the_end(cache: &Path, reports: &Path) -> Vec<u8> {
    let status = eval_command(cache, reports).status().expect("eval runs");
    assert!(status.success(), "the ci run succeeds");
    std::fs::read(reports.join("ci/summary.json")).expect("summary.json")
}

#[test]
fn a_run_killed_at_random_moments_resumes_to_the_same_summary() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let reference = run_to_the_end(&tmp.path().join("cache-a"), &tmp.path().join("reports-a"));

    // Kill a run on another cache at seeded moments spread over the stages
    // (the ci run takes a few seconds: rendering, features, matching,
    // training, scoring, FAB-MAP, the report).
    let cache = tmp.path().join("cache-b");
    let reports = tmp.path().join("reports-b");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0x6b69_6c6c);
    let mut delays: Vec<u64> = (0..6).map(|_| rng.random_range(100..4000)).collect();
    delays.sort_unstable();
    for delay_ms in delays {
        let mut child = eval_command(&cache, &reports).spawn().expect("eval starts");
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        let _ = child.wait();
    }
    let resumed = run_to_the_end(&cache, &reports);
    assert!(
        resumed == reference,
        "a resumed run's summary.json differs from an uninterrupted run's"
    );
}
