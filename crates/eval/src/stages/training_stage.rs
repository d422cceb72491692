//! What is learned on the training run: the LUT tables (Eq. 4.3–4.5,
//! docs/design.md §4.3), the same-place models (docs/measures.md) and the
//! RANSAC threshold c (docs/design.md §4.2: chosen on the training run only,
//! never on the evaluation homes).

use anyhow::{Context, Result};
use correspondences::CorrespondenceStore;
use correspondences::Match;
use dataset::{BearingPair, Dataset, PairId};
use rayon::prelude::*;

use crate::cache::{Cache, CacheKey, get_or_compute};
use crate::config::LutPosterior;
use crate::config::RansacSection;
use crate::measures::PairInput;
use crate::measures::lut::{LutMeasure, LutSimilarity, bin_keypoints};
use crate::progress;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::ground_truth::{self, PairTruth, pair_truth};
use crate::stages::matching_stage::{MatchedPairs, matches_of};
use crate::stages::{Provenance, StageLog};

/// Version of the cached RANSAC sweep's selection (the estimator's own
/// version, `pose::ESTIMATOR_VERSION`, is in its key too).
const SWEEP_VERSION: u32 = 3;

/// Version of the same-place training (its samples, fit and held-out
/// weights) on top of the `lut` crate's (`lut::ALGORITHM_VERSION`, in the
/// key too); its scores are keyed by the model's content.
const SAME_PLACE_VERSION: u32 = 1;

/// What the training stages read: the training run's matches and features.
pub struct TrainingData<'a> {
    /// The dataset (ground-truth poses).
    pub dataset: &'a Dataset,
    /// The matches of every training pair.
    pub store: &'a CorrespondenceStore,
    /// What everything learned depends on: the training pairs' matches and
    /// the ground truth of their images (an edited pose retrains).
    pub store_key: CacheKey,
    /// Every image's features.
    pub features: &'a ImageFeatures,
    /// Where results are cached.
    pub cache: &'a Cache,
}

impl<'a> TrainingData<'a> {
    /// What the training stages learn from `training`'s matches.
    pub fn new(
        dataset: &'a Dataset,
        training: &'a MatchedPairs,
        features: &'a ImageFeatures,
        cache: &'a Cache,
    ) -> Self {
        let truth = ground_truth::key(dataset, training.store.pairs());
        Self {
            dataset,
            store: &training.store,
            store_key: CacheKey::new("training-set", 1, &(), &[&training.key, &truth]),
            features,
            cache,
        }
    }
}

/// The LUT measure `LUT<bins>` with `posterior`: its table trained (or
/// loaded), and for the same-place probability its model.
pub fn lut_measure(
    config: &crate::config::EvalConfig,
    bins: u16,
    posterior: LutPosterior,
    data: &TrainingData<'_>,
    log: &mut StageLog,
) -> Result<LutMeasure> {
    let lut_config = lut::LutConfig {
        n_bins: bins,
        ..config.lut
    };
    let (table, table_key) = train_lut(&lut_config, data, log)?;
    let posteriors = &config.lut_posteriors;
    let similarity = match posterior {
        LutPosterior::BestBin => LutSimilarity::BestBin,
        LutPosterior::BestRotation => LutSimilarity::BestRotation,
        LutPosterior::RotationWindow => LutSimilarity::RotationWindow {
            half_width_rad: posteriors.rotation_window_rad,
        },
        LutPosterior::SamePlace => {
            let (model, model_key) = train_same_place(
                (&table, &table_key),
                &config.evaluation,
                posteriors.chance_alpha,
                data,
                log,
            )?;
            LutSimilarity::SamePlace {
                model: Box::new(model),
                model_key,
                prior: posteriors.same_place_prior,
            }
        }
    };
    LutMeasure::new(table, table_key, similarity, data.features)
}

/// Where the LUT table of a key lives, relative to the cache folder (what
/// `eval pose --lut` reads).
pub fn lut_table_file(key: &CacheKey) -> String {
    format!("lut/{key}/table.lut")
}

/// Trains (or loads) the LUT of `config` on every ordered training pair;
/// the table and a key over its content.
fn train_lut(
    config: &lut::LutConfig,
    data: &TrainingData<'_>,
    log: &mut StageLog,
) -> Result<(lut::LutTable, CacheKey)> {
    let TrainingData {
        dataset,
        store,
        ref store_key,
        features,
        cache,
    } = *data;
    let started = log.start();
    let stage = format!("LUT{} training", config.n_bins);
    let key = CacheKey::new("lut", lut::ALGORITHM_VERSION, config, &[store_key]);
    cache.entry_dir("lut", &key)?;
    let path = cache.root().join(lut_table_file(&key));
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
    log.finish(&stage, started, provenance);
    Ok((table, key))
}

fn train(
    config: &lut::LutConfig,
    dataset: &Dataset,
    store: &CorrespondenceStore,
    features: &ImageFeatures,
    training_hash: lut::TrainingSetHash,
    stage: &str,
) -> Result<lut::LutTable> {
    let pass = TrainingPass::new(lut::LutBinning::new(config)?, dataset, store, features)?;
    let empty = lut::LutTrainer::new(config)?;
    let total = pass.fold(
        stage,
        || empty.clone(),
        add_lut_pair,
        |total, trainer| Ok(total.merge(trainer)?),
    )?;
    Ok(total.finish(training_hash))
}

/// One training pair as the trainers see it: its ground truth, its
/// correspondences binned in both orders (i to j, j to i) and its images'
/// feature counts.
struct BinnedTrainingPair<'a> {
    /// Its index in the store.
    index: usize,
    truth: PairTruth,
    /// The world poses of its two cameras, `(lo, hi)`.
    cameras: (dataset::WorldPose, dataset::WorldPose),
    forward: &'a [lut::BinnedCorrespondence],
    backward: &'a [lut::BinnedCorrespondence],
    features: (usize, usize),
}

/// What every training pass needs: the binned keypoints and the pairs'
/// ground truth.
struct TrainingPass<'a> {
    dataset: &'a Dataset,
    binning: lut::LutBinning,
    keypoint_bins: Vec<Vec<lut::KeypointBin>>,
    truth: Vec<PairTruth>,
    store: &'a CorrespondenceStore,
    features: &'a ImageFeatures,
}

impl<'a> TrainingPass<'a> {
    fn new(
        binning: lut::LutBinning,
        dataset: &'a Dataset,
        store: &'a CorrespondenceStore,
        features: &'a ImageFeatures,
    ) -> Result<Self> {
        Ok(Self {
            dataset,
            binning,
            keypoint_bins: bin_keypoints(&binning, features)?,
            truth: pair_truth(dataset, store.pairs()),
            store,
            features,
        })
    }

    /// Calls `visit` with training pair `k`, its correspondences binned
    /// into the two reused buffers.
    fn with_pair<R>(
        &self,
        k: usize,
        buffers: &mut (
            Vec<lut::BinnedCorrespondence>,
            Vec<lut::BinnedCorrespondence>,
        ),
        visit: impl FnOnce(&BinnedTrainingPair<'_>) -> Result<R>,
    ) -> Result<R> {
        let pair = self.store.pairs()[k];
        let matches = matches_of(self.store, k)?;
        let (lo, hi) = (pair.lo().index(), pair.hi().index());
        let (forward, backward) = buffers;
        forward.clear();
        backward.clear();
        for m in &matches {
            let (bi, bj) = (
                &self.keypoint_bins[lo][m.i as usize],
                &self.keypoint_bins[hi][m.j as usize],
            );
            forward.push(self.binning.correspondence(bi, bj));
            backward.push(self.binning.correspondence(bj, bi));
        }
        visit(&BinnedTrainingPair {
            index: k,
            truth: self.truth[k],
            cameras: (
                self.dataset.camera_pose(pair.lo()),
                self.dataset.camera_pose(pair.hi()),
            ),
            forward,
            backward,
            features: (
                self.features.per_image[lo].len(),
                self.features.per_image[hi].len(),
            ),
        })
    }

    /// Folds every training pair into a trainer, in parallel: one trainer
    /// per worker, merged as rayon pairs them. `merge` must not depend on
    /// the order (the trainers count integers), so neither does the
    /// result, and memory stays at a few trainers whatever the pair count.
    fn fold<T: Send>(
        &self,
        stage: &str,
        empty: impl Fn() -> T + Sync + Send,
        add: impl Fn(&mut T, &BinnedTrainingPair<'_>) -> Result<()> + Sync + Send,
        merge: impl Fn(&mut T, T) -> Result<()> + Sync + Send,
    ) -> Result<T> {
        let bar = progress::bar(stage, self.truth.len() as u64, "pairs");
        let total = (0..self.truth.len())
            .into_par_iter()
            .try_fold(
                || (empty(), (Vec::new(), Vec::new())),
                |(mut trainer, mut buffers), k| -> Result<_> {
                    bar.inc(1);
                    self.with_pair(k, &mut buffers, |pair| add(&mut trainer, pair))?;
                    Ok((trainer, buffers))
                },
            )
            .map(|folded| folded.map(|(trainer, _)| trainer))
            .try_reduce(&empty, |mut a, b| {
                merge(&mut a, b)?;
                Ok(a)
            })?;
        bar.finish_and_clear();
        Ok(total)
    }
}

/// Trains (or loads) the same-place model of `LUT<N>-same` for a LUT
/// measure's table on the training pairs: a pair is the same place when
/// its cameras are within `places.same_place_radius_m`, another place from
/// `places.other_place_radius_m` on (the training run is one home; those
/// pairs teach the chance-match model), and left out in between. Its two
/// likelihood ratios are then calibrated on held-out pairs
/// (`cross_fitted_weights`).
fn train_same_place(
    (table, table_key): (&lut::LutTable, &CacheKey),
    places: &metrics::MetricsConfig,
    chance_alpha: f64,
    data: &TrainingData<'_>,
    log: &mut StageLog,
) -> Result<(lut::SamePlaceModel, CacheKey)> {
    let TrainingData {
        ref store_key,
        cache,
        ..
    } = *data;
    let started = log.start();
    let stage = format!("LUT{} same-place training", table.n_bins());
    let key = CacheKey::new(
        "same-place",
        SAME_PLACE_VERSION,
        &(
            places.same_place_radius_m,
            places.other_place_radius_m,
            chance_alpha,
            lut::ALGORITHM_VERSION,
        ),
        &[table_key, store_key],
    );
    let path = cache.entry_dir("same-place", &key)?.join("model.json");
    let decode = |bytes: &[u8]| match serde_json::from_slice::<lut::SamePlaceModel>(bytes) {
        Ok(model) if model.n_bins() == table.n_bins() => Ok(model),
        Ok(model) => Err(format!(
            "a model of LUT{}, not LUT{}",
            model.n_bins(),
            table.n_bins()
        )),
        Err(e) => Err(e.to_string()),
    };
    let cached = get_or_compute(&path, "same-place model", decode, || {
        let model = fit_same_place(table, places, chance_alpha, data, &stage)?;
        let bytes = serde_json::to_vec(&model)?;
        Ok((model, bytes))
    })?;
    log.finish(&stage, started, Provenance::from_cache(cached.from_cache));
    // The scores depend on the model's content, not on how it was made.
    let model_key = CacheKey::of_bytes(&cached.bytes);
    Ok((cached.value, model_key))
}

/// Trains the same-place model of `table` on the training pairs and fits
/// its weights on held-out folds.
fn fit_same_place(
    table: &lut::LutTable,
    places: &metrics::MetricsConfig,
    chance_alpha: f64,
    data: &TrainingData<'_>,
    stage: &str,
) -> Result<lut::SamePlaceModel> {
    let TrainingData {
        dataset,
        store,
        features,
        ..
    } = *data;
    let pass = TrainingPass::new(table.binning(), dataset, store, features)?;
    let context = || format!("{stage} on {} training pairs", store.pairs().len());
    let model = pass
        .fold(
            stage,
            || lut::SamePlaceTrainer::new(&pass.binning),
            |trainer, pair| add_same_place_pair(trainer, pair, places),
            |total, trainer| {
                total.merge(&trainer);
                Ok(())
            },
        )?
        .finish(chance_alpha)
        .with_context(context)?;
    let fit =
        cross_fitted_weights(&pass, table.header(), places, chance_alpha).with_context(context)?;
    Ok(match fit {
        Some(fit) => model.with_fit(fit),
        None => {
            eprintln!(
                "warning: {stage}: too few held-out training pairs of both kinds to calibrate \
                 the model; its probabilities are the plain product of its terms"
            );
            model
        }
    })
}

/// Adds a pair to a same-place trainer, unless it lies between the two
/// radii (`MetricsConfig::same_place`; the training run is one home).
fn add_same_place_pair(
    trainer: &mut lut::SamePlaceTrainer,
    pair: &BinnedTrainingPair<'_>,
    places: &metrics::MetricsConfig,
) -> Result<()> {
    let Some(same_place) = places.same_place(true, pair.truth.baseline_m) else {
        return Ok(());
    };
    let (features_i, features_j) = pair.features;
    Ok(trainer.add_pair(
        pair.forward,
        pair.backward,
        features_i,
        features_j,
        same_place,
    )?)
}

/// Adds both orders of a pair to a LUT trainer at its ground-truth pose
/// (every ordered pair, see the `lut` crate's documentation); the trainer
/// skips pairs below the table's baseline cut.
fn add_lut_pair(trainer: &mut lut::LutTrainer, pair: &BinnedTrainingPair<'_>) -> Result<()> {
    let (lo, hi) = &pair.cameras;
    trainer.add_world_pair(pair.forward, lo, hi)?;
    trainer.add_world_pair(pair.backward, hi, lo)?;
    Ok(())
}

/// Segments of the training run in the cross-fit of the same-place model.
const CROSS_FIT_FOLDS: usize = 5;

/// The calibration of the same-place model's two likelihood ratios, fitted
/// where the model has not seen the pairs: the training run's images are
/// cut into [`CROSS_FIT_FOLDS`] segments along the run; for each segment, a
/// LUT and a same-place model trained on the pairs of images outside it
/// score the pairs within it, and [`lut::fit_weights`] fits a logistic
/// regression on all those held-out scores (pairs across segments are
/// scored by no model). Scored on its own training pairs, a model would
/// look more certain than it is: the LUT has seen their correspondences.
/// `None` when the held-out pairs lack either kind (a short training run).
fn cross_fitted_weights(
    pass: &TrainingPass<'_>,
    header: &lut::LutHeader,
    places: &metrics::MetricsConfig,
    chance_alpha: f64,
) -> Result<Option<lut::HeldOutFit>> {
    let config = header.config();
    let pairs = pass.store.pairs();
    let mut images: Vec<usize> = pairs
        .iter()
        .flat_map(|p| [p.lo().index(), p.hi().index()])
        .collect();
    images.sort_unstable();
    images.dedup();
    let segment = |image: usize| {
        let position = images.partition_point(|&i| i < image);
        position * CROSS_FIT_FOLDS / images.len()
    };
    let segments = |k: usize| {
        (
            segment(pairs[k].lo().index()),
            segment(pairs[k].hi().index()),
        )
    };
    type Fold = (lut::LutTrainer, lut::SamePlaceTrainer);
    let empty_lut = lut::LutTrainer::new(&config)?;
    let empty = || -> [Fold; CROSS_FIT_FOLDS] {
        std::array::from_fn(|_| (empty_lut.clone(), lut::SamePlaceTrainer::new(&pass.binning)))
    };
    let trained = pass.fold(
        "same-place calibration (training the folds)",
        empty,
        |folds, pair| {
            let (a, b) = segments(pair.index);
            for (f, (table, same_place)) in folds.iter_mut().enumerate() {
                if f != a && f != b {
                    add_lut_pair(table, pair)?;
                    add_same_place_pair(same_place, pair, places)?;
                }
            }
            Ok(())
        },
        |total, other| {
            for (mine, theirs) in total.iter_mut().zip(other) {
                mine.0.merge(theirs.0)?;
                mine.1.merge(&theirs.1);
            }
            Ok(())
        },
    )?;
    // A segment whose complement lacks pairs of either kind gets no model
    // (a short training run); its pairs are then not scored.
    let models: Vec<Option<(lut::LutTable, lut::SamePlaceModel)>> = trained
        .into_iter()
        .map(|(table, same_place)| {
            let model = same_place.finish(chance_alpha).ok()?;
            Some((table.finish(header.training_hash), model))
        })
        .collect();
    let bar = progress::bar(
        "same-place calibration (held-out pairs)",
        pairs.len() as u64,
        "pairs",
    );
    let held_out: Vec<lut::HeldOutPair> = (0..pairs.len())
        .into_par_iter()
        .map_init(
            || ((Vec::new(), Vec::new()), lut::LutScratch::default()),
            |(buffers, scratch), k| -> Result<Option<lut::HeldOutPair>> {
                bar.inc(1);
                let (a, b) = segments(k);
                let label = places.same_place(true, pass.truth[k].baseline_m);
                // The models that did not see segment `a`.
                let (Some(label), Some((table, same_place))) =
                    (label.filter(|_| a == b), models[a].as_ref())
                else {
                    return Ok(None);
                };
                pass.with_pair(k, buffers, |pair| {
                    let pose = table.score_into(pair.forward, scratch)?;
                    let (features_i, features_j) = pair.features;
                    let score = same_place.score(&pose, pair.forward, features_i, features_j)?;
                    Ok(Some(lut::HeldOutPair {
                        log_count_ratio: score.log_count_ratio,
                        log_bayes_factor: score.log_bayes_factor,
                        same_place: label,
                    }))
                })
            },
        )
        .filter_map(Result::transpose)
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    Ok(lut::fit_weights(&held_out).ok())
}

/// The threshold sweep's result as stored in the cache and the summary.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SweepResult {
    /// The chosen c, radians.
    pub chosen_rad: f64,
    /// One row per candidate: c (rad), median and mean rotation error
    /// (rad) and inlier ratio. A pair without a model counts as an error of
    /// π; the pose crate's count of them (`ThresholdRow::no_model`) is not
    /// kept here.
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
    pixel_angle_rad: f64,
    seed: u64,
    data: &TrainingData<'_>,
    log: &mut StageLog,
) -> Result<Option<SweepResult>> {
    let TrainingData {
        ref store_key,
        cache,
        ..
    } = *data;
    if section.sweep_thresholds_px.is_empty() {
        return Ok(None);
    }
    let started = log.start();
    let key = CacheKey::new(
        "ransac-sweep",
        SWEEP_VERSION,
        &(section, pixel_angle_rad, seed, pose::ESTIMATOR_VERSION),
        &[store_key],
    );
    let path = cache.entry_dir("ransac-sweep", &key)?.join("sweep.json");
    let decode =
        |bytes: &[u8]| serde_json::from_slice::<SweepResult>(bytes).map_err(|e| e.to_string());
    let cached = get_or_compute(&path, "RANSAC sweep", decode, || {
        let result = sweep(section, pixel_angle_rad, seed, data)?;
        let bytes = serde_json::to_vec(&result)?;
        Ok((result, bytes))
    })?;
    log.finish(
        "RANSAC sweep",
        started,
        Provenance::from_cache(cached.from_cache),
    );
    Ok(Some(cached.value))
}

/// Sweeps the RANSAC threshold on training pairs a short distance apart.
fn sweep(
    section: &RansacSection,
    pixel_angle_rad: f64,
    seed: u64,
    data: &TrainingData<'_>,
) -> Result<SweepResult> {
    let TrainingData {
        dataset,
        store,
        features,
        ..
    } = *data;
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
        .map(|px| px * pixel_angle_rad)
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
    Ok(result)
}

/// The LUT heat map of the report: `table`'s log-likelihood grid on the
/// training pair 0.3–1.0 m apart with the most matches, if there is one.
pub fn heat_map(data: &TrainingData<'_>, table: &lut::LutTable) -> Result<Option<HeatMap>> {
    let (dataset, store) = (data.dataset, data.store);
    let pairs = store.pairs();
    let truth = pair_truth(dataset, pairs);
    let shown = (0..pairs.len())
        .filter(|&k| (0.3..=1.0).contains(&truth[k].baseline_m))
        .max_by_key(|&k| store.get(k as u64).map_or(0, |m| m.len()));
    shown
        .map(|k| {
            HeatMap::of(
                table,
                pairs[k],
                &matches_of(store, k)?,
                data.features,
                dataset,
            )
        })
        .transpose()
}

/// The log-likelihood grid of one training pair for the heat map.
pub struct HeatMap {
    /// N.
    pub n: usize,
    /// `N × N` values, rows θ bins, columns φ bins.
    pub values: Vec<f64>,
    /// Ground truth (θ, φ), radians.
    pub truth: (f64, f64),
    /// The pair shown.
    pub pair: PairId,
    /// Its number of correspondences.
    pub correspondences: usize,
}

impl HeatMap {
    /// The grid of `table` on one pair.
    pub fn of(
        table: &lut::LutTable,
        pair: PairId,
        matches: &[Match],
        features: &ImageFeatures,
        dataset: &Dataset,
    ) -> Result<Self> {
        let binning = table.binning();
        let (bi, bj) = (
            &features.bearings[pair.lo().index()],
            &features.bearings[pair.hi().index()],
        );
        let binned = matches
            .iter()
            .map(|m| {
                binning.bin_pair(&dataset::BearingPair {
                    in_i: bi[m.i as usize],
                    in_j: bj[m.j as usize],
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let grid = table.log_likelihood(&binned)?;
        let n = usize::from(table.n_bins());
        let truth = dataset::RelativePose::from_world(
            &dataset.camera_pose(pair.lo()),
            &dataset.camera_pose(pair.hi()),
        );
        // The grid is row-major with index Φ·N + Θ, bin k covering
        // [k w, (k + 1) w) of (α mod 2π); the figure has θ rows and φ
        // columns over [-π, π), so transpose and rotate by N/2.
        let mut values = vec![0.0; n * n];
        for theta in 0..n {
            for phi in 0..n {
                let (row, col) = ((theta + n / 2) % n, (phi + n / 2) % n);
                values[row * n + col] = grid[phi * n + theta];
            }
        }
        Ok(Self {
            n,
            values,
            truth: (truth.theta_rad, truth.phi_rad),
            pair,
            correspondences: matches.len(),
        })
    }
}
