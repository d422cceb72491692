//! The split-bf16 first pass on Intel AMX-BF16 tiles
//! ([`crate::FirstPass::Bf16`]): f32 distances straight from the tile unit,
//! with half the int16 pass's bound.
//!
//! Each value is split into two bfloat16 numbers (8 significant bits each),
//! `x = hi + lo + δ` with `hi = bf16(x)` and `lo = bf16(x − hi)`, both
//! rounded to nearest even by `vcvtne2ps2bf16`, which (as the tile unit
//! reads its inputs) takes a subnormal value for a zero; both subtractions
//! are exact in f32, so `δ` is known exactly, and `|δ| ≤ 2⁻¹⁶ |x|` but for
//! subnormal parts. One `tdpbf16ps` multiplies a tile of
//! 16 rows × 32 bf16 of `a` by 32 bf16 × 16 columns of `b` and adds the
//! products into 16 × 16 f32 accumulators, rounding each accumulation to
//! nearest even (Intel SDM; subnormal inputs and results are flushed to
//! zero). Three of them per block,
//! `hi_a · (−2 hi_b) + lo_a · (−2 hi_b) + hi_a · (−2 lo_b)`, on accumulators
//! that start at the columns' f32 squared norms `|b|²` (a tile load with
//! stride 0), leave `|b|² − 2 (ã · b̃ − lo_a · lo_b)` (`x̃ = hi + lo`). A
//! row's order does not need its `|a|²`: the tile updates add it (in f32)
//! only where the columns' tops compare values, and to each row's top values
//! ([`Tiles::row_terms`]). Where the int16 pass spends 16 `vpdpwssd` and 4
//! conversion operations of the vector ports per 16 distances, this pass
//! spends one add: the products run in the tile unit and the vector ports
//! only update the tops.
//!
//! A tile of the pass (`TR = 24` rows × up to `TP` panels) is one block of
//! 16 rows and one of 8, their hi and lo rows loaded once per tile (four
//! tiles), each panel's hi and lo code rows once per panel (two), into two
//! accumulators: the eight tile registers of palette 1. `a` is stored row by
//! row (`[row][k]`, rows padded to whole tiles of `TR`), `b` in panels
//! (`[panel][pair of dimensions][column][2]`, the int16 codes' layout, which
//! is the pair layout the second operand wants), scaled by −2 (exact).
//!
//! Error bound (with `ã = hi_a + lo_a`, `δa = a − ã`, and likewise for
//! `b`): `a · b − (ã · b̃ − lo_a · lo_b) = δa · b + ã · δb + lo_a · lo_b`, so
//! by Cauchy–Schwarz the products miss `2 a · b` by at most
//! `2 (|δa| |b| + |ã| |δb| + |lo_a| |lo_b|)`. The tile's sums of
//! `n = 3 · 2 · ⌈dim / 2⌉ + 1` terms err by at most `γ_n` times the sum of
//! their magnitudes, `|b|² + 2 (|hi_a| |hi_b| + |lo_a| |hi_b| + |hi_a|
//! |lo_b|)` (any order, each accumulation rounded once), the f32 squared
//! norms by `γ_dim` relative, the final add by `u`, and flushed subnormals
//! by `2⁻¹²⁶` each. The parts are bounded from `|x|` alone ([`Parts`]:
//! rounding to bf16 errs by at most 2⁻⁸ relative), `|x|` from the f32 sum
//! of squares, rounded up, as for the quantised passes. For unit 32-d rows
//! the bound is about 1.6e-4, half the int16 pass's (the values themselves
//! err by under 1e-5). Rows and columns the matcher needs again are
//! re-checked with exact distances (this pass offers no scans; with this
//! bound few need one).
//!
//! Used only where the AMX int8 pass runs ([`super::amx::usable`]), the CPU
//! also reports AMX-BF16, AVX-512F/BW/VL and AVX512-BF16, rows have at most
//! 32 values (one tile row) and every squared norm is at most 2¹⁰⁰; a probe
//! multiplication checks the layout once ([`usable`]). The layouts live in
//! 64-byte aligned storage ([`Aligned`]), and matches of unprepared sets
//! split into storage each thread keeps ([`approximate_rows`]).

use std::arch::asm;
use std::sync::OnceLock;

use super::super::{
    Approx, Avx512, ColTops, EMPTY_ROW, NB, RowTop, TC, TR, TileBuf, Tiles, key_error_sq, key_mask,
    pass_core,
};
use super::amx::{self, BUF_STRIDE, LOW};
use super::{MAX_NORM_SQ, SUBNORMAL_RESULTS, TINY, UNIT};

/// The most values a row may have: one tile row of 64 bytes of bf16.
pub(crate) const MAX_DIM: usize = 32;

/// The tiles: accumulators of the 16-row and the 8-row block, hi and lo
/// rows of both blocks of `a`, hi and lo code rows of one panel of `b`.
const C_HI: u8 = 0;
const C_LO: u8 = 1;
const A_HI16: u8 = 2;
const A_LO16: u8 = 3;
const A_HI8: u8 = 4;
const A_LO8: u8 = 5;
const B_HI: u8 = 6;
const B_LO: u8 = 7;

/// The smallest positive normal f32, 2⁻¹²⁶: the most a flushed subnormal
/// product or sum loses.
const FLUSHED: f64 = 1.1754943508222875e-38;

/// Whether the split pass can run in this process (probed once): the AMX
/// int8 pass's checks, AMX-BF16, AVX-512F/BW/VL and AVX512-BF16, and one
/// multiplication with integer values (exact in bf16 and f32) against
/// plain sums.
pub(crate) fn usable() -> bool {
    static USABLE: OnceLock<bool> = OnceLock::new();
    *USABLE.get_or_init(|| {
        // AMX-BF16: CPUID.(EAX=7, ECX=0):EDX[22]; leaf 7 exists where
        // `amx::usable` holds (it checked AMX-TILE there).
        amx::usable()
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bf16")
            && std::arch::x86_64::__cpuid_count(7, 0).edx & (1 << 22) != 0
            && probe_product()
    })
}

/// 24 rows × 3 panels of small integers (exact as bf16 hi parts, no lo
/// parts), whose distances are exact in f32, against plain sums.
fn probe_product() -> bool {
    let dim = 31;
    let value = |i: usize, salt: usize| ((i * salt) % 13) as f32 - 6.0;
    let a: Vec<f32> = (0..TR * dim).map(|i| value(i, 7)).collect();
    let b: Vec<f32> = (0..3 * NB * dim).map(|i| value(i, 5)).collect();
    let (mut sa, mut sb) = (Split::empty(), Split::empty());
    // SAFETY: `amx::usable` (checked by the caller) requires AVX-512F/BW/VL.
    unsafe {
        sa.refill_avx512(&a, dim, false);
        sb.refill_avx512(&b, dim, true);
    }
    let mut buf: TileBuf = [[0.0; TC]; TR];
    {
        let config = palette(sa.pairs);
        // SAFETY: AMX-TILE is usable (checked by the caller), and so
        // AMX-BF16 (checked just before) and AVX-512F.
        let loaded = unsafe { config.load() };
        let mut tiles = SplitTiles {
            a: &sa,
            b: &sb,
            _tiles: &loaded,
        };
        tiles.fill(0, TR, 0, 3, &mut buf);
    }
    // The tiles hold `|b|² − 2 a · b`.
    (0..TR).all(|r| {
        (0..3 * NB).all(|j| {
            let (x, y) = (&a[r * dim..(r + 1) * dim], &b[j * dim..(j + 1) * dim]);
            let exact: f32 = (0..dim).map(|k| y[k] * y[k] - 2.0 * x[k] * y[k]).sum();
            buf[r][j] == exact
        })
    })
}

/// One set split into bf16 pairs, row by row (the layout of `a`) and, for
/// `b`, in panels scaled by −2, with the f32 squared norms (padded to whole
/// panels) and their largest value.
pub(crate) struct Split {
    rows: usize,
    panels: usize,
    /// bf16 pairs per row, `⌈dim / 2⌉`.
    pairs: usize,
    /// `[row][2 · pairs]` bits of `hi` and of `lo`, zero past `dim` and
    /// past the rows (up to whole tiles of `TR` and whole panels).
    row_hi: Aligned<u16>,
    row_lo: Aligned<u16>,
    /// `[panel][pair][column]` words of two bf16 (the even dimension in the
    /// low half) of `−2 · hi` and `−2 · lo`; empty when not built as `b`.
    panel_hi: Aligned<u32>,
    panel_lo: Aligned<u32>,
    /// The f32 squared norm of each row (`+∞` past the rows).
    norm_sq: Aligned<f32>,
    /// The largest of them (0 without rows).
    max_norm_sq: f32,
    /// Upper bounds on the rows' norms from `norm_sq` (`+∞` past the rows).
    norm: Vec<f64>,
}

/// 64 bytes of storage on a 64-byte boundary.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
struct Line([u8; 64]);

/// The value types of [`Aligned`]: every bit pattern is a value, and the
/// size divides 64.
trait Plain: Copy {}
impl Plain for u16 {}
impl Plain for u32 {}
impl Plain for f32 {}

/// Values whose first one is 64-byte aligned, so that the tile rows read
/// from them (64 bytes, at multiples of 64) never straddle two cache lines
/// (a `Vec` from the allocator is aligned to 16 bytes: misaligned tile
/// loads made the pass about a quarter slower).
struct Aligned<T: Plain> {
    lines: Vec<Line>,
    len: usize,
    value: std::marker::PhantomData<T>,
}

impl<T: Plain> Aligned<T> {
    fn new() -> Self {
        Self {
            lines: Vec::new(),
            len: 0,
            value: std::marker::PhantomData,
        }
    }

    /// `len` values: the first ones kept, any new ones `value`.
    fn resize(&mut self, len: usize, value: T) {
        let old = self.len.min(len);
        self.lines
            .resize((len * std::mem::size_of::<T>()).div_ceil(64), Line([0; 64]));
        self.len = len;
        self[old..].fill(value);
    }

    /// `len` values, every one `value`.
    fn reset(&mut self, len: usize, value: T) {
        self.len = 0;
        self.resize(len, value);
    }
}

impl<T: Plain> std::ops::Deref for Aligned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: the lines hold at least `len` values of `T` (whose size
        // divides 64, and whose alignment divides the lines'), every bit
        // pattern is a `T` (`Plain`), and the lines are initialised.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr().cast(), self.len) }
    }
}

impl<T: Plain> std::ops::DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and the lines are borrowed mutably.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr().cast(), self.len) }
    }
}

/// bf16's unit roundoff, 2⁻⁸ (8 significant bits).
const BF16_UNIT: f64 = 1.0 / 256.0;

/// Bounds on the parts of a row whose norm is at most `norm`, in `dim`
/// dimensions (see the module docs): `|hi| ≤ (1 + v) N`, `|lo| ≤ v (1 + v)
/// N` and `|δ| ≤ v² N + √dim · 2⁻¹²⁵` with `v = 2⁻⁸` (rounding to nearest
/// bf16 errs by at most `v` relative; a flushed part is below 2⁻¹²⁶ with
/// its error).
#[derive(Clone, Copy)]
struct Parts {
    norm: f64,
    hi: f64,
    lo: f64,
    err: f64,
}

impl Parts {
    #[inline(always)]
    fn of(norm: f64, dim: usize) -> Self {
        let v = BF16_UNIT;
        Self {
            norm,
            hi: (1.0 + v) * norm,
            lo: v * (1.0 + v) * norm,
            err: v * v * norm + (dim as f64).sqrt() * 2.0 * FLUSHED,
        }
    }
}

/// An upper bound on the root of the exact sum of squares whose f32 sum
/// (any order, FMA or not) over `dim` terms is `sum`, as the quantisers'.
#[inline(always)]
fn norm_bound(sum: f32, dim: usize) -> f64 {
    let s = (f64::from(sum) + dim as f64 * TINY) * (1.0 + 2.0 * (dim as f64 + 2.0) * UNIT);
    s.sqrt() * (1.0 + 1e-15)
}

/// The f32 bits of `x` rounded to the nearest bf16 (ties to even; the low
/// 16 bits zero), as `vcvtne2ps2bf16` rounds: a subnormal `x` gives a zero
/// of its sign (as the tile unit reads subnormals; a normal `x` rounds to a
/// normal bf16); `x` finite and below 2¹²⁷ in magnitude.
#[inline(always)]
fn bf16_round(x: f32) -> u32 {
    let bits = x.to_bits();
    if bits & 0x7f80_0000 == 0 {
        bits & 0x8000_0000
    } else {
        bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) & 0xffff_0000
    }
}

/// `x` split into the f32 bits of `hi` and of `lo`, `x = hi + lo + δ`
/// (both subtractions exact, see the module docs).
#[inline(always)]
fn split(x: f32) -> (u32, u32) {
    let hi = bf16_round(x);
    (hi, bf16_round(x - f32::from_bits(hi)))
}

/// [`split`] of 32 values, the bits of their `hi` and `lo` parts into `hi`
/// and `lo`: `vcvtne2ps2bf16` rounds as [`bf16_round`] does (tested), 32
/// values per instruction.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
fn split32(x: &[f32; 32], hi: &mut [u16], lo: &mut [u16]) {
    use std::arch::x86_64::*;
    assert!(hi.len() == 32 && lo.len() == 32, "32 parts");
    // The f32 values of 16 bf16.
    let widen =
        |half: __m256i| _mm512_castsi512_ps(_mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(half)));
    // SAFETY: 16 values at 0 and 16 of `x`, 32 parts stored into `hi` and
    // `lo` (lengths checked above).
    unsafe {
        let (x0, x1) = (
            _mm512_loadu_ps(x.as_ptr()),
            _mm512_loadu_ps(x.as_ptr().add(16)),
        );
        let h: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(x1, x0));
        let (r0, r1) = (
            _mm512_sub_ps(x0, widen(_mm512_extracti64x4_epi64::<0>(h))),
            _mm512_sub_ps(x1, widen(_mm512_extracti64x4_epi64::<1>(h))),
        );
        let l: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(r1, r0));
        _mm512_storeu_si512(hi.as_mut_ptr().cast(), h);
        _mm512_storeu_si512(lo.as_mut_ptr().cast(), l);
    }
}

impl Split {
    /// Splits the `rows × dim` values of `data` (`1 ≤ dim ≤ MAX_DIM`), also
    /// laid out for `b` when `as_b`. Needs [`usable`].
    pub(crate) fn new(data: &[f32], dim: usize, as_b: bool) -> Self {
        let mut split = Self::empty();
        split.refill(data, dim, as_b);
        split
    }

    /// No rows, no storage.
    pub(crate) fn empty() -> Self {
        Self {
            rows: 0,
            panels: 0,
            pairs: 0,
            row_hi: Aligned::new(),
            row_lo: Aligned::new(),
            panel_hi: Aligned::new(),
            panel_lo: Aligned::new(),
            norm_sq: Aligned::new(),
            max_norm_sq: 0.0,
            norm: Vec::new(),
        }
    }

    /// [`Split::new`] into this split's storage (no new allocation once it
    /// is large enough).
    pub(crate) fn refill(&mut self, data: &[f32], dim: usize, as_b: bool) {
        assert!(usable(), "the split pass where it does not run");
        // SAFETY: AVX-512F/BW/VL were detected (`usable`).
        unsafe { self.refill_avx512(data, dim, as_b) }
    }

    /// [`Split::refill`]: one loop over the values (which the compiler
    /// vectorises), the squared norms row by row with 16-lane sums, and the
    /// panels gathered from the rows.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    fn refill_avx512(&mut self, data: &[f32], dim: usize, as_b: bool) {
        use std::arch::x86_64::*;
        assert!((1..=MAX_DIM).contains(&dim), "split rows of 1 to 32 values");
        let rows = data.len() / dim;
        let panels = rows.div_ceil(NB);
        let pairs = dim.div_ceil(2);
        let k = 2 * pairs;
        (self.rows, self.panels, self.pairs) = (rows, panels, pairs);
        // Whole tiles of `a` and whole panels of `b`.
        let padded = (rows.div_ceil(TR) * TR).max(panels * NB);
        if k == dim {
            // Rows without padding: the layout is `data`'s own order, and
            // only the padding rows need zeros.
            for v in [&mut self.row_hi, &mut self.row_lo] {
                v.resize(padded * k, 0);
                v[data.len()..].fill(0);
            }
            let whole = data.len() / 32 * 32;
            for (at, src) in data[..whole].chunks_exact(32).enumerate() {
                let (hi, lo) = (
                    &mut self.row_hi[32 * at..32 * (at + 1)],
                    &mut self.row_lo[32 * at..32 * (at + 1)],
                );
                split32(src.try_into().expect("32 values"), hi, lo);
            }
            let rest = whole..data.len();
            let (hi, lo) = (
                &mut self.row_hi[rest.clone()],
                &mut self.row_lo[rest.clone()],
            );
            for ((&x, h), l) in data[rest].iter().zip(hi).zip(lo) {
                let (xh, xl) = split(x);
                (*h, *l) = ((xh >> 16) as u16, (xl >> 16) as u16);
            }
        } else {
            self.row_hi.reset(padded * k, 0);
            self.row_lo.reset(padded * k, 0);
            let (hi, lo) = (
                self.row_hi.chunks_exact_mut(k),
                self.row_lo.chunks_exact_mut(k),
            );
            for (src, (hi, lo)) in data.chunks_exact(dim).zip(hi.zip(lo)) {
                for ((&x, h), l) in src.iter().zip(hi.iter_mut()).zip(lo.iter_mut()) {
                    let (xh, xl) = split(x);
                    (*h, *l) = ((xh >> 16) as u16, (xl >> 16) as u16);
                }
            }
        }
        self.norm_sq.reset(panels * NB, f32::INFINITY);
        let mut max_norm_sq = 0.0f32;
        let halves = [
            ((1u32 << dim.min(NB)) - 1) as __mmask16,
            ((1u32 << dim.saturating_sub(NB)) - 1) as __mmask16,
        ];
        for (row, n) in data.chunks_exact(dim).zip(self.norm_sq.iter_mut()) {
            // SAFETY: lanes below min(16, dim) of the first load and below
            // dim − 16 of the second read the row; the rest are masked off
            // and not read.
            let sum = unsafe {
                let x0 = _mm512_maskz_loadu_ps(halves[0], row.as_ptr());
                let x1 = _mm512_maskz_loadu_ps(halves[1], row.as_ptr().add(NB.min(dim)));
                _mm512_reduce_add_ps(_mm512_fmadd_ps(x1, x1, _mm512_mul_ps(x0, x0)))
            };
            *n = sum;
            max_norm_sq = if max_norm_sq < sum { sum } else { max_norm_sq };
        }
        self.max_norm_sq = max_norm_sq;
        // Every word of the panels is written below.
        let panel_len = if as_b { panels * pairs * NB } else { 0 };
        self.panel_hi.resize(panel_len, 0);
        self.panel_lo.resize(panel_len, 0);
        // Column c of panel p, pair t: the word at u16 index
        // (16p + c) · k + 2t of the rows, gathered 16 columns at a time.
        let columns = _mm512_mullo_epi32(
            _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
            _mm512_set1_epi32(k as i32),
        );
        let (sign, one) = (
            _mm512_set1_epi16(0x8000u16 as i16),
            _mm512_set1_epi16(0x0080),
        );
        for (rows, panel) in [
            (&self.row_hi, &mut self.panel_hi),
            (&self.row_lo, &mut self.panel_lo),
        ] {
            for (p, out) in panel.chunks_exact_mut(pairs * NB).enumerate() {
                for (t, out) in out.chunks_exact_mut(NB).enumerate() {
                    let first = (p * NB * k + 2 * t) as i32;
                    // SAFETY: the 16 words read lie in rows 16p .. 16p + 16
                    // (`padded ≥ panels · NB` rows of k ≥ 2t + 2 values);
                    // the store writes the 16 words of `out`.
                    unsafe {
                        let idx = _mm512_add_epi32(columns, _mm512_set1_epi32(first));
                        let v = _mm512_i32gather_epi32::<2>(idx, rows.as_ptr().cast());
                        // −2 · v per half: flip the sign, add one to the
                        // exponent; zeros (of either sign) give +0.
                        let live = _mm512_test_epi16_mask(v, _mm512_set1_epi16(0x7fff));
                        let w = _mm512_maskz_add_epi16(live, _mm512_xor_si512(v, sign), one);
                        _mm512_storeu_si512(out.as_mut_ptr().cast(), w);
                    }
                }
            }
        }
        self.norm.clear();
        self.norm
            .extend(self.norm_sq.iter().map(|&n| norm_bound(n, dim)));
    }

    /// Whether every squared norm is small enough for the pass (2¹⁰⁰, as
    /// for the quantised passes, with head room for `hi + lo`).
    pub(crate) fn in_range(&self) -> bool {
        f64::from(self.max_norm_sq) <= MAX_NORM_SQ / 2.0
    }

    /// Whether `a` (as `a`) and `b` (as `b`) can be multiplied.
    fn fits(a: &Self, b: &Self) -> bool {
        !b.panel_hi.is_empty() && a.pairs == b.pairs
    }
}

/// The palette for rows of `pairs` bf16 pairs (the tiles of the module
/// docs).
fn palette(pairs: usize) -> amx::Palette {
    amx::Palette::new(&[
        (C_HI, NB, NB * 4),
        (C_LO, LOW, NB * 4),
        (A_HI16, NB, pairs * 4),
        (A_LO16, NB, pairs * 4),
        (A_HI8, LOW, pairs * 4),
        (A_LO8, LOW, pairs * 4),
        (B_HI, pairs, NB * 4),
        (B_LO, pairs, NB * 4),
    ])
}

/// The split tiles for [`pass_core`]; the tiles must be configured for
/// `a.pairs` on the calling thread for as long as it fills.
struct SplitTiles<'a> {
    a: &'a Split,
    b: &'a Split,
    _tiles: &'a amx::Configured<'a>,
}

impl Tiles for SplitTiles<'_> {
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
        let (a, b) = (self.a, self.b);
        let k = 2 * a.pairs;
        let panel_len = b.pairs * NB;
        assert!(
            Split::fits(a, b)
                && a.row_hi.len() >= (r0 + TR) * k
                && a.row_lo.len() == a.row_hi.len()
                && b.panel_hi.len() >= (p0 + np) * panel_len
                && b.panel_lo.len() == b.panel_hi.len()
                && b.norm_sq.len() >= (p0 + np) * NB
                && np * NB <= TC
                && live <= TR,
            "split tile shapes"
        );
        let lower = live > NB;
        let stride_a = k * 2;
        let (hi, lo) = (a.row_hi[r0 * k..].as_ptr(), a.row_lo[r0 * k..].as_ptr());
        let out_hi = buf[0].as_mut_ptr();
        let out_lo = buf[NB].as_mut_ptr();
        // SAFETY: the tiles are configured for rows of `pairs` pairs (the
        // guard lives as long as `self`); rows r0 .. r0 + TR of `a`'s
        // layouts, the code rows of panels p0 .. p0 + np and their 16
        // squared norms exist (checked above); the stores write 16 and 8
        // rows of 64 bytes at columns 16q < TC of the buffer's rows 0 and
        // 16.
        unsafe {
            asm!(
                "tileloadd tmm2, [{h} + {s}*1]",
                "tileloadd tmm3, [{l} + {s}*1]",
                h = in(reg) hi,
                l = in(reg) lo,
                s = in(reg) stride_a,
                options(nostack),
            );
            if lower {
                asm!(
                    "tileloadd tmm4, [{h} + {s}*1]",
                    "tileloadd tmm5, [{l} + {s}*1]",
                    h = in(reg) hi.add(NB * k),
                    l = in(reg) lo.add(NB * k),
                    s = in(reg) stride_a,
                    options(nostack),
                );
            }
            for q in 0..np {
                let p = p0 + q;
                let norms = b.norm_sq[p * NB..].as_ptr();
                let codes_hi = b.panel_hi[p * panel_len..].as_ptr();
                let codes_lo = b.panel_lo[p * panel_len..].as_ptr();
                asm!(
                    "tileloadd tmm0, [{n} + {zero}*1]",
                    "tileloadd tmm6, [{h} + {s}*1]",
                    "tileloadd tmm7, [{l} + {s}*1]",
                    "tdpbf16ps tmm0, tmm2, tmm6",
                    "tdpbf16ps tmm0, tmm3, tmm6",
                    "tdpbf16ps tmm0, tmm2, tmm7",
                    "tilestored [{o} + {os}*1], tmm0",
                    n = in(reg) norms,
                    zero = in(reg) 0usize,
                    h = in(reg) codes_hi,
                    l = in(reg) codes_lo,
                    s = in(reg) NB * 4,
                    o = in(reg) out_hi.add(q * NB),
                    os = in(reg) BUF_STRIDE,
                    options(nostack),
                );
                if lower {
                    // The 8-row block with the same panel rows.
                    asm!(
                        "tileloadd tmm1, [{n} + {zero}*1]",
                        "tdpbf16ps tmm1, tmm4, tmm6",
                        "tdpbf16ps tmm1, tmm5, tmm6",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tilestored [{o} + {os}*1], tmm1",
                        n = in(reg) norms,
                        zero = in(reg) 0usize,
                        o = in(reg) out_lo.add(q * NB),
                        os = in(reg) BUF_STRIDE,
                        options(nostack),
                    );
                }
            }
        }
    }

    /// The accumulators hold `|b|² − 2 (ã · b̃ − lo_a · lo_b)`: each row's
    /// `|a|²` is added for the columns' tops and the row's own.
    #[inline(always)]
    fn row_terms(&self, r0: usize, live: usize) -> Option<&[f32]> {
        Some(&self.a.norm_sq[r0..r0 + live])
    }
}

/// The split pass over `a` (split as `a`) and `b` (as `b`), with its
/// per-row and per-column bounds; `None` where [`Split::fits`] fails, a
/// squared norm exceeds 2¹⁰⁰ or `b` has more than 2²⁰ panels.
pub(crate) fn approximate(a: &Split, b: &Split, dim: usize) -> Option<Approx<'static>> {
    let low_mask = key_mask(b.panels)?;
    if !Split::fits(a, b) || !usable() {
        return None;
    }
    if !(a.in_range() && b.in_range()) {
        return None;
    }
    let mut rows = vec![EMPTY_ROW; a.rows];
    let mut cols = ColTops::new(b.rows);
    // SAFETY: `usable` (checked above) requires AMX-BF16 and AVX-512F/BW/VL.
    unsafe { run(a, b, &mut rows, &mut cols) };
    // SAFETY: as above.
    let (row_bound_sq, col_bound_sq) = unsafe { bounds(a, b, dim, low_mask) };
    Some(Approx {
        rows,
        cols,
        row_bound_sq,
        col_bound_sq,
        scan: None,
    })
}

/// The bounds on the values of each row of `a` (keys included) and each
/// column (row of `b`): the analysis of the module docs with `b`'s largest
/// parts for rows and `a`'s for columns. Compiled for AVX-512 so that the
/// loops vectorise.
#[target_feature(enable = "avx512f")]
fn bounds(a: &Split, b: &Split, dim: usize, low_mask: u32) -> (Vec<f64>, Vec<f64>) {
    let error = Error::new(a.pairs, dim);
    let parts = |norm_sq: f32| Parts::of(norm_bound(norm_sq, dim), dim);
    let (max_a, max_b) = (parts(a.max_norm_sq), parts(b.max_norm_sq));
    let key = key_error_sq(
        low_mask,
        a.max_norm_sq,
        b.max_norm_sq,
        error.bound(max_a, max_b),
    );
    // Plain loops over preallocated values, which the compiler vectorises
    // (it keeps a closure in `map` out of line here).
    let mut rows = vec![0.0; a.rows];
    for (out, &n) in rows.iter_mut().zip(&a.norm[..a.rows]) {
        *out = error.bound(Parts::of(n, dim), max_b) + key;
    }
    let mut cols = vec![0.0; b.rows];
    for (out, &n) in cols.iter_mut().zip(&b.norm[..b.rows]) {
        *out = error.bound(max_a, Parts::of(n, dim));
    }
    (rows, cols)
}

/// The constants of the error analysis (see the module docs) for rows of
/// `pairs` bf16 pairs in `dim` dimensions.
struct Error {
    /// γ of the tile's accumulations, of the norms' sums and of the final
    /// add, doubled for head room.
    relative: f64,
    /// Flushed subnormal products and sums, and subnormal results.
    flushed: f64,
}

impl Error {
    fn new(pairs: usize, dim: usize) -> Self {
        let terms = (3 * 2 * pairs + 1) as f64;
        Self {
            relative: 2.0 * (terms + dim as f64 + 4.0) * UNIT,
            flushed: (2.0 * terms + 4.0) * FLUSHED + SUBNORMAL_RESULTS,
        }
    }

    /// The bound on the value of a row of `a` with parts `x` and a row of
    /// `b` with parts `y`.
    #[inline(always)]
    fn bound(&self, x: Parts, y: Parts) -> f64 {
        let products = x.hi * y.hi + x.lo * y.hi + x.hi * y.lo;
        2.0 * (x.err * y.norm + (x.norm + x.err) * y.err + x.lo * y.lo)
            + self.relative * (x.norm * x.norm + y.norm * y.norm + 2.0 * products)
            + self.flushed
    }
}

/// [`approximate`] on row-major sets, split into storage this thread keeps
/// for its next call (a pass on two 500-row sets splits about 130 KiB, which
/// the allocator would otherwise hand back to the system and fault in
/// again each time).
pub(crate) fn approximate_rows(a: &[f32], b: &[f32], dim: usize) -> Option<Approx<'static>> {
    thread_local! {
        static SPLITS: std::cell::RefCell<(Split, Split)> =
            std::cell::RefCell::new((Split::empty(), Split::empty()));
    }
    SPLITS.with(|splits| {
        let (sa, sb) = &mut *splits.borrow_mut();
        sa.refill(a, dim, false);
        sb.refill(b, dim, true);
        approximate(sa, sb, dim)
    })
}

/// [`pass_core`] on the split tiles with the AVX-512 tile updates.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
fn run(a: &Split, b: &Split, rows: &mut [RowTop], cols: &mut ColTops) {
    let config = palette(a.pairs);
    // SAFETY: the pass is usable (the caller checked), so AMX-TILE is.
    let loaded = unsafe { config.load() };
    let mut tiles = SplitTiles {
        a,
        b,
        _tiles: &loaded,
    };
    pass_core::<_, Avx512>(&mut tiles, rows, cols);
}

#[cfg(test)]
mod tests {
    use super::super::super::{TP, quantisation_stress};
    use super::*;
    use crate::exact_distance_sq;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// Values whose split is worth checking: random magnitudes across the
    /// f32 range, powers of two and their neighbours, halfway cases of the
    /// bf16 rounding, tiny and subnormal values, zeros.
    fn values() -> Vec<f32> {
        let mut rng = Pcg64::seed_from_u64(31);
        let mut out: Vec<f32> = (0..20_000)
            .map(|_| {
                let m = (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
                m * 2f32.powi((rng.next_u32() % 200) as i32 - 140)
            })
            .collect();
        for e in -149..60 {
            let p = 2f32.powi(e);
            out.extend([p, -p, p.next_up(), p.next_down(), 1.5 * p]);
        }
        // Ties: the bit below the bf16 mantissa set, odd and even bf16.
        for base in [0x3f80_0000u32, 0x3f81_0000, 0x0080_0000, 0x0081_0000] {
            out.extend([base | 0x8000, base | 0x7fff, base | 0x8001].map(f32::from_bits));
        }
        out.extend([0.0, -0.0, f32::MIN_POSITIVE, 1e-39, -1e-39]);
        out
    }

    /// `x = hi + lo + δ` exactly, `hi` and `lo` are normal bf16 or zero,
    /// and the parts obey the bounds of [`Parts`] (per component).
    #[test]
    fn split_parts_add_up_and_obey_their_bounds() {
        let v = BF16_UNIT;
        for x in values() {
            let (hi, lo) = split(x);
            for part in [hi, lo] {
                assert_eq!(part & 0xffff, 0, "{x:e}: not a bf16");
                let exponent = part & 0x7f80_0000;
                assert!(
                    part << 1 == 0 || exponent != 0,
                    "{x:e}: subnormal part kept"
                );
            }
            let (h, l) = (f64::from(f32::from_bits(hi)), f64::from(f32::from_bits(lo)));
            let x64 = f64::from(x);
            let delta = x64 - h - l;
            // hi + lo + δ = x holds in f64 by construction; what matters is
            // that δ is what f32 arithmetic gave (the subtractions exact).
            let rest = x - f32::from_bits(hi);
            assert_eq!(f64::from(rest), x64 - h, "{x:e}: x − hi rounded");
            assert_eq!(f64::from(rest - f32::from_bits(lo)), delta, "{x:e}");
            let a = x64.abs();
            assert!(h.abs() <= (1.0 + v) * a, "{x:e}: hi");
            assert!(l.abs() <= v * (1.0 + v) * a + FLUSHED, "{x:e}: lo");
            assert!(delta.abs() <= v * v * a + 2.0 * FLUSHED, "{x:e}: δ");
        }
    }

    /// The 32-value split gives the scalar one's bits, on every test value
    /// (halfway cases, subnormals, signed zeros included).
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512bf16", cpu_has = "amx_bf16")),
        ignore = "the CPU has no AVX512-BF16 or no AMX-BF16"
    )]
    fn split32_equals_the_scalar_split() {
        assert!(
            usable(),
            "the CPU has AMX-BF16, but the split pass is not usable"
        );
        let mut v = values();
        v.resize(v.len().div_ceil(32) * 32, 0.5);
        for x in v.chunks_exact(32) {
            let (mut hi, mut lo) = ([0u16; 32], [0u16; 32]);
            // SAFETY: `usable` requires AVX-512F/BW and AVX512-BF16.
            unsafe { split32(x.try_into().expect("32"), &mut hi, &mut lo) };
            for (k, &y) in x.iter().enumerate() {
                let (h, l) = split(y);
                assert_eq!(
                    (u32::from(hi[k]) << 16, u32::from(lo[k]) << 16),
                    (h, l),
                    "{y:e}"
                );
            }
        }
    }

    /// Every distance the tiles of a pass of `a` against `b` hold.
    fn all_values(a: &Split, b: &Split) -> Vec<Vec<f32>> {
        let config = palette(a.pairs);
        assert!(usable());
        // SAFETY: usable (asserted just above).
        let loaded = unsafe { config.load() };
        let mut tiles = SplitTiles {
            a,
            b,
            _tiles: &loaded,
        };
        let mut out = vec![vec![0.0; b.rows]; a.rows];
        for r0 in (0..a.rows).step_by(TR) {
            let live = TR.min(a.rows - r0);
            for p0 in (0..b.panels).step_by(TP) {
                let np = TP.min(b.panels - p0);
                let mut buf: TileBuf = [[f32::NAN; TC]; TR];
                tiles.fill(r0, live, p0, np, &mut buf);
                // With each row's |a|² added, as the pass adds it.
                for r in 0..live {
                    for c in 0..(np * NB).min(b.rows - p0 * NB) {
                        out[r0 + r][p0 * NB + c] = buf[r][c] + a.norm_sq[r0 + r];
                    }
                }
            }
        }
        out
    }

    /// Unit rows in `dim` dimensions, every other row of `b` a noisy copy of
    /// a row of `a`.
    fn unit_sets(seed: u64, ra: usize, rb: usize, dim: usize) -> (Vec<f32>, Vec<f32>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut uniform = move || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
        let mut unit = |row: &mut [f32]| {
            let n = row.iter().map(|x| x * x).sum::<f32>().sqrt();
            row.iter_mut().for_each(|x| *x /= n);
        };
        let mut a: Vec<f32> = (0..ra * dim).map(|_| uniform()).collect();
        a.chunks_exact_mut(dim).for_each(&mut unit);
        let mut b: Vec<f32> = (0..rb * dim)
            .map(|i| {
                let (r, k) = (i / dim, i % dim);
                if r % 2 == 0 {
                    a[(r * 7 % ra) * dim + k] + 1e-3 * uniform()
                } else {
                    uniform()
                }
            })
            .collect();
        b.chunks_exact_mut(dim).for_each(&mut unit);
        (a, b)
    }

    /// Every value of every tile is within its row's and its column's bound
    /// of the exact squared distance, and the tops the pass keeps are
    /// within the bounds of the exact order statistics: on the stress sets
    /// of at most 32 dimensions and on unit rows with near copies (odd row
    /// counts, partial panels and tiles of 16 rows or fewer).
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512bf16", cpu_has = "amx_bf16")),
        ignore = "the CPU has no AVX512-BF16 or no AMX-BF16"
    )]
    fn split_bounds_hold_on_adversarial_inputs() {
        assert!(
            usable(),
            "the CPU has AMX-BF16, but the split pass is not usable"
        );
        let mut cases: Vec<(String, usize, Vec<f32>, Vec<f32>)> = quantisation_stress()
            .into_iter()
            .filter(|&(_, dim, _, _)| dim <= MAX_DIM)
            .map(|(name, dim, a, b)| (name.to_string(), dim, a, b))
            .collect();
        for (seed, ra, rb, dim) in [
            (1, 37, 45, 32),
            (2, 13, 300, 32),
            (3, 50, 17, 31),
            (4, 70, 90, 2),
        ] {
            let (a, b) = unit_sets(seed, ra, rb, dim);
            cases.push((format!("unit {ra}×{rb}×{dim}"), dim, a, b));
        }
        for (name, dim, a, b) in cases {
            let (sa, sb) = (Split::new(&a, dim, false), Split::new(&b, dim, true));
            let approx = approximate(&sa, &sb, dim).expect("in range");
            let values = all_values(&sa, &sb);
            let exact: Vec<Vec<f64>> = a
                .chunks_exact(dim)
                .map(|x| {
                    b.chunks_exact(dim)
                        .map(|y| exact_distance_sq(x, y))
                        .collect()
                })
                .collect();
            let (rows_a, rows_b) = (a.len() / dim, b.len() / dim);
            for i in 0..rows_a {
                for j in 0..rows_b {
                    let err = (f64::from(values[i][j]) - exact[i][j]).abs();
                    assert!(
                        err <= approx.row_bound_sq[i] && err <= approx.col_bound_sq[j],
                        "{name} ({i}, {j}): {} vs {}",
                        values[i][j],
                        exact[i][j]
                    );
                }
                let mut sorted = exact[i].clone();
                sorted.sort_by(f64::total_cmp);
                for k in 0..2.min(rows_b) {
                    let got = f64::from(approx.rows[i].value_sq[k]);
                    assert!(
                        (got - sorted[k]).abs() <= approx.row_bound_sq[i],
                        "{name} row {i}"
                    );
                }
            }
            for j in 0..rows_b {
                let best = exact.iter().map(|r| r[j]).fold(f64::INFINITY, f64::min);
                let got = f64::from(approx.cols.first_sq[j]);
                assert!(
                    (got - best).abs() <= approx.col_bound_sq[j],
                    "{name} col {j}"
                );
            }
        }
    }

    /// The bound is useful: below 2e-4 for unit 32-d rows (squared
    /// distances span [0, 4]), under half the int16 pass's, and the pass
    /// is no looser than that on them (its values are at least that close,
    /// which the test above shows for every value).
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512bf16", cpu_has = "amx_bf16")),
        ignore = "the CPU has no AVX512-BF16 or no AMX-BF16"
    )]
    fn split_bound_is_small_for_unit_descriptors() {
        assert!(
            usable(),
            "the CPU has AMX-BF16, but the split pass is not usable"
        );
        let (a, b) = unit_sets(9, 100, 120, 32);
        let (sa, sb) = (Split::new(&a, 32, false), Split::new(&b, 32, true));
        let approx = approximate(&sa, &sb, 32).expect("in range");
        let worst = approx
            .row_bound_sq
            .iter()
            .chain(&approx.col_bound_sq)
            .fold(0.0f64, |m, &x| m.max(x));
        let int16 = super::super::approximate(&a, &b, 32, super::super::Codes::I16)
            .expect("VNNI runs where AMX does")
            .row_bound_sq
            .iter()
            .fold(0.0f64, |m, &x| m.max(x));
        assert!(
            worst > 0.0 && worst < 2e-4 && 2.0 * worst < int16,
            "{worst} vs {int16}"
        );
    }

    /// The layouts: rows hold the bits of `hi` and `lo` in order (zero past
    /// `dim` and the rows), panels the words of `−2 · hi` and `−2 · lo` of
    /// column `c` at `[pair][c]`.
    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512bf16", cpu_has = "amx_bf16")),
        ignore = "the CPU has no AVX512-BF16 or no AMX-BF16"
    )]
    fn split_layouts_hold_the_parts() {
        assert!(
            usable(),
            "the CPU has AMX-BF16, but the split pass is not usable"
        );
        for dim in [32, 31, 5, 1] {
            let (a, _) = unit_sets(5, 21, 0, dim);
            let s = Split::new(&a, dim, true);
            let k = 2 * s.pairs;
            for (i, row) in a.chunks_exact(dim).enumerate() {
                for kk in 0..k {
                    let (hi, lo) = row.get(kk).map_or((0, 0), |&x| split(x));
                    assert_eq!(u32::from(s.row_hi[i * k + kk]) << 16, hi);
                    assert_eq!(u32::from(s.row_lo[i * k + kk]) << 16, lo);
                    let word = s.panel_hi[((i / NB) * s.pairs + kk / 2) * NB + i % NB];
                    let half = f32::from_bits((word >> (16 * (kk % 2))) << 16);
                    assert_eq!(half, -2.0 * f32::from_bits(hi), "dim {dim} ({i}, {kk})");
                    let word = s.panel_lo[((i / NB) * s.pairs + kk / 2) * NB + i % NB];
                    let half = f32::from_bits((word >> (16 * (kk % 2))) << 16);
                    assert_eq!(half, -2.0 * f32::from_bits(lo), "dim {dim} ({i}, {kk})");
                }
            }
            assert!(s.row_hi[a.len() / dim * k..].iter().all(|&h| h == 0));
            for c in a.len() / dim..s.panels * NB {
                for t in 0..s.pairs {
                    assert_eq!(s.panel_hi[((c / NB) * s.pairs + t) * NB + c % NB], 0);
                }
            }
        }
    }
}
