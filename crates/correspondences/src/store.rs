//! The correspondence store: the matches of every pair of a pair list, in
//! fixed-size chunks of consecutive pairs, one checksummed file per chunk,
//! read back through memory maps.
//!
//! Chunk file layout (all integers little-endian):
//!
//! ```text
//! offset  size             field
//! 0       8                magic "VSCORRCK"
//! 8       4                format version (CHUNK_FORMAT_VERSION)
//! 12      4                bytes per keypoint index in the records: 2 or 4
//! 16      32               store key digest (blake3)
//! 48      8                chunk index
//! 56      8                index in the pair list of the chunk's first pair
//! 64      4                pair count P
//! 68      4                reserved, 0
//! 72      8                record count R
//! 80      8·P              pair ids (lo u32, hi u32), checked against the list
//! 80+8P   4·(P+1)          record offsets: pair k owns records [o_k, o_{k+1})
//! …       R·(2w+4)         records (i, j as u16 or u32, distance f32)
//! end−4   4                crc32 of every byte before it
//! ```
//!
//! Writes go to `chunk-NNNNNN.bin.tmp`, are fsynced and renamed into place,
//! so a killed run leaves only whole chunks (stray `.tmp` files are removed on
//! open). On open every chunk is validated (size, magic, version, key, index,
//! pair ids, offsets, checksum); an invalid one is reported and recomputed by
//! the next [`CorrespondenceStore::fill`], never read.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use dataset::PairId;
use memmap2::Mmap;
use rayon::prelude::*;

use crate::{CorrespondenceError, Match, MatchConfig};

/// Version of the chunk format; part of every chunk header and of the key.
pub const CHUNK_FORMAT_VERSION: u32 = 1;

/// Default number of consecutive pairs per chunk file.
pub const DEFAULT_PAIRS_PER_CHUNK: usize = 16_384;

const MAGIC: &[u8; 8] = b"VSCORRCK";
const HEADER_LEN: usize = 80;

/// The stable blake3 hash of a pair list (count, then each `lo`, `hi` as
/// little-endian u32), for [`StoreKey`].
pub fn hash_pairs(pairs: &[PairId]) -> [u8; 32] {
    let mut h = blake3::Hasher::new();
    h.update(b"correspondences/pairs");
    h.update(&(pairs.len() as u64).to_le_bytes());
    for p in pairs {
        h.update(&p.lo().0.to_le_bytes());
        h.update(&p.hi().0.to_le_bytes());
    }
    *h.finalize().as_bytes()
}

/// What the stored matches depend on: the features (by their config hash),
/// the matching config and the pair list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StoreKey {
    /// A hash over the features the matches are made from (the caller's:
    /// the main job hashes the features of the images the pairs use).
    pub feature_config_hash: [u8; 32],
    /// The matching config.
    pub match_config: MatchConfig,
    /// Hash of the pair list (see [`hash_pairs`]).
    pub pairs_hash: [u8; 32],
}

impl StoreKey {
    /// The key of matching `pairs` with `match_config` on features made
    /// with the config of hash `feature_config_hash`.
    pub fn new(feature_config_hash: [u8; 32], match_config: MatchConfig, pairs: &[PairId]) -> Self {
        Self {
            feature_config_hash,
            match_config,
            pairs_hash: hash_pairs(pairs),
        }
    }

    /// The key's stable digest (blake3 over a fixed byte encoding).
    pub fn digest(&self) -> [u8; 32] {
        let mut h = blake3::Hasher::new();
        h.update(b"correspondences/store");
        h.update(&CHUNK_FORMAT_VERSION.to_le_bytes());
        h.update(&crate::MATCHER_VERSION.to_le_bytes());
        h.update(&self.feature_config_hash);
        h.update(&self.match_config.ratio.to_bits().to_le_bytes());
        h.update(&[
            u8::from(self.match_config.mutual_check),
            u8::from(self.match_config.laplacian_gating),
        ]);
        h.update(&self.pairs_hash);
        *h.finalize().as_bytes()
    }

    /// The store folder's name: `corr-` and 32 hex digits of the digest.
    pub fn folder_name(&self) -> String {
        format!("corr-{}", &hex(&self.digest())[..32])
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// What a [`CorrespondenceStore::fill`] did, by chunk index.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FillReport {
    /// Chunks matched and written by this call (including the corrupt ones).
    pub computed_chunks: Vec<u64>,
    /// Chunks found valid on disk and kept.
    pub reused_chunks: Vec<u64>,
    /// Chunks found invalid on open, with the reason; they were recomputed.
    pub corrupt_chunks: Vec<(u64, String)>,
}

/// The matches of one pair, read in place from the memory map.
#[derive(Clone, Copy, Debug)]
pub struct MatchesView<'a> {
    records: &'a [u8],
    index_bytes: usize,
}

impl<'a> MatchesView<'a> {
    fn record_len(&self) -> usize {
        2 * self.index_bytes + 4
    }

    /// The number of matches.
    pub fn len(&self) -> usize {
        self.records.len() / self.record_len()
    }

    /// Whether the pair has no matches.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// The `k`-th match (sorted by `i`, as the matcher returned them).
    pub fn get(&self, k: usize) -> Option<Match> {
        let n = self.record_len();
        self.records.get(k * n..(k + 1) * n).map(|r| self.decode(r))
    }

    fn decode(&self, r: &[u8]) -> Match {
        let w = self.index_bytes;
        let index = |s: &[u8]| -> u32 {
            if w == 2 {
                u32::from(u16::from_le_bytes([s[0], s[1]]))
            } else {
                u32::from_le_bytes([s[0], s[1], s[2], s[3]])
            }
        };
        Match {
            i: index(&r[..w]),
            j: index(&r[w..2 * w]),
            distance: f32::from_le_bytes([r[2 * w], r[2 * w + 1], r[2 * w + 2], r[2 * w + 3]]),
        }
    }

    /// The matches in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Match> + 'a {
        let view = *self;
        self.records
            .chunks_exact(self.record_len())
            .map(move |r| view.decode(r))
    }
}

/// The matches of a pair list on disk. See the module docs for the format.
#[derive(Debug)]
pub struct CorrespondenceStore {
    folder: PathBuf,
    digest: [u8; 32],
    pairs: Vec<PairId>,
    pairs_per_chunk: usize,
    chunks: Vec<Option<Mmap>>,
    corrupt: Vec<(u64, String)>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CorrespondenceError + '_ {
    move |source| CorrespondenceError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl CorrespondenceStore {
    /// Opens (creating if needed) the store of `key` under `dir`, with
    /// [`DEFAULT_PAIRS_PER_CHUNK`] pairs per chunk.
    pub fn open_or_create(
        dir: &Path,
        key: &StoreKey,
        pairs: &[PairId],
    ) -> Result<Self, CorrespondenceError> {
        Self::open_or_create_with(dir, key, pairs, DEFAULT_PAIRS_PER_CHUNK)
    }

    /// As [`Self::open_or_create`], with `pairs_per_chunk` pairs per chunk
    /// (at least 1; part of the layout, so keep it fixed for a store).
    pub fn open_or_create_with(
        dir: &Path,
        key: &StoreKey,
        pairs: &[PairId],
        pairs_per_chunk: usize,
    ) -> Result<Self, CorrespondenceError> {
        if pairs_per_chunk == 0 {
            return Err(CorrespondenceError::InvalidConfig {
                field: "pairs_per_chunk",
                value: "0".into(),
                expected: "at least 1",
            });
        }
        let found = hash_pairs(pairs);
        if found != key.pairs_hash {
            return Err(CorrespondenceError::PairListMismatch {
                found: hex(&found),
                expected: hex(&key.pairs_hash),
            });
        }
        let folder = dir.join(key.folder_name());
        fs::create_dir_all(&folder).map_err(io_err(&folder))?;
        for entry in fs::read_dir(&folder).map_err(io_err(&folder))? {
            let path = entry.map_err(io_err(&folder))?.path();
            if path.extension().is_some_and(|e| e == "tmp") {
                fs::remove_file(&path).map_err(io_err(&path))?;
            }
        }
        let mut store = Self {
            folder,
            digest: key.digest(),
            pairs: pairs.to_vec(),
            pairs_per_chunk,
            chunks: Vec::new(),
            corrupt: Vec::new(),
        };
        for c in 0..store.chunk_count() {
            let path = store.chunk_path(c);
            if !path.exists() {
                store.chunks.push(None);
                continue;
            }
            let file = File::open(&path).map_err(io_err(&path))?;
            // SAFETY: the store's folder is ours; chunk files are only ever
            // replaced by rename, never modified in place, so the mapping
            // stays valid while we hold it.
            let map = unsafe { Mmap::map(&file) }.map_err(io_err(&path))?;
            match store.validate(c, &map) {
                Ok(()) => store.chunks.push(Some(map)),
                Err(reason) => {
                    store.corrupt.push((c as u64, reason));
                    store.chunks.push(None);
                }
            }
        }
        Ok(store)
    }

    /// The store's folder.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// The pair list.
    pub fn pairs(&self) -> &[PairId] {
        &self.pairs
    }

    /// The number of chunk files the pair list needs.
    pub fn chunk_count(&self) -> usize {
        self.pairs.len().div_ceil(self.pairs_per_chunk)
    }

    /// The number of pairs still to be matched (in chunks missing or invalid).
    pub fn pending_pairs(&self) -> u64 {
        (0..self.chunk_count())
            .filter(|&c| self.chunks[c].is_none())
            .map(|c| self.chunk_range(c).len() as u64)
            .sum()
    }

    /// Chunks found invalid on open and not yet recomputed, with the reason.
    pub fn corrupt_chunks(&self) -> &[(u64, String)] {
        &self.corrupt
    }

    fn chunk_range(&self, c: usize) -> std::ops::Range<usize> {
        let start = c * self.pairs_per_chunk;
        start..(start + self.pairs_per_chunk).min(self.pairs.len())
    }

    fn chunk_path(&self, c: usize) -> PathBuf {
        self.folder.join(format!("chunk-{c:06}.bin"))
    }

    /// Computes every chunk that is missing or invalid, in order, matching
    /// the pairs of a chunk in parallel (rayon). `progress` is called with 1
    /// after each matched pair (from worker threads). If `matcher` panics,
    /// the chunks already written stay and a new `fill` resumes after them.
    pub fn fill(
        &mut self,
        matcher: impl Fn(PairId) -> Vec<Match> + Sync,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<FillReport, CorrespondenceError> {
        let mut report = FillReport {
            corrupt_chunks: std::mem::take(&mut self.corrupt),
            ..FillReport::default()
        };
        for c in 0..self.chunk_count() {
            if self.chunks[c].is_some() {
                report.reused_chunks.push(c as u64);
                continue;
            }
            let range = self.chunk_range(c);
            let matches: Vec<Vec<Match>> = self.pairs[range.clone()]
                .par_iter()
                .map(|&p| {
                    let m = matcher(p);
                    progress(1);
                    m
                })
                .collect();
            let bytes = self.encode(c, &matches)?;
            let path = self.chunk_path(c);
            write_atomically(&path, &bytes)?;
            let file = File::open(&path).map_err(io_err(&path))?;
            // SAFETY: as in open_or_create_with: chunk files are replaced by
            // rename only, never modified in place.
            let map = unsafe { Mmap::map(&file) }.map_err(io_err(&path))?;
            if let Err(reason) = self.validate(c, &map) {
                return Err(CorrespondenceError::Io {
                    path,
                    source: std::io::Error::other(format!("chunk re-read failed: {reason}")),
                });
            }
            self.chunks[c] = Some(map);
            report.computed_chunks.push(c as u64);
        }
        Ok(report)
    }

    fn encode(&self, c: usize, matches: &[Vec<Match>]) -> Result<Vec<u8>, CorrespondenceError> {
        let range = self.chunk_range(c);
        let records: usize = matches.iter().map(Vec::len).sum();
        if records > u32::MAX as usize {
            return Err(CorrespondenceError::ChunkTooLarge {
                chunk: c as u64,
                records: records as u64,
            });
        }
        let wide = matches
            .iter()
            .flatten()
            .any(|m| m.i > u32::from(u16::MAX) || m.j > u32::from(u16::MAX));
        let w: usize = if wide { 4 } else { 2 };
        let pc = range.len();
        let mut out = Vec::with_capacity(HEADER_LEN + 12 * pc + 4 + records * (2 * w + 4) + 4);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&CHUNK_FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(w as u32).to_le_bytes());
        out.extend_from_slice(&self.digest);
        out.extend_from_slice(&(c as u64).to_le_bytes());
        out.extend_from_slice(&(range.start as u64).to_le_bytes());
        out.extend_from_slice(&(pc as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&(records as u64).to_le_bytes());
        for p in &self.pairs[range] {
            out.extend_from_slice(&p.lo().0.to_le_bytes());
            out.extend_from_slice(&p.hi().0.to_le_bytes());
        }
        let mut offset = 0u32;
        out.extend_from_slice(&offset.to_le_bytes());
        for m in matches {
            offset += m.len() as u32;
            out.extend_from_slice(&offset.to_le_bytes());
        }
        for m in matches.iter().flatten() {
            if wide {
                out.extend_from_slice(&m.i.to_le_bytes());
                out.extend_from_slice(&m.j.to_le_bytes());
            } else {
                out.extend_from_slice(&(m.i as u16).to_le_bytes());
                out.extend_from_slice(&(m.j as u16).to_le_bytes());
            }
            out.extend_from_slice(&m.distance.to_le_bytes());
        }
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        Ok(out)
    }

    /// Checks a chunk file completely; the error says what is wrong.
    fn validate(&self, c: usize, bytes: &[u8]) -> Result<(), String> {
        let range = self.chunk_range(c);
        let pc = range.len();
        if bytes.len() < HEADER_LEN + 8 * pc + 4 * (pc + 1) + 4 {
            return Err(format!(
                "{} bytes is shorter than the header and index",
                bytes.len()
            ));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 4);
        let stored = u32::from_le_bytes(tail.try_into().expect("split at len − 4"));
        let crc = crc32fast::hash(body);
        if crc != stored {
            return Err(format!("checksum {crc:08x}, header says {stored:08x}"));
        }
        let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().expect("4 bytes"));
        let u64_at = |o: usize| u64::from_le_bytes(body[o..o + 8].try_into().expect("8 bytes"));
        if &body[..8] != MAGIC {
            return Err("bad magic".into());
        }
        if u32_at(8) != CHUNK_FORMAT_VERSION {
            return Err(format!(
                "version {}, expected {CHUNK_FORMAT_VERSION}",
                u32_at(8)
            ));
        }
        let w = u32_at(12) as usize;
        if w != 2 && w != 4 {
            return Err(format!("index width {w}, expected 2 or 4"));
        }
        if body[16..48] != self.digest {
            return Err("written for another store key".into());
        }
        if u64_at(48) != c as u64 || u64_at(56) != range.start as u64 || u32_at(64) as usize != pc {
            return Err(format!(
                "holds chunk {} (pairs from {}, {} pairs), expected chunk {c} (from {}, {pc})",
                u64_at(48),
                u64_at(56),
                u32_at(64),
                range.start
            ));
        }
        let records = u64_at(72) as usize;
        let expected_len = HEADER_LEN + 8 * pc + 4 * (pc + 1) + records * (2 * w + 4);
        if body.len() != expected_len {
            return Err(format!("{} bytes, expected {expected_len}", body.len()));
        }
        for (k, p) in self.pairs[range].iter().enumerate() {
            let o = HEADER_LEN + 8 * k;
            if (u32_at(o), u32_at(o + 4)) != (p.lo().0, p.hi().0) {
                return Err(format!(
                    "pair {k} is ({}, {}), expected {p:?}",
                    u32_at(o),
                    u32_at(o + 4)
                ));
            }
        }
        let offsets = HEADER_LEN + 8 * pc;
        let mut last = 0u32;
        for k in 0..=pc {
            let o = u32_at(offsets + 4 * k);
            if (k == 0 && o != 0) || o < last || (k == pc && o as usize != records) {
                return Err(format!("record offset {k} = {o} is out of order"));
            }
            last = o;
        }
        Ok(())
    }

    /// The matches of the pair at `index` in the pair list, read in place.
    pub fn get(&self, index: u64) -> Result<MatchesView<'_>, CorrespondenceError> {
        let len = self.pairs.len() as u64;
        if index >= len {
            return Err(CorrespondenceError::PairIndexOutOfRange { index, len });
        }
        let c = (index / self.pairs_per_chunk as u64) as usize;
        let bytes = self.chunks[c]
            .as_deref()
            .ok_or(CorrespondenceError::ChunkNotFilled { chunk: c as u64 })?;
        // Offsets are validated on open, so these reads are in bounds.
        let pc = self.chunk_range(c).len();
        let k = index as usize - c * self.pairs_per_chunk;
        let w = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
        let off = |k: usize| -> usize {
            let o = HEADER_LEN + 8 * pc + 4 * k;
            u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes")) as usize
        };
        let records = HEADER_LEN + 8 * pc + 4 * (pc + 1);
        let n = 2 * w + 4;
        Ok(MatchesView {
            records: &bytes[records + off(k) * n..records + off(k + 1) * n],
            index_bytes: w,
        })
    }

    /// Every pair with its matches, in pair-list order.
    pub fn iter(
        &self,
    ) -> impl Iterator<Item = Result<(PairId, MatchesView<'_>), CorrespondenceError>> + '_ {
        self.pairs
            .iter()
            .enumerate()
            .map(|(k, &p)| self.get(k as u64).map(|m| (p, m)))
    }
}

/// Writes `bytes` to `path` via a temporary file in the same folder, fsync
/// and rename, then fsyncs the folder so the rename itself is durable.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CorrespondenceError> {
    let tmp = path.with_extension("bin.tmp");
    let mut file = File::create(&tmp).map_err(io_err(&tmp))?;
    file.write_all(bytes).map_err(io_err(&tmp))?;
    file.sync_all().map_err(io_err(&tmp))?;
    drop(file);
    fs::rename(&tmp, path).map_err(io_err(path))?;
    if let Some(folder) = path.parent() {
        File::open(folder)
            .and_then(|d| d.sync_all())
            .map_err(io_err(folder))?;
    }
    Ok(())
}
