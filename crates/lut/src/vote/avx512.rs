//! The AVX-512 copies of the vote (F, BW and DQ; and with VBMI), with
//! hand-written inner loops for the presets N = 16 and N = 128; other N use
//! the portable loop compiled with these features. Same integers as the
//! portable kernel.

use std::arch::x86_64::{
    __m512, __m512i, _mm256_loadu_si256, _mm512_add_epi8, _mm512_add_epi16, _mm512_add_epi32,
    _mm512_add_pd, _mm512_add_ps, _mm512_and_si512, _mm512_castps512_ps256, _mm512_castsi512_si256,
    _mm512_cmpeq_epi16_mask, _mm512_cmpeq_epi32_mask, _mm512_cmplt_epu32_mask,
    _mm512_cvtepu16_epi32, _mm512_cvtps_pd, _mm512_extractf32x8_ps, _mm512_extracti64x4_epi64,
    _mm512_loadu_ps, _mm512_loadu_si512, _mm512_mask_blend_epi8, _mm512_mask_mov_epi32,
    _mm512_maskz_mov_ps, _mm512_max_epi32, _mm512_max_epu16, _mm512_min_epi32, _mm512_min_epu16,
    _mm512_min_epu32, _mm512_mul_ps, _mm512_permutex2var_epi8, _mm512_permutex2var_epi16,
    _mm512_permutex2var_epi64, _mm512_permutex2var_ps, _mm512_reduce_max_epi32, _mm512_set1_epi8,
    _mm512_set1_epi16, _mm512_set1_epi32, _mm512_setzero_pd, _mm512_setzero_si512,
    _mm512_slli_epi16, _mm512_sllv_epi32, _mm512_srli_epi16, _mm512_srli_epi32, _mm512_srlv_epi32,
    _mm512_storeu_pd, _mm512_storeu_si512, _mm512_sub_epi16, _mm512_sub_epi32,
    _mm512_unpackhi_epi16, _mm512_unpacklo_epi16,
};

use super::{
    BLOCK, LevelExp, LutScratch, SUM_GROUP, SUM_LANES, Slabs, Stream, Summary, add_block_generic,
    exp_tables, finish_summary, fold_lanes, rotation_marginals, shifts, summarise_rotation,
    vote_blocks,
};
#[cfg(doc)]
use super::{exp_non_positive, rotation_column_sums};
use crate::BinnedCorrespondence;
use crate::table::{PAD_BEFORE, REPEATED_ROWS};

/// Whether this CPU runs the AVX-512 kernel.
pub(super) fn detected() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512dq")
}

/// Whether this CPU runs the AVX-512 kernel with VBMI.
pub(super) fn detected_vbmi() -> bool {
    detected() && std::arch::is_x86_feature_detected!("avx512vbmi")
}

#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
pub(super) fn score(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Summary {
    let top = vote(slabs, corr, scratch, |block, out, streams| {
        add_block_128_blend(slabs, block, out, streams)
    });
    summarise_voted(scratch, top, scale)
}

#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vbmi")]
pub(super) fn score_vbmi(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Summary {
    // The closure inherits this function's target features.
    let top = vote(slabs, corr, scratch, |block, out, streams| {
        add_block_128_permute(slabs, block, out, streams)
    });
    summarise_voted(scratch, top, scale)
}

#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
pub(super) fn rotation(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Vec<f64> {
    let top = vote(slabs, corr, scratch, |block, out, streams| {
        add_block_128_blend(slabs, block, out, streams)
    });
    summarise_rotation_avx512(slabs.n, scratch, top.is_some(), scale)
}

#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vbmi")]
pub(super) fn rotation_vbmi(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    scale: f64,
) -> Vec<f64> {
    let top = vote(slabs, corr, scratch, |block, out, streams| {
        add_block_128_permute(slabs, block, out, streams)
    });
    summarise_rotation_avx512(slabs.n, scratch, top.is_some(), scale)
}

/// [`summarise_rotation`] of the last vote (`one_block`: it left only the
/// 16-bit cost sums, see [`vote`]), with the column sums of N = 128 in
/// registers ([`rotation_column_sums_128`]); other N take the shared code.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn summarise_rotation_avx512(
    n: usize,
    scratch: &LutScratch,
    one_block: bool,
    scale: f64,
) -> Vec<f64> {
    let (column_max, sums) = match (n, one_block) {
        (128, true) => {
            let costs = &scratch.block[..];
            assert_eq!(costs.len(), 128 * 128, "one block's cost sums");
            // The levels are minus the cost sums.
            rotation_column_sums_128(
                |at| {
                    let chunk = &costs[at..at + 16];
                    // SAFETY: `chunk` holds 16 readable u16 (32 bytes);
                    // unaligned load.
                    let sums = unsafe { _mm256_loadu_si256(chunk.as_ptr().cast()) };
                    _mm512_sub_epi32(_mm512_setzero_si512(), _mm512_cvtepu16_epi32(sums))
                },
                scale,
            )
        }
        (128, false) => {
            let levels = &scratch.levels[..];
            assert_eq!(levels.len(), 128 * 128, "the level sums");
            rotation_column_sums_128(|at| load_i32(levels, at), scale)
        }
        _ => return summarise_rotation(n, &scratch.levels, scale),
    };
    rotation_marginals(&column_max, &sums, scale)
}

/// [`rotation_column_sums`] for N = 128, bit for bit, on the levels that
/// `levels(at)` gives (16 of them, from cell `at`): the 128 column
/// maxima in 8 registers and the 128 f64 sums in 16, one row of 16-lane
/// terms after another (so each column adds its terms in row order, as
/// the shared code does), the exponential [`exp_non_positive_avx512`].
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn rotation_column_sums_128(levels: impl Fn(usize) -> __m512i, scale: f64) -> (Vec<i32>, Vec<f64>) {
    use std::arch::x86_64::*;
    const N: usize = 128;
    const CHUNKS: usize = N / 16;
    let mut max = [_mm512_set1_epi32(i32::MIN); CHUNKS];
    for row in 0..N {
        for (c, m) in max.iter_mut().enumerate() {
            *m = _mm512_max_epi32(*m, levels(row * N + 16 * c));
        }
    }
    let per_level = _mm512_set1_ps((1.0 / scale) as f32);
    let floor = _mm512_set1_epi32(-(1 << 24));
    let mut sums = [_mm512_setzero_pd(); 2 * CHUNKS];
    for row in 0..N {
        for (c, &m) in max.iter().enumerate() {
            let level = levels(row * N + 16 * c);
            let difference = _mm512_max_epi32(_mm512_sub_epi32(level, m), floor);
            let term =
                exp_non_positive_avx512(_mm512_mul_ps(_mm512_cvtepi32_ps(difference), per_level));
            let low = _mm512_cvtps_pd(_mm512_castps512_ps256(term));
            let high = _mm512_cvtps_pd(_mm512_extractf32x8_ps::<1>(term));
            sums[2 * c] = _mm512_add_pd(sums[2 * c], low);
            sums[2 * c + 1] = _mm512_add_pd(sums[2 * c + 1], high);
        }
    }
    let mut column_max = vec![0i32; N];
    let mut column_sums = vec![0f64; N];
    for c in 0..CHUNKS {
        // SAFETY: 16 i32 and twice 8 f64 stored inside the N-value vectors
        // (c < N / 16); unaligned stores.
        unsafe {
            _mm512_storeu_si512(column_max.as_mut_ptr().add(16 * c).cast(), max[c]);
            _mm512_storeu_pd(column_sums.as_mut_ptr().add(16 * c), sums[2 * c]);
            _mm512_storeu_pd(column_sums.as_mut_ptr().add(16 * c + 8), sums[2 * c + 1]);
        }
    }
    (column_max, column_sums)
}

/// [`exp_non_positive`] on 16 lanes, the same operations in the same order
/// (no fused multiply-adds), so the same bits.
#[inline]
#[target_feature(enable = "avx512f")]
fn exp_non_positive_avx512(x: __m512) -> __m512 {
    use crate::vote::exp_constants::*;
    use std::arch::x86_64::*;
    let rounded = _mm512_add_ps(
        _mm512_mul_ps(x, _mm512_set1_ps(LOG2_E)),
        _mm512_set1_ps(ROUND),
    );
    let k = _mm512_sub_ps(rounded, _mm512_set1_ps(ROUND));
    let r = _mm512_sub_ps(
        _mm512_sub_ps(x, _mm512_mul_ps(k, _mm512_set1_ps(LN2_HI))),
        _mm512_mul_ps(k, _mm512_set1_ps(LN2_LO)),
    );
    let mut p = _mm512_set1_ps(POLYNOMIAL[0]);
    for &c in &POLYNOMIAL[1..] {
        p = _mm512_add_ps(_mm512_mul_ps(p, r), _mm512_set1_ps(c));
    }
    let biased = _mm512_sub_epi32(
        _mm512_castps_si512(rounded),
        _mm512_set1_epi32(EXPONENT_BIAS as i32),
    );
    let two_k = _mm512_castsi512_ps(_mm512_slli_epi32::<23>(biased));
    let flushed = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, _mm512_set1_ps(FLUSH));
    _mm512_mask_mov_ps(_mm512_mul_ps(p, two_k), flushed, _mm512_setzero_ps())
}

/// The vote, with `block_128` adding a block of correspondences for
/// N = 128 (the two rotations below); for a single such block, what it
/// gathered for the summary as it wrote the sums, which are then only the
/// 16-bit cost sums (see `LutScratch::costs_only`).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn vote(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    scratch: &mut LutScratch,
    mut block_128: impl FnMut(&[BinnedCorrespondence], BlockSums<'_>, &mut Vec<Stream>) -> VoteTop,
) -> Option<VoteTop> {
    let n = slabs.n;
    if n == 128 && corr.len() <= BLOCK {
        // One block: its sums go straight into the cost sums, without a
        // 16-bit grid to clear, fill and convert. Every cell is overwritten,
        // so cells left from the last vote need no clearing.
        scratch.costs_only = true;
        scratch.block.resize(n * n, 0);
        let out = BlockSums::Costs(&mut scratch.block);
        return Some(block_128(corr, out, &mut scratch.streams));
    }
    // The closure inherits this function's target features.
    vote_blocks(n, corr, scratch, |block, acc, streams| match n {
        16 => add_block_16(slabs, block, acc),
        128 => {
            block_128(block, BlockSums::Add(acc), streams);
        }
        _ => add_block_generic(n, slabs, block, acc),
    });
    None
}

/// Where the N = 128 kernel puts a block's cost sums.
enum BlockSums<'a> {
    /// Added into a 16-bit grid, one block of several (see `vote_blocks`).
    Add(&'a mut [u16]),
    /// Written over the N² 16-bit cost sums: the only block.
    Costs(&'a mut [u16]),
}

/// A 64-byte vector from `bytes[at..at + 64]`.
#[inline(always)]
fn load(bytes: &[u8], at: usize) -> __m512i {
    let chunk = &bytes[at..at + 64];
    // SAFETY: `chunk` holds 64 readable bytes; the load has no alignment
    // requirement. Called only from functions with AVX-512F enabled.
    unsafe { _mm512_loadu_si512(chunk.as_ptr().cast()) }
}

/// Adds `v` (32 lanes) into `acc[at..at + 32]`.
#[inline(always)]
fn add_to(acc: &mut [u16], at: usize, v: __m512i) {
    let chunk = &mut acc[at..at + 32];
    let p = chunk.as_mut_ptr().cast::<__m512i>();
    // SAFETY: `chunk` holds 32 writable u16 (64 bytes); unaligned access.
    // Called only from functions with AVX-512F/BW enabled.
    unsafe { _mm512_storeu_si512(p, _mm512_add_epi16(_mm512_loadu_si512(p), v)) }
}

/// 64 bytes from a table of them.
#[inline(always)]
fn bytes_vector(bytes: &[u8; 64]) -> __m512i {
    load(bytes, 0)
}

/// [`add_block_128`] with the rotation of F, BW and DQ: for the grid
/// half that wraps, two unaligned loads at `wrap` and `wrap − N` and a
/// byte blend (the padding and the neighbouring rows keep both in bounds);
/// the streams grouped by which half wraps.
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn add_block_128_blend(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    out: BlockSums<'_>,
    streams: &mut Vec<Stream>,
) -> VoteTop {
    const N: usize = 128;
    add_block_128(slabs, corr, out, streams, true, |row, s, low_plain| {
        // SAFETY: `row` is row 0 ..= N + 2 of a slab and `plain`, `wrap`
        // are below N, so the loads read within `slab − 64 .. slab +
        // stride + 64`, inside `padded` (asserted by `add_block_128`).
        let (plain, first, second) = unsafe {
            (
                _mm512_loadu_si512(row.add(s.plain).cast()),
                _mm512_loadu_si512(row.add(s.wrap).cast()),
                _mm512_loadu_si512(row.add(s.wrap).sub(N).cast()),
            )
        };
        let wrapped = _mm512_mask_blend_epi8(s.from_first, second, first);
        if low_plain {
            [plain, wrapped]
        } else {
            [wrapped, plain]
        }
    })
}

/// [`add_block_128`] with the VBMI rotation: the row's two cache lines by
/// two loads that never split a line, then each grid half by one two-table
/// byte permute (`vpermt2b`) with the stream's indices `(D + t) mod 128`;
/// for the high half the same indices with the tables swapped, which flips
/// index bit 6: `(D + 64 + t) mod 128`. Slower than the blend when the
/// rows are in L1, faster when they come from L2, as in a real vote (see
/// the module docs of `vote`).
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vbmi")]
fn add_block_128_permute(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    out: BlockSums<'_>,
    streams: &mut Vec<Stream>,
) -> VoteTop {
    // The closure inherits this function's target features.
    add_block_128(slabs, corr, out, streams, false, |row, s, _| {
        // SAFETY: `row` is row 0 ..= N + 2 of a slab, whose 128 bytes lie
        // inside `padded` (asserted by `add_block_128`), as do the 64 of
        // `rotation`.
        let (first, second, index) = unsafe {
            (
                _mm512_loadu_si512(row.cast()),
                _mm512_loadu_si512(row.add(64).cast()),
                _mm512_loadu_si512(s.rotation.as_ptr().cast()),
            )
        };
        [
            _mm512_permutex2var_epi8(first, index, second),
            _mm512_permutex2var_epi8(second, index, first),
        ]
    })
}

/// N = 128, Φ outermost in blocks of [`PHI_ROWS`] rows, so that those grid
/// rows (128 sums each, four registers) never leave the registers; for each
/// block each correspondence adds its slab rows `R = (Φ − A_i) mod N`, so
/// over all Φ every slab is read once, as interleaved sequential streams.
/// A block's rows are contiguous (the slab repeats its first rows after
/// its last, see `LutTable::costs`), so they are read at fixed offsets from
/// one base per stream.
///
/// Rotation: grid columns Θ = 64h..64h + 64 are the row's entries from
/// `(D + 64h) mod N` on; `halves(row, stream, low_plain)` returns both
/// halves of the row at `row`. With `by_plain_half` the streams are grouped
/// by which half wraps (their order does not change the integer sums), and
/// `low_plain` is constant within a group, so the inner loops do not
/// branch.
///
/// Widening without shuffles: a 64-byte vector `w` read as 32 16-bit lanes
/// is `even + 256 · odd` (entries 2t and 2t + 1), so the registers hold
/// `Σ w` and `Σ (w >> 8)` per half, and `Σ even = Σ w − 256 · Σ odd` modulo
/// 2¹⁶ is exact, because both sums are below 2¹⁶.
///
/// Returns what [`summarise_voted`] needs of the levels written (nothing
/// taken when the sums are added to a 16-bit grid).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn add_block_128(
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    mut out: BlockSums<'_>,
    streams: &mut Vec<Stream>,
    by_plain_half: bool,
    halves: impl Fn(*const u8, &Stream, bool) -> [__m512i; 2],
) -> VoteTop {
    const N: usize = 128;
    let padded = slabs.padded;
    assert_eq!(
        slabs.stride,
        (N + REPEATED_ROWS) * N,
        "slabs with repeated rows"
    );
    streams.clear();
    let iota = bytes_vector(&IOTA);
    for c in corr {
        let (a_i, d) = shifts(N, c);
        let (plain, wrap) = if d < 64 { (d, d + 64) } else { (d - 64, d) };
        let slab = PAD_BEFORE + usize::from(c.z) * slabs.stride;
        // Every load reads within `slab − 64 .. slab + stride + 64`.
        assert!(
            slab >= 64 && slab + slabs.stride + 64 <= padded.len(),
            "the padding covers every load"
        );
        let mut rotation = [0u8; 64];
        // d < 128: the byte sums stay below 256, the mask takes them mod N.
        let indices = _mm512_and_si512(
            _mm512_add_epi8(iota, _mm512_set1_epi8(d as i8)),
            _mm512_set1_epi8((N - 1) as i8),
        );
        // SAFETY: `rotation` holds 64 writable bytes; unaligned store.
        unsafe { _mm512_storeu_si512(rotation.as_mut_ptr().cast(), indices) }
        streams.push(Stream {
            slab,
            a_i,
            plain,
            wrap,
            from_first: if wrap <= 64 {
                u64::MAX
            } else {
                (1 << (N - wrap)) - 1
            },
            low_plain: d < 64,
            rotation,
        });
    }
    let split = if by_plain_half {
        streams.sort_unstable_by_key(|s| !s.low_plain);
        streams.partition_point(|s| s.low_plain)
    } else {
        streams.len()
    };
    let (low_plain, high_plain) = streams.split_at(split);
    const EVEN_ODD: [[u8; 64]; 2] = [interleave_indices(0), interleave_indices(16)];
    let [first_pairs, second_pairs] = EVEN_ODD.map(|i| bytes_vector(&i));
    let p = padded.as_ptr();
    let mut top = VoteTop::new();
    let mut running = top.running;
    for phi0 in (0..N).step_by(PHI_ROWS) {
        // Per row j: Σ w and Σ odd of the low half (Θ < 64), then the high.
        let mut sums = [[_mm512_setzero_si512(); 4]; PHI_ROWS];
        for (group, low_plain) in [(low_plain, true), (high_plain, false)] {
            for s in group {
                // Rows R₀ = (Φ₀ − A_i) mod N .. R₀ + PHI_ROWS, contiguous.
                let base = p.wrapping_add(s.slab + (phi0 + N - s.a_i) % N * N);
                for (j, sums) in sums.iter_mut().enumerate() {
                    let halves = halves(base.wrapping_add(j * N), s, low_plain);
                    for (h, w) in halves.into_iter().enumerate() {
                        sums[2 * h] = _mm512_add_epi16(sums[2 * h], w);
                        sums[2 * h + 1] =
                            _mm512_add_epi16(sums[2 * h + 1], _mm512_srli_epi16::<8>(w));
                    }
                }
            }
        }
        let pairs = [first_pairs, second_pairs];
        let cells = phi0 * N..(phi0 + PHI_ROWS) * N;
        match &mut out {
            BlockSums::Add(acc) => {
                for (row, sums) in acc[cells].chunks_exact_mut(N).zip(&sums) {
                    for h in 0..2 {
                        let (all, odd) = (sums[2 * h], sums[2 * h + 1]);
                        let even = _mm512_sub_epi16(all, _mm512_slli_epi16::<8>(odd));
                        for (k, &pairs) in pairs.iter().enumerate() {
                            let sums = _mm512_permutex2var_epi16(even, pairs, odd);
                            add_to(row, 64 * h + 32 * k, sums);
                        }
                    }
                }
            }
            BlockSums::Costs(costs) => {
                for (row, sums) in costs[cells].chunks_exact_mut(N).zip(&sums) {
                    let (low, high) = row.split_at_mut(64);
                    store_costs(low, top.half::<0>(sums[0], sums[1], pairs));
                    store_costs(high, top.half::<1>(sums[2], sums[3], pairs));
                }
                running[phi0 / PHI_ROWS] = top.smallest();
            }
        }
    }
    top.running = running;
    top
}

/// Writes 64 cost sums `sums` (32 per vector) into `cells`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn store_costs(cells: &mut [u16], sums: [__m512i; 2]) {
    for (cells, sums) in cells.chunks_exact_mut(32).zip(sums) {
        // SAFETY: `cells` holds 32 writable u16; unaligned store.
        unsafe { _mm512_storeu_si512(cells.as_mut_ptr().cast(), sums) }
    }
}

/// Blocks of [`PHI_ROWS`] grid rows for N = 128.
const BLOCKS_128: usize = 128 / PHI_ROWS;

/// What the N = 128 vote of a single block gathers for the summary while
/// it writes the levels, from its 16-bit cost sums (a level is minus a
/// cost sum; one vector of them holds 32, in any order): per lane the two
/// smallest sums with multiplicity, in [`WAYS`] independent pairs, and
/// after each block of [`PHI_ROWS`] grid rows the smallest so far per
/// lane, which tells the summary the block where the first maximum is.
struct VoteTop {
    first: [__m512i; WAYS],
    second: [__m512i; WAYS],
    /// `running[b]`: per lane the smallest sum in blocks `0..=b`.
    running: [__m512i; BLOCKS_128],
}

impl VoteTop {
    /// Nothing taken yet.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn new() -> Self {
        let max = [_mm512_set1_epi16(-1); WAYS];
        Self {
            first: max,
            second: max,
            running: [_mm512_set1_epi16(-1); BLOCKS_128],
        }
    }

    /// Takes 32 cost sums into pair `way`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn take(&mut self, way: usize, v: __m512i) {
        let (first, second) = (&mut self.first[way], &mut self.second[way]);
        *second = _mm512_min_epu16(*second, _mm512_max_epu16(*first, v));
        *first = _mm512_min_epu16(*first, v);
    }

    /// Per lane the smallest sum taken so far.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn smallest(&self) -> __m512i {
        let f = &self.first;
        _mm512_min_epu16(_mm512_min_epu16(f[0], f[1]), _mm512_min_epu16(f[2], f[3]))
    }

    /// The 64 cost sums of half `H` of a grid row from its `Σ w` and
    /// `Σ odd` (see [`add_block_128`]), taken into pairs `2H` and `2H + 1`,
    /// in Θ order: `pairs` are the permutes that interleave the even and
    /// odd entries again.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn half<const H: usize>(
        &mut self,
        all: __m512i,
        odd: __m512i,
        pairs: [__m512i; 2],
    ) -> [__m512i; 2] {
        let even = _mm512_sub_epi16(all, _mm512_slli_epi16::<8>(odd));
        self.take(2 * H, even);
        self.take(2 * H + 1, odd);
        pairs.map(|pairs| _mm512_permutex2var_epi16(even, pairs, odd))
    }

    /// The same values as levels in a [`TopTwo`]: the two largest levels
    /// of a lane class are among the levels of its pairs' two smallest sums.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn levels(&self) -> TopTwo {
        let zero = _mm512_setzero_si512();
        let mut top = TopTwo::new();
        for k in 0..WAYS {
            for sums in [self.first[k], self.second[k]] {
                for half in [
                    _mm512_castsi512_si256(sums),
                    _mm512_extracti64x4_epi64::<1>(sums),
                ] {
                    top.take(k, _mm512_sub_epi32(zero, _mm512_cvtepu16_epi32(half)));
                }
            }
        }
        top
    }

    /// The first block holding the cost sum `least`, the smallest taken.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn first_block_with(&self, least: u16) -> usize {
        let least = _mm512_set1_epi16(least as i16);
        self.running
            .iter()
            .position(|&r| _mm512_cmpeq_epi16_mask(r, least) != 0)
            .expect("the running minimum reaches the smallest sum")
    }
}

/// `0, 1, …, 63`.
const IOTA: [u8; 64] = {
    let mut bytes = [0u8; 64];
    let mut t = 0;
    while t < 64 {
        bytes[t] = t as u8;
        t += 1;
    }
    bytes
};

/// Grid rows the N = 128 kernel keeps in registers at once.
const PHI_ROWS: usize = 4;
const _: () = assert!(
    PHI_ROWS - 1 <= REPEATED_ROWS && 128 % PHI_ROWS == 0,
    "a block's rows are contiguous"
);

/// 16-bit permute indices that interleave lanes `from..from + 16` of two
/// vectors: `a[from], b[from], a[from + 1], …` (b's lanes are 32..64).
const fn interleave_indices(from: u16) -> [u8; 64] {
    let mut bytes = [0u8; 64];
    let mut t = 0;
    while t < 32 {
        let lane = from + t as u16 / 2 + if t % 2 == 1 { 32 } else { 0 };
        let le = lane.to_le_bytes();
        bytes[2 * t] = le[0];
        bytes[2 * t + 1] = le[1];
        t += 1;
    }
    bytes
}

/// N = 16, slabs stored pre-rotated with doubled rows (see `LutTable`):
/// the grid (256 sums) stays in eight registers. Per correspondence the 16
/// rows for Φ = 0..16 are one contiguous 256-byte run (rows `(−A_i) mod N..`
/// of block `D` of the slab), four loads of four rows (one per 128-bit
/// lane) already in Θ order, widened as in the N = 128 kernel: `all[m]`
/// sums the bytes read as 16-bit lanes, `odd[m]` their high bytes.
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn add_block_16(slabs: &Slabs<'_>, corr: &[BinnedCorrespondence], acc: &mut [u16]) {
    const N: usize = 16;
    const BLOCK: usize = 2 * N * N;
    let padded = slabs.padded;
    assert!(
        slabs.stride == N * BLOCK && PAD_BEFORE + N * slabs.stride <= padded.len(),
        "pre-rotated slabs with doubled rows"
    );
    let mut all = [_mm512_setzero_si512(); 4];
    let mut odd = [_mm512_setzero_si512(); 4];
    for c in corr {
        let (a_i, d) = shifts(N, c);
        let start = PAD_BEFORE + usize::from(c.z) * slabs.stride + d * BLOCK + (N - a_i) % N * N;
        for m in 0..4 {
            // SAFETY: `start` is at most row N − 1 of a block of 2N rows, so
            // the 256 bytes from it lie in that block, inside `padded`
            // (asserted above).
            let w = unsafe { _mm512_loadu_si512(padded.as_ptr().add(start + 64 * m).cast()) };
            all[m] = _mm512_add_epi16(all[m], w);
            odd[m] = _mm512_add_epi16(odd[m], _mm512_srli_epi16::<8>(w));
        }
    }
    // Row Φ = 4m + L is lane L of lo[m] (Θ = 0..8) followed by lane L of
    // hi[m] (Θ = 8..16).
    const FIRST: [u8; 64] = lane_pairs(0);
    const SECOND: [u8; 64] = lane_pairs(4);
    let (first, second) = (bytes_vector(&FIRST), bytes_vector(&SECOND));
    for m in 0..4 {
        let even = _mm512_sub_epi16(all[m], _mm512_slli_epi16::<8>(odd[m]));
        let lo = _mm512_unpacklo_epi16(even, odd[m]);
        let hi = _mm512_unpackhi_epi16(even, odd[m]);
        add_to(acc, 64 * m, _mm512_permutex2var_epi64(lo, first, hi));
        add_to(acc, 64 * m + 32, _mm512_permutex2var_epi64(lo, second, hi));
    }
}

/// 64-bit permute indices that interleave the 128-bit lanes `from / 2` and
/// `from / 2 + 1` of two vectors: `a[from..from + 2], b[from..from + 2],
/// a[from + 2..from + 4], b[from + 2..from + 4]` (b's quadwords are 8..16).
const fn lane_pairs(from: u64) -> [u8; 64] {
    let order = [
        from,
        from + 1,
        from + 8,
        from + 9,
        from + 2,
        from + 3,
        from + 10,
        from + 11,
    ];
    let mut bytes = [0u8; 64];
    let mut i = 0;
    while i < 8 {
        let le = order[i].to_le_bytes();
        let mut j = 0;
        while j < 8 {
            bytes[8 * i + j] = le[j];
            j += 1;
        }
        i += 1;
    }
    bytes
}

/// 16 values of a grid from `grid[at..at + 16]`.
#[inline(always)]
fn load_i32(grid: &[i32], at: usize) -> __m512i {
    let chunk = &grid[at..at + 16];
    // SAFETY: `chunk` holds 16 readable i32; unaligned load. Called only
    // from functions with AVX-512F enabled.
    unsafe { _mm512_loadu_si512(chunk.as_ptr().cast()) }
}

/// Independent pairs of registers in [`TopTwo`].
const WAYS: usize = 4;

/// Per lane (index mod 16) the two largest values taken, with
/// multiplicity, in [`WAYS`] independent pairs of registers (one pair would
/// be a chain of dependent max operations).
#[derive(Clone, Copy)]
struct TopTwo {
    first: [__m512i; WAYS],
    second: [__m512i; WAYS],
}

impl TopTwo {
    /// Nothing taken yet.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn new() -> Self {
        let min = [_mm512_set1_epi32(i32::MIN); WAYS];
        Self {
            first: min,
            second: min,
        }
    }

    /// Takes 16 values, one per lane, into pair `way`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn take(&mut self, way: usize, v: __m512i) {
        let (first, second) = (&mut self.first[way], &mut self.second[way]);
        *second = _mm512_max_epi32(*second, _mm512_min_epi32(*first, v));
        *first = _mm512_max_epi32(*first, v);
    }

    /// The pairs merged: the two largest of a union are its largest first
    /// and the largest of the seconds and the smaller first, whatever the
    /// order.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn merged(&self) -> (__m512i, __m512i) {
        let mut merged = (self.first[0], self.second[0]);
        for k in 1..WAYS {
            let (f, s) = merged;
            merged = (
                _mm512_max_epi32(f, self.first[k]),
                _mm512_max_epi32(
                    _mm512_max_epi32(s, self.second[k]),
                    _mm512_min_epi32(f, self.first[k]),
                ),
            );
        }
        merged
    }
}

/// The summary of `super::summarise`, bit for bit: the first maximum and
/// the second value from one pass keeping each lane's two largest values,
/// the sum with [`terms16`] on 16 lanes in the lane order of `rest_sum`.
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn summarise(grid: &[i32], scale: f64) -> Summary {
    let body = grid.len() - grid.len() % SUM_LANES;
    let mut top = TopTwo::new();
    let ways = body - body % (WAYS * SUM_LANES);
    for values in grid[..ways].chunks_exact(WAYS * SUM_LANES) {
        for k in 0..WAYS {
            top.take(k, load_i32(values, k * SUM_LANES));
        }
    }
    for values in grid[ways..body].chunks_exact(SUM_LANES) {
        top.take(0, load_i32(values, 0));
    }
    summarise_top(grid, &top, |_| 0, scale)
}

/// [`summarise`] of the last [`vote`]'s sums: for the N = 128 kernel's
/// single block with what it gathered as it wrote the 16-bit cost sums
/// (every sum, and no tail: N² is a multiple of 16), without a pass to find
/// the top two, looking for the first maximum from the first block of rows
/// that holds it, and reading 16 bits per pose.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn summarise_voted(scratch: &LutScratch, top: Option<VoteTop>, scale: f64) -> Summary {
    let Some(top) = top else {
        return summarise(&scratch.levels, scale);
    };
    let costs = &scratch.block[..];
    debug_assert!(scratch.costs_only, "the vote left the cost sums");
    debug_assert_eq!(costs.len(), BLOCKS_128 * PHI_ROWS * 128, "no tail");
    let (max, next) = top_values(&top.levels(), &[]);
    // The largest level is minus the smallest of the sums.
    let least = u16::try_from(-i64::from(max)).expect("a level of one block");
    let from = top.first_block_with(least) * PHI_ROWS * 128;
    let argmax = first_cost_index(costs, from, least);
    finish_summary(argmax, max, next, scale, |exp| {
        rest_sum(&Costs(costs), argmax, next, exp)
    })
}

/// The first index of `cost` in `costs` (whose length is a multiple of
/// 32), which holds it and not before `from` (a multiple of 32).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn first_cost_index(costs: &[u16], from: usize, cost: u16) -> usize {
    let target = _mm512_set1_epi16(cost as i16);
    let hit = costs[from..]
        .chunks_exact(32)
        .enumerate()
        .find_map(|(k, chunk)| {
            // SAFETY: `chunk` holds 32 readable u16; unaligned load.
            let v = unsafe { _mm512_loadu_si512(chunk.as_ptr().cast()) };
            let hits = _mm512_cmpeq_epi16_mask(v, target);
            (hits != 0).then(|| 32 * k + hits.trailing_zeros() as usize)
        });
    from + hit.expect("the sums hold their minimum from `from` on")
}

/// [`summarise`] once every value of the body (all but the last
/// `len mod 16`) is in `top`; `scan_from(max)` is a multiple of 16 that
/// the first index of the maximum is not below.
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn summarise_top(
    grid: &[i32],
    top: &TopTwo,
    scan_from: impl FnOnce(i32) -> usize,
    scale: f64,
) -> Summary {
    let body = grid.len() - grid.len() % SUM_LANES;
    let (max, next) = top_values(top, &grid[body..]);
    let argmax = first_index_of(grid, scan_from(max), body, max);
    finish_summary(argmax, max, next, scale, |exp| {
        rest_sum(&Levels(grid), argmax, next, exp)
    })
}

/// The largest value and the second largest with multiplicity of the
/// values in `top` and `tail`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn top_values(top: &TopTwo, tail: &[i32]) -> (i32, i32) {
    let (first, second) = top.merged();
    // The two largest values with multiplicity: over the lanes' largest,
    // then the larger of the lanes' second largest and the largest lane
    // value left after taking out one lane holding the maximum; then the
    // tail.
    let (mut max, mut next) = (i32::MIN, i32::MIN);
    let mut take = |v: i32| {
        if v > max {
            next = max;
            max = v;
        } else if v > next {
            next = v;
        }
    };
    let lane_max = _mm512_reduce_max_epi32(first);
    let at_max = _mm512_cmpeq_epi32_mask(first, _mm512_set1_epi32(lane_max));
    // Clear the lowest set bit: the other lanes holding the maximum stay.
    let others = _mm512_mask_mov_epi32(
        _mm512_set1_epi32(i32::MIN),
        !(at_max & at_max.wrapping_neg()),
        first,
    );
    take(lane_max);
    take(_mm512_reduce_max_epi32(others).max(_mm512_reduce_max_epi32(second)));
    for &v in tail {
        take(v);
    }
    (max, next)
}

/// The first index of `value` in `grid`, which holds it and not before
/// `from` (a multiple of 16).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn first_index_of(grid: &[i32], from: usize, body: usize, value: i32) -> usize {
    let target = _mm512_set1_epi32(value);
    for at in (from..body).step_by(SUM_LANES) {
        let hits = _mm512_cmpeq_epi32_mask(load_i32(grid, at), target);
        if hits != 0 {
            return at + hits.trailing_zeros() as usize;
        }
    }
    body + grid[body..]
        .iter()
        .position(|&v| v == value)
        .expect("the grid holds its maximum")
}

/// [`LevelExp`] in registers for [`terms16`]: each 32-entry table is two
/// vectors, looked up with one `vpermt2ps` (which reads the low five bits
/// of each index), and the shift level, the cap and the shift counts in
/// every lane.
///
/// With `x = d << b` (`b = F − s`, [`LevelExp::parts`]) the digit at bit
/// `p ≥ b` of `x` is the one at bit `p − b` of `d`, so for F ≥ 10 the upper
/// digits are read from `d` with one right shift each, and the lowest,
/// `(d << b) & 31`, is a lookup of `d`'s low five bits in the lowest
/// digit's table remapped to entries `(m << b) & 31`: the same indices and
/// entries as [`LevelExp::term`], one shift fewer per term. For F = 5 (at
/// most 2⁵ levels per nat, where `b` can pass 5) the terms take `x`
/// itself, as `LevelExp::term` does.
#[derive(Clone, Copy)]
struct TermParams {
    hi: [__m512; 2],
    l5: [__m512; 2],
    l10: [__m512; 2],
    l15: [__m512; 2],
    shift: __m512i,
    zero_from: __m512i,
    /// For F = 5: `b`; above: the right shifts of `d` to the digits at
    /// bits F, F − 5 (and F − 10) of `x`.
    counts: [__m512i; 3],
}

impl TermParams {
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn new(exp: LevelExp, shift: i32) -> Self {
        let halves = |table: &[f32; 32]| {
            // SAFETY: `table` holds 32 readable f32, 16 per load.
            unsafe {
                [
                    _mm512_loadu_ps(table.as_ptr()),
                    _mm512_loadu_ps(table.as_ptr().add(16)),
                ]
            }
        };
        let (zero_from, b) = exp.parts();
        // b ≤ 21 (see `LevelExp::new`), so every count below is in 0..32.
        let b = b as i32;
        let remapped = |table: &[f32; 32]| {
            let t = halves(table);
            let index = |from: i32| {
                let m = _mm512_add_epi32(bytes_vector(&LANE_INDICES), _mm512_set1_epi32(from));
                _mm512_and_si512(
                    _mm512_sllv_epi32(m, _mm512_set1_epi32(b)),
                    _mm512_set1_epi32(31),
                )
            };
            [
                _mm512_permutex2var_ps(t[0], index(0), t[1]),
                _mm512_permutex2var_ps(t[0], index(16), t[1]),
            ]
        };
        let digits = exp.digits();
        let fraction_bits = 5 * (digits as i32 - 1);
        let count = |p: i32| _mm512_set1_epi32(if digits == 2 { b } else { p - b });
        Self {
            hi: halves(&exp_tables::HI),
            l5: halves(&exp_tables::L5),
            l10: if digits == 3 {
                remapped(&exp_tables::L10)
            } else {
                halves(&exp_tables::L10)
            },
            l15: if digits == 4 {
                remapped(&exp_tables::L15)
            } else {
                halves(&exp_tables::L15)
            },
            shift: _mm512_set1_epi32(shift),
            // The cap is below 2³¹ (see `LevelExp::new`).
            zero_from: _mm512_set1_epi32(zero_from as i32),
            counts: [
                count(fraction_bits),
                count(fraction_bits - 5),
                count(fraction_bits - 10),
            ],
        }
    }
}

/// `0, 1, …, 15` as 32-bit lanes.
const LANE_INDICES: [u8; 64] = {
    let mut bytes = [0u8; 64];
    let mut lane = 0;
    while lane < 16 {
        bytes[4 * lane] = lane as u8;
        lane += 1;
    }
    bytes
};

/// Level sums as [`rest_sum`] reads them: 32-bit levels or the 16-bit
/// cost sums they are minus. The methods are called only from functions
/// with AVX-512 F and BW enabled.
trait Grid {
    /// Values.
    fn len(&self) -> usize;
    /// `shift − level` of the 16 levels from `at`, wrapping (negative only
    /// above `shift`, at the skipped maximum).
    fn differences(&self, at: usize, shift: __m512i) -> __m512i;
    /// Level `i`.
    fn level(&self, i: usize) -> i32;
}

/// 32-bit levels.
struct Levels<'a>(&'a [i32]);

/// 16-bit cost sums, each minus a level.
struct Costs<'a>(&'a [u16]);

impl Grid for Levels<'_> {
    #[inline(always)]
    fn len(&self) -> usize {
        self.0.len()
    }

    #[inline(always)]
    fn differences(&self, at: usize, shift: __m512i) -> __m512i {
        let levels = load_i32(self.0, at);
        // SAFETY: AVX-512F is enabled in every caller (see `Grid`).
        unsafe { _mm512_sub_epi32(shift, levels) }
    }

    #[inline(always)]
    fn level(&self, i: usize) -> i32 {
        self.0[i]
    }
}

impl Grid for Costs<'_> {
    #[inline(always)]
    fn len(&self) -> usize {
        self.0.len()
    }

    #[inline(always)]
    fn differences(&self, at: usize, shift: __m512i) -> __m512i {
        let chunk = &self.0[at..at + 16];
        // SAFETY: `chunk` holds 16 readable u16 (32 bytes, an unaligned
        // load); AVX-512F is enabled in every caller (see `Grid`).
        unsafe {
            let costs = _mm512_cvtepu16_epi32(_mm256_loadu_si256(chunk.as_ptr().cast()));
            _mm512_add_epi32(shift, costs)
        }
    }

    #[inline(always)]
    fn level(&self, i: usize) -> i32 {
        -i32::from(self.0[i])
    }
}

/// `LevelExp::term` on 16 lanes for `LevelExp::digits() == DIGITS` from
/// the differences `shift − v`, the same integers and the same products in
/// the same order, so each lane is bit-identical to it.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn terms16<const DIGITS: u32>(differences: __m512i, t: &TermParams) -> __m512 {
    let look =
        |table: &[__m512; 2], index: __m512i| _mm512_permutex2var_ps(table[0], index, table[1]);
    // Unsigned: a negative difference (only at the skipped maximum) is
    // capped like a large one.
    let d = _mm512_min_epu32(differences, t.zero_from);
    let digit = |k: usize| _mm512_srlv_epi32(d, t.counts[k]);
    match DIGITS {
        2 => {
            let x = _mm512_sllv_epi32(d, t.counts[0]);
            let h = _mm512_min_epu32(_mm512_srli_epi32::<5>(x), _mm512_set1_epi32(31));
            _mm512_mul_ps(look(&t.hi, h), look(&t.l5, x))
        }
        // For s > 5 the capped x is at most 31 nats: h needs no clamp.
        3 => {
            let p = _mm512_mul_ps(look(&t.hi, digit(0)), look(&t.l5, digit(1)));
            _mm512_mul_ps(p, look(&t.l10, d))
        }
        _ => {
            let p = _mm512_mul_ps(look(&t.hi, digit(0)), look(&t.l5, digit(1)));
            let p = _mm512_mul_ps(p, look(&t.l10, digit(2)));
            _mm512_mul_ps(p, look(&t.l15, d))
        }
    }
}

/// `super::rest_sum` on 16 lanes at a time: [`SUM_GROUP`] chunks are
/// evaluated together, added in f32 as the scalar lanes are, then lanes
/// 0..8 and 8..16 go to two registers of f64 sums. A group whose terms are
/// all exact zeros is skipped (skipping zeros changes nothing).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn rest_sum(grid: &impl Grid, skip: usize, shift: i32, exp: LevelExp) -> f64 {
    match exp.digits() {
        2 => rest_sum_with::<2>(grid, skip, shift, exp),
        3 => rest_sum_with::<3>(grid, skip, shift, exp),
        _ => rest_sum_with::<4>(grid, skip, shift, exp),
    }
}

/// The f32 sum `(t₀ + t₁) + (t₂ + t₃)` of the terms of the group of
/// [`SUM_GROUP`] chunks at `at` (without index `skip`, if given), or
/// `None` if every difference is at least the cap (every term an exact
/// zero, or the skipped one; leaving out zeros changes no bit of a sum of
/// non-negative terms).
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn group_sum<const DIGITS: u32>(
    grid: &impl Grid,
    at: usize,
    skip: Option<usize>,
    params: &TermParams,
) -> Option<__m512> {
    let d: [__m512i; SUM_GROUP] =
        std::array::from_fn(|j| grid.differences(at + j * SUM_LANES, params.shift));
    let least = _mm512_min_epu32(_mm512_min_epu32(d[0], d[1]), _mm512_min_epu32(d[2], d[3]));
    if _mm512_cmplt_epu32_mask(least, params.zero_from) == 0 {
        return None;
    }
    let t: [__m512; SUM_GROUP] = std::array::from_fn(|j| {
        let terms = terms16::<DIGITS>(d[j], params);
        let from = at + j * SUM_LANES;
        match skip {
            Some(skip) if (from..from + SUM_LANES).contains(&skip) => {
                _mm512_maskz_mov_ps(!(1u16 << (skip - from)), terms)
            }
            _ => terms,
        }
    });
    Some(_mm512_add_ps(
        _mm512_add_ps(t[0], t[1]),
        _mm512_add_ps(t[2], t[3]),
    ))
}

/// [`rest_sum`] for `LevelExp::digits() == DIGITS`. Only the group
/// holding `skip` checks its chunks for it.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq")]
fn rest_sum_with<const DIGITS: u32>(
    grid: &impl Grid,
    skip: usize,
    shift: i32,
    exp: LevelExp,
) -> f64 {
    let body = grid.len() - grid.len() % SUM_LANES;
    let params = TermParams::new(exp, shift);
    let (mut low, mut high) = (_mm512_setzero_pd(), _mm512_setzero_pd());
    let mut add = |terms: __m512| {
        low = _mm512_add_pd(low, _mm512_cvtps_pd(_mm512_castps512_ps256(terms)));
        high = _mm512_add_pd(high, _mm512_cvtps_pd(_mm512_extractf32x8_ps::<1>(terms)));
    };
    let group = SUM_GROUP * SUM_LANES;
    let groups = body - body % group;
    // The start of the group holding `skip` (`groups` if none does).
    let skip_group = if skip < groups {
        skip - skip % group
    } else {
        groups
    };
    for at in (0..groups).step_by(group) {
        let t = if at == skip_group {
            group_sum::<DIGITS>(grid, at, Some(skip), &params)
        } else {
            group_sum::<DIGITS>(grid, at, None, &params)
        };
        if let Some(t) = t {
            add(t);
        }
    }
    for at in (groups..body).step_by(SUM_LANES) {
        let t = terms16::<DIGITS>(grid.differences(at, params.shift), &params);
        add(if (at..at + SUM_LANES).contains(&skip) {
            _mm512_maskz_mov_ps(!(1u16 << (skip - at)), t)
        } else {
            t
        });
    }
    let mut lanes = [0f64; SUM_LANES];
    // SAFETY: `lanes` holds 16 writable f64, 8 per store.
    unsafe {
        _mm512_storeu_pd(lanes.as_mut_ptr(), low);
        _mm512_storeu_pd(lanes.as_mut_ptr().add(8), high);
    }
    let mut total = fold_lanes(&lanes);
    for i in body..grid.len() {
        if i != skip {
            total += f64::from(exp.term(grid.level(i), shift));
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use std::arch::x86_64::_mm512_storeu_ps;

    use super::*;

    /// `terms16` on the 16 values from `v`.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq")]
    fn terms_of(v: &[i32; 16], shift: i32, exp: LevelExp) -> [f32; 16] {
        let params = TermParams::new(exp, shift);
        let v = _mm512_sub_epi32(params.shift, load_i32(v, 0));
        let t = match exp.digits() {
            2 => terms16::<2>(v, &params),
            3 => terms16::<3>(v, &params),
            _ => terms16::<4>(v, &params),
        };
        let mut out = [0f32; 16];
        // SAFETY: `out` holds 16 writable f32.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), t) }
        out
    }

    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512f", cpu_has = "avx512bw", cpu_has = "avx512dq")),
        ignore = "the CPU has no AVX-512F/BW/DQ"
    )]
    fn terms16_is_level_exp_term_bit_for_bit() {
        assert!(detected(), "the CPU was built for AVX-512 but lacks it");
        for (s, exp, shift, values) in crate::tests::term_cases() {
            for chunk in values.chunks(16) {
                let mut v = [shift; 16];
                v[..chunk.len()].copy_from_slice(chunk);
                // SAFETY: the features were detected above.
                let got = unsafe { terms_of(&v, shift, exp) };
                for (&v, &got) in v.iter().zip(&got) {
                    let want = exp.term(v, shift);
                    assert_eq!(got.to_bits(), want.to_bits(), "scale 2^{s}, level {v}");
                }
            }
        }
    }

    #[test]
    #[cfg_attr(
        not(all(cpu_has = "avx512f", cpu_has = "avx512bw", cpu_has = "avx512dq")),
        ignore = "the CPU has no AVX-512F/BW/DQ"
    )]
    fn summarise_is_the_portable_summary_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        use rand_pcg::Pcg64;
        assert!(detected(), "the CPU was built for AVX-512 but lacks it");
        let mut rng = Pcg64::seed_from_u64(17);
        // Lengths with and without a tail past the 64-value blocks.
        for len in [4, 16, 100, 256, 1000, 16_384] {
            for case in 0..40 {
                let spread = [3, 40, 5_000, 2_000_000][case % 4];
                let mut grid: Vec<i32> = (0..len).map(|_| -rng.random_range(0..spread)).collect();
                // Plant the maximum once or twice (a tie), anywhere.
                let top = 1 + rng.random_range(0..100);
                let at = rng.random_range(0..len);
                grid[at] = top;
                if case % 3 == 0 {
                    grid[rng.random_range(0..len)] = top;
                } else if case % 3 == 1 && len > 16 {
                    // The runner-up in the maximum's lane, 16 or 48 values
                    // on: another of the summary's register pairs.
                    grid[(at + [16, 48][case % 2]) % len] = top - 1;
                }
                for scale in [32.0, 128.0, 0.5] {
                    let want = crate::vote::summarise(len, &grid, scale);
                    // SAFETY: the features were detected above.
                    let got = unsafe { summarise(&grid, scale) };
                    assert_eq!(got.argmax, want.argmax, "len {len}, case {case}");
                    assert_eq!(got.gap_levels, want.gap_levels, "len {len}, case {case}");
                    assert_eq!(got.rest_sum.to_bits(), want.rest_sum.to_bits());
                }
            }
        }
    }
}
