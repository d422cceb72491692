//! The fast, approximate distance pass: a blocked `|a|² + |b|² − 2 a·b` kernel
//! that keeps, in the same pass, the two smallest approximate squared
//! distances of every row of `a` (and a lower bound on the third) and the
//! two smallest of every row of `b`.
//!
//! The values it returns are approximate, with a bound on their error per
//! row and per column ([`Approx`]); [`crate::matcher`] uses them only to find
//! candidates and re-checks every decision whose margin is below the bound
//! with exact distances, so the final result equals the naive reference.
//! Three sources of distances share the tiles and updates below
//! ([`pass_core`] over a [`Tiles`]): the split-bf16 pass on AMX-BF16 tiles
//! (`quantised::split_bf16`, the default where the process can use them), the
//! quantised passes of [`quantised`] (int16 codes, the default elsewhere, or
//! int8 codes, on AVX-512 VNNI, on AVX-VNNI where AVX-512 is missing, int8
//! on AMX tiles where the process can use them; bounds from the
//! quantisation errors) where the CPU has them, and the f32 kernel
//! otherwise (bound [`error_bound_sq`], rounding only).
//!
//! Layout: `b` is packed into panels of `NB = 16` rows stored `[k][16]` and
//! scaled by −2, with `|b|²` as the accumulators' start, so a dot product
//! ends at `|b|² − 2 a·b` and one add of `|a|²` gives the distance. Work goes
//! in tiles of `TR = 24` rows of `a` × `TP = 8` panels (128 columns):
//! 1. micro-tiles (AVX-512: 8 rows × 2 panels = 16 accumulators; AVX2: 6 rows
//!    × 1 panel = 12) of broadcast-FMAs write the tile's distances to a
//!    12 KiB stack buffer (enough independent FMA chains to keep both FMA
//!    ports busy);
//! 2. each row's per-lane running top two is updated, as keys that carry the
//!    panel number in their low mantissa bits (a min/max network, no
//!    compares or index registers);
//! 3. each panel's 16 columns' per-lane top two and the row of the first are
//!    updated (min/max plus one compare and masked move).
//!
//! On AVX-512, steps 2 and 3 are one sweep over the buffer with the tile's
//! column state in registers ([`tile_update_avx512`]); elsewhere two passes.
//! Lane state stays in registers across a tile; nothing branches on the data.
//! The lanes of a row are merged once at its end (three horizontal minima).
//! Copies for AVX-512F, AVX2+FMA (picked at run time with
//! `is_x86_feature_detected!`) and portable Rust.

// Index loops over fixed-size lane arrays mirror the SIMD code they stand for.
#![allow(clippy::needless_range_loop)]

#[cfg(target_arch = "x86_64")]
mod quantised;

use crate::FirstPass;

/// Columns (rows of `b`) per packed panel: two AVX2 registers, one AVX-512 register.
pub(crate) const NB: usize = 16;

/// Rows of `b` (a column of the distance matrix), packed panel by panel as
/// `[panel][k][NB]` so the kernel reads one contiguous `NB`-wide vector per
/// dimension, and scaled by −2 (exact barring overflow and underflow: a
/// power of two) so that a dot-product
/// accumulator started at `|b|²` ends at `|b|² − 2 a·b`.
pub(crate) struct PackedB {
    /// `panels · dim · NB` values `−2·b`; columns past `rows` are zero.
    data: Vec<f32>,
    /// `panels · NB` squared norms; `+∞` past `rows`, so padding never wins.
    norms_sq: Vec<f32>,
    panels: usize,
    rows: usize,
}

impl PackedB {
    /// Packs `rows` descriptors of `dim` values (row-major in `data`).
    #[inline(always)]
    pub(crate) fn new(data: &[f32], rows: usize, dim: usize) -> Self {
        Self::new_with(data, rows, dim, fill_panel)
    }

    /// [`PackedB::new`] with a given panel transposition (see [`fill_panel`]).
    #[inline(always)]
    fn new_with(
        data: &[f32],
        rows: usize,
        dim: usize,
        fill: impl Fn(&[f32], usize, &mut [f32]),
    ) -> Self {
        let panels = rows.div_ceil(NB);
        let mut packed = vec![0.0f32; panels * dim * NB];
        let mut norms_sq = vec![f32::INFINITY; panels * NB];
        for (p, panel) in packed.chunks_exact_mut(dim * NB).enumerate() {
            let live = NB.min(rows - p * NB);
            fill(&data[p * NB * dim..(p * NB + live) * dim], dim, panel);
            // |b|² from the packed −2·b: (−2x)² = 4x² and the f32 sum of the
            // 4x² is 4 times the sum of the x² (power-of-two scaling is exact
            // barring overflow and underflow), but this loop runs across the
            // 16 columns at once.
            let mut acc = [0.0f32; NB];
            for out in panel.chunks_exact(NB) {
                for c in 0..NB {
                    acc[c] += out[c] * out[c];
                }
            }
            for c in 0..live {
                norms_sq[p * NB + c] = 0.25 * acc[c];
            }
        }
        Self {
            data: packed,
            norms_sq,
            panels,
            rows,
        }
    }

    /// The largest squared norm of a real (non-padding) row, 0 when empty.
    pub(crate) fn max_norm_sq(&self) -> f32 {
        self.norms_sq
            .iter()
            .filter(|x| x.is_finite())
            .fold(0.0f32, |m, &x| m.max(x))
    }
}

/// Writes `−2·src` (up to `NB` rows of `dim` values) transposed into `panel`
/// (`[k][c]`, `dim · NB` values, zero past the rows of `src`).
#[inline(always)]
fn fill_panel(src: &[f32], dim: usize, panel: &mut [f32]) {
    for (c, row) in src.chunks_exact(dim).enumerate() {
        for (out, &x) in panel.chunks_exact_mut(NB).zip(row) {
            out[c] = -2.0 * x;
        }
    }
}

/// [`fill_panel`] with one masked 16-lane gather per dimension (the
/// compiler's own vectorisation of the loop above uses slow scatters).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn fill_panel_avx512(src: &[f32], dim: usize, panel: &mut [f32]) {
    use std::arch::x86_64::*;
    let live = src.len() / dim;
    assert!(
        live <= NB && src.len() == live * dim && panel.len() == dim * NB,
        "panel shapes"
    );
    let idx = _mm512_mullo_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        _mm512_set1_epi32(dim as i32),
    );
    let mask = ((1u32 << live) - 1) as __mmask16;
    let minus_two = _mm512_set1_ps(-2.0);
    for k in 0..dim {
        // SAFETY: lane c < live reads src[c·dim + k], below live·dim (checked
        // above); the other lanes are masked off and not read. The store
        // writes panel[k·NB..(k + 1)·NB], inside dim·NB.
        unsafe {
            let v = _mm512_mask_i32gather_ps::<4>(
                _mm512_setzero_ps(),
                mask,
                idx,
                src.as_ptr().add(k).cast(),
            );
            _mm512_storeu_ps(panel.as_mut_ptr().add(k * NB), _mm512_mul_ps(v, minus_two));
        }
    }
}

/// The squared norm of `x` in f32, in eight interleaved partial sums (a
/// plain sequential sum is one long dependency chain that does not
/// vectorise); the order is fixed, and [`error_bound_sq`] holds for any.
#[inline(always)]
pub(crate) fn norm_sq(x: &[f32]) -> f32 {
    let mut partial = [0.0f32; 8];
    let chunks = x.chunks_exact(8);
    for (k, &v) in chunks.remainder().iter().enumerate() {
        partial[k] = v * v;
    }
    for c in chunks {
        for k in 0..8 {
            partial[k] += c[k] * c[k];
        }
    }
    ((partial[0] + partial[4]) + (partial[1] + partial[5]))
        + ((partial[2] + partial[6]) + (partial[3] + partial[7]))
}

/// The two smallest approximate squared distances of one row of `a` with
/// their columns (`None` while fewer candidates were seen), and a lower bound
/// on the third smallest: every other column's value is at least
/// `value_sq[2]` (see [`RowLanes`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct RowTop {
    pub(crate) value_sq: [f32; 3],
    pub(crate) index: [Option<u32>; 2],
}

/// No candidate seen yet.
pub(crate) const EMPTY_ROW: RowTop = RowTop {
    value_sq: [f32::INFINITY; 3],
    index: [None; 2],
};

/// For every row of `b` (a column of the distance matrix), the two smallest
/// approximate squared distances and the row of `a` holding the first.
/// Padded to whole panels.
pub(crate) struct ColTops {
    pub(crate) first_sq: Vec<f32>,
    pub(crate) second_sq: Vec<f32>,
    pub(crate) index: Vec<u32>,
}

impl ColTops {
    pub(crate) fn new(rows_b: usize) -> Self {
        let n = rows_b.div_ceil(NB) * NB;
        Self {
            first_sq: vec![f32::INFINITY; n],
            second_sq: vec![f32::INFINITY; n],
            index: vec![u32::MAX; n],
        }
    }
}

/// A bound on `|approx − exact|` of any squared distance between rows of norms
/// at most `max_a_sq` and `max_b_sq` in `dim` dimensions, whatever the
/// summation order or FMA use: dot product and norms each err by at most
/// `γ_dim · (|a|² + |b|²)` (Higham, Accuracy and Stability, §3.1) plus three
/// roundings of the final sums; `(4·dim + 32)·u` has ample head room. The
/// absolute `(dim + 8) · 2⁻¹⁴⁶` covers results and squares that fall below
/// the normal range (at most half a subnormal step, 2⁻¹⁵⁰, per operation).
#[inline]
pub(crate) fn error_bound_sq(dim: usize, max_a_sq: f64, max_b_sq: f64) -> f64 {
    let unit_roundoff = f64::from(f32::EPSILON) / 2.0;
    // 2⁻¹⁴⁶.
    let underflow = (dim as f64 + 8.0) * 1.1210387714598537e-44;
    (4.0 * dim as f64 + 32.0) * unit_roundoff * (max_a_sq + max_b_sq) + underflow
}

/// [`crate::exact_distance_sq`] for this CPU: the AVX-512F/VL copy when the
/// CPU has it, else the portable one; both give the same bits.
pub(crate) fn exact_distance_sq_fn() -> fn(&[f32], &[f32]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512vl")
    {
        return |a, b| {
            // SAFETY: AVX-512F/VL detected just above (the closure is only
            // returned then).
            unsafe { exact_distance_sq_avx512(a, b) }
        };
    }
    crate::exact_distance_sq
}

/// [`crate::exact_distance_sq`] with the eight partial sums as the lanes of
/// one f64 register (component `k` into lane `k mod 8`, squares not fused
/// into the sums, the lanes combined in the same fixed order), so the bits
/// are the same; the last, partial chunk is a masked load, and its zero
/// lanes add `+0.0` to sums that are never `−0.0`, which changes nothing.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl")]
fn exact_distance_sq_avx512(a: &[f32], b: &[f32]) -> f64 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let mut acc = _mm512_setzero_pd();
    for k0 in (0..n).step_by(8) {
        let mask = ((1u32 << (n - k0).min(8)) - 1) as __mmask8;
        // SAFETY: lanes below min(8, n − k0) read a[k0 ..] and b[k0 ..],
        // inside both slices; the other lanes are masked off and not read.
        unsafe {
            let x = _mm512_cvtps_pd(_mm256_maskz_loadu_ps(mask, a.as_ptr().add(k0)));
            let y = _mm512_cvtps_pd(_mm256_maskz_loadu_ps(mask, b.as_ptr().add(k0)));
            let d = _mm512_sub_pd(x, y);
            acc = _mm512_add_pd(acc, _mm512_mul_pd(d, d));
        }
    }
    // ((p0 + p4) + (p1 + p5)) + ((p2 + p6) + (p3 + p7)) in registers: the
    // halves' sum holds the four inner sums, then pairs, then the total.
    let q = _mm256_add_pd(
        _mm512_castpd512_pd256(acc),
        _mm512_extractf64x4_pd::<1>(acc),
    );
    let (lo, hi) = (_mm256_castpd256_pd128(q), _mm256_extractf128_pd::<1>(q));
    let pairs = _mm_add_pd(_mm_unpacklo_pd(lo, hi), _mm_unpackhi_pd(lo, hi));
    _mm_cvtsd_f64(_mm_add_sd(pairs, _mm_unpackhi_pd(pairs, pairs)))
}

/// The approximate pass's results: every row's top two (and bound on the
/// third) and every column's top two, and bounds on `|approx − exact|` of
/// every value a row's top holds (`row_bound_sq`, keys included) and of a
/// column's (`col_bound_sq`).
pub(crate) struct Approx<'p> {
    pub(crate) rows: Vec<RowTop>,
    pub(crate) cols: ColTops,
    pub(crate) row_bound_sq: Vec<f64>,
    pub(crate) col_bound_sq: Vec<f64>,
    /// The quantised packings, to recompute one row's or column's values
    /// (see [`Approx::row_candidates`]).
    #[cfg(target_arch = "x86_64")]
    scan: Option<quantised::RowScan<'p>>,
    #[cfg(not(target_arch = "x86_64"))]
    scan: std::marker::PhantomData<&'p ()>,
}

impl Approx<'_> {
    /// The columns whose approximate squared distance to row `i` (the same
    /// values the pass compared, without keys) is at most `limit`, in
    /// increasing order; `None` for the f32 passes, whose bound is small
    /// enough that the matcher rarely needs a row again.
    pub(crate) fn row_candidates(&self, i: usize, limit: f64) -> Option<Vec<u32>> {
        #[cfg(target_arch = "x86_64")]
        {
            self.scan.as_ref().map(|s| s.candidates(i, limit))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (i, limit);
            None
        }
    }

    /// The rows whose approximate squared distance to column `j` is at most
    /// `limit`, in increasing order, where the pass can recompute a column
    /// (the int16 pass); `None` otherwise.
    pub(crate) fn column_candidates(&self, j: usize, limit: f64) -> Option<Vec<u32>> {
        #[cfg(target_arch = "x86_64")]
        {
            self.scan
                .as_ref()
                .and_then(|s| s.column_candidates(j, limit))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (j, limit);
            None
        }
    }
}

/// A whole approximate pass over two non-empty row-major sets, `b` of at
/// most 2²⁰ panels.
#[cfg(test)]
pub(crate) type Approximate = fn(&[f32], &[f32], usize) -> Approx<'static>;

/// The quantised codes of a first pass, `None` for f32.
#[cfg(target_arch = "x86_64")]
fn codes(first_pass: FirstPass) -> Option<quantised::Codes> {
    match first_pass {
        FirstPass::F32 => None,
        FirstPass::Int8 => Some(quantised::Codes::I8),
        // int16 is where the split pass does not run.
        FirstPass::Int16 | FirstPass::Bf16 => Some(quantised::Codes::I16),
    }
}

/// Whether `first_pass` takes the split-bf16 pass for rows of `dim` values
/// here.
#[cfg(target_arch = "x86_64")]
fn takes_split(first_pass: FirstPass, dim: usize) -> bool {
    first_pass == FirstPass::Bf16
        && dim <= quantised::split_bf16::MAX_DIM
        && quantised::split_bf16::usable()
}

/// The approximate pass `first_pass` takes on this CPU for rows of `dim`
/// values, named by instruction set and arithmetic (what the report's
/// `timings.json` records, so that the time per pair can be attributed).
pub fn first_pass_in_use(first_pass: FirstPass, dim: usize) -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if takes_split(first_pass, dim) {
            return "AMX-BF16, split bf16";
        }
        if let Some(codes) = codes(first_pass)
            && dim <= quantised::MAX_DIM
            && let Some(engine) = quantised::Engine::best()
        {
            return match (engine, codes) {
                (quantised::Engine::Amx, quantised::Codes::I8) => "AMX, int8",
                (quantised::Engine::Vnni, quantised::Codes::I8) => "AVX-512 VNNI, int8",
                (quantised::Engine::Amx | quantised::Engine::Vnni, quantised::Codes::I16) => {
                    "AVX-512 VNNI, int16"
                }
                (quantised::Engine::AvxVnni, quantised::Codes::I8) => "AVX-VNNI, int8",
                (quantised::Engine::AvxVnni, quantised::Codes::I16) => "AVX-VNNI, int16",
            };
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "AVX-512, f32";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "AVX2 and FMA, f32";
        }
    }
    let _ = (first_pass, dim);
    "portable, f32"
}

/// The approximate pass for this CPU: the quantised one `first_pass` names
/// where it applies (see [`quantised`]); else, and for `F32`, the best f32
/// kernel.
pub(crate) fn approximate(
    a: &[f32],
    b: &[f32],
    dim: usize,
    first_pass: FirstPass,
) -> Approx<'static> {
    #[cfg(target_arch = "x86_64")]
    if takes_split(first_pass, dim)
        && let Some(approx) = quantised::split_bf16::approximate_rows(a, b, dim)
    {
        return approx;
    }
    #[cfg(target_arch = "x86_64")]
    if let Some(codes) = codes(first_pass)
        && let Some(approx) = quantised::approximate(a, b, dim, codes)
    {
        return approx;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = first_pass;
    approximate_f32(a, b, dim, approx_pass)
}

/// One set prepared for its first pass (see `crate::PreparedDescriptors`):
/// quantised and packed for a quantised pass where it applies, else the
/// f32 kernel's squared norms and panels of the set.
pub(crate) struct PreparedSet {
    /// The split-bf16 layouts, for `FirstPass::Bf16` where it runs.
    #[cfg(target_arch = "x86_64")]
    split: Option<quantised::split_bf16::Split>,
    #[cfg(target_arch = "x86_64")]
    quantised: Option<quantised::Prepared>,
    /// The rows' squared norms (for the set as `a`) and panels (as `b`).
    f32: Option<(Vec<f32>, PackedB)>,
}

impl PreparedSet {
    /// For a quantised `first_pass`, quantises and packs `data` (`dim`
    /// values a row) when this CPU runs that pass and the values are in its
    /// range; otherwise prepares it for the f32 kernel.
    pub(crate) fn new(data: &[f32], dim: usize, first_pass: FirstPass) -> Self {
        #[cfg(target_arch = "x86_64")]
        let split = (takes_split(first_pass, dim) && !data.is_empty())
            .then(|| quantised::split_bf16::Split::new(data, dim, true))
            .filter(quantised::split_bf16::Split::in_range);
        #[cfg(target_arch = "x86_64")]
        let quantised = codes(first_pass)
            .filter(|_| split.is_none())
            .and_then(|c| quantised::Prepared::new(data, dim, c));
        #[cfg(target_arch = "x86_64")]
        let needs_f32 = split.is_none() && quantised.is_none();
        #[cfg(not(target_arch = "x86_64"))]
        let (needs_f32, _) = (true, first_pass);
        Self {
            #[cfg(target_arch = "x86_64")]
            split,
            #[cfg(target_arch = "x86_64")]
            quantised,
            f32: needs_f32.then(|| prepare(data, data, dim)),
        }
    }

    /// Whether a quantised pass will run on this set.
    pub(crate) fn is_quantised(&self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            self.split.is_some() || self.quantised.is_some()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }
}

/// [`approximate`] on sets prepared from `a` and `b`: the quantised pass on
/// the prepared packings when both have one of the same codes, else the
/// best f32 kernel.
pub(crate) fn approximate_prepared<'p>(
    (a, pa): (&[f32], &'p PreparedSet),
    (b, pb): (&[f32], &'p PreparedSet),
    dim: usize,
) -> Approx<'p> {
    #[cfg(target_arch = "x86_64")]
    if let (Some(x), Some(y)) = (&pa.split, &pb.split)
        && let Some(approx) = quantised::split_bf16::approximate(x, y, dim)
    {
        return approx;
    }
    #[cfg(target_arch = "x86_64")]
    if let (Some(x), Some(y)) = (&pa.quantised, &pb.quantised)
        && let Some(approx) = quantised::approximate_prepared(x, y, dim)
    {
        return approx;
    }
    match (&pa.f32, &pb.f32) {
        (Some((na, _)), Some((_, packed))) => approximate_packed(a, na, packed, dim, approx_pass),
        _ => approximate_f32(a, b, dim, approx_pass),
    }
}

/// The f32 pass with a given kernel copy, with one bound for every value.
pub(crate) fn approximate_f32(a: &[f32], b: &[f32], dim: usize, pass: Pass) -> Approx<'static> {
    let (na, packed) = prepare(a, b, dim);
    approximate_packed(a, &na, &packed, dim, pass)
}

/// [`approximate_f32`] on the squared norms `na` of `a`'s rows and `b`
/// packed (see [`prepare`]).
fn approximate_packed(
    a: &[f32],
    na: &[f32],
    packed: &PackedB,
    dim: usize,
    pass: Pass,
) -> Approx<'static> {
    let (rows_a, rows_b) = (a.len() / dim, packed.rows);
    let mut rows = vec![EMPTY_ROW; rows_a];
    let mut cols = ColTops::new(rows_b);
    pass(a, na, dim, packed, &mut rows, &mut cols);
    let max_a_sq = na.iter().copied().fold(0.0f32, f32::max);
    let max_b_sq = packed.max_norm_sq();
    let bound = error_bound_sq(dim, f64::from(max_a_sq), f64::from(max_b_sq));
    let low_mask = key_mask(packed.panels).expect("at most 2^20 panels: checked by the caller");
    let row_bound = bound + key_error_sq(low_mask, max_a_sq, max_b_sq, bound);
    Approx {
        rows,
        cols,
        row_bound_sq: vec![row_bound; rows_a],
        col_bound_sq: vec![bound; rows_b],
        #[cfg(target_arch = "x86_64")]
        scan: None,
        #[cfg(not(target_arch = "x86_64"))]
        scan: std::marker::PhantomData,
    }
}

/// The squared norms of the rows of `a` and the packed rows of `b`, compiled
/// for the best instruction set at hand (the same code, wider registers).
pub(crate) fn prepare(a: &[f32], b: &[f32], dim: usize) -> (Vec<f32>, PackedB) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { prepare_avx512(a, b, dim) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { prepare_avx2(a, b, dim) };
        }
    }
    prepare_generic(a, b, dim)
}

/// [`norm_sq`] of every row, in a plain loop so that it inlines into the
/// instruction-set specific callers.
#[inline(always)]
fn row_norms(a: &[f32], dim: usize) -> Vec<f32> {
    let mut na = Vec::with_capacity(a.len() / dim);
    for row in a.chunks_exact(dim) {
        na.push(norm_sq(row));
    }
    na
}

#[inline(always)]
fn prepare_generic(a: &[f32], b: &[f32], dim: usize) -> (Vec<f32>, PackedB) {
    let na = row_norms(a, dim);
    (na, PackedB::new(b, b.len() / dim, dim))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2")]
fn prepare_avx512(a: &[f32], b: &[f32], dim: usize) -> (Vec<f32>, PackedB) {
    let na = row_norms(a, dim);
    // The closure inherits this function's target features.
    let fill = |src: &[f32], dim: usize, panel: &mut [f32]| fill_panel_avx512(src, dim, panel);
    (na, PackedB::new_with(b, b.len() / dim, dim, fill))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn prepare_avx2(a: &[f32], b: &[f32], dim: usize) -> (Vec<f32>, PackedB) {
    prepare_generic(a, b, dim)
}

/// Runs the approximate pass: `rows` (len = rows of `a`) and `cols` are
/// overwritten. `na` holds the [`norm_sq`] of every row of `a`.
pub(crate) fn approx_pass(
    a: &[f32],
    na: &[f32],
    dim: usize,
    b: &PackedB,
    rows: &mut [RowTop],
    cols: &mut ColTops,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            unsafe { pass_avx512(a, na, dim, b, rows, cols) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            unsafe { pass_avx2(a, na, dim, b, rows, cols) };
            return;
        }
    }
    pass_portable(a, na, dim, b, rows, cols);
}

/// The portable kernel, callable directly so tests cover it on any CPU.
pub(crate) fn pass_portable(
    a: &[f32],
    na: &[f32],
    dim: usize,
    b: &PackedB,
    rows: &mut [RowTop],
    cols: &mut ColTops,
) {
    match dim {
        32 => pass::<32, 4, 1, Portable>(a, na, dim, b, rows, cols),
        _ => pass::<0, 4, 1, Portable>(a, na, dim, b, rows, cols),
    }
}

/// AVX-512 copy: micro-tiles of 8 rows × 2 panels = 16 accumulator registers,
/// enough independent FMA chains to hide the FMA latency on two ports.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
pub(crate) fn pass_avx512(
    a: &[f32],
    na: &[f32],
    dim: usize,
    b: &PackedB,
    rows: &mut [RowTop],
    cols: &mut ColTops,
) {
    match dim {
        32 => pass::<32, 8, 2, Avx512>(a, na, dim, b, rows, cols),
        64 => pass::<64, 8, 2, Avx512>(a, na, dim, b, rows, cols),
        128 => pass::<128, 8, 2, Avx512>(a, na, dim, b, rows, cols),
        _ => pass::<0, 8, 2, Avx512>(a, na, dim, b, rows, cols),
    }
}

/// AVX2 + FMA copy: micro-tiles of 6 rows × 1 panel = 12 accumulator registers
/// (of 16), again enough chains for two FMA ports.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(crate) fn pass_avx2(
    a: &[f32],
    na: &[f32],
    dim: usize,
    b: &PackedB,
    rows: &mut [RowTop],
    cols: &mut ColTops,
) {
    match dim {
        32 => pass::<32, 6, 1, Avx2>(a, na, dim, b, rows, cols),
        64 => pass::<64, 6, 1, Avx2>(a, na, dim, b, rows, cols),
        128 => pass::<128, 6, 1, Avx2>(a, na, dim, b, rows, cols),
        _ => pass::<0, 6, 1, Avx2>(a, na, dim, b, rows, cols),
    }
}

/// Rows of `a` per tile.
const TR: usize = 24;
/// Panels of `b` per tile.
pub(crate) const TP: usize = 8;
/// Columns per tile: a tile of distances is `TR × TC` f32 = 12 KiB, in L1.
const TC: usize = TP * NB;

/// One tile of approximate squared distances, `[row][column]`.
type TileBuf = [[f32; TC]; TR];

/// Per-lane running top two keys of one row of `a` across the panels:
/// lane `c` sees the columns `c, c + NB, c + 2·NB, …`. Two per lane are
/// enough for the row's top two; the third smallest is only needed as a
/// bound (is every other column far behind the second?), and the lanes give
/// one: the smallest lane head left after popping the top two, where a lane
/// popped twice keeps its second as the floor of the values it dropped. A key is the
/// approximate squared distance with its low mantissa bits (`low_mask`)
/// replaced by the panel number, so the lanes need no index registers: the
/// column of a key is `panel · NB + lane` ([`key_column`]). The price is a
/// perturbation of at most `low_mask` units in the last place, which
/// [`key_error_sq`] bounds.
#[derive(Clone, Copy)]
struct RowLanes {
    v1: [f32; NB],
    v2: [f32; NB],
}

const EMPTY_LANES: RowLanes = RowLanes {
    v1: [f32::INFINITY; NB],
    v2: [f32::INFINITY; NB],
};

/// The mask of the key bits that carry the panel number: enough bits for
/// `panels − 1`. `None` beyond 2²⁰ panels (16.7 million rows of `b`), where the
/// perturbation would no longer be small.
pub(crate) fn key_mask(panels: usize) -> Option<u32> {
    match panels {
        0 | 1 => Some(0),
        p if p <= 1 << 20 => Some(u32::MAX >> ((p - 1) as u32).leading_zeros()),
        _ => None,
    }
}

/// The key of distance `d` in panel `panel` (see [`RowLanes`]).
#[inline(always)]
fn key(d: f32, panel: u32, low_mask: u32) -> f32 {
    f32::from_bits((d.to_bits() & !low_mask) | panel)
}

/// The column a finite key stands for in lane `lane`; `None` for the empty
/// key `+∞` (a padding or never-filled slot).
#[inline(always)]
fn key_column(k: f32, lane: usize, low_mask: u32) -> Option<u32> {
    (k != f32::INFINITY).then(|| (k.to_bits() & low_mask) * NB as u32 + lane as u32)
}

/// A bound on `|key − value|` for values up to `(|a| + |b|)² + error` in
/// magnitude: `low_mask` units in the last place (at most `2⁻²³·|value|` each
/// for normal values, `2⁻¹⁴⁹` below).
pub(crate) fn key_error_sq(low_mask: u32, max_a_sq: f32, max_b_sq: f32, error_sq: f64) -> f64 {
    let largest = 2.0 * (f64::from(max_a_sq) + f64::from(max_b_sq)) + error_sq;
    f64::from(low_mask) * (largest * f64::from(f32::EPSILON) + f64::from(f32::MIN_POSITIVE))
}

/// Per-lane running top two of the 16 columns of one panel (a local copy, so
/// that it stays in registers across the rows of a tile).
#[derive(Clone, Copy)]
struct ColLanes {
    v1: [f32; NB],
    v2: [f32; NB],
    i1: [u32; NB],
}

/// The instruction-set specific pieces of the kernel. All updates are
/// branch-free selects with a strict `<`, so the earlier of equal values stays.
trait Isa {
    /// The squared distances `|a|² + (|b|² − 2 a·b)` of `MR` rows of `a`
    /// (squared norms `na`) to the `NP · NB` columns of `NP` consecutive
    /// packed panels (`NP · dim · NB` values, `[panel][k][c]`, with squared
    /// norms `nb`), written to `out[row0 + r][col0 + c]`.
    fn dots<const MR: usize, const NP: usize>(
        arows: &[&[f32]; MR],
        na: &[f32; MR],
        panels: &[f32],
        nb: &[f32],
        out: &mut TileBuf,
        row0: usize,
        col0: usize,
    );
    /// Offers distances `d` of the columns of panel `panel` to a row's lanes,
    /// as keys (see [`RowLanes`]).
    fn row_update(l: &mut RowLanes, d: &[f32; NB], panel: u32, low_mask: u32);
    /// Offers distances `d` of row `i` to a panel's column lanes.
    fn col_update(l: &mut ColLanes, d: &[f32; NB], i: u32);
    /// Offers a tile's distances (rows `r0 .. r0 + live`, panels
    /// `p0 .. p0 + np`) to the rows' lanes and to the columns' tops: each
    /// row's panels in order, each column's rows in order.
    #[inline(always)]
    fn tile_update(tile: TileUpdate, lanes: &mut [RowLanes; TR], cols: &mut ColTops) {
        tile_update_steps::<Self>(tile, lanes, cols);
    }
    /// Merges the lanes of a row into its top two and the bound on its
    /// third.
    fn reduce(l: &RowLanes, low_mask: u32) -> RowTop {
        reduce_lanes(l, low_mask)
    }
    /// [`Isa::reduce`] of every row of `lanes` into `out` (the same
    /// length).
    #[inline(always)]
    fn reduce_rows(lanes: &[RowLanes], low_mask: u32, out: &mut [RowTop]) {
        for (l, top) in lanes.iter().zip(out) {
            *top = Self::reduce(l, low_mask);
        }
    }
}

/// [`Isa::tile_update`] one [`Isa::row_update`] and [`Isa::col_update`] at
/// a time.
#[inline(always)]
fn tile_update_steps<I: Isa + ?Sized>(
    tile: TileUpdate,
    lanes: &mut [RowLanes; TR],
    cols: &mut ColTops,
) {
    let TileUpdate {
        buf,
        r0,
        live,
        p0,
        np,
        low_mask,
        row_terms,
    } = tile;
    for (r, lane) in lanes.iter_mut().enumerate().take(live) {
        let mut l = *lane;
        for q in 0..np {
            let d: &[f32; NB] = buf[r][q * NB..(q + 1) * NB]
                .try_into()
                .expect("panel-sized");
            I::row_update(&mut l, d, (p0 + q) as u32, low_mask);
        }
        *lane = l;
    }
    for q in 0..np {
        let span = (p0 + q) * NB..(p0 + q + 1) * NB;
        let mut col = ColLanes {
            v1: cols.first_sq[span.clone()].try_into().expect("panel-sized"),
            v2: cols.second_sq[span.clone()]
                .try_into()
                .expect("panel-sized"),
            i1: cols.index[span.clone()].try_into().expect("panel-sized"),
        };
        for r in 0..live {
            let d: &[f32; NB] = buf[r][q * NB..(q + 1) * NB]
                .try_into()
                .expect("panel-sized");
            match row_terms {
                None => I::col_update(&mut col, d, (r0 + r) as u32),
                Some(t) => {
                    let d = std::array::from_fn(|c| d[c] + t[r]);
                    I::col_update(&mut col, &d, (r0 + r) as u32);
                }
            }
        }
        cols.first_sq[span.clone()].copy_from_slice(&col.v1);
        cols.second_sq[span.clone()].copy_from_slice(&col.v2);
        cols.index[span].copy_from_slice(&col.i1);
    }
}

/// One tile of distances for [`Isa::tile_update`].
#[derive(Clone, Copy)]
struct TileUpdate<'a> {
    buf: &'a TileBuf,
    r0: usize,
    live: usize,
    p0: usize,
    np: usize,
    low_mask: u32,
    /// Where the values lack a term of each row (see
    /// [`Tiles::row_terms`]): the `live` terms, added (in f32) to the
    /// values the columns' tops see.
    row_terms: Option<&'a [f32]>,
}

/// Plain Rust: whatever the compile target offers.
struct Portable;

impl Isa for Portable {
    #[inline(always)]
    fn dots<const MR: usize, const NP: usize>(
        arows: &[&[f32]; MR],
        na: &[f32; MR],
        panels: &[f32],
        nb: &[f32],
        out: &mut TileBuf,
        row0: usize,
        col0: usize,
    ) {
        let dim = panels.len() / (NP * NB);
        for q in 0..NP {
            let panel = &panels[q * dim * NB..(q + 1) * dim * NB];
            let mut acc = [[0.0f32; NB]; MR];
            for r in 0..MR {
                acc[r].copy_from_slice(&nb[q * NB..(q + 1) * NB]);
            }
            for (k, bk) in panel.chunks_exact(NB).enumerate() {
                for r in 0..MR {
                    let x = arows[r][k];
                    for c in 0..NB {
                        acc[r][c] += x * bk[c];
                    }
                }
            }
            for r in 0..MR {
                for c in 0..NB {
                    out[row0 + r][col0 + q * NB + c] = acc[r][c] + na[r];
                }
            }
        }
    }

    #[inline(always)]
    fn row_update(l: &mut RowLanes, d: &[f32; NB], panel: u32, low_mask: u32) {
        for c in 0..NB {
            let x = key(d[c], panel, low_mask);
            let (m1, m2) = (x < l.v1[c], x < l.v2[c]);
            l.v2[c] = if m1 {
                l.v1[c]
            } else if m2 {
                x
            } else {
                l.v2[c]
            };
            l.v1[c] = if m1 { x } else { l.v1[c] };
        }
    }

    #[inline(always)]
    fn col_update(l: &mut ColLanes, d: &[f32; NB], i: u32) {
        for c in 0..NB {
            let x = d[c];
            let (m1, m2) = (x < l.v1[c], x < l.v2[c]);
            l.v2[c] = if m1 {
                l.v1[c]
            } else if m2 {
                x
            } else {
                l.v2[c]
            };
            l.v1[c] = if m1 { x } else { l.v1[c] };
            l.i1[c] = if m1 { i } else { l.i1[c] };
        }
    }
}

/// AVX2 + FMA; only instantiated inside `pass_avx2`.
#[cfg(target_arch = "x86_64")]
struct Avx2;

#[cfg(target_arch = "x86_64")]
impl Isa for Avx2 {
    #[inline(always)]
    fn dots<const MR: usize, const NP: usize>(
        arows: &[&[f32]; MR],
        na: &[f32; MR],
        panels: &[f32],
        nb: &[f32],
        out: &mut TileBuf,
        row0: usize,
        col0: usize,
    ) {
        // SAFETY: `Avx2` is used only by `pass_avx2`, which runs only after
        // AVX2 and FMA were detected.
        unsafe { dots_avx2::<MR, NP>(arows, na, panels, nb, out, row0, col0) }
    }

    #[inline(always)]
    fn row_update(l: &mut RowLanes, d: &[f32; NB], panel: u32, low_mask: u32) {
        // SAFETY: `Avx2` is used only by `pass_avx2`, which runs only after
        // AVX2 was detected.
        unsafe { row_update_avx2(l, d, panel, low_mask) }
    }

    #[inline(always)]
    fn col_update(l: &mut ColLanes, d: &[f32; NB], i: u32) {
        // SAFETY: as in `row_update`.
        unsafe { col_update_avx2(l, d, i) }
    }

    #[inline(always)]
    fn reduce(l: &RowLanes, low_mask: u32) -> RowTop {
        // SAFETY: as in `row_update`.
        unsafe { reduce_avx2(l, low_mask) }
    }
}

/// Checks the shapes every `dots_*` kernel relies on for its unchecked loads.
#[inline(always)]
fn check_dots_shapes<const MR: usize, const NP: usize>(
    arows: &[&[f32]; MR],
    panels: &[f32],
    nb: &[f32],
    row0: usize,
    col0: usize,
) -> usize {
    let dim = panels.len() / (NP * NB);
    assert!(
        panels.len() == NP * dim * NB
            && nb.len() == NP * NB
            && arows.iter().all(|r| r.len() == dim)
            && row0 + MR <= TR
            && col0 + NP * NB <= TC,
        "kernel tile shapes"
    );
    dim
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn dots_avx2<const MR: usize, const NP: usize>(
    arows: &[&[f32]; MR],
    na: &[f32; MR],
    panels: &[f32],
    nb: &[f32],
    out: &mut TileBuf,
    row0: usize,
    col0: usize,
) {
    use std::arch::x86_64::*;
    let dim = check_dots_shapes::<MR, NP>(arows, panels, nb, row0, col0);
    for q in 0..NP {
        // SAFETY: shapes checked above: `nb` has NB values per panel, each
        // panel `dim · NB`, each row of `a` `dim`, and the output tile has
        // room for MR rows × NB columns at (row0, col0 + q·NB).
        unsafe {
            let pb = panels.as_ptr().add(q * dim * NB);
            let n0 = _mm256_loadu_ps(nb.as_ptr().add(q * NB));
            let n1 = _mm256_loadu_ps(nb.as_ptr().add(q * NB + 8));
            let mut acc = [[n0, n1]; MR];
            for k in 0..dim {
                let b0 = _mm256_loadu_ps(pb.add(k * NB));
                let b1 = _mm256_loadu_ps(pb.add(k * NB + 8));
                for r in 0..MR {
                    let x = _mm256_broadcast_ss(&*arows[r].as_ptr().add(k));
                    acc[r][0] = _mm256_fmadd_ps(x, b0, acc[r][0]);
                    acc[r][1] = _mm256_fmadd_ps(x, b1, acc[r][1]);
                }
            }
            for r in 0..MR {
                let nav = _mm256_set1_ps(na[r]);
                let o = out[row0 + r].as_mut_ptr().add(col0 + q * NB);
                _mm256_storeu_ps(o, _mm256_add_ps(acc[r][0], nav));
                _mm256_storeu_ps(o.add(8), _mm256_add_ps(acc[r][1], nav));
            }
        }
    }
}

/// Vectorised [`reduce_lanes`]: three times take the smallest lane head
/// (lowest lane on ties) and move that lane's second up into its head.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn reduce_avx2(l: &RowLanes, low_mask: u32) -> RowTop {
    use std::arch::x86_64::*;
    let mut v = [f32::INFINITY; 3];
    let mut idx = [None; 2];
    // SAFETY: every pointer is to a 16-element array, read at 0..8 and 8..16.
    unsafe {
        let ld = |p: *const f32| [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))];
        let (mut v1, v2) = (ld(l.v1.as_ptr()), ld(l.v2.as_ptr()));
        let iota = [
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            _mm256_setr_epi32(8, 9, 10, 11, 12, 13, 14, 15),
        ];
        for rank in 0..3 {
            let m = _mm256_min_ps(v1[0], v1[1]);
            let m = _mm256_min_ps(m, _mm256_permute2f128_ps::<1>(m, m));
            let m = _mm256_min_ps(m, _mm256_shuffle_ps::<0b01_00_11_10>(m, m));
            let m = _mm256_min_ps(m, _mm256_shuffle_ps::<0b10_11_00_01>(m, m));
            let g = _mm256_cvtss_f32(m);
            let bits = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(v1[0], m)) as u32
                | ((_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(v1[1], m)) as u32) << 8);
            v[rank] = g;
            if bits == 0 {
                break;
            }
            let c = bits.trailing_zeros() as usize;
            if rank < 2 {
                idx[rank] = key_column(g, c, low_mask);
            }
            let cv = _mm256_set1_epi32(c as i32);
            for h in 0..2 {
                let sel = _mm256_castsi256_ps(_mm256_cmpeq_epi32(iota[h], cv));
                v1[h] = _mm256_blendv_ps(v1[h], v2[h], sel);
            }
        }
    }
    RowTop {
        value_sq: v,
        index: idx,
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn row_update_avx2(l: &mut RowLanes, d: &[f32; NB], panel: u32, low_mask: u32) {
    use std::arch::x86_64::*;
    let keep = _mm256_set1_epi32(!low_mask as i32);
    let pv = _mm256_set1_epi32(panel as i32);
    for h in 0..2 {
        let o = 8 * h;
        // SAFETY: every pointer is to a 16-element array, read or written at
        // elements o..o + 8 with o ∈ {0, 8}.
        unsafe {
            let x = _mm256_castsi256_ps(_mm256_or_si256(
                _mm256_and_si256(_mm256_loadu_si256(d.as_ptr().add(o).cast()), keep),
                pv,
            ));
            let v1 = _mm256_loadu_ps(l.v1.as_ptr().add(o));
            let v2 = _mm256_loadu_ps(l.v2.as_ptr().add(o));
            // A min/max network (the loser of the first level moves down);
            // the operand order keeps a NaN key (+∞ padding with panel bits)
            // out.
            let t = _mm256_max_ps(v1, x);
            _mm256_storeu_ps(l.v1.as_mut_ptr().add(o), _mm256_min_ps(x, v1));
            _mm256_storeu_ps(l.v2.as_mut_ptr().add(o), _mm256_min_ps(t, v2));
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn col_update_avx2(l: &mut ColLanes, d: &[f32; NB], i: u32) {
    use std::arch::x86_64::*;
    let iv = _mm256_castsi256_ps(_mm256_set1_epi32(i as i32));
    for h in 0..2 {
        let o = 8 * h;
        // SAFETY: as in `row_update_avx2`.
        unsafe {
            let x = _mm256_loadu_ps(d.as_ptr().add(o));
            let v1 = _mm256_loadu_ps(l.v1.as_ptr().add(o));
            let v2 = _mm256_loadu_ps(l.v2.as_ptr().add(o));
            let i1 = _mm256_loadu_ps(l.i1.as_ptr().add(o).cast());
            let m1 = _mm256_cmp_ps::<_CMP_LT_OQ>(x, v1);
            let n2 = _mm256_min_ps(_mm256_max_ps(v1, x), v2);
            _mm256_storeu_ps(l.v2.as_mut_ptr().add(o), n2);
            _mm256_storeu_ps(l.v1.as_mut_ptr().add(o), _mm256_min_ps(x, v1));
            _mm256_storeu_ps(
                l.i1.as_mut_ptr().add(o).cast(),
                _mm256_blendv_ps(i1, iv, m1),
            );
        }
    }
}

/// AVX-512F; only instantiated inside `pass_avx512`.
#[cfg(target_arch = "x86_64")]
struct Avx512;

#[cfg(target_arch = "x86_64")]
impl Isa for Avx512 {
    #[inline(always)]
    fn dots<const MR: usize, const NP: usize>(
        arows: &[&[f32]; MR],
        na: &[f32; MR],
        panels: &[f32],
        nb: &[f32],
        out: &mut TileBuf,
        row0: usize,
        col0: usize,
    ) {
        // SAFETY: `Avx512` is used only by `pass_avx512`, which runs only
        // after AVX-512F was detected.
        unsafe { dots_avx512::<MR, NP>(arows, na, panels, nb, out, row0, col0) }
    }

    #[inline(always)]
    fn row_update(l: &mut RowLanes, d: &[f32; NB], panel: u32, low_mask: u32) {
        // SAFETY: `Avx512` is used only by `pass_avx512`, which runs only
        // after AVX-512F was detected.
        unsafe { row_update_avx512(l, d, panel, low_mask) }
    }

    #[inline(always)]
    fn col_update(l: &mut ColLanes, d: &[f32; NB], i: u32) {
        // SAFETY: as in `row_update`.
        unsafe { col_update_avx512(l, d, i) }
    }

    #[inline(always)]
    fn tile_update(tile: TileUpdate, lanes: &mut [RowLanes; TR], cols: &mut ColTops) {
        // SAFETY: as in `row_update`.
        unsafe { tile_update_avx512(tile, lanes, cols) }
    }

    #[inline(always)]
    fn reduce(l: &RowLanes, low_mask: u32) -> RowTop {
        // SAFETY: as in `row_update`.
        unsafe { reduce_avx512(l, low_mask) }
    }

    #[inline(always)]
    fn reduce_rows(lanes: &[RowLanes], low_mask: u32, out: &mut [RowTop]) {
        // SAFETY: as in `row_update`.
        unsafe { reduce_rows_avx512(lanes, low_mask, out) }
    }
}

/// [`Isa::tile_update`] in one sweep over the tile: the column tops of its
/// `np ≤ TP` panels stay in registers (up to 24 of 32) while each row's
/// lanes pass through, so every distance is loaded once and no state goes
/// back to memory inside the tile. Same updates in the same order as
/// [`row_update_avx512`] and [`col_update_avx512`]. One compiled copy per
/// panel count ([`sweep_avx512`]), so partial tiles (the last of a row of
/// tiles when `b`'s panels are not a multiple of `TP`) sweep too.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn tile_update_avx512(tile: TileUpdate, lanes: &mut [RowLanes; TR], cols: &mut ColTops) {
    match tile.np {
        1 => sweep_avx512::<1>(tile, lanes, cols),
        2 => sweep_avx512::<2>(tile, lanes, cols),
        3 => sweep_avx512::<3>(tile, lanes, cols),
        4 => sweep_avx512::<4>(tile, lanes, cols),
        5 => sweep_avx512::<5>(tile, lanes, cols),
        6 => sweep_avx512::<6>(tile, lanes, cols),
        7 => sweep_avx512::<7>(tile, lanes, cols),
        TP => sweep_avx512::<TP>(tile, lanes, cols),
        _ => unreachable!("tiles have 1 to TP panels"),
    }
}

/// [`tile_update_avx512`] for tiles of `NP` panels (`tile.np == NP`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn sweep_avx512<const NP: usize>(tile: TileUpdate, lanes: &mut [RowLanes; TR], cols: &mut ColTops) {
    use std::arch::x86_64::*;
    let TileUpdate {
        buf,
        r0,
        live,
        p0,
        np,
        low_mask,
        row_terms,
    } = tile;
    assert!(np == NP && NP <= TP, "tile of NP panels");
    let span = p0 * NB..(p0 + NP) * NB;
    let row_terms = row_terms.map(|t| &t[..live]);
    let first: &mut [f32] = &mut cols.first_sq[span.clone()];
    let second: &mut [f32] = &mut cols.second_sq[span.clone()];
    let index: &mut [u32] = &mut cols.index[span];
    let keep = _mm512_set1_epi32(!low_mask as i32);
    // SAFETY: `first`, `second` and `index` hold NP · NB values (the spans
    // above; out of range panics), every row of `buf` TC ≥ NP · NB, read
    // and written at q · NB .. (q + 1) · NB, q < NP; the lane arrays hold
    // NB values each.
    unsafe {
        let mut c1: [__m512; NP] =
            std::array::from_fn(|q| _mm512_loadu_ps(first.as_ptr().add(q * NB)));
        let mut c2: [__m512; NP] =
            std::array::from_fn(|q| _mm512_loadu_ps(second.as_ptr().add(q * NB)));
        let mut ci: [__m512i; NP] =
            std::array::from_fn(|q| _mm512_loadu_si512(index.as_ptr().add(q * NB).cast()));
        for (r, (lane, row)) in lanes.iter_mut().zip(buf).enumerate().take(live) {
            let mut v1 = _mm512_loadu_ps(lane.v1.as_ptr());
            let mut v2 = _mm512_loadu_ps(lane.v2.as_ptr());
            let iv = _mm512_set1_epi32((r0 + r) as i32);
            let term = row_terms.map(|t| _mm512_set1_ps(t[r]));
            for q in 0..NP {
                let x = _mm512_loadu_ps(row.as_ptr().add(q * NB));
                let k = _mm512_castsi512_ps(_mm512_ternarylogic_epi32::<0xEA>(
                    _mm512_castps_si512(x),
                    keep,
                    _mm512_set1_epi32((p0 + q) as i32),
                ));
                let t = _mm512_max_ps(v1, k);
                v1 = _mm512_min_ps(k, v1);
                v2 = _mm512_min_ps(t, v2);
                let x = term.map_or(x, |t| _mm512_add_ps(x, t));
                let m1 = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, c1[q]);
                c2[q] = _mm512_min_ps(_mm512_max_ps(c1[q], x), c2[q]);
                c1[q] = _mm512_min_ps(x, c1[q]);
                ci[q] = _mm512_mask_mov_epi32(ci[q], m1, iv);
            }
            _mm512_storeu_ps(lane.v1.as_mut_ptr(), v1);
            _mm512_storeu_ps(lane.v2.as_mut_ptr(), v2);
        }
        for q in 0..NP {
            _mm512_storeu_ps(first.as_mut_ptr().add(q * NB), c1[q]);
            _mm512_storeu_ps(second.as_mut_ptr().add(q * NB), c2[q]);
            _mm512_storeu_si512(index.as_mut_ptr().add(q * NB).cast(), ci[q]);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn dots_avx512<const MR: usize, const NP: usize>(
    arows: &[&[f32]; MR],
    na: &[f32; MR],
    panels: &[f32],
    nb: &[f32],
    out: &mut TileBuf,
    row0: usize,
    col0: usize,
) {
    use std::arch::x86_64::*;
    let dim = check_dots_shapes::<MR, NP>(arows, panels, nb, row0, col0);
    // SAFETY: shapes checked above: `nb` has NB values per panel, each panel
    // `dim · NB`, each row of `a` `dim`, and the output tile has room for
    // MR rows × NP·NB columns at (row0, col0).
    unsafe {
        let pb = panels.as_ptr();
        let init: [__m512; NP] = std::array::from_fn(|q| _mm512_loadu_ps(nb.as_ptr().add(q * NB)));
        let mut acc = [init; MR];
        for k in 0..dim {
            let bv: [__m512; NP] =
                std::array::from_fn(|q| _mm512_loadu_ps(pb.add((q * dim + k) * NB)));
            for r in 0..MR {
                let x = _mm512_set1_ps(*arows[r].as_ptr().add(k));
                for q in 0..NP {
                    acc[r][q] = _mm512_fmadd_ps(x, bv[q], acc[r][q]);
                }
            }
        }
        for r in 0..MR {
            let nav = _mm512_set1_ps(na[r]);
            let o = out[row0 + r].as_mut_ptr().add(col0);
            for q in 0..NP {
                _mm512_storeu_ps(o.add(q * NB), _mm512_add_ps(acc[r][q], nav));
            }
        }
    }
}

/// Vectorised [`reduce_lanes`]: three times take the smallest lane head
/// (lowest lane on ties) and move that lane's second up into its head.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn reduce_avx512(l: &RowLanes, low_mask: u32) -> RowTop {
    let [top] = reduce_lockstep_avx512([l], low_mask);
    top
}

/// [`reduce_avx512`] of every row, eight at a time: their minima are
/// independent chains the core overlaps (one row's three minima depend on
/// each other; four at a time measured 5 % slower on the 500 × 500 pass,
/// one at a time 10 %).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn reduce_rows_avx512(lanes: &[RowLanes], low_mask: u32, out: &mut [RowTop]) {
    assert_eq!(lanes.len(), out.len(), "one top per row");
    let (groups, rest) = lanes.as_chunks::<8>();
    let (out_groups, out_rest) = out.as_chunks_mut::<8>();
    for (l, o) in groups.iter().zip(out_groups) {
        *o = reduce_lockstep_avx512(std::array::from_fn(|k| &l[k]), low_mask);
    }
    for (l, o) in rest.iter().zip(out_rest) {
        *o = reduce_avx512(l, low_mask);
    }
}

/// [`reduce_avx512`] of `N` rows in lockstep: each rank's `N` minima are
/// taken before any row's next step.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn reduce_lockstep_avx512<const N: usize>(rows: [&RowLanes; N], low_mask: u32) -> [RowTop; N] {
    use std::arch::x86_64::*;
    let mut tops = [EMPTY_ROW; N];
    let mut done = [false; N];
    // SAFETY: every pointer is to a whole 16-element array.
    unsafe {
        let mut v1: [__m512; N] = std::array::from_fn(|k| _mm512_loadu_ps(rows[k].v1.as_ptr()));
        let v2: [__m512; N] = std::array::from_fn(|k| _mm512_loadu_ps(rows[k].v2.as_ptr()));
        for rank in 0..3 {
            let g: [f32; N] = std::array::from_fn(|k| _mm512_reduce_min_ps(v1[k]));
            for k in 0..N {
                if done[k] {
                    continue;
                }
                let bits = u32::from(_mm512_cmpeq_ps_mask(v1[k], _mm512_set1_ps(g[k])));
                tops[k].value_sq[rank] = g[k];
                if bits == 0 {
                    done[k] = true;
                    continue;
                }
                let c = bits.trailing_zeros() as usize;
                if rank < 2 {
                    tops[k].index[rank] = key_column(g[k], c, low_mask);
                }
                let sel = (1u32 << c) as __mmask16;
                v1[k] = _mm512_mask_blend_ps(sel, v1[k], v2[k]);
            }
        }
    }
    tops
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn row_update_avx512(l: &mut RowLanes, d: &[f32; NB], panel: u32, low_mask: u32) {
    use std::arch::x86_64::*;
    let keep = _mm512_set1_epi32(!low_mask as i32);
    let pv = _mm512_set1_epi32(panel as i32);
    // SAFETY: every pointer is to a whole 16-element array.
    unsafe {
        // (d & keep) | panel in one instruction.
        let x = _mm512_castsi512_ps(_mm512_ternarylogic_epi32::<0xEA>(
            _mm512_loadu_si512(d.as_ptr().cast()),
            keep,
            pv,
        ));
        let v1 = _mm512_loadu_ps(l.v1.as_ptr());
        let v2 = _mm512_loadu_ps(l.v2.as_ptr());
        // As in `row_update_avx2`.
        let t = _mm512_max_ps(v1, x);
        _mm512_storeu_ps(l.v1.as_mut_ptr(), _mm512_min_ps(x, v1));
        _mm512_storeu_ps(l.v2.as_mut_ptr(), _mm512_min_ps(t, v2));
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn col_update_avx512(l: &mut ColLanes, d: &[f32; NB], i: u32) {
    use std::arch::x86_64::*;
    // SAFETY: every pointer is to a whole 16-element array.
    unsafe {
        let x = _mm512_loadu_ps(d.as_ptr());
        let v1 = _mm512_loadu_ps(l.v1.as_ptr());
        let v2 = _mm512_loadu_ps(l.v2.as_ptr());
        let i1 = _mm512_loadu_si512(l.i1.as_ptr().cast());
        let m1 = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, v1);
        _mm512_storeu_ps(l.v2.as_mut_ptr(), _mm512_min_ps(_mm512_max_ps(v1, x), v2));
        _mm512_storeu_ps(l.v1.as_mut_ptr(), _mm512_min_ps(x, v1));
        let iv = _mm512_set1_epi32(i as i32);
        _mm512_storeu_si512(
            l.i1.as_mut_ptr().cast(),
            _mm512_mask_blend_epi32(m1, i1, iv),
        );
    }
}

/// A source of tiles of approximate squared distances for [`pass_core`]:
/// the f32 kernel ([`F32Tiles`]) or the quantised ones (`quantised::QuantTiles`).
trait Tiles {
    /// Rows of `a`.
    fn rows(&self) -> usize;
    /// Panels of `b`.
    fn panels(&self) -> usize;
    /// Writes the distances of rows `r0 .. r0 + live` to the columns of
    /// panels `p0 .. p0 + np` into `buf[r][q · NB + c]` (`r < live`,
    /// `q < np`; padding columns get `+∞`, other entries are not read).
    fn fill(&mut self, r0: usize, live: usize, p0: usize, np: usize, buf: &mut TileBuf);
    /// Where the distances `fill` writes lack a term of each row (constant
    /// along the row, so the row's order does not need it): those of rows
    /// `r0 .. r0 + live`, which [`pass_core`] adds in f32 to the values the
    /// columns' tops compare and to each row's top values. `None`: the
    /// distances are whole.
    #[inline(always)]
    fn row_terms(&self, r0: usize, live: usize) -> Option<&[f32]> {
        let _ = (r0, live);
        None
    }
}

/// The f32 kernel's tiles. `D` is the dimension when known at compile time
/// (0: use `dim`), `MR × NP` the micro-tile (rows of `a` × panels of `b`),
/// `I` the instruction set.
struct F32Tiles<'a, const D: usize, const MR: usize, const NP: usize, I> {
    a: &'a [f32],
    na: &'a [f32],
    dim: usize,
    b: &'a PackedB,
    /// The last, partial tile of rows, zero-padded to `TR` rows.
    tail: Vec<f32>,
    isa: std::marker::PhantomData<I>,
}

impl<const D: usize, const MR: usize, const NP: usize, I: Isa> Tiles
    for F32Tiles<'_, D, MR, NP, I>
{
    #[inline(always)]
    fn rows(&self) -> usize {
        self.na.len()
    }

    #[inline(always)]
    fn panels(&self) -> usize {
        self.b.panels
    }

    #[inline(always)]
    fn fill(&mut self, r0: usize, live: usize, p0: usize, np: usize, buf: &mut TileBuf) {
        debug_assert!(TR.is_multiple_of(MR));
        let dim = if D == 0 { self.dim } else { D };
        let (a, b) = (self.a, self.b);
        let tile: &[f32] = if live == TR {
            &a[r0 * dim..(r0 + TR) * dim]
        } else {
            // Copied again for every group of panels: only the last tile of
            // rows, so not worth keeping track of.
            self.tail[..live * dim].copy_from_slice(&a[r0 * dim..(r0 + live) * dim]);
            self.tail[live * dim..].fill(0.0);
            &self.tail
        };
        // Padding rows get |a|² = +∞: their distances are +∞.
        let na: [f32; TR] = std::array::from_fn(|r| {
            if r < live {
                self.na[r0 + r]
            } else {
                f32::INFINITY
            }
        });
        // Micro-tiles wholly past the live rows are skipped (their buffer
        // rows are never read).
        for m0 in (0..live).step_by(MR) {
            let arows: [&[f32]; MR] =
                std::array::from_fn(|r| &tile[(m0 + r) * dim..(m0 + r + 1) * dim]);
            let nar: [f32; MR] = std::array::from_fn(|r| na[m0 + r]);
            let mut q = 0;
            while q < np {
                let p = p0 + q;
                let step = if q + NP <= np { NP } else { 1 };
                let panels = &b.data[p * dim * NB..(p + step) * dim * NB];
                let nb = &b.norms_sq[p * NB..(p + step) * NB];
                if step == NP {
                    I::dots::<MR, NP>(&arows, &nar, panels, nb, buf, m0, q * NB);
                } else {
                    I::dots::<MR, 1>(&arows, &nar, panels, nb, buf, m0, q * NB);
                }
                q += step;
            }
        }
    }
}

/// The f32 kernel: [`pass_core`] on [`F32Tiles`].
#[inline(always)]
fn pass<const D: usize, const MR: usize, const NP: usize, I: Isa>(
    a: &[f32],
    na: &[f32],
    dim: usize,
    b: &PackedB,
    rows: &mut [RowTop],
    cols: &mut ColTops,
) {
    let mut tiles = F32Tiles::<D, MR, NP, I> {
        a,
        na,
        dim,
        b,
        tail: vec![0.0f32; TR * dim],
        isa: std::marker::PhantomData,
    };
    pass_core::<_, I>(&mut tiles, rows, cols);
}

/// The shared loop of every kernel: for each tile of `TR` rows × `TP`
/// panels, the distances go to a small buffer first; then one pass over the
/// buffer updates the rows' lanes and one the columns' (row and column state
/// stay in registers across the tile). `rows` (one per row of `a`) and
/// `cols` are overwritten.
#[inline(always)]
fn pass_core<T: Tiles, I: Isa>(tiles: &mut T, rows: &mut [RowTop], cols: &mut ColTops) {
    let (rows_a, panels) = (tiles.rows(), tiles.panels());
    let low_mask = key_mask(panels).expect("checked by the caller: at most 2^20 panels");
    cols.first_sq.fill(f32::INFINITY);
    cols.second_sq.fill(f32::INFINITY);
    cols.index.fill(u32::MAX);
    let mut buf: TileBuf = [[f32::INFINITY; TC]; TR];
    for r0 in (0..rows_a).step_by(TR) {
        let live = TR.min(rows_a - r0);
        let mut lanes = [EMPTY_LANES; TR];
        for p0 in (0..panels).step_by(TP) {
            let np = TP.min(panels - p0);
            tiles.fill(r0, live, p0, np, &mut buf);
            let tile = TileUpdate {
                buf: &buf,
                r0,
                live,
                p0,
                np,
                low_mask,
                row_terms: tiles.row_terms(r0, live),
            };
            I::tile_update(tile, &mut lanes, cols);
        }
        let tops = &mut rows[r0..r0 + live];
        I::reduce_rows(&lanes[..live], low_mask, tops);
        if let Some(t) = tiles.row_terms(r0, live) {
            for (top, &t) in tops.iter_mut().zip(t) {
                top.value_sq = top.value_sq.map(|v| v + t);
            }
        }
    }
}

/// Merges the lanes of a row into its top two and the bound on its third
/// (plain loops over the arrays: this runs once per row of `a`): three times
/// take the smallest lane head (lowest lane on ties) and move that lane's
/// second up into its head, so a lane popped twice offers its second again,
/// as the floor of the values it dropped. Keys in one lane are distinct
/// (their panel bits differ), and the first two ranks carry the column their
/// key encodes.
fn reduce_lanes(l: &RowLanes, low_mask: u32) -> RowTop {
    let mut v = [f32::INFINITY; 3];
    let mut idx = [None; 2];
    let mut head = l.v1;
    for rank in 0..3 {
        let mut c = 0;
        for lane in 1..NB {
            if head[lane] < head[c] {
                c = lane;
            }
        }
        v[rank] = head[c];
        if rank < 2 {
            idx[rank] = key_column(head[c], c, low_mask);
        }
        head[c] = l.v2[c];
    }
    RowTop {
        value_sq: v,
        index: idx,
    }
}

/// The signature of every kernel copy.
pub(crate) type Pass = fn(&[f32], &[f32], usize, &PackedB, &mut [RowTop], &mut ColTops);

/// Every whole approximate pass this CPU can run, by name, for tests: the
/// f32 kernel copies and the int8 and int16 passes (which fall back to the
/// f32 kernel on inputs out of their range).
#[cfg(test)]
pub(crate) fn approximations() -> Vec<(&'static str, Approximate)> {
    let mut out: Vec<(&'static str, Approximate)> = vec![("portable", |a, b, d| {
        approximate_f32(a, b, d, pass_portable)
    })];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            out.push(("avx2", |a, b, d| {
                approximate_f32(a, b, d, |a, n, d, b, r, c| {
                    // SAFETY: detected just above (the closure only runs here).
                    unsafe { pass_avx2(a, n, d, b, r, c) }
                })
            }));
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            out.push(("avx512", |a, b, d| {
                approximate_f32(a, b, d, |a, n, d, b, r, c| {
                    // SAFETY: detected just above.
                    unsafe { pass_avx512(a, n, d, b, r, c) }
                })
            }));
        }
        if quantised::Engine::Vnni.usable() {
            out.push(("vnni", |a, b, d| {
                quantised::approximate_with(a, b, d, quantised::Codes::I8, quantised::Engine::Vnni)
                    .unwrap_or_else(|| approximate_f32(a, b, d, approx_pass))
            }));
            out.push(("vnni-int16", |a, b, d| {
                quantised::approximate_with(a, b, d, quantised::Codes::I16, quantised::Engine::Vnni)
                    .unwrap_or_else(|| approximate_f32(a, b, d, approx_pass))
            }));
        }
        if quantised::Engine::AvxVnni.usable() {
            out.push(("avx-vnni", |a, b, d| {
                quantised::approximate_with(
                    a,
                    b,
                    d,
                    quantised::Codes::I8,
                    quantised::Engine::AvxVnni,
                )
                .unwrap_or_else(|| approximate_f32(a, b, d, approx_pass))
            }));
            out.push(("avx-vnni-int16", |a, b, d| {
                quantised::approximate_with(
                    a,
                    b,
                    d,
                    quantised::Codes::I16,
                    quantised::Engine::AvxVnni,
                )
                .unwrap_or_else(|| approximate_f32(a, b, d, approx_pass))
            }));
        }
        if quantised::Engine::Amx.usable() {
            out.push(("amx", |a, b, d| {
                quantised::approximate_with(a, b, d, quantised::Codes::I8, quantised::Engine::Amx)
                    .unwrap_or_else(|| approximate_f32(a, b, d, approx_pass))
            }));
        }
        if quantised::split_bf16::usable() {
            out.push(("amx-bf16", |a, b, d| {
                Some(())
                    .filter(|_| d <= quantised::split_bf16::MAX_DIM)
                    .and_then(|_| quantised::split_bf16::approximate_rows(a, b, d))
                    .unwrap_or_else(|| approximate_f32(a, b, d, approx_pass))
            }));
        }
    }
    out
}

/// Uniform in [-1, 1).
#[cfg(test)]
fn stress_uniform(rng: &mut rand_pcg::Pcg64) -> f32 {
    use rand::Rng;
    (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
}

/// A named test case: (name, dim, a, b), row-major sets.
#[cfg(test)]
pub(crate) type StressCase = (&'static str, usize, Vec<f32>, Vec<f32>);

/// Sets that stress the quantisation (see `vnni`), for tests of the
/// kernels and of the matcher.
#[cfg(test)]
pub(crate) fn quantisation_stress() -> Vec<StressCase> {
    use rand::SeedableRng;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(4);
    let mut rows = |n: usize, dim: usize, scale: f32| -> Vec<f32> {
        (0..n * dim)
            .map(|_| scale * stress_uniform(&mut rng))
            .collect()
    };
    let mut cases = Vec::new();
    // Every component at ±max (codes ±127 exactly), and the same rows
    // with one component moved by a fraction of a step.
    let signs: Vec<f32> = rows(40, 32, 1.0)
        .iter()
        .map(|&x| if x < 0.0 { -0.25 } else { 0.25 })
        .collect();
    let mut nudged = signs.clone();
    for (i, x) in nudged.iter_mut().enumerate().step_by(37) {
        *x *= 1.0 - 1e-3 * (i % 5) as f32;
    }
    cases.push(("at max", 32, signs, nudged));
    // Many near ties: b is 30 copies of a few rows of a, each moved by
    // much less than the quantisation error.
    let a = rows(20, 32, 1.0);
    let noise = rows(90, 32, 1e-4);
    let b: Vec<f32> = (0..90)
        .flat_map(|j| (0..32).map(move |k| (j, k)))
        .map(|(j, k)| a[(j % 3) * 32 + k] + noise[j * 32 + k])
        .collect();
    cases.push(("near ties", 32, a, b));
    // Zero rows among others, odd dimension.
    let mut a = rows(30, 7, 1.0);
    let mut b = rows(25, 7, 1.0);
    a[7..14].fill(0.0);
    b[..7].fill(0.0);
    b[14..21].fill(0.0);
    cases.push(("zeros", 7, a, b));
    // Rows of very different norms (1e-3 to 1e3), not unit-normalised.
    let mut a = rows(50, 64, 1.0);
    let mut b = rows(60, 64, 1.0);
    for (r, row) in a
        .chunks_exact_mut(64)
        .chain(b.chunks_exact_mut(64))
        .enumerate()
    {
        let s = 10f32.powi((r % 7) as i32 - 3);
        row.iter_mut().for_each(|x| *x *= s);
    }
    cases.push(("mixed norms", 64, a, b));
    // Large magnitudes (squared norms about 1e26, still in range).
    cases.push(("large", 128, rows(20, 128, 1e12), rows(33, 128, 1e12)));
    // Tiny and subnormal values.
    cases.push(("tiny", 32, rows(20, 32, 1e-30), rows(20, 32, 1e-30)));
    cases.push(("subnormal", 5, rows(20, 5, 1e-39), rows(21, 5, 1e-39)));
    // One large component per row, the others small: most quantise to 0.
    let mut a = rows(40, 32, 1e-3);
    let mut b = rows(40, 32, 1e-3);
    for (r, row) in a
        .chunks_exact_mut(32)
        .chain(b.chunks_exact_mut(32))
        .enumerate()
    {
        row[r % 32] = 1.0;
    }
    cases.push(("one spike", 32, a, b));
    cases
}

/// Every kernel copy this CPU can run, by name, for tests.
#[cfg(test)]
pub(crate) fn kernels() -> Vec<(&'static str, Pass)> {
    let mut out: Vec<(&'static str, Pass)> = vec![("portable", pass_portable)];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            out.push(("avx2", |a, n, d, b, r, c| {
                // SAFETY: detected just above (the closure only runs here).
                unsafe { pass_avx2(a, n, d, b, r, c) }
            }));
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            out.push(("avx512", |a, n, d, b, r, c| {
                // SAFETY: detected just above.
                unsafe { pass_avx512(a, n, d, b, r, c) }
            }));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exact_distance_sq;

    /// Sorted exact squared distances of row `x` to every row of `set`.
    fn sorted_exact(x: &[f32], set: &[f32], dim: usize) -> Vec<f64> {
        let mut d: Vec<f64> = set
            .chunks_exact(dim)
            .map(|y| exact_distance_sq(x, y))
            .collect();
        d.sort_by(f64::total_cmp);
        d
    }

    #[test]
    fn every_kernel_stays_within_the_error_bound() {
        // Deterministic pseudo-random values from a small LCG, in [-1, 1).
        let mut state = 12345u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        for (dim, ra, rb) in [
            (32, 37, 45),
            (64, 9, 17),
            (128, 8, 16),
            (5, 3, 20),
            (32, 1, 3),
            // Several tiles of columns (with a partial one) and rows; 5 key bits.
            (32, 35, 300),
            (32, 17, 129),
        ] {
            let a: Vec<f32> = (0..ra * dim).map(|_| next()).collect();
            let b: Vec<f32> = (0..rb * dim).map(|_| next()).collect();
            let packed = PackedB::new(&b, rb, dim);
            let max_a = a
                .chunks_exact(dim)
                .map(|r| r.iter().map(|x| x * x).sum::<f32>())
                .fold(0.0f32, f32::max);
            let eps = error_bound_sq(dim, f64::from(max_a), f64::from(packed.max_norm_sq()));
            // Row values are keys: the panel number in the low bits.
            let low_mask = key_mask(packed.panels).expect("few panels");
            let row_eps = eps + key_error_sq(low_mask, max_a, packed.max_norm_sq(), eps);
            for (name, kernel) in kernels() {
                let mut rows = vec![
                    RowTop {
                        value_sq: [0.0; 3],
                        index: [None; 2]
                    };
                    ra
                ];
                let mut cols = ColTops::new(rb);
                let na: Vec<f32> = a.chunks_exact(dim).map(norm_sq).collect();
                kernel(&a, &na, dim, &packed, &mut rows, &mut cols);
                for (i, top) in rows.iter().enumerate() {
                    let x = &a[i * dim..(i + 1) * dim];
                    let exact = sorted_exact(x, &b, dim);
                    for k in 0..3 {
                        let want = exact.get(k).copied().unwrap_or(f64::INFINITY);
                        let got = f64::from(top.value_sq[k]);
                        // Ranks 0 and 1 are the order statistics, rank 2
                        // a lower bound on the third.
                        let close = (got - want).abs() <= row_eps || got == want;
                        assert!(
                            close || (k == 2 && got <= want + row_eps),
                            "{name} dim {dim} row {i} rank {k}: {got} vs {want}"
                        );
                    }
                    for (k, idx) in top.index.iter().enumerate() {
                        let j = idx.expect("at least two columns") as usize;
                        let d = exact_distance_sq(x, &b[j * dim..(j + 1) * dim]);
                        assert!(
                            (d - exact[k]).abs() <= 2.0 * row_eps,
                            "{name}: index of rank {k}"
                        );
                    }
                }
                for j in 0..rb {
                    let y = &b[j * dim..(j + 1) * dim];
                    let exact = sorted_exact(y, &a, dim);
                    let got = f64::from(cols.first_sq[j]);
                    assert!((got - exact[0]).abs() <= eps, "{name} column {j}");
                    let i = cols.index[j] as usize;
                    let d = exact_distance_sq(&a[i * dim..(i + 1) * dim], y);
                    assert!((d - exact[0]).abs() <= 2.0 * eps, "{name} column {j} index");
                    let want2 = exact.get(1).copied().unwrap_or(f64::INFINITY);
                    let got2 = f64::from(cols.second_sq[j]);
                    assert!(
                        (got2 - want2).abs() <= eps || got2 == want2,
                        "{name} column {j} 2nd"
                    );
                }
            }
        }
    }

    #[test]
    fn keys_carry_the_panel_and_stay_close_to_the_value() {
        // Panels 0..=31 need 5 bits; 33 panels need 6; one panel none.
        assert_eq!(key_mask(1), Some(0));
        assert_eq!(key_mask(2), Some(1));
        assert_eq!(key_mask(32), Some(31));
        assert_eq!(key_mask(33), Some(63));
        assert_eq!(key_mask((1 << 20) + 1), None);
        let mask = 31;
        for (d, panel) in [(1.5f32, 7u32), (0.0, 31), (3.999, 0), (-1e-7, 5)] {
            let k = key(d, panel, mask);
            // Lane 3 of panel `panel` is column 16·panel + 3.
            assert_eq!(key_column(k, 3, mask), Some(16 * panel + 3));
            // At most 31 units in the last place away (2⁻²³ relative each).
            let ulps = f64::from(f32::EPSILON) * f64::from(d.abs()) + f64::from(f32::MIN_POSITIVE);
            assert!(
                (f64::from(k) - f64::from(d)).abs() <= 31.0 * ulps,
                "{d} {k}"
            );
        }
        assert_eq!(key_column(f32::INFINITY, 3, mask), None);
        // +∞ padding with panel bits is a NaN: never smaller than anything.
        assert!(key(f32::INFINITY, 1, mask).is_nan());
    }

    #[test]
    fn packing_for_this_cpu_equals_the_plain_transposition() {
        // `prepare` uses gathers on AVX-512; the plain loop is the reference.
        for (dim, rows) in [(32, 1), (32, 16), (32, 17), (7, 40), (64, 15)] {
            let b: Vec<f32> = (0..rows * dim).map(|v| v as f32 * 0.25 - 3.0).collect();
            let a: Vec<f32> = b.iter().map(|x| x * 0.5).collect();
            let (na, packed) = prepare(&a, &b, dim);
            let plain = PackedB::new(&b, rows, dim);
            assert_eq!(packed.data, plain.data, "dim {dim} rows {rows}");
            assert_eq!(packed.norms_sq, plain.norms_sq);
            // Row j of b sits in panel j / 16, lane j % 16, scaled by −2.
            let (j, k) = (rows - 1, dim - 1);
            let at = (j / NB) * dim * NB + k * NB + j % NB;
            assert_eq!(packed.data[at], -2.0 * b[j * dim + k]);
            let want: Vec<f32> = a.chunks_exact(dim).map(norm_sq).collect();
            assert_eq!(na, want);
        }
    }

    /// The AVX-512 merges of the lanes (one row, and eight in lockstep
    /// with the rest one by one) give the portable merge's values, bit for
    /// bit, and columns: on rows with ties across lanes and infinite lanes,
    /// for row counts around the groups of eight. (Lanes never hold NaN,
    /// the key of an infinite padding distance: the updates' minima keep
    /// the lane's value against a NaN.)
    #[test]
    #[cfg_attr(not(cpu_has = "avx512f"), ignore = "the CPU has no AVX-512F")]
    fn lane_merges_equal_the_portable_one() {
        #[cfg(target_arch = "x86_64")]
        {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
            let mut next = move || rng.next_u32();
            let low_mask = 31;
            let lanes: Vec<RowLanes> = (0..21u32)
                .map(|r| {
                    let key = |x: u32| match x % 7 {
                        0 => f32::INFINITY,
                        // Few distinct values: ties across lanes.
                        _ => f32::from_bits((((x >> 8) % 4 + 60) << 24) | (x % 32) | (r % 2)),
                    };
                    let mut l = EMPTY_LANES;
                    for c in 0..NB {
                        let (a, b) = (key(next()), key(next()));
                        // A lane's second is at least its first.
                        (l.v1[c], l.v2[c]) = if b < a { (b, a) } else { (a, b) };
                    }
                    l
                })
                .collect();
            let bits = |t: &RowTop| (t.value_sq.map(f32::to_bits), t.index);
            for n in [0, 1, 7, 8, 9, 16, 21] {
                let mut out = vec![EMPTY_ROW; n];
                // SAFETY: AVX-512F detected above.
                unsafe { reduce_rows_avx512(&lanes[..n], low_mask, &mut out) };
                for (l, top) in lanes[..n].iter().zip(&out) {
                    let plain = reduce_lanes(l, low_mask);
                    assert_eq!(bits(top), bits(&plain), "{n} rows");
                    // SAFETY: as above.
                    assert_eq!(bits(&unsafe { reduce_avx512(l, low_mask) }), bits(&plain));
                }
            }
        }
    }

    /// The fused AVX-512 tile update leaves the lanes and column tops
    /// exactly as the portable one-step-at-a-time updates do, ties included
    /// (values drawn from a few levels), for full and partial tiles.
    #[test]
    #[cfg_attr(not(cpu_has = "avx512f"), ignore = "the CPU has no AVX-512F")]
    fn fused_tile_update_equals_the_step_by_step_one() {
        #[cfg(target_arch = "x86_64")]
        {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            let mut state = 99u64;
            let mut next = move || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 60) as f32 * 0.25
            };
            // Row terms of a few magnitudes, to be added for the columns.
            let terms: Vec<f32> = (0..TR).map(|r| (r % 5) as f32 * 0.125).collect();
            let shapes = [(TR, TP, 48, 8), (5, TP, 0, 0), (TR, 3, 24, 16)];
            for ((live, np, r0, p0), row_terms) in shapes
                .into_iter()
                .flat_map(|shape| [(shape, None), (shape, Some(&terms[..shape.0]))])
            {
                let mut buf: TileBuf = [[0.0; TC]; TR];
                buf.iter_mut().flatten().for_each(|x| *x = next());
                let tile = TileUpdate {
                    buf: &buf,
                    r0,
                    live,
                    p0,
                    np,
                    low_mask: 31,
                    row_terms,
                };
                let mut lanes = [EMPTY_LANES; TR];
                lanes[1].v1 = [0.5; NB];
                let mut cols = ColTops::new((p0 + TP) * NB);
                cols.first_sq[p0 * NB] = 0.25;
                let (mut lanes2, mut cols2) = (lanes, ColTops::new((p0 + TP) * NB));
                cols2.first_sq[p0 * NB] = 0.25;
                // SAFETY: AVX-512F detected above.
                unsafe { tile_update_avx512(tile, &mut lanes, &mut cols) };
                tile_update_steps::<Portable>(tile, &mut lanes2, &mut cols2);
                for (l, m) in lanes.iter().zip(&lanes2) {
                    assert_eq!((l.v1, l.v2), (m.v1, m.v2), "rows, tile {live} {np}");
                }
                assert_eq!(cols.first_sq, cols2.first_sq);
                assert_eq!(cols.second_sq, cols2.second_sq);
                assert_eq!(cols.index, cols2.index);
            }
        }
    }

    /// The AVX-512 exact distance gives the portable one's bits, for every
    /// chunk remainder.
    #[test]
    fn exact_distance_copies_agree_bit_for_bit() {
        let f = exact_distance_sq_fn();
        let mut state = 5u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        for dim in [1, 5, 7, 8, 9, 16, 31, 32, 33, 64, 128] {
            for scale in [1.0f32, 1e-20, 1e15] {
                let a: Vec<f32> = (0..dim).map(|_| scale * next()).collect();
                let b: Vec<f32> = (0..dim).map(|_| scale * next()).collect();
                assert_eq!(
                    f(&a, &b).to_bits(),
                    exact_distance_sq(&a, &b).to_bits(),
                    "dim {dim}"
                );
            }
        }
    }

    /// The constants in the bounds are the powers of two they stand for.
    #[test]
    fn bound_constants_are_the_powers_of_two() {
        assert_eq!(error_bound_sq(0, 0.0, 0.0), 8.0 * 2f64.powi(-146));
    }

    /// Each pass this CPU has is among those the tests above run
    /// ([`approximations`]): one test per instruction set, ignored where
    /// the CPU lacks it, failing where the CPU has it but the pass is not
    /// run (so no pass the CPU supports goes untested).
    macro_rules! pass_is_tested {
        ($test:ident, $names:expr, $has:meta, $lacks:literal) => {
            #[test]
            #[cfg_attr(not($has), ignore = $lacks)]
            fn $test() {
                let tested: Vec<&str> = approximations().into_iter().map(|(n, _)| n).collect();
                for name in $names {
                    assert!(tested.contains(&name), "{name} is not tested: {tested:?}");
                }
            }
        };
    }
    pass_is_tested!(
        the_avx2_pass_is_tested,
        ["avx2"],
        all(cpu_has = "avx2", cpu_has = "fma"),
        "the CPU has no AVX2 and FMA"
    );
    pass_is_tested!(
        the_avx512_pass_is_tested,
        ["avx512"],
        cpu_has = "avx512f",
        "the CPU has no AVX-512F"
    );
    pass_is_tested!(
        the_avx512_vnni_passes_are_tested,
        ["vnni", "vnni-int16"],
        all(
            cpu_has = "avx512bw",
            cpu_has = "avx512vl",
            cpu_has = "avx512vnni"
        ),
        "the CPU has no AVX-512 VNNI"
    );
    pass_is_tested!(
        the_avx_vnni_passes_are_tested,
        ["avx-vnni", "avx-vnni-int16"],
        all(cpu_has = "avx2", cpu_has = "fma", cpu_has = "avxvnni"),
        "the CPU has no AVX-VNNI"
    );
    pass_is_tested!(
        the_amx_pass_is_tested,
        ["amx"],
        all(cpu_has = "avx512vnni", cpu_has = "amx_int8"),
        "the CPU has no AMX-INT8"
    );
    pass_is_tested!(
        the_split_bf16_pass_is_tested,
        ["amx-bf16"],
        all(cpu_has = "avx512bf16", cpu_has = "amx_bf16"),
        "the CPU has no AMX-BF16"
    );
}
