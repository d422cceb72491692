//! Every parser on damaged input, for a bounded number of seeded cases in
//! the normal test suite: the configuration TOML, `dataset.toml` and
//! `images.csv`, an OCamCalib calibration, ZInD's `zind_data.json`, the
//! pose CSV, bag-of-words files, and the cache formats (checksummed blobs,
//! feature files, LUT tables). Each case takes a valid input and applies a
//! few random byte edits (flips, insertions, deletions, truncation); the
//! parser must return (a value or an error), never panic.
//!
//! The counts are in `cases()`; a case runs in well under a millisecond
//! but for the ones that write a folder.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn cases(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    }
}

/// One byte edit: at a position (a fraction of the length), what to do.
#[derive(Clone, Debug)]
enum Edit {
    Flip(f64, u8),
    Insert(f64, u8),
    Delete(f64),
    Truncate(f64),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        (0.0..1.0f64, any::<u8>()).prop_map(|(at, bit)| Edit::Flip(at, bit)),
        (0.0..1.0f64, any::<u8>()).prop_map(|(at, byte)| Edit::Insert(at, byte)),
        (0.0..1.0f64).prop_map(Edit::Delete),
        (0.0..1.0f64).prop_map(Edit::Truncate),
    ];
    prop::collection::vec(edit, 1..6)
}

/// `valid` with the edits applied.
fn damaged(valid: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut bytes = valid.to_vec();
    for edit in edits {
        let at = |f: f64, len: usize| ((f * len as f64) as usize).min(len.saturating_sub(1));
        match *edit {
            Edit::Flip(f, bit) if !bytes.is_empty() => {
                let k = at(f, bytes.len());
                bytes[k] ^= bit.max(1);
            }
            Edit::Insert(f, byte) => {
                let k = at(f, bytes.len() + 1);
                bytes.insert(k, byte);
            }
            Edit::Delete(f) if !bytes.is_empty() => {
                let k = at(f, bytes.len());
                bytes.remove(k);
            }
            Edit::Truncate(f) => bytes.truncate((f * bytes.len() as f64) as usize),
            _ => {}
        }
    }
    bytes
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

const DATASET_TOML: &str = "name = \"f\"\n\n[camera]\nmodel = \"equirectangular\"\nwidth = 8\nheight = 4\n\
elevation_top_deg = 40.0\nelevation_bottom_deg = -40.0\nazimuth_centre_column_deg = 0.0\n\
azimuth_direction = \"decreasing\"\n\n[camera.panorama]\nwidth = 4\nheight = 2\n\
elevation_top_deg = 20.0\nelevation_bottom_deg = -20.0\n\n[[runs]]\nname = \"a1\"\nhome = \"a\"\n\
role = \"evaluation\"\n\n[[runs]]\nname = \"t1\"\nhome = \"a\"\nrole = \"training\"\n";

const IMAGES_CSV: &str = "image,run,home,room,t,x,y,psi\n0.png,a1,a,kitchen,0,0,0,0\n\
1.png,a1,a,hall,1,1.5,0,0.2\n0.png,t1,a,kitchen,0,0,0,0\n";

const CALIBRATION: &str = "#direct\n5 -1.314797e+002 0.0 1.848991e-003 2.251206e-007 -7.343233e-010\n\
#inverse\n4 266.09 272.49 148.63 112.70\n#centre\n3.5 5.5\n#affine\n0.999845 0.000044 0.000008\n#size\n8 12\n";

const ZIND_JSON: &str = r#"{"scale_meters_per_coordinate": {"floor_01": 2.0}, "merger": {"floor_01": {
"complete_room_01": {"partial_room_01": {"pano_7": {"image_path": "panos/a.jpg",
"floor_plan_transformation": {"translation": [1.0, 2.0], "rotation": 90.0, "scale": 0.4}}}}}}}"#;

const POSE_CSV: &str = "pair,ai,ei,aj,ej\np,0.1,0.2,0.3,0.4\np,0.5,0.1,0.6,0.0\nq,1,0,1.1,0.1\n";

const BOW: &str = "# V=6 images=3\n0 3 4\n\n1 2 5\n";

proptest! {
    #![proptest_config(cases(2000, 0x6675_7a7a_0000_0001))]

    #[test]
    fn configuration_text(edits in edits()) {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("run.toml");
        let valid = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/homes.toml"))
            .expect("homes.toml");
        std::fs::write(&path, damaged(&valid, &edits)).expect("write");
        let _ = eval::config::load(&path);
    }

    #[test]
    fn pose_csv(edits in edits()) {
        let _ = pose::read_correspondences_csv(damaged(POSE_CSV.as_bytes(), &edits).as_slice());
    }

    #[test]
    fn bag_of_words(edits in edits()) {
        if let Ok(set) = fabmap::BowSet::parse(&text(&damaged(BOW.as_bytes(), &edits))) {
            let _ = fabmap::train_chow_liu(&set, 0.0);
        }
    }

    #[test]
    fn ocamcalib_calibration(edits in edits()) {
        let calibration = text(&damaged(CALIBRATION.as_bytes(), &edits));
        if let Ok(camera) = dataset::Omnidirectional::from_calibration_text(&calibration, dataset::MirrorAxis::Up, 0.0) {
            let bearing = camera.pixel_to_bearing(3.0, 2.0);
            let _ = camera.bearing_to_pixel(&bearing);
        }
    }

    #[test]
    fn cache_blobs_and_feature_files(edits in edits()) {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("entry");
        let image = image::GrayImage::from_fn(64, 32, |u, v| image::Luma([((u * 7 + v * 13) % 251) as u8]));
        let found = features::extract(&image, &features::SurfConfig::default(), true).expect("features");
        eval::cache::write_blob(&path, &found.to_bytes()).expect("write");
        let valid = std::fs::read(&path).expect("read");
        std::fs::write(&path, damaged(&valid, &edits)).expect("damage");
        if let Ok(eval::cache::Blob::Valid(payload)) = eval::cache::read_blob(&path) {
            let _ = features::Features::from_bytes(&payload);
        }
        let _ = features::Features::from_bytes(&damaged(&found.to_bytes(), &edits));
    }

    #[test]
    fn lut_tables(edits in edits()) {
        let config = lut::LutConfig { n_bins: 8, ..lut::LutConfig::default() };
        let mut trainer = lut::LutTrainer::new(&config).expect("trainer");
        let correspondence = lut::BinnedCorrespondence { a_i: 1, a_j: 2, z: 3 };
        trainer
            .add_pair(&[correspondence], dataset::RelativePose::new(0.3, -1.0))
            .expect("in range");
        let table = trainer.finish(lut::TrainingSetHash([7; 32]));
        if let Ok(read) = lut::LutTable::from_bytes(&damaged(&table.to_bytes(), &edits)) {
            let _ = read.score(&[correspondence]);
        }
    }
}

proptest! {
    #![proptest_config(cases(300, 0x6675_7a7a_0000_0002))]

    #[test]
    fn dataset_folders(toml_edits in edits(), table_edits in edits(), which in 0u8..3) {
        let dir = tempfile::tempdir().expect("tempdir");
        for name in ["0.png", "1.png"] {
            image::GrayImage::from_pixel(8, 4, image::Luma([90])).save(dir.path().join(name)).expect("png");
        }
        let toml = if which != 1 { damaged(DATASET_TOML.as_bytes(), &toml_edits) } else { DATASET_TOML.as_bytes().to_vec() };
        let table = if which != 0 { damaged(IMAGES_CSV.as_bytes(), &table_edits) } else { IMAGES_CSV.as_bytes().to_vec() };
        std::fs::write(dir.path().join("dataset.toml"), toml).expect("toml");
        std::fs::write(dir.path().join("images.csv"), table).expect("csv");
        if let Ok(loaded) = dataset::Dataset::load(dir.path()) {
            for k in 0..loaded.images.len() {
                let _ = loaded.read_image(dataset::ImageId(k as u32));
            }
        }
    }

    #[test]
    fn zind_tours(edits in edits()) {
        let dir = tempfile::tempdir().expect("tempdir");
        let tour = dir.path().join("000");
        std::fs::create_dir_all(tour.join("panos")).expect("mkdir");
        image::GrayImage::from_pixel(16, 8, image::Luma([90]))
            .save_with_format(tour.join("panos/a.jpg"), image::ImageFormat::Jpeg)
            .expect("jpeg");
        std::fs::write(tour.join("zind_data.json"), damaged(ZIND_JSON.as_bytes(), &edits)).expect("json");
        let _ = dataset::import::zind(&[tour], &dataset::import::ZindOptions::default());
    }
}
