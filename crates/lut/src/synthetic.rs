//! A small synthetic planar scene for the tests: two camera poses on the
//! floor, landmarks at random positions and heights around them, bearings
//! with isotropic angular noise, plus uniform outliers (random bearings in
//! both images). Seeded; independent of the crate's binning and vote.

use std::f64::consts::PI;

use dataset::{Bearing, BearingPair, RelativePose, WorldPose};
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;

/// How pairs are drawn.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SceneModel {
    /// Correspondences per pair.
    pub(crate) correspondences: usize,
    /// Fraction of them that are uniform outliers.
    pub(crate) outlier_fraction: f64,
    /// Standard deviation of the angular noise on inlier bearings, radians.
    pub(crate) noise_rad: f64,
    /// Baseline range, metres.
    pub(crate) baseline_m: (f64, f64),
}

impl Default for SceneModel {
    fn default() -> Self {
        Self {
            // 60 inliers: φ is weakly observable over short baselines, and
            // with 30 inliers (50 correspondences, 0.3–2 m) the Φ bin of
            // LUT128 is right for only half the pairs (see the report).
            correspondences: 100,
            outlier_fraction: 0.4,
            noise_rad: 0.005,
            baseline_m: (0.5, 3.0),
        }
    }
}

/// One synthetic pair.
#[derive(Clone, Debug)]
pub(crate) struct ScenePair {
    pub(crate) pose_i: WorldPose,
    pub(crate) pose_j: WorldPose,
    pub(crate) truth: RelativePose,
    pub(crate) bearings: Vec<BearingPair>,
}

/// Elevation range of the simulated camera, radians (±40°).
const ELEVATION_LIMIT_RAD: f64 = 0.7;

/// The direction of `target − camera` in the camera's frame.
fn direction(camera: &WorldPose, target: [f64; 3]) -> [f64; 3] {
    let (dx, dy) = (target[0] - camera.x_m, target[1] - camera.y_m);
    let (s, c) = camera.psi_rad.sin_cos();
    [c * dx + s * dy, -s * dx + c * dy, target[2]]
}

fn noisy(rng: &mut Pcg64, v: [f64; 3], noise: &Normal<f64>) -> Bearing {
    let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let w = [
        v[0] + norm * noise.sample(rng),
        v[1] + norm * noise.sample(rng),
        v[2] + norm * noise.sample(rng),
    ];
    Bearing::from_vector(w).expect("a landmark away from the camera")
}

fn random_bearing(rng: &mut Pcg64) -> Bearing {
    let a: f64 = rng.random_range(-PI..PI);
    let e: f64 = rng.random_range(-ELEVATION_LIMIT_RAD..ELEVATION_LIMIT_RAD);
    Bearing::from_vector([e.cos() * a.cos(), e.cos() * a.sin(), e.sin()]).expect("unit vector")
}

impl SceneModel {
    /// Draws one pair. Heights are relative to the (common) camera height.
    pub(crate) fn pair(&self, rng: &mut Pcg64) -> ScenePair {
        let pose_i = WorldPose {
            x_m: rng.random_range(-5.0..5.0),
            y_m: rng.random_range(-5.0..5.0),
            psi_rad: rng.random_range(-PI..PI),
        };
        let baseline: f64 = rng.random_range(self.baseline_m.0..self.baseline_m.1);
        let heading: f64 = rng.random_range(-PI..PI);
        let pose_j = WorldPose {
            x_m: pose_i.x_m + baseline * heading.cos(),
            y_m: pose_i.y_m + baseline * heading.sin(),
            psi_rad: rng.random_range(-PI..PI),
        };
        let centre = [
            (pose_i.x_m + pose_j.x_m) / 2.0,
            (pose_i.y_m + pose_j.y_m) / 2.0,
        ];
        let noise = Normal::new(0.0, self.noise_rad).expect("valid sigma");
        let mut bearings = Vec::with_capacity(self.correspondences);
        while bearings.len() < self.correspondences {
            if rng.random_bool(self.outlier_fraction) {
                bearings.push(BearingPair {
                    in_i: random_bearing(rng),
                    in_j: random_bearing(rng),
                });
                continue;
            }
            let r: f64 = rng.random_range(1.0..6.0);
            let beta: f64 = rng.random_range(-PI..PI);
            let landmark = [
                centre[0] + r * beta.cos(),
                centre[1] + r * beta.sin(),
                rng.random_range(-1.0..1.5),
            ];
            let (vi, vj) = (direction(&pose_i, landmark), direction(&pose_j, landmark));
            let visible = |v: [f64; 3]| {
                let horizontal = v[0].hypot(v[1]);
                horizontal > 0.5 && v[2].atan2(horizontal).abs() < ELEVATION_LIMIT_RAD
            };
            if !(visible(vi) && visible(vj)) {
                continue;
            }
            bearings.push(BearingPair {
                in_i: noisy(rng, vi, &noise),
                in_j: noisy(rng, vj, &noise),
            });
        }
        ScenePair {
            pose_i,
            pose_j,
            truth: RelativePose::from_world(&pose_i, &pose_j),
            bearings,
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    /// The generator itself obeys docs/design.md §2: noise-free inliers satisfy
    /// `tan e_j · sin(a_i − φ) = tan e_i · sin(a_j + θ − φ)`.
    #[test]
    fn noise_free_inliers_satisfy_the_planar_constraint() {
        let model = SceneModel {
            noise_rad: 1e-12,
            outlier_fraction: 0.0,
            ..SceneModel::default()
        };
        let mut rng = Pcg64::seed_from_u64(11);
        for _ in 0..20 {
            let pair = model.pair(&mut rng);
            let (theta, phi) = (pair.truth.theta_rad, pair.truth.phi_rad);
            for b in &pair.bearings {
                let (ai, ei) = (b.in_i.azimuth_rad(), b.in_i.elevation_rad());
                let (aj, ej) = (b.in_j.azimuth_rad(), b.in_j.elevation_rad());
                let residual = ej.tan() * (ai - phi).sin() - ei.tan() * (aj + theta - phi).sin();
                assert!(residual.abs() < 1e-9, "{residual}");
            }
        }
    }
}
