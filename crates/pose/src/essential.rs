//! The planar essential matrix (docs/design.md §2): pose ↔ E, the Sampson distance and
//! the cheirality rule.

use dataset::{BearingPair, RelativePose, wrap_angle};
use std::f64::consts::PI;

/// Relative size below which one half of `e` counts as zero, so that the
/// vector is not on (or near) the planar-E manifold.
const HALF_NORM_MIN: f64 = 1e-9;

/// One correspondence prepared for the inner loops: the two unit vectors,
/// laid out flat so that a residual costs a few multiply-adds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Prepared {
    /// `u_i = (x, y, z)` in image i's frame.
    pub(crate) ui: [f64; 3],
    /// `u_j = (x, y, z)` in image j's frame.
    pub(crate) uj: [f64; 3],
}

impl Prepared {
    pub(crate) fn new(pair: &BearingPair) -> Self {
        Self {
            ui: pair.in_i.vector(),
            uj: pair.in_j.vector(),
        }
    }

    /// The row of the linear system `a · e = 0` (docs/design.md §4.2):
    /// `[u_ix u_jz, u_iy u_jz, u_iz u_jx, u_iz u_jy]`.
    #[inline]
    pub(crate) fn row(&self) -> [f64; 4] {
        let [ix, iy, iz] = self.ui;
        let [jx, jy, jz] = self.uj;
        [ix * jz, iy * jz, iz * jx, iz * jy]
    }
}

/// Prepares all correspondences once per pair.
pub(crate) fn prepare(pairs: &[BearingPair]) -> Vec<Prepared> {
    pairs.iter().map(Prepared::new).collect()
}

/// A planar essential matrix
/// `E = [[0, 0, e13], [0, 0, e23], [e31, e32, 0]]` with `u_iᵀ E u_j = 0`
/// (docs/design.md §2), kept on the planar-E manifold: `(e13, e23)` and `(e31, e32)`
/// are unit vectors, so `E = [t]× Rz(θ)` for a unit `t`.
///
/// The overall sign carries the direction of the translation; it is fixed
/// by [`PlanarEssential::with_cheirality`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarEssential {
    e: [f64; 4],
}

impl PlanarEssential {
    /// The essential matrix of a pose:
    /// `e = (sin φ, −cos φ, sin(θ − φ), cos(θ − φ))` (docs/design.md §2).
    pub fn from_pose(pose: &RelativePose) -> Self {
        let (sin_phi, cos_phi) = pose.phi_rad.sin_cos();
        let (sin_d, cos_d) = (pose.theta_rad - pose.phi_rad).sin_cos();
        Self {
            e: [sin_phi, -cos_phi, sin_d, cos_d],
        }
    }

    /// Projects any 4-vector `(e13, e23, e31, e32)` onto the planar-E
    /// manifold by normalising `(e13, e23)` and `(e31, e32)` to unit length
    /// (docs/design.md §4.2). `None` when a half is (relatively) zero or an entry is not
    /// finite: such a vector is no planar essential matrix (degenerate).
    pub fn project(e: [f64; 4]) -> Option<Self> {
        let [a, b, c, d] = e;
        // Squared norms and plain square roots: hypot's overflow guard would
        // cost more than the rest of a minimal solve, and entries here are
        // products of unit-vector components.
        let t_sq = a * a + b * b;
        let r_sq = c * c + d * d;
        let total_sq = t_sq + r_sq;
        let min_sq = HALF_NORM_MIN * HALF_NORM_MIN * total_sq;
        if !total_sq.is_finite() || t_sq <= min_sq || r_sq <= min_sq {
            return None;
        }
        let (t_inv, r_inv) = (1.0 / t_sq.sqrt(), 1.0 / r_sq.sqrt());
        Some(Self {
            e: [a * t_inv, b * t_inv, c * r_inv, d * r_inv],
        })
    }

    /// The entries `(e13, e23, e31, e32)`.
    pub fn entries(&self) -> [f64; 4] {
        self.e
    }

    /// The same matrix with the opposite sign (translation reversed).
    pub fn negated(&self) -> Self {
        let [a, b, c, d] = self.e;
        Self {
            e: [-a, -b, -c, -d],
        }
    }

    /// The pose read off the entries (docs/design.md §2):
    /// `φ = atan2(e13, −e23)`, `θ = wrap(atan2(e31, e32) + φ)`.
    /// `θ` does not depend on the sign of `e`; `φ` does (by π), see
    /// [`PlanarEssential::with_cheirality`].
    pub fn pose(&self) -> RelativePose {
        let [e13, e23, e31, e32] = self.e;
        let phi = e13.atan2(-e23);
        RelativePose::new(e31.atan2(e32) + phi, phi)
    }

    /// The algebraic residual `r = u_iᵀ E u_j`.
    pub fn residual(&self, pair: &BearingPair) -> f64 {
        self.parts(&Prepared::new(pair)).0
    }

    /// The Sampson distance for bearings, radians (docs/design.md §2):
    /// `r = u_iᵀ E u_j`, `g_i = (I − u_i u_iᵀ) E u_j`,
    /// `g_j = (I − u_j u_jᵀ) Eᵀ u_i`, `d = |r| / sqrt(|g_i|² + |g_j|²)`.
    ///
    /// It is the first-order angular distance of the correspondence to the
    /// nearest pair of bearings that fits E, and stays finite at the horizon
    /// (`u_z = 0`). A correspondence with zero gradient (both bearings along
    /// the baseline) says nothing about the pose; its distance is `+∞`, so it
    /// is never an inlier.
    pub fn sampson_distance_rad(&self, pair: &BearingPair) -> f64 {
        let (r, den) = self.parts(&Prepared::new(pair));
        if den > 0.0 {
            r.abs() / den.sqrt()
        } else {
            f64::INFINITY
        }
    }

    /// `(r, |g_i|² + |g_j|²)` for one correspondence.
    ///
    /// With unit halves, `|E u_j|² = u_jz² + p²` and `|Eᵀ u_i|² = u_iz² + q²`
    /// where `p = e31 u_jx + e32 u_jy`, `q = e13 u_ix + e23 u_iy`, and
    /// `r = u_iz p + u_jz q`; projecting out the unit bearings subtracts `r²`
    /// from each.
    #[inline]
    pub(crate) fn parts(&self, c: &Prepared) -> (f64, f64) {
        let [e13, e23, e31, e32] = self.e;
        let [ix, iy, iz] = c.ui;
        let [jx, jy, jz] = c.uj;
        let p = e31 * jx + e32 * jy;
        let q = e13 * ix + e23 * iy;
        let r = iz * p + jz * q;
        let den = jz * jz + p * p + iz * iz + q * q - 2.0 * r * r;
        (r, den)
    }

    /// Whether `d < c`, written as `r² < c² (|g_i|² + |g_j|²)` (no division,
    /// no square root).
    #[inline]
    pub(crate) fn is_inlier(&self, c: &Prepared, threshold_sq: f64) -> bool {
        let (r, den) = self.parts(c);
        r * r < threshold_sq * den
    }

    /// Resolves the π ambiguity of φ by cheirality (docs/design.md §2): each inlier
    /// (`d < threshold_rad`) votes +1 if its landmark, triangulated in the
    /// floor plane, lies in front of both cameras (positive horizontal
    /// depths), −1 if it lies behind both; mixed signs do not vote. Returns
    /// this matrix or its negation, whichever has the majority; a tie keeps
    /// the sign as it is.
    pub fn with_cheirality(&self, pairs: &[BearingPair], threshold_rad: f64) -> Self {
        let threshold_sq = threshold_rad * threshold_rad;
        let prepared: Vec<Prepared> = prepare(pairs);
        self.with_cheirality_prepared(&prepared, threshold_sq)
    }

    pub(crate) fn with_cheirality_prepared(&self, pairs: &[Prepared], threshold_sq: f64) -> Self {
        let pose = self.pose();
        let (sin_t, cos_t) = pose.theta_rad.sin_cos();
        let (sin_f, cos_f) = pose.phi_rad.sin_cos();
        let mut votes: i64 = 0;
        for c in pairs.iter().filter(|c| self.is_inlier(c, threshold_sq)) {
            // Horizontal parts: p of u_i, q of Rz(θ) u_j, t = (cos φ, sin φ).
            // λ_i p − λ_j q = t gives λ_i = (t × q) / (p × q) and
            // λ_j = (t × p) / (p × q).
            let (px, py) = (c.ui[0], c.ui[1]);
            let qx = cos_t * c.uj[0] - sin_t * c.uj[1];
            let qy = sin_t * c.uj[0] + cos_t * c.uj[1];
            let pq = px * qy - py * qx;
            let tq = cos_f * qy - sin_f * qx;
            let tp = cos_f * py - sin_f * px;
            let (li, lj) = (tq * pq, tp * pq);
            if li > 0.0 && lj > 0.0 {
                votes += 1;
            } else if li < 0.0 && lj < 0.0 {
                votes -= 1;
            }
        }
        if votes < 0 { self.negated() } else { *self }
    }
}

/// The rotation error `|wrap(θ̂ − θ)|`, radians.
pub fn rotation_error_rad(estimate: &RelativePose, truth: &RelativePose) -> f64 {
    wrap_angle(estimate.theta_rad - truth.theta_rad).abs()
}

/// The translation-direction error `|wrap(φ̂ − φ)|`, radians (at most π).
pub fn direction_error_rad(estimate: &RelativePose, truth: &RelativePose) -> f64 {
    wrap_angle(estimate.phi_rad - truth.phi_rad).abs().min(PI)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dataset::Bearing;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn from_pose_matches_spec_matrix_by_hand() {
        // θ = π/2, φ = 0: E = [t]× Rz(π/2) with t = x:
        // [t]× = [[0,0,0],[0,0,-1],[0,1,0]], Rz(π/2) = [[0,-1,0],[1,0,0],[0,0,1]],
        // product [[0,0,0],[0,0,-1],[1,0,0]] → (e13, e23, e31, e32) = (0, -1, 1, 0).
        let e = PlanarEssential::from_pose(&RelativePose::new(FRAC_PI_2, 0.0)).entries();
        let expected = [0.0, -1.0, 1.0, 0.0];
        for (got, want) in e.iter().zip(expected) {
            assert!((got - want).abs() < 1e-15, "{e:?}");
        }
    }

    #[test]
    fn pose_round_trips_and_sign_flips_phi_only() {
        for &(theta, phi) in &[(0.3, -2.0), (-3.0, 1.0), (2.9, 2.9), (0.0, -PI)] {
            let pose = RelativePose::new(theta, phi);
            let e = PlanarEssential::from_pose(&pose);
            let back = e.pose();
            assert!(rotation_error_rad(&back, &pose) < 1e-12);
            assert!(direction_error_rad(&back, &pose) < 1e-12);
            let flipped = e.negated().pose();
            assert!(rotation_error_rad(&flipped, &pose) < 1e-12);
            assert!((direction_error_rad(&flipped, &pose) - PI).abs() < 1e-12);
        }
    }

    #[test]
    fn projection_normalises_halves_and_rejects_degenerate() {
        let e = PlanarEssential::project([3.0, 4.0, 0.0, -2.0]).expect("both halves non-zero");
        for (got, want) in e.entries().iter().zip([0.6, 0.8, 0.0, -1.0]) {
            assert!((got - want).abs() < 1e-15, "{got} vs {want}");
        }
        assert!(PlanarEssential::project([1.0, 1.0, 0.0, 0.0]).is_none());
        assert!(PlanarEssential::project([0.0, 0.0, 1.0, 0.0]).is_none());
        assert!(PlanarEssential::project([0.0; 4]).is_none());
        assert!(PlanarEssential::project([f64::NAN, 1.0, 1.0, 1.0]).is_none());
    }

    #[test]
    fn landmark_fits_its_pose_and_cheirality_picks_the_true_direction() {
        // i at the origin facing +x; j at (1, 0) facing +y (θ = π/2, φ = 0).
        // Landmark at (0.5, 1, 0.7) relative to the cameras' height.
        let pose = RelativePose::new(FRAC_PI_2, 0.0);
        let ui = Bearing::from_vector([0.5, 1.0, 0.7]).expect("non-zero");
        // In j's frame: world offset (-0.5, 1, 0.7) rotated by -π/2 → (1, 0.5, 0.7).
        let uj = Bearing::from_vector([1.0, 0.5, 0.7]).expect("non-zero");
        let pair = BearingPair { in_i: ui, in_j: uj };
        let e = PlanarEssential::from_pose(&pose);
        assert!(e.residual(&pair).abs() < 1e-15);
        assert!(e.sampson_distance_rad(&pair) < 1e-15);
        let wrong = e.negated();
        let fixed = wrong.with_cheirality(&[pair], 0.01);
        assert_eq!(fixed, e);
        assert!(direction_error_rad(&fixed.pose(), &pose) < 1e-12);
    }

    #[test]
    fn sampson_is_finite_at_the_horizon() {
        let e = PlanarEssential::from_pose(&RelativePose::new(0.4, 1.1));
        // Both bearings on the horizon: r = 0 exactly, gradient non-zero.
        let pair = BearingPair {
            in_i: Bearing::from_angles(0.3, 0.0),
            in_j: Bearing::from_angles(-1.2, 0.0),
        };
        let d = e.sampson_distance_rad(&pair);
        assert!(d.is_finite());
        assert_eq!(d, 0.0);
        // One bearing slightly above: finite and positive.
        let pair = BearingPair {
            in_i: Bearing::from_angles(0.3, 0.01),
            in_j: Bearing::from_angles(-1.2, 0.0),
        };
        let d = e.sampson_distance_rad(&pair);
        assert!(d.is_finite() && d > 0.0, "{d}");
    }
}
