//! Assembling and writing the report of a run.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use dataset::{Dataset, ImageId};

use super::figures::{
    self, ConnectivityFigure, Curve, HeatMapFigure, HistogramFigure, Link, RocFigure,
};
use super::html::{self, PageFigure};
use super::tables;
use super::{
    DatasetSummary, LutTableSummary, MeasureSummary, RunSummary, Summary, ThresholdChoice,
};
use crate::config::LoadedConfig;
use crate::measures::Learned;
use crate::stages::dataset_stage::PreparedDataset;
use crate::stages::evaluation::{self, CurvePoints, Curves, MeasureEvaluation};
use crate::stages::features_stage::ImageFeatures;
use crate::stages::ground_truth::{PairTruth, home_names, room_names};
use crate::stages::matching_stage::PairSets;
use crate::stages::training_stage::HeatMap;
use crate::stages::{PerPairTiming, StageLog};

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
    /// The pair lists and the protocol as applied.
    pub sets: &'a PairSets,
    /// Ground truth of the evaluation pairs.
    pub truth: &'a [PairTruth],
    /// What training chose (the RANSAC sweep, the LUT tables, the heat map).
    pub learned: &'a Learned,
    /// Every measure evaluated, in configuration order.
    pub evaluations: &'a [MeasureEvaluation],
    /// Time per pair of matching (each measure's is in its evaluation).
    pub matching_timing: &'a PerPairTiming,
    /// The dataset's realism figures.
    pub realism: &'a crate::stages::realism::Realism,
    /// The stages so far.
    pub log: &'a StageLog,
}

/// Writes the whole report; returns what `summary.json` holds.
pub fn write_report(inputs: &ReportInputs<'_>) -> Result<Summary> {
    // The report is written into a sibling folder and swapped in whole, so
    // that the folder never mixes two runs (or a run that failed half-way).
    let staging = staging_folder(inputs.out_dir)?;
    let out = staging.as_path();
    let config = &inputs.loaded.config;
    let dataset = &inputs.prepared.dataset;
    let mut page = Vec::new();
    write_connectivity_figures(out, dataset, inputs.evaluations, &mut page)?;
    write_roc_figures(out, inputs.evaluations, &config.evaluation, &mut page)?;
    if let Some(heat) = &inputs.learned.heat_map {
        write_heat_map(out, heat, &mut page)?;
    }
    let homes = home_names(dataset);
    write_feature_histogram(out, dataset, inputs.features, &homes, &mut page)?;
    write_realism_figure(out, inputs.realism, &mut page)?;
    write_reliability_figure(
        out,
        inputs.evaluations,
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
    let summary = summary_of(inputs)?;
    let mut json = serde_json::to_string_pretty(&summary)?;
    json.push('\n');
    dataset::write_atomic(&out.join("summary.json"), json.as_bytes())?;
    let timings: Vec<PerPairTiming> = std::iter::once(inputs.matching_timing.clone())
        .chain(inputs.evaluations.iter().map(|e| e.timing.clone()))
        .collect();
    let tables = tables::markdown(&summary, &timings, config.evaluation.same_place_radius_m);
    dataset::write_atomic(&out.join("tables.md"), tables.as_bytes())?;
    let timings = serde_json::json!({
        "stages": inputs.log.records.iter().map(|r| serde_json::json!({
            "stage": r.name, "seconds": r.seconds, "provenance": format!("{:?}", r.provenance),
        })).collect::<Vec<_>>(),
        "per_pair": timings,
        "peak_memory_mib": peak_memory_mib(),
        "machine": machine(config, inputs.features),
    });
    dataset::write_atomic(
        &out.join("timings.json"),
        serde_json::to_string_pretty(&timings)?.as_bytes(),
    )?;
    super::parquet::write_pairs(
        &out.join("pairs.parquet"),
        dataset,
        inputs.truth,
        inputs.evaluations,
    )?;
    let pages = super::why::write_pages(&super::why::WhyInputs {
        out_dir: out,
        prepared: inputs.prepared,
        features: inputs.features,
        matching: &config.matching,
        ransac: inputs.learned.ransac.as_ref(),
        evaluations: inputs.evaluations,
    })?;
    let title = format!("{}: image similarity for view-based mapping", config.name);
    dataset::write_atomic(
        &out.join("index.html"),
        html::page(&title, &tables, &page, &pages).as_bytes(),
    )?;
    swap_into_place(&staging, inputs.out_dir)?;
    Ok(summary)
}

/// What `summary.json` holds: the measures of the evaluation pairs in
/// configuration order, a sequence measure's (FAB-MAP's) apart.
fn summary_of(inputs: &ReportInputs<'_>) -> Result<Summary> {
    let config = &inputs.loaded.config;
    let (own, evaluation): (Vec<_>, Vec<_>) =
        (inputs.evaluations.iter()).partition(|e| e.measure.own_pairs);
    let summaries: Vec<MeasureSummary> = evaluation.iter().map(|e| e.summary.clone()).collect();
    let fabmap_summary = own.first().map(|e| e.summary.clone());
    let rooms = room_names(&inputs.prepared.dataset);
    let measures: Vec<&MeasureSummary> = summaries.iter().chain(fabmap_summary.as_ref()).collect();
    let ordering = super::compare_ordering(&measures);
    Ok(Summary {
        name: config.name.clone(),
        versions: versions(),
        config: serde_json::to_value(config)?,
        dataset: dataset_summary(inputs, rooms),
        ransac_threshold: inputs
            .learned
            .ransac_sweep
            .as_ref()
            .map(|s| ThresholdChoice {
                chosen_rad: s.chosen_rad,
                sweep: serde_json::to_value(s).expect("the sweep serialises"),
            }),
        measures: summaries,
        fabmap: fabmap_summary,
        ordering,
        realism: inputs.realism.clone(),
        lut_tables: (inputs.learned.lut_tables.iter())
            .map(|(table, file)| LutTableSummary {
                n_bins: table.n_bins(),
                file: file.clone(),
                occupancy: table.occupancy(),
            })
            .collect(),
    })
}

/// The connectivity graph of each measure's top K links (Fig. 4.2–4.4).
fn write_connectivity_figures(
    out: &Path,
    dataset: &Dataset,
    evaluations: &[MeasureEvaluation],
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let positions = placed_positions(dataset);
    for evaluation in evaluations {
        let m = &evaluation.measure;
        let drawn: Vec<Link> = evaluation
            .top_links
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
        let used: Vec<(f64, f64)> = if m.own_pairs {
            let mut images: Vec<ImageId> =
                m.pair_ids.iter().flat_map(|p| [p.lo(), p.hi()]).collect();
            images.sort_unstable();
            images.dedup();
            images.iter().map(|i| positions[i.index()]).collect()
        } else {
            evaluation_positions(dataset, &positions)
        };
        let title = format!(
            "{}: top {} links",
            m.label, evaluation.summary.metrics.confusion.k
        );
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
    }
    Ok(())
}

/// The ROC figures (Fig. 4.5, 4.6, and room recognition), each with the
/// curves of the measures that have one.
fn write_roc_figures(
    out: &Path,
    evaluations: &[MeasureEvaluation],
    config: &metrics::MetricsConfig,
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let curves_of = |curve: fn(&Curves) -> &Option<CurvePoints>| -> Vec<Curve> {
        (evaluations.iter().enumerate())
            .filter_map(|(series, e)| {
                Some(Curve {
                    label: e.measure.label.clone(),
                    series,
                    points: curve(&e.curves).clone()?,
                })
            })
            .collect()
    };
    let (home_curves, zoom_curves) = (curves_of(|c| &c.home), curves_of(|c| &c.home_zoom));
    let (pose_curves, room_curves) = (curves_of(|c| &c.pose), curves_of(|c| &c.room));
    let (home_zoom, pose_zoom) = (evaluation::home_zoom(config), evaluation::pose_zoom(config));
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
            home_zoom.0,
            home_zoom.1,
        ),
        (
            "roc_pose",
            "Pose success (Fig. 4.6)",
            &pose_curves,
            pose_zoom.0,
            pose_zoom.1,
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
    Ok(())
}

/// The LUT heat map of one training pair.
fn write_heat_map(out: &Path, heat: &HeatMap, page: &mut Vec<PageFigure>) -> Result<()> {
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
    Ok(())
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
        homes: home_names(dataset),
        rooms,
        protocol: inputs.sets.protocol.clone(),
        runs,
        evaluation_pairs: inputs.truth.len() as u64,
        training_pairs: inputs.sets.training.len() as u64,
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
    evaluations: &[MeasureEvaluation],
    radius_m: f64,
    page: &mut Vec<PageFigure>,
) -> Result<()> {
    let mut curves = vec![Curve {
        label: "calibrated".into(),
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        series: figures::REFERENCE_SERIES,
    }];
    curves.extend(evaluations.iter().enumerate().filter_map(|(series, e)| {
        let m = &e.measure;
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

/// The CPU the run ran on, its instruction-set extensions that the
/// kernels use, and the kernel each stage took on it (so that the times
/// per pair of Table 4.3 can be attributed).
fn machine(config: &crate::config::EvalConfig, features: &ImageFeatures) -> serde_json::Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find_map(|line| line.strip_prefix("model name"))
                .map(|rest| rest.trim_start_matches([' ', '\t', ':']).to_string())
        });
    let dim = features
        .per_image
        .iter()
        .map(|f| f.dim())
        .next()
        .unwrap_or(64);
    serde_json::json!({
        "cpu": cpu,
        "cpu_features": cpu_features(),
        "kernels": {
            "matching first pass": correspondences::first_pass_in_use(config.matching.first_pass, dim),
            "LUT votes": lut::VoteKernel::in_use().name(),
        },
    })
}

/// The instruction-set extensions the kernels choose among that this CPU has.
fn cpu_features() -> Vec<&'static str> {
    #[allow(unused_mut)]
    let mut found = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! detect {
            ($($feature:tt),*) => {
                $(if std::arch::is_x86_feature_detected!($feature) {
                    found.push($feature);
                })*
            };
        }
        detect!(
            "avx2",
            "fma",
            "avx512f",
            "avx512bw",
            "avx512vl",
            "avx512vnni",
            "avx512vbmi",
            "avx512bf16",
            "avxvnni"
        );
    }
    found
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
