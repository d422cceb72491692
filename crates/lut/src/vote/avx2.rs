//! Hand-written AVX2 inner loops of the vote for the presets N = 16 and
//! N = 128 (the other N take the portable loop compiled with AVX2). They add
//! the same bytes into the same 16-bit sums as [`add_block_generic`], so the
//! sums, exact integers, are the same whatever the order.
//!
//! N = 16: the slabs are stored pre-rotated with doubled rows (see
//! `LutTable`), so a correspondence's grid is one contiguous run of 256
//! bytes, widened 16 at a time and added into half the grid held in eight
//! registers; the block is read twice, once per half.
//!
//! N = 128: correspondence-outer, as the portable loop (each slab is read
//! front to back, which the hardware prefetchers follow; a Φ-outer loop with
//! the grid row in registers, as the AVX-512 kernel has, was slower here
//! without its software prefetches): slab row `R` is added, rotated by `D`,
//! to grid row `(R + A_i) mod N` in L1. Each 16-byte piece of the rotated
//! row at `p = (D + 16k) mod N` is one unaligned load, except the piece that
//! wraps past the row's end: for it the bytes past the end come from a
//! second load `N` bytes earlier, chosen by a byte blend whose mask is a
//! window of [`WRAP_MASK`]. Every piece takes both loads and the blend (no
//! branch on the data); the mask keeps the first load everywhere but past
//! the row's end.

use std::arch::x86_64::{
    __m128i, __m256i, _mm_blendv_epi8, _mm_loadu_si128, _mm256_add_epi16, _mm256_cvtepu8_epi16,
    _mm256_loadu_si256, _mm256_setzero_si256, _mm256_storeu_si256,
};

use super::{BinnedCorrespondence, Slabs, add_block_generic, shifts};
use crate::table::PAD_BEFORE;

/// Adds each correspondence's shifted slab to `acc` (see
/// [`add_block_generic`]) with the loops of this module for N = 16 and 128.
#[target_feature(enable = "avx2")]
pub(super) fn add_block(
    n: usize,
    slabs: &Slabs<'_>,
    corr: &[BinnedCorrespondence],
    acc: &mut [u16],
) {
    match n {
        16 if slabs.stride == 2 * 16 * 16 * 16 => add_block_16(slabs, corr, acc),
        128 => add_block_128(slabs, corr, acc),
        _ => add_block_generic(n, slabs, corr, acc),
    }
}

/// 16 bytes of `bytes` from `at`, widened to 16-bit lanes.
#[inline]
#[target_feature(enable = "avx2")]
fn widened(bytes: &[u8], at: usize) -> __m256i {
    let piece: &[u8; 16] = bytes[at..at + 16].try_into().expect("16 bytes");
    // SAFETY: `piece` holds 16 readable bytes; unaligned load.
    _mm256_cvtepu8_epi16(unsafe { _mm_loadu_si128(piece.as_ptr().cast()) })
}

/// Adds eight registers of 16 sums to `acc[at..at + 128]`.
#[inline]
#[target_feature(enable = "avx2")]
fn add_to(acc: &mut [u16], at: usize, sums: &[__m256i; 8]) {
    let out: &mut [u16; 128] = (&mut acc[at..at + 128]).try_into().expect("128 sums");
    for (k, sum) in sums.iter().enumerate() {
        let lanes = out[16 * k..16 * k + 16].as_mut_ptr().cast::<__m256i>();
        // SAFETY: `lanes` points at 16 writable u16 of `out`; unaligned
        // load and store.
        unsafe { _mm256_storeu_si256(lanes, _mm256_add_epi16(_mm256_loadu_si256(lanes), *sum)) };
    }
}

#[target_feature(enable = "avx2")]
fn add_block_16(slabs: &Slabs<'_>, corr: &[BinnedCorrespondence], acc: &mut [u16]) {
    const N: usize = 16;
    const BLOCK: usize = 2 * N * N;
    for half in 0..2 {
        let mut sums = [_mm256_setzero_si256(); 8];
        for c in corr {
            let (a_i, d) = shifts(N, c);
            // Row (−A_i) mod N of block D: the grid's run (as the generic loop).
            let start = usize::from(c.z) * slabs.stride + d * BLOCK + (N - a_i) % N * N;
            let run = &slabs.costs[start + 128 * half..start + 128 * (half + 1)];
            for (k, sum) in sums.iter_mut().enumerate() {
                *sum = _mm256_add_epi16(*sum, widened(run, 16 * k));
            }
        }
        add_to(acc, 128 * half, &sums);
    }
}

/// `WRAP_MASK[i]` is `0xff` from `i = 128` on: the window from `p` marks
/// the bytes of a 16-byte piece at `p` of a 128-byte row that lie past its
/// end.
static WRAP_MASK: [u8; 128 + 16] = {
    let mut mask = [0u8; 128 + 16];
    let mut i = 128;
    while i < mask.len() {
        mask[i] = 0xff;
        i += 1;
    }
    mask
};

#[target_feature(enable = "avx2")]
fn add_block_128(slabs: &Slabs<'_>, corr: &[BinnedCorrespondence], acc: &mut [u16]) {
    const N: usize = 128;
    let padded = slabs.padded;
    assert!(acc.len() == N * N, "a grid of N² sums");
    for c in corr {
        let (a_i, d) = shifts(N, c);
        let slab = PAD_BEFORE + usize::from(c.z) * slabs.stride;
        // The loads reach N bytes before the slab (the previous slab, or
        // the padding before the first) and 16 past its last row (the
        // repeated rows).
        assert!(
            slab >= N && slab + N * N + 16 <= padded.len() && slabs.stride >= N * N + 16,
            "room for the loads around slab {}",
            c.z
        );
        let pieces: [(usize, __m128i); 8] = std::array::from_fn(|k| {
            let p = (d + 16 * k) % N;
            let mask = &WRAP_MASK[p..p + 16];
            // SAFETY: `mask` holds 16 readable bytes; unaligned load.
            (p, unsafe { _mm_loadu_si128(mask.as_ptr().cast()) })
        });
        for r in 0..N {
            let row = slab + r * N;
            let phi = (r + a_i) % N;
            // SAFETY: `phi · N + 128 ≤ N²` = `acc.len()` (asserted above).
            let out = unsafe { acc.as_mut_ptr().add(phi * N) };
            for (k, &(p, mask)) in pieces.iter().enumerate() {
                // The bytes past the row's end (at most 15: the next row or
                // the repeated rows) are replaced by the row's first bytes,
                // read from `N` earlier.
                // SAFETY: `row + p − N ≥ slab − N ≥ 0` and `row + p + 16 ≤
                // slab + N² + 16 ≤ padded.len()` (asserted above).
                let bytes = unsafe {
                    let at = padded.as_ptr().add(row + p);
                    _mm_blendv_epi8(
                        _mm_loadu_si128(at.cast()),
                        _mm_loadu_si128(at.sub(N).cast()),
                        mask,
                    )
                };
                // SAFETY: `out + 16k + 16 ≤ out + 128`, inside `acc`;
                // unaligned load and store.
                unsafe {
                    let lanes = out.add(16 * k).cast::<__m256i>();
                    let sum =
                        _mm256_add_epi16(_mm256_loadu_si256(lanes), _mm256_cvtepu8_epi16(bytes));
                    _mm256_storeu_si256(lanes, sum);
                }
            }
        }
    }
}
