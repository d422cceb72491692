//! What depends on the data is checked before the expensive stages: a
//! dataset without a training run fails before its features are extracted,
//! a vocabulary larger than the training descriptors before matching, an
//! unwritable reports folder before anything.

use std::path::Path;

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).expect("write");
}

#[test]
fn a_dataset_without_training_fails_before_the_features() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let data = tmp.path().join("data");
    std::fs::create_dir_all(&data).expect("mkdir");
    write(
        &data.join("dataset.toml"),
        "name = \"d\"\n[camera]\nmodel = \"equirectangular\"\nwidth = 64\nheight = 16\n\
         elevation_top_deg = 40.0\nelevation_bottom_deg = -40.0\nazimuth_centre_column_deg = 0.0\n\
         azimuth_direction = \"decreasing\"\n[[runs]]\nname = \"a1\"\nhome = \"a\"\nrole = \"evaluation\"\n",
    );
    write(
        &data.join("images.csv"),
        "image,run,home,t,x,y,psi\n0.png,a1,a,0,0,0,0\n1.png,a1,a,1,1,0,0\n",
    );
    for name in ["0.png", "1.png"] {
        image::GrayImage::from_pixel(64, 16, image::Luma([90]))
            .save(data.join(name))
            .expect("png");
    }
    let config = tmp.path().join("run.toml");
    write(
        &config,
        "name = \"d\"\n[dataset]\nsource = \"folder\"\npath = \"data\"\n",
    );
    let cache = tmp.path().join("cache");
    let error =
        eval::pipeline::run(&config, &cache, &tmp.path().join("reports")).expect_err("refused");
    assert!(format!("{error:#}").contains("training run"), "{error:#}");
    assert!(
        !cache.join("features").exists(),
        "no features were extracted"
    );
}

#[test]
fn an_unwritable_reports_folder_fails_first() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let not_a_folder = tmp.path().join("reports");
    write(&not_a_folder, "a file");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ci.toml");
    let cache = tmp.path().join("cache");
    let error = eval::pipeline::run(&config, &cache, &not_a_folder).expect_err("refused");
    assert!(format!("{error:#}").contains("reports folder"), "{error:#}");
    assert!(!cache.join("datasets").exists(), "nothing was rendered");
}

#[test]
fn a_vocabulary_larger_than_the_training_descriptors_fails_before_matching() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ci = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ci.toml"),
    )
    .expect("ci.toml");
    let config = tmp.path().join("run.toml");
    write(&config, &ci.replace("k = 40", "k = 20000"));
    let cache = tmp.path().join("cache");
    let error =
        eval::pipeline::run(&config, &cache, &tmp.path().join("reports")).expect_err("refused");
    assert!(
        format!("{error:#}").contains("fabmap.vocabulary.k"),
        "{error:#}"
    );
    assert!(!cache.join("matches").exists(), "nothing was matched");
}
