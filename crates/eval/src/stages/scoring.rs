//! The pairwise measures (Features, RANSAC, LUT) behind one small trait,
//! and the scoring stage that runs every configured measure on every
//! evaluation pair (parallel, deterministic, cached per measure).

use std::time::Instant;

use anyhow::{Context, Result, bail};
use correspondences::{CorrespondenceStore, Match};
use dataset::{BearingPair, Dataset, PairId, RelativePose};
use rayon::prelude::*;

use crate::cache::{Cache, CacheKey, get_or_compute};
use crate::config::{LutPosterior, SamePlacePrior};
use crate::progress;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::{Provenance, StageLog};

/// Format version of the cached scores.
const SCORES_VERSION: u32 = 1;

/// What a pairwise measure says about one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairScore {
    /// The value pairs are ranked by (for the LUT the log-odds λ, which
    /// orders as `S_L` does without saturating).
    pub rank_score: f64,
    /// The chapter's similarity (`S_F`, `S_R`, `S_L`).
    pub similarity: f64,
    /// The estimated rotation θ, for measures that estimate poses; `None`
    /// when the pair gave no model.
    pub theta_rad: Option<f64>,
}

/// The correspondences of one pair and what the measures need of its images.
pub struct PairInput<'a> {
    /// The pair.
    pub pair: PairId,
    /// Its matches (keypoint indices in `pair.lo()` and `pair.hi()`).
    pub matches: &'a [Match],
    /// The features of every image.
    pub features: &'a ImageFeatures,
}

impl PairInput<'_> {
    /// `F_i` and `F_j`.
    pub fn feature_counts(&self) -> (usize, usize) {
        (
            self.features.per_image[self.pair.lo().index()].len(),
            self.features.per_image[self.pair.hi().index()].len(),
        )
    }

    /// The matches as bearing pairs, into a reused buffer.
    pub fn bearing_pairs_into(&self, out: &mut Vec<BearingPair>) {
        let (bi, bj) = (
            &self.features.bearings[self.pair.lo().index()],
            &self.features.bearings[self.pair.hi().index()],
        );
        out.clear();
        out.extend(self.matches.iter().map(|m| BearingPair {
            in_i: bi[m.i as usize],
            in_j: bj[m.j as usize],
        }));
    }
}

/// A similarity measure that scores one pair from its correspondences.
pub trait PairMeasure: Sync {
    /// The name in tables and figures.
    fn label(&self) -> String;
    /// Whether the measure estimates θ (for the pose-success evaluation).
    fn estimates_pose(&self) -> bool;
    /// Whether the similarity is a probability, whose calibration the
    /// report measures (the LUT posteriors; not `S_F` or `S_R`).
    fn similarity_is_probability(&self) -> bool {
        false
    }
    /// A key over everything the measure's scores depend on besides the
    /// correspondences (its configuration, a trained table).
    fn key(&self) -> CacheKey;
    /// Adjusts the scores of all pairs together, after each was scored
    /// alone (the same-place probability's prior); what it chose, if
    /// anything.
    fn adjust(&self, _scores: &mut [PairScore]) -> Option<PriorChoice> {
        None
    }
    /// Scores one pair.
    fn score(&self, input: &PairInput<'_>) -> PairScore;
}

/// The prior of a same-place probability: the training run's, and the
/// one its probabilities use.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PriorChoice {
    /// P(same place) of the training run's pairs.
    pub training: f64,
    /// P(same place) the probabilities use (the training run's, or fitted
    /// to the evaluated pairs).
    pub used: f64,
}

/// Eq. 4.1: `S_F = n_ij / (½ (F_i + F_j))`.
pub struct FeaturesMeasure;

impl PairMeasure for FeaturesMeasure {
    fn label(&self) -> String {
        "Features".into()
    }
    fn estimates_pose(&self) -> bool {
        false
    }
    fn key(&self) -> CacheKey {
        CacheKey::new("measure-features", 1, &(), &[])
    }
    fn score(&self, input: &PairInput<'_>) -> PairScore {
        let (f_i, f_j) = input.feature_counts();
        let s = pose::features_similarity(input.matches.len(), f_i, f_j);
        PairScore {
            rank_score: s,
            similarity: s,
            theta_rad: None,
        }
    }
}

/// Eq. 4.2: inliers of the planar pose from RANSAC + IRLS over the mean
/// feature count; the RNG of each pair derives from (seed, pair).
#[derive(Clone)]
pub struct RansacMeasure {
    /// The estimator's settings (threshold chosen on the training run).
    pub config: pose::RansacConfig,
    /// The run's seed.
    pub seed: u64,
}

impl RansacMeasure {
    /// The measure's label.
    pub const LABEL: &str = "RANSAC";
}

impl PairMeasure for RansacMeasure {
    fn label(&self) -> String {
        Self::LABEL.into()
    }
    fn estimates_pose(&self) -> bool {
        true
    }
    fn key(&self) -> CacheKey {
        CacheKey::new(
            "measure-ransac",
            pose::ESTIMATOR_VERSION,
            &(&self.config, self.seed),
            &[],
        )
    }
    fn score(&self, input: &PairInput<'_>) -> PairScore {
        thread_local! {
            static BUFFER: std::cell::RefCell<Vec<BearingPair>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        BUFFER.with_borrow_mut(|pairs| {
            input.bearing_pairs_into(pairs);
            let (f_i, f_j) = input.feature_counts();
            let mut rng = pose::pair_rng(self.seed, input.pair);
            let score = pose::ransac_similarity(pairs, f_i, f_j, &self.config, &mut rng);
            PairScore {
                rank_score: score.similarity,
                similarity: score.similarity,
                theta_rad: score.pose.map(|p| p.theta_rad),
            }
        })
    }
}

/// Every image's keypoints binned once (azimuth bin, elevation term), so
/// the per-pair work has no trigonometry but one `atan2` per correspondence.
pub fn bin_keypoints(
    binning: &lut::LutBinning,
    features: &ImageFeatures,
) -> Result<Vec<Vec<lut::KeypointBin>>> {
    features
        .bearings
        .par_iter()
        .map(|bearings| {
            bearings
                .iter()
                .map(|b| binning.keypoint(b))
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<Vec<_>, _>>()
        .context("binning keypoint bearings for the LUT")
}

/// A LUT measure: a trained table and the posterior its similarity is.
/// Every posterior is ranked by its log-odds, which orders as the posterior
/// does without saturating.
pub struct LutMeasure {
    /// The trained table.
    pub table: lut::LutTable,
    /// A key over the table's content.
    pub table_key: CacheKey,
    /// Each image's keypoints binned once (azimuth bin, elevation term).
    pub keypoint_bins: Vec<Vec<lut::KeypointBin>>,
    /// Which posterior is the similarity, with what it needs.
    pub similarity: LutSimilarity,
}

/// The posterior of a LUT measure ([`LutPosterior`]) with its settings.
pub enum LutSimilarity {
    /// Eq. 4.5, the best (θ, φ) bin.
    BestBin,
    /// The best rotation bin, φ summed out (`-rot`).
    BestRotation,
    /// The best rotation window `±half_width_rad` (`-win`).
    RotationWindow {
        /// δ, radians.
        half_width_rad: f64,
    },
    /// The same-place probability (`-same`).
    SamePlace {
        /// The trained model (boxed: it is much larger than the other
        /// variants).
        model: Box<lut::SamePlaceModel>,
        /// A key over its content.
        model_key: CacheKey,
        /// Where its prior comes from.
        prior: SamePlacePrior,
    },
}

impl LutSimilarity {
    /// The configuration's posterior.
    fn posterior(&self) -> LutPosterior {
        match self {
            LutSimilarity::BestBin => LutPosterior::BestBin,
            LutSimilarity::BestRotation => LutPosterior::BestRotation,
            LutSimilarity::RotationWindow { .. } => LutPosterior::RotationWindow,
            LutSimilarity::SamePlace { .. } => LutPosterior::SamePlace,
        }
    }
}

impl LutMeasure {
    /// The measure of a table, binning every image's keypoints once.
    pub fn new(
        table: lut::LutTable,
        table_key: CacheKey,
        similarity: LutSimilarity,
        features: &ImageFeatures,
    ) -> Result<Self> {
        let keypoint_bins = bin_keypoints(&table.binning(), features)?;
        Ok(Self {
            table,
            table_key,
            keypoint_bins,
            similarity,
        })
    }

    /// The binned correspondences of a pair, into a reused buffer.
    pub fn binned_into(&self, input: &PairInput<'_>, out: &mut Vec<lut::BinnedCorrespondence>) {
        let binning = self.table.binning();
        let (ki, kj) = (
            &self.keypoint_bins[input.pair.lo().index()],
            &self.keypoint_bins[input.pair.hi().index()],
        );
        out.clear();
        out.extend(
            input
                .matches
                .iter()
                .map(|m| binning.correspondence(&ki[m.i as usize], &kj[m.j as usize])),
        );
    }
}

impl PairMeasure for LutMeasure {
    fn label(&self) -> String {
        let suffix = self.similarity.posterior().suffix();
        format!("LUT{}{suffix}", self.table.n_bins())
    }
    fn estimates_pose(&self) -> bool {
        true
    }
    fn similarity_is_probability(&self) -> bool {
        true
    }
    fn key(&self) -> CacheKey {
        let posterior = self.similarity.posterior();
        match &self.similarity {
            LutSimilarity::BestBin | LutSimilarity::BestRotation => CacheKey::new(
                "measure-lut",
                lut::ALGORITHM_VERSION,
                &posterior,
                &[&self.table_key],
            ),
            LutSimilarity::RotationWindow { half_width_rad } => CacheKey::new(
                "measure-lut",
                lut::ALGORITHM_VERSION,
                &(posterior, half_width_rad),
                &[&self.table_key],
            ),
            LutSimilarity::SamePlace { model_key, .. } => CacheKey::new(
                "measure-lut",
                lut::ALGORITHM_VERSION,
                &posterior,
                &[&self.table_key, model_key],
            ),
        }
    }
    fn adjust(&self, scores: &mut [PairScore]) -> Option<PriorChoice> {
        let LutSimilarity::SamePlace { model, prior, .. } = &self.similarity else {
            return None;
        };
        let probability = |log_odds: f64| 1.0 / (1.0 + (-log_odds).exp());
        let training = model.log_prior_odds;
        let used = match prior {
            SamePlacePrior::Training => training,
            SamePlacePrior::Adapted => {
                let ratios: Vec<f64> = scores.iter().map(|s| s.rank_score - training).collect();
                let adapted = lut::adapt_prior(&ratios, training);
                for s in scores.iter_mut() {
                    s.rank_score += adapted - training;
                    s.similarity = probability(s.rank_score);
                }
                adapted
            }
        };
        Some(PriorChoice {
            training: probability(training),
            used: probability(used),
        })
    }
    fn score(&self, input: &PairInput<'_>) -> PairScore {
        thread_local! {
            static BUFFERS: std::cell::RefCell<(Vec<lut::BinnedCorrespondence>, lut::LutScratch)> =
                std::cell::RefCell::new((Vec::new(), lut::LutScratch::default()));
        }
        BUFFERS.with_borrow_mut(|(binned, scratch)| {
            self.binned_into(input, binned);
            match &self.similarity {
                LutSimilarity::BestBin => {
                    let score = self
                        .table
                        .score_into(binned, scratch)
                        .expect("bins made by the table's own binning are in range");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.similarity,
                        theta_rad: Some(score.pose.theta_rad),
                    }
                }
                LutSimilarity::BestRotation => {
                    let score = self
                        .table
                        .score_rotation_into(binned, scratch)
                        .expect("bins made by the table's own binning are in range");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.similarity,
                        theta_rad: Some(score.theta_rad),
                    }
                }
                LutSimilarity::RotationWindow { half_width_rad } => {
                    let score = self
                        .table
                        .score_window_into(binned, *half_width_rad, scratch)
                        .expect("the window was validated with the configuration");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.similarity,
                        theta_rad: Some(score.theta_rad),
                    }
                }
                LutSimilarity::SamePlace { model, .. } => {
                    let pose = self
                        .table
                        .score_into(binned, scratch)
                        .expect("bins made by the table's own binning are in range");
                    let (features_i, features_j) = input.feature_counts();
                    let score = model
                        .score(&pose, binned, features_i, features_j)
                        .expect("the model was trained for the table's binning");
                    PairScore {
                        rank_score: score.log_odds,
                        similarity: score.probability,
                        theta_rad: Some(pose.pose.theta_rad),
                    }
                }
            }
        })
    }
}

/// Ground truth of one evaluated pair.
#[derive(Clone, Copy, Debug)]
pub struct PairTruth {
    /// The pair.
    pub pair: PairId,
    /// Home index of image i (in the order of [`home_names`]).
    pub home_i: u16,
    /// Home index of image j.
    pub home_j: u16,
    /// Room index of image i (in the order of [`room_names`]), if it has a room.
    pub room_i: Option<u16>,
    /// Room index of image j.
    pub room_j: Option<u16>,
    /// The true relative pose of the cameras.
    pub pose: RelativePose,
    /// Distance between the two cameras, metres (meaningful within a home).
    pub baseline_m: f64,
}

/// The distinct homes of the dataset's runs, in order of first appearance.
pub fn home_names(dataset: &Dataset) -> Vec<String> {
    let mut homes: Vec<String> = Vec::new();
    for run in &dataset.runs {
        if !homes.contains(&run.home) {
            homes.push(run.home.clone());
        }
    }
    homes
}

/// The distinct rooms of the dataset's images, each as `home/room`, in
/// order of first appearance (a room name means one room per home).
pub fn room_names(dataset: &Dataset) -> Vec<String> {
    let mut rooms: Vec<String> = Vec::new();
    for k in 0..dataset.images.len() {
        if let Some(name) = room_name(dataset, dataset::ImageId(k as u32))
            && !rooms.contains(&name)
        {
            rooms.push(name);
        }
    }
    rooms
}

fn room_name(dataset: &Dataset, image: dataset::ImageId) -> Option<String> {
    let room = dataset.images[image.index()].room.as_deref()?;
    Some(format!("{}/{room}", dataset.home_of(image)))
}

/// The room index (in [`room_names`] order) of every image that has a room.
pub fn room_indices(dataset: &Dataset) -> Vec<Option<u16>> {
    let rooms = room_names(dataset);
    (0..dataset.images.len())
        .map(|k| {
            room_name(dataset, dataset::ImageId(k as u32))
                .and_then(|name| rooms.iter().position(|r| *r == name))
                .map(|r| r as u16)
        })
        .collect()
}

/// The ground truth of every pair.
pub fn pair_truth(dataset: &Dataset, pairs: &[PairId]) -> Vec<PairTruth> {
    let homes = home_names(dataset);
    let rooms = room_indices(dataset);
    let home_index = |id: dataset::ImageId| {
        homes
            .iter()
            .position(|h| h == dataset.home_of(id))
            .expect("every run's home is listed") as u16
    };
    pairs
        .iter()
        .map(|&pair| {
            let (pi, pj) = (
                dataset.camera_pose(pair.lo()),
                dataset.camera_pose(pair.hi()),
            );
            PairTruth {
                pair,
                home_i: home_index(pair.lo()),
                home_j: home_index(pair.hi()),
                room_i: rooms[pair.lo().index()],
                room_j: rooms[pair.hi().index()],
                pose: RelativePose::from_world(&pi, &pj),
                baseline_m: pi.distance_m(&pj),
            }
        })
        .collect()
}

/// The matches of pair `index` of a store, copied out of the memory map.
pub fn matches_of(store: &CorrespondenceStore, index: usize) -> Result<Vec<Match>> {
    Ok(store
        .get(index as u64)
        .context("reading the correspondence store")?
        .iter()
        .collect())
}

/// Every pair's scores under one measure.
pub struct MeasureScores {
    /// The measure's label.
    pub label: String,
    /// Whether it estimates θ.
    pub estimates_pose: bool,
    /// Whether its similarity is a probability.
    pub similarity_is_probability: bool,
    /// The prior of a same-place probability.
    pub prior: Option<PriorChoice>,
    /// One score per evaluation pair, in pair-list order.
    pub scores: Vec<PairScore>,
}

fn encode(scores: &[PairScore]) -> Vec<u8> {
    let mut out = Vec::with_capacity(scores.len() * 24);
    for s in scores {
        out.extend_from_slice(&s.rank_score.to_le_bytes());
        out.extend_from_slice(&s.similarity.to_le_bytes());
        // On disk only: NaN marks "no pose".
        out.extend_from_slice(&s.theta_rad.unwrap_or(f64::NAN).to_le_bytes());
    }
    out
}

fn decode(bytes: &[u8], expected: usize) -> Option<Vec<PairScore>> {
    if bytes.len() != expected * 24 {
        return None;
    }
    let f = |c: &[u8]| f64::from_le_bytes(c.try_into().expect("8 bytes"));
    Some(
        bytes
            .chunks_exact(24)
            .map(|c| {
                let theta = f(&c[16..24]);
                PairScore {
                    rank_score: f(&c[0..8]),
                    similarity: f(&c[8..16]),
                    theta_rad: (!theta.is_nan()).then_some(theta),
                }
            })
            .collect(),
    )
}

/// The cache key of a measure's scores on a store of matches: the
/// measure's own key and the store's; its label is for display only.
pub fn scores_key(measure: &dyn PairMeasure, store_key: &CacheKey) -> CacheKey {
    CacheKey::new("scores", SCORES_VERSION, &(), &[&measure.key(), store_key])
}

/// Scores every pair of the store under `measure`, or loads the scores.
pub fn score_all(
    measure: &dyn PairMeasure,
    store: &CorrespondenceStore,
    store_key: &CacheKey,
    features: &ImageFeatures,
    cache: &Cache,
    log: &mut StageLog,
) -> Result<MeasureScores> {
    let started = log.start();
    let label = measure.label();
    let key = scores_key(measure, store_key);
    let path = cache.entry_dir("scores", &key)?.join("scores.bin");
    let n = store.pairs().len();
    let decode = |bytes: &[u8]| decode(bytes, n).ok_or_else(|| format!("not {n} pairs' scores"));
    let cached = get_or_compute(&path, &format!("{label} scores"), decode, || {
        let bar = progress::bar(&label, n as u64, "pairs");
        let scores = (0..n)
            .into_par_iter()
            .map(|k| -> Result<PairScore> {
                let matches = matches_of(store, k)?;
                let input = PairInput {
                    pair: store.pairs()[k],
                    matches: &matches,
                    features,
                };
                let score = measure.score(&input);
                bar.inc(1);
                Ok(score)
            })
            .collect::<Result<Vec<_>>>()?;
        bar.finish_and_clear();
        if let Some(k) = scores.iter().position(|s| s.rank_score.is_nan()) {
            bail!("{label}: pair {k} got a NaN score");
        }
        let bytes = encode(&scores);
        Ok((scores, bytes))
    })?;
    let provenance = Provenance::from_cache(cached.from_cache);
    let mut scores = cached.value;
    log.finish(&label, started, provenance);
    let prior = measure.adjust(&mut scores);
    Ok(MeasureScores {
        label,
        estimates_pose: measure.estimates_pose(),
        similarity_is_probability: measure.similarity_is_probability(),
        prior,
        scores,
    })
}

/// Times `measure` single-threaded on up to `limit` pairs spread over the
/// store (Table 4.3: time per pair given the correspondences); microseconds.
pub fn time_measure(
    measure: &dyn PairMeasure,
    store: &CorrespondenceStore,
    features: &ImageFeatures,
    limit: usize,
) -> Result<Vec<f64>> {
    let n = store.pairs().len();
    let step = (n / limit.max(1)).max(1);
    let mut times = Vec::new();
    for k in (0..n).step_by(step).take(limit) {
        let matches = matches_of(store, k)?;
        let input = PairInput {
            pair: store.pairs()[k],
            matches: &matches,
            features,
        };
        let started = Instant::now();
        let score = measure.score(&input);
        times.push(started.elapsed().as_secs_f64() * 1e6);
        std::hint::black_box(score);
    }
    Ok(times)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A measure whose label and key are given.
    struct Named(&'static str, u32);

    impl PairMeasure for Named {
        fn label(&self) -> String {
            self.0.into()
        }
        fn estimates_pose(&self) -> bool {
            false
        }
        fn key(&self) -> CacheKey {
            CacheKey::new("named", 1, &self.1, &[])
        }
        fn score(&self, _input: &PairInput<'_>) -> PairScore {
            PairScore {
                rank_score: 0.0,
                similarity: 0.0,
                theta_rad: None,
            }
        }
    }

    #[test]
    fn the_scores_key_follows_the_measure_and_the_matches_not_the_label() {
        let store = CacheKey::of_bytes(b"store");
        let key = |m: &Named| scores_key(m, &store).as_str().to_string();
        assert_eq!(key(&Named("LUT16", 1)), key(&Named("renamed", 1)));
        assert_ne!(key(&Named("LUT16", 1)), key(&Named("LUT16", 2)));
        assert_ne!(
            key(&Named("LUT16", 1)),
            scores_key(&Named("LUT16", 1), &CacheKey::of_bytes(b"other")).as_str()
        );
    }
}
