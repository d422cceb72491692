//! Checks that fail a run before its first stage, or before the stage
//! that would fail later, with a message that says what to change.

use std::path::Path;

use anyhow::{Context, Result};
use dataset::{Dataset, RunRole};

use crate::config::{EvalConfig, MeasureKind};
use crate::stages::features_stage::ImageFeatures;

/// Fails at once, before any stage, when the reports folder cannot be
/// written (a run would otherwise fail at its very end).
pub fn reports_folder(reports_dir: &Path) -> Result<()> {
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
pub fn runs(dataset: &Dataset) -> Result<()> {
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
pub fn vocabulary(config: &EvalConfig, dataset: &Dataset, features: &ImageFeatures) -> Result<()> {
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
