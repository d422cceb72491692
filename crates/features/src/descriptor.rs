//! Orientation assignment and Haar-wavelet descriptors (Bay et al. 2008, §4).

use std::f32::consts::{FRAC_PI_3, PI, TAU};

use crate::DescriptorKind;
use crate::detector::Candidate;
use crate::integral::Integral;

/// Samples per side of the descriptor window (20s wide, one sample every s).
const GRID: usize = 20;

/// Gaussian weights, independent of the scale because offsets are in units
/// of s: the 20×20 descriptor samples (σ = 3.3 s, Bay et al. 2008, §4.2) and
/// the 11×11 square around the orientation disc (σ = 2 s, §4.1).
pub(crate) struct DescriptorWeights {
    window: [f32; GRID * GRID],
    disc: [f32; 121],
}

impl DescriptorWeights {
    pub(crate) fn new() -> Self {
        let mut disc = [0.0f32; 121];
        for j in -5i32..=5 {
            for i in -5i32..=5 {
                disc[((j + 5) * 11 + i + 5) as usize] = (-((i * i + j * j) as f32) / 8.0).exp();
            }
        }
        let mut w = [0.0f32; GRID * GRID];
        let two_sigma_sq = 2.0 * 3.3f32 * 3.3;
        for j in 0..GRID {
            for i in 0..GRID {
                let (u, v) = (i as f32 - 9.5, j as f32 - 9.5);
                w[j * GRID + i] = (-(u * u + v * v) / two_sigma_sq).exp();
            }
        }
        Self { window: w, disc }
    }
}

/// Dominant orientation (Bay et al. 2008, §4.1): Haar responses of side 4s
/// at the points of a radius-6s disc sampled every s, weighted by a Gaussian
/// with σ = 2s, summed in a sliding window of π/3; the angle of the longest
/// sum. Radians in image coordinates (x right, y down), in (−π, π].
pub(crate) fn orientation(ii: &Integral, kp: &Candidate, weights: &DescriptorWeights) -> f32 {
    const MAX: usize = 128;
    let s = kp.scale;

    // (angle, dx, dy) of each sample; the disc i² + j² < 36 has 113 points.
    let mut samples = [(0.0f32, 0.0f32, 0.0f32); MAX];
    let mut n = 0;
    for j in -5i32..=5 {
        for i in -5i32..=5 {
            let r_sq = i * i + j * j;
            if r_sq >= 36 {
                continue;
            }
            let weight = weights.disc[((j + 5) * 11 + i + 5) as usize];
            // Haar side 4s: half-side 2s.
            let rows = ii.haar_rows(kp.y_base, kp.dy_px + j as f32 * s, 2.0 * s);
            let cols = ii.haar_cols(kp.x_base, kp.dx_px + i as f32 * s, 2.0 * s);
            let (dx, dy) = ii.haar(&rows, &cols);
            let (dx, dy) = (dx * weight, dy * weight);
            if dx == 0.0 && dy == 0.0 {
                continue;
            }
            let mut a = dy.atan2(dx);
            if a < 0.0 {
                a += TAU;
            }
            samples[n] = (a, dx, dy);
            n += 1;
        }
    }
    let samples = &mut samples[..n];
    samples.sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
    // Sliding window [a_k, a_k + π/3) over the circle, two pointers over the
    // list seen twice.
    let at = |m: usize| {
        let (a, dx, dy) = samples[m % n];
        (if m >= n { a + TAU } else { a }, dx, dy)
    };
    let (mut best_sq, mut best) = (-1.0f32, (0.0f32, 0.0f32));
    let (mut end, mut sx, mut sy) = (0usize, 0.0f32, 0.0f32);
    for start in 0..n {
        let (first_angle, first_dx, first_dy) = at(start);
        let limit = first_angle + FRAC_PI_3;
        if end < start {
            end = start;
        }
        while end < start + n && at(end).0 < limit {
            let (_, dx, dy) = at(end);
            sx += dx;
            sy += dy;
            end += 1;
        }
        let len_sq = sx * sx + sy * sy;
        if len_sq > best_sq {
            best_sq = len_sq;
            best = (sx, sy);
        }
        // Drop the window's first sample before moving on.
        if end > start {
            sx -= first_dx;
            sy -= first_dy;
        }
    }
    if best_sq <= 0.0 {
        0.0
    } else {
        best.1.atan2(best.0).clamp(-PI, PI)
    }
}

/// Computes the descriptor of `kp` into `out` (length `kind.dim()`), unit
/// length unless every response is zero (then all zeros).
///
/// Bay et al. 2008, §4.2: a square window of side 20s aligned with the
/// orientation, sampled every s (20×20 points), Haar responses of side 2s
/// rotated into the window's frame and weighted by a Gaussian (σ = 3.3s),
/// summed per sub-region. `Surf64`: 4×4 sub-regions × (Σdx, Σdy, Σ|dx|,
/// Σ|dy|). `Surf128` (the paper's extended SURF) and `Surf32` (2×2
/// sub-regions, docs/design.md §3): per sub-region (Σdx | dy<0, Σdx | dy≥0,
/// Σ|dx| | dy<0, Σ|dx| | dy≥0, Σdy | dx<0, Σdy | dx≥0, Σ|dy| | dx<0,
/// Σ|dy| | dx≥0). Sub-regions are stored row by row from the top left of the
/// window.
///
/// Haar responses are integrated at sub-pixel precision (bilinear reads of
/// the integral image), not at the nearest pixel: the paper leaves this
/// open, and rounding sample positions at small scales cost about a tenth of
/// the correct matches on the graf pair.
///
/// Departure from the paper: boxes that leave the image are clipped (pixels
/// outside count as zero), as OpenSURF does, instead of dropping keypoints
/// near the top and bottom edges (a 256-row panorama would lose most of its
/// large-scale keypoints).
pub(crate) fn describe(
    ii: &Integral,
    kp: &Candidate,
    orientation_rad: f32,
    kind: DescriptorKind,
    weights: &DescriptorWeights,
    out: &mut [f32],
) {
    let s = kp.scale;
    // Weighted responses in the window's frame, sample (i, j) at j·GRID + i.
    let mut rx = [0.0f32; GRID * GRID];
    let mut ry = [0.0f32; GRID * GRID];
    if orientation_rad == 0.0 {
        // Upright: the wavelets (half-side s) lie on an axis-aligned grid of
        // spacing s, so wavelet j's edges at (j − 10.5)s, (j − 9.5)s and
        // (j − 8.5)s are edges j, j + 1, j + 2 of one grid of 22 edges per
        // axis, read once per keypoint.
        const EDGES: usize = GRID + 2;
        let edge = |k: usize| (k as f32 - 10.5) * s;
        let rows: [_; EDGES] =
            std::array::from_fn(|k| ii.row_corner(kp.y_base, kp.dy_px + edge(k)));
        let cols: [_; EDGES] =
            std::array::from_fn(|k| ii.col_corner(kp.x_base, kp.dx_px + edge(k)));
        let mut grid = [[0.0f64; EDGES]; EDGES];
        ii.corner_grid(&rows, &cols, &mut grid);
        let g = |r: usize, c: usize| grid[r][c];
        let bx = |r0: usize, r1: usize, c0: usize, c1: usize| {
            g(r1, c1) - g(r0, c1) - g(r1, c0) + g(r0, c0)
        };
        for j in 0..GRID {
            for i in 0..GRID {
                let dx = bx(j, j + 2, i + 1, i + 2) - bx(j, j + 2, i, i + 1);
                let dy = bx(j + 1, j + 2, i, i + 2) - bx(j, j + 1, i, i + 2);
                let w = weights.window[j * GRID + i];
                rx[j * GRID + i] = w * dx as f32;
                ry[j * GRID + i] = w * dy as f32;
            }
        }
    } else {
        let (sin, cos) = orientation_rad.sin_cos();
        let offset = |k: usize| (k as f32 - 9.5) * s;
        for j in 0..GRID {
            let v = offset(j);
            for i in 0..GRID {
                let u = offset(i);
                // Haar side 2s: half-side s.
                let rows = ii.haar_rows(kp.y_base, kp.dy_px + u * sin + v * cos, s);
                let cols = ii.haar_cols(kp.x_base, kp.dx_px + u * cos - v * sin, s);
                let (dx, dy) = ii.haar(&rows, &cols);
                let w = weights.window[j * GRID + i];
                rx[j * GRID + i] = w * (dx * cos + dy * sin);
                ry[j * GRID + i] = w * (-dx * sin + dy * cos);
            }
        }
    }
    let subregions = kind.subregions();
    let per = GRID / subregions;
    let split = kind.split();
    let values = if split { 8 } else { 4 };
    for sy in 0..subregions {
        for sx in 0..subregions {
            let mut acc = [0.0f32; 8];
            for j in sy * per..(sy + 1) * per {
                let row = j * GRID + sx * per;
                for (&x, &y) in rx[row..row + per].iter().zip(&ry[row..row + per]) {
                    if split {
                        let (neg_y, neg_x) = (y < 0.0, x < 0.0);
                        let pick = |neg: bool, v: f32| if neg { (v, 0.0) } else { (0.0, v) };
                        let (a, b) = pick(neg_y, x);
                        let (c, d) = pick(neg_x, y);
                        acc[0] += a;
                        acc[1] += b;
                        acc[2] += a.abs();
                        acc[3] += b.abs();
                        acc[4] += c;
                        acc[5] += d;
                        acc[6] += c.abs();
                        acc[7] += d.abs();
                    } else {
                        acc[0] += x;
                        acc[1] += y;
                        acc[2] += x.abs();
                        acc[3] += y.abs();
                    }
                }
            }
            let base = (sy * subregions + sx) * values;
            out[base..base + values].copy_from_slice(&acc[..values]);
        }
    }
    let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm > 0.0 {
        out.iter_mut().for_each(|v| *v /= norm);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::GrayImage;

    fn candidate(x: i64, y: i64, scale: f32) -> Candidate {
        Candidate {
            x_base: x,
            y_base: y,
            dx_px: 0.0,
            dy_px: 0.0,
            scale,
            response: 1.0,
            laplacian_positive: false,
        }
    }

    #[test]
    fn a_horizontal_ramp_gives_positive_dx_only() {
        // I = 2x: every dx = +2·hs·2hs·hs... > 0, every dy = 0.
        let image = GrayImage::from_fn(120, 120, |x, _| image::Luma([(2 * x) as u8]));
        let ii = Integral::new(&image, 0);
        let kp = candidate(60, 60, 2.0);
        let weights = DescriptorWeights::new();
        let mut d = [0.0f32; 64];
        describe(&ii, &kp, 0.0, DescriptorKind::Surf64, &weights, &mut d);
        // All 16 sub-regions have Σdx = Σ|dx| > 0 and Σdy = Σ|dy| = 0; the
        // window is symmetric, so the four centre cells carry equal weight.
        for cell in d.chunks_exact(4) {
            assert!(
                cell[0] > 0.0 && (cell[0] - cell[2]).abs() < 1e-6,
                "{cell:?}"
            );
            assert!(cell[1].abs() < 1e-6 && cell[3].abs() < 1e-6, "{cell:?}");
        }
        let norm: f32 = d.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-5);
        // Orientation of a ramp rising to the right: 0 rad.
        assert!(orientation(&ii, &kp, &DescriptorWeights::new()).abs() < 1e-6);
        // Surf32 on the same ramp: dy = 0 counts as dy ≥ 0, so only
        // Σdx|dy≥0 (index 1) and Σ|dx||dy≥0 (index 3) are non-zero, equal in
        // the four cells: each 1/√8.
        let mut d32 = [0.0f32; 32];
        describe(&ii, &kp, 0.0, DescriptorKind::Surf32, &weights, &mut d32);
        for cell in d32.chunks_exact(8) {
            for (k, v) in cell.iter().enumerate() {
                let expected = if k == 1 || k == 3 {
                    1.0 / 8f32.sqrt()
                } else {
                    0.0
                };
                assert!((v - expected).abs() < 1e-5, "{cell:?}");
            }
        }
        // Surf128: the same split layout in 16 cells. Surf64 holds each cell's
        // Σdx twice (as Σdx and Σ|dx|), Surf128 too (indices 1 and 3), so after
        // normalisation the values are equal.
        let mut d128 = [0.0f32; 128];
        describe(&ii, &kp, 0.0, DescriptorKind::Surf128, &weights, &mut d128);
        for (cell, c64) in d128.chunks_exact(8).zip(d.chunks_exact(4)) {
            for (k, v) in cell.iter().enumerate() {
                let expected = if k == 1 || k == 3 { c64[0] } else { 0.0 };
                assert!((v - expected).abs() < 1e-5, "{cell:?} vs {c64:?}");
            }
        }
    }

    #[test]
    fn orientation_follows_the_gradient_direction() {
        // A vertical ramp, brighter downwards: gradient along +y, angle π/2.
        let image = GrayImage::from_fn(120, 120, |_, y| image::Luma([(2 * y) as u8]));
        let ii = Integral::new(&image, 0);
        let a = orientation(&ii, &candidate(60, 60, 2.0), &DescriptorWeights::new());
        assert!((a - PI / 2.0).abs() < 1e-5, "{a}");
        // A diagonal ramp I = x + y: angle π/4.
        let image = GrayImage::from_fn(120, 120, |x, y| image::Luma([(x + y) as u8]));
        let ii = Integral::new(&image, 0);
        let a = orientation(&ii, &candidate(60, 60, 2.0), &DescriptorWeights::new());
        assert!((a - PI / 4.0).abs() < 1e-5, "{a}");
    }

    #[test]
    fn upright_corner_grid_equals_the_per_sample_sampler() {
        // The upright path reads one shared grid of corners; a rotation of
        // 1e-6 rad takes the general per-sample path at positions at most
        // 1e-4 px away, so the descriptors must agree closely.
        let image = GrayImage::from_fn(200, 160, |x, y| {
            let (u, v) = (x as f32, y as f32);
            image::Luma([(128.0
                + 60.0 * (u * 0.21).sin() * (v * 0.13 + 0.5 * (u * 0.05).cos()).cos())
                as u8])
        });
        let ii = Integral::new(&image, 0);
        let weights = DescriptorWeights::new();
        let mut kp = candidate(97, 83, 2.7);
        kp.dx_px = 0.31;
        kp.dy_px = -0.22;
        for kind in [
            DescriptorKind::Surf32,
            DescriptorKind::Surf64,
            DescriptorKind::Surf128,
        ] {
            let mut a = vec![0.0f32; kind.dim()];
            let mut b = vec![0.0f32; kind.dim()];
            describe(&ii, &kp, 0.0, kind, &weights, &mut a);
            describe(&ii, &kp, 1e-6, kind, &weights, &mut b);
            let worst = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-3, "{kind:?}: {worst}");
            assert!((a.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn oriented_descriptor_of_a_rotated_ramp_equals_the_upright_one() {
        // Ramp along +y described with orientation π/2 sees, in its own
        // frame, what the upright descriptor sees on a ramp along +x.
        let weights = DescriptorWeights::new();
        let ramp_x = GrayImage::from_fn(160, 160, |x, _| image::Luma([(x + 10) as u8]));
        let ramp_y = GrayImage::from_fn(160, 160, |_, y| image::Luma([(y + 10) as u8]));
        let kp = candidate(80, 80, 2.0);
        let (mut a, mut b) = ([0.0f32; 64], [0.0f32; 64]);
        describe(
            &Integral::new(&ramp_x, 0),
            &kp,
            0.0,
            DescriptorKind::Surf64,
            &weights,
            &mut a,
        );
        describe(
            &Integral::new(&ramp_y, 0),
            &kp,
            PI / 2.0,
            DescriptorKind::Surf64,
            &weights,
            &mut b,
        );
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-4, "{a:?} vs {b:?}");
        }
    }
}
