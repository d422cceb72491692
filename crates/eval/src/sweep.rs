//! One set of generated homes is one sample: a bootstrap interval resamples
//! pairs, not homes, so two generator seeds can give onsets far outside
//! each other's intervals. A seed sweep (`[sweep] generator_seeds = […]`)
//! runs the whole experiment once per seed of the synthetic homes, each with
//! its own report in `<reports>/<name>/<name>-<seed>/`, and summarises the
//! spread in `<reports>/<name>/seeds.md` and `seeds.json`: per measure the
//! median and range of the onset and of the cross-home links in the top K,
//! each seed's ordering of the measures, and for every two measures in how
//! many seeds each came first.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::config::{DatasetSource, LoadedConfig};
use crate::pipeline;
use crate::report::tables::CALIBRATION_MIN_PAIRS;
use crate::report::{MeasureSummary, Summary};

/// What a sweep found.
#[derive(Clone, Debug, Serialize)]
pub struct SeedSweep {
    /// The sweep's name.
    pub name: String,
    /// The generator seeds, in run order.
    pub generator_seeds: Vec<u64>,
    /// One entry per measure, in configuration order.
    pub measures: Vec<SweptMeasure>,
    /// The chapter's ordering of the measures these runs have, best first.
    pub chapter_ordering: Vec<String>,
    /// Each seed's ordering by onset, best first.
    pub orderings: Vec<Vec<String>>,
    /// For each seed, whether its ordering is the chapter's.
    pub same_as_chapter: Vec<bool>,
    /// For every two measures: in how many seeds each had the larger onset.
    pub pairwise: Vec<PairwiseOnsets>,
}

/// One measure over the seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SweptMeasure {
    /// The measure's label.
    pub label: String,
    /// Onset per seed.
    pub onsets: Vec<u64>,
    /// Median, smallest and largest onset.
    pub onset: Spread,
    /// Cross-home links in the top K, per seed.
    pub cross_home_top_k: Vec<u64>,
    /// Their median, smallest and largest.
    pub cross_home: Spread,
    /// K per seed (it follows the number of same-home pairs).
    pub k: Vec<u64>,
    /// For a probabilistic measure, per seed: the same-place Brier score
    /// and the largest reliability gap over the bins with at least
    /// [`CALIBRATION_MIN_PAIRS`] pairs.
    pub same_place_calibration: Option<Vec<(f64, Option<f64>)>>,
}

/// Median (the mean of the middle two for an even count) and range.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// Smallest.
    pub min: u64,
    /// Largest.
    pub max: u64,
}

impl Spread {
    fn of(values: &[u64]) -> Self {
        let mut v = values.to_vec();
        v.sort_unstable();
        let n = v.len();
        let median = match n {
            0 => 0.0,
            _ if n % 2 == 1 => v[n / 2] as f64,
            _ => 0.5 * (v[n / 2 - 1] + v[n / 2]) as f64,
        };
        Self {
            median,
            min: v.first().copied().unwrap_or(0),
            max: v.last().copied().unwrap_or(0),
        }
    }
}

/// Two measures compared seed by seed.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PairwiseOnsets {
    /// The first measure (earlier in the configuration).
    pub a: String,
    /// The second.
    pub b: String,
    /// Seeds in which `a` had the larger onset.
    pub a_first: u64,
    /// Seeds in which `b` had.
    pub b_first: u64,
    /// Seeds with equal onsets.
    pub ties: u64,
}

/// Runs every seed of the sweep and writes the summary; returns its folder.
pub fn run(loaded: &LoadedConfig, cache_dir: &Path, reports_dir: &Path) -> Result<PathBuf> {
    let Some(sweep) = &loaded.config.sweep else {
        bail!("the configuration has no [sweep] section");
    };
    let name = loaded.config.name.clone();
    let out_dir = reports_dir.join(&name);
    let mut summaries = Vec::new();
    for (k, &seed) in sweep.generator_seeds.iter().enumerate() {
        eprintln!(
            "seed sweep {name}: generator seed {seed} ({} of {})",
            k + 1,
            sweep.generator_seeds.len()
        );
        let run = with_generator_seed(loaded, seed)?;
        let outcome = pipeline::run_loaded(&run, cache_dir, &out_dir)
            .with_context(|| format!("the run with generator seed {seed}"))?;
        summaries.push(outcome.summary);
    }
    let result = summarise(&name, &sweep.generator_seeds, &summaries);
    let mut json = serde_json::to_string_pretty(&result)?;
    json.push('\n');
    dataset::write_atomic(&out_dir.join("seeds.json"), json.as_bytes())?;
    dataset::write_atomic(&out_dir.join("seeds.md"), markdown(&result).as_bytes())?;
    eprintln!("seed sweep: {}", out_dir.join("seeds.md").display());
    Ok(out_dir)
}

/// The configuration of one seed's run: the generator seed set under
/// `[dataset.homesim]`, the name `<name>-<seed>`, no sweep.
fn with_generator_seed(loaded: &LoadedConfig, seed: u64) -> Result<LoadedConfig> {
    let mut run = loaded.clone();
    let DatasetSource::Synthetic { homesim, .. } = &mut run.config.dataset else {
        bail!("a seed sweep needs a synthetic dataset");
    };
    let value = i64::try_from(seed).context("sweep.generator_seeds: above 2^63 - 1")?;
    homesim.insert("seed".into(), toml::Value::Integer(value));
    run.config.name = format!("{}-{seed}", loaded.config.name);
    run.config.sweep = None;
    Ok(run)
}

fn all_measures(summary: &Summary) -> Vec<&MeasureSummary> {
    summary
        .measures
        .iter()
        .chain(summary.fabmap.as_ref())
        .collect()
}

/// The sweep's summary from each seed's run summary.
pub fn summarise(name: &str, seeds: &[u64], summaries: &[Summary]) -> SeedSweep {
    let labels: Vec<String> = summaries
        .first()
        .map(|s| all_measures(s).iter().map(|m| m.label.clone()).collect())
        .unwrap_or_default();
    let measures: Vec<SweptMeasure> = labels
        .iter()
        .map(|label| {
            let of_seed = |s: &Summary| {
                all_measures(s)
                    .into_iter()
                    .find(|m| &m.label == label)
                    .map(|m| {
                        (
                            m.metrics.home.onset.onset,
                            m.metrics.confusion.cross_home_links(),
                            m.metrics.confusion.k as u64,
                        )
                    })
                    .unwrap_or((0, 0, 0))
            };
            let rows: Vec<(u64, u64, u64)> = summaries.iter().map(of_seed).collect();
            let calibration: Option<Vec<(f64, Option<f64>)>> = summaries
                .iter()
                .map(|s| {
                    let m = all_measures(s).into_iter().find(|m| &m.label == label)?;
                    let c = &m.calibration.as_ref()?.same_place;
                    Some((c.brier, c.max_gap(CALIBRATION_MIN_PAIRS)))
                })
                .collect();
            let onsets: Vec<u64> = rows.iter().map(|r| r.0).collect();
            let cross: Vec<u64> = rows.iter().map(|r| r.1).collect();
            SweptMeasure {
                label: label.clone(),
                onset: Spread::of(&onsets),
                cross_home: Spread::of(&cross),
                onsets,
                cross_home_top_k: cross,
                k: rows.iter().map(|r| r.2).collect(),
                same_place_calibration: calibration,
            }
        })
        .collect();
    let mut pairwise = Vec::new();
    for (i, a) in measures.iter().enumerate() {
        for b in &measures[i + 1..] {
            let pairs = a.onsets.iter().zip(&b.onsets);
            pairwise.push(PairwiseOnsets {
                a: a.label.clone(),
                b: b.label.clone(),
                a_first: pairs.clone().filter(|(x, y)| x > y).count() as u64,
                b_first: pairs.clone().filter(|(x, y)| x < y).count() as u64,
                ties: pairs.filter(|(x, y)| x == y).count() as u64,
            });
        }
    }
    SeedSweep {
        name: name.to_string(),
        generator_seeds: seeds.to_vec(),
        measures,
        chapter_ordering: summaries
            .first()
            .map(|s| s.ordering.chapter.clone())
            .unwrap_or_default(),
        orderings: summaries.iter().map(|s| s.ordering.ours.clone()).collect(),
        same_as_chapter: summaries.iter().map(|s| s.ordering.same).collect(),
        pairwise,
    }
}

/// `seeds.md`.
pub fn markdown(s: &SeedSweep) -> String {
    let seeds: Vec<String> = s.generator_seeds.iter().map(u64::to_string).collect();
    let mut out = format!(
        "# {}: the experiment over {} generated home sets\n\nGenerator seeds: {}. Each seed's \
         full report is in `{}-<seed>/`.\n\n",
        s.name,
        s.generator_seeds.len(),
        seeds.join(", "),
        s.name
    );
    out.push_str("## Onset and cross-home links in the top K, over the seeds\n\n");
    out.push_str(&format!(
        "| measure | onset: median [min, max] | cross-home in top K: median [min, max] | onset per seed ({}) |\n|---|---|---|---|\n",
        seeds.join(", ")
    ));
    for m in &s.measures {
        let per_seed: Vec<String> = m.onsets.iter().map(u64::to_string).collect();
        out.push_str(&format!(
            "| {} | {} [{}, {}] | {} [{}, {}] | {} |\n",
            m.label,
            m.onset.median,
            m.onset.min,
            m.onset.max,
            m.cross_home.median,
            m.cross_home.min,
            m.cross_home.max,
            per_seed.join(", ")
        ));
    }
    out.push_str(&format!(
        "\n## Ordering by onset, best first\n\nThe chapter: {}.\n\n| seed | ours | the chapter's? |\n|---|---|---|\n",
        s.chapter_ordering.join(" > ")
    ));
    for ((seed, ordering), same) in s
        .generator_seeds
        .iter()
        .zip(&s.orderings)
        .zip(&s.same_as_chapter)
    {
        out.push_str(&format!(
            "| {seed} | {} | {} |\n",
            ordering.join(" > "),
            if *same { "yes" } else { "no" }
        ));
    }
    let calibrated: Vec<_> = s
        .measures
        .iter()
        .filter_map(|m| Some((&m.label, m.same_place_calibration.as_ref()?)))
        .collect();
    if !calibrated.is_empty() {
        out.push_str(&format!(
            "\n## Same-place calibration per seed\n\nBrier score / the largest gap between \
             observed and predicted over the reliability bins with at least \
             {CALIBRATION_MIN_PAIRS} pairs.\n\n| measure | {} |\n|---|{}\n",
            seeds.join(" | "),
            "---|".repeat(seeds.len())
        ));
        for (label, per_seed) in calibrated {
            let cells: Vec<String> = per_seed
                .iter()
                .map(|(brier, gap)| {
                    let gap = gap.map_or("–".to_string(), |g| format!("{g:.3}"));
                    format!("{brier:.4} / {gap}")
                })
                .collect();
            out.push_str(&format!("| {label} | {} |\n", cells.join(" | ")));
        }
    }
    out.push_str("\n## Every two measures: seeds in which each had the larger onset\n\n| A | B | A first | B first | equal |\n|---|---|---|---|---|\n");
    for p in &s.pairwise {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            p.a, p.b, p.a_first, p.b_first, p.ties
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_by_hand() {
        assert_eq!(
            Spread::of(&[5, 1, 3]),
            Spread {
                median: 3.0,
                min: 1,
                max: 5
            }
        );
        // Even count: the mean of the middle two.
        assert_eq!(Spread::of(&[4, 1, 3, 10]).median, 3.5);
        assert_eq!(Spread::of(&[]).max, 0);
    }
}
