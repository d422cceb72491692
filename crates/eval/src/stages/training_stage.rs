//! What is learned on the training run: the LUT tables (Eq. 4.3–4.5, SPEC
//! §4.3) and the RANSAC threshold c (SPEC §4.2: chosen on the training run
//! only, never on the evaluation homes).

use anyhow::{Context, Result};
use correspondences::CorrespondenceStore;
use dataset::{BearingPair, Dataset, PairId};
use rayon::prelude::*;

use crate::cache::{Blob, Cache, CacheKey, read_blob, write_blob};
use crate::config::RansacSection;
use crate::progress;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::scoring::{LutMeasure, PairInput, bin_keypoints, matches_of, pair_truth};
use crate::stages::{Provenance, StageLog};

/// Format version of the cached tables and sweeps (2: the `lut` crate's
/// 8-bit table, its file format 2).
const TRAINING_VERSION: u32 = 2;

/// Pairs per parallel training chunk; the result does not depend on it
/// (integer counts), only the memory: one N³ count table per chunk in flight.
const TRAINING_CHUNK: usize = 4096;

/// What the training stages read: the training run's matches and features.
pub struct TrainingData<'a> {
    /// The dataset (ground-truth poses).
    pub dataset: &'a Dataset,
    /// The matches of every training pair.
    pub store: &'a CorrespondenceStore,
    /// A key over the store's content.
    pub store_key: &'a CacheKey,
    /// Every image's features.
    pub features: &'a ImageFeatures,
    /// Where results are cached.
    pub cache: &'a Cache,
}

/// Trains (or loads) the LUT of `config` on every ordered training pair.
pub fn train_lut(
    config: &lut::LutConfig,
    data: &TrainingData<'_>,
    log: &mut StageLog,
) -> Result<LutMeasure> {
    let TrainingData {
        dataset,
        store,
        store_key,
        features,
        cache,
    } = *data;
    let started = log.start();
    let stage = format!("LUT{} training", config.n_bins);
    let key = CacheKey::new("lut", TRAINING_VERSION, config, &[store_key]);
    let path = cache.entry_dir("lut", &key)?.join("table.lut");
    let training_hash = lut::TrainingSetHash(store_key.digest());
    let loaded = match std::fs::read(&path) {
        Ok(bytes) => match lut::LutTable::from_bytes(&bytes)
            .and_then(|t| t.check_matches(config, &training_hash).map(|()| t))
        {
            Ok(table) => Some(table),
            Err(why) => {
                eprintln!(
                    "warning: retraining, the cached table {} is unusable ({why})",
                    path.display()
                );
                None
            }
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let (table, provenance) = match loaded {
        Some(table) => (table, Provenance::FromCache),
        None => {
            let table = train(config, dataset, store, features, training_hash, &stage)?;
            dataset::write_atomic(&path, &table.to_bytes())?;
            (table, Provenance::Computed)
        }
    };
    let measure = LutMeasure::new(table, key, features)?;
    log.finish(&stage, started, provenance);
    Ok(measure)
}

fn train(
    config: &lut::LutConfig,
    dataset: &Dataset,
    store: &CorrespondenceStore,
    features: &ImageFeatures,
    training_hash: lut::TrainingSetHash,
    stage: &str,
) -> Result<lut::LutTable> {
    let binning = lut::LutBinning::new(config)?;
    let keypoint_bins = bin_keypoints(&binning, features)?;
    let pairs = store.pairs();
    let truth = pair_truth(dataset, pairs);
    let bar = progress::bar(stage, pairs.len() as u64, "pairs");
    let chunks: Vec<lut::LutTrainer> = (0..pairs.len())
        .collect::<Vec<_>>()
        .par_chunks(TRAINING_CHUNK)
        .map(|chunk| -> Result<lut::LutTrainer> {
            let mut trainer = lut::LutTrainer::new(config)?;
            let (mut forward, mut backward) = (Vec::new(), Vec::new());
            for &k in chunk {
                bar.inc(1);
                if truth[k].baseline_m < config.min_baseline_m {
                    continue;
                }
                let matches = matches_of(store, k)?;
                let (lo, hi) = (pairs[k].lo().index(), pairs[k].hi().index());
                forward.clear();
                backward.clear();
                for m in &matches {
                    let (bi, bj) = (
                        &keypoint_bins[lo][m.i as usize],
                        &keypoint_bins[hi][m.j as usize],
                    );
                    forward.push(binning.correspondence(bi, bj));
                    backward.push(binning.correspondence(bj, bi));
                }
                // Both orders of the pair (SPEC §4.3: every ordered pair).
                let (pose_lo, pose_hi) = (
                    dataset.camera_pose(pairs[k].lo()),
                    dataset.camera_pose(pairs[k].hi()),
                );
                trainer.add_pair(
                    &forward,
                    dataset::RelativePose::from_world(&pose_lo, &pose_hi),
                )?;
                trainer.add_pair(
                    &backward,
                    dataset::RelativePose::from_world(&pose_hi, &pose_lo),
                )?;
            }
            Ok(trainer)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let mut chunks = chunks.into_iter();
    let mut total = chunks
        .next()
        .map_or_else(|| lut::LutTrainer::new(config), Ok)?;
    for trainer in chunks {
        total.merge(trainer)?;
    }
    Ok(total.finish(training_hash))
}

/// The threshold sweep's result as stored in the cache and the summary.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SweepResult {
    /// The chosen c, radians.
    pub chosen_rad: f64,
    /// One row per candidate: c (rad), median and mean rotation error
    /// (rad), inlier ratio, pairs without a model.
    pub rows: Vec<SweepRow>,
    /// Training pairs in the sweep.
    pub pairs: usize,
}

/// One candidate of the sweep.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SweepRow {
    /// The candidate c, radians.
    pub threshold_rad: f64,
    /// Median rotation error of the estimates, radians.
    pub median_rotation_error_rad: f64,
    /// Mean rotation error, radians.
    pub mean_rotation_error_rad: f64,
    /// Inliers over correspondences, over all swept pairs.
    pub inlier_ratio: f64,
}

/// Chooses the RANSAC threshold on training pairs a short distance apart
/// (where views overlap, so the ground-truth pose is what the matches show),
/// or keeps the configured one when no candidates are given.
pub fn choose_threshold(
    section: &RansacSection,
    azimuth_step_rad: f64,
    seed: u64,
    data: &TrainingData<'_>,
    log: &mut StageLog,
) -> Result<Option<SweepResult>> {
    let TrainingData {
        dataset,
        store,
        store_key,
        features,
        cache,
    } = *data;
    if section.sweep_thresholds_px.is_empty() {
        return Ok(None);
    }
    let started = log.start();
    let key = CacheKey::new(
        "ransac-sweep",
        TRAINING_VERSION,
        &(section, azimuth_step_rad, seed),
        &[store_key],
    );
    let path = cache.entry_dir("ransac-sweep", &key)?.join("sweep.json");
    if let Blob::Valid(bytes) = read_blob(&path)?
        && let Ok(result) = serde_json::from_slice::<SweepResult>(&bytes)
    {
        log.finish("RANSAC sweep", started, Provenance::FromCache);
        return Ok(Some(result));
    }
    let pairs = store.pairs();
    let truth = pair_truth(dataset, pairs);
    let near: Vec<usize> = (0..pairs.len())
        .filter(|&k| {
            truth[k].baseline_m <= section.sweep_max_baseline_m && truth[k].baseline_m >= 0.05
        })
        .collect();
    let step = (near.len() / section.sweep_max_pairs.max(1)).max(1);
    let mut training = Vec::new();
    for &k in near.iter().step_by(step).take(section.sweep_max_pairs) {
        let matches = matches_of(store, k)?;
        let input = PairInput {
            pair: pairs[k],
            matches: &matches,
            features,
        };
        let mut correspondences: Vec<BearingPair> = Vec::new();
        input.bearing_pairs_into(&mut correspondences);
        training.push(pose::TrainingPair {
            pair: pairs[k],
            correspondences,
            truth: truth[k].pose,
        });
    }
    let candidates: Vec<f64> = section
        .sweep_thresholds_px
        .iter()
        .map(|px| px * azimuth_step_rad)
        .collect();
    let sweep = pose::sweep_threshold(&training, &candidates, &section.estimator, seed)
        .context("sweeping the RANSAC threshold")?;
    let result = SweepResult {
        chosen_rad: sweep.chosen_threshold_rad(),
        rows: sweep
            .rows
            .iter()
            .map(|r| SweepRow {
                threshold_rad: r.threshold_rad,
                median_rotation_error_rad: r.median_rotation_error_rad,
                mean_rotation_error_rad: r.mean_rotation_error_rad,
                inlier_ratio: r.inlier_ratio,
            })
            .collect(),
        pairs: training.len(),
    };
    write_blob(&path, &serde_json::to_vec(&result)?)?;
    log.finish("RANSAC sweep", started, Provenance::Computed);
    Ok(Some(result))
}

/// The training pair 0.3–1.0 m apart with the most matches, for the LUT
/// heat map of the report.
pub fn heat_map_pair(dataset: &Dataset, store: &CorrespondenceStore) -> Option<(usize, PairId)> {
    let pairs = store.pairs();
    let truth = pair_truth(dataset, pairs);
    (0..pairs.len())
        .filter(|&k| (0.3..=1.0).contains(&truth[k].baseline_m))
        .max_by_key(|&k| store.get(k as u64).map_or(0, |m| m.len()))
        .map(|k| (k, pairs[k]))
}
