//! Pair lists (docs/design.md §5) and the matching stage: the correspondences of every
//! evaluation and training pair, in the chunked store of the
//! `correspondences` crate (resumable, checksummed, memory-mapped).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use correspondences::{
    CorrespondenceStore, DescriptorSet, Match, MatchConfig, PreparedDescriptors, StoreKey,
};
use dataset::{Dataset, ImageId, PairId, RunRole};
use rayon::prelude::*;

use crate::cache::{Cache, CacheKey};
use crate::config::{FabmapProtocol, PairsConfig};
use crate::progress;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::{Provenance, StageLog, TIMED_PAIRS};

/// The pairs each part of the evaluation uses.
pub struct PairSets {
    /// The sampled evaluation pairs, canonical order (all measures but FAB-MAP).
    pub evaluation: Vec<PairId>,
    /// Every pair of the training runs, or the `training_fraction` sample of
    /// them (LUT training, the RANSAC sweep, the same-place models).
    pub training: Vec<PairId>,
    /// Every k-th image of the evaluation runs, run after run, in temporal
    /// order (FAB-MAP's sequence).
    pub fabmap_sequence: Vec<ImageId>,
    /// The protocol as applied to this dataset.
    pub protocol: Protocol,
}

/// The pair fraction and FAB-MAP's k as applied to a dataset, and whether
/// each was the default's choice for the dataset's size (the report says so).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Protocol {
    /// Unordered pairs of evaluation images.
    pub all_evaluation_pairs: u64,
    /// The fraction of them evaluated.
    pub pair_fraction: f64,
    /// Whether the fraction is the default's choice.
    pub pair_fraction_by_default: bool,
    /// FAB-MAP sees every k-th evaluation image.
    pub fabmap_every: usize,
    /// Whether k is the default's choice.
    pub fabmap_every_by_default: bool,
    /// Seeds RANSAC's poses are estimated with (`[ransac] pose_seeds`).
    pub ransac_pose_seeds: usize,
    /// Image files in a training run and in an evaluation run.
    pub files_in_both_roles: usize,
}

impl PairSets {
    /// Prints how many pairs each part of the evaluation uses.
    pub fn print(&self, dataset: &Dataset) {
        eprintln!(
            "pairs: {} evaluation (of {} images), {} training, FAB-MAP sequence of {} images",
            self.evaluation.len(),
            (0..dataset.runs.len())
                .filter(|&r| dataset.runs[r].role == RunRole::Evaluation)
                .map(|r| dataset.run_images(r).len())
                .sum::<usize>(),
            self.training.len(),
            self.fabmap_sequence.len()
        );
    }
}

/// Mixed into the run's seed for the sample of training pairs, so that it is
/// drawn independently of the evaluation pairs ("training" in ASCII).
const TRAINING_SAMPLE_SALT: u64 = 0x7472_6169_6e69_6e67;

/// Builds the pair lists from the dataset's runs.
pub fn pair_sets(
    dataset: &Dataset,
    config: &PairsConfig,
    fabmap: &FabmapProtocol,
    seed: u64,
) -> Result<PairSets> {
    let evaluation_count = (0..dataset.runs.len())
        .filter(|&run| dataset.runs[run].role == RunRole::Evaluation)
        .map(|run| dataset.run_images(run).len())
        .sum::<usize>();
    let (fabmap_every, fabmap_every_by_default) = fabmap.every_for(evaluation_count);
    let mut evaluation_images = Vec::new();
    let mut training = Vec::new();
    let mut fabmap_sequence = Vec::new();
    for (run, info) in dataset.runs.iter().enumerate() {
        let images = dataset.run_images(run);
        match info.role {
            RunRole::Evaluation => {
                fabmap_sequence.extend(correspondences::every_kth(&images, fabmap_every)?);
                evaluation_images.extend(images);
            }
            RunRole::Training if config.training_fraction < 1.0 => {
                training.extend(correspondences::sample_pairs(
                    &images,
                    config.training_fraction,
                    seed ^ TRAINING_SAMPLE_SALT,
                )?)
            }
            RunRole::Training => training.extend(correspondences::all_pairs(&images)),
        }
    }
    if evaluation_images.len() < 2 {
        bail!(
            "the dataset needs at least two evaluation images, it has {}",
            evaluation_images.len()
        );
    }
    if training.is_empty() {
        bail!("the dataset needs a training run with at least two images (role = \"training\")");
    }
    training.sort_unstable();
    let n = evaluation_images.len() as u64;
    let all_evaluation_pairs = n * (n - 1) / 2;
    let (pair_fraction, pair_fraction_by_default) = config.fraction_for(all_evaluation_pairs);
    let evaluation = correspondences::sample_pairs(&evaluation_images, pair_fraction, seed)?;
    if evaluation.is_empty() {
        bail!(
            "pairs.fraction {pair_fraction} of {} evaluation images gives no pair",
            evaluation_images.len()
        );
    }
    Ok(PairSets {
        evaluation,
        training,
        fabmap_sequence,
        protocol: Protocol {
            all_evaluation_pairs,
            pair_fraction,
            pair_fraction_by_default,
            fabmap_every,
            fabmap_every_by_default,
            ransac_pose_seeds: 1,
            files_in_both_roles: dataset.files_in_both_roles().len(),
        },
    })
}

/// The descriptors of one image as the matcher reads them, with the
/// Laplacian signs when the configuration gates on them.
pub(crate) fn descriptor_set<'a>(
    features: &'a ImageFeatures,
    image: ImageId,
    config: &MatchConfig,
) -> DescriptorSet<'a> {
    let f = &features.per_image[image.index()];
    let signs = config
        .laplacian_gating
        .then(|| features.laplacian[image.index()].as_slice());
    DescriptorSet::new(f.descriptors(), f.dim(), signs)
        .expect("extracted descriptors are finite, rectangular and have one sign per row")
}

/// Every image's descriptors quantised and packed once for the matcher
/// (`None` for images that no pair uses), so that a pair costs only its
/// match: each image takes part in hundreds of pairs.
fn prepare_images<'a>(
    pairs: &[PairId],
    features: &'a ImageFeatures,
    config: &MatchConfig,
) -> Vec<Option<PreparedDescriptors<'a>>> {
    let mut used = vec![false; features.per_image.len()];
    for pair in pairs {
        used[pair.lo().index()] = true;
        used[pair.hi().index()] = true;
    }
    used.par_iter()
        .enumerate()
        .map(|(index, &used)| {
            let image = ImageId(u32::try_from(index).expect("image ids are u32"));
            used.then(|| {
                PreparedDescriptors::new(
                    &descriptor_set(features, image, config),
                    config.first_pass,
                )
            })
        })
        .collect()
}

/// Matches one pair of prepared images.
fn match_pair(
    prepared: &[Option<PreparedDescriptors>],
    pair: PairId,
    config: &MatchConfig,
) -> Vec<Match> {
    let image = |id: ImageId| {
        prepared[id.index()]
            .as_ref()
            .expect("every image of the pair list is prepared")
    };
    correspondences::match_prepared(image(pair.lo()), image(pair.hi()), config)
        .expect("descriptor sets of one extractor have equal dimensions")
}

/// What a store of matches of `pairs` depends on: the features of the
/// images they use, the matcher's config and the pair list.
pub fn store_key(features: &ImageFeatures, config: &MatchConfig, pairs: &[PairId]) -> StoreKey {
    StoreKey::new(features.key_of_pairs(pairs).digest(), *config, pairs)
}

/// A list of pairs with their matches: the store and a key over its
/// content (what the stages that read the matches are keyed by).
pub struct MatchedPairs {
    /// The matches of every pair.
    pub store: CorrespondenceStore,
    /// A key over what the matches depend on.
    pub key: CacheKey,
}

/// The matches of pair `index` of a store, copied out of the memory map.
pub fn matches_of(store: &CorrespondenceStore, index: usize) -> Result<Vec<Match>> {
    Ok(store
        .get(index as u64)
        .context("reading the correspondence store")?
        .iter()
        .collect())
}

/// Matches every pair of `pairs` not yet in the store and returns the
/// store with its key.
pub fn match_pairs(
    stage: &str,
    pairs: &[PairId],
    features: &ImageFeatures,
    config: &MatchConfig,
    cache: &Cache,
    log: &mut StageLog,
) -> Result<MatchedPairs> {
    let started = log.start();
    let key = store_key(features, config, pairs);
    // The folder is named by what the matches depend on, not by the stage's
    // display name.
    let cache_key = CacheKey::of_bytes(&key.digest());
    let dir = cache.entry_dir("matches", &cache_key)?;
    let mut store = CorrespondenceStore::open_or_create(&dir, &key, pairs)
        .with_context(|| format!("opening the correspondence store in {}", dir.display()))?;
    for (chunk, why) in store.corrupt_chunks() {
        eprintln!(
            "warning: {stage}: chunk {chunk} of the correspondence store is damaged ({why}); recomputing it"
        );
    }
    let pending = store.pending_pairs();
    if pending > 0 {
        let prepared = prepare_images(pairs, features, config);
        let bar = progress::bar(stage, pending, "pairs");
        let done = AtomicU64::new(0);
        store
            .fill(|pair| match_pair(&prepared, pair, config), &|n| {
                done.fetch_add(n, Ordering::Relaxed);
                bar.inc(n);
            })
            .with_context(|| format!("{stage}: filling the correspondence store"))?;
        bar.finish_and_clear();
    }
    log.finish(
        stage,
        started,
        Provenance::of_counts(pending, pairs.len() as u64),
    );
    Ok(MatchedPairs {
        store,
        key: cache_key,
    })
}

/// Times matching on up to [`TIMED_PAIRS`] pairs spread over the list
/// (Table 4.3), single-threaded; returns the per-pair times in microseconds. As in the
/// matching stage, the images are prepared (quantised and packed) before,
/// once each: a share of about one preparation per several hundred pairs.
pub fn time_matching(pairs: &[PairId], features: &ImageFeatures, config: &MatchConfig) -> Vec<f64> {
    let step = (pairs.len() / TIMED_PAIRS).max(1);
    let timed: Vec<PairId> = pairs
        .iter()
        .step_by(step)
        .take(TIMED_PAIRS)
        .copied()
        .collect();
    let prepared = prepare_images(&timed, features, config);
    timed
        .iter()
        .map(|&pair| {
            let started = Instant::now();
            let matches = match_pair(&prepared, pair, config);
            let elapsed = started.elapsed().as_secs_f64() * 1e6;
            std::hint::black_box(matches);
            elapsed
        })
        .collect()
}
