//! CSV input and output of the `pose` command (the `eval` binary hosts the
//! command; this module parses and writes): correspondences in, poses out.
//!
//! Input rows `pair,ai,ei,aj,ej`: a pair label (any string) and the azimuth
//! (`|a| ≤ 2π`) and elevation (`|e| ≤ π/2`) of the bearing in image i and in
//! image j, radians; fields may be padded with spaces. A header line naming
//! exactly these columns is required. Rows of one pair need not
//! be contiguous: they are grouped by label, pairs in order of first
//! appearance, correspondences in file order.
//!
//! Output rows `pair,theta,phi,inliers,n,similarity` (radians). The CSV has
//! no feature counts, so `similarity` here is `inliers / n` rather than
//! Eq. 4.2's `inliers / (½ (F_i + F_j))`; `theta` and `phi` are empty when
//! no model was found.

use crate::PoseError;
use crate::ransac::{RansacConfig, estimate_planar_pose, label_rng};
use dataset::{Bearing, BearingPair, RelativePose};
use rayon::prelude::*;
use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::io::{Read, Write};

/// The required input header.
pub const INPUT_COLUMNS: [&str; 5] = ["pair", "ai", "ei", "aj", "ej"];

/// The output header.
pub const OUTPUT_COLUMNS: [&str; 6] = ["pair", "theta", "phi", "inliers", "n", "similarity"];

/// The correspondences of one labelled pair, as read from CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct PairCorrespondences {
    /// The pair's label (first column).
    pub label: String,
    /// Its correspondences, in file order.
    pub correspondences: Vec<BearingPair>,
}

/// One output row.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseCsvRow {
    /// The pair's label.
    pub label: String,
    /// The estimated pose; `None` when no model was found.
    pub pose: Option<RelativePose>,
    /// Inliers (`d < c`) under the final model.
    pub inliers: usize,
    /// Number of correspondences.
    pub n: usize,
    /// `inliers / n` (0 for n = 0): the CSV carries no feature counts.
    pub similarity: f64,
}

impl PoseCsvRow {
    /// The row's fields in the order of [`OUTPUT_COLUMNS`]: floats in Rust's
    /// shortest round-trip form, a missing pose as empty fields.
    pub fn fields(&self) -> [String; 6] {
        let (theta, phi) = self.pose.map_or((String::new(), String::new()), |p| {
            (p.theta_rad.to_string(), p.phi_rad.to_string())
        });
        [
            self.label.clone(),
            theta,
            phi,
            self.inliers.to_string(),
            self.n.to_string(),
            self.similarity.to_string(),
        ]
    }
}

/// Reads correspondences from CSV (see the module docs). Errors name the
/// line (1-based, the header is line 1) and the field.
pub fn read_correspondences_csv(reader: impl Read) -> Result<Vec<PairCorrespondences>, PoseError> {
    let mut csv = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(reader);
    let header = csv.headers().map_err(|e| read_error(&e))?;
    if header.iter().ne(INPUT_COLUMNS) {
        return Err(PoseError::CsvHeader {
            found: header.iter().collect::<Vec<_>>().join(","),
            expected: "pair,ai,ei,aj,ej",
        });
    }
    let mut groups: Vec<PairCorrespondences> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    for record in csv.records() {
        let record = record.map_err(|e| read_error(&e))?;
        let line = record.position().map_or(0, |p| p.line());
        if record.len() > INPUT_COLUMNS.len() {
            return Err(PoseError::CsvField {
                line,
                field: "row",
                value: record.iter().collect::<Vec<_>>().join(","),
                expected: "exactly 5 columns pair,ai,ei,aj,ej",
            });
        }
        let field = |k: usize| -> Result<&str, PoseError> {
            record.get(k).ok_or(PoseError::CsvField {
                line,
                field: INPUT_COLUMNS[k],
                value: String::new(),
                expected: "a value (missing column)",
            })
        };
        let angle = |k: usize, limit: f64, expected: &'static str| -> Result<f64, PoseError> {
            let text = field(k)?;
            match text.parse::<f64>() {
                Ok(v) if v.is_finite() && v.abs() <= limit => Ok(v),
                _ => Err(PoseError::CsvField {
                    line,
                    field: INPUT_COLUMNS[k],
                    value: text.to_string(),
                    expected,
                }),
            }
        };
        const AZIMUTH: &str = "a finite azimuth in radians, |a| ≤ 2π";
        const ELEVATION: &str = "a finite elevation in radians, |e| ≤ π/2";
        let label = field(0)?;
        let pair = BearingPair {
            in_i: Bearing::from_angles(
                angle(1, 2.0 * PI, AZIMUTH)?,
                angle(2, FRAC_PI_2, ELEVATION)?,
            ),
            in_j: Bearing::from_angles(
                angle(3, 2.0 * PI, AZIMUTH)?,
                angle(4, FRAC_PI_2, ELEVATION)?,
            ),
        };
        let k = *index.entry(label.to_string()).or_insert_with(|| {
            groups.push(PairCorrespondences {
                label: label.to_string(),
                correspondences: Vec::new(),
            });
            groups.len() - 1
        });
        groups[k].correspondences.push(pair);
    }
    Ok(groups)
}

fn read_error(e: &csv::Error) -> PoseError {
    PoseError::CsvRead {
        line: e.position().map(|p| p.line()),
        message: e.to_string(),
    }
}

/// Estimates the pose of every pair (in parallel; each pair's RNG from
/// `(run_seed, label)`, so the output does not depend on the thread count or
/// the order of pairs in the file).
pub fn estimate_csv_rows(
    pairs: &[PairCorrespondences],
    config: &RansacConfig,
    run_seed: u64,
) -> Vec<PoseCsvRow> {
    pairs
        .par_iter()
        .map(|p| {
            let mut rng = label_rng(run_seed, &p.label);
            let estimate = estimate_planar_pose(&p.correspondences, config, &mut rng);
            PoseCsvRow {
                label: p.label.clone(),
                pose: estimate.fit.map(|fit| fit.pose),
                inliers: estimate.inliers,
                n: estimate.n,
                similarity: if estimate.n > 0 {
                    estimate.inliers as f64 / estimate.n as f64
                } else {
                    0.0
                },
            }
        })
        .collect()
}

/// Writes the output rows with a header; floats in Rust's shortest
/// round-trip form, missing poses as empty fields.
pub fn write_pose_csv(writer: impl Write, rows: &[PoseCsvRow]) -> Result<(), PoseError> {
    let write_error = |e: csv::Error| PoseError::CsvWrite {
        message: e.to_string(),
    };
    let mut csv = csv::Writer::from_writer(writer);
    csv.write_record(OUTPUT_COLUMNS).map_err(write_error)?;
    for row in rows {
        csv.write_record(row.fields()).map_err(write_error)?;
    }
    csv.flush().map_err(|e| PoseError::CsvWrite {
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_by_label_in_order_of_first_appearance() {
        let text = "pair,ai,ei,aj,ej\n\
                    b,0.1,0.2,0.3,0.4\n\
                    a,1,0,-1,0.5\n\
                    b, -0.5 ,0,0,0\n";
        let groups = read_correspondences_csv(text.as_bytes()).expect("valid input");
        assert_eq!(groups.len(), 2);
        assert_eq!(groups[0].label, "b");
        assert_eq!(groups[0].correspondences.len(), 2);
        assert_eq!(groups[1].label, "a");
        let first = groups[0].correspondences[0];
        assert!((first.in_i.azimuth_rad() - 0.1).abs() < 1e-15);
        assert!((first.in_i.elevation_rad() - 0.2).abs() < 1e-15);
        assert!((first.in_j.azimuth_rad() - 0.3).abs() < 1e-15);
        assert!((first.in_j.elevation_rad() - 0.4).abs() < 1e-15);
        assert!((groups[0].correspondences[1].in_i.azimuth_rad() + 0.5).abs() < 1e-15);
    }

    #[test]
    fn errors_name_line_and_field() {
        let cases = [
            ("pair,ai,ei,aj,ej\np,0,0,0\n", 2, "ej"),
            ("pair,ai,ei,aj,ej\np,0,0,0,0\np,0,x,0,0\n", 3, "ei"),
            ("pair,ai,ei,aj,ej\np,NaN,0,0,0\n", 2, "ai"),
            ("pair,ai,ei,aj,ej\np,0,0,inf,0\n", 2, "aj"),
            ("pair,ai,ei,aj,ej\np,0,2,0,0\n", 2, "ei"),
            ("pair,ai,ei,aj,ej\np,0,0,0,0,7\n", 2, "row"),
        ];
        for (text, want_line, want_field) in cases {
            match read_correspondences_csv(text.as_bytes()) {
                Err(PoseError::CsvField { line, field, .. }) => {
                    assert_eq!((line, field), (want_line, want_field), "{text}")
                }
                other => panic!("{text}: {other:?}"),
            }
        }
        for text in ["", "pair,ai,ei,aj\n", "p,0,0,0,0\n"] {
            assert!(
                matches!(
                    read_correspondences_csv(text.as_bytes()),
                    Err(PoseError::CsvHeader { .. })
                ),
                "{text:?}"
            );
        }
    }

    #[test]
    fn unreadable_rows_name_their_line_as_a_number() {
        let mut bytes = b"pair,ai,ei,aj,ej\np,0,0,0,0\n".to_vec();
        bytes.extend_from_slice(b"q,0,\xff,0,0\n");
        let error = read_correspondences_csv(bytes.as_slice()).expect_err("invalid UTF-8");
        let text = error.to_string();
        assert!(
            text.contains("(line 3)") && !text.contains("Some("),
            "{text}"
        );
    }

    #[test]
    fn writes_header_rows_and_empty_pose() {
        let rows = [
            PoseCsvRow {
                label: "a".into(),
                pose: Some(RelativePose::new(0.5, -0.25)),
                inliers: 3,
                n: 4,
                similarity: 0.75,
            },
            PoseCsvRow {
                label: "b".into(),
                pose: None,
                inliers: 0,
                n: 2,
                similarity: 0.0,
            },
        ];
        let mut out = Vec::new();
        write_pose_csv(&mut out, &rows).expect("writing to memory");
        let text = String::from_utf8(out).expect("utf-8");
        assert_eq!(
            text,
            "pair,theta,phi,inliers,n,similarity\na,0.5,-0.25,3,4,0.75\nb,,,0,2,0\n"
        );
    }
}
