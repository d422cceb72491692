//! The visual vocabulary: cluster centres learnt from training descriptors
//! (seeded k-means with k-means++ initialisation, or openFABMAP's modified
//! sequential clustering), and quantisation of an image's descriptors to
//! the set of words present (parallel over images). The nearest-centre
//! search, the cost of both, compares two descriptors with 16 centres at
//! once, the centres stored transposed in panels of 16 so that one vector
//! holds one dimension of 16 centres (AVX-512 where the CPU has it), with
//! exactly the arithmetic of a plain scan with the squared distance it
//! uses elsewhere (tested bit for bit).
//!
//! Descriptors are f32 rows of one dimension, stored row after row in one
//! slice, as `features::Features::descriptors()` gives them (`surf32`
//! descriptors have 32 values). Distances are Euclidean;
//! the nearest centre wins, the lower index on exact ties.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::FabmapError;
use crate::bow::{BagOfWords, WordId};

/// How the vocabulary is learnt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case", deny_unknown_fields)]
pub enum VocabularyConfig {
    /// Lloyd's k-means from a k-means++ initialisation (Arthur and
    /// Vassilvitskii 2007), seeded.
    #[serde(rename = "kmeans")]
    KMeans {
        /// Number of words k. Default 2000 (docs/design.md §4.4).
        #[serde(default = "default_k")]
        k: usize,
        /// Upper bound on Lloyd iterations. Default 100.
        #[serde(default = "default_max_iterations")]
        max_iterations: usize,
        /// Stop when no centre moves farther than this (descriptor units,
        /// Euclidean), or when no assignment changes. Default 1e-4.
        #[serde(default = "default_tolerance")]
        tolerance: f64,
    },
    /// openFABMAP's `BOWMSCTrainer` (Teynor and Burkhardt 2007): a
    /// descriptor farther than `cluster_radius` from every centre so far
    /// becomes a centre (in input order); then every descriptor joins its
    /// nearest centre and the centres become the means. The number of
    /// words follows from the radius.
    ModifiedSequential {
        /// openFABMAP's `clusterSize`, a Euclidean distance in descriptor
        /// units. Default 0.45 (openFABMAP's sample settings for SURF).
        #[serde(default = "default_cluster_radius")]
        cluster_radius: f64,
    },
}

fn default_k() -> usize {
    2000
}
fn default_max_iterations() -> usize {
    100
}
fn default_tolerance() -> f64 {
    1e-4
}
fn default_cluster_radius() -> f64 {
    0.45
}

impl Default for VocabularyConfig {
    fn default() -> Self {
        Self::KMeans {
            k: default_k(),
            max_iterations: default_max_iterations(),
            tolerance: default_tolerance(),
        }
    }
}

impl VocabularyConfig {
    /// Error naming the field if a value is out of range.
    pub fn validate(&self) -> Result<(), FabmapError> {
        match *self {
            Self::KMeans {
                k,
                max_iterations,
                tolerance,
            } => {
                if k == 0 || k > crate::chow_liu::MAX_TREE_VOCABULARY {
                    return Err(FabmapError::InvalidConfig {
                        field: "vocabulary.k",
                        value: k.to_string(),
                        expected: "1 <= k <= 20000 (the Chow-Liu tree scores every word pair)",
                    });
                }
                if max_iterations == 0 {
                    return Err(FabmapError::InvalidConfig {
                        field: "vocabulary.max_iterations",
                        value: max_iterations.to_string(),
                        expected: ">= 1",
                    });
                }
                if !(tolerance >= 0.0 && tolerance.is_finite()) {
                    return Err(FabmapError::InvalidConfig {
                        field: "vocabulary.tolerance",
                        value: tolerance.to_string(),
                        expected: "a finite value >= 0",
                    });
                }
            }
            Self::ModifiedSequential { cluster_radius } => {
                if !(cluster_radius > 0.0 && cluster_radius.is_finite()) {
                    return Err(FabmapError::InvalidConfig {
                        field: "vocabulary.cluster_radius",
                        value: cluster_radius.to_string(),
                        expected: "a finite value > 0",
                    });
                }
            }
        }
        Ok(())
    }
}

/// Lanes of the distance kernel: independent partial sums the compiler
/// keeps in SIMD registers (a fixed order, so results are reproducible).
const LANES: usize = 8;
/// Descriptors per parallel task when training.
const TASK_ROWS: usize = 256;

/// Squared Euclidean distance with [`LANES`] partial sums added in a
/// fixed order; [`nearest_rows`] computes exactly the same values.
fn dist_sq(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (xa, xb) in ca.zip(cb) {
        for l in 0..LANES {
            let d = xa[l] - xb[l];
            acc[l] += d * d;
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        let d = x - y;
        acc[l] += d * d;
    }
    acc.iter().sum()
}

/// Centres per panel of the nearest-centre kernel: one 16-lane vector
/// holds one dimension of 16 centres.
const PANEL: usize = 16;

/// Rows of descriptors the nearest-centre kernel takes at once.
const ROWS: usize = 2;

/// Centres transposed in panels of [`PANEL`] (`[panel][dimension][lane]`),
/// the layout of the nearest-centre kernel; lanes past the last centre hold
/// +∞, so their distances are +∞ and never the nearest.
#[derive(Clone, Debug, PartialEq)]
struct Panels {
    data: Vec<f32>,
    dim: usize,
}

impl Panels {
    fn new(centres: &[f32], dim: usize) -> Self {
        let panels = (centres.len() / dim).div_ceil(PANEL);
        let mut data = vec![f32::INFINITY; panels * dim * PANEL];
        for (c, centre) in centres.chunks_exact(dim).enumerate() {
            let (p, lane) = (c / PANEL, c % PANEL);
            for (k, &x) in centre.iter().enumerate() {
                data[(p * dim + k) * PANEL + lane] = x;
            }
        }
        Self { data, dim }
    }
}

/// Nearest centre (index, squared distance) of each of `R` rows: per panel,
/// the 16 centres' distances side by side, each one summed exactly as
/// [`dist_sq`] sums it ([`LANES`] partial sums over the dimensions, in
/// order, then added left to right; no fused multiply-add), so the values,
/// and the first minimum in centre order, are those of a plain scan with
/// `dist_sq`. Written over fixed-size arrays with constant indices for the
/// compiler to keep in vector registers.
#[inline(always)]
fn nearest_rows<const R: usize>(rows: [&[f32]; R], panels: &Panels) -> [(u32, f32); R] {
    let dim = panels.dim;
    let full = dim - dim % LANES;
    let mut best = [[f32::INFINITY; PANEL]; R];
    let mut best_panel = [[0u32; PANEL]; R];
    for (p, panel) in panels.data.chunks_exact(dim * PANEL).enumerate() {
        let mut acc = [[[0f32; PANEL]; LANES]; R];
        for start in (0..full).step_by(LANES) {
            for l in 0..LANES {
                add_dimension(&mut acc, &rows, panel, start + l, l);
            }
        }
        for l in 0..LANES {
            if l < dim - full {
                add_dimension(&mut acc, &rows, panel, full + l, l);
            }
        }
        for r in 0..R {
            let mut sum = acc[r][0];
            for partial in &acc[r][1..] {
                for j in 0..PANEL {
                    sum[j] += partial[j];
                }
            }
            for j in 0..PANEL {
                if sum[j] < best[r][j] {
                    best[r][j] = sum[j];
                    best_panel[r][j] = p as u32;
                }
            }
        }
    }
    std::array::from_fn(|r| first_minimum(&best[r], &best_panel[r]))
}

/// The nearest centre from each lane's first minimum and its panel: the
/// smallest distance, the lowest centre index among equal ones.
#[inline(always)]
fn first_minimum(best: &[f32; PANEL], panel: &[u32; PANEL]) -> (u32, f32) {
    let mut out = (u32::MAX, f32::INFINITY);
    for j in 0..PANEL {
        let index = panel[j] * PANEL as u32 + j as u32;
        if best[j] < out.1 || (best[j] == out.1 && index < out.0) {
            out = (index, best[j]);
        }
    }
    out
}

/// [`nearest_rows`] in AVX-512 registers: the same operations in the same
/// order, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn nearest_rows_avx512<const R: usize>(rows: [&[f32]; R], panels: &Panels) -> [(u32, f32); R] {
    use std::arch::x86_64::*;
    let dim = panels.dim;
    let mut best = [_mm512_set1_ps(f32::INFINITY); R];
    let mut best_panel = [_mm512_setzero_si512(); R];
    for (p, panel) in panels.data.chunks_exact(dim * PANEL).enumerate() {
        let mut acc = [[_mm512_setzero_ps(); LANES]; R];
        let step = |acc: &mut [[__m512; LANES]; R], k: usize, l: usize| {
            let row = &panel[k * PANEL..(k + 1) * PANEL];
            // SAFETY: `row` holds PANEL = 16 values; unaligned load.
            let c = unsafe { _mm512_loadu_ps(row.as_ptr()) };
            for r in 0..R {
                let d = _mm512_sub_ps(_mm512_set1_ps(rows[r][k]), c);
                acc[r][l] = _mm512_add_ps(acc[r][l], _mm512_mul_ps(d, d));
            }
        };
        let full = dim - dim % LANES;
        for start in (0..full).step_by(LANES) {
            for l in 0..LANES {
                step(&mut acc, start + l, l);
            }
        }
        for l in 0..LANES {
            if full + l < dim {
                step(&mut acc, full + l, l);
            }
        }
        for r in 0..R {
            let mut sum = acc[r][0];
            for &partial in &acc[r][1..] {
                sum = _mm512_add_ps(sum, partial);
            }
            let closer = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(sum, best[r]);
            best[r] = _mm512_mask_mov_ps(best[r], closer, sum);
            best_panel[r] =
                _mm512_mask_mov_epi32(best_panel[r], closer, _mm512_set1_epi32(p as i32));
        }
    }
    std::array::from_fn(|r| {
        let (mut values, mut panel) = ([0f32; PANEL], [0u32; PANEL]);
        // SAFETY: 16 values into 16-element arrays; unaligned stores.
        unsafe {
            _mm512_storeu_ps(values.as_mut_ptr(), best[r]);
            _mm512_storeu_si512(panel.as_mut_ptr().cast(), best_panel[r]);
        }
        first_minimum(&values, &panel)
    })
}

/// Adds the squared differences of dimension `k` of the rows and of the
/// panel's centres to the partial sums `l`.
#[inline(always)]
fn add_dimension<const R: usize>(
    acc: &mut [[[f32; PANEL]; LANES]; R],
    rows: &[&[f32]; R],
    panel: &[f32],
    k: usize,
    l: usize,
) {
    let c: &[f32; PANEL] = panel[k * PANEL..(k + 1) * PANEL]
        .try_into()
        .expect("a panel row holds PANEL values");
    for r in 0..R {
        let x = rows[r][k];
        for j in 0..PANEL {
            let d = x - c[j];
            acc[r][l][j] += d * d;
        }
    }
}

/// Nearest centre of every row of `rows` into `out` (cleared first),
/// [`ROWS`] rows at a time, compiled for the best instruction set at hand
/// (the same operations, wider registers, the same bits).
fn nearest_all(rows: &[f32], panels: &Panels, out: &mut Vec<(u32, f32)>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { nearest_all_avx512(rows, panels, out) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { nearest_all_avx2(rows, panels, out) };
        }
    }
    nearest_all_portable(rows, panels, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn nearest_all_avx512(rows: &[f32], panels: &Panels, out: &mut Vec<(u32, f32)>) {
    // The closures inherit this function's target features.
    in_row_blocks(
        rows,
        panels.dim,
        out,
        |block| nearest_rows_avx512(block, panels),
        |row| nearest_rows_avx512(row, panels),
    );
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn nearest_all_avx2(rows: &[f32], panels: &Panels, out: &mut Vec<(u32, f32)>) {
    nearest_all_portable(rows, panels, out);
}

#[inline(always)]
fn nearest_all_portable(rows: &[f32], panels: &Panels, out: &mut Vec<(u32, f32)>) {
    in_row_blocks(
        rows,
        panels.dim,
        out,
        |block| nearest_rows(block, panels),
        |row| nearest_rows(row, panels),
    );
}

/// The nearest centres of `rows` (`dim` values each) into `out` (cleared
/// first): `block` on [`ROWS`] rows at a time, `single` on the rest.
#[inline(always)]
fn in_row_blocks(
    rows: &[f32],
    dim: usize,
    out: &mut Vec<(u32, f32)>,
    block: impl Fn([&[f32]; ROWS]) -> [(u32, f32); ROWS],
    single: impl Fn([&[f32]; 1]) -> [(u32, f32); 1],
) {
    out.clear();
    let mut blocks = rows.chunks_exact(ROWS * dim);
    for chunk in &mut blocks {
        out.extend_from_slice(&block(std::array::from_fn(|r| {
            &chunk[r * dim..(r + 1) * dim]
        })));
    }
    for row in blocks.remainder().chunks_exact(dim) {
        out.extend_from_slice(&single([row]));
    }
}

/// A vocabulary of k centres of dimension `dim`.
#[derive(Clone, Debug, PartialEq)]
pub struct Vocabulary {
    dim: usize,
    centres: Vec<f32>,
    /// The centres in the nearest-centre kernel's layout.
    panels: Panels,
}

impl Vocabulary {
    /// A vocabulary from centres stored row after row. Error if `dim` is 0,
    /// the length is not a multiple of `dim`, or there is no centre.
    pub fn from_centres(centres: Vec<f32>, dim: usize) -> Result<Self, FabmapError> {
        check_shape(&centres, dim)?;
        if centres.is_empty() {
            return Err(FabmapError::TooFewDescriptors { k: 1, found: 0 });
        }
        let panels = Panels::new(&centres, dim);
        Ok(Self {
            dim,
            centres,
            panels,
        })
    }

    /// Number of words k.
    pub fn len(&self) -> usize {
        self.centres.len() / self.dim
    }

    /// Always false: a vocabulary has at least one word.
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Descriptor dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The centre of word `w`.
    pub fn centre(&self, w: WordId) -> &[f32] {
        &self.centres[w.index() * self.dim..(w.index() + 1) * self.dim]
    }

    /// All centres, row after row.
    pub fn centres(&self) -> &[f32] {
        &self.centres
    }

    /// The word of each descriptor row (its nearest centre).
    pub fn nearest_words(&self, descriptors: &[f32]) -> Result<Vec<WordId>, FabmapError> {
        check_shape(descriptors, self.dim)?;
        let mut nearest = Vec::with_capacity(descriptors.len() / self.dim);
        nearest_all(descriptors, &self.panels, &mut nearest);
        Ok(nearest.into_iter().map(|(c, _)| WordId(c)).collect())
    }

    /// The set of words present in one image's descriptors: nearest
    /// centres, sorted and de-duplicated.
    pub fn quantise(&self, descriptors: &[f32]) -> Result<BagOfWords, FabmapError> {
        Ok(BagOfWords::from_unsorted(self.nearest_words(descriptors)?))
    }

    /// [`Vocabulary::quantise`] for many images, in parallel over images;
    /// the result does not depend on the thread count.
    pub fn quantise_images<D: AsRef<[f32]> + Sync>(
        &self,
        images: &[D],
    ) -> Result<Vec<BagOfWords>, FabmapError> {
        images
            .par_iter()
            .map(|d| self.quantise(d.as_ref()))
            .collect()
    }
}

fn check_shape(data: &[f32], dim: usize) -> Result<(), FabmapError> {
    if dim == 0 || !data.len().is_multiple_of(dim) {
        return Err(FabmapError::DescriptorShape {
            len: data.len(),
            dim,
        });
    }
    Ok(())
}

/// Learns a vocabulary from training descriptors (rows of `dim` values).
/// k-means draws its initial centres from `seed`; the result does not
/// depend on the thread count. Errors: bad shape, invalid config, fewer
/// descriptors than k.
pub fn train_vocabulary(
    descriptors: &[f32],
    dim: usize,
    config: &VocabularyConfig,
    seed: u64,
) -> Result<Vocabulary, FabmapError> {
    config.validate()?;
    check_shape(descriptors, dim)?;
    let n = descriptors.len() / dim;
    let centres = match *config {
        VocabularyConfig::KMeans {
            k,
            max_iterations,
            tolerance,
        } => {
            if n < k {
                return Err(FabmapError::TooFewDescriptors { k, found: n });
            }
            kmeans(descriptors, dim, k, max_iterations, tolerance, seed)
        }
        VocabularyConfig::ModifiedSequential { cluster_radius } => {
            if n == 0 {
                return Err(FabmapError::TooFewDescriptors { k: 1, found: 0 });
            }
            modified_sequential(descriptors, dim, cluster_radius)
        }
    };
    Vocabulary::from_centres(centres, dim)
}

/// Nearest centre of every row, in parallel over fixed-size tasks.
fn assign(descriptors: &[f32], dim: usize, centres: &[f32], out: &mut [(u32, f32)]) {
    let panels = Panels::new(centres, dim);
    out.par_chunks_mut(TASK_ROWS)
        .zip(descriptors.par_chunks(TASK_ROWS * dim))
        .for_each_init(Vec::new, |scratch, (out, rows)| {
            nearest_all(rows, &panels, scratch);
            out.copy_from_slice(scratch);
        });
}

/// k-means++ seeding: the first centre uniform, each next one drawn with
/// probability proportional to the squared distance to the nearest centre
/// so far.
fn kmeans_plus_plus(descriptors: &[f32], dim: usize, k: usize, rng: &mut Pcg64) -> Vec<f32> {
    let n = descriptors.len() / dim;
    let row = |i: usize| &descriptors[i * dim..(i + 1) * dim];
    let mut centres = Vec::with_capacity(k * dim);
    let first = rng.random_range(0..n);
    centres.extend_from_slice(row(first));
    let mut d2: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|i| dist_sq(row(i), row(first)))
        .collect();
    for _ in 1..k {
        let total: f64 = d2.iter().map(|&d| f64::from(d)).sum();
        let next = if total > 0.0 {
            let target = rng.random::<f64>() * total;
            let mut cumulative = 0.0;
            // If rounding leaves the target unreached, the last point with
            // a positive weight is taken.
            let mut chosen = 0;
            for (i, &d) in d2.iter().enumerate() {
                if d > 0.0 {
                    chosen = i;
                    cumulative += f64::from(d);
                    if cumulative > target {
                        break;
                    }
                }
            }
            chosen
        } else {
            // Every point coincides with a centre: any choice duplicates one.
            rng.random_range(0..n)
        };
        let centre = row(next);
        d2.par_iter_mut().enumerate().for_each(|(i, d)| {
            *d = d.min(dist_sq(row(i), centre));
        });
        centres.extend_from_slice(centre);
    }
    centres
}

/// Lloyd's iterations from a k-means++ start. Centre sums are accumulated
/// in f64 in descriptor order. An empty cluster takes the descriptor
/// farthest from its centre (not taken yet in that iteration).
fn kmeans(
    descriptors: &[f32],
    dim: usize,
    k: usize,
    max_iterations: usize,
    tolerance: f64,
    seed: u64,
) -> Vec<f32> {
    let n = descriptors.len() / dim;
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut centres = kmeans_plus_plus(descriptors, dim, k, &mut rng);
    let mut nearest = vec![(u32::MAX, 0f32); n];
    let mut labels = vec![u32::MAX; n];
    let mut sums = vec![0f64; k * dim];
    let mut counts = vec![0usize; k];
    let mut new_centre = vec![0f32; dim];
    for _ in 0..max_iterations {
        assign(descriptors, dim, &centres, &mut nearest);
        let mut changed = 0usize;
        for (label, &(c, _)) in labels.iter_mut().zip(&nearest) {
            if *label != c {
                *label = c;
                changed += 1;
            }
        }
        if changed == 0 {
            break;
        }
        sums.fill(0.0);
        counts.fill(0);
        for (i, &c) in labels.iter().enumerate() {
            let c = c as usize;
            counts[c] += 1;
            for (s, &x) in sums[c * dim..(c + 1) * dim]
                .iter_mut()
                .zip(&descriptors[i * dim..(i + 1) * dim])
            {
                *s += f64::from(x);
            }
        }
        let mut farthest: Vec<usize> = Vec::new();
        if counts.contains(&0) {
            farthest = (0..n).collect();
            // Ascending distance, ties by descending index: popping gives
            // the farthest descriptor, the lowest index among equals.
            farthest.sort_by(|&a, &b| nearest[a].1.total_cmp(&nearest[b].1).then(b.cmp(&a)));
        }
        let mut max_shift_sq = 0f64;
        for c in 0..k {
            if counts[c] == 0 {
                let i = farthest
                    .pop()
                    .expect("fewer empty clusters than descriptors, as k <= n");
                new_centre.copy_from_slice(&descriptors[i * dim..(i + 1) * dim]);
            } else {
                let inv = 1.0 / counts[c] as f64;
                for (x, s) in new_centre.iter_mut().zip(&sums[c * dim..(c + 1) * dim]) {
                    *x = (s * inv) as f32;
                }
            }
            let old = &mut centres[c * dim..(c + 1) * dim];
            max_shift_sq = max_shift_sq.max(f64::from(dist_sq(old, &new_centre)));
            old.copy_from_slice(&new_centre);
        }
        if max_shift_sq.sqrt() <= tolerance {
            break;
        }
    }
    centres
}

/// openFABMAP's modified sequential clustering (see
/// [`VocabularyConfig::ModifiedSequential`]). Departure: openFABMAP sums
/// the members in f32; the means here are taken in f64 (differences at the
/// f32 rounding level).
fn modified_sequential(descriptors: &[f32], dim: usize, cluster_radius: f64) -> Vec<f32> {
    let radius_sq = cluster_radius * cluster_radius;
    let mut initial: Vec<f32> = descriptors[..dim].to_vec();
    for row in descriptors.chunks_exact(dim).skip(1) {
        let far = initial
            .chunks_exact(dim)
            .all(|c| f64::from(dist_sq(row, c)) > radius_sq);
        if far {
            initial.extend_from_slice(row);
        }
    }
    let k = initial.len() / dim;
    let mut nearest = vec![(0u32, 0f32); descriptors.len() / dim];
    assign(descriptors, dim, &initial, &mut nearest);
    let mut sums = vec![0f64; k * dim];
    let mut counts = vec![0usize; k];
    for (row, &(c, _)) in descriptors.chunks_exact(dim).zip(&nearest) {
        let c = c as usize;
        counts[c] += 1;
        for (s, &x) in sums[c * dim..(c + 1) * dim].iter_mut().zip(row) {
            *s += f64::from(x);
        }
    }
    // Each initial centre is a descriptor at distance 0 from itself and
    // farther than the radius from every earlier centre, so no cluster is empty.
    sums.chunks_exact(dim)
        .zip(&counts)
        .flat_map(|(s, &count)| s.iter().map(move |v| (v / count as f64) as f32))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform_rows(n: usize, dim: usize, half_width: f32, seed: u64) -> Vec<f32> {
        let mut rng = Pcg64::seed_from_u64(seed);
        (0..n * dim)
            .map(|_| rng.random_range(-half_width..half_width))
            .collect()
    }

    /// Every copy of the nearest-centre kernel gives, bit for bit, a plain
    /// scan with `dist_sq` (the first minimum in centre order): odd and
    /// even row counts, dimensions around the partial-sum width, centre
    /// counts around the panel width, duplicated centres (exact ties) and
    /// rows equal to centres.
    #[test]
    fn nearest_kernels_equal_a_plain_scan() {
        for (case, &(dim, rows, k)) in [
            (1, 5, 3),
            (7, 9, 16),
            (8, 4, 17),
            (16, 11, 31),
            (32, 40, 100),
            (33, 7, 48),
        ]
        .iter()
        .enumerate()
        {
            let data = uniform_rows(rows, dim, 1.0, 100 + case as u64);
            let mut centres = uniform_rows(k, dim, 1.0, 200 + case as u64);
            // Ties: centre k − 1 repeats centre 0, and row 0 is centre 1.
            let first = centres[..dim].to_vec();
            centres[(k - 1) * dim..].copy_from_slice(&first);
            let mut data = data;
            data[..dim].copy_from_slice(&centres[dim..2 * dim]);
            let plain: Vec<(u32, f32)> = data
                .chunks_exact(dim)
                .map(|x| {
                    let mut best = (0u32, f32::INFINITY);
                    for (c, centre) in centres.chunks_exact(dim).enumerate() {
                        let d = dist_sq(x, centre);
                        if d < best.1 {
                            best = (c as u32, d);
                        }
                    }
                    best
                })
                .collect();
            let panels = Panels::new(&centres, dim);
            let mut copies: Vec<(&str, Vec<(u32, f32)>)> = Vec::new();
            let mut out = Vec::new();
            nearest_all_portable(&data, &panels, &mut out);
            copies.push(("portable", out.clone()));
            nearest_all(&data, &panels, &mut out);
            copies.push(("dispatched", out.clone()));
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: AVX2 detected just above.
                    unsafe { nearest_all_avx2(&data, &panels, &mut out) };
                    copies.push(("avx2", out.clone()));
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: AVX-512F detected just above.
                    unsafe { nearest_all_avx512(&data, &panels, &mut out) };
                    copies.push(("avx512", out.clone()));
                }
            }
            // Every copy this CPU runs is checked (the build script's
            // `cpu_has` is what the CPU was found to have).
            for (name, has) in [
                ("avx2", cfg!(cpu_has = "avx2")),
                ("avx512", cfg!(cpu_has = "avx512f")),
            ] {
                let checked = copies.iter().any(|(n, _)| *n == name);
                assert_eq!(checked, has, "the {name} copy checked: {checked}");
            }
            for (name, got) in copies {
                assert_eq!(got.len(), plain.len(), "{name} dim {dim}");
                for (g, p) in got.iter().zip(&plain) {
                    assert_eq!(
                        (g.0, g.1.to_bits()),
                        (p.0, p.1.to_bits()),
                        "{name} dim {dim}"
                    );
                }
            }
        }
    }

    /// The reference: every centre tried, distances in f64, first minimum.
    fn naive_nearest(rows: &[f32], dim: usize, centres: &[f32]) -> Vec<WordId> {
        rows.chunks_exact(dim)
            .map(|x| {
                let mut best = (0usize, f64::INFINITY);
                for (c, centre) in centres.chunks_exact(dim).enumerate() {
                    let d: f64 = x
                        .iter()
                        .zip(centre)
                        .map(|(a, b)| (f64::from(*a) - f64::from(*b)).powi(2))
                        .sum();
                    if d < best.1 {
                        best = (c, d);
                    }
                }
                WordId(best.0 as u32)
            })
            .collect()
    }

    /// Five well-separated blobs of 16-d points (centres 4 apart or more,
    /// noise within ±0.2 per coordinate), in shuffled order.
    fn blobs() -> (Vec<f32>, Vec<usize>, usize) {
        let dim = 16;
        let truth: Vec<Vec<f32>> = (0..5)
            .map(|b| {
                (0..dim)
                    .map(|d| if d == b { 4.0 * (b as f32 + 1.0) } else { 0.0 })
                    .collect()
            })
            .collect();
        let mut rng = Pcg64::seed_from_u64(11);
        let mut data = Vec::new();
        let mut labels = Vec::new();
        for i in 0..250 {
            let b = (i * 7) % 5;
            labels.push(b);
            data.extend(truth[b].iter().map(|t| t + rng.random_range(-0.2f32..0.2)));
        }
        (data, labels, dim)
    }

    #[test]
    fn kmeans_recovers_separated_clusters() {
        let (data, truth, dim) = blobs();
        let config = VocabularyConfig::KMeans {
            k: 5,
            max_iterations: 50,
            tolerance: 0.0,
        };
        let vocabulary = train_vocabulary(&data, dim, &config, 3).expect("valid input");
        assert_eq!(vocabulary.len(), 5);
        let words = vocabulary.nearest_words(&data).expect("shape ok");
        // Same blob <=> same word.
        for i in 0..truth.len() {
            for j in 0..truth.len() {
                assert_eq!(
                    truth[i] == truth[j],
                    words[i] == words[j],
                    "points {i}, {j}"
                );
            }
        }
        // Each centre is the mean of its blob.
        for b in 0..5 {
            let members: Vec<usize> = (0..truth.len()).filter(|&i| truth[i] == b).collect();
            let centre = vocabulary.centre(words[members[0]]);
            for d in 0..dim {
                let mean = members
                    .iter()
                    .map(|&i| f64::from(data[i * dim + d]))
                    .sum::<f64>()
                    / members.len() as f64;
                assert!((f64::from(centre[d]) - mean).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn kmeans_is_seeded_and_thread_count_free() {
        let data = uniform_rows(600, 8, 1.0, 5);
        let config = VocabularyConfig::KMeans {
            k: 20,
            max_iterations: 30,
            tolerance: 1e-6,
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool builds")
                .install(|| train_vocabulary(&data, 8, &config, 9).expect("valid input"))
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
        let other_seed = train_vocabulary(&data, 8, &config, 10).expect("valid input");
        assert_ne!(one, other_seed);
    }

    #[test]
    fn quantisation_equals_naive_reference() {
        // dim 13 exercises the lane remainder, 203 rows the block remainder.
        for dim in [13, 64] {
            let centres = uniform_rows(37, dim, 1.0, 1);
            let vocabulary = Vocabulary::from_centres(centres.clone(), dim).expect("shape ok");
            let rows = uniform_rows(203, dim, 1.0, 2);
            let expected = naive_nearest(&rows, dim, &centres);
            assert_eq!(vocabulary.nearest_words(&rows).expect("shape ok"), expected);

            let images: Vec<&[f32]> = rows.chunks(dim * 29).collect();
            let bags = vocabulary.quantise_images(&images).expect("shape ok");
            for (bag, image) in bags.iter().zip(&images) {
                let words = BagOfWords::from_unsorted(naive_nearest(image, dim, &centres));
                assert_eq!(bag, &words);
            }
        }
    }

    #[test]
    fn modified_sequential_by_hand() {
        // Radius 1 in 1-D: 0 starts a cluster, 0.1 joins it, 5 starts one,
        // 5.2 and 0.05 join; means 0.05 and 5.1.
        let data = [0.0f32, 0.1, 5.0, 5.2, 0.05];
        let config = VocabularyConfig::ModifiedSequential {
            cluster_radius: 1.0,
        };
        let vocabulary = train_vocabulary(&data, 1, &config, 0).expect("valid input");
        assert_eq!(vocabulary.len(), 2);
        assert!((vocabulary.centres()[0] - 0.05).abs() < 1e-6);
        assert!((vocabulary.centres()[1] - 5.1).abs() < 1e-6);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let config = VocabularyConfig::KMeans {
            k: 4,
            max_iterations: 5,
            tolerance: 0.0,
        };
        assert_eq!(
            train_vocabulary(&[0.0; 6], 2, &config, 0),
            Err(FabmapError::TooFewDescriptors { k: 4, found: 3 })
        );
        assert_eq!(
            train_vocabulary(&[0.0; 7], 2, &config, 0),
            Err(FabmapError::DescriptorShape { len: 7, dim: 2 })
        );
        let vocabulary = Vocabulary::from_centres(vec![0.0; 4], 2).expect("shape ok");
        assert_eq!(
            vocabulary.quantise(&[0.0; 3]),
            Err(FabmapError::DescriptorShape { len: 3, dim: 2 })
        );
    }
}
