//! End to end on `configs/ci.toml`: the whole pipeline runs, a second run
//! comes entirely from the cache with a byte-identical `summary.json`, a
//! fresh run on one thread gives the same bytes, an interrupted matching
//! stage resumes to the same result, and the onsets and top-K cross-home
//! links stay within the committed baseline's tolerances
//! (`configs/ci-baseline.json`; see README.md, "Regression baseline").

use std::path::{Path, PathBuf};

use serde_json::Value;

fn workspace_root() -> PathBuf {
    // At run time (cargo sets it for the tests it runs), so that a test
    // binary reused from a build folder shared by several checkouts reads
    // this checkout's files.
    Path::new(&std::env::var_os("CARGO_MANIFEST_DIR").expect("run by cargo")).join("../..")
}

fn run_in_pool(threads: usize, cache: &Path, reports: &Path) -> eval::pipeline::RunOutcome {
    run_config_in_pool(
        threads,
        &workspace_root().join("configs/ci.toml"),
        cache,
        reports,
    )
}

fn run_config_in_pool(
    threads: usize,
    config: &Path,
    cache: &Path,
    reports: &Path,
) -> eval::pipeline::RunOutcome {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| eval::pipeline::run(config, cache, reports))
        .unwrap_or_else(|e| panic!("{} runs: {e:#}", config.display()))
}

fn summary(outcome: &eval::pipeline::RunOutcome) -> String {
    std::fs::read_to_string(outcome.report_dir.join("summary.json")).expect("summary.json")
}

/// Asserts two summaries are byte-identical, showing the first differing line.
fn assert_same(found: &str, reference: &str, what: &str) {
    if found != reference {
        let line = found
            .lines()
            .zip(reference.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(0);
        panic!(
            "{what}: summary.json differs at line {}: {:?} vs {:?}",
            line + 1,
            found.lines().nth(line),
            reference.lines().nth(line)
        );
    }
}

/// The numbers the regression baseline guards, per measure.
fn guarded(summary: &Value) -> Vec<(String, u64, u64, u64, u64)> {
    let mut out = Vec::new();
    let measures = summary["measures"]
        .as_array()
        .expect("measures")
        .iter()
        .chain(summary["fabmap"].as_object().map(|_| &summary["fabmap"]));
    for m in measures {
        let onset = &m["metrics"]["home"]["onset"];
        let confusion = &m["metrics"]["confusion"];
        let homes = confusion["homes"].as_u64().expect("homes") as usize;
        let counts: Vec<u64> = confusion["counts"]
            .as_array()
            .expect("counts")
            .iter()
            .map(|c| c.as_u64().expect("count"))
            .collect();
        let cross: u64 = (0..homes)
            .flat_map(|a| ((a + 1)..homes).map(move |b| (a, b)))
            .map(|(a, b)| counts[a * homes + b])
            .sum();
        out.push((
            m["label"].as_str().expect("label").to_string(),
            onset["onset"].as_u64().expect("onset"),
            onset["lower"].as_u64().expect("lower"),
            onset["upper"].as_u64().expect("upper"),
            cross,
        ));
    }
    out
}

#[test]
fn ci_config_end_to_end() {
    let cache = tempfile::tempdir().expect("tempdir");
    let reports = tempfile::tempdir().expect("tempdir");
    let first = run_in_pool(2, cache.path(), &reports.path().join("first"));
    assert!(!first.all_from_cache, "an empty cache computes");
    let reference = summary(&first);
    for file in [
        "summary.json",
        "timings.json",
        "tables.md",
        "pairs.parquet",
        "index.html",
        "roc_home.png",
        "roc_home.svg",
        "contact_sheet.png",
    ] {
        assert!(first.report_dir.join(file).is_file(), "{file} is written");
    }
    check_realism(&serde_json::from_str(&reference).expect("summary parses"));
    check_links(&first.report_dir);
    check_rooms_and_poses(&serde_json::from_str(&reference).expect("summary parses"));

    // A second run recomputes nothing and reproduces summary.json byte for byte.
    let second = run_in_pool(2, cache.path(), &reports.path().join("second"));
    assert!(second.all_from_cache, "second run: {:?}", second.stages);
    assert_same(&summary(&second), &reference, "second run");

    // Damage the evaluation matches (as a run killed mid-stage would leave
    // them: chunks missing) and flip a byte in another: the run recomputes
    // just those and ends with the same summary.
    let matches = cache.path().join("matches");
    let mut chunks: Vec<PathBuf> = walk(&matches)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    chunks.sort();
    assert!(
        chunks.len() >= 2,
        "the ci run has several chunks: {chunks:?}"
    );
    std::fs::remove_file(&chunks[0]).expect("remove a chunk");
    let mut bytes = std::fs::read(&chunks[1]).expect("read a chunk");
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&chunks[1], &bytes).expect("damage a chunk");
    let resumed = run_in_pool(2, cache.path(), &reports.path().join("resumed"));
    assert!(!resumed.all_from_cache);
    assert_same(&summary(&resumed), &reference, "resumed run");

    // Damage the rendered dataset: the image table cut at a line break and
    // one flipped bit in an image. The run re-renders that image, rewrites
    // the table and ends with the same summary.
    let rendered_dir = walk(&cache.path().join("datasets"))
        .into_iter()
        .find(|p| p.ends_with("images.csv"))
        .expect("a rendered image table")
        .parent()
        .expect("its folder")
        .to_path_buf();
    let table = std::fs::read_to_string(rendered_dir.join("images.csv")).expect("table");
    let cut: String = table.lines().take(10).map(|l| format!("{l}\n")).collect();
    std::fs::write(rendered_dir.join("images.csv"), cut).expect("cut the table");
    let png = walk(&rendered_dir)
        .into_iter()
        .find(|p| p.extension().is_some_and(|e| e == "png"))
        .expect("a rendered image");
    let mut bytes = std::fs::read(&png).expect("read an image");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x01;
    std::fs::write(&png, &bytes).expect("damage an image");
    let repaired = run_in_pool(2, cache.path(), &reports.path().join("repaired"));
    let dataset_stage = repaired
        .stages
        .iter()
        .find(|(name, _)| name == "dataset")
        .map(|(_, p)| *p);
    assert!(
        matches!(
            dataset_stage,
            Some(eval::stages::Provenance::Partly { computed: 1, .. })
        ),
        "one image is rendered again: {dataset_stage:?}"
    );
    assert_same(&summary(&repaired), &reference, "repaired dataset");

    // One thread, empty cache: the same bytes.
    let single_cache = tempfile::tempdir().expect("tempdir");
    let single = run_in_pool(1, single_cache.path(), &reports.path().join("single"));
    assert_eq!(
        summary(&single),
        reference,
        "results do not depend on the thread count"
    );

    check_baseline(&serde_json::from_str(&reference).expect("summary parses"));

    // The rendered folder read back as a "real" dataset gives the same
    // numbers: nothing downstream knows where the images came from.
    let rendered = walk(&cache.path().join("datasets"))
        .into_iter()
        .find(|p| p.ends_with("dataset.toml"))
        .expect("a rendered dataset")
        .parent()
        .expect("its folder")
        .to_path_buf();
    let ci = std::fs::read_to_string(workspace_root().join("configs/ci.toml")).expect("ci.toml");
    let folder_config = ci.replace(
        "source = \"synthetic\"\npreset = \"tiny\"",
        &format!(
            "source = \"folder\"\npath = {:?}",
            rendered.display().to_string()
        ),
    );
    assert_ne!(
        folder_config, ci,
        "ci.toml names its synthetic source as expected"
    );
    let config_path = reports.path().join("folder.toml");
    std::fs::write(&config_path, folder_config).expect("write config");
    let folder_cache = tempfile::tempdir().expect("tempdir");
    let folder = run_config_in_pool(
        2,
        &config_path,
        folder_cache.path(),
        &reports.path().join("folder"),
    );
    let as_folder: Value = serde_json::from_str(&summary(&folder)).expect("parses");
    let as_synthetic: Value = serde_json::from_str(&reference).expect("parses");
    assert_eq!(as_folder["measures"], as_synthetic["measures"]);
    assert_eq!(as_folder["fabmap"], as_synthetic["fabmap"]);

    // A changed evaluation image re-matches its own pairs only: the
    // training pairs' store is keyed by the training images' features.
    let table = std::fs::read_to_string(rendered.join("images.csv")).expect("table");
    let evaluation_image = table
        .lines()
        .nth(1)
        .and_then(|row| row.split(',').next())
        .expect("a first evaluation image");
    let other = table
        .lines()
        .nth(2)
        .and_then(|row| row.split(',').next())
        .expect("a second one");
    std::fs::copy(rendered.join(other), rendered.join(evaluation_image)).expect("replace an image");
    let changed = run_config_in_pool(
        2,
        &config_path,
        folder_cache.path(),
        &reports.path().join("folder"),
    );
    let provenance = |name: &str| {
        changed
            .stages
            .iter()
            .find(|(stage, _)| stage == name)
            .map(|(_, p)| *p)
    };
    assert_eq!(
        provenance("matching (training)"),
        Some(eval::stages::Provenance::FromCache)
    );
    assert_ne!(
        provenance("matching (evaluation)"),
        Some(eval::stages::Provenance::FromCache)
    );
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).expect("read dir") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}

/// The realism section agrees with the rest of the summary: its per-home
/// feature means with the per-run ones (one evaluation run per home in the
/// ci set), and its pair counts add up to the evaluated pairs.
fn check_realism(summary: &Value) {
    let realism = &summary["realism"];
    for home in realism["features_per_image"].as_array().expect("homes") {
        let run = summary["dataset"]["runs"]
            .as_array()
            .expect("runs")
            .iter()
            .find(|r| r["home"] == home["home"] && r["role"] == "evaluation")
            .expect("an evaluation run per home");
        let (a, b) = (
            home["mean"].as_f64().expect("mean"),
            run["mean_features"].as_f64().expect("mean"),
        );
        assert!((a - b).abs() < 1e-9, "{}: {a} vs {b}", home["home"]);
        assert_eq!(home["images"], run["images"]);
    }
    let same_home: u64 = realism["by_distance"]
        .as_array()
        .expect("bins")
        .iter()
        .map(|b| b["pairs"].as_u64().expect("pairs"))
        .sum();
    let cross = realism["cross_home"]["pairs"].as_u64().expect("pairs");
    assert_eq!(
        same_home + cross,
        summary["dataset"]["evaluation_pairs"]
            .as_u64()
            .expect("pairs")
    );
    assert_eq!(
        same_home,
        summary["measures"][0]["metrics"]["positives"]
            .as_u64()
            .expect("positives")
    );
    // The unrelated control ran (synthetic homes) on mosaics with features.
    assert!(realism["unrelated"]["pairs"].as_u64().expect("pairs") > 0);
    assert!(realism["unrelated_mean_features"].as_f64().expect("mean") > 10.0);
}

/// Compares the onsets and cross-home counts with the committed baseline.
/// The tolerance of an onset is the half-width of the baseline's own 95 %
/// bootstrap interval (at least 1): a change inside the statistic's own
/// uncertainty passes, a real regression does not. Cross-home links in the
/// top K may grow by at most 2 + 20 % of the baseline.
///
/// `UPDATE_BASELINE=1 cargo test --release -p eval --test end_to_end`
/// rewrites the baseline from this run (commit it with a reason).
fn check_baseline(summary: &Value) {
    let path = workspace_root().join("configs/ci-baseline.json");
    let current = guarded(summary);
    if std::env::var_os("UPDATE_BASELINE").is_some() {
        let rows: Vec<Value> = current
            .iter()
            .map(|(label, onset, lower, upper, cross)| {
                serde_json::json!({"label": label, "onset": onset, "lower": lower, "upper": upper, "cross_home_top_k": cross})
            })
            .collect();
        let text = serde_json::to_string_pretty(&serde_json::json!({ "measures": rows }))
            .expect("json")
            + "\n";
        std::fs::write(&path, text).expect("write the baseline");
        return;
    }
    let text =
        std::fs::read_to_string(&path).expect("configs/ci-baseline.json exists (see README)");
    let baseline: Value = serde_json::from_str(&text).expect("baseline parses");
    let mut failures = Vec::new();
    for row in baseline["measures"].as_array().expect("measures") {
        let label = row["label"].as_str().expect("label");
        let Some((_, onset, ..)) = current.iter().find(|c| c.0 == label) else {
            failures.push(format!("{label}: missing from this run"));
            continue;
        };
        let (b_onset, lower, upper) = (
            row["onset"].as_u64().expect("onset"),
            row["lower"].as_u64().expect("lower"),
            row["upper"].as_u64().expect("upper"),
        );
        let tolerance = ((upper - lower) / 2).max(1);
        if onset + tolerance < b_onset {
            failures.push(format!(
                "{label}: onset {onset} fell below the baseline {b_onset} − {tolerance}"
            ));
        }
        let cross = current
            .iter()
            .find(|c| c.0 == label)
            .map(|c| c.4)
            .expect("found above");
        let b_cross = row["cross_home_top_k"].as_u64().expect("cross");
        if cross > b_cross + 2 + b_cross / 5 {
            failures.push(format!(
                "{label}: {cross} cross-home links in the top K, baseline {b_cross}"
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "regression against configs/ci-baseline.json:\n{}",
        failures.join("\n")
    );
}

#[test]
fn a_seed_sweep_runs_every_home_set_and_summarises_them() {
    let temp = tempfile::tempdir().expect("tempdir");
    let dir = temp.path();
    let config = dir.join("sweep.toml");
    let ci = std::fs::read_to_string(workspace_root().join("configs/ci.toml")).expect("ci.toml");
    let text = ci.replace("name = \"ci\"", "name = \"ci-seeds\"")
        + "\n[sweep]\ngenerator_seeds = [7, 8]\n";
    std::fs::write(&config, text).expect("write the sweep config");
    let loaded = eval::config::load(&config).expect("the sweep config loads");
    // A sweep config is refused by the single-run entry point, with a hint.
    let refused = eval::pipeline::run(&config, &dir.join("cache"), &dir.join("reports"));
    assert!(format!("{:#}", refused.expect_err("refused")).contains("seed sweep"));
    let out = eval::sweep::run(&loaded, &dir.join("cache"), &dir.join("reports")).expect("runs");
    let sweep: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("seeds.json")).expect("seeds.json"))
            .expect("parses");
    assert_eq!(sweep["generator_seeds"], serde_json::json!([7, 8]));
    // Each seed's own report agrees with what the sweep recorded of it, and
    // the two seeds rendered different homes.
    let mut datasets = Vec::new();
    for (k, seed) in [7, 8].iter().enumerate() {
        let summary: Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("ci-seeds-{seed}/summary.json")))
                .expect("the seed's summary"),
        )
        .expect("parses");
        datasets.push(summary["dataset"]["name"].clone());
        for (label, onset, ..) in guarded(&summary) {
            let m = sweep["measures"]
                .as_array()
                .expect("measures")
                .iter()
                .find(|m| m["label"] == label.as_str())
                .expect("every measure is in the sweep");
            assert_eq!(m["onsets"][k].as_u64(), Some(onset), "{label}, seed {seed}");
        }
    }
    assert_ne!(datasets[0], datasets[1]);
    assert!(
        std::fs::read_to_string(out.join("seeds.md"))
            .expect("seeds.md")
            .contains("| seed | ours |")
    );
}

/// Every page of the report links only to files that exist, and every
/// measure has its page of mistakes with pictures.
fn check_links(report: &Path) {
    let pages: Vec<PathBuf> = std::fs::read_dir(report)
        .expect("report folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "html"))
        .collect();
    let why = pages
        .iter()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("why_"))
        })
        .count();
    assert!(why >= 10, "a page of mistakes per measure: {pages:?}");
    let mut links = 0;
    for page in &pages {
        let text = std::fs::read_to_string(page).expect("page");
        for attribute in ["src=\"", "href=\""] {
            for piece in text.split(attribute).skip(1) {
                let target = piece.split('"').next().expect("closing quote");
                if target.starts_with("http") || target.starts_with('#') {
                    continue;
                }
                assert!(
                    report.join(target).is_file(),
                    "{} links to a missing {target}",
                    page.display()
                );
                links += 1;
            }
        }
    }
    let index = std::fs::read_to_string(report.join("index.html")).expect("index");
    assert!(
        index.contains("<table>"),
        "tables.md is rendered as HTML tables"
    );
    assert!(!index.contains("<pre>"), "no preformatted Markdown");
    assert!(links > 50, "{links} links checked");
}

/// The synthetic homes have rooms: every measure is evaluated on room
/// recognition too, and every pose measure has its pose table by distance.
fn check_rooms_and_poses(summary: &serde_json::Value) {
    let rooms = summary["dataset"]["rooms"]
        .as_array()
        .expect("rooms listed");
    assert!(rooms.len() > 3, "{rooms:?}");
    for m in summary["measures"].as_array().expect("measures") {
        let label = m["label"].as_str().expect("label");
        let room = &m["rooms"];
        assert!(room["pairs"].as_u64().expect("room pairs") > 0, "{label}");
        assert!(
            room["pairs"].as_u64() <= m["metrics"]["positives"].as_u64(),
            "{label}: room pairs are same-home pairs"
        );
        if m["pairs_without_pose"].is_u64() {
            let bins = m["pose_by_distance"].as_array().expect("pose table");
            let pairs: u64 = bins
                .iter()
                .map(|b| b["pairs"].as_u64().expect("count"))
                .sum();
            assert_eq!(
                Some(pairs),
                m["metrics"]["positives"].as_u64(),
                "{label}: every same-home pair is in a bin"
            );
        }
    }
    let ransac = summary["measures"]
        .as_array()
        .expect("measures")
        .iter()
        .find(|m| m["label"] == "RANSAC")
        .expect("RANSAC");
    assert!(
        ransac["pose_by_distance"][0]["correct_over_seeds"].is_array(),
        "a small dataset estimates RANSAC's poses with several seeds"
    );
    assert_eq!(
        summary["dataset"]["protocol"]["pair_fraction"].as_f64(),
        Some(1.0)
    );
}
