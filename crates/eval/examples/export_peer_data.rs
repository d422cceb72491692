//! Writes the inputs of the OpenCV peer comparison (`scripts/bench_peers.py`)
//! and times OUR implementations on exactly those inputs, in this process.
//!
//! `cargo run --release -p eval --example export_peer_data -- OUTDIR [--repeats R] [--pairs P]`
//!
//! Everything is deterministic (fixed seeds); OUTDIR receives:
//!
//! * `images/*.png`: 1024×256 panoramas rendered from homesim's quick preset
//!   (`almere4` images 0, 1 and 60, `spaan1` image 0), plus, when they are
//!   in the repository, the images of the `surf/extract_1024x256` and
//!   `surf/extract_1024x256_graf` criterion benchmarks
//!   (`crates/features/tests/fixtures/bench/`).
//! * `descriptors/*.f32`: raw little-endian f32, row-major `rows × 32`: our
//!   default (`surf32`, upright) descriptors of `almere4_000` and
//!   `almere4_001` (about 30 cm apart), and two seeded sets of exactly 500
//!   unit 32-d rows built like the `match/surf32_500x500` benchmark's (seed
//!   2008; half of `b` are noisy copies of rows of `a`).
//! * `ransac/planar_n{50,200}_out50.csv` (`pair,ai,ei,aj,ej`, radians, the
//!   `pose` command's input) and `..._truth.csv` (`pair,theta,phi,inliers`):
//!   `pose::synthetic` scenes with 50 % outliers and 0.5 px bearing noise of
//!   a 1024-wide panorama, one per pair, from fixed seeds.
//! * `manifest.json`: shapes, file names, configs, and our timings (median
//!   of R timed runs after one warm-up, single thread): `features::extract`
//!   per image, `correspondences::match_descriptors` per descriptor pair (and
//!   the match count), `pose::ransac_similarity` per correspondence set
//!   (median over pairs × repeats, and the median rotation error against
//!   the ground truth).
//!
//! Our timings are taken on the files read back from OUTDIR, so that they
//! see exactly what OpenCV sees.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use correspondences::{DescriptorSet, MatchConfig, match_descriptors};
use dataset::{ImageId, PairId, RelativePose};
use features::{SurfConfig, extract, to_gray};
use homesim::{HomesimConfig, Scenario};
use pose::synthetic::{PIXEL_1024_RAD, SceneConfig, planar_pair};
use pose::{
    RansacConfig, label_rng, ransac_similarity, read_correspondences_csv, rotation_error_rad,
};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde_json::{Value, json};

/// The images of the `surf/extract_1024x256*` criterion benchmarks, copied
/// when they are in the repository (file stems under
/// `crates/features/tests/fixtures/bench/`).
const BENCH_FIXTURES: [&str; 2] = ["almere4_000_1024x256", "graf1_1024x256"];

/// Rendered images: (run index, image index) into homesim's quick preset.
const SHOTS: [(usize, usize); 4] = [(0, 0), (0, 1), (0, 60), (1, 0)];
/// The descriptor pair: indices into [`SHOTS`].
const DESCRIBED: (usize, usize) = (0, 1);
/// Seed of the random descriptor sets (the `match/surf32_500x500` bench's).
const RANDOM_DESCRIPTOR_SEED: u64 = 2008;
/// Rows of each random descriptor set.
const RANDOM_ROWS: usize = 500;
/// Descriptor length of `surf32`.
const DIM: usize = 32;
/// Run seed of the synthetic planar scenes.
const SCENE_SEED: u64 = 2026;
/// Run seed of the RANSAC RNG per pair label.
const RANSAC_SEED: u64 = 1;
/// Correspondence counts of the synthetic sets.
const SCENE_SIZES: [usize; 2] = [50, 200];
/// Share of outliers in the synthetic sets.
const OUTLIER_FRACTION: f64 = 0.5;
/// Bearing noise in pixels of a 1024-wide panorama.
const NOISE_PX: f64 = 0.5;

struct Args {
    out: PathBuf,
    repeats: usize,
    pairs: u32,
}

fn parse_args() -> Result<Args> {
    let usage = "usage: export_peer_data OUTDIR [--repeats R] [--pairs P]";
    let mut out = None;
    let mut repeats = 11;
    let mut pairs = 200;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--repeats" => {
                repeats = args.next().context(usage)?.parse().context("--repeats")?;
            }
            "--pairs" => pairs = args.next().context(usage)?.parse().context("--pairs")?,
            _ if out.is_none() && !arg.starts_with("--") => out = Some(PathBuf::from(arg)),
            _ => bail!("unexpected argument `{arg}`; {usage}"),
        }
    }
    if repeats == 0 || pairs == 0 {
        bail!("--repeats and --pairs must be at least 1");
    }
    Ok(Args {
        out: out.context(usage)?,
        repeats,
        pairs,
    })
}

/// Median of `samples` (the upper one of an even count).
fn median(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

/// Runs `f` once to warm up, then `repeats` times; the median time in ms.
fn time_ms<T>(repeats: usize, mut f: impl FnMut() -> T) -> f64 {
    std::hint::black_box(f());
    let mut samples: Vec<f64> = (0..repeats)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(&mut samples)
}

fn write_f32(path: &Path, values: &[f32]) -> Result<()> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).with_context(|| path.display().to_string())
}

fn read_f32(path: &Path) -> Result<Vec<f32>> {
    let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
    Ok(bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

fn read_png(path: &Path) -> Result<image::GrayImage> {
    let decoded = image::open(path).with_context(|| path.display().to_string())?;
    Ok(to_gray(&decoded)?)
}

/// Unit 32-d rows; half of `b` are noisy copies of rows of `a`: the
/// generator of `crates/correspondences/benches/matching.rs`, copied so that
/// these sets are the benchmark's.
fn random_descriptors(rows: usize, dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Pcg64::seed_from_u64(RANDOM_DESCRIPTOR_SEED);
    let mut uniform = move || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
    let mut unit_rows = |base: Option<&[f32]>| -> Vec<f32> {
        let mut out = Vec::with_capacity(rows * dim);
        for r in 0..rows {
            let mut row: Vec<f32> = (0..dim)
                .map(|k| match base {
                    Some(a) if r % 2 == 0 => a[((r * 7) % rows) * dim + k] + 0.05 * uniform(),
                    _ => uniform(),
                })
                .collect();
            let n = row.iter().map(|x| x * x).sum::<f32>().sqrt();
            row.iter_mut().for_each(|x| *x /= n);
            out.extend(row);
        }
        out
    };
    let a = unit_rows(None);
    let b = unit_rows(Some(&a));
    (a, b)
}

/// Renders the panoramas, writes them as PNG, times `extract` on the files
/// read back, and writes the descriptors of the [`DESCRIBED`] pair.
fn images_and_descriptors(
    out: &Path,
    repeats: usize,
    surf: &SurfConfig,
    manifest: &mut Value,
) -> Result<Vec<(String, String)>> {
    let config = HomesimConfig::quick();
    let scenario = Scenario::generate(&config)?;
    let mut files: Vec<(String, PathBuf, bool)> = Vec::new();
    for &(run, index) in &SHOTS {
        let name = format!("{}_{index:03}", scenario.runs()[run].name);
        let path = out.join("images").join(format!("{name}.png"));
        scenario
            .render(run, index)
            .save(&path)
            .with_context(|| path.display().to_string())?;
        files.push((name, path, true));
    }
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../features/tests/fixtures/bench");
    for name in BENCH_FIXTURES {
        let fixture = fixtures.join(format!("{name}.png"));
        if fixture.exists() {
            let path = out.join(format!("images/{name}.png"));
            std::fs::copy(&fixture, &path).with_context(|| fixture.display().to_string())?;
            files.push((name.to_string(), path, false));
        }
    }

    let mut images = Vec::new();
    let mut described = Vec::new();
    for (k, (name, path, homesim)) in files.iter().enumerate() {
        let image = read_png(path)?;
        let features = extract(&image, surf, true)?;
        let ms = time_ms(repeats, || extract(&image, surf, true));
        eprintln!("extract {name}: {} features, {ms:.2} ms", features.len());
        let mut entry = json!({
            "name": name,
            "file": format!("images/{name}.png"),
            "width": image.width(),
            "height": image.height(),
            "source": if *homesim { "homesim quick" } else { "features bench fixture" },
            "ours_features": features.len(),
            "ours_extract_median_ms": ms,
        });
        if *homesim {
            let (run, index) = SHOTS[k];
            let shot = &scenario.runs()[run].images[index];
            entry["run"] = json!(scenario.runs()[run].name);
            entry["index"] = json!(index);
            entry["true_pose"] = json!([
                shot.true_pose.x_m,
                shot.true_pose.y_m,
                shot.true_pose.psi_rad
            ]);
        }
        images.push(entry);
        if k == DESCRIBED.0 || k == DESCRIBED.1 {
            let file = format!("descriptors/{name}.f32");
            write_f32(&out.join(&file), features.descriptors())?;
            described.push(json!({
                "name": name,
                "file": file,
                "image": format!("images/{name}.png"),
                "rows": features.len(),
                "dim": features.dim(),
            }));
        }
    }
    manifest["homesim"] = json!({
        "preset": "quick",
        "seed": config.seed,
        "stable_hash": config.stable_hash(),
    });
    manifest["images"] = Value::Array(images);
    let mut sets = described;
    let (a, b) = random_descriptors(RANDOM_ROWS, DIM);
    for (name, values) in [("random_a", &a), ("random_b", &b)] {
        let file = format!("descriptors/{name}.f32");
        write_f32(&out.join(&file), values)?;
        sets.push(json!({
            "name": name,
            "file": file,
            "rows": RANDOM_ROWS,
            "dim": DIM,
            "seed": RANDOM_DESCRIPTOR_SEED,
        }));
    }
    manifest["descriptors"] = Value::Array(sets);
    let first = |k: usize| files[k].0.clone();
    Ok(vec![
        (first(DESCRIBED.0), first(DESCRIBED.1)),
        ("random_a".to_string(), "random_b".to_string()),
    ])
}

/// Times `match_descriptors` on each descriptor pair read back from disk.
fn matching(
    out: &Path,
    repeats: usize,
    pairs: &[(String, String)],
    config: &MatchConfig,
    manifest: &mut Value,
) -> Result<()> {
    let mut entries = Vec::new();
    for (a_name, b_name) in pairs {
        let a = read_f32(&out.join(format!("descriptors/{a_name}.f32")))?;
        let b = read_f32(&out.join(format!("descriptors/{b_name}.f32")))?;
        let sa = DescriptorSet::new(&a, DIM, None)?;
        let sb = DescriptorSet::new(&b, DIM, None)?;
        let matches = match_descriptors(&sa, &sb, config)?;
        let ms = time_ms(repeats, || match_descriptors(&sa, &sb, config));
        eprintln!(
            "match {a_name} × {b_name} ({}×{}): {} matches, {ms:.3} ms",
            sa.rows(),
            sb.rows(),
            matches.len()
        );
        entries.push(json!({
            "a": a_name,
            "b": b_name,
            "rows_a": sa.rows(),
            "rows_b": sb.rows(),
            "ours_matches": matches.len(),
            "ours_match_median_ms": ms,
        }));
    }
    manifest["matching"] = Value::Array(entries);
    Ok(())
}

/// Writes the synthetic correspondence sets and times `ransac_similarity`
/// on the CSV read back.
fn ransac(
    out: &Path,
    repeats: usize,
    pairs: u32,
    config: &RansacConfig,
    manifest: &mut Value,
) -> Result<()> {
    let mut entries = Vec::new();
    for n in SCENE_SIZES {
        let name = format!("planar_n{n}_out{:.0}", 100.0 * OUTLIER_FRACTION);
        let scene_config = SceneConfig {
            n,
            outlier_fraction: OUTLIER_FRACTION,
            noise_rad: NOISE_PX * PIXEL_1024_RAD,
            ..SceneConfig::default()
        };
        let mut corr = String::from("pair,ai,ei,aj,ej\n");
        let mut truth_csv = String::from("pair,theta,phi,inliers\n");
        let mut truths: Vec<RelativePose> = Vec::new();
        for k in 0..pairs {
            let id = PairId::new(ImageId(k), ImageId(k + pairs)).context("distinct ids")?;
            let scene = planar_pair(&scene_config, &mut pose::pair_rng(SCENE_SEED, id))?;
            for c in &scene.correspondences {
                writeln!(
                    corr,
                    "p{k},{:?},{:?},{:?},{:?}",
                    c.in_i.azimuth_rad(),
                    c.in_i.elevation_rad(),
                    c.in_j.azimuth_rad(),
                    c.in_j.elevation_rad()
                )?;
            }
            let inliers = scene.is_inlier.iter().filter(|&&b| b).count();
            writeln!(
                truth_csv,
                "p{k},{:?},{:?},{inliers}",
                scene.truth.theta_rad, scene.truth.phi_rad
            )?;
            truths.push(scene.truth);
        }
        let corr_file = format!("ransac/{name}.csv");
        let truth_file = format!("ransac/{name}_truth.csv");
        std::fs::write(out.join(&corr_file), corr)?;
        std::fs::write(out.join(&truth_file), truth_csv)?;

        let path = out.join(&corr_file);
        let groups = read_correspondences_csv(
            std::fs::File::open(&path).with_context(|| path.display().to_string())?,
        )?;
        if groups.len() != truths.len() {
            bail!(
                "{}: {} pairs read back, {} written",
                path.display(),
                groups.len(),
                truths.len()
            );
        }
        let mut times_ms = Vec::with_capacity(groups.len() * repeats);
        let mut errors = Vec::with_capacity(groups.len());
        let mut no_model = 0usize;
        for (group, truth) in groups.iter().zip(&truths) {
            let run = || {
                let mut rng = label_rng(RANSAC_SEED, &group.label);
                let c = &group.correspondences;
                ransac_similarity(c, c.len(), c.len(), config, &mut rng)
            };
            let score = run();
            for _ in 0..repeats {
                let start = Instant::now();
                std::hint::black_box(run());
                times_ms.push(start.elapsed().as_secs_f64() * 1e3);
            }
            match score.pose {
                Some(estimate) => errors.push(rotation_error_rad(&estimate, truth)),
                None => {
                    no_model += 1;
                    errors.push(std::f64::consts::PI);
                }
            }
        }
        let within = errors.iter().filter(|&&e| e < 0.01).count();
        let ms = median(&mut times_ms);
        let error = median(&mut errors);
        eprintln!(
            "ransac {name}: {} pairs, {:.2} us/pair, median rotation error {error:.5} rad, \
             {within} within 0.01 rad",
            groups.len(),
            ms * 1e3
        );
        entries.push(json!({
            "name": name,
            "correspondences": corr_file,
            "truth": truth_file,
            "pairs": groups.len(),
            "n": n,
            "outlier_fraction": OUTLIER_FRACTION,
            "noise_px_of_1024": NOISE_PX,
            "scene_seed": SCENE_SEED,
            "ours_median_ms": ms,
            "ours_median_rotation_error_rad": error,
            "ours_within_0_01_rad": within,
            "ours_no_model": no_model,
        }));
    }
    manifest["ransac"] = Value::Array(entries);
    Ok(())
}

fn main() -> Result<()> {
    let args = parse_args()?;
    for sub in ["images", "descriptors", "ransac"] {
        let dir = args.out.join(sub);
        std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
    }
    let surf = SurfConfig::default();
    let match_config = MatchConfig::default();
    let ransac_config = RansacConfig::default();
    let mut manifest = json!({
        "format": 1,
        "repeats": args.repeats,
        "timing": "median of `repeats` runs after one warm-up, one thread, this process",
        "surf_config": surf,
        "surf_wrap_horizontally": true,
        "match_config": match_config,
        "ransac_config": ransac_config,
    });
    let pairs = images_and_descriptors(&args.out, args.repeats, &surf, &mut manifest)?;
    matching(
        &args.out,
        args.repeats,
        &pairs,
        &match_config,
        &mut manifest,
    )?;
    ransac(
        &args.out,
        args.repeats,
        args.pairs,
        &ransac_config,
        &mut manifest,
    )?;
    let path = args.out.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&manifest)? + "\n")
        .with_context(|| path.display().to_string())?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
