//! Brute-force matching of float descriptors: nearest and second-nearest
//! neighbour in L2, Lowe's ratio test, mutual check, one-to-one result.

use serde::{Deserialize, Serialize};

use crate::CorrespondenceError;
use crate::kernel;

/// The descriptors of one image as plain data: `rows × dim` values, row-major,
/// and optionally the sign of each keypoint's Laplacian (the trace of the
/// Hessian in SURF).
#[derive(Clone, Copy, Debug)]
pub struct DescriptorSet<'a> {
    data: &'a [f32],
    dim: usize,
    laplacian_positive: Option<&'a [bool]>,
}

impl<'a> DescriptorSet<'a> {
    /// Checks that `dim > 0`, `data.len()` is a multiple of `dim`, every value
    /// is finite and the Laplacian signs (if given) have one entry per row.
    pub fn new(
        data: &'a [f32],
        dim: usize,
        laplacian_positive: Option<&'a [bool]>,
    ) -> Result<Self, CorrespondenceError> {
        if dim == 0 {
            return Err(CorrespondenceError::ZeroDimension);
        }
        if !data.len().is_multiple_of(dim) {
            return Err(CorrespondenceError::RaggedDescriptors {
                len: data.len(),
                dim,
            });
        }
        if let Some(at) = data.iter().position(|x| !x.is_finite()) {
            return Err(CorrespondenceError::NonFiniteDescriptor {
                row: at / dim,
                col: at % dim,
            });
        }
        let rows = data.len() / dim;
        if let Some(signs) = laplacian_positive
            && signs.len() != rows
        {
            return Err(CorrespondenceError::LaplacianLength {
                len: signs.len(),
                rows,
            });
        }
        Ok(Self {
            data,
            dim,
            laplacian_positive,
        })
    }

    /// The number of descriptors.
    pub fn rows(&self) -> usize {
        self.data.len() / self.dim
    }

    /// The descriptor length.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The row-major values.
    pub fn data(&self) -> &'a [f32] {
        self.data
    }

    /// The Laplacian signs, when known.
    pub fn laplacian_positive(&self) -> Option<&'a [bool]> {
        self.laplacian_positive
    }

    fn row(&self, i: usize) -> &'a [f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
}

/// How descriptors are matched (docs/design.md §3, "Matching").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatchConfig {
    /// Lowe's ratio: a row's nearest neighbour is kept only if its L2 distance
    /// (not squared) is strictly below `ratio` times the second-nearest one's.
    /// Unitless, in (0, 1]; default 0.8.
    pub ratio: f32,
    /// Keep a match only if each descriptor is the other's nearest neighbour.
    /// Default true.
    pub mutual_check: bool,
    /// Compare only descriptors whose Laplacian signs agree (SURF's fast
    /// indexing); both sets must then carry signs. Default false.
    pub laplacian_gating: bool,
    /// The approximate first pass whose decisions exact distances re-check
    /// (the result is the same either way). Default `bf16`.
    pub first_pass: FirstPass,
}

/// The approximate distance pass of the fast matcher. All give exactly the
/// naive matcher's result; they differ in speed, depending on the data and
/// the CPU (figures: `benches/README.md` and the README's Speed section).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FirstPass {
    /// Blocked f32 distances (AVX-512, AVX2+FMA or portable), error bound
    /// about 1e-6 on unit rows: almost no decision needs a re-check. What
    /// the quantised passes fall back to where the CPU lacks VNNI.
    F32,
    /// int8 codes multiplied with AMX, AVX-512 VNNI or AVX-VNNI where the
    /// CPU has them (else f32), error bound about 0.02 on unit rows.
    /// Fastest where nearest neighbours are well separated (random rows),
    /// but on SURF descriptors of real or rendered images most rows have
    /// several columns within the bound and need exact re-checks, which
    /// makes it several times slower than the others there.
    Int8,
    /// int16 codes (13 bits for 32-d rows) multiplied with AVX-512 VNNI
    /// `vpdpwssd`, or its 256-bit AVX-VNNI form on CPUs without AVX-512
    /// (Intel client CPUs since Alder Lake), where the CPU has it (else
    /// f32): twice the f32 rate, error bound about 5e-4 on unit rows, so
    /// few re-checks even on SURF descriptors; columns that need one are
    /// scanned again in int16 first. What the default (`bf16`) takes where
    /// the CPU lacks AMX-BF16.
    Int16,
    /// Each value split into two bfloat16 numbers (`x ≈ hi + lo`, 16
    /// significant bits) and three products `hi·hi + lo·hi + hi·lo` taken
    /// by Intel AMX-BF16 tiles into f32 sums, where the CPU has them and
    /// rows have at most 32 values (else `int16`): error bound about 1.6e-4
    /// on unit rows (half int16's), and the vector units are left only the
    /// top-two updates. The default.
    #[default]
    Bf16,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            mutual_check: true,
            laplacian_gating: false,
            first_pass: FirstPass::default(),
        }
    }
}

impl MatchConfig {
    /// Checks the ranges of the fields.
    pub fn validate(&self) -> Result<(), CorrespondenceError> {
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return Err(CorrespondenceError::InvalidConfig {
                field: "ratio",
                value: self.ratio.to_string(),
                expected: "a number in (0, 1]",
            });
        }
        Ok(())
    }
}

/// One correspondence: row `i` of the first set matched with row `j` of the
/// second, at L2 distance `distance` (not squared).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Row in the first descriptor set.
    pub i: u32,
    /// Row in the second descriptor set.
    pub j: u32,
    /// L2 distance between the two descriptors, computed exactly (f64 sum of
    /// squared differences, then rounded to f32).
    pub distance: f32,
}

/// The exact squared distance every decision is made on: the squared
/// differences summed in f64, in eight interleaved partial sums (component
/// `k` into sum `k mod 8`, then the sums in a fixed order) so the loop
/// vectorises while the order stays the same on every machine. Each
/// difference of two f32 values and its square are exact in f64, so only the
/// sums round (relative error about 1e-15, far below f32 resolution).
pub fn exact_distance_sq(a: &[f32], b: &[f32]) -> f64 {
    let mut partial = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            let d = f64::from(x[k]) - f64::from(y[k]);
            partial[k] += d * d;
        }
    }
    for (k, (&x, &y)) in ra.iter().zip(rb).enumerate() {
        let d = f64::from(x) - f64::from(y);
        partial[k] += d * d;
    }
    ((partial[0] + partial[4]) + (partial[1] + partial[5]))
        + ((partial[2] + partial[6]) + (partial[3] + partial[7]))
}

/// The nearest and second-nearest neighbour of one row, by exact distance.
#[derive(Clone, Copy, Debug)]
struct Nearest {
    index: u32,
    dist_sq: f64,
    second_sq: Option<f64>,
}

/// Lowe's ratio test on exact squared distances: `d1 < ratio · d2` on the
/// distances (not squared), strictly; fails without a second candidate.
fn passes_ratio(dist_sq: f64, second_sq: Option<f64>, ratio: f64) -> bool {
    second_sq.is_some_and(|d2| dist_sq.sqrt() < ratio * d2.sqrt())
}

/// The semantics both matchers implement; see [`match_descriptors`].
/// `ratio_choice(i)` is row `i`'s nearest column and exact squared distance
/// when the row passes the ratio test, `None` otherwise.
fn decide(
    rows_a: usize,
    rows_b: usize,
    config: &MatchConfig,
    mut ratio_choice: impl FnMut(usize) -> Option<(u32, f64)>,
    mut col_best: impl FnMut(usize) -> Option<u32>,
) -> Vec<Match> {
    let mut col_cache: Vec<Option<Option<u32>>> =
        vec![None; if config.mutual_check { rows_b } else { 0 }];
    // Without the mutual check, a column claimed by several rows keeps the
    // closest one (ties: lowest row), so the result stays one-to-one.
    let mut claimed: Vec<Option<(f64, u32)>> =
        vec![None; if config.mutual_check { 0 } else { rows_b }];
    let mut out = Vec::new();
    for i in 0..rows_a {
        let Some((index, dist_sq)) = ratio_choice(i) else {
            continue;
        };
        let j = index as usize;
        if config.mutual_check {
            let best = *col_cache[j].get_or_insert_with(|| col_best(j));
            if best == Some(i as u32) {
                out.push(Match {
                    i: i as u32,
                    j: index,
                    distance: dist_sq.sqrt() as f32,
                });
            }
        } else if claimed[j].is_none_or(|(d, _)| dist_sq < d) {
            claimed[j] = Some((dist_sq, i as u32));
        }
    }
    if !config.mutual_check {
        out = claimed
            .iter()
            .enumerate()
            .filter_map(|(j, c)| {
                c.map(|(d, i)| Match {
                    i,
                    j: j as u32,
                    distance: d.sqrt() as f32,
                })
            })
            .collect();
        out.sort_by_key(|m| m.i);
    }
    out
}

/// Exact nearest and second-nearest of `x` among the rows of `set`, scanning
/// in index order with a strict `<` (ties: lowest index).
/// `exact_distance_sq` is a copy of [`exact_distance_sq`] (all give the same
/// bits).
fn exact_nearest<'s>(
    x: &[f32],
    rows: impl Iterator<Item = (usize, &'s [f32])>,
    exact_distance_sq: fn(&[f32], &[f32]) -> f64,
) -> Option<Nearest> {
    let mut best: Option<Nearest> = None;
    for (j, y) in rows {
        let d = exact_distance_sq(x, y);
        best = Some(match best {
            None => Nearest {
                index: j as u32,
                dist_sq: d,
                second_sq: None,
            },
            Some(b) if d < b.dist_sq => Nearest {
                index: j as u32,
                dist_sq: d,
                second_sq: Some(b.dist_sq),
            },
            Some(b) => Nearest {
                second_sq: Some(b.second_sq.map_or(d, |s| s.min(d))),
                ..b
            },
        });
    }
    best
}

fn check_pair(
    a: &DescriptorSet,
    b: &DescriptorSet,
    config: &MatchConfig,
) -> Result<(), CorrespondenceError> {
    config.validate()?;
    if a.dim != b.dim {
        return Err(CorrespondenceError::DimensionMismatch {
            first: a.dim,
            second: b.dim,
        });
    }
    if config.laplacian_gating && (a.laplacian_positive.is_none() || b.laplacian_positive.is_none())
    {
        return Err(CorrespondenceError::MissingLaplacian);
    }
    Ok(())
}

/// The plain reference matcher: every distance exact, O(|a|·|b|·dim) in f64.
/// Same semantics as [`match_descriptors`]; kept for tests and benchmarks.
pub fn match_descriptors_naive(
    a: &DescriptorSet,
    b: &DescriptorSet,
    config: &MatchConfig,
) -> Result<Vec<Match>, CorrespondenceError> {
    check_pair(a, b, config)?;
    let allowed = |i: usize, j: usize| -> bool {
        match (
            config.laplacian_gating,
            a.laplacian_positive,
            b.laplacian_positive,
        ) {
            (true, Some(sa), Some(sb)) => sa[i] == sb[j],
            _ => true,
        }
    };
    let row_nearest = |i: usize| {
        let mut best: Option<Nearest> = None;
        for j in (0..b.rows()).filter(|&j| allowed(i, j)) {
            let d = exact_distance_sq(a.row(i), b.row(j));
            best = Some(match best {
                None => Nearest {
                    index: j as u32,
                    dist_sq: d,
                    second_sq: None,
                },
                Some(n) if d < n.dist_sq => Nearest {
                    index: j as u32,
                    dist_sq: d,
                    second_sq: Some(n.dist_sq),
                },
                Some(n) => Nearest {
                    second_sq: Some(n.second_sq.map_or(d, |s| s.min(d))),
                    ..n
                },
            });
        }
        best
    };
    let col_best = |j: usize| {
        let mut best: Option<(f64, u32)> = None;
        for i in (0..a.rows()).filter(|&i| allowed(i, j)) {
            let d = exact_distance_sq(a.row(i), b.row(j));
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i as u32));
            }
        }
        best.map(|(_, i)| i)
    };
    let ratio = f64::from(config.ratio);
    let ratio_choice = |i: usize| {
        row_nearest(i)
            .filter(|n| passes_ratio(n.dist_sq, n.second_sq, ratio))
            .map(|n| (n.index, n.dist_sq))
    };
    Ok(decide(a.rows(), b.rows(), config, ratio_choice, col_best))
}

/// Matches the rows of `a` against the rows of `b`; the result is sorted by `i`.
///
/// Semantics (shared with [`match_descriptors_naive`]):
/// * Distances are L2 over the candidates of a row: all rows of `b`, or with
///   `laplacian_gating` only those of equal Laplacian sign.
/// * Nearest neighbour ties go to the lowest index, in both directions.
/// * Ratio test on distances, not squared ones: keep `i → j` iff
///   `d1 < ratio · d2`, strictly. An exact tie between the two nearest
///   (`d1 == d2`) therefore always fails, and so does a row with fewer than
///   two candidates: without a second neighbour the match cannot be shown to
///   be distinctive (OpenCV users' `len(knn) < 2` rule).
/// * Mutual check: also require that `i` is `j`'s nearest row of `a` (among
///   the rows of `a` of its sign when gating); the test does not look at
///   `j`'s ratio. Without the mutual check, a `j` chosen by several rows goes
///   to the closest (ties: lowest `i`), so the result is always one-to-one.
/// * `distance` is the exact distance (see [`exact_distance_sq`]).
///
/// The fast path computes approximate `|a|² + |b|² − 2 a·b` in one blocked
/// pass that keeps every row's top two and every column's: on descriptors
/// split into bfloat16 pairs for AMX-BF16 tiles (the default
/// [`FirstPass::Bf16`], bound about 1.6e-4 on unit 32-d rows), or quantised
/// (16-bit, [`FirstPass::Int16`], where AMX-BF16 is missing, or 8-bit) with
/// AVX-512 VNNI, AMX or AVX-VNNI when the CPU has them (error bound per row
/// and column from the quantisation errors, about 5e-4 (int16) or 0.02
/// (int8) on unit 32-d rows), else in f32 (AVX-512, AVX2+FMA or portable,
/// picked at run time; bound about 1e-5). It then re-decides with exact distances every choice
/// whose margin is below the bound, so it returns exactly the naive result.
/// Exact distances are computed only where needed: for the distance of a
/// row that passes the ratio test, and for the ratio test itself when the
/// approximate values, widened by the bound, do not settle it. To match one
/// set against many, [`PreparedDescriptors`] and [`match_prepared`] skip the
/// quantisation of every call.
pub fn match_descriptors(
    a: &DescriptorSet,
    b: &DescriptorSet,
    config: &MatchConfig,
) -> Result<Vec<Match>, CorrespondenceError> {
    check_pair(a, b, config)?;
    match (
        config.laplacian_gating,
        a.laplacian_positive,
        b.laplacian_positive,
    ) {
        (true, Some(sa), Some(sb)) => {
            let parts = [false, true].map(|sign| {
                let (ia, da) = subset(a, sa, sign);
                let (ib, db) = subset(b, sb, sign);
                let part = match_dense(&da, &db, a.dim, config);
                (part, ia, ib)
            });
            let [(m0, ia0, ib0), (m1, ia1, ib1)] = parts;
            Ok(merge_signs([(m0, &ia0, &ib0), (m1, &ia1, &ib1)]))
        }
        _ => Ok(match_dense(a.data, b.data, a.dim, config)),
    }
}

/// The matches of the two Laplacian signs' subsets (each with the original
/// row indices of both subsets) in original indices, sorted by `i`.
fn merge_signs(parts: [(Vec<Match>, &[u32], &[u32]); 2]) -> Vec<Match> {
    let mut out = Vec::new();
    for (part, ia, ib) in parts {
        out.extend(part.into_iter().map(|m| Match {
            i: ia[m.i as usize],
            j: ib[m.j as usize],
            distance: m.distance,
        }));
    }
    out.sort_by_key(|m| m.i);
    out
}

/// A descriptor set prepared once for matching against many others with
/// [`match_prepared`]: quantised and packed for a quantised first pass
/// (when the CPU runs it), else packed for the f32 kernel, as a whole and,
/// when the set has Laplacian signs, per sign for `laplacian_gating`.
/// Matching a pair of prepared sets skips the packing, about a tenth of
/// [`match_descriptors`]'s time with `f32` and a sixth to a third with the
/// quantised passes (benchmarks `match/…_prepared`). Holds up to
/// `2 · rows · dim` bytes of int8 codes, `2 · rows · dim` of int16 codes or
/// `4 · rows · dim` of f32 panels per packing, plus a copy of the rows of
/// each sign.
pub struct PreparedDescriptors<'a> {
    set: DescriptorSet<'a>,
    whole: kernel::PreparedSet,
    /// Rows of negative, then positive Laplacian sign.
    by_sign: Option<[SignPart; 2]>,
}

/// The rows of one Laplacian sign: original indices, values, packing.
type SignPart = (Vec<u32>, Vec<f32>, kernel::PreparedSet);

impl<'a> PreparedDescriptors<'a> {
    /// Prepares `set` for the first pass `first_pass`.
    pub fn new(set: &DescriptorSet<'a>, first_pass: FirstPass) -> Self {
        let by_sign = set.laplacian_positive.map(|signs| {
            [false, true].map(|sign| {
                let (idx, data) = subset(set, signs, sign);
                let packed = kernel::PreparedSet::new(&data, set.dim, first_pass);
                (idx, data, packed)
            })
        });
        Self {
            set: *set,
            whole: kernel::PreparedSet::new(set.data, set.dim, first_pass),
            by_sign,
        }
    }

    /// The prepared set.
    pub fn set(&self) -> &DescriptorSet<'a> {
        &self.set
    }

    /// Whether matches of this set take a quantised or split pass
    /// (prepared for [`FirstPass::Int8`], [`FirstPass::Int16`] or
    /// [`FirstPass::Bf16`], this CPU has AVX-512 VNNI or AVX-VNNI and the
    /// values are in range); otherwise they take the f32 kernels, with the
    /// same results.
    pub fn is_quantised(&self) -> bool {
        self.whole.is_quantised()
    }
}

/// [`match_descriptors`] on prepared sets: the same result, without
/// quantising either set again.
pub fn match_prepared(
    a: &PreparedDescriptors,
    b: &PreparedDescriptors,
    config: &MatchConfig,
) -> Result<Vec<Match>, CorrespondenceError> {
    check_pair(&a.set, &b.set, config)?;
    let dim = a.set.dim;
    let dense = |(da, pa): (&[f32], &kernel::PreparedSet),
                 (db, pb): (&[f32], &kernel::PreparedSet)| {
        match_dense_with(da, db, dim, config, |x, y, d| {
            kernel::approximate_prepared((x, pa), (y, pb), d)
        })
    };
    match (config.laplacian_gating, &a.by_sign, &b.by_sign) {
        (true, Some(sa), Some(sb)) => {
            let parts = [0, 1].map(|s| {
                let ((ia, da, pa), (ib, db, pb)) = (&sa[s], &sb[s]);
                (dense((da, pa), (db, pb)), ia.as_slice(), ib.as_slice())
            });
            Ok(merge_signs(parts))
        }
        _ => Ok(dense((a.set.data, &a.whole), (b.set.data, &b.whole))),
    }
}

/// The rows of one Laplacian sign, with their original indices.
fn subset(set: &DescriptorSet, signs: &[bool], sign: bool) -> (Vec<u32>, Vec<f32>) {
    let mut idx = Vec::new();
    let mut data = Vec::new();
    for (i, _) in signs.iter().enumerate().filter(|(_, s)| **s == sign) {
        idx.push(i as u32);
        data.extend_from_slice(set.row(i));
    }
    (idx, data)
}

/// The fast matcher on two dense row-major sets (no gating).
fn match_dense(a: &[f32], b: &[f32], dim: usize, config: &MatchConfig) -> Vec<Match> {
    match_dense_with(a, b, dim, config, |x, y, d| {
        kernel::approximate(x, y, d, config.first_pass)
    })
}

/// [`match_dense`] with a given approximate pass (tests run every one the
/// CPU has).
///
/// Decisions from the approximate values: with every value of row `i` off by
/// at most `e = row_bound_sq[i]`, the k-th smallest approximate value is
/// within `e` of the k-th smallest exact one (order statistics move by at
/// most the largest perturbation), whichever columns they belong to. So the
/// ratio test is settled from the top two values alone when their intervals
/// cannot flip it, and a row that passes this way has a unique nearest
/// column, the one of the first value (passing implies `v1 + e < v2 − e`).
/// Only undecided rows need exact distances: of the top two columns when the
/// bound on the third value is more than `2e` behind the second (the top two are then
/// certainly the nearest two), else of the whole row.
fn match_dense_with<'p>(
    a: &[f32],
    b: &[f32],
    dim: usize,
    config: &MatchConfig,
    approximate: impl FnOnce(&[f32], &[f32], usize) -> kernel::Approx<'p>,
) -> Vec<Match> {
    let (rows_a, rows_b) = (a.len() / dim, b.len() / dim);
    if rows_a == 0 || rows_b == 0 {
        return Vec::new();
    }
    if kernel::key_mask(rows_b.div_ceil(kernel::NB)).is_none() {
        // Beyond 16.7 million rows of `b` the row keys cannot carry the
        // panel number (see the kernel): use the exact matcher.
        let sa = DescriptorSet::new(a, dim, None).expect("checked by match_descriptors");
        let sb = DescriptorSet::new(b, dim, None).expect("checked by match_descriptors");
        return match_descriptors_naive(&sa, &sb, config).expect("checked by match_descriptors");
    }
    let approx = approximate(a, b, dim);
    let (rows, cols) = (&approx.rows, &approx.cols);
    let exact_distance_sq = kernel::exact_distance_sq_fn();
    let nearest_of_all =
        |x, set: &[f32]| exact_nearest(x, set.chunks_exact(dim).enumerate(), exact_distance_sq);
    let ratio = f64::from(config.ratio);
    let ratio_sq = ratio * ratio;
    let exact_row = |i: usize, j: u32| {
        exact_distance_sq(
            &a[i * dim..(i + 1) * dim],
            &b[j as usize * dim..(j as usize + 1) * dim],
        )
    };
    let ratio_choice = |i: usize| -> Option<(u32, f64)> {
        if rows_b < 2 {
            // No second neighbour: the ratio test fails.
            return None;
        }
        let x = &a[i * dim..(i + 1) * dim];
        let top = rows[i];
        let [v1, v2, v3] = top.value_sq.map(f64::from);
        // `slack` covers the f64 rounding of these tests (on squares: `d1 <
        // ratio · d2` on distances is `d1² < ratio² · d2²`) and of the
        // exact test on exact distances (each about 1e-16 relative); the
        // tests are monotone in the values, so bounds carry through.
        let slack = approx.row_bound_sq[i] + 1e-12 * (v1 + v2);
        let (lo1, hi1) = ((v1 - slack).max(0.0), v1 + slack);
        let (lo2, hi2) = ((v2 - slack).max(0.0), v2 + slack);
        if lo1 >= ratio_sq * hi2 {
            return None;
        }
        if let Some(j1) = top.index[0]
            && hi1 < ratio_sq * lo2
        {
            return Some((j1, exact_row(i, j1)));
        }
        // The approximate top two are the exact top two (as a set) when every
        // other column is more than twice the bound behind the second.
        let certain = rows_b == 2 || v3 > v2 + 2.0 * slack;
        let (true, [Some(j1), Some(j2)]) = (certain, top.index) else {
            // Only columns whose approximate value is within twice the bound
            // of the second can be one of the exact nearest two (both are
            // at most v2 + e exactly): recompute the row's values where the
            // pass can, and re-check those columns only.
            let n = match approx.row_candidates(i, v2 + 2.0 * slack) {
                Some(cols) => {
                    let rows = cols.iter().map(|&j| {
                        let j = j as usize;
                        (j, &b[j * dim..(j + 1) * dim])
                    });
                    exact_nearest(x, rows, exact_distance_sq)
                }
                None => nearest_of_all(x, b),
            }?;
            return passes_ratio(n.dist_sq, n.second_sq, ratio).then_some((n.index, n.dist_sq));
        };
        let (d1, d2) = (exact_row(i, j1), exact_row(i, j2));
        let first_wins = d1 < d2 || (d1 == d2 && j1 < j2);
        let (index, dist_sq, second_sq) = if first_wins {
            (j1, d1, d2)
        } else {
            (j2, d2, d1)
        };
        passes_ratio(dist_sq, Some(second_sq), ratio).then_some((index, dist_sq))
    };
    let col_best = |j: usize| -> Option<u32> {
        let y = &b[j * dim..(j + 1) * dim];
        let margin = 2.0 * approx.col_bound_sq[j];
        let certain = rows_a >= 2
            && f64::from(cols.second_sq[j]) > f64::from(cols.first_sq[j]) + margin
            && (cols.index[j] as usize) < rows_a;
        if certain {
            return Some(cols.index[j]);
        }
        // As for rows: only rows within twice the bound of the first can be
        // the exact nearest; recompute the column where the pass can.
        let limit = f64::from(cols.first_sq[j]) + margin + 1e-12 * f64::from(cols.first_sq[j]);
        match approx.column_candidates(j, limit) {
            Some(rows) => {
                let rows = rows.iter().map(|&i| {
                    let i = i as usize;
                    (i, &a[i * dim..(i + 1) * dim])
                });
                exact_nearest(y, rows, exact_distance_sq).map(|n| n.index)
            }
            None => nearest_of_all(y, a).map(|n| n.index),
        }
    };
    decide(rows_a, rows_b, config, ratio_choice, col_best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// Rows in [-1, 1), optionally unit-normalised; every other row of `b` a
    /// noisy copy of a random row of `a` (true matches among distractors).
    fn related(seed: u64, ra: usize, rb: usize, dim: usize, unit: bool) -> (Vec<f32>, Vec<f32>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut uniform = move || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0;
        let mut rows = |n: usize| -> Vec<f32> { (0..n * dim).map(|_| uniform()).collect() };
        let a = rows(ra);
        let mut b = rows(rb);
        let picks = rows(rb);
        for j in (0..rb).step_by(2) {
            let i = ((picks[j * dim] + 1.0) * 0.5 * ra as f32) as usize % ra;
            for k in 0..dim {
                b[j * dim + k] = a[i * dim + k] + 0.025 * picks[j * dim + k];
            }
        }
        if unit {
            let mut a = a;
            for row in a.chunks_exact_mut(dim).chain(b.chunks_exact_mut(dim)) {
                let n = row.iter().map(|x| x * x).sum::<f32>().sqrt();
                row.iter_mut().for_each(|x| *x /= n);
            }
            return (a, b);
        }
        (a, b)
    }

    fn pairs(m: &[Match]) -> Vec<(u32, u32)> {
        m.iter().map(|m| (m.i, m.j)).collect()
    }

    /// Every kernel copy (portable, AVX2+FMA, AVX-512 as the CPU allows) gives
    /// the naive result through the whole matcher, including near ties: the
    /// copies round differently, the exact re-check must hide it.
    #[test]
    fn every_kernel_copy_matches_like_the_naive_reference() {
        let configs = [
            MatchConfig::default(),
            MatchConfig {
                mutual_check: false,
                ..MatchConfig::default()
            },
            MatchConfig {
                ratio: 1.0,
                ..MatchConfig::default()
            },
        ];
        let mut cases = Vec::new();
        for (k, &(dim, ra, rb)) in [
            (32, 150, 150),
            (32, 37, 300),
            (64, 70, 45),
            (128, 33, 40),
            (7, 50, 61),
        ]
        .iter()
        .enumerate()
        {
            for unit in [false, true] {
                let (a, b) = related(40 + k as u64, ra, rb, dim, unit);
                cases.push((dim, a, b));
            }
        }
        // Near ties: b holds a's rows, the same shifted by one float step,
        // and duplicates.
        let (a, _) = related(99, 40, 0, 32, true);
        let mut b = a.clone();
        b.extend(a.iter().map(|x| x.next_up()));
        b.extend_from_within(0..10 * 32);
        cases.push((32, a, b));
        // Ratio-test boundary: row i of `a` has two neighbours in `b` at
        // distances t1 = 0.8·t2·(1 + δ) and t2, with δ down to the f32
        // rounding level, among random distractors (exercises the decision
        // of the ratio test from the approximate values).
        let dim = 32;
        let mut deltas: Vec<f32> = (-60..=60).map(|k| k as f32 * 2e-8).collect();
        deltas.extend([-1e-4, -1e-5, 1e-5, 1e-4]);
        let (x, mut b) = related(7, 2 * deltas.len(), 40, dim, true);
        let (dirs, _) = related(8, 6 * deltas.len(), 0, dim, true);
        for (i, row) in x.chunks_exact(dim).enumerate() {
            let delta = deltas[i % deltas.len()];
            let t2 = 0.3f32;
            for (t, u) in [(0.8 * t2 * (1.0 + delta), 2 * i), (t2, 2 * i + 1)] {
                b.extend(
                    row.iter()
                        .zip(&dirs[u * dim..(u + 1) * dim])
                        .map(|(&r, &d)| r + t * d),
                );
            }
        }
        cases.push((dim, x, b));
        let mut matched = 0;
        for (name, kernel) in kernel::approximations() {
            for (dim, a, b) in &cases {
                let sa = DescriptorSet::new(a, *dim, None).expect("valid");
                let sb = DescriptorSet::new(b, *dim, None).expect("valid");
                for config in &configs {
                    let naive = match_descriptors_naive(&sa, &sb, config).expect("valid");
                    let fast = match_dense_with(a, b, *dim, config, kernel);
                    assert_eq!(pairs(&fast), pairs(&naive), "{name} dim {dim} {config:?}");
                    for (f, n) in fast.iter().zip(&naive) {
                        assert!(
                            (f.distance - n.distance).abs() <= 1e-5,
                            "{name}: {f:?} {n:?}"
                        );
                    }
                    matched += fast.len();
                }
            }
        }
        assert!(matched > 0);
    }

    /// Every approximate pass (the int8 one above all, whose bound is about
    /// 0.02 on unit rows) gives the naive result on inputs that stress the
    /// quantisation, and on decisions that sit inside its error: ratio tests
    /// within a few per cent of the threshold (so the top two are re-checked
    /// exactly) and rows whose three nearest columns share one lane of the
    /// kernel (so only a floor of the third is known and the whole row is
    /// re-checked).
    #[test]
    fn every_pass_matches_like_the_naive_reference_under_quantisation_stress() {
        let mut cases: Vec<(usize, Vec<f32>, Vec<f32>)> = kernel::quantisation_stress()
            .into_iter()
            .map(|(_, dim, a, b)| (dim, a, b))
            .collect();
        // Ratio test near its threshold: t1 = 0.8 · t2 · (1 + δ) with δ
        // across the int8 error band, and across the int16 one.
        let dim = 32;
        for (seed, spacing) in [(17, 2.5e-3), (117, 5e-5)] {
            let deltas: Vec<f32> = (-40..=40).map(|k| k as f32 * spacing).collect();
            let (x, mut b) = related(seed, deltas.len(), 40, dim, true);
            let (dirs, _) = related(seed + 1, 2 * deltas.len(), 0, dim, true);
            for (i, row) in x.chunks_exact(dim).enumerate() {
                for (t, u) in [(0.8 * 0.5 * (1.0 + deltas[i]), 2 * i), (0.5, 2 * i + 1)] {
                    b.extend(
                        row.iter()
                            .zip(&dirs[u * dim..(u + 1) * dim])
                            .map(|(&r, &d)| r + t * d),
                    );
                }
            }
            cases.push((dim, x, b));
        }
        // Three near copies of each row of `a` in columns c, c + 16, c + 32
        // (one lane), the rest distractors.
        let (a, mut b) = related(19, 16, 48, dim, true);
        let (noise, _) = related(20, 48, 0, dim, false);
        for (j, row) in b.chunks_exact_mut(dim).enumerate() {
            let src = &a[(j % 16) * dim..(j % 16 + 1) * dim];
            for (k, v) in row.iter_mut().enumerate() {
                *v = src[k] + 0.02 * (1.0 + (j / 16) as f32) * noise[j * dim + k];
            }
        }
        let (extra, _) = related(21, 100, 0, dim, true);
        b.extend(extra);
        cases.push((dim, a, b));
        // Rows of `a` in near-identical pairs (1e-4 apart, inside both
        // quantised bounds), so columns near them have two rows within the
        // bound and are re-checked (by a column scan where the pass has one).
        let (base, b) = related(22, 40, 60, dim, true);
        let (noise, _) = related(23, 40, 0, dim, false);
        let a: Vec<f32> = base
            .chunks_exact(dim)
            .enumerate()
            .flat_map(|(i, row)| {
                let twin: Vec<f32> = row
                    .iter()
                    .zip(&noise[i * dim..(i + 1) * dim])
                    .map(|(&x, &n)| x + 1e-4 * n)
                    .collect();
                row.iter().copied().chain(twin).collect::<Vec<f32>>()
            })
            .collect();
        cases.push((dim, a, b));
        let configs = [
            MatchConfig::default(),
            MatchConfig {
                mutual_check: false,
                ..MatchConfig::default()
            },
        ];
        let mut matched = 0;
        for (name, approximate) in kernel::approximations() {
            for (dim, a, b) in &cases {
                let sa = DescriptorSet::new(a, *dim, None).expect("valid");
                let sb = DescriptorSet::new(b, *dim, None).expect("valid");
                for config in &configs {
                    let naive = match_descriptors_naive(&sa, &sb, config).expect("valid");
                    let fast = match_dense_with(a, b, *dim, config, approximate);
                    assert_eq!(pairs(&fast), pairs(&naive), "{name} dim {dim} {config:?}");
                    for (f, n) in fast.iter().zip(&naive) {
                        // Both take the distance of the pair from
                        // `exact_distance_sq`.
                        assert_eq!(f.distance.to_bits(), n.distance.to_bits(), "{name}");
                    }
                    matched += fast.len();
                }
            }
        }
        assert!(matched > 0);
    }

    /// Prepared sets match exactly like the plain ones (and so like the
    /// naive reference), with and without Laplacian gating, on related and
    /// stress sets, for every first pass, and when the two sets were
    /// prepared for different passes; preparing takes the quantised pass
    /// where the CPU has it.
    #[test]
    fn prepared_sets_match_like_the_plain_ones() {
        let mut cases: Vec<(usize, Vec<f32>, Vec<f32>)> =
            [(32, 150, 140), (64, 40, 70), (7, 50, 61)]
                .iter()
                .enumerate()
                .map(|(k, &(dim, ra, rb))| {
                    let (a, b) = related(70 + k as u64, ra, rb, dim, k != 2);
                    (dim, a, b)
                })
                .collect();
        cases.extend(
            kernel::quantisation_stress()
                .into_iter()
                .map(|(_, dim, a, b)| (dim, a, b)),
        );
        let configs = [
            MatchConfig::default(),
            MatchConfig {
                laplacian_gating: true,
                ..MatchConfig::default()
            },
            MatchConfig {
                mutual_check: false,
                ratio: 0.9,
                ..MatchConfig::default()
            },
        ];
        let mut matched = 0;
        let passes = [
            (FirstPass::F32, FirstPass::F32),
            (FirstPass::Int8, FirstPass::Int8),
            (FirstPass::Int16, FirstPass::Int16),
            (FirstPass::Int8, FirstPass::Int16),
            (FirstPass::Bf16, FirstPass::Bf16),
            (FirstPass::Bf16, FirstPass::Int16),
        ];
        for (first_pass, other_pass) in passes {
            for (dim, a, b) in &cases {
                let signs = |n: usize| (0..n).map(|i| i % 3 != 0).collect::<Vec<bool>>();
                let (la, lb) = (signs(a.len() / dim), signs(b.len() / dim));
                let sa = DescriptorSet::new(a, *dim, Some(&la)).expect("valid");
                let sb = DescriptorSet::new(b, *dim, Some(&lb)).expect("valid");
                let (pa, pb) = (
                    PreparedDescriptors::new(&sa, first_pass),
                    PreparedDescriptors::new(&sb, other_pass),
                );
                for config in &configs {
                    let config = MatchConfig {
                        first_pass,
                        ..*config
                    };
                    let naive = match_descriptors_naive(&sa, &sb, &config).expect("valid");
                    let prepared = match_prepared(&pa, &pb, &config).expect("valid");
                    assert_eq!(prepared, naive, "dim {dim} {config:?}");
                    let plain = match_descriptors(&sa, &sb, &config).expect("valid");
                    assert_eq!(plain, naive, "dim {dim} {config:?}");
                    matched += prepared.len();
                }
            }
        }
        assert!(matched > 0);
        let (a, _) = related(80, 20, 0, 32, true);
        let sa = DescriptorSet::new(&a, 32, None).expect("valid");
        let vnni = kernel::approximations()
            .iter()
            .any(|(name, _)| *name == "vnni" || *name == "avx-vnni");
        for pass in [FirstPass::Int8, FirstPass::Int16, FirstPass::Bf16] {
            assert_eq!(PreparedDescriptors::new(&sa, pass).is_quantised(), vnni);
        }
        assert!(!PreparedDescriptors::new(&sa, FirstPass::F32).is_quantised());
        // Different dimensions are an error, as for match_descriptors.
        let c = [0.5f32; 7];
        let sc = DescriptorSet::new(&c, 7, None).expect("valid");
        let (pa, pc) = (
            PreparedDescriptors::new(&sa, FirstPass::Int8),
            PreparedDescriptors::new(&sc, FirstPass::Int8),
        );
        assert!(match_prepared(&pa, &pc, &MatchConfig::default()).is_err());
    }
}
