//! FAB-MAP 2.0 on every k-th evaluation image (docs/design.md §4.4, chapter §4.4.3):
//! vocabulary and Chow-Liu tree from the training run, then the sequence in
//! temporal order, each image scored against the earlier ones and added.

use anyhow::{Context, Result, bail};
use dataset::{Dataset, ImageId, PairId, RunRole};
use rand::SeedableRng;
use rand::seq::index::sample;
use serde::{Deserialize, Serialize};

use super::{PairScore, SequenceInputs, SequenceMeasure, SequenceScores};
use crate::cache::{CacheKey, get_or_compute};
use crate::config::{FabmapProtocol, MeasureKind};
use crate::stages::features_stage::ImageFeatures;
use crate::stages::{Provenance, StageLog};

/// Format version of the cached FAB-MAP results (the crate's algorithm
/// version, `fabmap::ALGORITHM_VERSION`, is in the key too).
const FABMAP_VERSION: u32 = 2;

/// FAB-MAP's pair scores on the subset.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FabmapResult {
    /// The sequence, in the order it was run.
    pub sequence: Vec<ImageId>,
    /// Every pair of the sequence, canonical order.
    pub pairs: Vec<PairId>,
    /// `p(L_j | Z_i)` of each pair: image i is the later one in the
    /// sequence, j the earlier.
    pub scores: Vec<f64>,
    /// Words in the vocabulary.
    pub vocabulary_size: usize,
    /// Mean words per sequence image.
    pub mean_words: f64,
    /// Time per query, microseconds, measured when the result was computed
    /// (kept in the cache so a cached run still reports it; not part of the
    /// summary).
    pub query_times_us: Vec<f64>,
}

/// FAB-MAP 2.0 as a measure: its settings; it learns its vocabulary and
/// tree when it scores (the two are cached with the scores).
pub struct FabmapMeasure {
    /// FAB-MAP's own settings.
    pub config: fabmap::FabmapConfig,
    /// The evaluation's protocol for it (vocabulary sample, every k-th image).
    pub protocol: FabmapProtocol,
}

impl SequenceMeasure for FabmapMeasure {
    /// `p(L_j | Z_i)` is a probability, so it is calibrated too.
    fn similarity_is_probability(&self) -> bool {
        true
    }

    fn score_sequence(
        &self,
        inputs: &SequenceInputs<'_>,
        log: &mut StageLog,
    ) -> Result<SequenceScores> {
        let result = self.run(inputs, log)?;
        let scores = result
            .scores
            .iter()
            .map(|&p| PairScore {
                rank_score: p,
                similarity: p,
                theta_rad: None,
            })
            .collect();
        Ok(SequenceScores {
            pairs: result.pairs,
            scores,
            query_times_us: result.query_times_us,
        })
    }
}

impl FabmapMeasure {
    /// Runs (or loads) FAB-MAP on the sequence.
    fn run(&self, inputs: &SequenceInputs<'_>, log: &mut StageLog) -> Result<FabmapResult> {
        let SequenceInputs {
            dataset,
            sequence,
            features,
            cache,
        } = *inputs;
        let (config, protocol) = (&self.config, &self.protocol);
        let started = log.start();
        let key = CacheKey::new(
            "fabmap",
            FABMAP_VERSION,
            &(config, protocol, sequence, fabmap::ALGORITHM_VERSION),
            &[&features.key],
        );
        let path = cache.entry_dir("fabmap", &key)?.join("fabmap.json");
        let decode =
            |bytes: &[u8]| serde_json::from_slice::<FabmapResult>(bytes).map_err(|e| e.to_string());
        let label = MeasureKind::Fabmap.label();
        let cached = get_or_compute(&path, &format!("{label} result"), decode, || {
            let result = compute(config, protocol, dataset, sequence, features)?;
            let bytes = serde_json::to_vec(&result)?;
            Ok((result, bytes))
        })?;
        log.finish(&label, started, Provenance::from_cache(cached.from_cache));
        Ok(cached.value)
    }
}

/// Learns the vocabulary and the tree on the training images and scores
/// the sequence.
fn compute(
    config: &fabmap::FabmapConfig,
    protocol: &FabmapProtocol,
    dataset: &Dataset,
    sequence: &[ImageId],
    features: &ImageFeatures,
) -> Result<FabmapResult> {
    let training_images: Vec<ImageId> = (0..dataset.runs.len())
        .filter(|&r| dataset.runs[r].role == RunRole::Training)
        .flat_map(|r| dataset.run_images(r))
        .collect();
    let dim = features.per_image[0].dim();
    let mut descriptors: Vec<f32> = Vec::new();
    for &image in &training_images {
        descriptors.extend_from_slice(features.per_image[image.index()].descriptors());
    }
    let available = descriptors.len() / dim;
    if available == 0 {
        bail!("FAB-MAP: the training run has no features to learn a vocabulary from");
    }
    // A seeded subsample keeps k-means affordable (k × n × dim per iteration).
    let take = available.min(protocol.vocabulary_descriptors);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(config.seed);
    let mut chosen = sample(&mut rng, available, take).into_vec();
    chosen.sort_unstable();
    let sample: Vec<f32> = chosen
        .iter()
        .flat_map(|&k| descriptors[k * dim..(k + 1) * dim].iter().copied())
        .collect();
    let vocabulary = fabmap::train_vocabulary(&sample, dim, &config.vocabulary, config.seed)
        .context(
            "FAB-MAP: learning the vocabulary (see [fabmap.vocabulary] in the configuration)",
        )?;
    let descriptor_sets = |images: &[ImageId]| -> Vec<&[f32]> {
        images
            .iter()
            .map(|i| features.per_image[i.index()].descriptors())
            .collect()
    };
    let training_words = vocabulary.quantise_images(&descriptor_sets(&training_images))?;
    let sequence_words = vocabulary.quantise_images(&descriptor_sets(sequence))?;
    let training = fabmap::BowSet::new(vocabulary.len(), training_words)?;
    let tree = fabmap::train_chow_liu(&training, config.lower_info_bound)
        .context("FAB-MAP: learning the Chow-Liu tree")?;
    let model = fabmap::ObservationModel::new(tree, config.detector(), config.model)?;
    let mut map = fabmap::Fabmap::new(config.version, model, training.images())?;
    let mut scored: Vec<(PairId, f64)> = Vec::new();
    let mut query_times_us = Vec::with_capacity(sequence.len());
    for (i, words) in sequence_words.iter().enumerate() {
        let begun = std::time::Instant::now();
        let scores = map.query(words)?;
        let (_, p_map) = fabmap::normalise(&scores);
        map.add_place(words)?;
        query_times_us.push(begun.elapsed().as_secs_f64() * 1e6);
        for (j, p) in p_map.into_iter().enumerate() {
            let pair = PairId::new(sequence[i], sequence[j]).expect("sequence images are distinct");
            scored.push((pair, p));
        }
    }
    // Each pair is scored once (the later image against the earlier one).
    scored.sort_unstable_by_key(|&(pair, _)| pair);
    let (pairs, scores) = scored.into_iter().unzip();
    let mean_words = sequence_words.iter().map(|w| w.len() as f64).sum::<f64>()
        / sequence_words.len().max(1) as f64;
    let result = FabmapResult {
        sequence: sequence.to_vec(),
        pairs,
        scores,
        vocabulary_size: vocabulary.len(),
        mean_words,
        query_times_us,
    };
    Ok(result)
}
