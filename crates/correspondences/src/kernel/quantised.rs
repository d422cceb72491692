//! The quantised first passes (AVX-512 VNNI, AMX or AVX-VNNI, see
//! [`Engine`]): the same tiles, lanes and
//! top-k updates as the f32 kernel ([`super::pass_core`]), but the dot
//! products are taken between quantised descriptors: 8-bit codes with
//! `vpdpbusd` (64 multiply-adds of u8 × i8 per instruction, four times the
//! f32 FMA rate), or 16-bit codes with `vpdpwssd` (32 of i16 × i16, twice
//! the f32 rate; [`Codes::I16`]). The int8 pass is described first; the
//! int16 pass differs where [`Codes`] says so.
//!
//! Quantisation, per descriptor `x` (a row of either set): `step = max|x_k| /
//! 127` and `code_k = round(x_k / step)` in [−127, 127], so the dequantised
//! `x̃ = step · code` differs from `x` by `δ = x − x̃`. Both sets are packed
//! 16 rows to a panel, `[panel][group of 4 dims][row][4 codes]`
//! ([`Panels`], built 16 rows at a time so every per-row quantity is a
//! lane): `b`'s panels are the 64-byte vectors `vpdpbusd`
//! multiplies, `a`'s rows are read four bytes at a time and broadcast. The
//! codes of `a` are stored offset by 128 as u8 (`vpdpbusd` wants one
//! unsigned side), and each column's accumulator starts at
//! `−128 · Σ_k code_b,k`, so it ends at the exact integer
//! `D = code_a · code_b` (|D| ≤ 127² · dim < 2²⁴ for dim ≤ [`MAX_DIM`], so
//! its conversion to f32 is exact too). The approximate squared distance is
//! then `|a|² + (|b|² + (D · (−2 · step_b)) · step_a)` in f32, with the f32
//! squared norms of the original rows. Micro-tiles of 8 rows × 2 panels (16
//! accumulators) as in the f32 kernel: per 16 distances, 8 `vpdpbusd` for
//! 32-d rows instead of 32 FMAs, then 4 operations to convert.
//!
//! AVX-VNNI (Intel client CPUs since Alder Lake, which have AVX2 and FMA
//! and the 256-bit VEX `vpdpbusd` / `vpdpwssd` but no AVX-512): the same
//! codes and layout, each 64-byte group vector read as two 32-byte halves
//! (rows 0–7 and 8–15 of a panel); micro-tiles of 6 rows × 1 panel = 12
//! accumulators of 8 lanes (of 16 registers, as in the AVX2 f32 kernel;
//! int16 for 32-d rows: 16 `vpdpwssd` per 8 distances where the f32 kernel
//! needs 32 FMAs), and the AVX2 f32 kernel's tile updates and reduction.
//! The packing comes from a plain-Rust copy of the AVX-512 quantiser
//! ([`Panels::new_lanes`], the same operations in the same order, so the
//! same bits), the scans' filter an 8-lane compare and a walk over its
//! mask bits. Every integer and every
//! f32 step after it is the AVX-512 pass's, so the values, tops and bounds
//! are too (tested bit for bit), and the bound analysis below is shared.
//!
//! Error bound (what makes the matcher's re-check exact): since
//! `a·b − ã·b̃ = δa·b + ã·δb`, Cauchy–Schwarz gives
//! `|a·b − ã·b̃| ≤ |δa|·|b| + |ã|·|δb|`; the squared distance errs by twice
//! that, plus the f32 rounding of the norms and of the three operations
//! after the (exact) integer dot product, which [`super::error_bound_sq`]
//! covers with the larger of `|x|²` and `|x̃|²`. `|δ|` and `|x|` are bounded
//! per descriptor from their f32 sums of squares, rounded up (and
//! `|x̃| ≤ |x| + |δ|`), so the bound of row `i` is
//! `2 (|δa_i| · max_j |b_j| + |ã_i| · max_j |δb_j|)` plus the rounding term,
//! and symmetrically per column. For unit 32-d descriptors it is about 0.02
//! (squared distances span [0, 4]): wide next to the f32 kernel's 1e-5, but
//! most decisions of the ratio test and the mutual check still have a larger
//! margin. Where one does not and the top two columns are not certain, the
//! matcher asks for the row again ([`RowScan`]) and re-checks only the
//! columns within twice the bound of the second.
//!
//! int16: codes in [−8191, 8191] for 32-d rows, two to a 32-bit lane
//! (`[panel][group of 2 dims][row][2 codes]`, the same 64-byte vectors),
//! both sides signed (no offset); the i32 sums stay exact, their
//! conversion to f32 rounds once (a term of the bound). The bound is about
//! 5e-4 on unit 32-d rows, so on SURF descriptors few decisions need a
//! re-check; columns that do are scanned again too
//! ([`RowScan::column_candidates`]: the codes are symmetric, so `b`'s row
//! can take `a`'s place).
//!
//! x86-64 only. Used only when the CPU has AVX-512F/BW/VL/VNNI or AVX2,
//! FMA and AVX-VNNI (chosen at run time, AVX-512 first), `dim ≤ MAX_DIM`
//! and every squared norm is at most 2¹⁰⁰ (so no f32 operation can
//! overflow); otherwise the f32 kernels run. Where the process can use
//! Intel AMX ([`amx`]), the same int8 integers come from tile
//! multiplications instead; row scans stay on AVX-512 VNNI. Packings can be
//! made once per set ([`Prepared`]) for matching one image against many;
//! they are the same on every engine. The split-bf16 pass ([`split_bf16`]) is
//! not quantised but shares the AMX set-up ([`amx::usable`], the tile
//! configuration) and lives here for that.

use std::borrow::Cow;

mod amx;
pub(crate) mod split_bf16;

use super::{
    Approx, Avx2, Avx512, ColTops, EMPTY_ROW, NB, RowTop, TC, TR, TileBuf, Tiles, error_bound_sq,
    key_error_sq, key_mask, pass_core,
};

/// The largest dimension for the quantised passes: keeps the int8 `|D| <
/// 2²⁴` (and int16 codes of at least ±1448).
pub(crate) const MAX_DIM: usize = 1024;

/// The largest squared norm (of a row, in f64) the quantised passes accept:
/// 2¹⁰⁰.
const MAX_NORM_SQ: f64 = 1.2676506002282294e30;

/// Absolute head room for subnormal results of the f32 steps after the dot
/// product: 2⁻¹⁴⁰.
const SUBNORMAL_RESULTS: f64 = 7.174648137343064e-43;

/// Bytes of codes per group of dimensions: one 32-bit lane of a
/// `vpdpbusd` (four int8 codes) or `vpdpwssd` (two int16 codes).
const GROUP: usize = 4;

/// The width of the quantised codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Codes {
    /// Codes in [−127, 127], four to a lane, multiplied with `vpdpbusd` (or
    /// AMX `tdpbssd`).
    I8,
    /// Codes in [−C, C] with `C = ⌊√((2³¹ − 1) / dim)⌋` (8191 for 32-d
    /// rows; capped at 32767), two to a lane, multiplied with `vpdpwssd`
    /// (signed × signed, no offset): the dot product of two code rows is
    /// at most `C² · dim < 2³¹` in magnitude, so its i32 sum is exact, but
    /// above 2²⁴ its conversion to f32 rounds (covered by the bound, see
    /// [`approximate_panels`]). Half the rate of int8, twice that of f32,
    /// and an error bound about 64 times smaller than int8's.
    I16,
}

impl Codes {
    /// Dimensions per group (per 32-bit lane).
    fn per_group(self) -> usize {
        match self {
            Codes::I8 => 4,
            Codes::I16 => 2,
        }
    }

    /// The largest code magnitude for rows of `dim` values.
    pub(crate) fn max_code(self, dim: usize) -> i32 {
        match self {
            Codes::I8 => 127,
            Codes::I16 => (f64::from(i32::MAX) / dim.max(1) as f64)
                .sqrt()
                .floor()
                .min(32767.0) as i32,
        }
    }
}

/// The unit roundoff of f32.
const UNIT: f64 = f32::EPSILON as f64 / 2.0;

/// Half the smallest subnormal step, the most an underflowing f32 operation
/// can lose (2⁻¹⁵⁰), doubled for head room.
const TINY: f64 = 1.401298464324817e-45;

/// One set of descriptors quantised row by row and packed in panels of `NB`
/// rows, `[panel][group][c][4 bytes]`: one 64-byte vector per group of four
/// (int8) or two (int16) dimensions holds the codes of the panel's 16 rows,
/// the layout `vpdpbusd` / `vpdpwssd` reads for `b` (AVX-VNNI: as two
/// halves; and, four bytes at a time, for `a`). Per-row values are padded
/// to whole panels.
#[derive(Clone)]
pub(crate) struct Panels {
    /// The codes (little-endian), zero past `dim` and past the rows; int8
    /// codes as `code + 128` (the unsigned side) when built with `unsigned`.
    data: Vec<u8>,
    /// Their width.
    codes: Codes,
    /// Per row: the accumulator start, `−128 · Σ codes` for the signed int8
    /// side (it meets the unsigned side's offset), 0 for int16.
    init: Vec<i32>,
    /// Per row: the step (`> 0`; 0 past the rows) and `−2 · step`.
    step: Vec<f32>,
    scale: Vec<f32>,
    /// Per row: the f32 squared norm of the original row (`+∞` past the
    /// rows, so padding never wins; summation order as it comes, the bounds
    /// hold for any).
    norm_sq: Vec<f32>,
    /// Per row: upper bounds on `|x|` and `|x − x̃|` (see [`Panels::new`]);
    /// `|x̃| ≤ |x| + |x − x̃|`. And their largest values (padding included,
    /// which is about 0).
    norm: Vec<f64>,
    err: Vec<f64>,
    max_norm: f64,
    max_err: f64,
    max_deq: f64,
    rows: usize,
    panels: usize,
    groups: usize,
}

impl Panels {
    /// Row `i`'s codes: four bytes at lane `i mod 16` of each of its panel's
    /// group vectors, 64 bytes apart.
    fn row_codes(&self, i: usize) -> &[u8] {
        let at = (i / NB) * self.groups * NB * GROUP + (i % NB) * GROUP;
        &self.data[at..at + (self.groups - 1) * NB * GROUP + GROUP]
    }

    /// Quantises and packs the `rows × dim` values of `data` into `codes`
    /// (`unsigned`: the offset int8 side; never for int16) with the
    /// quantiser of `engine`, which must be usable here: AVX-512 gathers
    /// ([`Panels::new_avx512`]) for the 512-bit engines, the lane loops of
    /// [`Panels::new_lanes`] compiled for AVX2 + FMA for AVX-VNNI. Both
    /// give the same bits, so the packing does not depend on the engine.
    fn new(data: &[f32], dim: usize, unsigned: bool, codes: Codes, engine: Engine) -> Self {
        assert!(
            engine.usable(),
            "quantiser of an engine that does not run here"
        );
        match engine {
            // SAFETY: the engine is usable (asserted above): AVX2 and FMA
            // were detected.
            Engine::AvxVnni => unsafe { Self::new_avx2(data, dim, unsigned, codes) },
            // SAFETY: as above: AVX-512F/BW/VL were detected.
            Engine::Vnni | Engine::Amx => unsafe { Self::new_avx512(data, dim, unsigned, codes) },
        }
    }

    /// The packing's shape for `data` with every code 0, every step 0,
    /// every squared norm `+∞` and every bound 0 (to be filled in).
    fn zeroed(data: &[f32], dim: usize, unsigned: bool, codes: Codes) -> Self {
        assert!(
            !unsigned || codes == Codes::I8,
            "only int8 has an unsigned side"
        );
        let rows = data.len() / dim;
        let panels = rows.div_ceil(NB);
        let groups = dim.div_ceil(codes.per_group());
        Self {
            data: vec![0; panels * groups * NB * GROUP],
            codes,
            init: vec![0; panels * NB],
            step: vec![0.0; panels * NB],
            scale: vec![0.0; panels * NB],
            norm_sq: vec![f32::INFINITY; panels * NB],
            norm: vec![0.0; panels * NB],
            err: vec![0.0; panels * NB],
            max_norm: 0.0,
            max_err: 0.0,
            max_deq: 0.0,
            rows,
            panels,
            groups,
        }
    }

    /// The AVX-512 quantiser, 16 rows at a time: each dimension of the 16
    /// rows is one (masked) gather, so every per-row quantity is a lane and
    /// needs no horizontal sum.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    fn new_avx512(data: &[f32], dim: usize, unsigned: bool, codes: Codes) -> Self {
        use std::arch::x86_64::*;
        let mut out = Self::zeroed(data, dim, unsigned, codes);
        let (rows, panels, groups) = (out.rows, out.panels, out.groups);
        let per_group = codes.per_group();
        let max_code = codes.max_code(dim);
        // The gathered values of one panel, `[k][c]`.
        let mut column = vec![_mm512_setzero_ps(); dim];
        let idx = _mm512_mullo_epi32(
            _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
            _mm512_set1_epi32(dim as i32),
        );
        let (lo, hi) = (_mm512_set1_epi32(-max_code), _mm512_set1_epi32(max_code));
        let bits = 32 / per_group;
        let field = _mm512_set1_epi32(((1u64 << bits) - 1) as i32);
        let flip = _mm512_set1_epi32(if unsigned { 0x8080_8080u32 as i32 } else { 0 });
        // Upper bounds on |x| and |x − x̃|, eight lanes at a time, from the
        // f32 sums of squares: a sum of `dim` squares errs by at most `γ_dim`
        // relative in any order, FMA or not (Higham §3.1; `2 (dim + 2) u`
        // covers it and the f64 steps here), plus TINY per underflowing
        // square; and each component of x − code · step is rounded once
        // (an FMA), so it errs by relative u (plus TINY if it underflows).
        let roots = |sum: __m256| {
            let s = _mm512_add_pd(_mm512_cvtps_pd(sum), _mm512_set1_pd(dim as f64 * TINY));
            let s = _mm512_mul_pd(s, _mm512_set1_pd(1.0 + 2.0 * (dim as f64 + 2.0) * UNIT));
            _mm512_mul_pd(_mm512_sqrt_pd(s), _mm512_set1_pd(1.0 + 1e-15))
        };
        let err_roots = |sum: __m256| {
            _mm512_fmadd_pd(
                roots(sum),
                _mm512_set1_pd(1.0 + 2.0 * UNIT),
                _mm512_set1_pd((dim as f64).sqrt() * TINY),
            )
        };
        let halves = |v: __m512| {
            (
                _mm512_castps512_ps256(v),
                _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(v))),
            )
        };
        let (mut max_norm, mut max_err, mut max_deq) = (
            _mm512_setzero_pd(),
            _mm512_setzero_pd(),
            _mm512_setzero_pd(),
        );
        for p in 0..panels {
            let live = NB.min(rows - p * NB);
            let mask = ((1u32 << live) - 1) as __mmask16;
            let src = &data[p * NB * dim..(p * NB + live) * dim];
            let mut max = _mm512_setzero_ps();
            for (k, v) in column.iter_mut().enumerate() {
                // SAFETY: lane c < live reads src[c·dim + k], below
                // live·dim; the other lanes are masked off and not read.
                *v = unsafe {
                    _mm512_mask_i32gather_ps::<4>(
                        _mm512_setzero_ps(),
                        mask,
                        idx,
                        src.as_ptr().add(k).cast(),
                    )
                };
                max = _mm512_max_ps(max, _mm512_abs_ps(*v));
            }
            // Any positive step is correct (the error is measured below);
            // the floor keeps 1 / step finite for zero and subnormal rows.
            let step = _mm512_max_ps(
                _mm512_mul_ps(max, _mm512_set1_ps(1.0 / max_code as f32)),
                _mm512_set1_ps(f32::MIN_POSITIVE),
            );
            let inv = _mm512_div_ps(_mm512_set1_ps(1.0), step);
            let (mut sum, mut n, mut e) = (
                _mm512_setzero_si512(),
                _mm512_setzero_ps(),
                _mm512_setzero_ps(),
            );
            for g in 0..groups {
                let mut word = _mm512_setzero_si512();
                for t in 0..per_group {
                    let Some(&v) = column.get(g * per_group + t) else {
                        break;
                    };
                    let c = _mm512_cvt_roundps_epi32::<
                        { _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC },
                    >(_mm512_mul_ps(v, inv));
                    let c = _mm512_min_epi32(_mm512_max_epi32(c, lo), hi);
                    sum = _mm512_add_epi32(sum, c);
                    n = _mm512_fmadd_ps(v, v, n);
                    // x − code · step, rounded once.
                    let err = _mm512_fnmadd_ps(_mm512_cvtepi32_ps(c), step, v);
                    e = _mm512_fmadd_ps(err, err, e);
                    // word |= (c & field) << bits · t
                    let shifted = _mm512_sllv_epi32(
                        _mm512_and_si512(c, field),
                        _mm512_set1_epi32((bits * t) as i32),
                    );
                    word = _mm512_or_si512(word, shifted);
                }
                let at = (p * groups + g) * NB * GROUP;
                // SAFETY: one 64-byte vector at `at`, inside the
                // panels · groups · 64 bytes of `data`.
                unsafe {
                    _mm512_storeu_si512(
                        out.data.as_mut_ptr().add(at).cast(),
                        _mm512_xor_si512(word, flip),
                    );
                }
            }
            let offset = if codes == Codes::I8 { -128 } else { 0 };
            let init = _mm512_mullo_epi32(sum, _mm512_set1_epi32(offset));
            let scale = _mm512_mul_ps(step, _mm512_set1_ps(-2.0));
            let norm_sq = _mm512_mask_blend_ps(mask, _mm512_set1_ps(f32::INFINITY), n);
            let step = _mm512_maskz_mov_ps(mask, step);
            let lanes = p * NB..(p + 1) * NB;
            // SAFETY: each store writes the 16 values of this panel's lanes.
            unsafe {
                _mm512_storeu_si512(out.init[lanes.clone()].as_mut_ptr().cast(), init);
                _mm512_storeu_ps(out.step[lanes.clone()].as_mut_ptr(), step);
                _mm512_storeu_ps(out.scale[lanes.clone()].as_mut_ptr(), scale);
                _mm512_storeu_ps(out.norm_sq[lanes.clone()].as_mut_ptr(), norm_sq);
            }
            let ((n_lo, n_hi), (e_lo, e_hi)) = (halves(n), halves(e));
            for (h, (n, e)) in [(n_lo, e_lo), (n_hi, e_hi)].into_iter().enumerate() {
                let (norm, err) = (roots(n), err_roots(e));
                max_norm = _mm512_max_pd(max_norm, norm);
                max_err = _mm512_max_pd(max_err, err);
                max_deq = _mm512_max_pd(max_deq, _mm512_add_pd(norm, err));
                let at = p * NB + 8 * h;
                // SAFETY: eight values at `at`, inside this panel's lanes.
                unsafe {
                    _mm512_storeu_pd(out.norm[at..at + 8].as_mut_ptr(), norm);
                    _mm512_storeu_pd(out.err[at..at + 8].as_mut_ptr(), err);
                }
            }
        }
        out.max_norm = _mm512_reduce_max_pd(max_norm);
        out.max_err = _mm512_reduce_max_pd(max_err);
        out.max_deq = _mm512_reduce_max_pd(max_deq);
        out
    }

    /// [`Panels::new_lanes`] compiled for AVX2 + FMA (the compiler turns
    /// its 16-element loops into pairs of 8-lane operations), transposing
    /// with [`transpose_avx2`].
    #[target_feature(enable = "avx2,fma")]
    fn new_avx2(data: &[f32], dim: usize, unsigned: bool, codes: Codes) -> Self {
        // The closure inherits this function's target features.
        Self::new_lanes(data, dim, unsigned, codes, |src, dim, column| {
            transpose_avx2(src, dim, column);
        })
    }

    /// The AVX-512 quantiser ([`Panels::new_avx512`]) in plain Rust, lane
    /// `c` of each of its registers an element of a 16-element array: the
    /// 16 rows of a panel are transposed to `[k][c]` by `transpose` (as
    /// [`transpose_plain`] does: moves only; zero past the rows, as the
    /// masked gathers give), then every step is the same operation in the
    /// same order (the same products, FMAs, roundings to nearest even,
    /// clamps, integer sums and f64 square roots, each correctly rounded or
    /// exact; maxima of finite values), so the packing is the same, bit for
    /// bit, and the bounds on `|x|` and `|x − x̃|` hold for the same reasons
    /// (see there). About as fast as the AVX-512 quantiser here.
    #[inline(always)]
    fn new_lanes(
        data: &[f32],
        dim: usize,
        unsigned: bool,
        codes: Codes,
        transpose: impl Fn(&[f32], usize, &mut [[f32; NB]]),
    ) -> Self {
        let mut out = Self::zeroed(data, dim, unsigned, codes);
        let groups = out.groups;
        let per_group = codes.per_group();
        let max_code = codes.max_code(dim);
        let (lo, hi) = (-max_code as f32, max_code as f32);
        let bits = 32 / per_group;
        let field = ((1u64 << bits) - 1) as u32;
        let flip = if unsigned { 0x8080_8080u32 } else { 0 };
        let offset = if codes == Codes::I8 { -128 } else { 0 };
        // The f64 steps of `new_avx512`'s `roots` and `err_roots`.
        let roots = |sum: f32| {
            let s = (f64::from(sum) + dim as f64 * TINY) * (1.0 + 2.0 * (dim as f64 + 2.0) * UNIT);
            s.sqrt() * (1.0 + 1e-15)
        };
        let err_roots = |sum: f32| roots(sum).mul_add(1.0 + 2.0 * UNIT, (dim as f64).sqrt() * TINY);
        let mut column = vec![[0.0f32; NB]; dim];
        // Per-lane maxima (`vmaxpd`, no NaN handling: the values are finite).
        let (mut max_norm, mut max_err, mut max_deq) = ([0.0f64; NB], [0.0f64; NB], [0.0f64; NB]);
        let up = |m: &mut f64, x: f64| *m = if *m < x { x } else { *m };
        for (p, src) in data.chunks(NB * dim).enumerate() {
            let live = src.len() / dim;
            transpose(src, dim, &mut column);
            // `vmaxps` (no NaN handling: the values are finite).
            let mut max = [0.0f32; NB];
            for v in &column {
                for c in 0..NB {
                    let x = v[c].abs();
                    max[c] = if max[c] < x { x } else { max[c] };
                }
            }
            let step: [f32; NB] =
                std::array::from_fn(|c| (max[c] * (1.0 / max_code as f32)).max(f32::MIN_POSITIVE));
            let inv: [f32; NB] = std::array::from_fn(|c| 1.0 / step[c]);
            let (mut sum, mut n, mut e) = ([0i32; NB], [0.0f32; NB], [0.0f32; NB]);
            for (g, dims) in column.chunks(per_group).enumerate() {
                let mut word = [0u32; NB];
                for (t, v) in dims.iter().enumerate() {
                    for c in 0..NB {
                        // Round to nearest even, then clamp: the same integer
                        // as the AVX-512 conversion and integer clamp (|v · inv|
                        // stays far below 2³¹).
                        let code = (v[c] * inv[c]).round_ties_even().clamp(lo, hi);
                        let int = small_int(code);
                        sum[c] = sum[c].wrapping_add(int);
                        n[c] = v[c].mul_add(v[c], n[c]);
                        // x − code · step, rounded once.
                        let err = (-code).mul_add(step[c], v[c]);
                        e[c] = err.mul_add(err, e[c]);
                        word[c] |= (int as u32 & field) << (bits * t);
                    }
                }
                let at = (p * groups + g) * NB * GROUP;
                let vector = &mut out.data[at..at + NB * GROUP];
                for (bytes, w) in vector.chunks_exact_mut(GROUP).zip(word) {
                    bytes.copy_from_slice(&(w ^ flip).to_le_bytes());
                }
            }
            let norm: [f64; NB] = std::array::from_fn(|c| roots(n[c]));
            let err: [f64; NB] = std::array::from_fn(|c| err_roots(e[c]));
            for c in 0..NB {
                up(&mut max_norm[c], norm[c]);
                up(&mut max_err[c], err[c]);
                up(&mut max_deq[c], norm[c] + err[c]);
                out.init[p * NB + c] = sum[c].wrapping_mul(offset);
                out.scale[p * NB + c] = step[c] * -2.0;
            }
            let lanes = p * NB..(p + 1) * NB;
            out.norm[lanes.clone()].copy_from_slice(&norm);
            out.err[lanes].copy_from_slice(&err);
            out.step[p * NB..p * NB + live].copy_from_slice(&step[..live]);
            out.norm_sq[p * NB..p * NB + live].copy_from_slice(&n[..live]);
        }
        let top = |m: [f64; NB]| m.into_iter().fold(0.0, |t: f64, x| t.max(x));
        out.max_norm = top(max_norm);
        out.max_err = top(max_err);
        out.max_deq = top(max_deq);
        out
    }
}

/// Writes the `live ≤ 16` rows of `src` (`dim` values each) transposed
/// into `column` (`[k][c]`, zero past the rows).
#[inline(always)]
fn transpose_plain(src: &[f32], dim: usize, column: &mut [[f32; NB]]) {
    if src.len() < NB * dim {
        column.iter_mut().for_each(|v| v.fill(0.0));
    }
    for (c, row) in src.chunks_exact(dim).enumerate() {
        for (v, &x) in column.iter_mut().zip(row) {
            v[c] = x;
        }
    }
}

/// [`transpose_plain`] in blocks of 8 rows × 8 dimensions transposed in
/// registers (unpacks, shuffles and lane permutes) where the panel is full
/// and `dim` a multiple of 8; else the plain loop. (The plain loop's 16
/// scalar stores per vector of `column` stall the vector loads that read
/// it back.)
#[target_feature(enable = "avx2")]
fn transpose_avx2(src: &[f32], dim: usize, column: &mut [[f32; NB]]) {
    use std::arch::x86_64::*;
    if src.len() != NB * dim || !dim.is_multiple_of(8) {
        transpose_plain(src, dim, column);
        return;
    }
    assert_eq!(column.len(), dim, "one vector per dimension");
    for h in 0..2 {
        for k0 in (0..dim).step_by(8) {
            // SAFETY: rows 8h .. 8h + 8 exist (a full panel) and k0 + 8 ≤
            // dim, so every load is inside `src`; each store writes eight
            // values of `column[k0 + j]` (j < 8, k0 + j < dim) at 8h.
            unsafe {
                let r: [__m256; 8] = std::array::from_fn(|i| {
                    _mm256_loadu_ps(src.as_ptr().add((8 * h + i) * dim + k0))
                });
                // Pairs of rows interleaved, then quadruples: s[j] (j < 4)
                // holds dimension j of rows 0–3 in its low half and
                // dimension j + 4 in its high half; s[j + 4] the same for
                // rows 4–7.
                let t: [__m256; 8] = std::array::from_fn(|i| {
                    let (x, y) = (r[2 * (i / 2)], r[2 * (i / 2) + 1]);
                    if i % 2 == 0 {
                        _mm256_unpacklo_ps(x, y)
                    } else {
                        _mm256_unpackhi_ps(x, y)
                    }
                });
                let s: [__m256; 8] = std::array::from_fn(|j| {
                    let (q, odd) = (4 * (j / 4), (j % 4) / 2);
                    let (x, y) = (t[q + odd], t[q + 2 + odd]);
                    if j % 2 == 0 {
                        _mm256_shuffle_ps::<0x44>(x, y)
                    } else {
                        _mm256_shuffle_ps::<0xEE>(x, y)
                    }
                });
                for j in 0..4 {
                    let lo = _mm256_permute2f128_ps::<0x20>(s[j], s[j + 4]);
                    let hi = _mm256_permute2f128_ps::<0x31>(s[j], s[j + 4]);
                    _mm256_storeu_ps(column[k0 + j].as_mut_ptr().add(8 * h), lo);
                    _mm256_storeu_ps(column[k0 + j + 4].as_mut_ptr().add(8 * h), hi);
                }
            }
        }
    }
}

/// `x`, an integer-valued f32 of magnitude at most 2²² (codes are at most
/// 32767), as an i32: adding
/// 1.5 · 2²³ is exact and leaves `x` in the low mantissa bits, so a float add
/// and an integer subtract (which vectorise, where `as i32` saturates and
/// handles NaN value by value) give it.
#[inline(always)]
fn small_int(x: f32) -> i32 {
    (x + 12_582_912.0).to_bits() as i32 - 0x4B40_0000
}

/// The approximate squared distance from the exact integer dot product `dot`
/// of the codes, the row's step and squared norm, and the column's scale
/// (`−2 · step`) and squared norm; every kernel copy rounds in this order.
#[cfg(test)]
fn distance_from_dot(dot: i32, step_a: f32, na: f32, scale_b: f32, nb: f32) -> f32 {
    (dot as f32 * scale_b).mul_add(step_a, nb) + na
}

/// The tiles of the quantised passes for [`pass_core`]: micro-tiles of `MR`
/// rows of `a` × `NP` panels of `b` on the dot-product kernel `K` (AVX-512
/// VNNI: 8 × 2 = 16 accumulators, as in the f32 kernel; AVX-VNNI: 6 × 1 =
/// 12 of 8 lanes, the AVX2 f32 kernel's shape).
struct QuantTiles<'a, const MR: usize, const NP: usize, K> {
    /// The unsigned side.
    a: &'a Panels,
    b: &'a Panels,
    kernel: std::marker::PhantomData<K>,
}

impl<'a, const MR: usize, const NP: usize, K> QuantTiles<'a, MR, NP, K> {
    fn new(a: &'a Panels, b: &'a Panels) -> Self {
        Self {
            a,
            b,
            kernel: std::marker::PhantomData,
        }
    }
}

impl<const MR: usize, const NP: usize, K: DotKernel> Tiles for QuantTiles<'_, MR, NP, K> {
    #[inline(always)]
    fn rows(&self) -> usize {
        self.a.rows
    }

    #[inline(always)]
    fn panels(&self) -> usize {
        self.b.panels
    }

    #[inline(always)]
    fn fill(&mut self, r0: usize, live: usize, p0: usize, np: usize, buf: &mut TileBuf) {
        debug_assert!(TR.is_multiple_of(MR));
        let (a, b) = (self.a, self.b);
        let panel_len = b.groups * NB * GROUP;
        // `a` is padded to whole panels. Where MR divides NB (AVX-512: 8)
        // a micro-tile's rows lie in one panel, so they all exist; else
        // (AVX-VNNI: 6) one that reaches past the last panel reads its last
        // padded row instead, into buffer rows past `live`, which are never
        // read. (The clamp is kept out of the AVX-512 copy: it costs that
        // pass about 2 % here.)
        let last = a.panels * NB - 1;
        for m0 in (0..live).step_by(MR) {
            let row = |r: usize| {
                if NB.is_multiple_of(MR) {
                    r0 + m0 + r
                } else {
                    (r0 + m0 + r).min(last)
                }
            };
            let arows: [&[u8]; MR] = std::array::from_fn(|r| a.row_codes(row(r)));
            let steps: [f32; MR] = std::array::from_fn(|r| a.step[row(r)]);
            let nar: [f32; MR] = std::array::from_fn(|r| a.norm_sq[row(r)]);
            let mut q = 0;
            while q < np {
                let p = p0 + q;
                let step = if q + NP <= np { NP } else { 1 };
                let cols = p * NB..(p + step) * NB;
                let args = (
                    &b.data[p * panel_len..(p + step) * panel_len],
                    &b.init[cols.clone()],
                    &b.scale[cols.clone()],
                    &b.norm_sq[cols],
                );
                let at = (&arows, &steps, &nar, args, &mut buf[..], m0, q * NB);
                match (a.codes, step == NP, a.groups) {
                    (Codes::I8, true, 8) => K::dots::<MR, NP, 8, false>(at),
                    (Codes::I8, true, _) => K::dots::<MR, NP, 0, false>(at),
                    (Codes::I8, false, _) => K::dots::<MR, 1, 0, false>(at),
                    (Codes::I16, true, 16) => K::dots::<MR, NP, 16, true>(at),
                    (Codes::I16, true, _) => K::dots::<MR, NP, 0, true>(at),
                    (Codes::I16, false, _) => K::dots::<MR, 1, 0, true>(at),
                }
                q += step;
            }
        }
    }
}

/// The packed panels of `b` a micro-tile reads: codes, accumulator starts,
/// scales, squared norms.
type PanelArgs<'a> = (&'a [u8], &'a [i32], &'a [f32], &'a [f32]);

/// [`DotKernel::dots`]' arguments, one tuple (rows, steps and squared norms
/// of `a`, the panels of `b`, the tile and where in it).
type DotsAt<'a, 'b, const MR: usize> = (
    &'a [&'a [u8]; MR],
    &'a [f32; MR],
    &'a [f32; MR],
    PanelArgs<'a>,
    &'b mut [[f32; TC]],
    usize,
    usize,
);

/// The instruction-set specific pieces of the quantised passes: one
/// micro-tile of distances and the scans' filter.
trait DotKernel {
    /// The distances of `MR` rows of `a` to the columns of `NP` panels,
    /// written to `out[row0 + r][col0 + c]`: int8 codes (`vpdpbusd`) or,
    /// with `WIDE`, int16 codes (`vpdpwssd`). `G` is the number of groups
    /// when known at compile time (8 int8 or 16 int16 groups for `surf32`;
    /// 0: from the shapes).
    fn dots<const MR: usize, const NP: usize, const G: usize, const WIDE: bool>(
        at: DotsAt<'_, '_, MR>,
    );
    /// Appends to `out` the indices `first + c` of the values `d = values[c]`
    /// with `d ≤ limit` (as real numbers), in order.
    fn keep_at_most(values: &[f32], limit: f64, first: usize, out: &mut Vec<u32>);
}

/// AVX-512F/BW/VL/VNNI: 16-lane `vpdpbusd` / `vpdpwssd`; only instantiated
/// inside functions that run after those were detected.
struct Zmm;

impl DotKernel for Zmm {
    #[inline(always)]
    fn dots<const MR: usize, const NP: usize, const G: usize, const WIDE: bool>(
        at: DotsAt<'_, '_, MR>,
    ) {
        // SAFETY: `Zmm` is used only by `approximate_avx512` and
        // `scan_avx512`, which run only after AVX-512F/BW/VL/VNNI were
        // detected (`Engine::usable`).
        unsafe { dots_vnni::<MR, NP, G, WIDE>(at) }
    }

    #[inline(always)]
    fn keep_at_most(values: &[f32], limit: f64, first: usize, out: &mut Vec<u32>) {
        // SAFETY: as in `dots`.
        unsafe { keep_at_most_avx512(values, limit, first, out) }
    }
}

/// AVX2 + FMA + AVX-VNNI: 8-lane VEX `vpdpbusd` / `vpdpwssd`, each 64-byte
/// group vector read as two halves (rows 0–7 and 8–15 of a panel); only
/// instantiated inside functions that run after those were detected.
struct Ymm;

impl DotKernel for Ymm {
    #[inline(always)]
    fn dots<const MR: usize, const NP: usize, const G: usize, const WIDE: bool>(
        at: DotsAt<'_, '_, MR>,
    ) {
        // SAFETY: `Ymm` is used only by `approximate_avx_vnni` and
        // `scan_avx_vnni`, which run only after AVX2, FMA and AVX-VNNI were
        // detected (`Engine::usable`).
        unsafe { dots_avx_vnni::<MR, NP, G, WIDE>(at) }
    }

    #[inline(always)]
    fn keep_at_most(values: &[f32], limit: f64, first: usize, out: &mut Vec<u32>) {
        // SAFETY: as in `dots` (AVX2 detected).
        unsafe { keep_at_most_avx2(values, limit, first, out) }
    }
}

/// Checks the shapes [`dots_vnni`] and [`dots_avx_vnni`] rely on for their
/// unchecked loads and stores; returns the number of groups.
#[inline(always)]
fn check_dots_shapes<const MR: usize, const NP: usize, const G: usize>(
    (arows, _, _, (panels, init, scale, nb), out, row0, col0): &DotsAt<'_, '_, MR>,
) -> usize {
    let groups = if G == 0 {
        panels.len() / (NP * NB * GROUP)
    } else {
        G
    };
    assert!(
        panels.len() == NP * groups * NB * GROUP
            && init.len() == NP * NB
            && scale.len() == NP * NB
            && nb.len() == NP * NB
            && arows
                .iter()
                .all(|r| r.len() == (groups - 1) * NB * GROUP + GROUP)
            && row0 + MR <= out.len()
            && col0 + NP * NB <= TC,
        "quantised tile shapes"
    );
    groups
}

/// [`DotKernel::dots`] on AVX-512 VNNI: per group, one 64-byte vector per
/// panel and one broadcast word per row.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
#[inline]
fn dots_vnni<const MR: usize, const NP: usize, const G: usize, const WIDE: bool>(
    at: DotsAt<'_, '_, MR>,
) {
    use std::arch::x86_64::*;
    let groups = check_dots_shapes::<MR, NP, G>(&at);
    let (arows, steps, na, (panels, init, scale, nb), out, row0, col0) = at;
    // SAFETY: shapes checked above: each panel holds `groups` vectors of 64
    // bytes, `init`, `scale` and `nb` NB values per panel, each row of `a`
    // `groups` words of four bytes 64 bytes apart (read unaligned), and the output
    // tile has room for MR rows × NP·NB columns at (row0, col0).
    unsafe {
        let pb = panels.as_ptr();
        let start: [__m512i; NP] =
            std::array::from_fn(|q| _mm512_loadu_si512(init.as_ptr().add(q * NB).cast()));
        let mut acc = [start; MR];
        for g in 0..groups {
            let bv: [__m512i; NP] = std::array::from_fn(|q| {
                _mm512_loadu_si512(pb.add((q * groups + g) * NB * GROUP).cast())
            });
            for r in 0..MR {
                let four = arows[r]
                    .as_ptr()
                    .add(g * NB * GROUP)
                    .cast::<i32>()
                    .read_unaligned();
                let x = _mm512_set1_epi32(four);
                for q in 0..NP {
                    acc[r][q] = if WIDE {
                        _mm512_dpwssd_epi32(acc[r][q], x, bv[q])
                    } else {
                        _mm512_dpbusd_epi32(acc[r][q], x, bv[q])
                    };
                }
            }
        }
        let sv: [__m512; NP] = std::array::from_fn(|q| _mm512_loadu_ps(scale.as_ptr().add(q * NB)));
        let nv: [__m512; NP] = std::array::from_fn(|q| _mm512_loadu_ps(nb.as_ptr().add(q * NB)));
        for r in 0..MR {
            let h = _mm512_set1_ps(steps[r]);
            let nav = _mm512_set1_ps(na[r]);
            let o = out[row0 + r].as_mut_ptr().add(col0);
            for q in 0..NP {
                let t = _mm512_mul_ps(_mm512_cvtepi32_ps(acc[r][q]), sv[q]);
                let d = _mm512_add_ps(_mm512_fmadd_ps(t, h, nv[q]), nav);
                _mm512_storeu_ps(o.add(q * NB), d);
            }
        }
    }
}

/// [`DotKernel::dots`] on AVX-VNNI: [`dots_vnni`] with each panel's 16
/// lanes as two registers of 8 (two accumulators per row and panel), the
/// same integer sums and the same f32 steps in the same order, so the same
/// bits.
#[target_feature(enable = "avx2,fma,avxvnni")]
#[inline]
fn dots_avx_vnni<const MR: usize, const NP: usize, const G: usize, const WIDE: bool>(
    at: DotsAt<'_, '_, MR>,
) {
    use std::arch::x86_64::*;
    const HALF: usize = NB / 2;
    let groups = check_dots_shapes::<MR, NP, G>(&at);
    let (arows, steps, na, (panels, init, scale, nb), out, row0, col0) = at;
    // SAFETY: as in `dots_vnni` (the same shapes, checked above), each
    // 64-byte vector and each NB values read as two halves of 32 bytes.
    unsafe {
        let pb = panels.as_ptr();
        let start: [[__m256i; 2]; NP] = std::array::from_fn(|q| {
            std::array::from_fn(|h| _mm256_loadu_si256(init.as_ptr().add(q * NB + h * HALF).cast()))
        });
        let mut acc = [start; MR];
        for g in 0..groups {
            let bv: [[__m256i; 2]; NP] = std::array::from_fn(|q| {
                let at = pb.add((q * groups + g) * NB * GROUP);
                std::array::from_fn(|h| _mm256_loadu_si256(at.add(h * HALF * GROUP).cast()))
            });
            for r in 0..MR {
                let four = arows[r]
                    .as_ptr()
                    .add(g * NB * GROUP)
                    .cast::<i32>()
                    .read_unaligned();
                let x = _mm256_set1_epi32(four);
                for q in 0..NP {
                    for h in 0..2 {
                        acc[r][q][h] = if WIDE {
                            _mm256_dpwssd_avx_epi32(acc[r][q][h], x, bv[q][h])
                        } else {
                            _mm256_dpbusd_avx_epi32(acc[r][q][h], x, bv[q][h])
                        };
                    }
                }
            }
        }
        let ld = |v: &[f32], q: usize, h: usize| _mm256_loadu_ps(v.as_ptr().add(q * NB + h * HALF));
        let sv: [[__m256; 2]; NP] = std::array::from_fn(|q| [ld(scale, q, 0), ld(scale, q, 1)]);
        let nv: [[__m256; 2]; NP] = std::array::from_fn(|q| [ld(nb, q, 0), ld(nb, q, 1)]);
        for r in 0..MR {
            let s = _mm256_set1_ps(steps[r]);
            let nav = _mm256_set1_ps(na[r]);
            let o = out[row0 + r].as_mut_ptr().add(col0);
            for q in 0..NP {
                for h in 0..2 {
                    let t = _mm256_mul_ps(_mm256_cvtepi32_ps(acc[r][q][h]), sv[q][h]);
                    let d = _mm256_add_ps(_mm256_fmadd_ps(t, s, nv[q][h]), nav);
                    _mm256_storeu_ps(o.add(q * NB + h * HALF), d);
                }
            }
        }
    }
}

/// Whether this CPU has AVX-512F/BW/VL/VNNI (the 512-bit engines).
pub(crate) fn avx512_vnni() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512vl")
        && std::arch::is_x86_feature_detected!("avx512vnni")
}

/// Which instructions take the dot products; all give the same integers and
/// the same f32 steps after them, so the same values and bounds. (int16
/// codes take `vpdpwssd`: on the AMX engine, the AVX-512 one; AMX has no
/// 16-bit integer product.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Engine {
    /// AVX-512 VNNI micro-tiles ([`dots_vnni`]), AVX-512 tile updates.
    Vnni,
    /// AMX `tdpbusd` blocks ([`amx`]) for int8, else as `Vnni`.
    Amx,
    /// AVX-VNNI micro-tiles ([`dots_avx_vnni`], 256-bit VEX encoding: Intel
    /// client CPUs since Alder Lake, which lack AVX-512) with the AVX2 f32
    /// kernel's tile updates and reduction; also needs AVX2 and FMA.
    AvxVnni,
}

impl Engine {
    /// Every engine, fastest first.
    pub(crate) const ALL: [Self; 3] = [Self::Amx, Self::Vnni, Self::AvxVnni];

    /// The fastest engine this process can use, if any.
    pub(crate) fn best() -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.usable())
    }

    /// Whether this engine runs here: [`avx512_vnni`] (and [`amx::usable`]
    /// for AMX), or AVX2, FMA and AVX-VNNI.
    pub(crate) fn usable(self) -> bool {
        match self {
            Self::Vnni => avx512_vnni(),
            Self::Amx => avx512_vnni() && amx::usable(),
            Self::AvxVnni => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                    && std::arch::is_x86_feature_detected!("avxvnni")
            }
        }
    }
}

/// The quantised pass with `codes` over the non-empty sets `a` and `b`
/// (row-major, `dim` values a row), with its per-row and per-column bounds,
/// on the best [`Engine`]; `None` when the CPU has none, `dim > MAX_DIM`, a
/// squared norm exceeds 2¹⁰⁰, or `b` has more than 2²⁰ panels: the caller
/// then runs the f32 kernel.
pub(crate) fn approximate(
    a: &[f32],
    b: &[f32],
    dim: usize,
    codes: Codes,
) -> Option<Approx<'static>> {
    approximate_with(a, b, dim, codes, Engine::best()?)
}

/// [`approximate`] on a given engine (`None` also where it is not
/// [`Engine::usable`]).
pub(crate) fn approximate_with(
    a: &[f32],
    b: &[f32],
    dim: usize,
    codes: Codes,
    engine: Engine,
) -> Option<Approx<'static>> {
    if !engine.usable() || dim > MAX_DIM || key_mask((b.len() / dim).div_ceil(NB)).is_none() {
        return None;
    }
    let unsigned = codes == Codes::I8;
    run_pass(
        Cow::Owned(Panels::new(a, dim, unsigned, codes, engine)),
        Cow::Owned(Panels::new(b, dim, false, codes, engine)),
        dim,
        engine,
        None,
    )
}

/// One set quantised once for either side of the quantised pass (for
/// matching one image against many, see `crate::PreparedDescriptors`): the
/// signed codes, and for int8 the codes offset by 128, those also row by row
/// where AMX runs. The packings are the same on every engine.
pub(crate) struct Prepared {
    /// `b`'s side, and `a`'s too for int16.
    signed: Panels,
    /// int8 only: `a`'s side.
    unsigned: Option<Panels>,
    /// [`amx::by_row`] of `unsigned`; empty where AMX is not usable or
    /// does not take rows of this length, and for int16.
    unsigned_rows: Vec<u8>,
}

impl Prepared {
    /// `None` where [`approximate`] would decline: no engine, `dim >
    /// MAX_DIM`, no rows, or a squared norm above 2¹⁰⁰.
    pub(crate) fn new(data: &[f32], dim: usize, codes: Codes) -> Option<Self> {
        let engine = Engine::best()?;
        if dim > MAX_DIM || data.is_empty() {
            return None;
        }
        let signed = Panels::new(data, dim, false, codes, engine);
        if signed.max_deq * signed.max_deq > MAX_NORM_SQ {
            return None;
        }
        let unsigned = (codes == Codes::I8).then(|| {
            let mut unsigned = signed.clone();
            unsigned.data.iter_mut().for_each(|x| *x ^= 0x80);
            unsigned
        });
        let unsigned_rows = match &unsigned {
            Some(u) if engine == Engine::Amx && amx::fits(u.groups) => amx::by_row(u),
            _ => Vec::new(),
        };
        Some(Self {
            signed,
            unsigned,
            unsigned_rows,
        })
    }
}

/// [`approximate`] on prepared sets (both of `dim` values a row; `None`
/// beyond 2²⁰ panels of `b`, or when they were prepared with different
/// codes).
pub(crate) fn approximate_prepared<'p>(
    a: &'p Prepared,
    b: &'p Prepared,
    dim: usize,
) -> Option<Approx<'p>> {
    // `Prepared` values exist only where some engine is usable.
    approximate_prepared_with(a, b, dim, Engine::best()?)
}

/// [`approximate_prepared`] on a given engine (`None` also where it is not
/// [`Engine::usable`]).
pub(crate) fn approximate_prepared_with<'p>(
    a: &'p Prepared,
    b: &'p Prepared,
    dim: usize,
    engine: Engine,
) -> Option<Approx<'p>> {
    key_mask(b.signed.panels)?;
    if a.signed.codes != b.signed.codes || !engine.usable() {
        return None;
    }
    let a_rows = Some(&a.unsigned_rows)
        .filter(|r| engine == Engine::Amx && !r.is_empty())
        .map(Vec::as_slice);
    run_pass(
        Cow::Borrowed(a.unsigned.as_ref().unwrap_or(&a.signed)),
        Cow::Borrowed(&b.signed),
        dim,
        engine,
        a_rows,
    )
}

/// The packings a pass ran on, kept for [`RowScan::candidates`], and the
/// engine whose kernel scans them.
pub(crate) struct RowScan<'p> {
    a: Cow<'p, Panels>,
    b: Cow<'p, Panels>,
    engine: Engine,
}

impl RowScan<'_> {
    /// The columns whose approximate squared distance to row `i` (as the
    /// pass computed it) is at most `limit`, in increasing order (padding
    /// columns never, whatever the limit).
    pub(crate) fn candidates(&self, i: usize, limit: f64) -> Vec<u32> {
        scan(self.engine, (&self.a, i), &self.b, limit)
    }

    /// For int16 codes, the rows whose approximate squared distance to
    /// column `j` is at most `limit`, in increasing order; `None` for int8,
    /// whose `a` side is stored offset for `vpdpbusd` and cannot take the
    /// other operand's place. The values are the pass's with the roles of
    /// the sets swapped: the same exact integer dot products, rounded
    /// afterwards in the mirrored order, so within the same bounds (every
    /// term of the bound is symmetric in the two rows).
    pub(crate) fn column_candidates(&self, j: usize, limit: f64) -> Option<Vec<u32>> {
        (self.a.codes == Codes::I16).then(|| scan(self.engine, (&self.b, j), &self.a, limit))
    }
}

/// Panels per chunk of a scan: one row of the tile buffer.
const SCAN_PANELS: usize = TC / NB;

/// [`RowScan::candidates`] on `engine`'s kernel (which must be usable).
fn scan(engine: Engine, row: (&Panels, usize), panels: &Panels, limit: f64) -> Vec<u32> {
    assert!(
        engine.usable(),
        "a scan on an engine that does not run here"
    );
    match engine {
        // SAFETY: the engine is usable (asserted above): AVX2, FMA and
        // AVX-VNNI were detected.
        Engine::AvxVnni => unsafe { scan_avx_vnni(row, panels, limit) },
        // SAFETY: as above: AVX-512F/BW/VL/VNNI were detected.
        Engine::Vnni | Engine::Amx => unsafe { scan_avx512(row, panels, limit) },
    }
}

/// [`scan_with`] compiled for AVX-512 VNNI.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
fn scan_avx512(row: (&Panels, usize), panels: &Panels, limit: f64) -> Vec<u32> {
    scan_with::<Zmm>(row, panels, limit)
}

/// [`scan_with`] compiled for AVX-VNNI.
#[target_feature(enable = "avx2,fma,avxvnni")]
fn scan_avx_vnni(row: (&Panels, usize), panels: &Panels, limit: f64) -> Vec<u32> {
    scan_with::<Ymm>(row, panels, limit)
}

/// Row `i` of `rows` against every panel of `panels`, a chunk of
/// [`SCAN_PANELS`] panels at a time into one row of values (single-row
/// micro-tiles of four, two or one panels: that many accumulator chains,
/// twice as many on AVX-VNNI), then `K`'s filter.
#[inline(always)]
fn scan_with<K: DotKernel>((rows, i): (&Panels, usize), panels: &Panels, limit: f64) -> Vec<u32> {
    let panel_len = panels.groups * NB * GROUP;
    let mut buf = [[f32::INFINITY; TC]; 1];
    let mut out = Vec::new();
    for p0 in (0..panels.panels).step_by(SCAN_PANELS) {
        let chunk = SCAN_PANELS.min(panels.panels - p0);
        let mut q = 0;
        while q < chunk {
            let step = match chunk - q {
                4.. => 4,
                2 | 3 => 2,
                _ => 1,
            };
            let (p, cols) = (p0 + q, (p0 + q) * NB..(p0 + q + step) * NB);
            let args = (
                &panels.data[p * panel_len..(p + step) * panel_len],
                &panels.init[cols.clone()],
                &panels.scale[cols.clone()],
                &panels.norm_sq[cols],
            );
            let at = (
                &[rows.row_codes(i)],
                &[rows.step[i]],
                &[rows.norm_sq[i]],
                args,
                &mut buf[..],
                0,
                q * NB,
            );
            match (rows.codes, step) {
                (Codes::I8, 4) => K::dots::<1, 4, 0, false>(at),
                (Codes::I8, 2) => K::dots::<1, 2, 0, false>(at),
                (Codes::I8, _) => K::dots::<1, 1, 0, false>(at),
                (Codes::I16, 4) => K::dots::<1, 4, 0, true>(at),
                (Codes::I16, 2) => K::dots::<1, 2, 0, true>(at),
                (Codes::I16, _) => K::dots::<1, 1, 0, true>(at),
            }
            q += step;
        }
        let live = (chunk * NB).min(panels.rows - p0 * NB);
        K::keep_at_most(&buf[0][..live], limit, p0 * NB, &mut out);
    }
    out
}

/// The largest f32 at most `limit`: for an f32 `d`, `d ≤ limit` (as real
/// numbers) exactly when `d ≤` it (NaN for a NaN limit, which keeps
/// nothing).
fn f32_at_most(limit: f64) -> f32 {
    let nearest = limit as f32;
    if f64::from(nearest) > limit {
        nearest.next_down()
    } else {
        nearest
    }
}

/// [`DotKernel::keep_at_most`], 16 at a time: a compare against
/// [`f32_at_most`] and a compressed store of the indices.
#[target_feature(enable = "avx512f")]
fn keep_at_most_avx512(values: &[f32], limit: f64, first: usize, out: &mut Vec<u32>) {
    use std::arch::x86_64::*;
    let threshold = _mm512_set1_ps(f32_at_most(limit));
    out.reserve(values.len());
    let mut index = _mm512_add_epi32(
        _mm512_set1_epi32(first as i32),
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
    );
    for chunk in values.chunks(NB) {
        let live = ((1u32 << chunk.len()) - 1) as __mmask16;
        // SAFETY: the masked load reads the chunk's `len` values; the
        // compressed store writes at most `len` indices into the spare
        // capacity reserved above (`values.len()` in all), then the length
        // grows by the number written.
        unsafe {
            let v = _mm512_maskz_loadu_ps(live, chunk.as_ptr());
            let keep = _mm512_mask_cmp_ps_mask::<_CMP_LE_OQ>(live, v, threshold);
            let end = out.as_mut_ptr().add(out.len());
            _mm512_mask_compressstoreu_epi32(end.cast(), keep, index);
            out.set_len(out.len() + keep.count_ones() as usize);
        }
        index = _mm512_add_epi32(index, _mm512_set1_epi32(NB as i32));
    }
}

/// [`DotKernel::keep_at_most`], 8 at a time: a compare against
/// [`f32_at_most`] and a walk over the bits of its mask (most values are
/// far above the limit, so most masks are empty); the last values plainly.
#[target_feature(enable = "avx2")]
fn keep_at_most_avx2(values: &[f32], limit: f64, first: usize, out: &mut Vec<u32>) {
    use std::arch::x86_64::*;
    let threshold = _mm256_set1_ps(f32_at_most(limit));
    let chunks = values.chunks_exact(8);
    let rest = chunks.remainder();
    for (i, chunk) in chunks.enumerate() {
        // SAFETY: eight values of an eight-value chunk.
        let v = unsafe { _mm256_loadu_ps(chunk.as_ptr()) };
        let mut keep = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(v, threshold)) as u32;
        while keep != 0 {
            out.push((first + 8 * i + keep.trailing_zeros() as usize) as u32);
            keep &= keep - 1;
        }
    }
    keep_at_most_plain(rest, limit, first + values.len() - rest.len(), out);
}

/// [`DotKernel::keep_at_most`] in a plain loop against [`f32_at_most`].
fn keep_at_most_plain(values: &[f32], limit: f64, first: usize, out: &mut Vec<u32>) {
    let threshold = f32_at_most(limit);
    out.extend(
        (first as u32..)
            .zip(values)
            .filter(|&(_, &d)| d <= threshold)
            .map(|(c, _)| c),
    );
}

/// The quantised pass on `a_pack` (built `unsigned` for int8) and `b_pack`
/// (signed), codes of one width, on `engine` (which must be usable), with
/// the bounds; `None` when a squared norm exceeds 2¹⁰⁰. `a_rows`: `a`'s
/// [`amx::by_row`] if made already.
fn run_pass<'p>(
    a_pack: Cow<'p, Panels>,
    b_pack: Cow<'p, Panels>,
    dim: usize,
    engine: Engine,
    a_rows: Option<&[u8]>,
) -> Option<Approx<'p>> {
    assert!(
        engine.usable(),
        "a pass on an engine that does not run here"
    );
    match engine {
        // SAFETY: the engine is usable (asserted above): AVX2, FMA and
        // AVX-VNNI were detected.
        Engine::AvxVnni => unsafe { approximate_avx_vnni(a_pack, b_pack, dim) },
        // SAFETY: as above: AVX-512F/BW/VL/VNNI were detected (and AMX is
        // usable for `Engine::Amx`).
        Engine::Vnni | Engine::Amx => unsafe {
            approximate_avx512(a_pack, b_pack, dim, engine, a_rows)
        },
    }
}

/// [`approximate_panels`] on the 512-bit engines: AVX-512 VNNI micro-tiles
/// (or AMX blocks for int8 rows AMX takes) and the fused AVX-512 tile
/// update.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni,avx2,fma")]
fn approximate_avx512<'p>(
    a_pack: Cow<'p, Panels>,
    b_pack: Cow<'p, Panels>,
    dim: usize,
    engine: Engine,
    a_rows: Option<&[u8]>,
) -> Option<Approx<'p>> {
    approximate_panels(a_pack, b_pack, dim, engine, |pa, pb, rows, cols| {
        // AMX only for int8 rows of the lengths it takes (`amx::fits`), else VNNI.
        let config = match (engine, pa.codes) {
            (Engine::Amx, Codes::I8) => amx::TileConfig::new(pa.groups),
            _ => None,
        };
        match config {
            None => {
                pass_core::<_, Avx512>(&mut QuantTiles::<MR, NP, Zmm>::new(pa, pb), rows, cols);
            }
            Some(config) => {
                let made;
                let a_rows = match a_rows {
                    Some(r) => r,
                    None => {
                        made = amx::by_row(pa);
                        &made
                    }
                };
                let loaded = config.load();
                let mut tiles = amx::AmxTiles {
                    a: pa,
                    a_rows,
                    b: pb,
                    config: &loaded,
                };
                pass_core::<_, Avx512>(&mut tiles, rows, cols);
            }
        }
    })
}

/// [`approximate_panels`] on AVX-VNNI: 6 × 1 micro-tiles of 8-lane
/// halves ([`dots_avx_vnni`]) and the AVX2 f32 kernel's tile updates.
#[target_feature(enable = "avx2,fma,avxvnni")]
fn approximate_avx_vnni<'p>(
    a_pack: Cow<'p, Panels>,
    b_pack: Cow<'p, Panels>,
    dim: usize,
) -> Option<Approx<'p>> {
    approximate_panels(
        a_pack,
        b_pack,
        dim,
        Engine::AvxVnni,
        |pa, pb, rows, cols| {
            pass_core::<_, Avx2>(&mut QuantTiles::<6, 1, Ymm>::new(pa, pb), rows, cols);
        },
    )
}

/// Micro-tile of the AVX-512 VNNI pass: 8 rows × 2 panels = 16
/// accumulators, as in the f32 kernel.
const MR: usize = 8;
const NP: usize = 2;

/// The quantised pass on `pa` (built `unsigned` for int8) and `pb`
/// (signed): `pass` fills the tops, then the bounds; `None` when a squared
/// norm exceeds 2¹⁰⁰. Inlined into each engine's compiled copy.
#[inline(always)]
fn approximate_panels<'p>(
    a_pack: Cow<'p, Panels>,
    b_pack: Cow<'p, Panels>,
    dim: usize,
    engine: Engine,
    pass: impl FnOnce(&Panels, &Panels, &mut [RowTop], &mut ColTops),
) -> Option<Approx<'p>> {
    let (pa, pb) = (a_pack.as_ref(), b_pack.as_ref());
    let (max_deq_a, max_err_a) = (pa.max_deq, pa.max_err);
    let (max_b, max_deq_b, max_err_b) = (pb.max_norm, pb.max_deq, pb.max_err);
    // |x̃| ≥ |x| is possible, so the rounding terms take the larger.
    let (big_a, big_b) = (max_deq_a * max_deq_a, max_deq_b * max_deq_b);
    if big_a.max(big_b) > MAX_NORM_SQ {
        return None;
    }
    let mut rows = vec![EMPTY_ROW; pa.rows];
    let mut cols = ColTops::new(pb.rows);
    assert_eq!(pa.codes, pb.codes, "one code width");
    pass(pa, pb, &mut rows, &mut cols);
    // Rounding: in f32 terms, plus head room for subnormal results. int16
    // dot products beyond 2²⁴ round once more, in their conversion to f32:
    // `|fl(D) − D| ≤ u |D|`, and `step_a · step_b · |D| = |ã · b̃| ≤ |ã| |b̃|`,
    // so the distance moves by at most `2u |ã| |b̃|`; twice that also covers
    // the (1 + u) larger magnitude the later roundings then see.
    let convert = match pa.codes {
        Codes::I8 => 0.0,
        Codes::I16 => 4.0 * UNIT,
    };
    let rounding = |x_sq: f64, y_sq: f64| error_bound_sq(dim, x_sq, y_sq) + SUBNORMAL_RESULTS;
    let low_mask = key_mask(pb.panels).expect("checked by the callers");
    // The keys' perturbation, for values up to the largest bound any row
    // can have (a row's bound grows with its `|x|` and `|x − x̃|`).
    let worst = 2.0 * (max_err_a * max_b + max_deq_a * max_err_b)
        + convert * max_deq_a * max_deq_b
        + rounding(big_a, big_b);
    let key = key_error_sq(low_mask, big_a as f32, big_b as f32, worst);
    // Plain loops over the per-row values (the compiler vectorises them).
    let row_bound: Vec<f64> = pa.norm[..pa.rows]
        .iter()
        .zip(&pa.err[..pa.rows])
        .map(|(&norm, &err)| {
            let deq = norm + err;
            2.0 * (err * max_b + deq * max_err_b)
                + convert * deq * max_deq_b
                + rounding(deq * deq, big_b)
                + key
        })
        .collect();
    let col_bound: Vec<f64> = pb.norm[..pb.rows]
        .iter()
        .zip(&pb.err[..pb.rows])
        .map(|(&norm, &err)| {
            let deq = norm + err;
            2.0 * (max_err_a * norm + max_deq_a * err)
                + convert * max_deq_a * deq
                + rounding(big_a, deq * deq)
        })
        .collect();
    Some(Approx {
        row_bound_sq: row_bound,
        col_bound_sq: col_bound,
        rows,
        cols,
        scan: Some(RowScan {
            a: a_pack,
            b: b_pack,
            engine,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exact_distance_sq;
    use crate::kernel::quantisation_stress as adversarial;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// Uniform in [-1, 1).
    fn uniform(rng: &mut Pcg64) -> f32 {
        (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
    }

    /// Both code widths.
    const WIDTHS: [Codes; 2] = [Codes::I8, Codes::I16];

    /// Every stress set with each code width.
    fn width_cases() -> impl Iterator<Item = (Codes, crate::kernel::StressCase)> {
        WIDTHS
            .into_iter()
            .flat_map(|w| adversarial().into_iter().map(move |case| (w, case)))
    }

    /// The quantisation of one row, plainly: (step, codes).
    fn quantise(row: &[f32], width: Codes) -> (f32, Vec<i32>) {
        let c = width.max_code(row.len()) as f32;
        let max = row.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        let step = (max * (1.0 / c)).max(f32::MIN_POSITIVE);
        let inv = 1.0 / step;
        let codes = row
            .iter()
            .map(|&x| (x * inv).round_ties_even().clamp(-c, c) as i32)
            .collect();
        (step, codes)
    }

    /// The two micro-tile kernels (AVX-512 VNNI and AVX-VNNI) where this
    /// CPU runs them (AMX is compared with VNNI on its own).
    fn engines() -> Vec<Engine> {
        [Engine::Vnni, Engine::AvxVnni]
            .into_iter()
            .filter(|e| e.usable())
            .collect()
    }

    /// The packings of `a` and `b` for `width`, as the pass on `engine`
    /// makes them.
    fn packings(a: &[f32], b: &[f32], dim: usize, width: Codes, e: Engine) -> (Panels, Panels) {
        let unsigned = width == Codes::I8;
        (
            Panels::new(a, dim, unsigned, width, e),
            Panels::new(b, dim, false, width, e),
        )
    }

    /// The int16 code range: the largest products of a row stay below 2³¹,
    /// and one code more would not.
    #[test]
    fn int16_codes_keep_the_dot_product_in_i32() {
        for dim in [1, 2, 7, 32, 64, 128, 1000, MAX_DIM] {
            let c = i64::from(Codes::I16.max_code(dim));
            let worst = |c: i64| c * c * dim as i64;
            assert!(worst(c) <= i64::from(i32::MAX), "{dim}");
            assert!(c == 32767 || worst(c + 1) > i64::from(i32::MAX), "{dim}");
        }
        assert_eq!(Codes::I16.max_code(32), 8191);
    }

    /// The squared norm in the order the packing sums (one FMA per value).
    fn fma_norm_sq(row: &[f32]) -> f32 {
        row.iter().fold(0.0f32, |n, &x| x.mul_add(x, n))
    }

    /// Every tile of the quantised pass on `engine`'s micro-tiles (usable
    /// here), as the full `rows_a × panels · NB` matrix of approximate
    /// squared distances.
    fn all_tiles(pa: &Panels, pb: &Panels, engine: Engine) -> Vec<Vec<f32>> {
        assert!(engine.usable(), "{engine:?}");
        match engine {
            Engine::AvxVnni => collect_tiles(&mut QuantTiles::<6, 1, Ymm>::new(pa, pb)),
            Engine::Vnni | Engine::Amx => {
                collect_tiles(&mut QuantTiles::<MR, NP, Zmm>::new(pa, pb))
            }
        }
    }

    /// The full matrix of approximate squared distances that `tiles`
    /// fills, tile by tile in the pass's order.
    fn collect_tiles(tiles: &mut impl Tiles) -> Vec<Vec<f32>> {
        let (rows, panels) = (tiles.rows(), tiles.panels());
        let mut out = vec![vec![0.0f32; panels * NB]; rows];
        let mut buf: TileBuf = [[0.0; super::super::TC]; TR];
        for r0 in (0..rows).step_by(TR) {
            let live = TR.min(rows - r0);
            for p0 in (0..panels).step_by(super::super::TP) {
                let np = super::super::TP.min(panels - p0);
                tiles.fill(r0, live, p0, np, &mut buf);
                for r in 0..live {
                    out[r0 + r][p0 * NB..(p0 + np) * NB].copy_from_slice(&buf[r][..np * NB]);
                }
            }
        }
        out
    }

    /// The packing and the tiles of each engine (its quantiser and its
    /// micro-tiles) give, bit for bit, the plain quantisation's dot products
    /// (in i64, so an i32 overflow would show) put through
    /// [`distance_from_dot`], for both code widths; padding columns are +∞.
    #[test]
    fn quantised_tiles_equal_the_plain_quantised_distances() {
        for (engine, width) in engines().into_iter().flat_map(|e| WIDTHS.map(|w| (e, w))) {
            for (name, dim, a, b) in adversarial() {
                let (pa, pb) = packings(&a, &b, dim, width, engine);
                let tiles = all_tiles(&pa, &pb, engine);
                let qa: Vec<_> = a.chunks_exact(dim).map(|x| quantise(x, width)).collect();
                let qb: Vec<_> = b.chunks_exact(dim).map(|y| quantise(y, width)).collect();
                for (i, (x, (sa, ca))) in a.chunks_exact(dim).zip(&qa).enumerate() {
                    for (j, (y, (sb, cb))) in b.chunks_exact(dim).zip(&qb).enumerate() {
                        let dot: i64 = ca.iter().zip(cb).map(|(&p, &q)| i64::from(p * q)).sum();
                        let dot = i32::try_from(dot).expect("within i32");
                        let (na, nb) = (fma_norm_sq(x), fma_norm_sq(y));
                        let want = distance_from_dot(dot, *sa, na, -2.0 * sb, nb);
                        let at = format!("{engine:?} {width:?} {name} ({i}, {j})");
                        assert_eq!(tiles[i][j].to_bits(), want.to_bits(), "{at}");
                    }
                    for j in b.len() / dim..pb.panels * NB {
                        assert_eq!(tiles[i][j], f32::INFINITY, "{name} padding");
                    }
                }
            }
        }
    }

    /// Every tile of the AMX pass, as [`all_tiles`] does for VNNI.
    fn all_tiles_amx(pa: &Panels, pb: &Panels) -> Vec<Vec<f32>> {
        let a_rows = amx::by_row(pa);
        let config = amx::TileConfig::new(pa.groups).expect("amx_cases fit");
        let loaded = config.load();
        collect_tiles(&mut amx::AmxTiles {
            a: pa,
            a_rows: &a_rows,
            b: pb,
            config: &loaded,
        })
    }

    /// The stress sets, and shapes for every AMX chunking (only a last
    /// chunk, one and two full chunks, full chunks and a last one) and
    /// tile of rows (fewer than 16, between 16 and 24, several tiles with
    /// a partial last one), and row counts whose last AVX-VNNI micro-tile
    /// of 6 rows reaches past the padded panels (16, 31, 62).
    fn amx_cases() -> Vec<(String, usize, Vec<f32>, Vec<f32>)> {
        let mut rng = Pcg64::seed_from_u64(31);
        let mut cases: Vec<_> = adversarial()
            .into_iter()
            .map(|(name, dim, a, b)| (name.to_string(), dim, a, b))
            .collect();
        for (dim, ra, rb) in [
            (32, 5, 20),
            (32, 19, 33),
            (32, 77, 130),
            (256, 30, 40),
            (64, 25, 17),
            (13, 49, 3),
            (32, 16, 31),
            (32, 62, 13),
        ] {
            let a = (0..ra * dim).map(|_| uniform(&mut rng)).collect();
            let b = (0..rb * dim).map(|_| uniform(&mut rng)).collect();
            cases.push((format!("{dim}-d {ra}x{rb}"), dim, a, b));
        }
        cases
    }

    /// The AMX tiles are the VNNI tiles bit for bit (so the plain quantised
    /// distances, by the test above), padding included.
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512vnni", cpu_has = "amx_int8")),
        ignore = "the CPU has no AVX-512 VNNI or no AMX-INT8"
    )]
    fn amx_tiles_equal_the_vnni_tiles() {
        assert!(
            Engine::Amx.usable(),
            "the CPU has AMX, but it is not usable"
        );
        for (name, dim, a, b) in amx_cases() {
            let (pa, pb) = packings(&a, &b, dim, Codes::I8, Engine::Amx);
            let (vnni, amx) = (all_tiles(&pa, &pb, Engine::Vnni), all_tiles_amx(&pa, &pb));
            for (i, (v, m)) in vnni.iter().zip(&amx).enumerate() {
                for (j, (x, y)) in v.iter().zip(m).enumerate() {
                    assert_eq!(x.to_bits(), y.to_bits(), "{name} ({i}, {j})");
                }
            }
        }
    }

    /// `by_row` holds row `i`'s codes (i8 bits) at `i · 4 · groups`, zero
    /// past `dim` and past the rows, up to whole tiles of rows.
    #[test]
    fn by_row_holds_the_plain_codes() {
        let Some(engine) = Engine::best() else {
            return;
        };
        for (name, dim, a, _) in amx_cases() {
            let (pa, _) = packings(&a, &a, dim, Codes::I8, engine);
            let rows = amx::by_row(&pa);
            let k = dim.div_ceil(GROUP) * GROUP;
            assert_eq!(rows.len(), (a.len() / dim).div_ceil(TR) * TR * k, "{name}");
            let mut want = vec![0u8; rows.len()];
            for (i, x) in a.chunks_exact(dim).enumerate() {
                for (t, c) in quantise(x, Codes::I8).1.into_iter().enumerate() {
                    want[i * k + t] = c as i8 as u8;
                }
            }
            assert_eq!(rows, want, "{name}");
        }
    }

    /// Two passes gave the same tops and bounds, bit for bit.
    fn assert_same_pass(v: &Approx, m: &Approx, name: &str) {
        assert_eq!(v.rows.len(), m.rows.len(), "{name}");
        for (x, y) in v.rows.iter().zip(&m.rows) {
            assert_eq!(x.index, y.index, "{name}");
            let bits = |t: &crate::kernel::RowTop| t.value_sq.map(f32::to_bits);
            assert_eq!(bits(x), bits(y), "{name}");
        }
        assert_eq!(v.cols.index, m.cols.index, "{name}");
        let bits = |c: &[f32]| c.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&v.cols.first_sq), bits(&m.cols.first_sq), "{name}");
        assert_eq!(bits(&v.cols.second_sq), bits(&m.cols.second_sq), "{name}");
        assert_eq!(v.row_bound_sq, m.row_bound_sq, "{name}");
        assert_eq!(v.col_bound_sq, m.col_bound_sq, "{name}");
    }

    /// The whole pass on AMX gives the VNNI pass's tops and bounds.
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512vnni", cpu_has = "amx_int8")),
        ignore = "the CPU has no AVX-512 VNNI or no AMX-INT8"
    )]
    fn amx_pass_equals_the_vnni_pass() {
        assert!(
            Engine::Amx.usable(),
            "the CPU has AMX, but it is not usable"
        );
        for (name, dim, a, b) in amx_cases() {
            let v = approximate_with(&a, &b, dim, Codes::I8, Engine::Vnni).expect("in range");
            let m = approximate_with(&a, &b, dim, Codes::I8, Engine::Amx).expect("in range");
            assert_same_pass(&v, &m, &name);
        }
    }

    /// The whole pass on AVX-VNNI (its quantiser, micro-tiles and the AVX2
    /// tile updates) gives the AVX-512 VNNI pass's tops and bounds, for
    /// both code widths, on every shape of `amx_cases` (partial micro-tiles
    /// and tiles of rows and columns).
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512vnni", cpu_has = "avxvnni")),
        ignore = "the CPU lacks AVX-512 VNNI or AVX-VNNI"
    )]
    fn avx_vnni_pass_equals_the_avx512_pass() {
        assert!(Engine::Vnni.usable() && Engine::AvxVnni.usable());
        for width in WIDTHS {
            for (name, dim, a, b) in amx_cases() {
                let v = approximate_with(&a, &b, dim, width, Engine::Vnni).expect("in range");
                let y = approximate_with(&a, &b, dim, width, Engine::AvxVnni).expect("in range");
                assert_same_pass(&v, &y, &format!("{width:?} {name}"));
            }
        }
    }

    /// The plain-Rust quantiser (as run on AVX-VNNI, and uncompiled for any
    /// CPU) gives the AVX-512 quantiser's packing bit for bit: codes,
    /// accumulator starts, steps, scales, squared norms and bounds, padding
    /// included.
    #[test]
    #[cfg_attr(not(cpu_has = "avx512vnni"), ignore = "the CPU has no AVX-512 VNNI")]
    fn lane_quantiser_equals_the_avx512_one() {
        assert!(Engine::Vnni.usable());
        let same = |x: &Panels, y: &Panels, at: &str| {
            assert_eq!(x.data, y.data, "{at}");
            assert_eq!(x.init, y.init, "{at}");
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x.step), bits(&y.step), "{at}");
            assert_eq!(bits(&x.scale), bits(&y.scale), "{at}");
            assert_eq!(bits(&x.norm_sq), bits(&y.norm_sq), "{at}");
            assert_eq!((&x.norm, &x.err), (&y.norm, &y.err), "{at}");
            assert_eq!(
                (x.max_norm, x.max_err, x.max_deq),
                (y.max_norm, y.max_err, y.max_deq),
                "{at}"
            );
            assert_eq!((x.rows, x.panels, x.groups), (y.rows, y.panels, y.groups));
        };
        for (width, (name, dim, a, _)) in width_cases() {
            for unsigned in [false, width == Codes::I8] {
                let at = format!("{width:?} {name} unsigned {unsigned}");
                let wide = Panels::new(&a, dim, unsigned, width, Engine::Vnni);
                same(
                    &wide,
                    &Panels::new_lanes(&a, dim, unsigned, width, transpose_plain),
                    &at,
                );
                if Engine::AvxVnni.usable() {
                    let avx2 = Panels::new(&a, dim, unsigned, width, Engine::AvxVnni);
                    same(&wide, &avx2, &at);
                }
            }
        }
    }

    /// Prepared sets give the plain pass's tops and bounds on every engine,
    /// for both code widths.
    #[test]
    fn prepared_passes_equal_the_plain_ones() {
        let engines = Engine::ALL.into_iter().filter(|e| e.usable());
        for (engine, width) in engines.flat_map(|e| WIDTHS.map(|w| (e, w))) {
            for (name, dim, a, b) in amx_cases() {
                let pa = Prepared::new(&a, dim, width).expect("in range");
                let pb = Prepared::new(&b, dim, width).expect("in range");
                let p = approximate_prepared_with(&pa, &pb, dim, engine).expect("same codes");
                let v = approximate_with(&a, &b, dim, width, engine).expect("in range");
                assert_same_pass(&p, &v, &format!("{engine:?} {width:?} {name}"));
            }
        }
    }

    /// A row scan finds exactly the columns whose tile value is at most the
    /// limit (the same values, recomputed one row at a time); an int16
    /// column scan, the rows whose value in the pass with the sets swapped
    /// is (int8 has none).
    #[test]
    fn scans_recompute_the_tile_values() {
        let cases = engines()
            .into_iter()
            .flat_map(|e| width_cases().map(move |c| (e, c)));
        for (engine, (width, (name, dim, a, b))) in cases {
            let name = format!("{engine:?} {width:?} {name}");
            let (pa, pb) = packings(&a, &b, dim, width, engine);
            let tiles = all_tiles(&pa, &pb, engine);
            let scan = RowScan {
                a: Cow::Borrowed(&pa),
                b: Cow::Borrowed(&pb),
                engine,
            };
            let limits = |values: &[f32]| {
                let mut sorted = values.to_vec();
                sorted.sort_by(f32::total_cmp);
                [sorted[0], sorted[sorted.len() / 2], f32::INFINITY]
            };
            for (i, row) in tiles.iter().enumerate() {
                let real = (b.len() / dim) as u32;
                for limit in limits(row) {
                    let want: Vec<u32> = (0..real).filter(|&j| row[j as usize] <= limit).collect();
                    assert_eq!(scan.candidates(i, f64::from(limit)), want, "{name} row {i}");
                }
            }
            if width == Codes::I8 {
                assert!(scan.column_candidates(0, f64::INFINITY).is_none());
                continue;
            }
            let swapped = all_tiles(&pb, &pa, engine);
            for (j, column) in swapped.iter().enumerate() {
                let real = (a.len() / dim) as u32;
                for limit in limits(column) {
                    let want: Vec<u32> =
                        (0..real).filter(|&i| column[i as usize] <= limit).collect();
                    let got = scan.column_candidates(j, f64::from(limit));
                    assert_eq!(got, Some(want), "{name} column {j}");
                }
            }
        }
    }

    /// Every approximate distance is within its row's and its column's bound
    /// of the exact one, on inputs chosen to stress the quantisation, for
    /// both code widths; the tops the pass keeps are then within the bounds
    /// of the exact order statistics.
    #[test]
    fn quantised_bounds_hold_on_adversarial_inputs() {
        let cases = engines()
            .into_iter()
            .flat_map(|e| width_cases().map(move |c| (e, c)));
        for (engine, (width, (name, dim, a, b))) in cases {
            let name = format!("{engine:?} {width:?} {name}");
            let approx = approximate_with(&a, &b, dim, width, engine).expect("in range");
            let (pa, pb) = packings(&a, &b, dim, width, engine);
            let tiles = all_tiles(&pa, &pb, engine);
            let (rows_a, rows_b) = (a.len() / dim, b.len() / dim);
            let exact: Vec<Vec<f64>> = a
                .chunks_exact(dim)
                .map(|x| {
                    b.chunks_exact(dim)
                        .map(|y| exact_distance_sq(x, y))
                        .collect()
                })
                .collect();
            // int16 column scans compute the values with the sets swapped.
            let swapped = (width == Codes::I16).then(|| all_tiles(&pb, &pa, engine));
            for i in 0..rows_a {
                for j in 0..rows_b {
                    let err = (f64::from(tiles[i][j]) - exact[i][j]).abs();
                    assert!(
                        err <= approx.row_bound_sq[i] && err <= approx.col_bound_sq[j],
                        "{name} ({i}, {j}): {} vs {}",
                        tiles[i][j],
                        exact[i][j]
                    );
                    if let Some(swapped) = &swapped {
                        let err = (f64::from(swapped[j][i]) - exact[i][j]).abs();
                        assert!(err <= approx.col_bound_sq[j], "{name} swapped ({i}, {j})");
                    }
                }
                let mut sorted = exact[i].clone();
                sorted.sort_by(f64::total_cmp);
                let top = approx.rows[i];
                for k in 0..2.min(rows_b) {
                    let got = f64::from(top.value_sq[k]);
                    assert!(
                        (got - sorted[k]).abs() <= approx.row_bound_sq[i],
                        "{name} row {i}"
                    );
                }
            }
            for j in 0..rows_b {
                let mut sorted: Vec<f64> = exact.iter().map(|r| r[j]).collect();
                sorted.sort_by(f64::total_cmp);
                let got = f64::from(approx.cols.first_sq[j]);
                assert!(
                    (got - sorted[0]).abs() <= approx.col_bound_sq[j],
                    "{name} col {j}"
                );
            }
        }
    }

    /// The bounds are useful, not just valid: for unit 32-d rows the int8
    /// one stays below 0.05 and the int16 one below 1e-3 (squared distances
    /// span [0, 4]); int16's is at least 32 times smaller (its codes are 64
    /// times finer).
    #[test]
    fn quantised_bounds_are_small_for_unit_descriptors() {
        let mut rng = Pcg64::seed_from_u64(9);
        let mut unit = |n: usize| -> Vec<f32> {
            let mut v: Vec<f32> = (0..n * 32).map(|_| uniform(&mut rng)).collect();
            for row in v.chunks_exact_mut(32) {
                let s = row.iter().map(|x| x * x).sum::<f32>().sqrt();
                row.iter_mut().for_each(|x| *x /= s);
            }
            v
        };
        let (a, b) = (unit(100), unit(120));
        for engine in engines() {
            let worst = |width| {
                let approx = approximate_with(&a, &b, 32, width, engine).expect("in range");
                approx
                    .row_bound_sq
                    .iter()
                    .chain(&approx.col_bound_sq)
                    .fold(0.0f64, |m: f64, &x| m.max(x))
            };
            let (int8, int16) = (worst(Codes::I8), worst(Codes::I16));
            assert!(int8 > 0.0 && int8 < 0.05, "{int8}");
            assert!(
                int16 > 0.0 && int16 < 1e-3 && int16 * 32.0 < int8,
                "{int16}"
            );
        }
    }

    /// The scans' filters (plain, AVX2, AVX-512) keep exactly the values a
    /// plain f64 comparison keeps, also for limits between two f32 values, at f32
    /// values, beyond the f32 range, infinite or NaN, and for lengths that
    /// are not whole vectors.
    #[test]
    fn scan_filter_keeps_what_a_plain_comparison_keeps() {
        type Filter = fn(&[f32], f64, usize, &mut Vec<u32>);
        let mut filters: Vec<(&str, Filter)> = vec![("plain", keep_at_most_plain)];
        if Engine::AvxVnni.usable() {
            filters.push(("avx2", Ymm::keep_at_most));
        }
        if Engine::Vnni.usable() {
            filters.push(("avx512", Zmm::keep_at_most));
        }
        let mut rng = Pcg64::seed_from_u64(41);
        for len in [0usize, 1, 15, 16, 17, 40, 128] {
            let mut values: Vec<f32> = (0..len).map(|_| uniform(&mut rng)).collect();
            if len > 2 {
                values[1] = f32::INFINITY;
                values[2] = values[0];
            }
            let mut limits = vec![
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NAN,
                1e300,
                -1e300,
                0.0,
            ];
            for &v in values.iter().take(6) {
                let v = f64::from(v);
                limits.extend([v, v + 1e-12, v - 1e-12, v * (1.0 + 1e-9), v * (1.0 - 1e-9)]);
            }
            for (limit, (name, keep)) in limits
                .into_iter()
                .flat_map(|l| filters.iter().map(move |f| (l, f)))
            {
                let first = 37 * len;
                let mut got = vec![7u32];
                keep(&values, limit, first, &mut got);
                let mut want = vec![7u32];
                want.extend(
                    (0..len)
                        .filter(|&c| f64::from(values[c]) <= limit)
                        .map(|c| (first + c) as u32),
                );
                assert_eq!(got, want, "{name}: len {len}, limit {limit:e}");
            }
        }
    }

    /// The constants are the powers of two their docs name.
    #[test]
    fn constants_are_the_powers_of_two() {
        assert_eq!(MAX_NORM_SQ, 2f64.powi(100));
        assert_eq!(SUBNORMAL_RESULTS, 2f64.powi(-140));
        assert_eq!(TINY, 2f64.powi(-149));
        assert_eq!(UNIT, 2f64.powi(-24));
    }

    /// Where the int8 pass cannot bound its error it declines, and the
    /// caller's f32 kernel runs instead; on this CPU it runs otherwise iff
    /// the instructions are there.
    #[test]
    fn quantised_passes_decline_what_they_cannot_bound() {
        let ordinary = vec![0.5f32; 4 * 32];
        for (engine, width) in Engine::ALL.into_iter().flat_map(|e| WIDTHS.map(|w| (e, w))) {
            let run = approximate_with(&ordinary, &ordinary, 32, width, engine);
            assert_eq!(run.is_some(), engine.usable(), "{engine:?}");
        }
        for width in WIDTHS {
            let pass = |a: &[f32], b: &[f32], dim| approximate(a, b, dim, width).is_some();
            assert_eq!(pass(&ordinary, &ordinary, 32), Engine::best().is_some());
            let wide = vec![0.5f32; 2 * (MAX_DIM + 1)];
            assert!(!pass(&wide, &wide, MAX_DIM + 1));
            // Squared norms of 32e32 > 2^100.
            let huge = vec![1e16f32; 2 * 32];
            assert!(!pass(&huge, &ordinary, 32));
            assert!(!pass(&ordinary, &huge, 32));
        }
    }
}
