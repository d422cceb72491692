//! The per-pair vote over all N² poses (Eq. 4.3) and the similarity
//! (Eq. 4.5) with its log-odds.
//!
//! In the table's `[Z][R][E]` layout (see `LutTable`) a correspondence
//! `(A_i, A_j, Z)` adds to pose `(Φ, Θ)` the entry at row
//! `R = (Φ − A_i) mod N` and column `E = (Θ + D) mod N`, `D = (A_j − A_i)
//! mod N`: its whole contribution is slab `Z` shifted cyclically by `A_i`
//! rows and `D` columns, so every correspondence reads its slab once, row
//! `R` going into grid row `Φ = (R + A_i) mod N`, rotated by `D`.
//!
//! Departure from a float accumulator, for speed: the table holds `log h` as
//! 8-bit costs (see `LutTable`), and a block of up to 257 correspondences is
//! summed in 16-bit integers (`255 · 257 = 65535`, so they cannot overflow;
//! N² of them, 32 KiB for N = 128, fit L1), then subtracted from 32-bit
//! level sums. The sums are exact integers, so they do not depend on the
//! order of the correspondences, and the summary works on exact differences.
//!
//! The kernel is compiled four times: for the baseline target, with AVX2,
//! with AVX-512 (F, BW, DQ) and with AVX-512 and VBMI, chosen at run time.
//! The portable loop is correspondence-outer: slab rows front to back into
//! a 16-bit grid in L1. The AVX2 copy has hand-written loops of the same
//! order for the presets ([`avx2`]: widening loads, and a byte blend for
//! the piece of a rotated row that wraps). The AVX-512 copies have
//! hand-written loops for the presets. For N = 128,
//! Φ-outer with four grid rows in registers, read from one base per
//! correspondence (the slabs repeat their first rows after their last, see
//! `LutTable`) and widened without shuffles; each row is rotated by `D`
//! with two byte permutes of its two cache lines (VBMI), or, without VBMI,
//! with unaligned loads and a byte blend for the half that wraps. A single
//! block's sums are written out directly as the 16-bit cost sums (32 KiB,
//! which both summaries read as they are; the 32-bit levels are written
//! out only when asked for), and the kernel
//! keeps what the summary needs from them as it writes them (each lane's
//! two smallest cost sums, and the smallest after each block of rows), so
//! the summary has no pass to find the maximum and looks for its first
//! index from the right block. For N = 16 the grid lives in eight registers and
//! the slabs are stored pre-rotated, so a correspondence is four loads and
//! twelve adds or shifts. The summary looks the exponentials up in tables
//! held in registers ([`LevelExp`]), 16 lanes at a time. All copies compute
//! the same integers and the same IEEE operations in the same order (no
//! fused multiply-add, no reassociation), so their results are identical
//! bit for bit.
//!
//! Why the permutes for N = 128: a row read with unaligned loads at `D`
//! splits cache lines in nearly every load (three per row with the blend);
//! the permutes cost two more vector operations per row, and the blend
//! kernel is faster when the slab rows are in L1, but the rows come from
//! L2 and L3, where the loads that never split a line win. The
//! measurements behind this choice, and where the time of a vote goes, are
//! in `benches/README.md`.
//!
//! The best-rotation posterior of the `-rot` measures (`score_rotation_into`)
//! shares the vote. Its summary needs every term, `exp` of each level minus
//! its column's maximum (a polynomial exponential, [`exp_non_positive`]);
//! the AVX-512 copy for N = 128 keeps the 128 column maxima and f64 sums in
//! registers and takes the terms 16 at a time, in the shared code's order
//! (its gain over the shared code: `benches/README.md`).

use dataset::RelativePose;

use crate::{BinnedCorrespondence, LutError, LutTable, PoseBin};

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

/// Most correspondences one vote takes: `255 · 65536 < 2³¹`, so the 32-bit
/// level sums cannot overflow.
pub const MAX_CORRESPONDENCES: usize = 65_536;

/// Correspondences summed in 16-bit integers before they are moved into the
/// 32-bit sums: `255 · 257 = 65535 = u16::MAX`.
pub(crate) const BLOCK: usize = 257;

/// The LUT measure's result for one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LutScore {
    /// The maximum-likelihood pose: the centre of the best bin (Eq. 4.3).
    pub pose: RelativePose,
    /// Θ of the best bin, in `0..N`.
    pub theta_bin: u16,
    /// Φ of the best bin, in `0..N`.
    pub phi_bin: u16,
    /// `S_L = exp(max logL − logsumexp logL)` (Eq. 4.5, uniform prior), in
    /// `[1/N², 1]`. Rounds to 1.0 for strong pairs: rank by `log_odds`.
    pub similarity: f64,
    /// `λ = max logL − log Σ_{b ≠ argmax} exp(logL_b)`, the logit of `S_L`
    /// (`S_L = 1 / (1 + exp(−λ))`), so it orders pairs exactly as `S_L` does
    /// and does not saturate.
    pub log_odds: f64,
    /// Not in the chapter: the log marginal likelihood of the
    /// correspondences over all poses under the uniform prior,
    /// `ln((1/N²) Σ_b exp(logL_b))` nats — Eq. 4.5's denominator over N².
    /// Unlike `S_L` it is comparable across pairs: the evidence for "some
    /// pose" that the same-place probability weighs against chance.
    pub log_evidence: f64,
}

/// A reusable vote buffer: with it, scoring a pair allocates nothing once
/// the buffer has grown to N² entries. One per thread.
#[derive(Clone, Debug, Default)]
pub struct LutScratch {
    /// Level sums (`−` summed costs), index `Φ · N + Θ`.
    levels: Vec<i32>,
    /// The cost sums of the current block of correspondences, same index.
    block: Vec<u16>,
    /// The current block's correspondences as the AVX-512 N = 128 kernel
    /// reads them.
    streams: Vec<Stream>,
    /// Whether the last vote left its level sums only in `block`, as the
    /// cost sums they are minus (the AVX-512 N = 128 score of a single
    /// block, which writes and summarises 16 bits per pose), not in
    /// `levels`.
    costs_only: bool,
}

impl LutScratch {
    /// The level sums of the last vote, index `Φ · N + Θ`, written out from
    /// the cost sums if the vote left only those.
    fn level_sums(&mut self) -> &[i32] {
        if self.costs_only {
            self.levels.clear();
            let levels = self.block.iter().map(|&cost| -i32::from(cost));
            self.levels.extend(levels);
            self.costs_only = false;
        }
        &self.levels
    }
}

/// One correspondence as the AVX-512 N = 128 kernel reads it: the index of
/// its slab in the padded costs, `A_i`; for the blend rotation the offsets
/// of the grid half that does not wrap (`plain`) and of the one that does
/// (`wrap`), the blend mask of the latter, and whether the low half
/// (Θ < 64) is the plain one; for the permute rotation the byte indices
/// `(D + t) mod 128`, `t < 64`.
#[derive(Clone, Debug)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct Stream {
    pub(crate) slab: usize,
    pub(crate) a_i: usize,
    pub(crate) plain: usize,
    pub(crate) wrap: usize,
    pub(crate) from_first: u64,
    pub(crate) low_plain: bool,
    pub(crate) rotation: [u8; 64],
}

/// The table's slabs as the kernels read them.
#[derive(Clone, Copy)]
pub(crate) struct Slabs<'a> {
    /// N.
    pub(crate) n: usize,
    /// The costs, `[Z][R][E]`, `stride` bytes per slab.
    pub(crate) costs: &'a [u8],
    /// `costs` with `table::PAD_BEFORE` bytes before and `table::PAD_AFTER`
    /// after.
    pub(crate) padded: &'a [u8],
    /// Bytes per slab: `(N + table::REPEATED_ROWS) · N`, or `2N⁴` for the
    /// pre-rotated small-N slabs (see `LutTable`).
    pub(crate) stride: usize,
}

impl<'a> Slabs<'a> {
    /// Slab `z`: `stride` bytes, rows of N.
    #[inline(always)]
    pub(crate) fn slab(&self, z: u16) -> &'a [u8] {
        let start = usize::from(z) * self.stride;
        &self.costs[start..start + self.stride]
    }
}

/// The row shift `A_i` and the column shift `D = (A_j − A_i) mod N` of a
/// correspondence.
#[inline(always)]
pub(crate) fn shifts(n: usize, c: &BinnedCorrespondence) -> (usize, usize) {
    let a_i = usize::from(c.a_i);
    (a_i, (usize::from(c.a_j) + n - a_i) % n)
}

/// Which compiled copy of the kernel runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// Compiled for the baseline target.
    Portable,
    /// Compiled with AVX2 enabled; only constructed after detecting AVX2.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// Compiled with AVX-512 F, BW and DQ enabled, with hand-written inner
    /// loops for N = 16 and 128; only constructed after detecting them.
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// [`Kernel::Avx512`] with VBMI too, whose N = 128 loop rotates the
    /// slab rows with byte permutes; only constructed after detecting them.
    #[cfg(target_arch = "x86_64")]
    Avx512Vbmi,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if avx512::detected_vbmi() {
                return Kernel::Avx512Vbmi;
            }
            if avx512::detected() {
                return Kernel::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Kernel::Avx2;
            }
        }
        Kernel::Portable
    }

    /// The instruction set, as `timings.json` names it.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => "AVX2",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => "AVX-512",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512Vbmi => "AVX-512 with VBMI",
        }
    }

    /// Every kernel this CPU runs, the portable one first.
    pub(crate) fn all_available() -> Vec<Self> {
        let mut kernels = vec![Kernel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                kernels.push(Kernel::Avx2);
            }
            if avx512::detected() {
                kernels.push(Kernel::Avx512);
            }
            if avx512::detected_vbmi() {
                kernels.push(Kernel::Avx512Vbmi);
            }
        }
        kernels
    }

    /// Writes the level sums into `scratch` (length N², index `Φ · N + Θ`)
    /// and summarises them.
    pub(crate) fn score(
        self,
        slabs: &Slabs<'_>,
        corr: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
        scale: f64,
    ) -> Summary {
        match self {
            Kernel::Portable => score_portable(slabs, corr, scratch, scale),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx2` is only constructed after detecting AVX2.
            Kernel::Avx2 => unsafe { score_avx2(slabs, corr, scratch, scale) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx512` is only constructed after detecting its features.
            Kernel::Avx512 => unsafe { avx512::score(slabs, corr, scratch, scale) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx512Vbmi` is only constructed after detecting its features.
            Kernel::Avx512Vbmi => unsafe { avx512::score_vbmi(slabs, corr, scratch, scale) },
        }
    }
}

impl Kernel {
    /// The vote and [`summarise_rotation`], compiled for this kernel's
    /// instruction set (the same operations in the same order, so the same
    /// bits).
    pub(crate) fn rotation(
        self,
        slabs: &Slabs<'_>,
        corr: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
        scale: f64,
    ) -> Vec<f64> {
        match self {
            Kernel::Portable => {
                vote_portable(slabs, corr, scratch);
                summarise_rotation(slabs.n, &scratch.levels, scale)
            }
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx2` is only constructed after detecting AVX2.
            Kernel::Avx2 => unsafe { rotation_avx2(slabs, corr, scratch, scale) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx512` is only constructed after detecting its features.
            Kernel::Avx512 => unsafe { avx512::rotation(slabs, corr, scratch, scale) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx512Vbmi` is only constructed after detecting its features.
            Kernel::Avx512Vbmi => unsafe { avx512::rotation_vbmi(slabs, corr, scratch, scale) },
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn rotation_avx2(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Vec<f64> {
    vote_avx2(slabs, corr, scratch);
    summarise_rotation(slabs.n, &scratch.levels, scale)
}

fn score_portable(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Summary {
    vote_portable(slabs, corr, scratch);
    summarise(slabs.n, &scratch.levels, scale)
}

fn vote_portable(slabs: &Slabs<'_>, corr: &[BinnedCorrespondence], scratch: &mut LutScratch) {
    vote_generic(slabs, corr, scratch);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn score_avx2(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Summary {
    vote_avx2(slabs, corr, scratch);
    summarise_using(
        slabs.n,
        &scratch.levels,
        scale,
        |values, terms, shift, exp| {
            // The closure inherits this function's AVX2.
            fill_terms_avx2(exp, values, terms, shift)
        },
    )
}

/// [`vote_blocks`] with the AVX2 inner loops ([`avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn vote_avx2(slabs: &Slabs<'_>, corr: &[BinnedCorrespondence], scratch: &mut LutScratch) {
    // The closure inherits this function's AVX2.
    vote_blocks(slabs.n, corr, scratch, |block, acc, _| {
        avx2::add_block(slabs.n, slabs, block, acc)
    });
}

/// [`LevelExp::fill_terms`] with AVX2 lookups in the tables held in
/// registers (which the compiler does not emit by itself), 8 lanes at a
/// time, then the tail; the same indices and products, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) fn fill_terms_avx2(exp: LevelExp, values: &[i32], terms: &mut [f32], shift: i32) {
    use exp_tables::{HI, L5, L10, L15};
    use std::arch::x86_64::{
        __m256, __m256i, _mm256_and_si256, _mm256_blendv_ps, _mm256_castsi256_ps, _mm256_loadu_ps,
        _mm256_loadu_si256, _mm256_min_epu32, _mm256_mul_ps, _mm256_permutevar8x32_ps,
        _mm256_set1_epi32, _mm256_slli_epi32, _mm256_sllv_epi32, _mm256_srlv_epi32,
        _mm256_storeu_ps, _mm256_sub_epi32,
    };
    let (zero_from, bits) = exp.parts();
    let digits = exp.digits();
    let fraction_bits = 5 * (digits - 1);
    // The cap is below 2³¹ and the shifts below 32 (see `LevelExp::new`).
    let shift_v = _mm256_set1_epi32(shift);
    let zero_from = _mm256_set1_epi32(zero_from as i32);
    let bits = _mm256_set1_epi32(bits as i32);
    let mask = _mm256_set1_epi32(31);
    // A table of 32 as four registers of 8: each lookup is four in-register
    // permutes and a choice by the index's bits 3 and 4 (a gather is much
    // slower on some CPUs, AMD's among them).
    let registers = |table: &[f32; 32]| -> [__m256; 4] {
        // SAFETY: `table` holds 32 readable f32; unaligned loads.
        std::array::from_fn(|q| unsafe { _mm256_loadu_ps(table[8 * q..].as_ptr()) })
    };
    let tables = [
        registers(&HI),
        registers(&L5),
        registers(&L10),
        registers(&L15),
    ];
    let look = |table: usize, index: __m256i| {
        let t = &tables[table];
        // Every index is masked or clamped to 0..32; the permutes read its
        // low three bits, the blends its bits 3 and 4 (moved to the sign).
        let bit3 = _mm256_castsi256_ps(_mm256_slli_epi32::<28>(index));
        let bit4 = _mm256_castsi256_ps(_mm256_slli_epi32::<27>(index));
        let low = _mm256_blendv_ps(
            _mm256_permutevar8x32_ps(t[0], index),
            _mm256_permutevar8x32_ps(t[1], index),
            bit3,
        );
        let high = _mm256_blendv_ps(
            _mm256_permutevar8x32_ps(t[2], index),
            _mm256_permutevar8x32_ps(t[3], index),
            bit3,
        );
        _mm256_blendv_ps(low, high, bit4)
    };
    let chunks = values.len() / 8;
    for (v8, t8) in values.chunks_exact(8).zip(terms.chunks_exact_mut(8)) {
        // SAFETY: `v8` holds 8 readable i32; unaligned load.
        let v = unsafe { _mm256_loadu_si256(v8.as_ptr().cast()) };
        let d = _mm256_min_epu32(_mm256_sub_epi32(shift_v, v), zero_from);
        let x = _mm256_sllv_epi32(d, bits);
        let digit =
            |at: u32| _mm256_and_si256(_mm256_srlv_epi32(x, _mm256_set1_epi32(at as i32)), mask);
        let h = _mm256_min_epu32(
            _mm256_srlv_epi32(x, _mm256_set1_epi32(fraction_bits as i32)),
            mask,
        );
        let p = _mm256_mul_ps(look(0, h), look(1, digit(fraction_bits - 5)));
        let p = match digits {
            2 => p,
            3 => _mm256_mul_ps(p, look(2, digit(0))),
            _ => _mm256_mul_ps(_mm256_mul_ps(p, look(2, digit(5))), look(3, digit(0))),
        };
        // SAFETY: `t8` holds 8 writable f32; unaligned store.
        unsafe { _mm256_storeu_ps(t8.as_mut_ptr(), p) }
    }
    exp.fill_terms(&values[8 * chunks..], &mut terms[8 * chunks..], shift);
}

/// The vote in blocks of [`BLOCK`] correspondences: `add_block` adds one
/// block's costs into a zeroed 16-bit grid (with a buffer of its own), which
/// is then subtracted from the 32-bit level sums.
#[inline(always)]
pub(crate) fn vote_blocks(
    n: usize,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    mut add_block: impl FnMut(&[BinnedCorrespondence], &mut [u16], &mut Vec<Stream>),
) {
    let cells = n * n;
    scratch.costs_only = false;
    scratch.levels.clear();
    scratch.block.resize(cells, 0);
    if corr.len() <= BLOCK {
        // One block (the usual case): the levels are its negated sums.
        scratch.block.fill(0);
        add_block(corr, &mut scratch.block, &mut scratch.streams);
        let negated = scratch.block.iter().map(|&cost| -i32::from(cost));
        scratch.levels.extend(negated);
        return;
    }
    scratch.levels.resize(cells, 0);
    for block in corr.chunks(BLOCK) {
        scratch.block.fill(0);
        add_block(block, &mut scratch.block, &mut scratch.streams);
        for (level, &cost) in scratch.levels.iter_mut().zip(&scratch.block) {
            *level -= i32::from(cost);
        }
    }
}

/// [`vote_blocks`] with the portable inner loop, N known at compile time
/// for the presets and their neighbours.
#[inline(always)]
fn vote_generic(slabs: &Slabs<'_>, corr: &[BinnedCorrespondence], scratch: &mut LutScratch) {
    let n = slabs.n;
    vote_blocks(n, corr, scratch, |block, acc, _| match n {
        16 => add_block_generic(16, slabs, block, acc),
        32 => add_block_generic(32, slabs, block, acc),
        64 => add_block_generic(64, slabs, block, acc),
        128 => add_block_generic(128, slabs, block, acc),
        _ => add_block_generic(n, slabs, block, acc),
    });
}

/// Adds each correspondence's shifted slab (see the module docs) to `acc`:
/// row `R` goes to grid row `(R + A_i) mod N`, its entries `D..N` to columns
/// `0..N − D` and its entries `0..D` to the rest; for small N, whose slabs
/// are stored rotated, one contiguous run.
#[inline(always)]
pub(crate) fn add_block_generic(
    n: usize,
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    acc: &mut [u16],
) {
    if slabs.stride == 2 * n * n * n {
        // Pre-rotated slabs with doubled rows (N ≤ `table::SMALL_N`): the
        // grid is one contiguous run of block D, from row (−A_i) mod N.
        for c in corr {
            let (a_i, d) = shifts(n, c);
            let start = usize::from(c.z) * slabs.stride + (2 * d * n + (n - a_i) % n) * n;
            let run = &slabs.costs[start..start + n * n];
            // No overflow: a block sums at most 257 costs of at most 255.
            for (a, &cost) in acc.iter_mut().zip(run) {
                *a += u16::from(cost);
            }
        }
        return;
    }
    for c in corr {
        let (a_i, d) = shifts(n, c);
        let slab = slabs.slab(c.z);
        for (r, row) in slab.chunks_exact(n).take(n).enumerate() {
            let phi = (r + a_i) % n;
            let acc_row = &mut acc[phi * n..(phi + 1) * n];
            let (first, rest) = acc_row.split_at_mut(n - d);
            // No overflow: a block sums at most 257 costs of at most 255.
            for (a, &cost) in first.iter_mut().zip(&row[d..]) {
                *a += u16::from(cost);
            }
            for (a, &cost) in rest.iter_mut().zip(&row[..d]) {
                *a += u16::from(cost);
            }
        }
    }
}

/// The best rotation bin of a level grid with Φ summed out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LutRotationScore {
    /// Θ of the best rotation bin, in `0..N`.
    pub theta_bin: u16,
    /// Its bin centre, radians in `[-π, π)`.
    pub theta_rad: f64,
    /// `p(Θ | ξ) = Σ_Φ p(Θ, Φ | ξ)` under a uniform prior, in `[1/N, 1]`.
    pub similarity: f64,
    /// `log p(Θ | ξ) − log Σ_{Θ' ≠ Θ} p(Θ' | ξ)`: orders as the similarity
    /// does without saturating at 1.
    pub log_odds: f64,
}

/// Per-Θ log-marginals `m_Θ = ln Σ_Φ exp(logL[Φ, Θ])` of a level grid
/// (nats, up to a constant shared by every Θ), each column shifted by its
/// own maximum so that none underflows.
#[inline(always)]
pub(crate) fn summarise_rotation(n: usize, grid: &[i32], scale: f64) -> Vec<f64> {
    let (column_max, sums) = rotation_column_sums(n, grid, scale);
    rotation_marginals(&column_max, &sums, scale)
}

/// Per Θ column of a level grid: its maximum `m_Θ` and `Σ_Φ exp((logL[Φ,
/// Θ] − m_Θ) / scale)`, each term [`exp_non_positive`] in f32, added in f64
/// in row order (every kernel copy adds in this order).
#[inline(always)]
pub(crate) fn rotation_column_sums(n: usize, grid: &[i32], scale: f64) -> (Vec<i32>, Vec<f64>) {
    let mut column_max = vec![i32::MIN; n];
    for row in grid.chunks_exact(n) {
        for (m, &v) in column_max.iter_mut().zip(row) {
            *m = (*m).max(v);
        }
    }
    let per_level = (1.0 / scale) as f32;
    let mut sums = vec![0f64; n];
    for row in grid.chunks_exact(n) {
        for ((s, &v), &m) in sums.iter_mut().zip(row).zip(&column_max) {
            let difference = (v - m).max(-(1 << 24)) as f32;
            *s += f64::from(exp_non_positive(difference * per_level));
        }
    }
    (column_max, sums)
}

/// The log-marginals `m_Θ / scale + ln sums_Θ` of [`rotation_column_sums`].
pub(crate) fn rotation_marginals(column_max: &[i32], sums: &[f64], scale: f64) -> Vec<f64> {
    column_max
        .iter()
        .zip(sums)
        .map(|(&m, &s)| f64::from(m) / scale + s.ln())
        .collect()
}

/// The best Θ (the first maximum of the log-marginals), its posterior share
/// and log-odds.
pub(crate) fn best_rotation(marginals: &[f64]) -> (usize, f64, f64) {
    let n = marginals.len();
    let best = (0..n)
        .max_by(|&a, &b| marginals[a].total_cmp(&marginals[b]).then(b.cmp(&a)))
        .expect("N ≥ 2");
    let log_sum_exp = |values: &mut dyn Iterator<Item = f64>, shift: f64| -> f64 {
        shift + values.map(|v| (v - shift).exp()).sum::<f64>().ln()
    };
    let top = marginals[best];
    let second = (0..n)
        .filter(|&t| t != best)
        .map(|t| marginals[t])
        .fold(f64::NEG_INFINITY, f64::max);
    let others = log_sum_exp(
        &mut (0..n).filter(|&t| t != best).map(|t| marginals[t]),
        second,
    );
    let log_odds = top - others;
    (best, similarity_from_log_odds(log_odds), log_odds)
}

/// The argmax of a level grid and the sum that gives `S_L` and λ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Summary {
    /// Index of the first maximum.
    pub(crate) argmax: usize,
    /// `max − second` in levels, with `second` the largest value at another
    /// index (≥ 0).
    pub(crate) gap_levels: i64,
    /// `Σ_{b ≠ argmax} exp((level_b − second) / scale)`, ≥ 1.
    pub(crate) rest_sum: f64,
    /// The maximum level sum itself.
    pub(crate) max_level: i32,
}

impl Summary {
    /// `λ = max − log Σ_{b ≠ argmax} exp(logL_b) = gap − ln(rest_sum)`, nats.
    pub(crate) fn log_odds(&self, scale: f64) -> f64 {
        self.gap_levels as f64 / scale - self.rest_sum.ln()
    }
}

/// Eq. 4.5: `S_L = 1 / (1 + Σ_{b ≠ argmax} exp(logL_b − max)) = 1 / (1 + exp(−λ))`.
pub(crate) fn similarity_from_log_odds(log_odds: f64) -> f64 {
    1.0 / (1.0 + (-log_odds).exp())
}

const LANES: usize = 8;

/// Maximum of a slice, in fixed lanes so that it vectorises.
#[inline(always)]
fn max_of(values: &[i32]) -> i32 {
    let mut lanes = [i32::MIN; LANES];
    let chunks = values.chunks_exact(LANES);
    let tail = chunks.remainder();
    for chunk in chunks {
        for (m, &v) in lanes.iter_mut().zip(chunk) {
            *m = (*m).max(v);
        }
    }
    tail.iter().chain(&lanes).fold(i32::MIN, |m, &v| m.max(v))
}

/// The constants of [`exp_non_positive`].
pub(crate) mod exp_constants {
    pub(crate) const LOG2_E: f32 = std::f32::consts::LOG2_E;
    pub(crate) const LN2_HI: f32 = 0.693_145_75;
    pub(crate) const LN2_LO: f32 = 1.428_606_8e-6;
    /// Adding and subtracting 1.5 · 2²³ rounds to the nearest integer.
    pub(crate) const ROUND: f32 = 12_582_912.0;
    /// The bits of `ROUND + k` are `0x4B40_0000 + k`; minus this bias they
    /// are `k + 127`, the biased exponent of 2^k.
    pub(crate) const EXPONENT_BIAS: u32 = 0x4B40_0000 - 127;
    /// Below this the result is flushed to 0.
    pub(crate) const FLUSH: f32 = -87.0;
    /// Polynomial coefficients for `exp(r)` on `|r| ≤ ln 2 / 2`, degree 6
    /// down to 0 (Horner order): a least-squares fit of the relative error,
    /// reweighted towards minimax, with `exp(0) = 1` exactly. With the
    /// range reduction in f32 the result is within 1.2e-7 relative of
    /// `exp(x)` (checked on 2 million points); the degree-7 Taylor
    /// polynomial it replaces reached 1e-7 with two more operations.
    pub(crate) const POLYNOMIAL: [f32; 7] = [
        0.001_383_626_5,
        0.008_374_82,
        0.041_668_236,
        0.166_664_2,
        0.499_999_9,
        1.0,
        1.0,
    ];
}

/// `exp(x)` for `x ≤ 0` in f32, accurate to 1.2e-7 relative (Cody–Waite
/// range reduction and a degree-6 polynomial, see
/// [`exp_constants::POLYNOMIAL`]); flushes to 0 below −87, where the true
/// value is under 2e-38. Written with plain arithmetic
/// so that the sum over a grid vectorises; `f32::exp` would be a libm call
/// per element. Only [`summarise_rotation`] uses it, shared scalar code that
/// each kernel auto-vectorises (a table lookup would not vectorise there);
/// the best-bin summary uses the table lookups of [`LevelExp`], which its
/// AVX-512 copy does with permutes.
#[inline(always)]
pub(crate) fn exp_non_positive(x: f32) -> f32 {
    use exp_constants::*;
    // Below the flush threshold the bits computed here are meaningless (the
    // rounding trick needs |x · log2 e| < 2²²) and the result is 0.
    let rounded = x * LOG2_E + ROUND;
    let k = rounded - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = POLYNOMIAL[0];
    for c in &POLYNOMIAL[1..] {
        p = p * r + c;
    }
    // For x ≥ −87, k is an integer in [-126, 0], held in the low mantissa bits of
    // `rounded`, so 2^k, the normal float with exponent k, takes integer
    // operations only (a saturating `as` cast would not vectorise).
    let two_k = f32::from_bits(rounded.to_bits().wrapping_sub(EXPONENT_BIAS) << 23);
    let value = p * two_k;
    if x < FLUSH { 0.0 } else { value }
}

/// Lanes of the sum in [`rest_sum`]: lane `l` sums the terms at the indices
/// `≡ l mod 16` in index order, so one AVX-512 register of f32 terms (or
/// two of f64 sums) holds them all and every kernel adds in the same order.
pub(crate) const SUM_LANES: usize = 16;

/// Chunks of [`SUM_LANES`] terms that [`rest_sum`] adds in f32 before the
/// f64 sums: `(t₀ + t₁) + (t₂ + t₃)` per lane, within 2 f32 ulps (1.2e-7
/// relative) of the exact sum, like the terms themselves.
pub(crate) const SUM_GROUP: usize = 4;

/// `exp(−d / scale)` for integer level differences `d ≥ 0`, the terms of
/// [`rest_sum`], by table lookups: with `scale = 2^s`, `d` is written in
/// fixed point as `x = d / 2^s` nats with `F` fractional bits, the least
/// multiple of 5 that is at least `s` (`F = 5` for `s ≤ 5`, the usual case,
/// 2⁵ levels per nat for a range of 5 nats; `F = 10` up to `s = 10`, `F =
/// 15` up to the largest scale, 2¹⁴), capped at 31 nats, and split into
/// 5-bit digits: `x = h + Σ_k m_k 2^{−5k}`, so `exp(−x) = E[h] · Π_k
/// L_k[m_k]` with 32-entry tables ([`exp_tables`]): `1 + F / 5` lookups and
/// `F / 5` products. A 32-entry f32 table is two AVX-512 registers, one
/// `vpermt2ps` per 16 lookups, so a term costs 8 (`F = 5`) to 13 (`F = 15`)
/// vector instructions, against about 25 for the polynomial of
/// [`exp_non_positive`].
///
/// Error: each table entry is `exp` rounded to the nearest f32 (within
/// 2⁻²⁴ relative) and each product rounds once more, so a term is within
/// `(1 + 2F / 5) · 2⁻²⁴` relative of `exp(−d / scale)`: 1.8e-7 for `F = 5`
/// (1.15e-7 measured over every `d`), 3.0e-7 for `F = 10`, 4.2e-7 for `F =
/// 15` (the polynomial: 1.2e-7). Terms of 31 nats and more are 0 (`E[31] =
/// 0`), an absolute error under `e^{−31} = 3.5e-14` each, at most `N²
/// e^{−31} ≤ 2.3e-9` on a sum that is at least 1 (N ≤ 256), so on λ.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LevelExp {
    /// The smallest `d` whose term is 0 (`x ≥ 31` nats); differences are
    /// capped here before they are shifted, which keeps them below 2³².
    zero_from: u32,
    /// `F − s`: `d << shift` is `x` with `F` fractional bits.
    shift: u32,
    /// `1 + F / 5`: 2, 3 or 4.
    digits: u32,
}

/// The tables of [`LevelExp`], each entry `exp` rounded to the nearest f32
/// (checked against f64 `exp` by the tests).
pub(crate) mod exp_tables {
    /// `exp(−h)` for whole nats `h < 31`; `HI[31] = 0`: every term of 31
    /// nats or more is flushed.
    pub(crate) const HI: [f32; 32] = [
        1.0,
        0.36787945,
        0.13533528,
        0.049787067,
        0.01831564,
        0.006737947,
        0.0024787523,
        0.000911882,
        0.00033546262,
        0.0001234098,
        4.539993e-05,
        1.67017e-05,
        6.1442124e-06,
        2.2603294e-06,
        8.315287e-07,
        3.0590232e-07,
        1.12535176e-07,
        4.1399378e-08,
        1.5229979e-08,
        5.6027964e-09,
        2.0611537e-09,
        7.5825607e-10,
        2.789468e-10,
        1.02618795e-10,
        3.7751344e-11,
        1.3887944e-11,
        5.109089e-12,
        1.8795289e-12,
        6.9144e-13,
        2.5436657e-13,
        9.357623e-14,
        0.0,
    ];
    /// `exp(−m / 2⁵)`.
    pub(crate) const L5: [f32; 32] = [
        1.0, 0.9692332, 0.9394131, 0.91051036, 0.8824969, 0.8553453, 0.82902914, 0.8035226,
        0.7788008, 0.7548396, 0.7316156, 0.7091062, 0.6872893, 0.6661436, 0.64564854, 0.625784,
        0.60653067, 0.58786964, 0.56978285, 0.5522525, 0.53526145, 0.51879317, 0.5028316,
        0.48736107, 0.47236654, 0.45783335, 0.4437473, 0.43009463, 0.416862, 0.40403652,
        0.39160562, 0.3795572,
    ];
    /// `exp(−m / 2¹⁰)`.
    pub(crate) const L10: [f32; 32] = [
        1.0, 0.9990239, 0.9980488, 0.9970746, 0.9961014, 0.9951291, 0.99415773, 0.99318737,
        0.99221796, 0.99124944, 0.9902819, 0.98931533, 0.9883497, 0.9873849, 0.98642117, 0.9854583,
        0.9844964, 0.98353547, 0.9825755, 0.9816164, 0.98065823, 0.97970104, 0.97874475, 0.9777894,
        0.976835, 0.9758816, 0.97492903, 0.9739774, 0.9730267, 0.97207695, 0.9711281, 0.9701802,
    ];
    /// `exp(−m / 2¹⁵)`.
    pub(crate) const L15: [f32; 32] = [
        1.0, 0.9999695, 0.99993896, 0.99990845, 0.9998779, 0.9998474, 0.9998169, 0.9997864,
        0.99975586, 0.9997254, 0.9996949, 0.99966437, 0.99963385, 0.99960333, 0.9995729,
        0.99954236, 0.99951184, 0.9994813, 0.99945086, 0.99942034, 0.9993898, 0.9993593,
        0.99932885, 0.99929833, 0.9992678, 0.99923736, 0.99920684, 0.9991764, 0.99914587,
        0.9991154, 0.9990849, 0.99905443,
    ];
}

impl LevelExp {
    /// For a power-of-two `scale` in `2⁻¹⁶..=2¹⁴` (the table's range).
    pub(crate) fn new(scale: f64) -> Self {
        debug_assert!(
            scale.to_bits() & ((1 << 52) - 1) == 0,
            "the scale is a positive normal power of two"
        );
        // Its exponent field, unbiased: exact, no `log2` call.
        let s = (((scale.to_bits() >> 52) & 0x7FF) as i32 - 1023).clamp(-16, 14);
        let digits = if s <= 5 {
            2
        } else if s <= 10 {
            3
        } else {
            4
        };
        let fraction_bits = 5 * (digits as i32 - 1);
        // ceil(31 · 2^s): the first d with x ≥ 31.
        let zero_from = if s >= 0 {
            31 << s
        } else {
            (31 + (1 << -s) - 1) >> -s
        };
        Self {
            zero_from,
            // 0 ..= 21; `zero_from << shift` is 31 · 2^F for s ≥ 0 and at
            // most 992 + 2²¹ for s < 0, below 2³².
            shift: (fraction_bits - s) as u32,
            digits,
        }
    }

    /// The difference `shift − v` capped at `zero_from`, as the fixed-point
    /// `x`.
    #[inline(always)]
    fn fixed(self, v: i32, shift: i32) -> u32 {
        // Levels lie in [−255 · 65536, 0], so the difference cannot
        // overflow; it is negative only at the skipped maximum (v > shift),
        // and as an unsigned number it is then capped like a large one.
        let d = shift.wrapping_sub(v) as u32;
        d.min(self.zero_from) << self.shift
    }

    /// One term `exp((v − shift) / scale)` of [`rest_sum`] (0 for
    /// `v > shift`, where it is not used).
    #[inline(always)]
    pub(crate) fn term(self, v: i32, shift: i32) -> f32 {
        match self.digits {
            2 => self.term_with::<2>(v, shift),
            3 => self.term_with::<3>(v, shift),
            _ => self.term_with::<4>(v, shift),
        }
    }

    /// [`term`](Self::term) for `digits == DIGITS`: a loop over it has no
    /// branch on the digit count.
    #[inline(always)]
    fn term_with<const DIGITS: u32>(self, v: i32, shift: i32) -> f32 {
        use exp_tables::*;
        let x = self.fixed(v, shift);
        let digit = |at: u32| (x >> at) as usize & 31;
        let fraction_bits = 5 * (DIGITS - 1);
        // `min`: for s < 0 the capped x can pass 31 nats.
        let h = (x >> fraction_bits).min(31) as usize;
        let p = HI[h] * L5[digit(fraction_bits - 5)];
        match DIGITS {
            2 => p,
            3 => p * L10[digit(0)],
            _ => (p * L10[digit(5)]) * L15[digit(0)],
        }
    }

    /// `terms[i] = term(values[i], shift)`, with the digit count fixed
    /// outside the loop (no branch per term; the lookups stay scalar, the
    /// AVX2 kernel uses [`fill_terms_avx2`]'s lookups in registers instead).
    #[inline(always)]
    pub(crate) fn fill_terms(self, values: &[i32], terms: &mut [f32], shift: i32) {
        fn fill<const DIGITS: u32>(exp: LevelExp, values: &[i32], terms: &mut [f32], shift: i32) {
            for (t, &v) in terms.iter_mut().zip(values) {
                *t = exp.term_with::<DIGITS>(v, shift);
            }
        }
        match self.digits {
            2 => fill::<2>(self, values, terms, shift),
            3 => fill::<3>(self, values, terms, shift),
            _ => fill::<4>(self, values, terms, shift),
        }
    }

    /// The level below which a term is an exact zero (`v ≤ shift −
    /// zero_from`), so that a chunk of them can be skipped.
    #[inline(always)]
    pub(crate) fn negligible_below(self, shift: i32) -> i32 {
        (i64::from(shift) - i64::from(self.zero_from) + 1).max(i64::from(i32::MIN)) as i32
    }

    /// `1 + F / 5`.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) fn digits(self) -> u32 {
        self.digits
    }

    /// `(zero_from, shift)` for the vector copies.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) fn parts(self) -> (u32, u32) {
        (self.zero_from, self.shift)
    }
}

/// The lanes of [`rest_sum`] added as a tree: `lanes[i] + lanes[i + 8]`,
/// then `+ [i + 4]`, `+ [i + 2]`, `+ [i + 1]` (a short dependency chain).
#[inline(always)]
pub(crate) fn fold_lanes(lanes: &[f64; SUM_LANES]) -> f64 {
    let mut width = SUM_LANES;
    let mut sums = *lanes;
    while width > 1 {
        width /= 2;
        for i in 0..width {
            sums[i] += sums[i + width];
        }
    }
    sums[0]
}

/// `Σ_{i ≠ skip} exp((grid_i − shift) / scale)` over a grid whose other
/// values are ≤ `shift`: each term in f32 (see [`LevelExp`]),
/// [`SUM_GROUP`] chunks of [`SUM_LANES`] added in f32, then into f64 sums
/// over fixed lanes, the lanes by [`fold_lanes`], then the tail, so the
/// result does not depend on the vector width.
/// `fill` computes the terms of a group (see [`summarise_using`]).
#[inline(always)]
fn rest_sum(
    grid: &[i32],
    skip: usize,
    shift: i32,
    exp: LevelExp,
    fill: impl Fn(&[i32], &mut [f32], i32, LevelExp),
) -> f64 {
    // Terms below this are exact zeros: skipping them changes nothing.
    let negligible = exp.negligible_below(shift);
    let term = |i: usize, v: i32| {
        if i == skip { 0.0 } else { exp.term(v, shift) }
    };
    let mut lanes = [0f64; SUM_LANES];
    let body = grid.len() - grid.len() % SUM_LANES;
    let group = SUM_GROUP * SUM_LANES;
    let groups = body - body % group;
    for (g, values) in grid[..groups].chunks_exact(group).enumerate() {
        if values.iter().all(|&v| v < negligible) {
            continue;
        }
        // All terms first (this loop vectorises), then the skipped one out.
        let mut t = [0f32; SUM_GROUP * SUM_LANES];
        fill(values, &mut t, shift, exp);
        if let Some(t) = skip.checked_sub(g * group).and_then(|i| t.get_mut(i)) {
            *t = 0.0;
        }
        for (l, lane) in lanes.iter_mut().enumerate() {
            let t = |j: usize| t[j * SUM_LANES + l];
            *lane += f64::from((t(0) + t(1)) + (t(2) + t(3)));
        }
    }
    for at in (groups..body).step_by(SUM_LANES) {
        for (l, lane) in lanes.iter_mut().enumerate() {
            *lane += f64::from(term(at + l, grid[at + l]));
        }
    }
    let mut total = fold_lanes(&lanes);
    for (i, &v) in grid.iter().enumerate().skip(body) {
        total += f64::from(term(i, v));
    }
    total
}

/// Finds the first maximum, the largest other value and the sum of the
/// other terms relative to it. Shifting by the second-largest value (not
/// the maximum) keeps the sum ≥ 1, so λ stays finite and exact even when
/// every other pose is hundreds of nats below the best one.
#[inline(always)]
pub(crate) fn summarise(n: usize, grid: &[i32], scale: f64) -> Summary {
    summarise_using(n, grid, scale, |values, terms, shift, exp| {
        exp.fill_terms(values, terms, shift)
    })
}

/// [`summarise`] with `fill` computing the terms of [`rest_sum`]'s groups
/// (as [`LevelExp::fill_terms`] does, bit for bit).
#[inline(always)]
fn summarise_using(
    n: usize,
    grid: &[i32],
    scale: f64,
    fill: impl Fn(&[i32], &mut [f32], i32, LevelExp),
) -> Summary {
    let max = max_of(grid);
    let row = grid
        .chunks_exact(n)
        .position(|row| max_of(row) == max)
        .expect("a non-empty grid holds its maximum");
    let column = grid[row * n..(row + 1) * n]
        .iter()
        .position(|&v| v == max)
        .expect("the row holds the maximum");
    let argmax = row * n + column;
    let second = max_of(&grid[..argmax]).max(max_of(&grid[argmax + 1..]));
    finish_summary(argmax, max, second, scale, |exp| {
        rest_sum(grid, argmax, second, exp, fill)
    })
}

/// The [`Summary`] from the first maximum, the second value and a kernel's
/// [`rest_sum`].
#[inline(always)]
pub(crate) fn finish_summary(
    argmax: usize,
    max: i32,
    second: i32,
    scale: f64,
    rest_sum: impl FnOnce(LevelExp) -> f64,
) -> Summary {
    Summary {
        argmax,
        gap_levels: i64::from(max) - i64::from(second),
        rest_sum: rest_sum(LevelExp::new(scale)),
        max_level: max,
    }
}

impl LutTable {
    /// The whole log-likelihood grid of Eq. 4.3 for plotting, nats: N × N
    /// values, row-major with Φ as the row and Θ as the column, index
    /// `Φ · N + Θ` (bin centres `(Θ + ½) w`, `(Φ + ½) w`). Computed from the
    /// fixed-point table, so each term carries up to half a level of
    /// rounding (`0.5 / scale` nats).
    pub fn log_likelihood(
        &self,
        correspondences: &[BinnedCorrespondence],
    ) -> Result<Vec<f64>, LutError> {
        let mut scratch = LutScratch::default();
        self.score_with(Kernel::detect(), correspondences, &mut scratch)?;
        Ok(scratch
            .level_sums()
            .iter()
            .map(|&level| self.log_likelihood_of(level, correspondences.len()))
            .collect())
    }

    /// The LUT measure of one pair: ML pose (Eq. 4.3), `S_L` (Eq. 4.5) and λ.
    pub fn score(&self, correspondences: &[BinnedCorrespondence]) -> Result<LutScore, LutError> {
        self.score_into(correspondences, &mut LutScratch::default())
    }

    /// [`score`](Self::score) with a reused buffer (no allocation once it
    /// has grown to N²).
    pub fn score_into(
        &self,
        correspondences: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
    ) -> Result<LutScore, LutError> {
        self.score_with(Kernel::detect(), correspondences, scratch)
    }

    /// [`score_into`](Self::score_into) with a given copy of the kernel
    /// (the same result, bit for bit, at that copy's speed).
    pub fn score_into_with(
        &self,
        kernel: VoteKernel,
        correspondences: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
    ) -> Result<LutScore, LutError> {
        self.score_with(kernel.0, correspondences, scratch)
    }

    /// The table's binning, after checking that `correspondences` are few
    /// enough for the integer vote and were binned for this table.
    fn checked_binning(
        &self,
        correspondences: &[BinnedCorrespondence],
    ) -> Result<crate::LutBinning, LutError> {
        if correspondences.len() > MAX_CORRESPONDENCES {
            return Err(LutError::TooManyCorrespondences {
                count: correspondences.len(),
                max: MAX_CORRESPONDENCES,
            });
        }
        let binning = self.binning();
        binning.check_bins(correspondences)?;
        Ok(binning)
    }

    /// The cost slabs as the kernels read them.
    fn slabs(&self) -> Slabs<'_> {
        Slabs {
            n: usize::from(self.n_bins()),
            costs: self.costs.as_slice(),
            padded: self.costs.padded(),
            stride: self.slab_stride,
        }
    }

    pub(crate) fn score_with(
        &self,
        kernel: Kernel,
        correspondences: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
    ) -> Result<LutScore, LutError> {
        self.checked_binning(correspondences)?;
        let n = usize::from(self.n_bins());
        let summary = kernel.score(&self.slabs(), correspondences, scratch, self.scale);
        // The index is below N² ≤ 65536, so both parts fit a u16.
        let bin = PoseBin {
            theta_bin: (summary.argmax % n) as u16,
            phi_bin: (summary.argmax / n) as u16,
        };
        let log_odds = summary.log_odds(self.scale);
        // logsumexp = max + ln(1 + exp(−λ)), written stably as a softplus.
        let max_log_likelihood = self.log_likelihood_of(summary.max_level, correspondences.len());
        let log_evidence = max_log_likelihood + softplus(-log_odds) - 2.0 * (n as f64).ln();
        // As `binning.pose_bin_centre(bin)`, without its four `fmod` calls.
        let pose = RelativePose {
            theta_rad: self.pose_centres_rad[usize::from(bin.theta_bin)],
            phi_rad: self.pose_centres_rad[usize::from(bin.phi_bin)],
        };
        Ok(LutScore {
            pose,
            theta_bin: bin.theta_bin,
            phi_bin: bin.phi_bin,
            similarity: similarity_from_log_odds(log_odds),
            log_odds,
            log_evidence,
        })
    }
}

/// `ln(1 + exp(x))` without overflow or loss for large `|x|`.
pub(crate) fn softplus(x: f64) -> f64 {
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}

impl LutTable {
    /// Not in the chapter: the posterior of the best **rotation** bin, with
    /// the translation direction summed out, `p(Θ | ξ) = Σ_Φ p(Θ, Φ | ξ)`
    /// (uniform prior). Eq. 4.5 takes the best (Θ, Φ) bin; at short
    /// baselines φ is weakly observable, so a true pair's posterior spreads
    /// over its φ neighbours and the best-bin mass understates it.
    pub fn score_rotation_into(
        &self,
        correspondences: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
    ) -> Result<LutRotationScore, LutError> {
        self.score_rotation_with(Kernel::detect(), correspondences, scratch)
    }

    pub(crate) fn score_rotation_with(
        &self,
        kernel: Kernel,
        correspondences: &[BinnedCorrespondence],
        scratch: &mut LutScratch,
    ) -> Result<LutRotationScore, LutError> {
        let binning = self.checked_binning(correspondences)?;
        let marginals = kernel.rotation(&self.slabs(), correspondences, scratch, self.scale);
        let (best, similarity, log_odds) = best_rotation(&marginals);
        // best < N ≤ 65536.
        let theta_bin = best as u16;
        Ok(LutRotationScore {
            theta_bin,
            theta_rad: binning.bin_centre_rad(theta_bin),
            similarity,
            log_odds,
        })
    }
}

impl LutTable {
    /// Not in the chapter: the bin-size-free rotation posterior (see
    /// [`LutWindowScore`](crate::LutWindowScore)), the mass of the best
    /// rotation window `±half_width_rad` with φ summed out. Fails if the
    /// half-width is not in `(0, π − 2π/N)`.
    pub fn score_window_into(
        &self,
        correspondences: &[BinnedCorrespondence],
        half_width_rad: f64,
        scratch: &mut LutScratch,
    ) -> Result<crate::LutWindowScore, LutError> {
        self.checked_binning(correspondences)?;
        let bin_width = std::f64::consts::TAU / f64::from(self.n_bins());
        if !(half_width_rad > 0.0 && half_width_rad < std::f64::consts::PI - bin_width) {
            return Err(LutError::InvalidConfig {
                field: "rotation window half-width",
                value: half_width_rad.to_string(),
                expected: "radians in (0, π − 2π/N)",
            });
        }
        let marginals =
            Kernel::detect().rotation(&self.slabs(), correspondences, scratch, self.scale);
        Ok(crate::window::window_posterior(&marginals, half_width_rad))
    }
}

#[cfg(test)]
impl LutScratch {
    /// The level sums of the last vote.
    pub(crate) fn levels(&self) -> Vec<i32> {
        self.clone().level_sums().to_vec()
    }
}

/// One compiled copy of the vote kernel, for benchmarks that compare them
/// ([`LutTable::score_into_with`]); every copy gives the same bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VoteKernel(Kernel);

impl VoteKernel {
    /// The copy the votes run with on this CPU (what the report's
    /// `timings.json` records, so that the time per pair can be attributed).
    pub fn in_use() -> Self {
        Self(Kernel::detect())
    }

    /// Every copy this CPU runs, the portable one first.
    pub fn available() -> Vec<Self> {
        Kernel::all_available().into_iter().map(Self).collect()
    }

    /// Its instruction set (`portable`, `AVX2`, `AVX-512`, …).
    pub fn name(self) -> &'static str {
        self.0.name()
    }
}
