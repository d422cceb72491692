//! The configuration of a run of the main job: one TOML file, parsed
//! strictly (unknown keys are errors that name the key), validated (out of
//! range values are errors that name the field), then handed out to the
//! stages as their own `<Stage>Config` structs.
//!
//! The synthetic dataset can start from a named preset of the generator
//! (`preset = "chapter" | "quick" | "tiny"`); keys under
//! `[dataset.homesim]` then override the preset's values, table by table.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// The whole configuration of one run.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Name of the run; the report goes to `reports/<name>/`.
    pub name: String,
    /// Master seed: the sample of evaluation pairs, the sample of training
    /// pairs (salted), the RANSAC RNG of each pair (and of the further pose
    /// seeds, this seed + 1, + 2, …) and the RANSAC threshold sweep derive
    /// from it. The synthetic homes (`[dataset.homesim] seed`), FAB-MAP's
    /// vocabulary (`[fabmap] seed`) and the bootstrap (`[evaluation] seed`)
    /// have seeds of their own.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Where the images come from.
    pub dataset: DatasetSource,
    /// Another dataset whose training runs the learned parts (the LUT, the
    /// same-place models, the RANSAC threshold, the FAB-MAP vocabulary)
    /// learn from, in place of `[dataset]`'s own: same keys as
    /// `[dataset]`; its images must be read as the same camera. Default:
    /// none, `[dataset]`'s training runs.
    #[serde(default)]
    pub training: Option<DatasetSource>,
    /// SURF detection and description (docs/design.md §3).
    #[serde(default)]
    pub features: features::SurfConfig,
    /// Descriptor matching (docs/design.md §3).
    #[serde(default)]
    pub matching: correspondences::MatchConfig,
    /// Which pairs are evaluated (docs/design.md §5).
    #[serde(default)]
    pub pairs: PairsConfig,
    /// The measures to evaluate, in report order.
    #[serde(default = "default_measures")]
    pub measures: Vec<MeasureKind>,
    /// The RANSAC measure (Eq. 4.2) and the sweep that picks its threshold.
    #[serde(default)]
    pub ransac: RansacSection,
    /// The LUT measure (Eq. 4.3–4.5); `bins` is set per measure.
    #[serde(default)]
    pub lut: lut::LutConfig,
    /// The LUT posteriors that are not in the chapter (`-win`, `-same`).
    #[serde(default)]
    pub lut_posteriors: LutPosteriorSection,
    /// FAB-MAP 2.0 (docs/design.md §4.4).
    #[serde(default)]
    pub fabmap: fabmap::FabmapConfig,
    /// Which images FAB-MAP sees and how its vocabulary is learned.
    #[serde(default)]
    pub fabmap_protocol: FabmapProtocol,
    /// Metrics of the evaluation (docs/design.md §5).
    #[serde(default)]
    pub evaluation: metrics::MetricsConfig,
    /// What the report shows.
    #[serde(default)]
    pub report: ReportConfig,
    /// Run the whole experiment once per generator seed of the synthetic
    /// homes and summarise the spread ([`crate::sweep`]). Default: none (one
    /// run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepConfig>,
}

/// A sweep over generated home sets: one set of homes is one sample.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// The generator seeds (`[dataset.homesim] seed`), 2 to 50 distinct
    /// values up to 2⁶³ − 1; each gives its own homes, runs and report.
    pub generator_seeds: Vec<u64>,
}

fn default_seed() -> u64 {
    20_101
}

/// The source of the dataset.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "lowercase", deny_unknown_fields)]
pub enum DatasetSource {
    /// Homes rendered by `homesim`, cached by the hash of the generator config.
    Synthetic {
        /// The preset the generator config starts from.
        #[serde(default)]
        preset: HomesimPreset,
        /// The generator config (the preset with this file's overrides applied).
        #[serde(default)]
        homesim: toml::Table,
    },
    /// A dataset folder in the format of the README (recorded or rendered).
    Folder {
        /// The folder, relative to the config file's folder or absolute.
        path: PathBuf,
    },
}

/// Named starting points of the synthetic homes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HomesimPreset {
    /// The chapter's scale: three evaluation runs with 5147 images, a training run.
    #[default]
    Chapter,
    /// A few hundred images.
    Quick,
    /// A few dozen small images, for tests.
    Tiny,
}

impl EvalConfig {
    /// The seeds RANSAC's poses are estimated with on `pairs` evaluation
    /// pairs ([`RansacSection::pose_seeds_for`]); 1 without RANSAC.
    pub fn ransac_pose_seeds(&self, pairs: usize) -> usize {
        if self.measures.contains(&MeasureKind::Ransac) {
            self.ransac.pose_seeds_for(pairs as u64)
        } else {
            1
        }
    }
}

impl HomesimPreset {
    fn config(self) -> homesim::HomesimConfig {
        match self {
            HomesimPreset::Chapter => homesim::HomesimConfig::default(),
            HomesimPreset::Quick => homesim::HomesimConfig::quick(),
            HomesimPreset::Tiny => homesim::HomesimConfig::tiny(),
        }
    }
}

/// Which pairs are evaluated (docs/design.md §5).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PairsConfig {
    /// Fraction of all unordered evaluation pairs drawn without replacement.
    /// Default: every pair when the evaluation images have at most
    /// [`ALL_PAIRS_UP_TO`] pairs, else 0.1 (the chapter's).
    pub fraction: Option<f64>,
    /// Fraction of the training run's unordered pairs that train the LUTs,
    /// the RANSAC sweep and the same-place models, drawn without
    /// replacement (default 1.0: every pair, as the chapter's LUT). Below 1, for
    /// measuring how the learned measures depend on the training-set size.
    pub training_fraction: f64,
}

impl Default for PairsConfig {
    fn default() -> Self {
        Self {
            fraction: None,
            training_fraction: 1.0,
        }
    }
}

/// Datasets with at most this many evaluation pairs evaluate every pair
/// unless `[pairs] fraction` says otherwise.
pub const ALL_PAIRS_UP_TO: u64 = 200_000;

/// Datasets with at least this many evaluation images give FAB-MAP every
/// 10th (the chapter's protocol) unless `[fabmap_protocol] every` says
/// otherwise; smaller ones give it every image.
pub const FABMAP_EVERY_10TH_FROM: usize = 1000;

impl PairsConfig {
    /// The fraction of evaluation pairs drawn from `total` pairs, and
    /// whether it is the default's choice.
    pub fn fraction_for(&self, total: u64) -> (f64, bool) {
        match self.fraction {
            Some(fraction) => (fraction, false),
            None if total <= ALL_PAIRS_UP_TO => (1.0, true),
            None => (0.1, true),
        }
    }
}

impl FabmapProtocol {
    /// FAB-MAP's k for `images` evaluation images, and whether it is the
    /// default's choice.
    pub fn every_for(&self, images: usize) -> (usize, bool) {
        match self.every {
            Some(every) => (every, false),
            None if images >= FABMAP_EVERY_10TH_FROM => (10, true),
            None => (1, true),
        }
    }
}

/// FAB-MAP's protocol (docs/design.md §4.4, chapter §4.4.3).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FabmapProtocol {
    /// FAB-MAP sees every k-th evaluation image. Default: 10 (the
    /// chapter's) when the evaluation runs have at least
    /// [`FABMAP_EVERY_10TH_FROM`] images, else 1.
    pub every: Option<usize>,
    /// At most this many training descriptors, drawn with the FAB-MAP seed,
    /// feed k-means (default 40 000): each iteration costs k × n × dim.
    pub vocabulary_descriptors: usize,
}

impl Default for FabmapProtocol {
    fn default() -> Self {
        Self {
            every: None,
            vocabulary_descriptors: 40_000,
        }
    }
}

/// A similarity measure of the chapter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum MeasureKind {
    /// Matches over the mean feature count (Eq. 4.1).
    Features,
    /// Inliers of the planar pose from RANSAC (Eq. 4.2).
    Ransac,
    /// The learned lookup-table likelihood (Eq. 4.5) with `bins` per axis.
    Lut {
        /// Bins per axis, N (the chapter: 128 and 16).
        bins: u16,
        /// Which posterior is the similarity (default: the chapter's best bin).
        #[serde(default)]
        posterior: LutPosterior,
    },
    /// FAB-MAP 2.0 on every k-th image.
    Fabmap,
}

impl MeasureKind {
    /// The measure's name in tables and figures (`LUT128`, …).
    pub fn label(&self) -> String {
        match self {
            MeasureKind::Features => "Features".into(),
            MeasureKind::Ransac => "RANSAC".into(),
            MeasureKind::Lut { bins, posterior } => format!("LUT{bins}{}", posterior.suffix()),
            MeasureKind::Fabmap => "FAB-MAP".into(),
        }
    }
}

/// The posterior a LUT measure reports as its similarity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LutPosterior {
    /// Eq. 4.5: the posterior mass of the best (θ, φ) bin.
    #[default]
    BestBin,
    /// Not in the chapter: the posterior mass of the best rotation bin with
    /// the translation direction φ summed out (φ is weakly observable at
    /// short baselines, so the best-bin mass of a true pair spreads over its
    /// φ neighbours). Labelled `LUT<N>-rot`.
    BestRotation,
    /// Not in the chapter: the posterior mass of the best rotation window
    /// `±lut_posteriors.rotation_window_rad`, φ summed out: the same width
    /// for every N, so LUT16 and LUT128 compare (`lut::LutWindowScore`).
    /// Labelled `LUT<N>-win`.
    RotationWindow,
    /// Not in the chapter: the probability that the two images show the
    /// same place (`evaluation.same_place_radius_m`), by Bayes over "same
    /// place" (the LUT likelihood, any pose) and "chance matches", with the
    /// match count and the prior learned on the training run
    /// (`lut::SamePlaceModel`). Labelled `LUT<N>-same`.
    SamePlace,
}

impl LutPosterior {
    /// What the label adds to `LUT<N>`.
    pub fn suffix(self) -> &'static str {
        match self {
            LutPosterior::BestBin => "",
            LutPosterior::BestRotation => "-rot",
            LutPosterior::RotationWindow => "-win",
            LutPosterior::SamePlace => "-same",
        }
    }

    /// Whether the similarity is the probability of the same place (the
    /// others are posteriors of a pose given the same place).
    pub fn is_same_place(self) -> bool {
        self == LutPosterior::SamePlace
    }
}

/// Settings of the LUT posteriors that are not in the chapter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LutPosteriorSection {
    /// Half-width δ of the rotation window of `LUT<N>-win`, radians, in
    /// `(0, π/2]`. Default π/16 (0.196): the window is one LUT16 bin wide,
    /// eight LUT128 bins.
    pub rotation_window_rad: f64,
    /// Additive smoothing of the chance-match histogram `h0(D, Z)` of
    /// `LUT<N>-same`, counts per cell, > 0. Default 1.0 (the LUT's α).
    pub chance_alpha: f64,
    /// The prior of `LUT<N>-same`: `"adapted"` (default) fits P(same place)
    /// to the evaluated pairs without their labels (`lut::adapt_prior`),
    /// `"training"` keeps the training run's share of same-place pairs.
    /// Only the probabilities change, not the ranking.
    pub same_place_prior: SamePlacePrior,
}

/// Where the prior of the same-place probability comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SamePlacePrior {
    /// Fitted to the evaluated pairs by EM on their likelihood ratios.
    #[default]
    Adapted,
    /// The training run's share of same-place pairs.
    Training,
}

impl Default for LutPosteriorSection {
    fn default() -> Self {
        Self {
            rotation_window_rad: std::f64::consts::PI / 16.0,
            chance_alpha: 1.0,
            same_place_prior: SamePlacePrior::Adapted,
        }
    }
}

fn default_measures() -> Vec<MeasureKind> {
    let lut = |bins, posterior| MeasureKind::Lut { bins, posterior };
    vec![
        MeasureKind::Features,
        MeasureKind::Ransac,
        lut(128, LutPosterior::BestBin),
        lut(16, LutPosterior::BestBin),
        lut(128, LutPosterior::BestRotation),
        lut(16, LutPosterior::BestRotation),
        lut(128, LutPosterior::RotationWindow),
        lut(16, LutPosterior::RotationWindow),
        lut(128, LutPosterior::SamePlace),
        lut(16, LutPosterior::SamePlace),
        MeasureKind::Fabmap,
    ]
}

/// The RANSAC measure and its threshold sweep.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RansacSection {
    /// The estimator's settings; its threshold is replaced by the sweep's
    /// choice when `sweep_thresholds_px` is not empty.
    pub estimator: pose::RansacConfig,
    /// Candidate thresholds c for the sweep on the training run, in pixels of
    /// the panorama's azimuth step (converted to radians); empty: no sweep.
    pub sweep_thresholds_px: Vec<f64>,
    /// At most this many training pairs (with a baseline of at most
    /// `sweep_max_baseline_m`) enter the sweep (default 4000).
    pub sweep_max_pairs: usize,
    /// Training pairs further apart than this are left out of the sweep,
    /// metres (default 1.5): the pose is only meaningful where views overlap.
    pub sweep_max_baseline_m: f64,
    /// RANSAC's poses are estimated with this many seeds (the run's seed,
    /// then seed + 1, …) for the spread of the pose-success table; the
    /// rankings use the first. Default: 5 up to [`ALL_PAIRS_UP_TO`]
    /// evaluation pairs (where one seed's luck shows), else 1. At most 100.
    pub pose_seeds: Option<usize>,
}

impl RansacSection {
    /// The number of RANSAC seeds for `pairs` evaluation pairs.
    pub fn pose_seeds_for(&self, pairs: u64) -> usize {
        match self.pose_seeds {
            Some(seeds) => seeds,
            None if pairs <= ALL_PAIRS_UP_TO => 5,
            None => 1,
        }
    }
}

impl Default for RansacSection {
    fn default() -> Self {
        Self {
            estimator: pose::RansacConfig::default(),
            sweep_thresholds_px: vec![0.5, 1.0, 2.0, 3.0, 5.0, 8.0],
            sweep_max_pairs: 4000,
            sweep_max_baseline_m: 1.5,
            pose_seeds: None,
        }
    }
}

/// What the report shows.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReportConfig {
    /// Panoramas on the contact sheet (default 12).
    pub contact_sheet_images: usize,
    /// Images shown with their keypoints drawn (default 3).
    pub keypoint_images: usize,
}

impl Default for ReportConfig {
    fn default() -> Self {
        Self {
            contact_sheet_images: 12,
            keypoint_images: 3,
        }
    }
}

/// A loaded configuration and where it came from.
#[derive(Clone, Debug)]
pub struct LoadedConfig {
    /// The configuration.
    pub config: EvalConfig,
    /// The folder of the config file (relative dataset paths start here).
    pub base_dir: PathBuf,
}

impl LoadedConfig {
    /// The generator config of a synthetic dataset (the preset with the
    /// file's overrides); `None` for a dataset folder.
    pub fn homesim(&self) -> Result<Option<homesim::HomesimConfig>> {
        self.homesim_of(&self.config.dataset)
    }

    /// The folder of a dataset given by path.
    pub fn dataset_folder(&self) -> Option<PathBuf> {
        self.folder_of(&self.config.dataset)
    }

    /// The generator config of a synthetic source; `None` for a folder.
    pub fn homesim_of(&self, source: &DatasetSource) -> Result<Option<homesim::HomesimConfig>> {
        match source {
            DatasetSource::Synthetic { preset, homesim } => {
                Ok(Some(apply_overrides(preset.config(), homesim)?))
            }
            DatasetSource::Folder { .. } => Ok(None),
        }
    }

    /// The folder of a source given by path (relative to the config file).
    pub fn folder_of(&self, source: &DatasetSource) -> Option<PathBuf> {
        match source {
            DatasetSource::Folder { path } => Some(self.base_dir.join(path)),
            DatasetSource::Synthetic { .. } => None,
        }
    }
}

/// Overlays the keys of `overrides` on the serialised `base`, table by table
/// (arrays and values are replaced whole), and reads the result back
/// strictly, so an unknown key in the overrides is an error naming it.
fn apply_overrides<T>(base: T, overrides: &toml::Table) -> Result<T>
where
    T: Serialize + for<'de> Deserialize<'de>,
{
    fn merge(into: &mut toml::Table, from: &toml::Table) {
        for (key, value) in from {
            match (into.get_mut(key), value) {
                (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
                _ => {
                    into.insert(key.clone(), value.clone());
                }
            }
        }
    }
    let mut table = toml::Table::try_from(&base).context("serialising the preset")?;
    merge(&mut table, overrides);
    T::deserialize(toml::Value::Table(table)).map_err(|e| anyhow::anyhow!("[dataset.homesim]: {e}"))
}

/// Reads, parses and validates a configuration file.
pub fn load(path: &Path) -> Result<LoadedConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the configuration {}", path.display()))?;
    let config: EvalConfig =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    refuse_ignored_keys(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let loaded = LoadedConfig { config, base_dir };
    validate(&loaded).with_context(|| format!("{}: invalid configuration", path.display()))?;
    Ok(loaded)
}

/// Keys the schema would accept and then ignore: `[lut] n_bins` (each LUT
/// measure sets its own) and anything but `kind` on a measure without
/// parameters.
fn refuse_ignored_keys(text: &str) -> Result<()> {
    let table: toml::Table = toml::from_str(text)?;
    if table
        .get("lut")
        .and_then(toml::Value::as_table)
        .is_some_and(|lut| lut.contains_key("n_bins"))
    {
        bail!("lut.n_bins: each LUT measure sets its bins ([[measures]] kind = \"lut\", bins = N)");
    }
    let measures = table.get("measures").and_then(toml::Value::as_array);
    for (k, measure) in measures.into_iter().flatten().enumerate() {
        let Some(measure) = measure.as_table() else {
            continue;
        };
        let kind = measure
            .get("kind")
            .and_then(toml::Value::as_str)
            .unwrap_or("");
        if kind != "lut"
            && let Some(key) = measure.keys().find(|key| key.as_str() != "kind")
        {
            bail!("measures[{k}].{key}: a {kind:?} measure takes no parameters");
        }
    }
    Ok(())
}

fn validate(loaded: &LoadedConfig) -> Result<()> {
    let config = &loaded.config;
    if config.name.is_empty()
        || config.name.chars().all(|c| c == '.')
        || !config
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        bail!(
            "name: {:?} must be non-empty, use only letters, digits, '-', '_' or '.', and not be only dots (it names the report folder)",
            config.name
        );
    }
    if let Some(fraction) = config.pairs.fraction
        && !(fraction > 0.0 && fraction <= 1.0)
    {
        bail!("pairs.fraction: must be in (0, 1], got {fraction}");
    }
    if !(config.pairs.training_fraction > 0.0 && config.pairs.training_fraction <= 1.0) {
        bail!(
            "pairs.training_fraction: must be in (0, 1], got {}",
            config.pairs.training_fraction
        );
    }
    if config.fabmap_protocol.every == Some(0) {
        bail!("fabmap_protocol.every: must be at least 1");
    }
    if config.fabmap_protocol.vocabulary_descriptors == 0 {
        bail!("fabmap_protocol.vocabulary_descriptors: must be at least 1");
    }
    if config.measures.is_empty() {
        bail!("measures: at least one measure is required");
    }
    if let Some(sweep) = &config.sweep {
        let seeds = &sweep.generator_seeds;
        if !(2..=50).contains(&seeds.len()) {
            bail!(
                "sweep.generator_seeds: give 2 to 50 seeds, got {}",
                seeds.len()
            );
        }
        for (k, seed) in seeds.iter().enumerate() {
            if seeds[..k].contains(seed) {
                bail!("sweep.generator_seeds[{k}]: {seed} is listed twice");
            }
            if *seed > i64::MAX as u64 {
                bail!("sweep.generator_seeds[{k}]: {seed} is above 2^63 - 1");
            }
        }
        if !matches!(config.dataset, DatasetSource::Synthetic { .. }) {
            bail!(
                "sweep: a seed sweep needs a synthetic dataset ([dataset] source = \"synthetic\")"
            );
        }
    }
    // The shared LUT settings first, so that their errors name `lut`, not a measure.
    config
        .lut
        .validate()
        .map_err(|e| anyhow::anyhow!("lut: {e}"))?;
    for (k, measure) in config.measures.iter().enumerate() {
        if config.measures[..k].contains(measure) {
            bail!("measures[{k}]: {} is listed twice", measure.label());
        }
        if let MeasureKind::Lut { bins, posterior } = measure {
            let mut lut = config.lut;
            lut.n_bins = *bins;
            lut.validate()
                .map_err(|e| anyhow::anyhow!("measures[{k}].bins: {e}"))?;
            let window = config.lut_posteriors.rotation_window_rad;
            let bin_width = std::f64::consts::TAU / f64::from(*bins);
            if *posterior == LutPosterior::RotationWindow
                && window >= std::f64::consts::PI - bin_width
            {
                bail!(
                    "measures[{k}]: a rotation window of ±{window} rad leaves no mass outside \
                     it with {bins} bins; use more bins or a narrower window"
                );
            }
        }
    }
    for (k, c) in config.ransac.sweep_thresholds_px.iter().enumerate() {
        if !(c.is_finite() && *c > 0.0) {
            bail!("ransac.sweep_thresholds_px[{k}]: must be positive, got {c}");
        }
    }
    let window = config.lut_posteriors.rotation_window_rad;
    if !(window > 0.0 && window <= std::f64::consts::FRAC_PI_2) {
        bail!("lut_posteriors.rotation_window_rad: must be in (0, π/2], got {window}");
    }
    let alpha = config.lut_posteriors.chance_alpha;
    if !(alpha.is_finite() && alpha > 0.0) {
        bail!("lut_posteriors.chance_alpha: must be a count > 0, got {alpha}");
    }
    if config.ransac.sweep_max_baseline_m.is_nan() || config.ransac.sweep_max_baseline_m <= 0.0 {
        bail!("ransac.sweep_max_baseline_m: must be positive");
    }
    config
        .features
        .validate()
        .map_err(|e| anyhow::anyhow!("features: {e}"))?;
    config
        .matching
        .validate()
        .map_err(|e| anyhow::anyhow!("matching: {e}"))?;
    config
        .ransac
        .estimator
        .validate()
        .map_err(|e| anyhow::anyhow!("ransac.estimator: {e}"))?;
    if let Some(seeds) = config.ransac.pose_seeds
        && !(1..=100).contains(&seeds)
    {
        bail!("ransac.pose_seeds: must be from 1 to 100, got {seeds}");
    }
    config
        .fabmap
        .validate()
        .map_err(|e| anyhow::anyhow!("fabmap: {e}"))?;
    config
        .evaluation
        .validate()
        .map_err(|e| anyhow::anyhow!("evaluation: {e}"))?;
    let sources = std::iter::once(("dataset", &config.dataset))
        .chain(config.training.as_ref().map(|source| ("training", source)));
    for (section, source) in sources {
        if let Some(homesim) = loaded.homesim_of(source)? {
            homesim
                .validate()
                .map_err(|e| anyhow::anyhow!("{section}.homesim: {e}"))?;
        }
        if let Some(folder) = loaded.folder_of(source)
            && !folder.join(dataset::format::DATASET_TOML).is_file()
        {
            bail!("{section}.path: {} holds no dataset.toml", folder.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load_text(text: &str) -> Result<LoadedConfig> {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("run.toml");
        std::fs::write(&path, text).expect("write");
        load(&path)
    }

    const MINIMAL: &str = "name = \"t\"\n[dataset]\nsource = \"synthetic\"\npreset = \"tiny\"\n";

    #[test]
    fn every_shipped_configuration_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut names = Vec::new();
        for folder in [dir.clone(), dir.join("experiments")] {
            for entry in std::fs::read_dir(&folder).expect("configs/ and configs/experiments/") {
                let path = entry.expect("entry").path();
                if path.extension().is_some_and(|e| e == "toml") {
                    let loaded =
                        load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                    names.push(loaded.config.name);
                }
            }
        }
        // Configurations of real datasets, which a clone does not have:
        // valid but for the missing folder, which the error names.
        let real = dir.join("real");
        let mut real_configs = 0;
        for entry in std::fs::read_dir(&real).expect("configs/real/") {
            let path = entry.expect("entry").path();
            let text = std::fs::read_to_string(&path).expect("readable");
            let table: toml::Table = toml::from_str(&text).expect("TOML");
            let folder = table["dataset"]["path"].as_str().expect("a folder dataset");
            match load(&path) {
                Ok(loaded) => names.push(loaded.config.name),
                Err(error) => {
                    let message = format!("{error:#}");
                    assert!(message.contains(folder), "{}: {message}", path.display());
                }
            }
            real_configs += 1;
        }
        assert!(real_configs >= 1);
        names.sort();
        assert!(names.contains(&"homes".to_string()), "{names:?}");
        assert!(names.contains(&"homes-seeds".to_string()), "{names:?}");
        assert!(
            names.contains(&"lut-training-1of9-kernel1".to_string()),
            "{names:?}"
        );
    }

    #[test]
    fn sweeps_are_checked() {
        let sweep = |seeds: &str| format!("{MINIMAL}[sweep]\ngenerator_seeds = {seeds}\n");
        assert!(load_text(&sweep("[1, 2]")).is_ok());
        for (seeds, field) in [("[1]", "2 to 50"), ("[1, 1]", "listed twice")] {
            let error = load_text(&sweep(seeds)).expect_err("refused");
            assert!(format!("{error:#}").contains(field), "{error:#}");
        }
        let folder = "name = \"t\"\n[dataset]\nsource = \"folder\"\npath = \"x\"\n[sweep]\ngenerator_seeds = [1, 2]\n";
        let error = load_text(folder).expect_err("refused");
        assert!(format!("{error:#}").contains("synthetic"), "{error:#}");
    }

    #[test]
    fn minimal_config_takes_the_defaults() {
        let loaded = load_text(MINIMAL).expect("valid");
        assert_eq!(loaded.config.measures.len(), 11);
        assert_eq!(loaded.config.pairs.fraction, None);
        assert_eq!(
            loaded.config.pairs.fraction_for(ALL_PAIRS_UP_TO),
            (1.0, true)
        );
        assert_eq!(
            loaded.config.pairs.fraction_for(ALL_PAIRS_UP_TO + 1),
            (0.1, true)
        );
        assert_eq!(loaded.config.fabmap_protocol.every_for(999), (1, true));
        assert_eq!(loaded.config.fabmap_protocol.every_for(1000), (10, true));
        let homesim = loaded.homesim().expect("preset").expect("synthetic");
        assert_eq!(
            homesim.runs.len(),
            homesim::HomesimConfig::tiny().runs.len()
        );
    }

    #[test]
    fn unknown_keys_are_named() {
        let error = load_text(&format!("{MINIMAL}colour = true\n")).expect_err("refused");
        assert!(format!("{error:#}").contains("colour"), "{error:#}");
        let error = load_text(&format!(
            "{MINIMAL}[matching]\nratio = 0.8\nmutual = true\n"
        ))
        .expect_err("refused");
        assert!(format!("{error:#}").contains("mutual"), "{error:#}");
        let error =
            load_text(&format!("{MINIMAL}[dataset.homesim]\nsed = 3\n")).expect_err("refused");
        assert!(format!("{error:#}").contains("sed"), "{error:#}");
        let error =
            load_text(&format!("{MINIMAL}[[measures]]\nkind = \"sift\"\n")).expect_err("refused");
        assert!(format!("{error:#}").contains("sift"), "{error:#}");
    }

    #[test]
    fn lut_posterior_settings_are_checked() {
        let error_of = |text: &str| format!("{:#}", load_text(text).expect_err("refused"));
        let error = error_of(&format!(
            "{MINIMAL}[lut_posteriors]\nrotation_window_rad = 2.0\n"
        ));
        assert!(
            error.contains("lut_posteriors.rotation_window_rad"),
            "{error}"
        );
        let error = error_of(&format!("{MINIMAL}[lut_posteriors]\nchance_alpha = 0.0\n"));
        assert!(error.contains("lut_posteriors.chance_alpha"), "{error}");
        let error = error_of(&format!(
            "{MINIMAL}[lut_posteriors]\nsame_place_prior = \"guess\"\n"
        ));
        assert!(error.contains("same_place_prior"), "{error}");
        // With N = 3 (bins of 2π/3) a window of ±1.5 rad leaves no bin out.
        let error = error_of(&format!(
            "{MINIMAL}[lut_posteriors]\nrotation_window_rad = 1.5\n\
             [[measures]]\nkind = \"lut\"\nbins = 3\nposterior = \"rotation_window\"\n"
        ));
        assert!(error.contains("measures[0]"), "{error}");
        let error = error_of(&format!(
            "{MINIMAL}[evaluation]\nsame_place_radius_m = 3.0\nother_place_radius_m = 2.0\n"
        ));
        assert!(error.contains("other_place_radius_m"), "{error}");
        let loaded = load_text(&format!(
            "{MINIMAL}[lut_posteriors]\nsame_place_prior = \"training\"\n\
             [[measures]]\nkind = \"lut\"\nbins = 16\nposterior = \"same_place\"\n"
        ))
        .expect("valid");
        assert_eq!(loaded.config.measures[0].label(), "LUT16-same");
        assert_eq!(
            loaded.config.lut_posteriors.same_place_prior,
            SamePlacePrior::Training
        );
    }

    #[test]
    fn out_of_range_values_are_named() {
        let error = load_text(&format!("{MINIMAL}[pairs]\nfraction = 1.5\n")).expect_err("refused");
        assert!(format!("{error:#}").contains("pairs.fraction"), "{error:#}");
        let error = load_text(&format!("{MINIMAL}[matching]\nratio = 2.0\n")).expect_err("refused");
        assert!(format!("{error:#}").contains("matching"), "{error:#}");
        let twice =
            format!("{MINIMAL}[[measures]]\nkind = \"ransac\"\n[[measures]]\nkind = \"ransac\"\n");
        let error = load_text(&twice).expect_err("refused");
        assert!(format!("{error:#}").contains("measures[1]"), "{error:#}");
        let error = load_text("name = \"bad name\"\n[dataset]\nsource = \"synthetic\"\n")
            .expect_err("refused");
        assert!(format!("{error:#}").contains("name"), "{error:#}");
        // Keys that would be ignored, and errors that name the right key.
        for (section, key) in [
            ("[lut]\nn_bins = 64", "lut.n_bins"),
            (
                "[[measures]]\nkind = \"fabmap\"\nbins = 16",
                "measures[0].bins",
            ),
            (
                "[[measures]]\nkind = \"lut\"\nbins = 16\n[lut]\nalpha = -1.0",
                "lut: ",
            ),
        ] {
            let error = load_text(&format!("{MINIMAL}{section}\n")).expect_err("refused");
            let text = format!("{error:#}");
            assert!(text.contains(key), "{key}: {text}");
            if key == "lut: " {
                assert!(!text.contains("measures["), "{text}");
            }
        }
        // Sizes that would abort on an allocation or never finish.
        for (section, key) in [
            (
                "[evaluation]\nbootstrap_replicates = 4294967295",
                "bootstrap_replicates",
            ),
            (
                "[ransac.estimator]\nmax_trials = 9223372036854775807",
                "max_trials",
            ),
            ("[ransac]\npose_seeds = 1000", "pose_seeds"),
            (
                "[fabmap.vocabulary]\nmethod = \"kmeans\"\nk = 2000000",
                "vocabulary.k",
            ),
        ] {
            let error = load_text(&format!("{MINIMAL}{section}\n")).expect_err("refused");
            assert!(format!("{error:#}").contains(key), "{key}: {error:#}");
        }
    }

    #[test]
    fn a_report_name_cannot_leave_the_reports_folder() {
        let with_name = |name: &str| MINIMAL.replace("name = \"t\"", &format!("name = {name:?}"));
        for name in [".", "..", "...", "a/b", ""] {
            let error = load_text(&with_name(name)).expect_err("refused");
            assert!(format!("{error:#}").contains("name:"), "{name}: {error:#}");
        }
        assert!(load_text(&with_name("run.2")).is_ok());
    }

    #[test]
    fn a_missing_dataset_folder_is_named() {
        let error = load_text("name = \"t\"\n[dataset]\nsource = \"folder\"\npath = \"nowhere\"\n")
            .expect_err("refused");
        assert!(format!("{error:#}").contains("nowhere"), "{error:#}");
    }
}
