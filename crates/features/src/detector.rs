//! Fast-Hessian detector (Bay et al. 2008, §3): box-filter approximations of
//! the Hessian's second derivatives over octaves and scales, 3×3×3
//! non-maximum suppression and quadratic interpolation.

use crate::SurfConfig;
use crate::integral::Integral;

/// Weight of `Dxy` in the determinant (Bay et al. 2008, Eq. 4 of the paper:
/// `det(H_approx) = Dxx·Dyy − (0.9·Dxy)²`).
const DXY_WEIGHT: f32 = 0.9;

/// A detected interest point before description.
///
/// The position is kept as an integer grid point plus a sub-pixel offset, so
/// that descriptor sampling positions of a panorama rolled by `k` columns are
/// exactly the original ones shifted by `k`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Candidate {
    /// Column of the sample grid point, pixels, in `[0, width)`.
    pub x_base: i64,
    /// Row of the sample grid point, pixels.
    pub y_base: i64,
    /// Interpolated sub-pixel offset from `x_base`, pixels.
    pub dx_px: f32,
    /// Interpolated sub-pixel offset from `y_base`, pixels.
    pub dy_px: f32,
    /// Detector scale s = 1.2 · L / 9, pixels.
    pub scale: f32,
    /// Interpolated determinant response.
    pub response: f32,
    /// Sign of the trace `Dxx + Dyy` (the Laplacian): true for ≥ 0, i.e. a
    /// dark blob on a bright background.
    pub laplacian_positive: bool,
}

impl Candidate {
    /// Sub-pixel column, wrapped into `[0, width)` when the image wraps.
    pub(crate) fn x_px(&self, width: usize, wrap: bool) -> f32 {
        let mut x = self.x_base as f32 + self.dx_px;
        let w = width as f32;
        if wrap && x < 0.0 {
            x += w;
        }
        // Also catches −ε + w rounding up to w.
        if wrap && x >= w {
            x -= w;
        }
        x
    }

    /// Sub-pixel row.
    pub(crate) fn y_px(&self) -> f32 {
        self.y_base as f32 + self.dy_px
    }
}

/// Box-filter responses `(Dxx, Dyy, Dxy)` of side `filter` centred on pixel
/// `(x, y)`, normalised by the filter area and by 255 (intensities in [0, 1]).
/// Boxes are clipped to the image. The lobe layout is the paper's Fig. 1:
/// for `L = 9` the `Dxx` lobes are 3 wide and 5 tall. `Dxy` has its positive
/// lobes top right and bottom left, so it is −∂²I/∂x∂y; only its square
/// enters the determinant.
pub(crate) fn hessian_at(ii: &Integral, x: i64, y: i64, filter: usize) -> (f32, f32, f32) {
    let l = (filter / 3) as i64;
    let b = ((filter - 1) / 2) as i64;
    let bx =
        |r0: i64, c0: i64, rows: i64, cols: i64| ii.box_sum_clamped(r0, c0, r0 + rows, c0 + cols);
    let dxx = bx(y - l + 1, x - b, 2 * l - 1, filter as i64)
        - 3.0 * bx(y - l + 1, x - l / 2, 2 * l - 1, l);
    let dyy = bx(y - b, x - l + 1, filter as i64, 2 * l - 1)
        - 3.0 * bx(y - l / 2, x - l + 1, l, 2 * l - 1);
    let dxy = bx(y - l, x + 1, l, l) + bx(y + 1, x - l, l, l)
        - bx(y - l, x - l, l, l)
        - bx(y + 1, x + 1, l, l);
    let norm = 1.0 / (255.0 * (filter * filter) as f32);
    (dxx * norm, dyy * norm, dxy * norm)
}

/// One layer's determinant responses on the octave's sample grid; zero where
/// the filter does not fit in the image.
struct Layer {
    filter: usize,
    responses: Vec<f32>,
}

/// Detects interest points (Bay et al. 2008, §3.3–3.4; §4.1 of the paper for
/// the filter sizes and sampling steps).
pub(crate) fn detect(ii: &Integral, config: &SurfConfig, wrap: bool) -> Vec<Candidate> {
    let mut found = Vec::new();
    let (w, h) = (ii.width(), ii.height());
    for octave in 0..config.octaves {
        let step = config.step(octave);
        let rows = h.div_ceil(step);
        let cols = w.div_ceil(step);
        let filters: Vec<usize> = (0..config.intervals + 2)
            .map(|i| config.filter_size(octave, i))
            .collect();
        let largest = filters[filters.len() - 1];
        if largest + 2 * step > h || (!wrap && largest + 2 * step > w) {
            break;
        }
        let layers: Vec<Layer> = filters
            .iter()
            .map(|&filter| Layer {
                filter,
                responses: responses(ii, filter, step, rows, cols, wrap),
            })
            .collect();
        for middle in 1..layers.len() - 1 {
            suppress_and_interpolate(
                ii,
                &layers[middle - 1..=middle + 1],
                step,
                (rows, cols),
                config.hessian_threshold,
                wrap,
                &mut found,
            );
        }
    }
    found
}

/// Determinant responses of one filter on the sample grid, row by row
/// (Bay et al. 2008, Eq. 4 of the paper with the area normalisation of §3.3).
///
/// Runs a copy compiled with AVX2 where the CPU has it (chosen at run time):
/// the band arithmetic is integer and the determinant uses separate
/// multiplies and subtractions (no fused multiply-add), so both copies give
/// the same bits.
fn responses(
    ii: &Integral,
    filter: usize,
    step: usize,
    rows: usize,
    cols: usize,
    wrap: bool,
) -> Vec<f32> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected on this CPU.
        return unsafe { responses_avx2(ii, filter, step, rows, cols, wrap) };
    }
    responses_portable(ii, filter, step, rows, cols, wrap)
}

/// [`responses_portable`] compiled with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn responses_avx2(
    ii: &Integral,
    filter: usize,
    step: usize,
    rows: usize,
    cols: usize,
    wrap: bool,
) -> Vec<f32> {
    responses_portable(ii, filter, step, rows, cols, wrap)
}

/// The body of [`responses`], inlined into each compiled copy.
#[inline(always)]
fn responses_portable(
    ii: &Integral,
    filter: usize,
    step: usize,
    rows: usize,
    cols: usize,
    wrap: bool,
) -> Vec<f32> {
    let mut out = vec![0.0f32; rows * cols];
    let (w, h) = (ii.width(), ii.height());
    let d = ii.data();
    let s = ii.stride();
    let pad = ii.pad();
    let l = filter / 3;
    let b = (filter - 1) / 2;
    let norm = 1.0 / (255.0 * (filter * filter) as f32);
    let weight_sq = DXY_WEIGHT * DXY_WEIGHT;
    // The filter fits where b ≤ y and y + b < h (same for x without wrap).
    let (c_lo, c_hi) = if wrap {
        (0, cols)
    } else {
        (b.div_ceil(step), (w - b).div_ceil(step))
    };
    let r_lo = b.div_ceil(step);
    let r_hi = (h - b).div_ceil(step);
    if r_lo >= r_hi || c_lo >= c_hi {
        return out;
    }
    let n = c_hi - c_lo;
    // Band arrays over the padded columns the row's filters touch: band index
    // j is padded column `origin + j`. Each holds the difference of two table
    // rows (a vertical band's prefix sums along x), so a box sum becomes the
    // difference of two band entries, and the three band combinations below
    // reduce Dxx, Dyy and Dxy to 4, 2 and 4 loads per sample, contiguous when
    // the step is 1 (the first octave, most of the work), which vectorises.
    let origin = c_lo * step + pad - b;
    let len = (c_hi - 1) * step + pad + b + 2 - origin;
    let mut band_xx = vec![0u32; len];
    let mut band_yy = vec![0u32; len];
    let mut band_xy = vec![0u32; len];
    // Responses at every column the samples span, when the step is above 1.
    let mut dense = vec![0f32; if step == 1 { 0 } else { (n - 1) * step + 1 }];
    let (o, k) = (l / 2, l - l / 2);
    let row = |offset: usize| &d[offset + origin..offset + origin + len];
    for r in r_lo..r_hi {
        let y = r * step;
        // Dxx: rows [y+1−l, y+l). Dyy: outer rows [y−b, y+b], inner rows
        // [y−l/2, y−l/2+l) weighted −3 (combined as outer − 3·inner). Dxy:
        // rows [y−l, y) minus rows [y+1, y+l+1).
        let (xx0, xx1) = (row((y + 1 - l) * s), row((y + l) * s));
        let (yy0, yy1) = (row((y - b) * s), row((y + b + 1) * s));
        let (yi0, yi1) = (row((y - o) * s), row((y + k) * s));
        let (xy0, xy1, xy2, xy3) = (
            row((y - l) * s),
            row(y * s),
            row((y + 1) * s),
            row((y + l + 1) * s),
        );
        for j in 0..len {
            band_xx[j] = xx1[j].wrapping_sub(xx0[j]);
            let outer = yy1[j].wrapping_sub(yy0[j]);
            let inner = yi1[j].wrapping_sub(yi0[j]);
            band_yy[j] = outer.wrapping_sub(inner.wrapping_mul(3));
            let top = xy1[j].wrapping_sub(xy0[j]);
            let bottom = xy3[j].wrapping_sub(xy2[j]);
            band_xy[j] = top.wrapping_sub(bottom);
        }
        let out_row = &mut out[r * cols + c_lo..r * cols + c_hi];
        // Sample k sits at band index b + k·step. With x that index:
        // Dxx = P[x+b+1] − P[x−b] − 3 (P[x−l/2+l] − P[x−l/2]),
        // Dyy = W[x+l] − W[x+1−l],
        // Dxy = Q[x+l+1] − Q[x+1] − Q[x] + Q[x−l].
        let det = |pa: u32,
                   pb: u32,
                   pc: u32,
                   pd: u32,
                   wa: u32,
                   wb: u32,
                   qa: u32,
                   qb: u32,
                   qc: u32,
                   qd: u32| {
            let dxx = pa
                .wrapping_sub(pb)
                .wrapping_sub(pc.wrapping_sub(pd).wrapping_mul(3)) as i32;
            let dyy = wa.wrapping_sub(wb) as i32;
            let dxy = qa.wrapping_sub(qb).wrapping_sub(qc).wrapping_add(qd) as i32;
            let (dxx, dyy, dxy) = (dxx as f32 * norm, dyy as f32 * norm, dxy as f32 * norm);
            dxx * dyy - weight_sq * dxy * dxy
        };
        // Every column of the band is evaluated (contiguous, so it
        // vectorises) and every step-th kept: for the steps of the upper
        // octaves that is cheaper than a strided scalar loop.
        let dense_row: &mut [f32] = if step == 1 { out_row } else { &mut dense[..] };
        let m = dense_row.len();
        let (pa, pb) = (&band_xx[2 * b + 1..][..m], &band_xx[..m]);
        let (pc, pd) = (&band_xx[b + k..][..m], &band_xx[b - o..][..m]);
        let (wa, wb) = (&band_yy[b + l..][..m], &band_yy[b + 1 - l..][..m]);
        let (qa, qb) = (&band_xy[b + l + 1..][..m], &band_xy[b + 1..][..m]);
        let (qc, qd) = (&band_xy[b..][..m], &band_xy[b - l..][..m]);
        for i in 0..m {
            dense_row[i] = det(
                pa[i], pb[i], pc[i], pd[i], wa[i], wb[i], qa[i], qb[i], qc[i], qd[i],
            );
        }
        if step > 1 {
            let out_row = &mut out[r * cols + c_lo..r * cols + c_hi];
            for (value, &d) in out_row.iter_mut().zip(dense.iter().step_by(step)) {
                *value = d;
            }
        }
    }
    out
}

/// 3×3×3 non-maximum suppression in the middle layer of `triple`, then
/// quadratic (second-order Taylor) interpolation of position and scale,
/// rejecting extrema whose offset leaves the sample cell (Brown and Lowe
/// 2002, as Bay et al. 2008 §3.4 prescribe).
fn suppress_and_interpolate(
    ii: &Integral,
    triple: &[Layer],
    step: usize,
    (rows, cols): (usize, usize),
    threshold: f32,
    wrap: bool,
    found: &mut Vec<Candidate>,
) {
    let (w, h) = (ii.width(), ii.height());
    let b_top = (triple[2].filter - 1) / 2;
    // A candidate's ±1 neighbours must lie where the largest filter fits.
    let fits = |i: usize, extent: usize| {
        i >= 1 && (i - 1) * step >= b_top && (i + 1) * step + b_top < extent
    };
    let filter_step = (triple[2].filter - triple[1].filter) as f32;
    let range = |count: usize, extent: usize| {
        let lo = (0..count).find(|&i| fits(i, extent));
        let hi = (0..count).rev().find(|&i| fits(i, extent));
        match (lo, hi) {
            (Some(lo), Some(hi)) => lo..hi + 1,
            _ => 0..0,
        }
    };
    let col_range = if wrap { 0..cols } else { range(cols, w) };
    let mid = &triple[1].responses;
    // Columns are scanned in blocks: a block with no response above the
    // threshold (most of them) is skipped with one vectorised count.
    const BLOCK: usize = 16;
    for r in range(rows, h) {
        let row = &mid[r * cols..(r + 1) * cols];
        let above = |c: usize| row[c] > threshold;
        let candidates = col_range.clone().step_by(BLOCK).flat_map(|start| {
            let end = (start + BLOCK).min(col_range.end);
            let any = row[start..end]
                .iter()
                .fold(false, |any, &v| any | (v > threshold));
            (start..if any { end } else { start }).filter(|&c| above(c))
        });
        for c in candidates {
            let v = row[c];
            let cl = if c == 0 { cols - 1 } else { c - 1 };
            let cr = if c + 1 == cols { 0 } else { c + 1 };
            let cs = [cl, c, cr];
            let rs = [r - 1, r, r + 1];
            // Strict maximum over the 26 neighbours: the row neighbours first
            // (most candidates fail there), then the rest of the own layer,
            // then the layers below and above.
            let max3x3 = |layer: &[f32]| {
                rs.iter()
                    .flat_map(|&rr| cs.iter().map(move |&cc| layer[rr * cols + cc]))
                    .fold(f32::NEG_INFINITY, f32::max)
            };
            if mid[r * cols + cl] >= v || mid[r * cols + cr] >= v {
                continue;
            }
            let others = [cl, c, cr]
                .iter()
                .flat_map(|&cc| [mid[(r - 1) * cols + cc], mid[(r + 1) * cols + cc]])
                .fold(f32::NEG_INFINITY, f32::max);
            if others >= v || max3x3(&triple[0].responses) >= v || max3x3(&triple[2].responses) >= v
            {
                continue;
            }
            // n[layer][row][col]
            let mut n = [[[0.0f32; 3]; 3]; 3];
            for (plane, layer) in n.iter_mut().zip(triple) {
                for (row, &rr) in plane.iter_mut().zip(&rs) {
                    for (value, &cc) in row.iter_mut().zip(&cs) {
                        *value = layer.responses[rr * cols + cc];
                    }
                }
            }
            let Some(offset) = quadratic_offset(&n) else {
                continue;
            };
            let grad = gradient(&n);
            let response =
                v + 0.5 * (grad[0] * offset[0] + grad[1] * offset[1] + grad[2] * offset[2]) as f32;
            let filter = triple[1].filter as f32 + offset[2] as f32 * filter_step;
            let x_base = (c * step) as i64;
            let y_base = (r * step) as i64;
            let (dxx, dyy, _) = hessian_at(ii, x_base, y_base, triple[1].filter);
            found.push(Candidate {
                x_base,
                y_base,
                dx_px: offset[0] as f32 * step as f32,
                dy_px: offset[1] as f32 * step as f32,
                scale: 1.2 * filter / 9.0,
                response,
                laplacian_positive: dxx + dyy >= 0.0,
            });
        }
    }
}

/// Central-difference gradient `(∂x, ∂y, ∂s)` at the centre of `n`, in grid units.
fn gradient(n: &[[[f32; 3]; 3]; 3]) -> [f64; 3] {
    [
        0.5 * f64::from(n[1][1][2] - n[1][1][0]),
        0.5 * f64::from(n[1][2][1] - n[1][0][1]),
        0.5 * f64::from(n[2][1][1] - n[0][1][1]),
    ]
}

/// The offset `−H⁻¹ ∇` of the quadratic fit's extremum in grid units
/// `(x, y, scale)`; `None` when the fit is degenerate or the extremum lies
/// half a cell or more away (an unstable extremum, rejected as OpenSURF does).
fn quadratic_offset(n: &[[[f32; 3]; 3]; 3]) -> Option<[f64; 3]> {
    let v = |k: usize, i: usize, j: usize| f64::from(n[k][i][j]);
    let c = v(1, 1, 1);
    let dxx = v(1, 1, 2) + v(1, 1, 0) - 2.0 * c;
    let dyy = v(1, 2, 1) + v(1, 0, 1) - 2.0 * c;
    let dss = v(2, 1, 1) + v(0, 1, 1) - 2.0 * c;
    let dxy = 0.25 * (v(1, 2, 2) - v(1, 2, 0) - v(1, 0, 2) + v(1, 0, 0));
    let dxs = 0.25 * (v(2, 1, 2) - v(2, 1, 0) - v(0, 1, 2) + v(0, 1, 0));
    let dys = 0.25 * (v(2, 2, 1) - v(2, 0, 1) - v(0, 2, 1) + v(0, 0, 1));
    let hm = [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]];
    let g = gradient(n);
    let det = det3(&hm);
    if !det.is_finite() || det == 0.0 {
        return None;
    }
    // Cramer's rule for H · offset = −g.
    let mut offset = [0.0; 3];
    for (k, o) in offset.iter_mut().enumerate() {
        let mut m = hm;
        for (row, gi) in m.iter_mut().zip(g) {
            row[k] = -gi;
        }
        *o = det3(&m) / det;
    }
    offset.iter().all(|o| o.abs() < 0.5).then_some(offset)
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::GrayImage;

    #[test]
    fn row_by_row_responses_equal_the_direct_formula() {
        let image = GrayImage::from_fn(61, 47, |x, y| {
            image::Luma([((x * x * 7 + y * 13 + x * y * 3) % 251) as u8])
        });
        for (wrap, pad) in [(false, 0), (true, 30)] {
            let ii = Integral::new(&image, pad);
            for (filter, step) in [(9, 1), (15, 2), (27, 2)] {
                let (rows, cols) = (47usize.div_ceil(step), 61usize.div_ceil(step));
                let map = responses(&ii, filter, step, rows, cols, wrap);
                assert_eq!(
                    map,
                    responses_portable(&ii, filter, step, rows, cols, wrap),
                    "the dispatched copy differs from the portable one"
                );
                let b = (filter - 1) / 2;
                for r in 0..rows {
                    for c in 0..cols {
                        let (x, y) = (c * step, r * step);
                        let inside = y >= b && y + b < 47 && (wrap || (x >= b && x + b < 61));
                        let expected = if inside {
                            let (dxx, dyy, dxy) = hessian_at(&ii, x as i64, y as i64, filter);
                            dxx * dyy - 0.81 * dxy * dxy
                        } else {
                            0.0
                        };
                        let got = map[r * cols + c];
                        assert!(
                            (got - expected).abs() <= 1e-6 * (1.0 + expected.abs()),
                            "{filter} {r} {c}: {got} vs {expected}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn box_filters_give_the_hand_computed_sums_on_a_quadratic() {
        // I = 10 + u² + v² + u·v around (8, 8): integers, so no rounding.
        let image = GrayImage::from_fn(17, 17, |x, y| {
            let (u, v) = (x as i32 - 8, y as i32 - 8);
            image::Luma([(10 + u * u + v * v + u * v) as u8])
        });
        let ii = Integral::new(&image, 0);
        let (dxx, dyy, dxy) = hessian_at(&ii, 8, 8, 9);
        // Dxx lobe weights +1, −2, +1 over columns −4..−2, −1..1, 2..4 and rows
        // −2..2: Σ w·u² = 5·(2·(4+9+16) − 2·(1+0+1)) = 270, and the v², u·v and
        // constant terms cancel. Dyy likewise. Dxy lobes 3×3: + at (u>0, v<0)
        // and (u<0, v>0), − at the others: Σ w·u·v = −4·36 = −144 (so Dxy is
        // −∂²I/∂x∂y in this layout; only its square enters the determinant).
        let area = 255.0 * 81.0;
        for (got, want) in [
            (dxx, 270.0 / area),
            (dyy, 270.0 / area),
            (dxy, -144.0 / area),
        ] {
            assert!((got - want).abs() < 1e-7, "{got} vs {want}");
        }
    }

    #[test]
    fn quadratic_offset_recovers_a_known_peak() {
        // f = −(x−0.2)² − 2(y+0.1)² − 0.5(s−0.3)² sampled at −1, 0, 1.
        let mut n = [[[0.0f32; 3]; 3]; 3];
        for (k, plane) in n.iter_mut().enumerate() {
            for (i, row) in plane.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    let (x, y, s) = (j as f64 - 1.0, i as f64 - 1.0, k as f64 - 1.0);
                    *v = (10.0
                        - (x - 0.2).powi(2)
                        - 2.0 * (y + 0.1).powi(2)
                        - 0.5 * (s - 0.3).powi(2)) as f32;
                }
            }
        }
        let o = quadratic_offset(&n).expect("a proper maximum");
        for (got, want) in o.iter().zip([0.2, -0.1, 0.3]) {
            assert!((got - want).abs() < 1e-5, "{o:?}");
        }
        // Shift the peak beyond half a cell: rejected.
        for plane in n.iter_mut() {
            for row in plane.iter_mut() {
                row[2] += 3.0;
            }
        }
        assert!(quadratic_offset(&n).is_none());
    }
}
