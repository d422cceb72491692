//! A recorded dataset's path through the tool, as a user takes it: a pose
//! table of one home with rooms (here made from the tiny synthetic homes'
//! images) is imported with `eval import poses`, then the experiment runs on
//! the folder with no other setting. The report must fit the data: every
//! pair evaluated, FAB-MAP on every image, room recognition, the warnings
//! about one home and about training on the evaluation images, a real-data
//! wording, and the LUT table files named and present.

use std::path::Path;

fn run(config: &Path, cache: &Path, reports: &Path) -> eval::pipeline::RunOutcome {
    eval::pipeline::run(config, cache, reports).expect("the run")
}

#[test]
fn an_imported_one_home_recording_gets_a_report_that_fits_it() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cache = tmp.path().join("cache");
    // The tiny homes, rendered by the ci configuration's dataset stage.
    let ci = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ci.toml");
    let loaded = eval::config::load(&ci).expect("ci config");
    let rendered = {
        let cache = eval::cache::Cache::open(&cache).expect("cache");
        let mut log = eval::stages::StageLog::default();
        eval::stages::dataset_stage::prepare(&loaded, &cache, &mut log)
            .expect("rendered")
            .dataset
    };

    // A recording of one home: its first evaluation run's images, with rooms,
    // copied into the user's folder with a pose table (psi in degrees).
    let recording = tmp.path().join("recording");
    std::fs::create_dir_all(recording.join("frames")).expect("mkdir");
    let first_run = rendered
        .runs
        .iter()
        .position(|r| r.role == dataset::RunRole::Evaluation)
        .expect("an evaluation run");
    let mut table = String::from("image,x,y,psi,room,t\n");
    for id in rendered.run_images(first_run) {
        let record = &rendered.images[id.index()];
        let name = format!("frames/{:03}.png", id.0);
        std::fs::copy(rendered.root.join(&record.path), recording.join(&name)).expect("copy");
        table.push_str(&format!(
            "{name},{},{},{},{},{}\n",
            record.pose.x_m,
            record.pose.y_m,
            record.pose.psi_rad.to_degrees(),
            record.room.as_deref().unwrap_or(""),
            record.t_s
        ));
    }
    std::fs::write(recording.join("poses.csv"), table).expect("table");
    // The camera file: the rendered dataset's [camera] table.
    let description: toml::Table =
        toml::from_str(&std::fs::read_to_string(rendered.root.join("dataset.toml")).expect("toml"))
            .expect("description");
    let mut camera = toml::Table::new();
    camera.insert("camera".into(), description["camera"].clone());
    std::fs::write(
        recording.join("camera.toml"),
        toml::to_string(&camera).expect("camera toml"),
    )
    .expect("camera file");

    let options = dataset::import::PoseTableOptions {
        name: "recording".into(),
        camera: dataset::import::camera_from_toml(&recording.join("camera.toml")).expect("camera"),
        run: "run1".into(),
        home: "flat".into(),
        degrees: true,
        training_runs: vec![],
    };
    let imported =
        dataset::import::pose_table(&recording.join("poses.csv"), &options).expect("import");
    let folder = imported.write(&recording).expect("the folder loads");
    let images = folder.run_images(0).len();
    assert!(images >= 10);

    let config = tmp.path().join("recording.toml");
    std::fs::write(
        &config,
        format!(
            "name = \"recording\"\n[dataset]\nsource = \"folder\"\npath = \"{}\"\n[fabmap.vocabulary]\nmethod = \"kmeans\"\nk = 40\n",
            recording.display()
        ),
    )
    .expect("config");
    let outcome = run(&config, &cache, &tmp.path().join("reports"));
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(outcome.report_dir.join("summary.json")).expect("summary"),
    )
    .expect("json");
    let protocol = &summary["dataset"]["protocol"];
    let pairs = (images * (images - 1) / 2) as u64;
    assert_eq!(protocol["all_evaluation_pairs"].as_u64(), Some(pairs));
    assert_eq!(protocol["pair_fraction"].as_f64(), Some(1.0));
    assert_eq!(protocol["fabmap_every"].as_u64(), Some(1));
    assert_eq!(
        protocol["files_in_both_roles"].as_u64(),
        Some(images as u64)
    );
    assert_eq!(summary["dataset"]["synthetic"].as_bool(), Some(false));
    assert_eq!(summary["fabmap"]["metrics"]["pairs"].as_u64(), Some(pairs));
    let rooms = summary["dataset"]["rooms"].as_array().expect("rooms");
    assert!(rooms.len() >= 2, "{rooms:?}");
    for table in summary["lut_tables"].as_array().expect("LUT tables") {
        let file = table["file"].as_str().expect("file");
        assert!(cache.join(file).is_file(), "{file} is in the cache");
    }

    let tables = std::fs::read_to_string(outcome.report_dir.join("tables.md")).expect("tables");
    for wanted in [
        "A recorded dataset",
        "**One home only**",
        "**Training shares",
        "## Room recognition within homes",
        "## Pose success by distance",
        "No ordering by onset",
    ] {
        assert!(tables.contains(wanted), "tables.md lacks {wanted:?}");
    }
    assert!(
        !tables.contains("synthetic ones"),
        "a recording is not called synthetic"
    );

    // An edited ground-truth pose of a training image retrains what learned
    // from it (the cache key covers the ground truth), and nothing else.
    let table = std::fs::read_to_string(recording.join("images.csv")).expect("table");
    let mut lines: Vec<String> = table.lines().map(str::to_string).collect();
    let row = lines
        .iter()
        .position(|l| l.contains(",run1-training,"))
        .expect("a training row");
    let mut fields: Vec<String> = lines[row].split(',').map(str::to_string).collect();
    let psi: f64 = fields[7].parse().expect("psi");
    fields[7] = (psi + 0.3).to_string();
    lines[row] = fields.join(",");
    std::fs::write(recording.join("images.csv"), lines.join("\n") + "\n").expect("edited");
    let again = run(&config, &cache, &tmp.path().join("reports"));
    let provenance = |name: &str| {
        again
            .stages
            .iter()
            .find(|(stage, _)| stage == name)
            .map(|(_, p)| *p)
            .unwrap_or_else(|| panic!("no stage {name}: {:?}", again.stages))
    };
    use eval::stages::Provenance;
    assert_eq!(provenance("LUT128 training"), Provenance::Computed);
    assert_eq!(provenance("features"), Provenance::FromCache);
    assert_eq!(provenance("matching (training)"), Provenance::FromCache);

    // The same recording with the learned parts trained on the synthetic
    // homes' training run ([training]): no image is both trained on and
    // evaluated, and the report no longer warns about it.
    let independent = tmp.path().join("independent.toml");
    std::fs::write(
        &independent,
        std::fs::read_to_string(&config).expect("config").replace(
            "name = \"recording\"",
            "name = \"independent\"\n[training]\nsource = \"synthetic\"\npreset = \"tiny\"",
        ),
    )
    .expect("config");
    let outcome = run(&independent, &cache, &tmp.path().join("reports"));
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(outcome.report_dir.join("summary.json")).expect("summary"),
    )
    .expect("json");
    assert_eq!(
        summary["dataset"]["protocol"]["files_in_both_roles"].as_u64(),
        Some(0)
    );
    let training_runs: Vec<&serde_json::Value> = summary["dataset"]["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .filter(|r| r["role"] == "training")
        .collect();
    assert_eq!(training_runs.len(), 1);
    let synthetic_training = rendered
        .runs
        .iter()
        .position(|r| r.role == dataset::RunRole::Training)
        .expect("a synthetic training run");
    let n = rendered.run_images(synthetic_training).len() as u64;
    assert_eq!(training_runs[0]["images"].as_u64(), Some(n));
    assert_eq!(
        summary["dataset"]["training_pairs"].as_u64(),
        Some(n * (n - 1) / 2)
    );
    let tables = std::fs::read_to_string(outcome.report_dir.join("tables.md")).expect("tables");
    assert!(
        !tables.contains("**Training shares"),
        "no shared-training warning"
    );
    assert!(
        tables.contains("**One home only**"),
        "still one evaluated home"
    );
}
