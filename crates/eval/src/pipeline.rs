//! The main job as a straight chain of stage calls: dataset → features →
//! pairs → matching → measures (each trained on the training run, then
//! scoring its pairs) → evaluation → report.

use std::path::Path;

use anyhow::{Context, Result};

use crate::cache::Cache;
use crate::checks;
use crate::config::{self, MeasureKind};
use crate::measures::{self, Learned};
use crate::report::{self, write::ReportInputs};
use crate::stages::scoring::{self, ScoringInputs};
use crate::stages::training_stage::TrainingData;
use crate::stages::{
    PerPairTiming, StageLog, dataset_stage, evaluation, features_stage, ground_truth,
    matching_stage, realism,
};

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
    checks::reports_folder(reports_dir)?;

    // The images and their features.
    let prepared = dataset_stage::prepare(loaded, &cache, &mut log)?;
    let dataset = &prepared.dataset;
    checks::runs(dataset)?;
    let features = features_stage::extract_all(dataset, &config.features, &cache, &mut log)?;
    features_stage::print_counts(dataset, &features);
    checks::vocabulary(config, dataset, &features)?;

    // The pairs and their correspondences.
    let mut sets =
        matching_stage::pair_sets(dataset, &config.pairs, &config.fabmap_protocol, config.seed)?;
    sets.protocol.ransac_pose_seeds = config.ransac_pose_seeds(sets.evaluation.len());
    sets.print(dataset);
    let matched = |stage: &str, pairs: &[dataset::PairId], log: &mut StageLog| {
        matching_stage::match_pairs(stage, pairs, &features, &config.matching, &cache, log)
    };
    let evaluation_pairs = matched("matching (evaluation)", &sets.evaluation, &mut log)?;
    let training_pairs = matched("matching (training)", &sets.training, &mut log)?;
    let training = TrainingData::new(dataset, &training_pairs, &features, &cache);

    // Every measure: trained on the training run, then scoring its pairs.
    let mut learned = Learned::default();
    let measures = (config.measures.iter())
        .map(|&kind| measures::build(kind, config, &training, &mut learned, &mut log))
        .collect::<Result<Vec<_>>>()?;
    let inputs = ScoringInputs::new(&evaluation_pairs, &sets, dataset, &features, &cache);
    let scores = (measures.iter())
        .map(|measure| scoring::score(measure, &inputs, &mut log))
        .collect::<Result<Vec<_>>>()?;

    // The evaluation against the ground truth, and the report.
    let started = log.start();
    let truth = ground_truth::pair_truth(dataset, &sets.evaluation);
    let evaluations = (scores.iter())
        .map(|s| evaluation::evaluate(s, dataset, &truth, &config.evaluation))
        .collect::<Result<Vec<_>>>()?;
    let ransac = learned
        .ransac
        .as_ref()
        .zip(scoring::of_kind(&scores, MeasureKind::Ransac));
    let store = &evaluation_pairs.store;
    let realism = realism::compute(loaded, dataset, &features, store, &truth, ransac)?;
    let matching = matching_stage::time_matching(&sets.evaluation, &features, &config.matching);
    let out_dir = reports_dir.join(&config.name);
    let summary = report::write::write_report(&ReportInputs {
        out_dir: &out_dir,
        loaded,
        prepared: &prepared,
        features: &features,
        sets: &sets,
        truth: &truth,
        learned: &learned,
        evaluations: &evaluations,
        matching_timing: &PerPairTiming::of("matching", &matching),
        realism: &realism,
        log: &log,
    })
    .with_context(|| format!("writing the report to {}", out_dir.display()))?;
    // The report is rewritten every run (it is cheap); it does not count
    // against "everything came from the cache".
    let all_from_cache = log.all_from_cache();
    log.finish("evaluation", started, crate::stages::Provenance::Computed);
    eprintln!("report: {}", out_dir.join("index.html").display());
    let stages = log.records.into_iter().map(|r| (r.name, r.provenance));
    Ok(RunOutcome {
        report_dir: out_dir,
        all_from_cache,
        stages: stages.collect(),
        summary,
    })
}
