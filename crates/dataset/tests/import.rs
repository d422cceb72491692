//! The importers on fixtures written here in the importers' input formats
//! (a ZInD tour and a pose table), with the poses worked out by hand.

use std::f64::consts::{FRAC_PI_2, PI};
use std::fs;
use std::path::Path;

use dataset::import::{self, ZindOptions, ZindRooms};
use dataset::{Bearing, ImageId, RunRole, WorldPose, wrap_angle};

/// Two panoramas of one floor, as `zind_data.json` lays them out. Pano 7
/// sits at floor-plan (1, 2) turned by 90°, pano 3 at (−0.5, 0) turned by
/// −30°; a floor-plan unit is 2 m.
const ZIND_JSON: &str = r#"{
  "scale_meters_per_coordinate": {"floor_01": 2.0},
  "merger": {"floor_01": {
    "complete_room_01": {
      "partial_room_01": {"pano_7": {"label": "kitchen", "image_path": "panos/floor_01_partial_room_01_pano_7.jpg",
        "floor_plan_transformation": {"translation": [1.0, 2.0], "rotation": 90.0, "scale": 0.4}}},
      "partial_room_02": {"pano_3": {"label": "dining room", "image_path": "panos/floor_01_partial_room_02_pano_3.jpg",
        "floor_plan_transformation": {"translation": [-0.5, 0.0], "rotation": -30.0, "scale": 0.4}}}
    }
  }},
  "redraw": {}
}"#;

fn write_tour(dir: &Path, json: &str) {
    fs::create_dir_all(dir.join("panos")).expect("mkdir");
    fs::write(dir.join("zind_data.json"), json).expect("json");
    for name in [
        "floor_01_partial_room_01_pano_7.jpg",
        "floor_01_partial_room_02_pano_3.jpg",
    ] {
        image::GrayImage::from_fn(64, 32, |u, v| image::Luma([(u * 4 + v) as u8]))
            .save_with_format(dir.join("panos").join(name), image::ImageFormat::Jpeg)
            .expect("jpeg");
    }
}

#[test]
fn zind_poses_rooms_and_camera_follow_its_transformation() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let tour = tmp.path().join("007");
    write_tour(&tour, ZIND_JSON);
    let options = ZindOptions {
        panorama: dataset::PanoramaDescription {
            width: 32,
            height: 8,
            elevation_top_deg: 45.0,
            elevation_bottom_deg: -45.0,
        },
        ..ZindOptions::default()
    };
    let imported = import::zind(std::slice::from_ref(&tour), &options).expect("imports");
    let out = tmp.path().join("out");
    let ds = imported.write(&out).expect("writes a dataset that loads");

    // One home, an evaluation run and (no training tour given) a training
    // run of the same files; panoramas ordered by number.
    assert_eq!(ds.runs.len(), 2);
    assert_eq!(ds.runs[0].role, RunRole::Evaluation);
    assert_eq!(ds.runs[1].role, RunRole::Training);
    assert_eq!(ds.files_in_both_roles().len(), 2);
    assert!(!imported.notes.is_empty());
    assert!(ds.images[0].path.ends_with("pano_3.jpg"));
    assert_eq!(ds.images[0].room.as_deref(), Some("complete_room_01"));

    // Pano 3: (−0.5, 0) × 2 m, heading −30° + 90° = 60°.
    let close = |a: WorldPose, b: WorldPose| {
        (a.x_m - b.x_m).abs() < 1e-12
            && (a.y_m - b.y_m).abs() < 1e-12
            && wrap_angle(a.psi_rad - b.psi_rad).abs() < 1e-12
    };
    assert!(close(
        ds.images[0].pose,
        WorldPose {
            x_m: -1.0,
            y_m: 0.0,
            psi_rad: PI / 3.0
        }
    ));
    // Pano 7: (1, 2) × 2 m, heading 90° + 90° = 180°.
    assert!(close(
        ds.images[1].pose,
        WorldPose {
            x_m: 2.0,
            y_m: 4.0,
            psi_rad: PI
        }
    ));

    // ZInD sees the local point (x, y) at column (atan2(−x, y) + π) / 2π ·
    // (width − 1). The local point (−1, 0) of pano 7 (azimuth +π/2 in
    // ZInD's terms) lies, in floor-plan units, at (1, 2) + 0.4 R(90°) (−1, 0)
    // = (1, 1.6); our pose and file camera must see it at ZInD's column.
    let pose = ds.images[1].pose;
    let (px, py) = (1.0 * 2.0, 1.6 * 2.0);
    let azimuth = (py - pose.y_m).atan2(px - pose.x_m) - pose.psi_rad;
    let (u, v) = ds
        .file_camera
        .bearing_to_pixel(&Bearing::from_angles(azimuth, 0.0))
        .expect("on the sphere");
    // ZInD spreads the circle over width − 1 columns, our model over width:
    // the two agree at the centre and part by at most half a column at the
    // seam (a quarter of a column here, a quarter turn from the centre).
    let zind_column = (FRAC_PI_2 + PI) / (2.0 * PI) * 63.0;
    assert!(
        (u - zind_column).abs() <= 0.25 + 1e-9,
        "{u} vs {zind_column}"
    );
    assert!((v - 15.5).abs() < 1e-9);
    // The measures read the band.
    assert_eq!(ds.camera.size(), (32, 8));
    assert_eq!(
        ds.read_image(ImageId(0)).expect("band").dimensions(),
        (32, 8)
    );

    // Importing again into the same folder works (the images are in place).
    imported.write(&out).expect("rewrites");

    // Partial rooms, and a training tour instead of shared images.
    let partial = import::zind(
        std::slice::from_ref(&tour),
        &ZindOptions {
            rooms: ZindRooms::Partial,
            training_tours: vec!["007".into()],
            ..options.clone()
        },
    )
    .expect("imports");
    assert_eq!(partial.description.runs.len(), 1);
    assert_eq!(partial.description.runs[0].role, RunRole::Training);
    assert_eq!(partial.images[1].room.as_deref(), Some("partial_room_01"));
    let unknown = import::zind(
        std::slice::from_ref(&tour),
        &ZindOptions {
            training_tours: vec!["008".into()],
            ..options
        },
    );
    assert!(unknown.is_err());
}

#[test]
fn zind_errors_name_the_file_and_field() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cases = [
        (
            ZIND_JSON.replace("{\"floor_01\": 2.0}", "{\"floor_01\": null}"),
            "scale_meters_per_coordinate.floor_01",
        ),
        (
            ZIND_JSON.replace("\"rotation\": 90.0", "\"rotation\": \"east\""),
            "pano_7.floor_plan_transformation.rotation",
        ),
        (
            ZIND_JSON.replace("[1.0, 2.0]", "[1.0]"),
            "pano_7.floor_plan_transformation.translation",
        ),
        (
            ZIND_JSON.replace("panos/floor_01_partial_room_01_pano_7.jpg", "../x.jpg"),
            "pano_7.image_path",
        ),
        (ZIND_JSON.replace("\"merger\"", "\"merged\""), "merger"),
        (ZIND_JSON.replace("}}},", "}},"), "line "),
    ];
    for (k, (json, field)) in cases.iter().enumerate() {
        let tour = tmp.path().join(format!("tour{k}"));
        write_tour(&tour, json);
        let error = import::zind(std::slice::from_ref(&tour), &ZindOptions::default())
            .expect_err("refused");
        let text = error.to_string();
        assert!(
            text.contains("zind_data.json") && text.contains(field),
            "{field}: {text}"
        );
    }
    // A tour whose panoramas are not full spheres.
    let tour = tmp.path().join("flat");
    write_tour(&tour, ZIND_JSON);
    for name in [
        "floor_01_partial_room_01_pano_7.jpg",
        "floor_01_partial_room_02_pano_3.jpg",
    ] {
        image::GrayImage::new(64, 20)
            .save_with_format(tour.join("panos").join(name), image::ImageFormat::Jpeg)
            .expect("jpeg");
    }
    let error =
        import::zind(std::slice::from_ref(&tour), &ZindOptions::default()).expect_err("refused");
    assert!(error.to_string().contains("twice as wide"), "{error}");
}

#[test]
fn a_pose_table_with_and_without_optional_columns() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let recording = tmp.path().join("recording");
    fs::create_dir_all(recording.join("frames")).expect("mkdir");
    for k in 0..4 {
        image::GrayImage::new(16, 4)
            .save(recording.join(format!("frames/{k}.png")))
            .expect("png");
    }
    let camera_toml = recording.join("camera.toml");
    fs::write(
        &camera_toml,
        "[camera]\nmodel = \"equirectangular\"\nwidth = 16\nheight = 4\nelevation_top_deg = 30.0\nelevation_bottom_deg = -30.0\nazimuth_centre_column_deg = 0.0\nazimuth_direction = \"decreasing\"\n",
    )
    .expect("camera");
    let camera = import::camera_from_toml(&camera_toml).expect("camera");
    let options = import::PoseTableOptions {
        name: "my-robot".into(),
        camera,
        run: "run1".into(),
        home: "flat".into(),
        degrees: true,
        training_runs: vec![],
    };

    // Only the required columns: one run, t is the rank, psi in degrees.
    fs::write(
        recording.join("poses.csv"),
        "image,x,y,psi\nframes/0.png,0,0,90\nframes/1.png,1,0,180\n",
    )
    .expect("csv");
    let imported = import::pose_table(&recording.join("poses.csv"), &options).expect("imports");
    let ds = imported.write(&recording).expect("loads");
    assert_eq!(ds.runs.len(), 2, "the run and its training copy");
    assert_eq!(ds.images[1].t_s, 1.0);
    assert!((ds.images[0].pose.psi_rad - FRAC_PI_2).abs() < 1e-12);
    assert_eq!(ds.home_of(ImageId(0)), "flat");

    // Every column, two homes, a named training run, rows out of time order.
    fs::write(
        recording.join("poses.csv"),
        "image,x,y,psi,run,home,room,t\nframes/1.png,1,0,0,a,flat,hall,2.0\nframes/0.png,0,0,0,a,flat,kitchen,1.0\nframes/2.png,5,5,0,b,house,,0.0\n./frames/3.png,5,6,0,b,house,,1.0\n",
    )
    .expect("csv");
    let options = import::PoseTableOptions {
        training_runs: vec!["b".into()],
        degrees: false,
        ..options
    };
    let imported = import::pose_table(&recording.join("poses.csv"), &options).expect("imports");
    let out = tmp.path().join("copy");
    let ds = imported.write(&out).expect("loads");
    assert_eq!(
        ds.runs
            .iter()
            .map(|r| (r.name.as_str(), r.role))
            .collect::<Vec<_>>(),
        vec![("a", RunRole::Evaluation), ("b", RunRole::Training)]
    );
    assert_eq!(
        ds.images[0].path, "frames/0.png",
        "sorted by t within the run"
    );
    assert_eq!(ds.images[1].room.as_deref(), Some("hall"));
    assert_eq!(ds.images[3].path, "frames/3.png");
    assert!(out.join("frames/3.png").is_file());

    // Errors name the line and column.
    for (table, wanted) in [
        ("image,x,y\nframes/0.png,0,0\n", "column psi"),
        (
            "image,x,y,psi,heading\nframes/0.png,0,0,0,1\n",
            "column heading",
        ),
        (
            "image,x,y,psi\nframes/0.png,0,north,0\n",
            "line 2, column y",
        ),
        (
            "image,x,y,psi\nframes/9.png,0,0,0\n",
            "line 2, column image",
        ),
        (
            "image,x,y,psi,run,home\nframes/0.png,0,0,0,a,flat\nframes/1.png,0,0,0,a,house\n",
            "line 3, column home",
        ),
    ] {
        fs::write(recording.join("bad.csv"), table).expect("csv");
        let error = import::pose_table(&recording.join("bad.csv"), &options).expect_err("refused");
        assert!(error.to_string().contains(wanted), "{wanted}: {error}");
    }
}
