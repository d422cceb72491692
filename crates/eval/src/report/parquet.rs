//! `pairs.parquet`: one row per evaluated pair with its images, homes,
//! ground truth and every pairwise measure's score, similarity and
//! estimated θ (null where the measure has no pose), written with polars so
//! that `polars.read_parquet("pairs.parquet")` or pandas loads it in Python.
//! A sequence measure's pairs (a different set) go to a file of their own:
//! FAB-MAP's to `fabmap_pairs.parquet`.

use std::path::Path;

use anyhow::{Result, anyhow};
use dataset::{Dataset, PairId};
use polars::prelude::*;

use crate::stages::evaluation::MeasureEvaluation;
use crate::stages::ground_truth::PairTruth;

/// Writes the per-pair tables atomically.
pub fn write_pairs(
    path: &Path,
    dataset: &Dataset,
    truth: &[PairTruth],
    evaluations: &[MeasureEvaluation],
) -> Result<()> {
    let measures = evaluations.iter().map(|e| &e.measure);
    let pairs: Vec<PairId> = truth.iter().map(|t| t.pair).collect();
    let mut columns = pair_columns(dataset, &pairs);
    columns.push(column(
        "theta_gt_rad",
        truth.iter().map(|t| t.pose.theta_rad).collect(),
    ));
    columns.push(column(
        "phi_gt_rad",
        truth.iter().map(|t| t.pose.phi_rad).collect(),
    ));
    columns.push(column(
        "baseline_m",
        truth.iter().map(|t| t.baseline_m).collect(),
    ));
    let (own, evaluation): (Vec<_>, Vec<_>) = measures.partition(|m| m.own_pairs);
    for m in evaluation {
        let name = m.label.to_lowercase().replace('-', "_");
        columns.push(column(
            &format!("{name}_score"),
            m.pairs.iter().map(|p| p.score).collect(),
        ));
        columns.push(column(&format!("{name}_similarity"), m.similarity.clone()));
        columns.push(Column::new(
            format!("{name}_theta_rad").into(),
            m.theta_rad.clone(),
        ));
    }
    write_frame(path, columns)?;
    // A sequence measure's pairs are its own: a file of their own, with its
    // probability as `<name>_p`.
    for m in own {
        let name = m.label.to_lowercase().replace('-', "");
        let mut columns = pair_columns(dataset, &m.pair_ids);
        columns.push(column(
            &format!("{name}_p"),
            m.pairs.iter().map(|p| p.score).collect(),
        ));
        write_frame(
            &path.with_file_name(format!("{name}_pairs.parquet")),
            columns,
        )?;
    }
    Ok(())
}

fn column(name: &str, values: Vec<f64>) -> Column {
    Column::new(name.into(), values)
}

/// The ids, file names and homes of both images of every pair.
fn pair_columns(dataset: &Dataset, pairs: &[PairId]) -> Vec<Column> {
    let image = |k: usize| dataset.images[k].path.as_str();
    let home = |k: usize| dataset.runs[dataset.images[k].run].home.as_str();
    let mut columns = Vec::new();
    for (side, ids) in [
        (
            "i",
            pairs.iter().map(|p| p.lo().index()).collect::<Vec<_>>(),
        ),
        (
            "j",
            pairs.iter().map(|p| p.hi().index()).collect::<Vec<_>>(),
        ),
    ] {
        columns.push(Column::new(
            format!("image_{side}_id").into(),
            ids.iter().map(|&k| k as u32).collect::<Vec<_>>(),
        ));
        columns.push(Column::new(
            format!("image_{side}").into(),
            ids.iter().map(|&k| image(k)).collect::<Vec<_>>(),
        ));
        columns.push(Column::new(
            format!("home_{side}").into(),
            ids.iter().map(|&k| home(k)).collect::<Vec<_>>(),
        ));
    }
    columns
}

fn write_frame(path: &Path, columns: Vec<Column>) -> Result<()> {
    let height = columns.first().map_or(0, Column::len);
    let mut frame = DataFrame::new(height, columns)
        .map_err(|e| anyhow!("assembling the per-pair table: {e}"))?;
    let mut bytes = Vec::new();
    ParquetWriter::new(&mut bytes)
        .finish(&mut frame)
        .map_err(|e| anyhow!("encoding Parquet: {e}"))?;
    dataset::write_atomic(path, &bytes)?;
    Ok(())
}
