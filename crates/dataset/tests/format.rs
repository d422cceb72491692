//! The dataset folder format: a round trip and every bad input of
//! README.md, "The dataset format", each checked for the specific error.

use std::fs;
use std::path::Path;

use dataset::{Dataset, DatasetError, ImageId};

const GOOD_TOML: &str = r#"
name = "tiny"

[camera]
model = "equirectangular"
width = 8
height = 4
elevation_top_deg = 40.0
elevation_bottom_deg = -40.0
azimuth_centre_column_deg = 0.0
azimuth_direction = "decreasing"

[[runs]]
name = "a1"
home = "a"
role = "evaluation"

[[runs]]
name = "b1"
home = "b"
role = "training"
"#;

const GOOD_TABLE: &str = "image,run,home,room,t,x,y,psi
img/0.png,a1,a,kitchen,0.0,1.0,2.0,0.5
img/1.png,a1,a,,0.5,1.1,2.0,0.5
img/2.png,b1,b,hall,0.0,0.0,0.0,-3.0
";

fn write_folder(dir: &Path, toml: &str, table: &str, images: &[&str]) {
    fs::create_dir_all(dir.join("img")).expect("mkdir");
    fs::write(dir.join("dataset.toml"), toml).expect("write toml");
    fs::write(dir.join("images.csv"), table).expect("write table");
    for name in images {
        image::GrayImage::from_pixel(8, 4, image::Luma([7]))
            .save(dir.join(name))
            .expect("write png");
    }
}

/// A folder with `toml`, `table` and the three images the good table names.
fn folder_with(toml: &str, table: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tempdir");
    write_folder(
        dir.path(),
        toml,
        table,
        &["img/0.png", "img/1.png", "img/2.png"],
    );
    dir
}

/// The good dataset's folder.
fn good_folder() -> tempfile::TempDir {
    folder_with(GOOD_TOML, GOOD_TABLE)
}

fn load_with(toml: &str, table: &str) -> Result<Dataset, DatasetError> {
    Dataset::load(folder_with(toml, table).path())
}

fn table_error(result: Result<Dataset, DatasetError>) -> (u64, String, String) {
    match result {
        Err(DatasetError::Table {
            line,
            field,
            message,
            ..
        }) => (line, field, message),
        other => panic!("expected a table error, got {other:?}"),
    }
}

#[test]
fn good_dataset_loads_and_round_trips() {
    let dir = good_folder();
    let ds = Dataset::load(dir.path()).expect("valid dataset");
    assert_eq!(ds.images.len(), 3);
    assert_eq!(ds.home_of(ImageId(2)), "b");
    assert_eq!(ds.images[0].room.as_deref(), Some("kitchen"));
    assert_eq!(ds.images[1].room, None);
    assert_eq!(ds.run_images(0), vec![ImageId(0), ImageId(1)]);
    // The centre column (u = 4) looks forward.
    let b = ds.camera.pixel_to_bearing(4.0, 1.5);
    assert!(b.azimuth_rad().abs() < 1e-12 && b.elevation_rad().abs() < 1e-12);
    assert_eq!(
        ds.read_image(ImageId(1))
            .expect("readable")
            .get_pixel(3, 2)
            .0,
        [7]
    );

    // Writing the description back and loading again gives the same dataset.
    let again_dir = tempfile::tempdir().expect("tempdir");
    write_folder(
        again_dir.path(),
        GOOD_TOML,
        GOOD_TABLE,
        &["img/0.png", "img/1.png", "img/2.png"],
    );
    let dataset::CameraModel::Equirectangular(eq) = ds.camera else {
        panic!("an equirectangular camera")
    };
    let description = dataset::DatasetDescription {
        name: ds.name.clone(),
        image_table: "images.csv".into(),
        camera: dataset::CameraDescription::Equirectangular(
            dataset::EquirectangularDescription::from_model(&eq, [0.0, 0.0]),
        ),
        runs: ds.runs.clone(),
    };
    dataset::write_description(again_dir.path(), &description, &ds.images).expect("write");
    let reloaded = Dataset::load(again_dir.path()).expect("reload");
    assert_eq!(reloaded.images, ds.images);
    assert_eq!(reloaded.runs, ds.runs);
    for k in 0..8 {
        let u = k as f64;
        let (a, b) = (
            ds.camera.pixel_to_bearing(u, 0.0),
            reloaded.camera.pixel_to_bearing(u, 0.0),
        );
        assert!((a.azimuth_rad() - b.azimuth_rad()).abs() < 1e-12);
    }
}

#[test]
fn missing_image_file_names_the_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_folder(
        dir.path(),
        GOOD_TOML,
        GOOD_TABLE,
        &["img/0.png", "img/2.png"],
    );
    let (line, field, message) = table_error(Dataset::load(dir.path()));
    assert_eq!((line, field.as_str()), (3, "image"));
    assert!(
        message.contains("img/1.png") && message.contains("does not exist"),
        "{message}"
    );
}

#[test]
fn duplicate_image_names_the_line_and_the_first() {
    let table = format!("{GOOD_TABLE}img/0.png,a1,a,,1.0,1.0,2.0,0.5\n");
    let (line, field, message) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (5, "image"));
    assert!(message.contains("first on line 2"), "{message}");
    // `./img/0.png` is the same file.
    let table = format!("{GOOD_TABLE}./img/0.png,a1,a,,1.0,1.0,2.0,0.5\n");
    let (line, _, message) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!(line, 5);
    assert!(message.contains("first on line 2"), "{message}");
}

#[test]
fn one_file_may_serve_two_runs() {
    let table = format!("{GOOD_TABLE}./img/0.png,b1,b,,1.0,1.0,2.0,0.5\n");
    let ds = load_with(GOOD_TOML, &table).expect("valid");
    assert_eq!(ds.images.len(), 4);
    assert_eq!(ds.images[3].path, ds.images[0].path);
}

#[test]
fn extra_columns_are_listed_and_ignored() {
    let table = GOOD_TABLE
        .replace(",psi\n", ",psi,label,covis\n")
        .replace("0.5\n", "0.5,x,1\n")
        .replace("-3.0\n", "-3.0,y,2\n");
    let ds = load_with(GOOD_TOML, &table).expect("valid");
    assert_eq!(
        ds.ignored_columns,
        vec!["label".to_string(), "covis".to_string()]
    );
    assert_eq!(ds.images.len(), 3);
}

#[test]
fn paths_outside_the_folder_are_refused_without_reading_them() {
    for outside in ["../secret.png", "/etc/passwd", "img/../../secret.png"] {
        let table = GOOD_TABLE.replace("img/1.png", outside);
        let (line, field, message) = table_error(load_with(GOOD_TOML, &table));
        assert_eq!((line, field.as_str()), (3, "image"), "{outside}");
        assert!(message.contains("inside the dataset folder"), "{message}");
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let outside = tempfile::tempdir().expect("tempdir");
    write_folder(
        dir.path(),
        GOOD_TOML,
        GOOD_TABLE,
        &["img/0.png", "img/2.png"],
    );
    image::GrayImage::new(8, 4)
        .save(outside.path().join("1.png"))
        .expect("png");
    std::os::unix::fs::symlink(outside.path().join("1.png"), dir.path().join("img/1.png"))
        .expect("symlink");
    let (line, _, message) = table_error(Dataset::load(dir.path()));
    assert_eq!(line, 3);
    assert!(message.contains("symbolic link"), "{message}");
    // The image table itself must be inside too.
    let toml = GOOD_TOML.replace(
        "name = \"tiny\"",
        "name = \"tiny\"\nimage_table = \"/etc/passwd\"",
    );
    match load_with(&toml, GOOD_TABLE) {
        Err(DatasetError::Description { field, message, .. }) => {
            assert_eq!(field, "image_table");
            assert!(
                message.contains("inside the dataset folder") && !message.contains("root:"),
                "{message}"
            );
        }
        other => panic!("expected a description error, got {other:?}"),
    }
}

#[test]
fn non_finite_pose_names_the_field() {
    let table = GOOD_TABLE.replace("1.1,2.0,0.5", "1.1,inf,0.5");
    let (line, field, _) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (3, "y"));
    let table = GOOD_TABLE.replace("-3.0", "NaN");
    let (line, field, _) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (4, "psi"));
    let table = GOOD_TABLE.replace("0.5,1.1", "soon,1.1");
    let (line, field, message) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (3, "t"));
    assert!(message.contains("not a number"), "{message}");
}

#[test]
fn unknown_camera_model_is_refused() {
    let toml = GOOD_TOML.replace("model = \"equirectangular\"", "model = \"fisheye\"");
    match load_with(&toml, GOOD_TABLE) {
        Err(DatasetError::Toml { path, message }) => {
            assert!(path.ends_with("dataset.toml"));
            assert!(message.contains("fisheye"), "{message}");
        }
        other => panic!("expected a TOML error, got {other:?}"),
    }
}

#[test]
fn run_without_images_is_refused() {
    let toml =
        format!("{GOOD_TOML}\n[[runs]]\nname = \"c1\"\nhome = \"c\"\nrole = \"evaluation\"\n");
    match load_with(&toml, GOOD_TABLE) {
        Err(DatasetError::EmptyRun { run, .. }) => assert_eq!(run, "c1"),
        other => panic!("expected an empty-run error, got {other:?}"),
    }
}

#[test]
fn unknown_run_home_mismatch_and_columns() {
    let table = GOOD_TABLE.replace("img/2.png,b1,b", "img/2.png,z9,b");
    let (line, field, _) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (4, "run"));
    let table = GOOD_TABLE.replace("img/2.png,b1,b", "img/2.png,b1,a");
    let (line, field, _) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (4, "home"));
    let table = GOOD_TABLE.replace(",psi\n", ",heading\n");
    let (line, field, _) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (1, "psi"));
    let table = GOOD_TABLE.replace("image,run,home,room,t,x,y,psi", "image,run,home,room,t,x,y");
    let (line, field, message) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (1, "psi"));
    assert!(message.contains("missing"), "{message}");
}

#[test]
fn time_going_backwards_within_a_run_is_refused() {
    let table = GOOD_TABLE.replace("a1,a,,0.5", "a1,a,,-0.5");
    let (line, field, _) = table_error(load_with(GOOD_TOML, &table));
    assert_eq!((line, field.as_str()), (3, "t"));
}

#[test]
fn unknown_key_and_bad_camera_are_refused() {
    let toml = GOOD_TOML.replace("name = \"tiny\"", "name = \"tiny\"\ncolour = true");
    assert!(
        matches!(load_with(&toml, GOOD_TABLE), Err(DatasetError::Toml { message, .. }) if message.contains("colour"))
    );
    let toml = GOOD_TOML.replace("elevation_top_deg = 40.0", "elevation_top_deg = -50.0");
    assert!(matches!(
        load_with(&toml, GOOD_TABLE),
        Err(DatasetError::Camera { .. })
    ));
    let toml = GOOD_TOML.replace("azimuth_centre_column_deg = 0.0", "");
    assert!(matches!(
        load_with(&toml, GOOD_TABLE),
        Err(DatasetError::Camera { .. })
    ));
}

#[test]
fn wrong_image_size_and_format_are_refused_on_read() {
    let dir = good_folder();
    image::GrayImage::new(9, 4)
        .save(dir.path().join("img/1.png"))
        .expect("png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(8, 4)
        .save(dir.path().join("img/2.png"))
        .expect("png16");
    let ds = Dataset::load(dir.path()).expect("loads: sizes are checked on read");
    match ds.read_image(ImageId(1)) {
        Err(DatasetError::Image {
            path,
            line,
            message,
        }) => {
            assert!(path.ends_with("images.csv"), "{}", path.display());
            assert_eq!(line, 3);
            assert!(message.contains("9x4"), "{message}");
        }
        other => panic!("expected an image error, got {other:?}"),
    }
    assert!(
        matches!(ds.read_image(ImageId(2)), Err(DatasetError::Image { message, .. }) if message.contains("unsupported"))
    );
}

/// A dataset of 16 × 8 full-sphere panoramas read as a 8 × 2 band of ±45°.
const SPHERE_TOML: &str = r#"
name = "sphere"

[camera]
model = "equirectangular"
width = 16
height = 8
elevation_top_deg = 90.0
elevation_bottom_deg = -90.0
azimuth_centre_column_deg = 0.0
azimuth_direction = "increasing"

[camera.panorama]
width = 8
height = 2
elevation_top_deg = 45.0
elevation_bottom_deg = -45.0

[[runs]]
name = "a1"
home = "a"
role = "evaluation"
"#;

#[test]
fn a_full_sphere_is_read_as_its_band() {
    let dir = tempfile::tempdir().expect("tempdir");
    fs::write(dir.path().join("dataset.toml"), SPHERE_TOML).expect("toml");
    fs::write(
        dir.path().join("images.csv"),
        "image,run,home,t,x,y,psi\n0.png,a1,a,0,0,0,0\n",
    )
    .expect("csv");
    // The sphere's polar rows (above 67.5° and below −67.5°) are dark, the
    // rest bright; the band's samples (at ±11.25° and ±33.75°) all fall
    // between bright rows.
    image::GrayImage::from_fn(16, 8, |_, v| {
        image::Luma([if (1..7).contains(&v) { 200 } else { 0 }])
    })
    .save(dir.path().join("0.png"))
    .expect("png");
    let ds = Dataset::load(dir.path()).expect("valid");
    assert_eq!(ds.camera.size(), (8, 2));
    assert_eq!(ds.file_camera.size(), (16, 8));
    let band = ds.read_image(ImageId(0)).expect("readable");
    assert_eq!(band.dimensions(), (8, 2));
    assert!(band.pixels().all(|p| p.0[0] == 200), "{band:?}");
    // The band is centred and decreasing: its column 2 (azimuth +90°) is the
    // sphere's azimuth +90°.
    let b = ds.camera.pixel_to_bearing(2.0, 0.5);
    assert!((b.azimuth_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // A different band is a different camera for the caches.
    fs::write(
        dir.path().join("dataset.toml"),
        SPHERE_TOML.replace("45.0", "40.0"),
    )
    .expect("toml");
    let other = Dataset::load(dir.path()).expect("valid");
    assert_ne!(other.camera_identity, ds.camera_identity);
}

#[test]
fn pinhole_and_ocamcalib_cameras_load_from_their_descriptions() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pinhole = GOOD_TOML.replace(
        "model = \"equirectangular\"\nwidth = 8\nheight = 4\nelevation_top_deg = 40.0\nelevation_bottom_deg = -40.0\nazimuth_centre_column_deg = 0.0\nazimuth_direction = \"decreasing\"",
        "model = \"pinhole\"\nwidth = 8\nheight = 4\nfx = 4.0\nfy = 4.0\ncx = 3.5\ncy = 1.5\nk1 = -0.1",
    );
    write_folder(
        dir.path(),
        &pinhole,
        GOOD_TABLE,
        &["img/0.png", "img/1.png", "img/2.png"],
    );
    let ds = Dataset::load(dir.path()).expect("pinhole");
    assert!(matches!(ds.camera, dataset::CameraModel::Pinhole(_)));
    assert!(!ds.camera.wraps_horizontally());
    assert_eq!(
        ds.read_image(ImageId(0)).expect("readable").dimensions(),
        (8, 4)
    );

    // OCamCalib: a calibration of a 8 × 4 sensor, its centre in the middle,
    // unwarped to a 16 × 2 panorama between −30° and +10°.
    let calibration = "#direct\n3 -2.0 0.0 0.25\n#inverse\n2 2.0 1.0\n#centre\n1.5 3.5\n#affine\n1 0 0\n#size\n4 8\n";
    fs::write(dir.path().join("calib_results.txt"), calibration).expect("calibration");
    let ocam = GOOD_TOML.replace(
        "model = \"equirectangular\"\nwidth = 8\nheight = 4\nelevation_top_deg = 40.0\nelevation_bottom_deg = -40.0\nazimuth_centre_column_deg = 0.0\nazimuth_direction = \"decreasing\"",
        "model = \"ocamcalib\"\ncalibration = \"calib_results.txt\"\n\n[camera.panorama]\nwidth = 16\nheight = 2\nelevation_top_deg = 10.0\nelevation_bottom_deg = -30.0",
    );
    fs::write(dir.path().join("dataset.toml"), &ocam).expect("toml");
    let ds = Dataset::load(dir.path()).expect("ocamcalib");
    assert!(matches!(
        ds.file_camera,
        dataset::CameraModel::Omnidirectional(_)
    ));
    assert_eq!(ds.camera.size(), (16, 2));
    assert_eq!(
        ds.read_image(ImageId(0)).expect("unwarped").dimensions(),
        (16, 2)
    );
    let identity = ds.camera_identity.clone();
    fs::write(
        dir.path().join("calib_results.txt"),
        calibration.replace("1.5 3.5", "1.5 3.0"),
    )
    .expect("calibration");
    assert_ne!(
        Dataset::load(dir.path())
            .expect("ocamcalib")
            .camera_identity,
        identity
    );

    // A missing calibration and one outside the folder name the field.
    for (name, wanted) in [
        ("missing.txt", "No such file"),
        ("../calib_results.txt", "inside the dataset folder"),
    ] {
        fs::write(
            dir.path().join("dataset.toml"),
            ocam.replace("calib_results.txt", name),
        )
        .expect("toml");
        match Dataset::load(dir.path()) {
            Err(error @ DatasetError::Camera { .. }) => {
                let text = error.to_string();
                assert!(
                    text.contains("calibration") && text.contains(wanted),
                    "{text}"
                );
            }
            other => panic!("expected a camera error, got {other:?}"),
        }
    }
    // A pinhole camera has no panorama to read as.
    let toml = pinhole.replace("k1 = -0.1", "k1 = -0.1\n\n[camera.panorama]\nwidth = 4\nheight = 2\nelevation_top_deg = 10.0\nelevation_bottom_deg = -10.0");
    fs::write(dir.path().join("dataset.toml"), toml).expect("toml");
    assert!(matches!(
        Dataset::load(dir.path()),
        Err(DatasetError::Toml { .. })
    ));
}

#[test]
fn concurrent_atomic_writes_of_one_path_all_succeed_and_leave_no_temporary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("entry.bin");
    std::thread::scope(|scope| {
        for k in 0..8u8 {
            let path = &path;
            scope.spawn(move || {
                for _ in 0..20 {
                    dataset::write_atomic(path, &[k; 4096]).expect("every write succeeds");
                }
            });
        }
    });
    let bytes = fs::read(&path).expect("written");
    assert!(bytes.len() == 4096 && bytes.iter().all(|b| *b == bytes[0]));
    let names: Vec<_> = fs::read_dir(dir.path())
        .expect("list")
        .map(|e| e.expect("entry").file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

/// A PNG whose header says `width × height`, with an empty image data chunk.
fn png_header_only(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit grey, no interlace
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend_from_slice(&13u32.to_be_bytes());
    png.extend_from_slice(&ihdr);
    png.extend_from_slice(&crc32fast::hash(&ihdr).to_be_bytes());
    for chunk in [b"IDAT", b"IEND"] {
        png.extend_from_slice(&0u32.to_be_bytes());
        png.extend_from_slice(chunk);
        png.extend_from_slice(&crc32fast::hash(chunk).to_be_bytes());
    }
    png
}

#[test]
fn a_huge_image_is_refused_from_its_header_before_decoding() {
    let dir = good_folder();
    fs::write(
        dir.path().join("img/1.png"),
        png_header_only(20_000, 20_000),
    )
    .expect("png");
    let ds = Dataset::load(dir.path()).expect("loads");
    match ds.read_image(ImageId(1)) {
        Err(DatasetError::Image { message, .. }) => {
            assert!(
                message.contains("20000x20000") && message.contains("8x4"),
                "{message}"
            )
        }
        other => panic!("expected a size error, got {other:?}"),
    }
}

#[test]
fn training_runs_can_come_from_another_dataset() {
    let evaluated = good_folder();
    let training = tempfile::tempdir().expect("tempdir");
    let training_toml = GOOD_TOML
        .replace("name = \"tiny\"", "name = \"homes\"")
        .replace(
            "[[runs]]\nname = \"a1\"\nhome = \"a\"\nrole = \"evaluation\"\n",
            "",
        );
    let training_table =
        "image,run,home,room,t,x,y,psi\nimg/0.png,b1,b,hall,0,5,5,0\nimg/1.png,b1,b,hall,1,6,5,0\n";
    write_folder(
        training.path(),
        &training_toml,
        training_table,
        &["img/0.png", "img/1.png"],
    );
    // The training dataset's second image is brighter, so reads show where they come from.
    image::GrayImage::from_pixel(8, 4, image::Luma([200]))
        .save(training.path().join("img/1.png"))
        .expect("png");
    let a = Dataset::load(evaluated.path()).expect("evaluated");
    let b = Dataset::load(training.path()).expect("training");
    let merged = a.with_training_from(&b).expect("merged");
    let runs: Vec<(&str, &str, dataset::RunRole)> = merged
        .runs
        .iter()
        .map(|r| (r.name.as_str(), r.home.as_str(), r.role))
        .collect();
    assert_eq!(
        runs,
        vec![
            ("a1", "a", dataset::RunRole::Evaluation),
            ("homes/b1", "homes/b", dataset::RunRole::Training)
        ]
    );
    // a's own training image is gone; b's two are ids 2 and 3, read from b's folder.
    assert_eq!(merged.images.len(), 4);
    assert_eq!(
        merged
            .read_image(ImageId(3))
            .expect("from b")
            .get_pixel(0, 0)
            .0,
        [200]
    );
    assert_eq!(
        merged
            .read_image(ImageId(1))
            .expect("from a")
            .get_pixel(0, 0)
            .0,
        [7]
    );
    assert!(merged.image_file(ImageId(2)).starts_with(training.path()));
    assert_eq!(merged.camera_pose(ImageId(3)).x_m, 6.0);
    assert!(
        merged.files_in_both_roles().is_empty(),
        "same names, other files"
    );
    // Another camera is refused, naming the training dataset's camera.
    let other = tempfile::tempdir().expect("tempdir");
    let wide = training_toml.replace("width = 8", "width = 16");
    write_folder(other.path(), &wide, training_table, &[]);
    for name in ["img/0.png", "img/1.png"] {
        image::GrayImage::new(16, 4)
            .save(other.path().join(name))
            .expect("png");
    }
    let c = Dataset::load(other.path()).expect("other camera");
    match Dataset::load(evaluated.path())
        .expect("evaluated")
        .with_training_from(&c)
    {
        Err(DatasetError::Description { field, .. }) => assert_eq!(field, "camera"),
        other => panic!("expected a camera error, got {other:?}"),
    }
}
