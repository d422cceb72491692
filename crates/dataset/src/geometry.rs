//! Frames, world poses, relative planar poses and bearings (docs/design.md §1).
//!
//! Robot/camera frame: x forward, y left, z up. The camera axis is vertical
//! and the robot moves on a plane, so a relative pose has two observable
//! angles: the yaw `theta` of image j's frame in image i's frame and the
//! direction `phi` of the translation in image i's frame.

use std::f64::consts::{PI, TAU};

/// Wraps an angle to `[-π, π)`.
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    // rem_euclid can return TAU itself for tiny negative inputs through rounding.
    if wrapped >= PI {
        wrapped - TAU
    } else {
        wrapped
    }
}

/// A robot pose on the floor plane, in the world frame of one home.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldPose {
    /// Position along the world x axis, metres.
    pub x_m: f64,
    /// Position along the world y axis, metres.
    pub y_m: f64,
    /// Heading (yaw) of the robot's x axis, radians, counter-clockwise from world x.
    pub psi_rad: f64,
}

impl WorldPose {
    /// Planar distance between two poses' positions, metres.
    pub fn distance_m(&self, other: &WorldPose) -> f64 {
        (other.x_m - self.x_m).hypot(other.y_m - self.y_m)
    }
}

/// The relative planar pose of image j with respect to image i (docs/design.md §1).
///
/// `R = Rz(theta)` and `t = rho (cos phi, sin phi, 0)` in i's frame; the scale
/// `rho` is not observable from bearings. Both angles are in `[-π, π)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelativePose {
    /// Yaw of j's frame in i's frame, radians.
    pub theta_rad: f64,
    /// Direction of the translation from i to j, in i's frame, radians.
    pub phi_rad: f64,
}

impl RelativePose {
    /// A relative pose with both angles wrapped to `[-π, π)`.
    pub fn new(theta_rad: f64, phi_rad: f64) -> Self {
        Self {
            theta_rad: wrap_angle(theta_rad),
            phi_rad: wrap_angle(phi_rad),
        }
    }

    /// Ground truth from world poses:
    /// `theta = wrap(psi_j − psi_i)`, `phi = wrap(atan2(y_j − y_i, x_j − x_i) − psi_i)`.
    pub fn from_world(pose_i: &WorldPose, pose_j: &WorldPose) -> Self {
        let theta = pose_j.psi_rad - pose_i.psi_rad;
        let phi = (pose_j.y_m - pose_i.y_m).atan2(pose_j.x_m - pose_i.x_m) - pose_i.psi_rad;
        Self::new(theta, phi)
    }
}

/// A viewing direction in the camera frame: a unit vector together with its
/// azimuth `a = atan2(u_y, u_x)` (counter-clockwise seen from above) and
/// elevation `e = asin(u_z)`.
///
/// Both representations are kept because the RANSAC measure works on the
/// vector and the LUT measure on the angles; converting in inner loops would
/// cost trigonometry per correspondence and pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bearing {
    vector: [f64; 3],
    azimuth_rad: f64,
    elevation_rad: f64,
}

impl Bearing {
    /// The bearing with the given azimuth (any value, wrapped to `[-π, π)`) and
    /// elevation (in `[-π/2, π/2]`), radians.
    pub fn from_angles(azimuth_rad: f64, elevation_rad: f64) -> Self {
        let (sin_a, cos_a) = azimuth_rad.sin_cos();
        let (sin_e, cos_e) = elevation_rad.sin_cos();
        Self {
            vector: [cos_e * cos_a, cos_e * sin_a, sin_e],
            azimuth_rad: wrap_angle(azimuth_rad),
            elevation_rad,
        }
    }

    /// The bearing along a non-zero finite vector; `None` for a zero or
    /// non-finite vector.
    pub fn from_vector(vector: [f64; 3]) -> Option<Self> {
        let norm = (vector[0] * vector[0] + vector[1] * vector[1] + vector[2] * vector[2]).sqrt();
        if !norm.is_finite() || norm == 0.0 {
            return None;
        }
        let unit = [vector[0] / norm, vector[1] / norm, vector[2] / norm];
        Some(Self {
            vector: unit,
            azimuth_rad: wrap_angle(unit[1].atan2(unit[0])),
            elevation_rad: unit[2].clamp(-1.0, 1.0).asin(),
        })
    }

    /// The unit vector `(x, y, z)` in the camera frame.
    pub fn vector(&self) -> [f64; 3] {
        self.vector
    }

    /// Azimuth in `[-π, π)`, radians.
    pub fn azimuth_rad(&self) -> f64 {
        self.azimuth_rad
    }

    /// Elevation in `[-π/2, π/2]`, radians.
    pub fn elevation_rad(&self) -> f64 {
        self.elevation_rad
    }
}

/// One correspondence seen as two bearings: the same landmark (or a
/// mismatch) seen in image i and in image j.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BearingPair {
    /// Bearing in image i's camera frame.
    pub in_i: Bearing,
    /// Bearing in image j's camera frame.
    pub in_j: Bearing,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert_eq!(wrap_angle(PI), -PI);
        assert_eq!(wrap_angle(-PI), -PI);
        assert!((wrap_angle(3.0 * PI + 0.25) - (-PI + 0.25)).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        for k in -1000..1000 {
            let w = wrap_angle(k as f64 * 0.0137);
            assert!((-PI..PI).contains(&w), "{w}");
        }
    }

    #[test]
    fn relative_pose_from_world_by_hand() {
        // i at the origin facing +y; j one metre along +y, facing -x.
        let i = WorldPose {
            x_m: 0.0,
            y_m: 0.0,
            psi_rad: PI / 2.0,
        };
        let j = WorldPose {
            x_m: 0.0,
            y_m: 1.0,
            psi_rad: PI,
        };
        let rel = RelativePose::from_world(&i, &j);
        // j is straight ahead of i, turned left by 90 degrees.
        assert!((rel.theta_rad - PI / 2.0).abs() < 1e-12);
        assert!(rel.phi_rad.abs() < 1e-12);
    }

    #[test]
    fn bearing_angles_round_trip() {
        let b = Bearing::from_angles(2.5, -0.3);
        let v = b.vector();
        let again = Bearing::from_vector([2.0 * v[0], 2.0 * v[1], 2.0 * v[2]]).expect("non-zero");
        assert!((again.azimuth_rad() - 2.5).abs() < 1e-12);
        assert!((again.elevation_rad() + 0.3).abs() < 1e-12);
        assert!(Bearing::from_vector([0.0; 3]).is_none());
        assert!(Bearing::from_vector([f64::NAN, 0.0, 1.0]).is_none());
    }
}
