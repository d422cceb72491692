//! The planar three-point algorithm (docs/design.md §4.2): each correspondence gives
//! one row `a = [u_ix u_jz, u_iy u_jz, u_iz u_jx, u_iz u_jy]` of `a · e = 0`;
//! `e` is the null vector of three rows, or the smallest right singular
//! vector of more (weighted) rows, projected onto the planar-E manifold.

use crate::essential::{PlanarEssential, Prepared, prepare};
use dataset::BearingPair;
use nalgebra::{Matrix4, SymmetricEigen};

/// Normalised volume of three sample rows below which the sample is
/// degenerate (rows nearly linearly dependent: the null space is not a line).
const MIN_SAMPLE_VOLUME: f64 = 1e-10;

/// Ratio of the second-smallest to the largest eigenvalue of the normal
/// matrix below which the weighted least-squares problem has no unique
/// solution.
const MIN_EIGEN_GAP: f64 = 1e-14;

/// The minimal solver: the null vector of the three rows, projected onto the
/// planar-E manifold. `None` for a degenerate sample (rows of zero length,
/// e.g. both bearings on the horizon, or linearly dependent rows).
pub fn solve_minimal(sample: &[BearingPair; 3]) -> Option<PlanarEssential> {
    let prepared = sample.each_ref().map(Prepared::new);
    solve_minimal_prepared(&prepared)
}

/// The null vector of a 3×4 matrix is its generalised cross product: entry k
/// is `(−1)^k` times the 3×3 minor without column k. Its length is the
/// volume spanned by the rows, which measures how well-posed the sample is.
#[inline]
pub(crate) fn solve_minimal_prepared(sample: &[Prepared; 3]) -> Option<PlanarEssential> {
    let [a, b, c] = sample.each_ref().map(Prepared::row);
    // Squared norms throughout: no square roots in the degeneracy test.
    let norms_sq = [a, b, c].map(|r| r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]);
    let scale_sq = norms_sq[0] * norms_sq[1] * norms_sq[2];
    if scale_sq == 0.0 {
        return None;
    }
    // 2×2 minors of rows b, c.
    let m01 = b[0] * c[1] - b[1] * c[0];
    let m02 = b[0] * c[2] - b[2] * c[0];
    let m03 = b[0] * c[3] - b[3] * c[0];
    let m12 = b[1] * c[2] - b[2] * c[1];
    let m13 = b[1] * c[3] - b[3] * c[1];
    let m23 = b[2] * c[3] - b[3] * c[2];
    let e = [
        a[1] * m23 - a[2] * m13 + a[3] * m12,
        -(a[0] * m23 - a[2] * m03 + a[3] * m02),
        a[0] * m13 - a[1] * m03 + a[3] * m01,
        -(a[0] * m12 - a[1] * m02 + a[2] * m01),
    ];
    let volume_sq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
    if volume_sq.is_nan() || volume_sq <= MIN_SAMPLE_VOLUME * MIN_SAMPLE_VOLUME * scale_sq {
        return None;
    }
    PlanarEssential::project(e)
}

/// The least-squares solver from any number of rows: the `e` minimising
/// `Σ w_k (a_k · e)²` with `|e| = 1` (the smallest right singular vector of
/// the weighted n×4 system, computed as the eigenvector of the 4×4 normal
/// matrix `Σ w_k a_k a_kᵀ` with the smallest eigenvalue), projected onto the
/// planar-E manifold.
///
/// `weights` (one per correspondence, non-negative) default to 1. `None`
/// when the solution is not unique (fewer than three informative rows) or
/// cannot be projected; also when `weights` has the wrong length.
pub fn solve_least_squares(
    pairs: &[BearingPair],
    weights: Option<&[f64]>,
) -> Option<PlanarEssential> {
    let prepared = prepare(pairs);
    match weights {
        None => solve_weighted_prepared(&prepared, |_, _| 1.0),
        Some(w) if w.len() == pairs.len() => solve_weighted_prepared(&prepared, |k, _| w[k]),
        Some(_) => None,
    }
}

/// Weighted least squares with the weight of correspondence k given by
/// `weight(k, &prepared[k])`.
fn solve_weighted_prepared(
    pairs: &[Prepared],
    weight: impl Fn(usize, &Prepared) -> f64,
) -> Option<PlanarEssential> {
    smallest_eigenvector(&normal_matrix(pairs, weight)).and_then(PlanarEssential::project)
}

/// One IRLS step's solve: the smallest eigenvector of the weighted normal
/// matrix `m` (upper triangle) by one step of inverse iteration started from
/// `start` (the previous estimate), then projected.
///
/// Inverse iteration shrinks the error by the ratio of the two smallest
/// eigenvalues (about `σ² / 0.1` for bearing noise σ), so one step per IRLS
/// step tracks the eigenvector while costing a 4×4 Cholesky instead of an
/// eigen-decomposition. A tiny shift (`1e-12` of the trace) keeps the
/// factorisation defined when the data fit exactly. `None` if the matrix is
/// not positive definite after the shift or the result cannot be projected.
#[inline]
pub(crate) fn inverse_iteration_step(
    mut m: [f64; 10],
    start: &PlanarEssential,
) -> Option<PlanarEssential> {
    let shift = 1e-12 * (m[0] + m[4] + m[7] + m[9]);
    for k in [0, 4, 7, 9] {
        m[k] += shift;
    }
    cholesky_solve(&m, start.entries()).and_then(PlanarEssential::project)
}

/// The upper triangle (row-major: 00, 01, 02, 03, 11, 12, 13, 22, 23, 33) of
/// the normal matrix `Σ w_k a_k a_kᵀ`; non-positive or NaN weights skip the
/// row.
#[inline]
fn normal_matrix(pairs: &[Prepared], weight: impl Fn(usize, &Prepared) -> f64) -> [f64; 10] {
    let mut m = [0.0f64; 10];
    for (k, c) in pairs.iter().enumerate() {
        let w = weight(k, c);
        if w.is_nan() || w <= 0.0 {
            continue;
        }
        let [a0, a1, a2, a3] = c.row();
        let (w0, w1, w2, w3) = (w * a0, w * a1, w * a2, w * a3);
        m[0] += w0 * a0;
        m[1] += w0 * a1;
        m[2] += w0 * a2;
        m[3] += w0 * a3;
        m[4] += w1 * a1;
        m[5] += w1 * a2;
        m[6] += w1 * a3;
        m[7] += w2 * a2;
        m[8] += w2 * a3;
        m[9] += w3 * a3;
    }
    m
}

/// Solves `M x = b` for a symmetric positive definite 4×4 `M` given as its
/// upper triangle, by Cholesky `M = L Lᵀ`. `None` if a pivot is not positive
/// or the result is not finite.
fn cholesky_solve(m: &[f64; 10], b: [f64; 4]) -> Option<[f64; 4]> {
    let pivot = |v: f64| (v > 0.0).then(|| v.sqrt());
    let l00 = pivot(m[0])?;
    let (l10, l20, l30) = (m[1] / l00, m[2] / l00, m[3] / l00);
    let l11 = pivot(m[4] - l10 * l10)?;
    let l21 = (m[5] - l20 * l10) / l11;
    let l31 = (m[6] - l30 * l10) / l11;
    let l22 = pivot(m[7] - l20 * l20 - l21 * l21)?;
    let l32 = (m[8] - l30 * l20 - l31 * l21) / l22;
    let l33 = pivot(m[9] - l30 * l30 - l31 * l31 - l32 * l32)?;
    let y0 = b[0] / l00;
    let y1 = (b[1] - l10 * y0) / l11;
    let y2 = (b[2] - l20 * y0 - l21 * y1) / l22;
    let y3 = (b[3] - l30 * y0 - l31 * y1 - l32 * y2) / l33;
    let x3 = y3 / l33;
    let x2 = (y2 - l32 * x3) / l22;
    let x1 = (y1 - l21 * x2 - l31 * x3) / l11;
    let x0 = (y0 - l10 * x1 - l20 * x2 - l30 * x3) / l00;
    let x = [x0, x1, x2, x3];
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The unit eigenvector of the smallest eigenvalue of a symmetric 4×4
/// matrix (upper triangle); `None` if the two smallest eigenvalues are both
/// (relatively) zero, i.e. the minimiser is not unique, or the matrix is not
/// finite.
fn smallest_eigenvector(m: &[f64; 10]) -> Option<[f64; 4]> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let normal = Matrix4::new(
        m[0], m[1], m[2], m[3], //
        m[1], m[4], m[5], m[6], //
        m[2], m[5], m[7], m[8], //
        m[3], m[6], m[8], m[9],
    );
    let eigen = SymmetricEigen::new(normal);
    let mut order = [0usize, 1, 2, 3];
    order.sort_by(|&x, &y| eigen.eigenvalues[x].total_cmp(&eigen.eigenvalues[y]));
    let largest = eigen.eigenvalues[order[3]];
    if largest <= 0.0 || eigen.eigenvalues[order[1]] <= MIN_EIGEN_GAP * largest {
        return None;
    }
    let v = eigen.eigenvectors.column(order[0]);
    Some([v[0], v[1], v[2], v[3]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::essential::{direction_error_rad, rotation_error_rad};
    use dataset::{Bearing, RelativePose, WorldPose};

    /// Bearings of a landmark `(x, y, z)` (z relative to the common camera
    /// height) seen from two world poses.
    fn observe(i: &WorldPose, j: &WorldPose, x: f64, y: f64, z: f64) -> BearingPair {
        let local = |p: &WorldPose| {
            let (dx, dy) = (x - p.x_m, y - p.y_m);
            let (s, c) = p.psi_rad.sin_cos();
            Bearing::from_vector([c * dx + s * dy, -s * dx + c * dy, z]).expect("non-zero")
        };
        BearingPair {
            in_i: local(i),
            in_j: local(j),
        }
    }

    #[test]
    fn minimal_solver_recovers_a_hand_built_scene() {
        let i = WorldPose {
            x_m: 0.0,
            y_m: 0.0,
            psi_rad: 0.2,
        };
        let j = WorldPose {
            x_m: 1.0,
            y_m: 0.5,
            psi_rad: -1.3,
        };
        let truth = RelativePose::from_world(&i, &j);
        let sample = [
            observe(&i, &j, 3.0, 1.0, 0.8),
            observe(&i, &j, -2.0, 2.0, -0.6),
            observe(&i, &j, 0.5, -3.0, 1.2),
        ];
        let e = solve_minimal(&sample).expect("well-posed sample");
        let e = e.with_cheirality(&sample, 1e-3);
        assert!(rotation_error_rad(&e.pose(), &truth) < 1e-12);
        assert!(direction_error_rad(&e.pose(), &truth) < 1e-12);
        let ls = solve_least_squares(&sample, None).expect("three informative rows");
        assert!(rotation_error_rad(&ls.pose(), &truth) < 1e-12);
    }

    #[test]
    fn cholesky_solves_a_hand_system() {
        // M = diag(4, 9, 1, 16) + e01 coupling 2: [[4,2,0,0],[2,9,0,0],[0,0,1,0],[0,0,0,16]].
        // M x = b with x = (1, -1, 3, 0.5): b = (2, -7, 3, 8).
        let m = [4.0, 2.0, 0.0, 0.0, 9.0, 0.0, 0.0, 1.0, 0.0, 16.0];
        let x = cholesky_solve(&m, [2.0, -7.0, 3.0, 8.0]).expect("positive definite");
        for (got, want) in x.iter().zip([1.0, -1.0, 3.0, 0.5]) {
            assert!((got - want).abs() < 1e-14, "{x:?}");
        }
        // Indefinite: no solution.
        let m = [1.0, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0];
        assert!(cholesky_solve(&m, [1.0; 4]).is_none());
    }

    #[test]
    fn degenerate_samples_give_no_model() {
        let i = WorldPose {
            x_m: 0.0,
            y_m: 0.0,
            psi_rad: 0.0,
        };
        let j = WorldPose {
            x_m: 1.0,
            y_m: 0.0,
            psi_rad: 0.5,
        };
        // All landmarks at camera height: every row is zero.
        let horizon = [
            observe(&i, &j, 3.0, 1.0, 0.0),
            observe(&i, &j, -2.0, 2.0, 0.0),
            observe(&i, &j, 0.5, -3.0, 0.0),
        ];
        assert!(solve_minimal(&horizon).is_none());
        assert!(solve_least_squares(&horizon, None).is_none());
        // The same correspondence three times: rank one.
        let p = observe(&i, &j, 3.0, 1.0, 0.8);
        assert!(solve_minimal(&[p, p, p]).is_none());
        // Two rows only: a two-dimensional null space.
        let q = observe(&i, &j, -2.0, 2.0, -0.6);
        assert!(solve_least_squares(&[p, q], None).is_none());
        // Zero weight on the third row removes it.
        let r = observe(&i, &j, 0.5, -3.0, 1.2);
        assert!(solve_least_squares(&[p, q, r], Some(&[1.0, 1.0, 0.0])).is_none());
        assert!(solve_least_squares(&[p, q, r], Some(&[1.0, 1.0])).is_none());
        assert!(solve_least_squares(&[p, q, r], Some(&[1.0, 1.0, 2.0])).is_some());
    }
}
