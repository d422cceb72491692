//! The features stage: SURF on every image, in parallel, cached per image
//! under a key made of the image file's content hash and the feature config.

use anyhow::{Context, Result, bail};
use dataset::{Dataset, ImageId};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::cache::{Cache, CacheKey, get_or_compute};
use crate::progress;
use crate::stages::{Provenance, StageLog};

/// The version of the cached features: the extractor's own
/// (`features::EXTRACTOR_VERSION`, fingerprinted in the features crate).
const FEATURES_VERSION: u32 = features::EXTRACTOR_VERSION;

/// The features of every image, with the key later stages build on.
pub struct ImageFeatures {
    /// Features of image k at index k.
    pub per_image: Vec<features::Features>,
    /// The sign of each keypoint's Laplacian, per image (for the matcher's gating).
    pub laplacian: Vec<Vec<bool>>,
    /// Each keypoint's bearing from the dataset's camera model, per image.
    pub bearings: Vec<Vec<dataset::Bearing>>,
    /// A key over the feature config and every image's content.
    pub key: CacheKey,
    /// The feature config's key (with the camera's).
    config_key: CacheKey,
    /// Each image's content key.
    image_keys: Vec<CacheKey>,
}

impl ImageFeatures {
    /// A key over the features of the images `pairs` use (their ids and
    /// contents, and the feature config): what matching those pairs
    /// depends on, so that other images can change without re-matching.
    pub fn key_of_pairs(&self, pairs: &[dataset::PairId]) -> CacheKey {
        let mut images: Vec<ImageId> = pairs.iter().flat_map(|p| [p.lo(), p.hi()]).collect();
        images.sort_unstable();
        images.dedup();
        let ids: Vec<u32> = images.iter().map(|i| i.0).collect();
        let keys: Vec<&CacheKey> = images.iter().map(|i| &self.image_keys[i.index()]).collect();
        CacheKey::new(
            "features-of-images",
            FEATURES_VERSION,
            &(self.config_key.as_str(), ids),
            &keys,
        )
    }
}

/// Extracts (or loads from the cache) the features of every image.
pub fn extract_all(
    dataset: &Dataset,
    config: &features::SurfConfig,
    cache: &Cache,
    log: &mut StageLog,
) -> Result<ImageFeatures> {
    let started = log.start();
    let config_key = CacheKey::new("features", FEATURES_VERSION, config, &[]);
    let dir = cache.entry_dir("features", &config_key)?;
    let wraps = dataset.camera.wraps_horizontally();
    let total = dataset.images.len() as u64;
    let bar = progress::bar("features", total, "images");
    let computed = AtomicU64::new(0);
    let results: Vec<Result<(features::Features, CacheKey)>> = (0..dataset.images.len())
        .into_par_iter()
        .map(|k| {
            let id = ImageId(k as u32);
            let path = dataset.image_file(id);
            let bytes =
                std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            // The camera decides how a file becomes the image SURF sees (a
            // panorama band, an unwarped mirror image), so it is part of
            // the image's key with the file's content.
            let image_key = CacheKey::new(
                "image",
                1,
                &(),
                &[
                    &CacheKey::of_bytes(&bytes),
                    &CacheKey::of_bytes(dataset.camera_identity_of(id)),
                ],
            );
            let entry = dir.join(format!("{image_key}.surf"));
            let decode =
                |bytes: &[u8]| features::Features::from_bytes(bytes).map_err(|e| e.to_string());
            let cached = get_or_compute(&entry, "features", decode, || {
                let image = dataset.read_image(id)?;
                let found = features::extract(&image, config, wraps)
                    .with_context(|| format!("extracting features of {}", path.display()))?;
                let bytes = found.to_bytes();
                Ok((found, bytes))
            })?;
            if !cached.from_cache {
                computed.fetch_add(1, Ordering::Relaxed);
            }
            let found = cached.value;
            bar.inc(1);
            Ok((found, image_key))
        })
        .collect();
    bar.finish_and_clear();
    let mut per_image = Vec::with_capacity(results.len());
    let mut image_keys = Vec::with_capacity(results.len());
    for result in results {
        let (found, key) = result?;
        per_image.push(found);
        image_keys.push(key);
    }
    if per_image.is_empty() {
        bail!("the dataset has no images");
    }
    let laplacian = per_image
        .iter()
        .map(|f| f.keypoints().iter().map(|k| k.laplacian_positive).collect())
        .collect();
    let bearings = per_image
        .iter()
        .map(|f| f.bearings(&dataset.camera))
        .collect();
    let key_refs: Vec<&CacheKey> = image_keys.iter().collect();
    let key = CacheKey::new(
        "features-set",
        FEATURES_VERSION,
        &config_key.as_str(),
        &key_refs,
    );
    log.finish(
        "features",
        started,
        Provenance::of_counts(computed.into_inner(), total),
    );
    Ok(ImageFeatures {
        per_image,
        laplacian,
        bearings,
        key,
        config_key,
        image_keys,
    })
}

/// Prints images and features per run.
pub fn print_counts(dataset: &Dataset, features: &ImageFeatures) {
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
