//! Assembling and writing the report of a run.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, anyhow};
use correspondences::Match;
use dataset::{Dataset, ImageId, PairId};
use metrics::{HomeId, Poses, ScoredPair};

use super::figures::{
    self, ConnectivityFigure, Curve, HeatMapFigure, HistogramFigure, Link, RocFigure,
};
use super::html::{self, PageFigure};
use super::tables::{self, PerPairTiming};
use super::{DatasetSummary, MeasureSummary, RunSummary, Summary, ThresholdChoice};
use crate::config::LoadedConfig;
use crate::stages::StageLog;
use crate::stages::dataset_stage::PreparedDataset;
use crate::stages::fabmap_stage::FabmapResult;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::scoring::{MeasureScores, PairTruth, home_names};
use crate::stages::training_stage::SweepResult;

/// One measure's pairs, ready for the metrics.
pub struct EvaluatedMeasure {
    /// `Features`, `RANSAC`, `LUT128`, …
    pub label: String,
    /// Whether pose success is evaluated.
    pub poses: Poses,
    /// The evaluated pairs.
    pub pair_ids: Vec<PairId>,
    /// Their scores and correctness, index-aligned with `pair_ids`.
    pub pairs: Vec<ScoredPair>,
    /// Room recognition within homes: the pairs of one home whose images
    /// both have a room, with room indices in place of home indices (and
    /// no pose correctness: pose success is the home tables'); `None`
    /// without room labels.
    pub room_pairs: Option<RoomPairs>,
    /// Per pair, the chapter's similarity and the estimated θ (pairwise
    /// measures only), for `pairs.parquet`.
    pub columns: Option<(Vec<f64>, Vec<Option<f64>>)>,
    /// Pairs without a pose estimate (pose measures only).
    pub pairs_without_pose: Option<u64>,
    /// Pose success of same-home pairs by camera distance (pose measures only).
    pub pose_by_distance: Option<Vec<PoseSuccessBin>>,
    /// How well the similarity predicts "same home" and "same place", for
    /// measures whose similarity is a probability.
    pub calibration: Option<MeasureCalibration>,
    /// The prior of a same-place probability.
    pub prior: Option<crate::stages::scoring::PriorChoice>,
}

/// The upper ends of the distance bins of the pose-success table, metres
/// (the last bin is open).
pub const POSE_DISTANCE_BINS_M: [f64; 3] = [1.0, 2.0, 4.0];

/// Pose success of the same-home pairs whose cameras are in one distance bin.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PoseSuccessBin {
    /// Lower end of the bin, metres.
    pub from_m: f64,
    /// Upper end, metres (`None`: open).
    pub to_m: Option<f64>,
    /// Same-home pairs in the bin.
    pub pairs: u64,
    /// Of them, pairs whose estimated θ is within the pose-success threshold
    /// (a pair without a pose counts as a failure).
    pub correct: u64,
    /// The fewest and most correct pairs over the measure's seeds, for a
    /// measure estimated with several (RANSAC on small datasets).
    pub correct_over_seeds: Option<(u64, u64)>,
}

impl PoseSuccessBin {
    /// The bins of same-home pairs given as (distance, pose correct).
    pub fn table(pairs: impl Iterator<Item = (f64, bool)>) -> Vec<Self> {
        let mut bins: Vec<Self> = std::iter::once(0.0)
            .chain(POSE_DISTANCE_BINS_M)
            .enumerate()
            .map(|(k, from_m)| Self {
                from_m,
                to_m: POSE_DISTANCE_BINS_M.get(k).copied(),
                pairs: 0,
                correct: 0,
                correct_over_seeds: None,
            })
            .collect();
        for (distance, correct) in pairs {
            let k = POSE_DISTANCE_BINS_M
                .iter()
                .position(|&to| distance < to)
                .unwrap_or(POSE_DISTANCE_BINS_M.len());
            bins[k].pairs += 1;
            bins[k].correct += u64::from(correct);
        }
        bins
    }
}

/// The calibration of a probabilistic measure's similarity against the two
/// events it could be read as predicting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MeasureCalibration {
    /// Against "the two images are of the same home".
    pub same_home: metrics::Calibration,
    /// Against "same home, cameras within `same_place_radius_m`", over the
    /// pairs that are either that or another place (`MetricsConfig::same_place`).
    pub same_place: metrics::Calibration,
    /// The same-place calibration of the pairs within each home, then of
    /// the pairs across homes (`"across homes"`), where there are any.
    pub same_place_by_home: Vec<(String, metrics::Calibration)>,
}

/// One pair as the calibration sees it: its probability, the homes of its
/// two images and the distance between the cameras.
struct CalibratedPair {
    probability: f64,
    homes: (u16, u16),
    distance_m: f64,
}

impl MeasureCalibration {
    /// The calibration of the pairs' probabilities.
    fn of(
        pairs: &[CalibratedPair],
        home_names: &[String],
        config: &metrics::MetricsConfig,
    ) -> Result<Self> {
        let bins = config.calibration_bins;
        let same_home: Vec<bool> = pairs.iter().map(|p| p.homes.0 == p.homes.1).collect();
        let probabilities: Vec<f64> = pairs.iter().map(|p| p.probability).collect();
        let place = |keep: &dyn Fn(&CalibratedPair) -> bool| -> (Vec<f64>, Vec<bool>) {
            pairs
                .iter()
                .filter(|p| keep(p))
                .filter_map(|p| {
                    let event = config.same_place(p.homes.0 == p.homes.1, p.distance_m)?;
                    Some((p.probability, event))
                })
                .unzip()
        };
        let (place_probabilities, same_place) = place(&|_| true);
        let mut by_home = Vec::new();
        let groups = (0..home_names.len())
            .map(|h| (home_names[h].clone(), Some(h as u16)))
            .chain([("across homes".to_string(), None)]);
        for (name, home) in groups {
            let (p, event) = place(&|pair| match home {
                Some(h) => pair.homes == (h, h),
                None => pair.homes.0 != pair.homes.1,
            });
            if !p.is_empty() {
                by_home.push((name, metrics::calibration(&p, &event, bins)?));
            }
        }
        Ok(Self {
            same_home: metrics::calibration(&probabilities, &same_home, bins)?,
            same_place: metrics::calibration(&place_probabilities, &same_place, bins)?,
            same_place_by_home: by_home,
        })
    }
}

impl EvaluatedMeasure {
    /// A pairwise measure on the evaluation pairs.
    /// `reseeded` holds the same measure's scores under other seeds (its
    /// poses' spread enters the pose-success table).
    pub fn from_pairwise(
        scores: &MeasureScores,
        truth: &[PairTruth],
        home_names: &[String],
        config: &metrics::MetricsConfig,
        reseeded: &[MeasureScores],
    ) -> Result<Self> {
        let pose_threshold_rad = config.pose_success_threshold_rad;
        let pairs: Vec<ScoredPair> = scores
            .scores
            .iter()
            .zip(truth)
            .map(|(s, t)| ScoredPair {
                score: s.rank_score,
                home_i: HomeId(t.home_i),
                home_j: HomeId(t.home_j),
                pose_correct: if scores.estimates_pose && t.home_i == t.home_j {
                    s.theta_rad.map(|theta| {
                        metrics::pose_success(theta, t.pose.theta_rad, pose_threshold_rad)
                    })
                } else {
                    None
                },
            })
            .collect();
        let room_pairs = room_pairs(pairs.iter().zip(truth).map(|(p, t)| {
            let rooms = (t.home_i == t.home_j).then_some((t.room_i, t.room_j));
            (p, rooms)
        }));
        let calibration = scores
            .similarity_is_probability
            .then(|| {
                let pairs: Vec<CalibratedPair> = scores
                    .scores
                    .iter()
                    .zip(truth)
                    .map(|(s, t)| CalibratedPair {
                        probability: s.similarity,
                        homes: (t.home_i, t.home_j),
                        distance_m: t.baseline_m,
                    })
                    .collect();
                MeasureCalibration::of(&pairs, home_names, config)
            })
            .transpose()
            .with_context(|| format!("calibrating {}", scores.label))?;
        let pose_table = |scores: &MeasureScores| {
            PoseSuccessBin::table(
                scores
                    .scores
                    .iter()
                    .zip(truth)
                    .filter(|(_, t)| t.home_i == t.home_j)
                    .map(|(s, t)| {
                        let correct = s.theta_rad.is_some_and(|theta| {
                            metrics::pose_success(theta, t.pose.theta_rad, pose_threshold_rad)
                        });
                        (t.baseline_m, correct)
                    }),
            )
        };
        let pose_by_distance = scores.estimates_pose.then(|| {
            let mut bins = pose_table(scores);
            if !reseeded.is_empty() {
                let others: Vec<Vec<PoseSuccessBin>> = reseeded.iter().map(pose_table).collect();
                for (k, bin) in bins.iter_mut().enumerate() {
                    let counts = others.iter().map(|o| o[k].correct).chain([bin.correct]);
                    let (low, high) =
                        counts.fold((u64::MAX, 0), |(lo, hi), c| (lo.min(c), hi.max(c)));
                    bin.correct_over_seeds = Some((low, high));
                }
            }
            bins
        });
        Ok(Self {
            label: scores.label.clone(),
            pose_by_distance,
            poses: if scores.estimates_pose {
                Poses::Estimated
            } else {
                Poses::NotEstimated
            },
            pair_ids: truth.iter().map(|t| t.pair).collect(),
            pairs,
            room_pairs,
            columns: Some((
                scores.scores.iter().map(|s| s.similarity).collect(),
                scores.scores.iter().map(|s| s.theta_rad).collect(),
            )),
            pairs_without_pose: scores.estimates_pose.then(|| {
                scores
                    .scores
                    .iter()
                    .filter(|s| s.theta_rad.is_none())
                    .count() as u64
            }),
            calibration,
            prior: scores.prior,
        })
    }

    /// FAB-MAP on every pair of its sequence; its `p(L_j | Z_i)` is a
    /// probability, so it is calibrated too.
    pub fn from_fabmap(
        result: &FabmapResult,
        dataset: &Dataset,
        config: &metrics::MetricsConfig,
    ) -> Result<Self> {
        let homes = home_names(dataset);
        let home = |id: ImageId| {
            HomeId(
                homes
                    .iter()
                    .position(|h| h == dataset.home_of(id))
                    .expect("listed home") as u16,
            )
        };
        let pairs: Vec<ScoredPair> = result
            .pairs
            .iter()
            .zip(&result.scores)
            .map(|(p, &score)| ScoredPair {
                score,
                home_i: home(p.lo()),
                home_j: home(p.hi()),
                pose_correct: None,
            })
            .collect();
        let rooms = crate::stages::scoring::room_indices(dataset);
        let room_pairs = room_pairs(pairs.iter().zip(&result.pairs).map(|(scored, p)| {
            let same_home = dataset.home_of(p.lo()) == dataset.home_of(p.hi());
            (
                scored,
                same_home.then(|| (rooms[p.lo().index()], rooms[p.hi().index()])),
            )
        }));
        let calibrated: Vec<CalibratedPair> = result
            .pairs
            .iter()
            .zip(&result.scores)
            .map(|(p, &probability)| CalibratedPair {
                probability,
                homes: (home(p.lo()).0, home(p.hi()).0),
                distance_m: dataset
                    .camera_pose(p.lo())
                    .distance_m(&dataset.camera_pose(p.hi())),
            })
            .collect();
        let calibration =
            MeasureCalibration::of(&calibrated, &homes, config).context("calibrating FAB-MAP")?;
        Ok(Self {
            label: "FAB-MAP".into(),
            poses: Poses::NotEstimated,
            pair_ids: result.pairs.clone(),
            pairs,
            room_pairs,
            columns: None,
            pairs_without_pose: None,
            pose_by_distance: None,
            calibration: Some(calibration),
            prior: None,
        })
    }
}

/// The pairs of room recognition (see [`EvaluatedMeasure::room_pairs`]).
#[derive(Clone, Debug)]
pub struct RoomPairs {
    /// The pairs, with room indices in place of home indices.
    pub pairs: Vec<ScoredPair>,
    /// The index of each among the measure's pairs.
    pub of_pair: Vec<usize>,
}

/// The room-recognition pairs of scored pairs, each given with its two
/// rooms when its images are of one home; `None` when no pair of one home
/// has rooms on both images.
fn room_pairs<'a>(
    pairs: impl Iterator<Item = (&'a ScoredPair, Option<(Option<u16>, Option<u16>)>)>,
) -> Option<RoomPairs> {
    let mut within = RoomPairs {
        pairs: Vec::new(),
        of_pair: Vec::new(),
    };
    for (k, (pair, rooms)) in pairs.enumerate() {
        if let Some((Some(i), Some(j))) = rooms {
            within.pairs.push(ScoredPair {
                home_i: HomeId(i),
                home_j: HomeId(j),
                pose_correct: None,
                ..*pair
            });
            within.of_pair.push(k);
        }
    }
    (!within.pairs.is_empty()).then_some(within)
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

/// Everything the report is made from.
pub struct ReportInputs<'a> {
    /// The report folder.
    pub out_dir: &'a Path,
    /// The configuration.
    pub loaded: &'a LoadedConfig,
    /// The dataset (and the scenario for synthetic homes).
    pub prepared: &'a PreparedDataset,
    /// Every image's features.
    pub features: &'a ImageFeatures,
    /// Home names, in confusion-matrix order.
    pub homes: &'a [String],
    /// Ground truth of the evaluation pairs.
    pub truth: &'a [PairTruth],
    /// Every measure's pairs.
    pub evaluated: &'a [EvaluatedMeasure],
    /// The RANSAC threshold sweep.
    pub sweep: Option<&'a SweepResult>,
    /// Training pairs matched.
    pub training_pairs: u64,
    /// The pair fraction and FAB-MAP's k as applied.
    pub protocol: &'a crate::stages::matching_stage::Protocol,
    /// The RANSAC measure, if it ran (its inliers are drawn on the pages
    /// of mistakes).
    pub ransac: Option<&'a crate::stages::scoring::RansacMeasure>,
    /// Time per pair of matching and of each measure.
    pub timings: &'a [PerPairTiming],
    /// The LUT heat map, if a LUT measure ran.
    pub heat_map: Option<&'a HeatMap>,
    /// The stages so far.
    pub log: &'a StageLog,
    /// The dataset's realism figures.
    pub realism: &'a crate::stages::realism::Realism,
    /// How the training counts fill each LUT table.
    pub lut_tables: &'a [super::LutTableSummary],
}

/// Evaluates every measure and writes the whole report; returns what
/// `summary.json` holds.
pub fn write_report(inputs: &ReportInputs<'_>) -> Result<Summary> {
    // The report is written into a sibling folder and swapped in whole, so
    // that the folder never mixes two runs (or a run that failed half-way).
    let staging = staging_folder(inputs.out_dir)?;
    let out = staging.as_path();
    let config = &inputs.loaded.config;
    let dataset = &inputs.prepared.dataset;
    let mut summaries = Vec::new();
    let mut fabmap_summary = None;
    let mut home_curves = Vec::new();
    let mut zoom_curves = Vec::new();
    let mut pose_curves = Vec::new();
    let mut room_curves = Vec::new();
    let rooms = crate::stages::scoring::room_names(dataset);
    let mut page = Vec::new();
    let positions = placed_positions(dataset);
    for (series, m) in inputs.evaluated.iter().enumerate() {
        let evaluation =
            metrics::evaluate(&m.pairs, inputs.homes.len(), m.poses, &config.evaluation)
                .map_err(|e| anyhow!("evaluating {}: {e}", m.label))?;
        if let Some(roc) = &evaluation.home_roc {
            home_curves.push(Curve {
                label: m.label.clone(),
                series,
                points: thinned(&roc.curve_points(), 1.0, 1.0),
            });
            let (fa_max, recall_max) = (
                config.evaluation.zoom_false_alarm_rate_max,
                config.evaluation.zoom_recall_max,
            );
            zoom_curves.push(Curve {
                label: m.label.clone(),
                series,
                points: thinned(&roc.zoomed(fa_max, recall_max), fa_max, recall_max),
            });
        }
        if let Some(roc) = &evaluation.pose_roc {
            let (fa_max, recall_max) = (config.evaluation.zoom_false_alarm_rate_max * 10.0, 0.2);
            pose_curves.push(Curve {
                label: m.label.clone(),
                series,
                points: thinned(&roc.zoomed(fa_max, recall_max), fa_max, recall_max),
            });
        }
        // Connectivity graph of the top K links (Fig. 4.2–4.4).
        let k = evaluation.summary.confusion.k;
        let links = evaluation
            .ranking
            .top_links(k, config.evaluation.link_intensity)
            .map_err(|e| anyhow!("links of {}: {e}", m.label))?;
        let drawn: Vec<Link> = links
            .iter()
            .map(|l| {
                let pair = m.pair_ids[l.pair_index as usize];
                let p = &m.pairs[l.pair_index as usize];
                Link {
                    from: positions[pair.lo().index()],
                    to: positions[pair.hi().index()],
                    intensity: l.intensity,
                    cross_home: !p.same_home(),
                }
            })
            .collect();
        let stem = format!("connectivity_{}", slug(&m.label));
        let used: Vec<(f64, f64)> = if m.columns.is_none() {
            let mut images: Vec<ImageId> =
                m.pair_ids.iter().flat_map(|p| [p.lo(), p.hi()]).collect();
            images.sort_unstable();
            images.dedup();
            images.iter().map(|i| positions[i.index()]).collect()
        } else {
            evaluation_positions(dataset, &positions)
        };
        let title = format!("{}: top {} links", m.label, k);
        figures::save(
            &out.join(&stem),
            (1000, 520),
            &ConnectivityFigure {
                title: &title,
                positions: &used,
                links: &drawn,
            },
        )?;
        page.push(PageFigure {
            stem,
            has_svg: true,
            caption: format!("{title} (red: between homes)"),
        });
        let room_metrics = match &m.room_pairs {
            Some(room_pairs) => {
                let evaluation = metrics::evaluate(
                    &room_pairs.pairs,
                    rooms.len(),
                    Poses::NotEstimated,
                    &config.evaluation,
                )
                .map_err(|e| anyhow!("evaluating {} on rooms: {e}", m.label))?;
                if let Some(roc) = &evaluation.home_roc {
                    room_curves.push(Curve {
                        series,
                        label: m.label.clone(),
                        points: thinned(&roc.curve_points(), 1.0, 1.0),
                    });
                }
                Some(evaluation.summary)
            }
            None => None,
        };
        let summary = MeasureSummary {
            label: m.label.clone(),
            metrics: evaluation.summary,
            rooms: room_metrics,
            pose_by_distance: m.pose_by_distance.clone(),
            pairs_without_pose: m.pairs_without_pose,
            calibration: m.calibration.clone(),
            same_place_prior: m.prior,
        };
        if m.columns.is_none() {
            fabmap_summary = Some(summary);
        } else {
            summaries.push(summary);
        }
    }
    for (stem, title, curves, x_max, y_max) in [
        (
            "roc_home",
            "Home recognition (Fig. 4.5a)",
            &home_curves,
            1.0,
            1.0,
        ),
        (
            "roc_home_zoom",
            "Home recognition, zoomed (Fig. 4.5b)",
            &zoom_curves,
            config.evaluation.zoom_false_alarm_rate_max,
            config.evaluation.zoom_recall_max,
        ),
        (
            "roc_pose",
            "Pose success (Fig. 4.6)",
            &pose_curves,
            config.evaluation.zoom_false_alarm_rate_max * 10.0,
            0.2,
        ),
        (
            "roc_room",
            "Room recognition within homes",
            &room_curves,
            1.0,
            1.0,
        ),
    ] {
        if curves.is_empty() {
            continue;
        }
        figures::save(
            &out.join(stem),
            (760, 560),
            &RocFigure {
                title,
                curves,
                x_max,
                y_max,
            },
        )?;
        page.push(PageFigure {
            stem: stem.into(),
            has_svg: true,
            caption: title.into(),
        });
    }
    if let Some(heat) = inputs.heat_map {
        let title = format!("LUT{} log-likelihood over (θ, φ)", heat.n);
        let caption = format!(
            "{title} of training pair {}–{} ({} correspondences); the cross marks the ground truth",
            heat.pair.lo().0,
            heat.pair.hi().0,
            heat.correspondences
        );
        figures::save(
            &out.join("lut_heat_map"),
            (640, 620),
            &HeatMapFigure {
                title: &title,
                values: &heat.values,
                n: heat.n,
                mark_theta_phi: Some(heat.truth),
            },
        )?;
        page.push(PageFigure {
            stem: "lut_heat_map".into(),
            has_svg: true,
            caption,
        });
    }
    write_feature_histogram(out, dataset, inputs.features, inputs.homes, &mut page)?;
    write_realism_figure(out, inputs.realism, &mut page)?;
    write_reliability_figure(
        out,
        inputs.evaluated,
        config.evaluation.same_place_radius_m,
        &mut page,
    )?;
    super::pictures::write_dataset_pictures(
        out,
        inputs.prepared,
        inputs.features,
        &config.report,
        &mut page,
    )?;

    let measures: Vec<&MeasureSummary> = summaries.iter().chain(fabmap_summary.as_ref()).collect();
    let ordering = super::compare_ordering(&measures);
    let summary = Summary {
        name: config.name.clone(),
        versions: versions(),
        config: serde_json::to_value(config)?,
        dataset: dataset_summary(inputs, rooms),
        ransac_threshold: inputs.sweep.map(|s| ThresholdChoice {
            chosen_rad: s.chosen_rad,
            sweep: serde_json::to_value(s).expect("the sweep serialises"),
        }),
        measures: summaries,
        fabmap: fabmap_summary,
        ordering,
        realism: inputs.realism.clone(),
        lut_tables: inputs.lut_tables.to_vec(),
    };
    let mut json = serde_json::to_string_pretty(&summary)?;
    json.push('\n');
    dataset::write_atomic(&out.join("summary.json"), json.as_bytes())?;
    let tables = tables::markdown(
        &summary,
        inputs.timings,
        config.evaluation.same_place_radius_m,
    );
    dataset::write_atomic(&out.join("tables.md"), tables.as_bytes())?;
    let timings = serde_json::json!({
        "stages": inputs.log.records.iter().map(|r| serde_json::json!({
            "stage": r.name, "seconds": r.seconds, "provenance": format!("{:?}", r.provenance),
        })).collect::<Vec<_>>(),
        "per_pair": inputs.timings,
        "peak_memory_mib": peak_memory_mib(),
    });
    dataset::write_atomic(
        &out.join("timings.json"),
        serde_json::to_string_pretty(&timings)?.as_bytes(),
    )?;
    super::parquet::write_pairs(
        &out.join("pairs.parquet"),
        dataset,
        inputs.truth,
        inputs.evaluated,
    )?;
    let pages = super::why::write_pages(&super::why::WhyInputs {
        out_dir: out,
        prepared: inputs.prepared,
        features: inputs.features,
        matching: &config.matching,
        ransac: inputs.ransac,
        evaluated: inputs.evaluated,
    })?;
    let title = format!("{}: image similarity for view-based mapping", config.name);
    dataset::write_atomic(
        &out.join("index.html"),
        html::page(&title, &tables, &page, &pages).as_bytes(),
    )?;
    swap_into_place(&staging, inputs.out_dir)?;
    Ok(summary)
}

/// A new empty folder beside `target`, named after it, for writing a
/// report that [`swap_into_place`] then puts at `target`. Folders that
/// earlier runs left (killed before the swap; their process is gone) are
/// removed first.
fn staging_folder(target: &Path) -> Result<std::path::PathBuf> {
    let parent = target.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let prefix = format!(".{name}.");
    for entry in
        std::fs::read_dir(parent).with_context(|| format!("listing {}", parent.display()))?
    {
        let entry = entry?;
        let file_name = entry.file_name().to_string_lossy().into_owned();
        // `.<name>.<pid>.writing` or `.old` of a process that is gone.
        let Some(middle) = file_name.strip_prefix(&prefix).and_then(|rest| {
            rest.strip_suffix(".writing")
                .or_else(|| rest.strip_suffix(".old"))
        }) else {
            continue;
        };
        let gone = Path::new("/proc/self").exists()
            && middle
                .parse::<u32>()
                .is_ok_and(|pid| !Path::new(&format!("/proc/{pid}")).exists());
        if gone && entry.path().is_dir() {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
    let staging = parent.join(format!(".{name}.{}.writing", std::process::id()));
    std::fs::create_dir_all(&staging).with_context(|| format!("creating {}", staging.display()))?;
    Ok(staging)
}

/// Puts the finished report folder `staging` at `target`: the previous
/// report is moved aside, the new one renamed into place, the old one
/// removed. At every moment `target` is one whole report (or, between the
/// two renames, absent).
fn swap_into_place(staging: &Path, target: &Path) -> Result<()> {
    let aside = staging.with_extension("old");
    if target.exists() {
        std::fs::rename(target, &aside)
            .with_context(|| format!("moving the previous report {} aside", target.display()))?;
    }
    std::fs::rename(staging, target)
        .with_context(|| format!("moving the report into {}", target.display()))?;
    if aside.exists() {
        std::fs::remove_dir_all(&aside)
            .with_context(|| format!("removing the previous report {}", aside.display()))?;
    }
    Ok(())
}

/// A file-name-safe form of a label.
pub(crate) fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect()
}

/// A curve thinned to about a thousandth of each axis, as plot points.
fn thinned(points: &[metrics::CurvePoint], x_range: f64, y_range: f64) -> Vec<(f64, f64)> {
    metrics::thin_curve(points, x_range / 1000.0, y_range / 1000.0)
        .iter()
        .map(|p| (p.false_alarm_rate, p.recall))
        .collect()
}

/// Every image's ground-truth position with the homes placed side by side
/// (Fig. 4.2–4.4): each home is shifted right of the previous one.
fn placed_positions(dataset: &Dataset) -> Vec<(f64, f64)> {
    let homes = home_names(dataset);
    let mut bounds = vec![(f64::MAX, f64::MIN, f64::MAX); homes.len()];
    let home_of = |k: usize| {
        homes
            .iter()
            .position(|h| *h == dataset.runs[dataset.images[k].run].home)
            .expect("listed")
    };
    for (k, image) in dataset.images.iter().enumerate() {
        let b = &mut bounds[home_of(k)];
        b.0 = b.0.min(image.pose.x_m);
        b.1 = b.1.max(image.pose.x_m);
        b.2 = b.2.min(image.pose.y_m);
    }
    let mut shift = Vec::with_capacity(homes.len());
    let mut x = 0.0;
    for b in &bounds {
        shift.push((x - b.0, -b.2));
        x += (b.1 - b.0) + 3.0;
    }
    dataset
        .images
        .iter()
        .enumerate()
        .map(|(k, image)| {
            let (dx, dy) = shift[home_of(k)];
            (image.pose.x_m + dx, image.pose.y_m + dy)
        })
        .collect()
}

fn evaluation_positions(dataset: &Dataset, positions: &[(f64, f64)]) -> Vec<(f64, f64)> {
    (0..dataset.images.len())
        .filter(|&k| dataset.runs[dataset.images[k].run].role == dataset::RunRole::Evaluation)
        .map(|k| positions[k])
        .collect()
}

fn dataset_summary(inputs: &ReportInputs<'_>, rooms: Vec<String>) -> DatasetSummary {
    let dataset = &inputs.prepared.dataset;
    let features = inputs.features;
    let runs = dataset
        .runs
        .iter()
        .enumerate()
        .map(|(r, run)| {
            let counts: Vec<u64> = dataset
                .run_images(r)
                .iter()
                .map(|i| features.per_image[i.index()].len() as u64)
                .collect();
            RunSummary {
                name: run.name.clone(),
                home: run.home.clone(),
                role: format!("{:?}", run.role).to_lowercase(),
                images: counts.len() as u64,
                mean_features: counts.iter().sum::<u64>() as f64 / counts.len().max(1) as f64,
                min_features: counts.iter().min().copied().unwrap_or(0),
                max_features: counts.iter().max().copied().unwrap_or(0),
            }
        })
        .collect();
    DatasetSummary {
        name: dataset.name.clone(),
        synthetic: inputs.prepared.scenario.is_some(),
        homes: inputs.homes.to_vec(),
        rooms,
        protocol: inputs.protocol.clone(),
        runs,
        evaluation_pairs: inputs.truth.len() as u64,
        training_pairs: inputs.training_pairs,
    }
}

fn write_feature_histogram(
    out: &Path,
    dataset: &Dataset,
    features: &ImageFeatures,
    homes: &[String],
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let max = features
        .per_image
        .iter()
        .map(|f| f.len())
        .max()
        .unwrap_or(0);
    let bin_width = ((max as f64 / 40.0).ceil()).max(1.0);
    let bins = (max as f64 / bin_width) as usize + 1;
    let groups: Vec<(String, Vec<u64>)> = homes
        .iter()
        .map(|home| {
            let mut counts = vec![0u64; bins];
            for (k, f) in features.per_image.iter().enumerate() {
                if dataset.home_of(ImageId(k as u32)) == home {
                    counts[(f.len() as f64 / bin_width) as usize] += 1;
                }
            }
            (home.clone(), counts)
        })
        .collect();
    let title = "Features per image, by home";
    figures::save(
        &out.join("features_per_image"),
        (760, 480),
        &HistogramFigure {
            title,
            x_desc: "features per image (F_i)",
            groups: &groups,
            bin_width,
        },
    )?;
    page.push(PageFigure {
        stem: "features_per_image".into(),
        has_svg: true,
        caption: title.into(),
    });
    Ok(())
}

/// Mean matches and RANSAC inliers of same-home pairs against the distance
/// between the poses (bin centres; the open last bin drawn at 1.25 × its
/// lower edge), in the same room and through walls, with the unrelated
/// control's median matches as a flat line where there is one.
fn write_realism_figure(
    out: &Path,
    realism: &crate::stages::realism::Realism,
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let centre = |b: &crate::stages::realism::DistanceBin| match b.to_m {
        Some(to) => 0.5 * (b.from_m + to),
        None => 1.25 * b.from_m,
    };
    let group = |same: Option<bool>| match same {
        Some(true) => ", same room",
        Some(false) => ", different rooms",
        None => "",
    };
    let mut curves = Vec::new();
    for same in [Some(true), Some(false), None] {
        let bins: Vec<_> = realism
            .by_distance
            .iter()
            .filter(|b| b.same_room == same && b.pairs > 0)
            .collect();
        if bins.is_empty() {
            continue;
        }
        curves.push(figures::Curve {
            series: curves.len(),
            label: format!("matches{}", group(same)),
            points: bins.iter().map(|b| (centre(b), b.mean_matches)).collect(),
        });
        curves.push(figures::Curve {
            series: curves.len(),
            label: format!("RANSAC inliers{}", group(same)),
            points: bins.iter().map(|b| (centre(b), b.mean_inliers)).collect(),
        });
    }
    let x_max = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(1.0, f64::max)
        * 1.05;
    if let Some(u) = &realism.unrelated {
        curves.push(figures::Curve {
            series: figures::REFERENCE_SERIES,
            label: "median matches, unrelated pairs".into(),
            points: vec![
                (0.0, u.matches.median as f64),
                (x_max, u.matches.median as f64),
            ],
        });
    }
    let y_max = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .fold(1.0, f64::max)
        * 1.1;
    let title = "Same-home pairs: matches and inliers by distance";
    figures::save(
        &out.join("realism_by_distance"),
        (760, 480),
        &figures::LineFigure {
            title,
            x_desc: "distance between the two poses (m)",
            y_desc: "mean per pair",
            curves: &curves,
            x_max,
            y_max,
        },
    )?;
    page.push(PageFigure {
        stem: "realism_by_distance".into(),
        has_svg: true,
        caption: title.into(),
    });
    Ok(())
}

/// The reliability diagrams against "same place" of every probabilistic
/// measure: mean predicted probability against the observed frequency in
/// the bins with at least [`tables::CALIBRATION_MIN_PAIRS`] pairs, with the
/// diagonal of a calibrated measure.
fn write_reliability_figure(
    out: &Path,
    evaluated: &[EvaluatedMeasure],
    radius_m: f64,
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let mut curves = vec![Curve {
        label: "calibrated".into(),
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        series: figures::REFERENCE_SERIES,
    }];
    curves.extend(evaluated.iter().enumerate().filter_map(|(series, m)| {
        let bins = &m.calibration.as_ref()?.same_place.bins;
        let points = bins
            .iter()
            .filter(|b| b.pairs >= tables::CALIBRATION_MIN_PAIRS)
            .filter_map(|b| Some((b.mean_predicted?, b.observed?)))
            .collect();
        Some(Curve {
            label: m.label.clone(),
            points,
            series,
        })
    }));
    if curves.len() == 1 {
        return Ok(());
    }
    let title = format!("Reliability against \"same place\" (same home, within {radius_m} m)");
    figures::save(
        &out.join("reliability_same_place"),
        (760, 620),
        &figures::LineFigure {
            title: &title,
            x_desc: "predicted probability (bin mean)",
            y_desc: "observed frequency",
            curves: &curves,
            x_max: 1.0,
            y_max: 1.0,
        },
    )?;
    page.push(PageFigure {
        stem: "reliability_same_place".into(),
        has_svg: true,
        caption: format!(
            "{title}: bins of at least {} pairs",
            tables::CALIBRATION_MIN_PAIRS
        ),
    });
    Ok(())
}

fn versions() -> BTreeMap<String, String> {
    BTreeMap::from([(
        "view-similarity".to_string(),
        env!("CARGO_PKG_VERSION").to_string(),
    )])
}

/// Peak resident memory of this process (VmHWM), MiB; `None` where
/// `/proc` does not tell.
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_folder_is_replaced_whole() {
        let reports = tempfile::tempdir().expect("tempdir");
        let target = reports.path().join("run");
        std::fs::create_dir_all(&target).expect("old report");
        std::fs::write(target.join("from_the_old_run.html"), "old").expect("old file");
        // A folder left by a killed run (a pid that cannot exist).
        let leftover = reports.path().join(".run.4294967295.writing");
        std::fs::create_dir_all(&leftover).expect("leftover");
        let staging = staging_folder(&target).expect("staging");
        assert!(!leftover.exists(), "a dead run's folder is removed");
        std::fs::write(staging.join("index.html"), "new").expect("new file");
        // The old report is whole until the swap.
        assert!(target.join("from_the_old_run.html").is_file());
        swap_into_place(&staging, &target).expect("swap");
        let names: Vec<String> = std::fs::read_dir(&target)
            .expect("report")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            vec!["index.html".to_string()],
            "nothing of the old run is left"
        );
        let siblings = std::fs::read_dir(reports.path()).expect("reports").count();
        assert_eq!(siblings, 1, "no staging or old folder is left");
    }
}
