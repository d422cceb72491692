//! The main job as a straight chain of stage calls: dataset → features →
//! pairs → matching → training (LUT tables, RANSAC threshold) → measures →
//! FAB-MAP → evaluation → report.

use std::path::Path;

use anyhow::{Context, Result};
use dataset::{Dataset, RunRole};

use crate::cache::{Cache, CacheKey};
use crate::config::{self, MeasureKind};
use crate::report::{self, write::EvaluatedMeasure};
use crate::stages::features_stage::ImageFeatures;
use crate::stages::scoring::{self, FeaturesMeasure, MeasureScores, PairMeasure, RansacMeasure};
use crate::stages::{
    StageLog, dataset_stage, fabmap_stage, features_stage, matching_stage, realism, training_stage,
};

/// Pairs timed per measure for Table 4.3.
const TIMED_PAIRS: usize = 2000;

/// What a run did.
#[derive(Debug)]
pub struct RunOutcome {
    /// The report folder.
    pub report_dir: std::path::PathBuf,
    /// Whether every stage came from the cache.
    pub all_from_cache: bool,
    /// Each stage's name and provenance.
    pub stages: Vec<(String, crate::stages::Provenance)>,
    /// What `summary.json` holds.
    pub summary: report::Summary,
}

/// Runs the whole experiment of a configuration file and writes its report
/// to `<reports_dir>/<name>/` (a seed sweep is run by [`crate::sweep::run`]).
pub fn run(config_path: &Path, cache_dir: &Path, reports_dir: &Path) -> Result<RunOutcome> {
    let loaded = config::load(config_path)?;
    if loaded.config.sweep.is_some() {
        anyhow::bail!(
            "{}: this configuration is a seed sweep ([sweep]); run it with `eval {}`",
            config_path.display(),
            config_path.display()
        );
    }
    run_loaded(&loaded, cache_dir, reports_dir)
}

/// [`run`] on a loaded configuration.
pub fn run_loaded(
    loaded: &config::LoadedConfig,
    cache_dir: &Path,
    reports_dir: &Path,
) -> Result<RunOutcome> {
    let config = &loaded.config;
    let cache = Cache::open(cache_dir)?;
    let mut log = StageLog::default();

    check_reports_folder(reports_dir)?;
    let prepared = dataset_stage::prepare(loaded, &cache, &mut log)?;
    let dataset = &prepared.dataset;
    check_runs(dataset)?;
    let features = features_stage::extract_all(dataset, &config.features, &cache, &mut log)?;
    print_dataset(dataset, &features);
    check_vocabulary(config, dataset, &features)?;

    let mut sets =
        matching_stage::pair_sets(dataset, &config.pairs, &config.fabmap_protocol, config.seed)?;
    eprintln!(
        "pairs: {} evaluation (of {} images), {} training, FAB-MAP sequence of {} images",
        sets.evaluation.len(),
        (0..dataset.runs.len())
            .filter(|&r| dataset.runs[r].role == RunRole::Evaluation)
            .map(|r| dataset.run_images(r).len())
            .sum::<usize>(),
        sets.training.len(),
        sets.fabmap_sequence.len()
    );
    let evaluation_store = matching_stage::match_pairs(
        "matching (evaluation)",
        &sets.evaluation,
        &features,
        &config.matching,
        &cache,
        &mut log,
    )?;
    let evaluation_key = store_key(&features, &config.matching, &sets.evaluation);
    let training_store = matching_stage::match_pairs(
        "matching (training)",
        &sets.training,
        &features,
        &config.matching,
        &cache,
        &mut log,
    )?;
    // What the training stages learn from: the training pairs' matches and
    // the ground truth of their images, so that an edited pose retrains.
    let training_key = CacheKey::new(
        "training-set",
        1,
        &(),
        &[
            &store_key(&features, &config.matching, &sets.training),
            &ground_truth_key(dataset, &sets.training),
        ],
    );
    let training = training_stage::TrainingData {
        dataset,
        store: &training_store,
        store_key: &training_key,
        features: &features,
        cache: &cache,
    };

    let mut measures: Vec<Box<dyn PairMeasure>> = Vec::new();
    let mut ransac = None;
    let mut sweep = None;
    let mut tables: Vec<(lut::LutTable, String)> = Vec::new();
    for kind in &config.measures {
        match *kind {
            MeasureKind::Features => measures.push(Box::new(FeaturesMeasure)),
            MeasureKind::Ransac => {
                sweep = training_stage::choose_threshold(
                    &config.ransac,
                    dataset.camera.pixel_angle_rad(),
                    config.seed,
                    &training,
                    &mut log,
                )?;
                let mut estimator = config.ransac.estimator.clone();
                if let Some(sweep) = &sweep {
                    estimator.threshold_rad = sweep.chosen_rad;
                }
                let measure = RansacMeasure {
                    config: estimator,
                    seed: config.seed,
                };
                ransac = Some(measure.clone());
                measures.push(Box::new(measure));
            }
            MeasureKind::Lut { bins, posterior } => {
                let measure =
                    training_stage::lut_measure(config, bins, posterior, &training, &mut log)?;
                if tables.iter().all(|(t, _)| t.n_bins() != bins) {
                    let file = training_stage::lut_table_file(&measure.table_key);
                    eprintln!(
                        "LUT{bins} table (for `eval pose --lut`): {}",
                        cache_dir.join(&file).display()
                    );
                    tables.push((measure.table.clone(), file));
                }
                measures.push(Box::new(measure));
            }
            MeasureKind::Fabmap => {}
        }
    }

    let score = |measure: &dyn PairMeasure, log: &mut StageLog| {
        scoring::score_all(
            measure,
            &evaluation_store,
            &evaluation_key,
            &features,
            &cache,
            log,
        )
    };
    let mut scores: Vec<MeasureScores> = Vec::new();
    for measure in &measures {
        scores.push(score(measure.as_ref(), &mut log)?);
    }
    // RANSAC's pose again under more seeds, for the pose table's spread.
    let mut ransac_reseeded = Vec::new();
    if let Some(measure) = &ransac {
        sets.protocol.ransac_pose_seeds =
            config.ransac.pose_seeds_for(sets.evaluation.len() as u64);
        for k in 1..sets.protocol.ransac_pose_seeds as u64 {
            let reseeded = RansacMeasure {
                seed: measure.seed.wrapping_add(k),
                ..measure.clone()
            };
            ransac_reseeded.push(score(&reseeded, &mut log)?);
        }
    }
    let fabmap = if config.measures.contains(&MeasureKind::Fabmap) {
        Some(fabmap_stage::run(
            &config.fabmap,
            &config.fabmap_protocol,
            dataset,
            &sets.fabmap_sequence,
            &features,
            &cache,
            &mut log,
        )?)
    } else {
        None
    };

    let started = log.start();
    let truth = scoring::pair_truth(dataset, &sets.evaluation);
    let homes = scoring::home_names(dataset);
    let ransac_scores = config
        .measures
        .iter()
        .filter(|k| **k != MeasureKind::Fabmap)
        .position(|k| *k == MeasureKind::Ransac)
        .map(|i| scores[i].scores.as_slice());
    let generator = loaded.homesim()?;
    let control = generator.as_ref().map(|generator| realism::Control {
        generator,
        surf: &config.features,
        matching: &config.matching,
        ransac: ransac.as_ref(),
    });
    let realism = realism::compute(
        dataset,
        &features,
        &homes,
        &evaluation_store,
        &truth,
        ransac_scores,
        control.as_ref(),
    )?;
    let evaluated: Vec<EvaluatedMeasure> = scores
        .iter()
        .map(|s| {
            let reseeded: &[MeasureScores] = if s.label == RansacMeasure::LABEL {
                &ransac_reseeded
            } else {
                &[]
            };
            EvaluatedMeasure::from_pairwise(s, &truth, &homes, &config.evaluation, reseeded)
        })
        .chain(
            fabmap
                .as_ref()
                .map(|f| EvaluatedMeasure::from_fabmap(f, dataset, &config.evaluation)),
        )
        .collect::<Result<_>>()?;
    let mut timings = vec![report::tables::PerPairTiming::of(
        "matching",
        &matching_stage::time_matching(&sets.evaluation, &features, &config.matching, TIMED_PAIRS),
    )];
    for measure in &measures {
        let times =
            scoring::time_measure(measure.as_ref(), &evaluation_store, &features, TIMED_PAIRS)?;
        timings.push(report::tables::PerPairTiming::of(&measure.label(), &times));
    }
    if let Some(f) = &fabmap {
        timings.push(report::tables::PerPairTiming::of(
            "FAB-MAP query",
            &f.query_times_us,
        ));
    }
    let heat_map = training_stage::heat_map_pair(dataset, &training_store)
        .zip(tables.first().map(|(table, _)| table))
        .map(|((k, pair), table)| -> Result<report::write::HeatMap> {
            let matches = scoring::matches_of(&training_store, k)?;
            report::write::HeatMap::of(table, pair, &matches, &features, dataset)
        })
        .transpose()?;
    let out_dir = reports_dir.join(&config.name);
    let summary = report::write::write_report(&report::write::ReportInputs {
        out_dir: &out_dir,
        loaded,
        prepared: &prepared,
        features: &features,
        homes: &homes,
        truth: &truth,
        evaluated: &evaluated,
        sweep: sweep.as_ref(),
        training_pairs: sets.training.len() as u64,
        protocol: &sets.protocol,
        ransac: ransac.as_ref(),
        timings: &timings,
        heat_map: heat_map.as_ref(),
        log: &log,
        realism: &realism,
        lut_tables: &tables
            .iter()
            .map(|(t, file)| report::LutTableSummary {
                n_bins: t.n_bins(),
                file: file.clone(),
                occupancy: t.occupancy(),
            })
            .collect::<Vec<_>>(),
    })
    .with_context(|| format!("writing the report to {}", out_dir.display()))?;
    // The report is rewritten every run (it is cheap); it does not count
    // against "everything came from the cache".
    let all_from_cache = log.all_from_cache();
    log.finish("evaluation", started, crate::stages::Provenance::Computed);
    eprintln!("report: {}", out_dir.join("index.html").display());
    Ok(RunOutcome {
        report_dir: out_dir,
        all_from_cache,
        stages: log
            .records
            .iter()
            .map(|r| (r.name.clone(), r.provenance))
            .collect(),
        summary,
    })
}

fn store_key(
    features: &ImageFeatures,
    config: &correspondences::MatchConfig,
    pairs: &[dataset::PairId],
) -> CacheKey {
    CacheKey::of_bytes(&matching_stage::store_key(features, config, pairs).digest())
}

/// Fails at once, before any stage, when the reports folder cannot be
/// written (a run would otherwise fail at its very end).
fn check_reports_folder(reports_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(reports_dir)
        .with_context(|| format!("creating the reports folder {}", reports_dir.display()))?;
    let probe = reports_dir.join(format!(".write-test-{}.tmp", std::process::id()));
    std::fs::write(&probe, b"").with_context(|| {
        format!(
            "the reports folder {} is not writable",
            reports_dir.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Fails before the features when the dataset cannot be evaluated: no
/// training run with two images, or no evaluation run.
fn check_runs(dataset: &Dataset) -> Result<()> {
    let images_of = |role: RunRole| -> usize {
        (0..dataset.runs.len())
            .filter(|&r| dataset.runs[r].role == role)
            .map(|r| dataset.run_images(r).len())
            .max()
            .unwrap_or(0)
    };
    if images_of(RunRole::Training) < 2 {
        anyhow::bail!(
            "{}: the dataset needs a training run with at least two images (role = \"training\" in dataset.toml), or [training] naming a dataset that has one",
            dataset.root.display()
        );
    }
    if images_of(RunRole::Evaluation) == 0 {
        anyhow::bail!(
            "{}: the dataset has no evaluation run",
            dataset.root.display()
        );
    }
    Ok(())
}

/// Fails before matching when FAB-MAP's k-means vocabulary asks for more
/// words than the training images have descriptors.
fn check_vocabulary(
    config: &config::EvalConfig,
    dataset: &Dataset,
    features: &ImageFeatures,
) -> Result<()> {
    let fabmap::VocabularyConfig::KMeans { k, .. } = config.fabmap.vocabulary else {
        return Ok(());
    };
    if !config.measures.contains(&MeasureKind::Fabmap) {
        return Ok(());
    }
    let available: usize = (0..dataset.runs.len())
        .filter(|&r| dataset.runs[r].role == RunRole::Training)
        .flat_map(|r| dataset.run_images(r))
        .map(|id| features.per_image[id.index()].len())
        .sum();
    let usable = available.min(config.fabmap_protocol.vocabulary_descriptors);
    if usable < k {
        anyhow::bail!(
            "fabmap.vocabulary.k = {k} words, but the training images give {usable} descriptors to cluster; lower k"
        );
    }
    Ok(())
}

/// A key over the ground truth of the images of `pairs`: each one's camera
/// pose, home and room.
fn ground_truth_key(dataset: &Dataset, pairs: &[dataset::PairId]) -> CacheKey {
    let mut images: Vec<dataset::ImageId> = pairs.iter().flat_map(|p| [p.lo(), p.hi()]).collect();
    images.sort_unstable();
    images.dedup();
    #[derive(serde::Serialize)]
    struct Truth<'a> {
        image: u32,
        pose: (f64, f64, f64),
        home: &'a str,
        room: Option<&'a str>,
    }
    let truth: Vec<Truth<'_>> = images
        .iter()
        .map(|&id| {
            let pose = dataset.camera_pose(id);
            Truth {
                image: id.0,
                pose: (pose.x_m, pose.y_m, pose.psi_rad),
                home: dataset.home_of(id),
                room: dataset.images[id.index()].room.as_deref(),
            }
        })
        .collect();
    CacheKey::new("ground-truth", 1, &truth, &[])
}

/// Prints images and features per run.
fn print_dataset(dataset: &Dataset, features: &ImageFeatures) {
    eprintln!("dataset {}: {} images", dataset.name, dataset.images.len());
    for (r, run) in dataset.runs.iter().enumerate() {
        let images = dataset.run_images(r);
        let counts: Vec<usize> = images
            .iter()
            .map(|i| features.per_image[i.index()].len())
            .collect();
        let mean = counts.iter().sum::<usize>() as f64 / counts.len().max(1) as f64;
        eprintln!(
            "  run {:<12} home {:<10} {:<10} {:>5} images, features per image: mean {:.0}, min {}, max {}",
            run.name,
            run.home,
            format!("{:?}", run.role).to_lowercase(),
            images.len(),
            mean,
            counts.iter().min().copied().unwrap_or(0),
            counts.iter().max().copied().unwrap_or(0)
        );
    }
}
