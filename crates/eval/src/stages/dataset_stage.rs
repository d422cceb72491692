//! The dataset stage: load a dataset folder, or render the synthetic homes
//! into a cached folder (resumable: images already written are kept).

use std::fs;
use std::path::Path;

use anyhow::{Context, Result};
use dataset::{Dataset, DatasetDescription, ImageRecord, Run};
use image::ImageEncoder;
use rayon::prelude::*;

use crate::cache::{Cache, CacheKey};
use crate::config::{DatasetSource, LoadedConfig};
use crate::progress;
use crate::stages::{Provenance, StageLog};

/// Format version of the rendered dataset folders this stage writes; what
/// the generator renders into them is versioned by
/// [`homesim::GENERATOR_VERSION`], which is part of the key.
const RENDER_VERSION: u32 = 1;

/// The dataset of a run and the key the later stages build on.
pub struct PreparedDataset {
    /// The loaded, validated dataset.
    pub dataset: Dataset,
    /// The generator scenario, for synthetic datasets (floor plans for the report).
    pub scenario: Option<homesim::Scenario>,
}

/// Loads or renders the dataset of a configuration, with the training runs
/// of `[training]`'s dataset in place of its own when there is one.
pub fn prepare(
    loaded: &LoadedConfig,
    cache: &Cache,
    log: &mut StageLog,
) -> Result<PreparedDataset> {
    let started = log.start();
    let main = load_source(&loaded.config.dataset, loaded, cache)?;
    let (dataset, rendered, total) = match &loaded.config.training {
        None => (main.dataset, main.rendered, main.total),
        Some(source) => {
            let training = load_source(source, loaded, cache)?;
            eprintln!(
                "training: the training runs of {} in place of {}'s own",
                training.dataset.name, main.dataset.name
            );
            let merged = main
                .dataset
                .with_training_from(&training.dataset)
                .context("taking the training runs of [training]'s dataset")?;
            (
                merged,
                main.rendered + training.rendered,
                main.total + training.total,
            )
        }
    };
    warn_about(&dataset);
    log.finish("dataset", started, Provenance::of_counts(rendered, total));
    Ok(PreparedDataset {
        dataset,
        scenario: main.scenario,
    })
}

/// A dataset loaded from its folder or rendered into the cache.
struct Source {
    dataset: Dataset,
    scenario: Option<homesim::Scenario>,
    /// Images rendered in this run, of `total`.
    rendered: u64,
    total: u64,
}

fn load_source(source: &DatasetSource, loaded: &LoadedConfig, cache: &Cache) -> Result<Source> {
    if let Some(folder) = loaded.folder_of(source) {
        let dataset = Dataset::load(&folder)
            .with_context(|| format!("loading the dataset in {}", folder.display()))?;
        let total = dataset.images.len() as u64;
        return Ok(Source {
            dataset,
            scenario: None,
            rendered: 0,
            total,
        });
    }
    let config = loaded
        .homesim_of(source)?
        .expect("a dataset is either a folder or synthetic");
    let key = CacheKey::new(
        "homesim",
        RENDER_VERSION,
        &(&config, homesim::GENERATOR_VERSION),
        &[],
    );
    let dir = cache.entry_dir("datasets", &key)?;
    let scenario =
        homesim::Scenario::generate(&config).context("generating the synthetic homes")?;
    let rendered = render_missing(&scenario, &dir)?;
    let dataset = Dataset::load(&dir)
        .with_context(|| format!("loading the rendered dataset {}", dir.display()))?;
    let total = dataset.images.len() as u64;
    Ok(Source {
        dataset,
        scenario: Some(scenario),
        rendered,
        total,
    })
}

/// Tells the user what in a dataset folder may not be what they meant.
fn warn_about(dataset: &Dataset) {
    if !dataset.ignored_columns.is_empty() {
        eprintln!(
            "warning: {}: ignoring the columns {:?} (the format reads {})",
            dataset.image_table.display(),
            dataset.ignored_columns,
            dataset::IMAGE_TABLE_COLUMNS.join(", ")
        );
    }
    if let Some(view) = &dataset.view {
        let (width, height) = dataset.file_camera.size();
        let (band_width, band_height) = dataset.camera.size();
        eprintln!(
            "camera: {width}x{height} images read as a {band_width}x{band_height} panorama ({}x{} samples per pixel, {:.1}% of it inside the camera's view)",
            view.supersampling(),
            view.supersampling(),
            100.0 * view.coverage()
        );
        if view.coverage() < 0.99 {
            eprintln!(
                "warning: {:.1}% of the panorama lies outside the camera's view or mask and repeats its column's nearest seen pixel; narrow [camera.panorama]'s elevations",
                100.0 * (1.0 - view.coverage())
            );
        }
    }
    let shared = dataset.files_in_both_roles();
    if !shared.is_empty() {
        eprintln!(
            "warning: {} image files are in a training run and in an evaluation run (e.g. {}): the LUT, the RANSAC threshold and the FAB-MAP vocabulary learn from the images they are evaluated on, and the LUT's poses for those pairs are memorised, not estimated; [training] can name another dataset to learn from",
            shared.len(),
            shared[0].display()
        );
    }
}

fn image_path(run: &str, index: usize) -> String {
    format!("images/{run}/{index:05}.png")
}

/// The file that lists every rendered image with its BLAKE3 hash.
const MANIFEST: &str = "images.blake3";

/// The images of `dir` whose content matches the manifest; a damaged one
/// is named and removed (to be rendered again).
fn verified_images(dir: &Path) -> Result<std::collections::HashSet<String>> {
    let manifest = dir.join(MANIFEST);
    let text = match fs::read_to_string(&manifest) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", manifest.display())),
    };
    let listed: Vec<(&str, &str)> = text
        .lines()
        .filter_map(|line| line.split_once("  "))
        .collect();
    let checked: Vec<Option<String>> = listed
        .par_iter()
        .map(|&(hash, path)| {
            let file = dir.join(path);
            match fs::read(&file) {
                Ok(bytes) if blake3::hash(&bytes).to_hex().as_str() == hash => {
                    Some(path.to_string())
                }
                Ok(_) => {
                    eprintln!(
                        "warning: rendering again the damaged image {}",
                        file.display()
                    );
                    let _ = fs::remove_file(&file);
                    None
                }
                Err(_) => None,
            }
        })
        .collect();
    Ok(checked.into_iter().flatten().collect())
}

/// Writes the manifest of every image of `records` (each on disk).
fn write_manifest(dir: &Path, records: &[ImageRecord]) -> Result<()> {
    let lines: Vec<String> = records
        .par_iter()
        .map(|record| -> Result<String> {
            let file = dir.join(&record.path);
            let bytes = fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            Ok(format!(
                "{}  {}\n",
                blake3::hash(&bytes).to_hex(),
                record.path
            ))
        })
        .collect::<Result<_>>()?;
    dataset::write_atomic(&dir.join(MANIFEST), lines.concat().as_bytes())?;
    Ok(())
}

/// Renders every image not on disk or not matching the manifest of
/// earlier renders, then writes the manifest, the image table and the
/// description (last, so a folder with a `dataset.toml` is complete).
/// Returns how many images were rendered.
fn render_missing(scenario: &homesim::Scenario, dir: &Path) -> Result<u64> {
    let verified = verified_images(dir)?;
    let mut jobs = Vec::new();
    let mut runs = Vec::new();
    let mut records = Vec::new();
    for (run_index, run) in scenario.runs().iter().enumerate() {
        fs::create_dir_all(dir.join("images").join(&run.name))
            .with_context(|| format!("creating the image folder in {}", dir.display()))?;
        runs.push(Run {
            name: run.name.clone(),
            home: run.home.clone(),
            role: run.role,
        });
        for (k, shot) in run.images.iter().enumerate() {
            let path = image_path(&run.name, k);
            if !verified.contains(&path) {
                jobs.push((run_index, k, path.clone()));
            }
            records.push(ImageRecord {
                path,
                run: run_index,
                room: shot.room.clone(),
                t_s: shot.t_s,
                pose: shot.recorded_pose,
            });
        }
    }
    let rendered = jobs.len() as u64;
    if rendered > 0 {
        let bar = progress::bar("rendering", rendered, "images");
        jobs.par_iter()
            .try_for_each(|(run, k, path)| -> Result<()> {
                let image = scenario.render(*run, *k);
                let mut png = Vec::new();
                image::codecs::png::PngEncoder::new_with_quality(
                    &mut png,
                    image::codecs::png::CompressionType::Fast,
                    image::codecs::png::FilterType::Sub,
                )
                .write_image(
                    image.as_raw(),
                    image.width(),
                    image.height(),
                    image::ExtendedColorType::L8,
                )
                .context("encoding a rendered image")?;
                dataset::write_atomic(&dir.join(path), &png)?;
                bar.inc(1);
                Ok(())
            })?;
        bar.finish_and_clear();
    }
    write_manifest(dir, &records)?;
    // The description and the table are rewritten every time (they are
    // small and follow from the scenario), so a damaged one never loses
    // images.
    {
        let description = DatasetDescription {
            name: format!(
                "homesim-{}",
                dir.file_name()
                    .map(|n| n.to_string_lossy())
                    .unwrap_or_default()
            ),
            image_table: dataset::format::DEFAULT_IMAGE_TABLE.into(),
            camera: dataset::CameraDescription::Equirectangular(
                dataset::EquirectangularDescription::from_model(scenario.camera(), [0.0, 0.0]),
            ),
            runs,
        };
        dataset::write_description(dir, &description, &records)?;
    }
    Ok(rendered)
}
