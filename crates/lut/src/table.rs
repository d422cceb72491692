//! The trained table: `log h` over `(X, Y, Z)`, its header and its file
//! format.
//!
//! # File layout (format version 3, all integers and floats little-endian)
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `b"VSIMLUT\0"` |
//! | 8 | 4 | format version, u32 (= 3) |
//! | 12 | 4 | N, u32 |
//! | 16 | 4 | z definition tag, u32 (1 = `tan_elevation_atan2`, 2 = `elevation_atan2`) |
//! | 20 | 8 | α, f64 |
//! | 28 | 8 | minimum baseline, metres, f64 |
//! | 36 | 32 | training-set hash |
//! | 68 | 8 | training pairs used, u64 |
//! | 76 | 8 | correspondences counted, u64 |
//! | 84 | 8 | training pairs skipped by the baseline cut, u64 |
//! | 92 | 8 | smoothing kernel σ, radians, f64 |
//! | 100 | 8 N³ | counts, u64, index `(X · N + Y) · N + Z` |
//! | 100 + 8 N³ | 4 | CRC-32 (IEEE) of all bytes before it |
//!
//! The raw counts are stored, not `log h`: the file stays exact, and `log h`
//! is recomputed on load by the same code that computed it after training.
//!
//! Version 2 has the layout of version 1; it was bumped when the vote moved
//! from 16-bit to 8-bit levels, which changes scores by rounding, so that a
//! file (or anything keyed on its bytes) from the 16-bit build is not taken
//! for one of this build. Version 3 adds the kernel σ; a version 2 file is
//! still read, as a table without a kernel (its scores are unchanged).

use std::fmt;

use crate::{LutBinning, LutConfig, LutError, PoseBin, ZDefinition};

/// The first eight bytes of a table file.
pub const MAGIC: [u8; 8] = *b"VSIMLUT\0";
/// The table file format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 3;
/// The previous version, still read (no kernel field).
const FORMAT_VERSION_2: u32 = 2;
const HEADER_LEN: usize = 100;
const HEADER_LEN_2: usize = 92;
const CHECKSUM_LEN: usize = 4;

/// A stable hash identifying a training set, chosen by the caller (for
/// example blake3 over the training run's name, image list and
/// correspondence cache key).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TrainingSetHash(pub [u8; 32]);

impl fmt::Display for TrainingSetHash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|byte| write!(f, "{byte:02x}"))
    }
}

/// What a table was trained with and on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LutHeader {
    /// N, bins per axis.
    pub n_bins: u16,
    /// Smoothing α, counts per bin.
    pub alpha: f64,
    /// Baseline cut applied in training, metres.
    pub min_baseline_m: f64,
    /// The z definition.
    pub z_definition: ZDefinition,
    /// The smoothing kernel σ, radians (0: none).
    pub kernel_rad: f64,
    /// The caller's hash of the training set.
    pub training_hash: TrainingSetHash,
    /// Training pairs whose correspondences were counted.
    pub pairs: u64,
    /// Correspondences counted (the sum of all counts).
    pub correspondences: u64,
    /// Training pairs skipped by the baseline cut.
    pub skipped_pairs: u64,
}

impl LutHeader {
    /// The configuration the table was trained with.
    pub fn config(&self) -> LutConfig {
        LutConfig {
            n_bins: self.n_bins,
            alpha: self.alpha,
            min_baseline_m: self.min_baseline_m,
            z_definition: self.z_definition,
            kernel_rad: self.kernel_rad,
        }
    }
}

/// How the training counts fill a table (with `h = (count + α) / Σ(count +
/// α)`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TableOccupancy {
    /// `N³`.
    pub cells: u64,
    /// Correspondences counted.
    pub correspondences: u64,
    /// Cells no correspondence fell into.
    pub empty_cells: u64,
    /// The median count of a cell.
    pub median_count: u64,
    /// Correspondences per cell on average.
    pub counts_per_cell: f64,
    /// The share of `h`'s total mass that is pseudo-counts, `α N³ / (Σ count
    /// + α N³)`: near 1, the smoothing, not the data, shapes the table.
    pub smoothing_share: f64,
}

/// The learned likelihood of one correspondence given the pose:
/// `log h(x, y, z)` with `h = (count + α) / Σ(count + α)` (docs/design.md §4.3).
#[derive(Clone, Debug, PartialEq)]
pub struct LutTable {
    pub(crate) header: LutHeader,
    /// `counts[(X · N + Y) · N + Z]`.
    counts: Vec<u64>,
    /// The counts smoothed by the kernel, same index; `None` without one.
    smoothed: Option<Vec<f64>>,
    /// `log h` as 8-bit costs, `cost = round((offset − log h) · scale)` in
    /// `0..=255` (the vote adds the level `−cost`), laid out as `[Z][R][E]`
    /// with `R = (−X) mod N` and `E = (Y − X) mod N`.
    ///
    /// Why this layout: a correspondence `(A_i, A_j, Z)` adds to pose
    /// `(Φ, Θ)` the entry at `R = (Φ − A_i) mod N`, `E = (Θ + D) mod N` with
    /// `D = (A_j − A_i) mod N`, so its whole contribution is slab `Z`
    /// shifted cyclically by `A_i` rows and `D` columns: the vote reads each
    /// slab it needs front to back, one row per Φ, and the column shift is
    /// the same for every row.
    ///
    /// Why 8 bits: for N = 128 the vote reads N² entries per correspondence;
    /// at one byte each the table is 2 MiB (the L2 size) instead of 4 MiB,
    /// and the vote moves half the bytes. Integer sums stay exact, so the
    /// vote does not depend on the order of the correspondences or on the
    /// instruction set. The price is rounding: each term is within half a
    /// level, `0.5 / scale` nats, of `log h`.
    ///
    /// For N ≤ [`SMALL_N`] slab `Z` is N blocks, block `D′` holding the slab
    /// with its columns rotated by `D′` (column `Θ` holds entry
    /// `(Θ + D′) mod N`) and its N rows twice (`2N` rows, row `R′` equal to
    /// row `R′ mod N`): the rows of Φ = 0..N of any correspondence are then
    /// one contiguous run of block `D`, which the AVX-512 kernel adds with
    /// no shuffle into a grid kept in registers. It costs `2N⁴` bytes,
    /// 128 KiB for N = 16; block 0 is the plain slab the other kernels read.
    ///
    /// For larger N slab `Z` holds its N rows and then its first
    /// [`REPEATED_ROWS`] rows again, so that any [`REPEATED_ROWS`]` + 1`
    /// cyclically consecutive rows are contiguous: the AVX-512 N = 128
    /// kernel reads a block of grid rows from one base address, without a
    /// modulo per row (2.3 % more bytes for N = 128). The other kernels
    /// read the first N rows.
    pub(crate) costs: CacheAligned,
    /// Bytes from one slab to the next: `(N + REPEATED_ROWS) · N`, or `2N⁴`
    /// for N ≤ [`SMALL_N`].
    pub(crate) slab_stride: usize,
    /// The largest `log h` of the table, nats.
    pub(crate) offset: f64,
    /// `pose_bin_centre` of bin b's θ (or φ, the same value), by bin: the
    /// score's pose without recomputing it per pair.
    pub(crate) pose_centres_rad: Vec<f64>,
    /// Cost levels per nat, a power of two: the largest that maps the range
    /// of `log h` onto `0..=255`, so the resolution is at most `range / 127.5`
    /// nats (2⁻⁵ nats for a range of 5 nats).
    pub(crate) scale: f64,
}

/// Largest N whose slabs are stored pre-rotated, with doubled rows.
pub(crate) const SMALL_N: usize = 16;

/// Rows stored a second time after the N rows of a slab, for N above
/// [`SMALL_N`] (see `LutTable::costs`).
pub(crate) const REPEATED_ROWS: usize = 3;

/// A byte buffer whose start is 64-byte aligned (one cache line), so that
/// each 64-byte vector load of a table row touches one line, with
/// [`PAD_BEFORE`] zero bytes before it and [`PAD_AFTER`] after it, so that
/// a kernel may load a whole vector that straddles the data's ends (and
/// discard the bytes outside) without leaving the buffer.
#[derive(Debug)]
pub(crate) struct CacheAligned {
    storage: Vec<u8>,
    start: usize,
    len: usize,
}

/// Zero bytes before the data of a [`CacheAligned`].
pub(crate) const PAD_BEFORE: usize = 128;
/// Zero bytes after the data of a [`CacheAligned`].
pub(crate) const PAD_AFTER: usize = 64;

impl CacheAligned {
    fn zeroed(len: usize) -> Self {
        let storage = vec![0u8; PAD_BEFORE + len + PAD_AFTER + 63];
        let start = PAD_BEFORE + (64 - storage.as_ptr() as usize % 64) % 64;
        Self {
            storage,
            start,
            len,
        }
    }

    pub(crate) fn as_slice(&self) -> &[u8] {
        &self.storage[self.start..self.start + self.len]
    }

    /// The data with its padding: the data start at index [`PAD_BEFORE`].
    pub(crate) fn padded(&self) -> &[u8] {
        &self.storage[self.start - PAD_BEFORE..self.start + self.len + PAD_AFTER]
    }

    fn as_mut_slice(&mut self) -> &mut [u8] {
        &mut self.storage[self.start..self.start + self.len]
    }
}

impl Clone for CacheAligned {
    fn clone(&self) -> Self {
        let mut copy = Self::zeroed(self.len);
        copy.as_mut_slice().copy_from_slice(self.as_slice());
        copy
    }
}

impl PartialEq for CacheAligned {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl LutTable {
    /// Smooths the counts and lays out the quantised `log h` for the vote.
    pub(crate) fn from_counts(header: LutHeader, counts: Vec<u64>) -> Self {
        let n = usize::from(header.n_bins);
        debug_assert_eq!(counts.len(), n * n * n);
        let smoothed = (header.kernel_rad > 0.0).then(|| smooth(&counts, n, header.kernel_rad));
        let values: Vec<f64> = match &smoothed {
            Some(values) => values.clone(),
            None => counts.iter().map(|&c| c as f64).collect(),
        };
        let log_total = log_total(&header);
        let log_h = |value: f64| (value + header.alpha).ln() - log_total;
        let max_value = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min_value = values.iter().copied().fold(f64::INFINITY, f64::min);
        let offset = log_h(max_value);
        let range = offset - log_h(min_value);
        // The largest power of two that maps the range onto 0..=255.
        let scale_log2 = if range > 0.0 {
            (f64::from(u8::MAX) / range)
                .log2()
                .floor()
                .clamp(-16.0, 14.0)
        } else {
            14.0
        };
        let scale = scale_log2.exp2();
        let small = n <= SMALL_N;
        let (rotations, rows) = if small {
            (n, 2 * n)
        } else {
            (1, n + REPEATED_ROWS)
        };
        let block = rows * n;
        let slab_stride = rotations * block;
        let mut costs = CacheAligned::zeroed(n * slab_stride);
        let slabs = costs.as_mut_slice();
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    let cost = ((offset - log_h(values[(x * n + y) * n + z])) * scale).round();
                    // In [0, 255] by the choice of scale.
                    let cost = cost.clamp(0.0, f64::from(u8::MAX)) as u8;
                    let e = (y + n - x) % n;
                    for rotation in 0..rotations {
                        let column = (e + n - rotation) % n;
                        for r in ((n - x) % n..rows).step_by(n) {
                            slabs[z * slab_stride + rotation * block + r * n + column] = cost;
                        }
                    }
                }
            }
        }
        let binning = LutBinning::new(&header.config())
            .expect("a table's configuration was validated when it was trained or loaded");
        let pose_centres_rad = (0..header.n_bins)
            .map(|b| {
                let bin = PoseBin {
                    theta_bin: b,
                    phi_bin: b,
                };
                binning.pose_bin_centre(bin).theta_rad
            })
            .collect();
        Self {
            header,
            counts,
            smoothed,
            costs,
            pose_centres_rad,
            slab_stride,
            offset,
            scale,
        }
    }

    /// What the table was trained with and on.
    pub fn header(&self) -> &LutHeader {
        &self.header
    }

    /// N, bins per axis.
    pub fn n_bins(&self) -> u16 {
        self.header.n_bins
    }

    /// The binning that test-time correspondences must be made with.
    pub fn binning(&self) -> LutBinning {
        LutBinning::new(&self.header.config())
            .expect("a table's configuration was validated when it was trained or loaded")
    }

    /// The training count at `(X, Y, Z)`; `None` if a bin is not below N.
    pub fn count(&self, x: u16, y: u16, z: u16) -> Option<u64> {
        let n = self.header.n_bins;
        (x < n && y < n && z < n).then(|| {
            let n = usize::from(n);
            self.counts[(usize::from(x) * n + usize::from(y)) * n + usize::from(z)]
        })
    }

    /// How the training counts fill the table, and how much of `h` the
    /// smoothing α makes up.
    pub fn occupancy(&self) -> TableOccupancy {
        let cells = self.counts.len() as u64;
        let mut sorted = self.counts.clone();
        // N³ ≥ 8 cells, so the median exists.
        sorted.sort_unstable();
        let pseudo = self.header.alpha * cells as f64;
        TableOccupancy {
            cells,
            correspondences: self.header.correspondences,
            empty_cells: sorted.partition_point(|&c| c == 0) as u64,
            median_count: sorted[sorted.len() / 2],
            counts_per_cell: self.header.correspondences as f64 / cells as f64,
            smoothing_share: pseudo / (self.header.correspondences as f64 + pseudo),
        }
    }

    /// `log h(X, Y, Z) = ln(count + α) − ln Σ(count + α)` (with the
    /// kernel-smoothed count if the table has a kernel), exact in f64;
    /// `None` if a bin is not below N.
    pub fn log_h(&self, x: u16, y: u16, z: u16) -> Option<f64> {
        let count = self.count(x, y, z)?;
        let value = match &self.smoothed {
            Some(values) => {
                let n = usize::from(self.header.n_bins);
                values[(usize::from(x) * n + usize::from(y)) * n + usize::from(z)]
            }
            None => count as f64,
        };
        Some((value + self.header.alpha).ln() - log_total(&self.header))
    }

    /// The fixed-point level (`−cost`) the vote adds for `(X, Y, Z)`.
    #[cfg(test)]
    pub(crate) fn level(&self, x: u16, y: u16, z: u16) -> i16 {
        let n = usize::from(self.header.n_bins);
        let (x, y, z) = (usize::from(x), usize::from(y), usize::from(z));
        let (r, e) = ((n - x) % n, (y + n - x) % n);
        -i16::from(self.costs.as_slice()[z * self.slab_stride + r * n + e])
    }

    /// The `log h` value of a fixed-point sum of `terms` levels, nats.
    pub(crate) fn log_likelihood_of(&self, level_sum: i32, terms: usize) -> f64 {
        f64::from(level_sum) / self.scale + terms as f64 * self.offset
    }

    /// Refuses a table trained with another configuration or on another
    /// training set than the caller's.
    pub fn check_matches(
        &self,
        config: &LutConfig,
        training_hash: &TrainingSetHash,
    ) -> Result<(), LutError> {
        if let Some((field, table, config)) = self.header.config().first_difference(config) {
            return Err(LutError::ConfigMismatch {
                field,
                table,
                config,
            });
        }
        if self.header.training_hash != *training_hash {
            return Err(LutError::TrainingSetMismatch {
                table: self.header.training_hash.to_string(),
                expected: training_hash.to_string(),
            });
        }
        Ok(())
    }

    /// The table file's bytes (layout in the module docs).
    pub fn to_bytes(&self) -> Vec<u8> {
        let h = &self.header;
        let mut bytes = Vec::with_capacity(file_len(usize::from(h.n_bins)));
        bytes.extend_from_slice(&MAGIC);
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&u32::from(h.n_bins).to_le_bytes());
        bytes.extend_from_slice(&h.z_definition.tag().to_le_bytes());
        bytes.extend_from_slice(&h.alpha.to_le_bytes());
        bytes.extend_from_slice(&h.min_baseline_m.to_le_bytes());
        bytes.extend_from_slice(&h.training_hash.0);
        bytes.extend_from_slice(&h.pairs.to_le_bytes());
        bytes.extend_from_slice(&h.correspondences.to_le_bytes());
        bytes.extend_from_slice(&h.skipped_pairs.to_le_bytes());
        bytes.extend_from_slice(&h.kernel_rad.to_le_bytes());
        debug_assert_eq!(bytes.len(), HEADER_LEN);
        for count in &self.counts {
            bytes.extend_from_slice(&count.to_le_bytes());
        }
        let checksum = crc32fast::hash(&bytes);
        bytes.extend_from_slice(&checksum.to_le_bytes());
        bytes
    }

    /// Reads and validates a table file: magic, version, checksum, length,
    /// configuration ranges, and that the counts add up to the header's
    /// correspondence count.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LutError> {
        let min_len = HEADER_LEN + CHECKSUM_LEN;
        if bytes.len() < min_len {
            return Err(LutError::FileLength {
                actual: bytes.len(),
                expected: min_len,
            });
        }
        let magic = array::<8>(bytes, 0);
        if magic != MAGIC {
            return Err(LutError::BadMagic {
                found: magic,
                expected: MAGIC,
            });
        }
        let version = u32::from_le_bytes(array(bytes, 8));
        let header_len = match version {
            FORMAT_VERSION => HEADER_LEN,
            FORMAT_VERSION_2 => HEADER_LEN_2,
            _ => {
                return Err(LutError::UnsupportedVersion {
                    found: version,
                    expected: FORMAT_VERSION,
                });
            }
        };
        let (content, stored) = bytes.split_at(bytes.len() - CHECKSUM_LEN);
        let found = u32::from_le_bytes(array(stored, 0));
        let computed = crc32fast::hash(content);
        if found != computed {
            return Err(LutError::ChecksumMismatch { found, computed });
        }
        let n_raw = u32::from_le_bytes(array(bytes, 12));
        let n_bins = u16::try_from(n_raw).map_err(|_| LutError::InvalidConfig {
            field: "n_bins",
            value: n_raw.to_string(),
            expected: "2..=256",
        })?;
        let z_tag = u32::from_le_bytes(array(bytes, 16));
        let z_definition = ZDefinition::from_tag(z_tag).ok_or(LutError::UnknownZDefinition {
            found: z_tag,
            expected: [ZDefinition::TanElevationAtan2, ZDefinition::ElevationAtan2],
        })?;
        let header = LutHeader {
            n_bins,
            alpha: f64::from_le_bytes(array(bytes, 20)),
            min_baseline_m: f64::from_le_bytes(array(bytes, 28)),
            z_definition,
            training_hash: TrainingSetHash(array(bytes, 36)),
            pairs: u64::from_le_bytes(array(bytes, 68)),
            correspondences: u64::from_le_bytes(array(bytes, 76)),
            skipped_pairs: u64::from_le_bytes(array(bytes, 84)),
            kernel_rad: if header_len == HEADER_LEN {
                f64::from_le_bytes(array(bytes, 92))
            } else {
                0.0
            },
        };
        header.config().validate()?;
        let n = usize::from(n_bins);
        let expected_len = header_len + 8 * n * n * n + CHECKSUM_LEN;
        if bytes.len() != expected_len {
            return Err(LutError::FileLength {
                actual: bytes.len(),
                expected: expected_len,
            });
        }
        let counts: Vec<u64> = content[header_len..]
            .chunks_exact(8)
            .map(|chunk| u64::from_le_bytes(array(chunk, 0)))
            .collect();
        let sum = counts
            .iter()
            .try_fold(0u64, |sum, &count| sum.checked_add(count))
            .unwrap_or(u64::MAX);
        if sum != header.correspondences {
            return Err(LutError::CountMismatch {
                sum,
                header: header.correspondences,
            });
        }
        Ok(Self::from_counts(header, counts))
    }
}

/// The counts convolved with a circular Gaussian of σ = `kernel_rad` along
/// each of the three axes in turn (bins of width 2π/N), truncated at 4σ
/// and normalised, so the total is kept: a kernel density estimate of the
/// histogram.
fn smooth(counts: &[u64], n: usize, kernel_rad: f64) -> Vec<f64> {
    let sigma_bins = kernel_rad * n as f64 / std::f64::consts::TAU;
    let reach = ((4.0 * sigma_bins).ceil() as usize).min(n / 2);
    let raw: Vec<f64> = (0..=reach)
        .map(|d| (-0.5 * (d as f64 / sigma_bins).powi(2)).exp())
        .collect();
    // Offsets −reach..=reach; with reach = n/2 on even n the two ends are
    // the same cell, so count it once.
    let offsets: Vec<(usize, f64)> = (0..2 * reach + 1)
        .map(|k| ((k + n - reach) % n, raw[k.abs_diff(reach)]))
        .take(if 2 * reach + 1 > n { n } else { 2 * reach + 1 })
        .collect();
    let norm: f64 = offsets.iter().map(|o| o.1).sum();
    let mut values: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
    let mut next = vec![0.0f64; values.len()];
    // Strides of x, y and z in the index (X · N + Y) · N + Z.
    for stride in [n * n, n, 1] {
        for (cell, out) in next.iter_mut().enumerate() {
            let position = (cell / stride) % n;
            let base = cell - position * stride;
            *out = offsets
                .iter()
                .map(|&(offset, w)| w * values[base + ((position + offset) % n) * stride])
                .sum::<f64>()
                / norm;
        }
        std::mem::swap(&mut values, &mut next);
    }
    values
}

/// `ln Σ(count + α) = ln(correspondences + α N³)`.
fn log_total(header: &LutHeader) -> f64 {
    let cells = f64::from(header.n_bins).powi(3);
    (header.correspondences as f64 + header.alpha * cells).ln()
}

/// The length of a table file with N bins per axis (this format version).
fn file_len(n: usize) -> usize {
    HEADER_LEN + 8 * n * n * n + CHECKSUM_LEN
}

/// `K` bytes from `offset`; the caller has checked the length.
fn array<const K: usize>(bytes: &[u8], offset: usize) -> [u8; K] {
    bytes[offset..offset + K]
        .try_into()
        .expect("the caller checked that the bytes are long enough")
}
