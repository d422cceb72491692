//! The camera models on real images, which the project cannot ship (no
//! licence lets us redistribute them): run with the files in place,
//!
//! ```sh
//! OCAMCALIB_SAMPLE_DIR=/path/to/OCamCalib cargo test -p dataset --test real_cameras -- --ignored
//! ```
//!
//! where the folder holds the OCamCalib toolbox's sample catadioptric image
//! `test_catadioptric.jpg` with its `calib_results_catadioptric.txt` (the
//! toolbox's C example; e.g. github.com/stonear/OCamCalib).

use std::path::PathBuf;

use dataset::{Bearing, CameraModel, Equirectangular, MirrorAxis, Omnidirectional, PanoramaView};

fn sample_dir() -> PathBuf {
    PathBuf::from(std::env::var_os("OCAMCALIB_SAMPLE_DIR").expect(
        "set OCAMCALIB_SAMPLE_DIR to a folder with test_catadioptric.jpg and calib_results_catadioptric.txt",
    ))
}

/// The sample mirror image shows the scene inside a bright disc whose rim
/// ends it (black beyond), with the camera's own dark reflection in the
/// middle. Unwarped from −70° to +40°, the rim must be a horizontal line:
/// at every azimuth where the image holds it, the panorama turns dark at
/// the same elevation. A wrong centre or affine term would make it a wave;
/// a wrong polynomial direction would put it below the horizon.
#[test]
#[ignore = "needs the OCamCalib sample image: set OCAMCALIB_SAMPLE_DIR and run with --ignored"]
fn the_mirror_rim_unwarps_to_one_elevation() {
    let dir = sample_dir();
    let camera = Omnidirectional::from_calibration_file(
        &dir.join("calib_results_catadioptric.txt"),
        MirrorAxis::Up,
        0.0,
    )
    .expect("calibration");
    let image = image::open(dir.join("test_catadioptric.jpg"))
        .expect("image")
        .to_luma8();
    assert_eq!(image.dimensions(), camera.size());
    let source = CameraModel::Omnidirectional(camera.clone());
    // 0.5° rows from +40° down to −70°, 1° columns.
    let band =
        Equirectangular::centred(360, 220, 40f64.to_radians(), -70f64.to_radians()).expect("band");
    let view = PanoramaView::new(&source, band, None).expect("view");
    let panorama = view.apply(&image);
    if let Some(out) = std::env::var_os("OCAMCALIB_PANORAMA_OUT") {
        panorama.save(PathBuf::from(out)).expect("saved");
    }
    // Per column: the highest row (from the top) below which the column
    // stays bright; the rim's elevation where the rim lies inside the image.
    let mut rim_elevations = Vec::new();
    for u in 0..band.width() {
        let azimuth = band.column_to_azimuth_rad(u as f64);
        let rim_inside = source
            .bearing_to_pixel(&Bearing::from_angles(azimuth, 35f64.to_radians()))
            .is_some();
        if !rim_inside {
            continue;
        }
        let brightness = |v: u32| f64::from(panorama.get_pixel(u, v).0[0]);
        // The first row from the top where the next 10 rows are all brighter than 40.
        let Some(first) =
            (0..band.height() - 10).find(|&v| (v..v + 10).all(|r| brightness(r) > 40.0))
        else {
            continue;
        };
        rim_elevations.push(band.row_to_elevation_rad(first as f64).to_degrees());
    }
    assert!(
        rim_elevations.len() > 60,
        "the rim shows at {} azimuths",
        rim_elevations.len()
    );
    let mean = rim_elevations.iter().sum::<f64>() / rim_elevations.len() as f64;
    let spread = rim_elevations
        .iter()
        .map(|e| (e - mean).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "rim at {mean:.2}° (± {spread:.2}°) over {} azimuths",
        rim_elevations.len()
    );
    assert!(
        mean > 15.0 && mean < 35.0,
        "the rim looks above the horizon: {mean}"
    );
    assert!(spread < 3.0, "the rim is level: {rim_elevations:?}");
}
