//! End-to-end properties of generated scenarios: camera/renderer agreement,
//! determinism across thread counts, image content, collision-free paths.

use dataset::{Bearing, CameraModel, WorldPose};
use homesim::{HomesimConfig, Marker, Scenario, draw_floor_plan};
use rayon::prelude::*;

fn quiet_tiny() -> HomesimConfig {
    let mut config = HomesimConfig::tiny();
    config.render.noise_sigma = 0.0;
    config.people = 0;
    config
}

/// Squared gradients are clipped here (20 grey levels): the measure counts
/// texture, not the few strong edges of walls and windows every home has.
const CLIP: f64 = 400.0;

/// Mean clipped squared horizontal+vertical difference of neighbouring pixels (wrapping in azimuth).
fn gradient_energy(img: &image::GrayImage) -> f64 {
    let (w, h) = img.dimensions();
    let mut e = 0.0;
    for y in 0..h - 1 {
        for x in 0..w {
            let v = img.get_pixel(x, y)[0] as f64;
            let right = img.get_pixel((x + 1) % w, y)[0] as f64;
            let below = img.get_pixel(x, y + 1)[0] as f64;
            e += ((right - v).powi(2) + (below - v).powi(2)).min(CLIP);
        }
    }
    e / (w * (h - 1)) as f64
}

#[test]
fn markers_appear_where_the_camera_model_projects_them() {
    let mut config = quiet_tiny();
    config.camera.width_px = 512;
    config.camera.height_px = 128;
    config.runs.truncate(1);
    let plain = Scenario::generate(&config).expect("generates");
    let mut marked = Scenario::generate(&config).expect("generates");
    let camera = CameraModel::Equirectangular(*plain.camera());
    let (w, h) = camera.size();
    let cam_h = config.camera.height_m;
    // (azimuth, elevation) in the camera frame: forward, left, right, both sides of the seam
    // behind the robot, several elevations within ±40°.
    let directions_deg: [(f64, f64); 7] = [
        (0.0, 0.0),
        (90.0, 20.0),
        (-60.0, -25.0),
        (178.5, 10.0),
        (-178.0, -15.0),
        (135.0, 33.0),
        (-120.0, -33.0),
    ];
    let run = &plain.runs()[0];
    let images = [0, run.images.len() / 2, run.images.len() - 1];
    let (mut checked, mut skipped) = (0, 0);
    for &k in &images {
        let pose = run.images[k].true_pose;
        let home = run.home_index;
        let mut scenario = Scenario::generate(&config).expect("generates");
        // Closer than the robot radius (0.25 m), so nothing can stand between camera and marker.
        let reach_m = 0.2;
        let mut expected = Vec::new();
        for &(a_deg, e_deg) in &directions_deg {
            let (a, e) = (a_deg.to_radians(), e_deg.to_radians());
            let world = pose.psi_rad + a;
            let p = [
                pose.x_m + reach_m * world.cos(),
                pose.y_m + reach_m * world.sin(),
                cam_h + reach_m * e.tan(),
            ];
            scenario
                .add_marker(
                    home,
                    Marker {
                        position_m: p,
                        size_m: 0.008,
                    },
                )
                .expect("home exists");
            // Independent projection: world point into the camera frame, then the camera model.
            let (dx, dy, dz) = (p[0] - pose.x_m, p[1] - pose.y_m, p[2] - cam_h);
            let (s, c) = pose.psi_rad.sin_cos();
            let local = [c * dx + s * dy, -s * dx + c * dy, dz];
            let bearing = Bearing::from_vector(local).expect("non-zero");
            expected.push(camera.bearing_to_pixel(&bearing).expect("inside the image"));
        }
        let base = plain.render(0, k);
        let with = scenario.render(0, k);
        for &(u, v) in &expected {
            // Where the background is saturated like the marker (a window's
            // sky, a lamp shade) the change does not show where it is.
            let window = (-6i64..=6).flat_map(|dv| (-6i64..=6).map(move |du| (du, dv)));
            let background_max = window
                .filter_map(|(du, dv)| {
                    let col = ((u.round() as i64 + du).rem_euclid(w as i64)) as u32;
                    let row = v.round() as i64 + dv;
                    (0..h as i64)
                        .contains(&row)
                        .then(|| base.get_pixel(col, row as u32)[0])
                })
                .max()
                .unwrap_or(0);
            if background_max > 235 {
                skipped += 1;
                continue;
            }
            // Centroid of the change within ±6 pixels, columns unwrapped around u.
            let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
            for dv in -6i64..=6 {
                for du in -6i64..=6 {
                    let col = ((u.round() as i64 + du).rem_euclid(w as i64)) as u32;
                    let row = v.round() as i64 + dv;
                    if row < 0 || row >= h as i64 {
                        continue;
                    }
                    let d = (with.get_pixel(col, row as u32)[0] as f64
                        - base.get_pixel(col, row as u32)[0] as f64)
                        .abs();
                    sw += d;
                    su += d * (u.round() + du as f64);
                    sv += d * row as f64;
                }
            }
            assert!(
                sw > 100.0,
                "marker at ({u:.1}, {v:.1}) in image {k} not drawn (change {sw})"
            );
            let (cu, cv) = (su / sw, sv / sw);
            assert!(
                (cu - u).abs() <= 1.0 && (cv - v).abs() <= 1.0,
                "image {k}: drawn at ({cu:.2}, {cv:.2}), projected at ({u:.2}, {v:.2})"
            );
            checked += 1;
        }
        marked = scenario;
    }
    assert_eq!(checked + skipped, 21);
    assert!(
        checked >= 15,
        "only {checked} markers on an unsaturated background"
    );
    // Seam markers land at both image edges.
    let seam: Vec<f64> = [178.5f64, -178.0]
        .iter()
        .map(|a| marked.camera().azimuth_to_column(a.to_radians()))
        .collect();
    assert!(seam[0] < 5.0 && seam[1] > w as f64 - 5.0, "{seam:?}");
}

#[test]
fn images_are_byte_identical_with_one_and_two_threads() {
    let config = HomesimConfig::tiny();
    let scenario = Scenario::generate(&config).expect("generates");
    let jobs: Vec<(usize, usize)> = scenario
        .runs()
        .iter()
        .enumerate()
        .flat_map(|(r, run)| (0..run.images.len()).map(move |k| (r, k)))
        .collect();
    let render_all = |threads: usize| -> Vec<Vec<u8>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a pool");
        pool.install(|| {
            jobs.par_iter()
                .map(|&(r, k)| scenario.render(r, k).into_raw())
                .collect()
        })
    };
    let one = render_all(1);
    let two = render_all(2);
    assert_eq!(one.len(), jobs.len());
    assert!(one == two, "images differ between 1 and 2 threads");
    // A second generation from the same config gives the same bytes.
    let again = Scenario::generate(&config).expect("generates");
    assert_eq!(
        again.render(1, 3).into_raw(),
        one[jobs.iter().position(|&j| j == (1, 3)).expect("listed")]
    );
}

#[test]
fn tiny_images_have_content_and_the_feature_poor_home_has_less() {
    // Noise-free and without people, at twice the tiny size, so the measure sees the homes' surfaces.
    let mut config = quiet_tiny();
    config.camera.width_px = 512;
    config.camera.height_px = 128;
    config.texture_px = 128;
    let scenario = Scenario::generate(&config).expect("generates");
    let mut energy_by_home = vec![Vec::new(); scenario.homes().len()];
    for (r, run) in scenario.runs().iter().enumerate() {
        for k in 0..run.images.len() {
            let img = scenario.render(r, k);
            assert_eq!(img.dimensions(), (512, 128));
            let n = img.as_raw().len() as f64;
            let mean = img.as_raw().iter().map(|&v| v as f64).sum::<f64>() / n;
            let var = img
                .as_raw()
                .iter()
                .map(|&v| (v as f64 - mean).powi(2))
                .sum::<f64>()
                / n;
            assert!(
                var > 100.0,
                "{} image {k} is nearly blank (variance {var:.1})",
                run.name
            );
            assert!(
                mean > 30.0 && mean < 225.0,
                "{} image {k}: mean {mean:.1}",
                run.name
            );
            energy_by_home[run.home_index].push(gradient_energy(&img));
        }
    }
    let mean = |v: &Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
    let names: Vec<&str> = scenario.homes().iter().map(|h| h.name.as_str()).collect();
    assert_eq!(names, ["almere", "spaan", "biron"]);
    let (almere, spaan, biron) = (
        mean(&energy_by_home[0]),
        mean(&energy_by_home[1]),
        mean(&energy_by_home[2]),
    );
    eprintln!("gradient energy: almere {almere:.1}, spaan {spaan:.1}, biron {biron:.1}");
    // Spaan is rich throughout; almere has a bare hallway, so it sits in between.
    assert!(
        biron < 0.6 * spaan,
        "almere {almere:.1}, spaan {spaan:.1}, biron {biron:.1}"
    );
    assert!(
        biron < almere,
        "almere {almere:.1}, spaan {spaan:.1}, biron {biron:.1}"
    );
}

#[test]
fn chapter_runs_are_collision_free_tours_with_stops() {
    let config = HomesimConfig::default();
    let scenario = Scenario::generate(&config).expect("generates");
    let radius = config.robot_radius_m;
    let mut evaluation_images = 0;
    for run in scenario.runs() {
        let home = &scenario.homes()[run.home_index];
        let obstacles: Vec<homesim::Rect> = home
            .walls
            .iter()
            .copied()
            .chain(
                run.furniture
                    .iter()
                    .filter(|f| f.is_obstacle())
                    .map(|f| f.rect),
            )
            .collect();
        let mut rooms_seen = std::collections::BTreeSet::new();
        let mut stopped = 0;
        for (k, shot) in run.images.iter().enumerate() {
            let p = shot.true_pose;
            let clearance = obstacles
                .iter()
                .map(|r| r.distance_m(p.x_m, p.y_m))
                .fold(f64::INFINITY, f64::min);
            assert!(
                clearance >= radius,
                "{} image {k} at ({:.2}, {:.2}): {clearance:.3} m from an obstacle",
                run.name,
                p.x_m,
                p.y_m
            );
            rooms_seen.insert(shot.room.clone().expect("always inside a room"));
            if k > 0 {
                let q = run.images[k - 1].true_pose;
                let dt = shot.t_s - run.images[k - 1].t_s;
                let step = p.distance_m(&q);
                // Cruise speed bounds the travel per time step.
                assert!(
                    step <= config.speed_m_per_s * dt + 1e-6,
                    "{} image {k}: {step:.3} m in {dt} s",
                    run.name
                );
                if step < 1e-9 {
                    stopped += 1;
                }
            }
        }
        assert_eq!(
            rooms_seen.len(),
            home.rooms.len(),
            "{} visits every room",
            run.name
        );
        assert!(stopped > 0, "{} has stops", run.name);
        if run.role == dataset::RunRole::Evaluation {
            evaluation_images += run.images.len();
        }
    }
    assert_eq!(evaluation_images, 5147);
    // Objects moved between runs: fixed furniture stays, some movable pieces are elsewhere.
    for run in scenario.runs() {
        let home = &scenario.homes()[run.home_index];
        assert_eq!(run.furniture.len(), home.furniture.len());
        for (a, b) in run.furniture.iter().zip(&home.furniture) {
            if !b.movable {
                assert_eq!(a.rect, b.rect, "{}: a fixed {:?} moved", run.name, b.kind);
            }
        }
    }
    let moved = |r: usize| {
        let run = &scenario.runs()[r];
        let home = &scenario.homes()[run.home_index];
        run.furniture
            .iter()
            .zip(&home.furniture)
            .filter(|(a, b)| a.rect != b.rect)
            .count()
    };
    assert!(
        (0..3).map(moved).sum::<usize>() > 0,
        "evaluation runs find some objects moved"
    );
    // The training run drives a different path through the same home as almere4.
    let (a4, a1) = (&scenario.runs()[0], &scenario.runs()[3]);
    assert_eq!((a4.home.as_str(), a1.home.as_str()), ("almere", "almere"));
    assert_ne!(a4.images[10].true_pose, a1.images[10].true_pose);
}

#[test]
fn ground_truth_noise_has_the_configured_size() {
    let mut config = HomesimConfig::tiny();
    config.runs.truncate(1);
    config.runs[0].images = Some(4000);
    config.runs[0].time_step_s = 0.1;
    config.ground_truth_noise.position_m = 0.03;
    config.ground_truth_noise.heading_deg = 1.0;
    let scenario = Scenario::generate(&config).expect("generates");
    let shots = &scenario.runs()[0].images;
    let n = shots.len() as f64;
    let var_x = shots
        .iter()
        .map(|s| (s.recorded_pose.x_m - s.true_pose.x_m).powi(2))
        .sum::<f64>()
        / n;
    let var_psi = shots
        .iter()
        .map(|s| dataset::wrap_angle(s.recorded_pose.psi_rad - s.true_pose.psi_rad).powi(2))
        .sum::<f64>()
        / n;
    // 4000 samples: the standard deviation is within a few per cent of the configured one.
    assert!((var_x.sqrt() - 0.03).abs() < 0.003, "{}", var_x.sqrt());
    assert!(
        (var_psi.sqrt() - 1f64.to_radians()).abs() < 0.1f64.to_radians(),
        "{}",
        var_psi.sqrt()
    );
}

#[test]
fn floor_plan_shows_the_home_and_the_trajectory() {
    let scenario = Scenario::generate(&quiet_tiny()).expect("generates");
    let home = &scenario.homes()[0];
    let poses: Vec<WorldPose> = scenario.runs()[0]
        .images
        .iter()
        .map(|s| s.true_pose)
        .collect();
    let img = draw_floor_plan(home, &[("almere4", &poses)]);
    let scale = homesim::FLOOR_PLAN_PX_PER_M;
    assert_eq!(
        img.width(),
        (home.footprint.width_m() * scale + 40.0).ceil() as u32
    );
    // The start of the first trajectory is marked in the first palette colour (red);
    // world y grows upwards in the picture.
    let p = poses[0];
    let x = (20.0 + p.x_m * scale) as u32;
    let y = (img.height() as f64 - 20.0 - p.y_m * scale) as u32;
    assert_eq!(img.get_pixel(x, y).0, [214, 39, 40]);
    // A wall piece is drawn dark.
    let wall = home.walls[0];
    let (wx, wy) = wall.centre_m();
    let px = img.get_pixel(
        (20.0 + wx * scale) as u32,
        (img.height() as f64 - 20.0 - wy * scale) as u32,
    );
    assert_eq!(px.0, [40, 40, 40]);
}

#[test]
fn shared_fraction_controls_furniture_bought_in_the_same_shop() {
    // Furniture from the shared pool has exactly the same dimensions in every home.
    let identical_across_homes = |fraction: f64| {
        let mut config = quiet_tiny();
        config.shared_fraction = fraction;
        // The chapter's home sizes: more furniture to compare.
        config.homes = HomesimConfig::default().homes;
        let scenario = Scenario::generate(&config).unwrap_or_else(|e| panic!("{fraction}: {e}"));
        let homes = scenario.homes();
        let mut count = 0;
        for (i, a) in homes.iter().enumerate() {
            for b in &homes[i + 1..] {
                for fa in &a.furniture {
                    count += b
                        .furniture
                        .iter()
                        .filter(|fb| {
                            // Placement adds and subtracts coordinates: compare to rounding.
                            let same = |x: f64, y: f64| (x - y).abs() < 1e-9;
                            let (a_lo, a_hi) = (
                                fa.rect.width_m().min(fa.rect.depth_m()),
                                fa.rect.width_m().max(fa.rect.depth_m()),
                            );
                            let (b_lo, b_hi) = (
                                fb.rect.width_m().min(fb.rect.depth_m()),
                                fb.rect.width_m().max(fb.rect.depth_m()),
                            );
                            fa.kind == fb.kind
                                && same(a_lo, b_lo)
                                && same(a_hi, b_hi)
                                && same(fa.z1_m, fb.z1_m)
                        })
                        .count();
                }
            }
        }
        count
    };
    assert_eq!(identical_across_homes(0.0), 0);
    let shared = identical_across_homes(1.0);
    assert!(shared >= 3, "{shared}");
}

#[test]
fn supersampling_changes_detail_not_brightness() {
    let mut config = quiet_tiny();
    config.runs.truncate(1);
    let mut mean = |ss: u32| {
        config.render.supersampling = ss;
        let scenario = Scenario::generate(&config).expect("generates");
        let img = scenario.render(0, 3);
        img.as_raw().iter().map(|&v| v as f64).sum::<f64>() / img.as_raw().len() as f64
    };
    let (one, two, four) = (mean(1), mean(2), mean(4));
    // The same scene: averaging more rays per pixel moves the mean grey by at most a few levels.
    assert!(
        (one - four).abs() < 3.0 && (two - four).abs() < 2.0,
        "{one:.2} {two:.2} {four:.2}"
    );
}
