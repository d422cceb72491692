//! The report of a run in `reports/<name>/`: `summary.json` (every number
//! of the tables, the config and the versions; no timings, so it is
//! reproducible), `timings.json`, `pairs.parquet`, `tables.md` (our numbers
//! beside the chapter's), the figures, and an `index.html` that shows it all.

pub mod figures;
pub mod html;
pub mod parquet;
pub mod pictures;
pub mod tables;
pub mod why;
pub mod write;

use std::collections::BTreeMap;

use serde::Serialize;

pub use crate::stages::evaluation::MeasureSummary;

/// Every reproducible number of a run (`summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The run's name.
    pub name: String,
    /// Versions of the crates that computed it.
    pub versions: BTreeMap<String, String>,
    /// The configuration, as parsed (with defaults filled in).
    pub config: serde_json::Value,
    /// What the dataset holds.
    pub dataset: DatasetSummary,
    /// The RANSAC threshold chosen on the training run.
    pub ransac_threshold: Option<ThresholdChoice>,
    /// One entry per pairwise measure, in configuration order.
    pub measures: Vec<MeasureSummary>,
    /// FAB-MAP on every k-th image, if configured.
    pub fabmap: Option<MeasureSummary>,
    /// How our ordering of the measures by onset compares with the chapter's.
    pub ordering: OrderingComparison,
    /// How realistic the dataset looks to the measures.
    pub realism: crate::stages::realism::Realism,
    /// How the training counts fill each LUT table, one per N.
    pub lut_tables: Vec<LutTableSummary>,
}

/// One LUT table's occupancy.
#[derive(Clone, Debug, Serialize)]
pub struct LutTableSummary {
    /// N.
    pub n_bins: u16,
    /// The table file, relative to the cache folder (`eval pose --lut
    /// <cache>/<file>` scores pairs with it).
    pub file: String,
    /// Its counts.
    pub occupancy: lut::TableOccupancy,
}

/// What the dataset holds.
#[derive(Clone, Debug, Serialize)]
pub struct DatasetSummary {
    /// The dataset's name.
    pub name: String,
    /// Whether the homes are the project's synthetic ones (else a dataset folder).
    pub synthetic: bool,
    /// The homes, in the order of the confusion matrices' rows.
    pub homes: Vec<String>,
    /// The rooms (`home/room`), in the order of the room confusion
    /// matrices' rows; empty without room labels.
    pub rooms: Vec<String>,
    /// The pair fraction and FAB-MAP's k as applied to this dataset.
    pub protocol: crate::stages::matching_stage::Protocol,
    /// One entry per run.
    pub runs: Vec<RunSummary>,
    /// Evaluated pairs (the sample).
    pub evaluation_pairs: u64,
    /// Training pairs matched for the LUT.
    pub training_pairs: u64,
}

/// One run of the dataset.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// The run's name.
    pub name: String,
    /// Its home.
    pub home: String,
    /// `evaluation` or `training`.
    pub role: String,
    /// Images in the run.
    pub images: u64,
    /// Mean features per image (F_i).
    pub mean_features: f64,
    /// Fewest features in an image.
    pub min_features: u64,
    /// Most features in an image.
    pub max_features: u64,
}

/// The RANSAC threshold sweep on the training run and its choice.
#[derive(Clone, Debug, Serialize)]
pub struct ThresholdChoice {
    /// The chosen threshold c, radians.
    pub chosen_rad: f64,
    /// The sweep's rows, as the pose crate reports them.
    pub sweep: serde_json::Value,
}

/// Our onset ordering against the chapter's (Table 4.2).
#[derive(Clone, Debug, Serialize)]
pub struct OrderingComparison {
    /// The chapter's ordering, best first, of the measures this run has.
    pub chapter: Vec<String>,
    /// Ours, best first (ties keep configuration order).
    pub ours: Vec<String>,
    /// Whether the two agree.
    pub same: bool,
}

/// The chapter's numbers (docs/design.md §6): onset, cross-home links in the top K,
/// time per pair in milliseconds.
pub const CHAPTER: [(&str, u64, &str, &str); 5] = [
    ("LUT128", 30_189, "0 of 30 000", "0.2"),
    ("LUT16", 27_314, "1 of 30 000", "0.01"),
    ("RANSAC", 26_402, "3 of 30 000", "0.1"),
    ("Features", 16_377, "179 of 30 000", "~0"),
    ("FAB-MAP", 430, "511 of 3 000", "–"),
];

/// Compares our onset ordering with the chapter's over the measures present.
pub fn compare_ordering(measures: &[&MeasureSummary]) -> OrderingComparison {
    let chapter: Vec<String> = CHAPTER
        .iter()
        .map(|(label, ..)| label.to_string())
        .filter(|label| measures.iter().any(|m| &m.label == label))
        .collect();
    let mut ours: Vec<&MeasureSummary> = measures
        .iter()
        .copied()
        .filter(|m| chapter.contains(&m.label))
        .collect();
    // Stable sort: equal onsets keep configuration order.
    ours.sort_by_key(|m| std::cmp::Reverse(m.metrics.home.onset.onset));
    let ours: Vec<String> = ours.iter().map(|m| m.label.clone()).collect();
    OrderingComparison {
        same: ours == chapter,
        chapter,
        ours,
    }
}
