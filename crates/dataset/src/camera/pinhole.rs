//! The pinhole camera of perspective datasets, with OpenCV's intrinsics and
//! its two radial distortion terms.
//!
//! The optical frame is OpenCV's (x right, y down, z along the optical
//! axis). The optical axis looks along the robot's azimuth `yaw`, tilted
//! up by `pitch` (0 by default: horizontal): the robot-frame bearing of an
//! optical ray `(x, y, 1)` is `Rz(yaw) Ry(−pitch) (1, −x, −y)`, the pitch
//! turning the forward axis towards up. A pixel `(u, v)` sees the normalised distorted
//! point `((u − cx) / fx, (v − cy) / fy)`; distortion maps an undistorted
//! point `p` to `p (1 + k1 r² + k2 r⁴)` with `r = |p|`.

use crate::camera::CameraError;
use crate::geometry::Bearing;

/// A pinhole camera with radial distortion, its axis horizontal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k1: f64,
    k2: f64,
    yaw_rad: f64,
    /// Elevation of the optical axis in the robot frame, radians.
    pitch_rad: f64,
    /// The largest undistorted radius where distortion is still monotone
    /// (beyond it two radii map to one pixel, so no pixel is seen there).
    max_radius: f64,
}

impl Pinhole {
    /// A camera of `width × height` pixels with focal lengths `fx`, `fy`
    /// and principal point `(cx, cy)` in pixels, radial distortion `k1`,
    /// `k2`, looking along the robot's azimuth `yaw_rad`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        k1: f64,
        k2: f64,
        yaw_rad: f64,
    ) -> Result<Self, CameraError> {
        for (field, value) in [("width", width), ("height", height)] {
            if value == 0 {
                return Err(CameraError::ZeroSize { field, value });
            }
        }
        for (field, value) in [
            ("fx", fx),
            ("fy", fy),
            ("cx", cx),
            ("cy", cy),
            ("k1", k1),
            ("k2", k2),
            ("yaw", yaw_rad),
        ] {
            if !value.is_finite() {
                return Err(CameraError::NotFinite { field, value });
            }
        }
        for (field, value) in [("fx", fx), ("fy", fy)] {
            if value <= 0.0 {
                return Err(CameraError::NotPositive { field, value });
            }
        }
        let camera = Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            k1,
            k2,
            yaw_rad,
            pitch_rad: 0.0,
            max_radius: monotone_radius(k1, k2),
        };
        // Every pixel must see a ray: the image's farthest corner must lie
        // inside the distortion's monotone range.
        let far_x = cx.abs().max((f64::from(width) - 1.0 - cx).abs()) + 0.5;
        let far_y = cy.abs().max((f64::from(height) - 1.0 - cy).abs()) + 0.5;
        let corner = (far_x / fx).hypot(far_y / fy);
        if camera.max_radius.is_finite() && corner > camera.distorted_radius(camera.max_radius) {
            return Err(CameraError::DistortionFolds {
                corner_radius: corner,
                max_radius: camera.distorted_radius(camera.max_radius),
            });
        }
        Ok(camera)
    }

    fn distorted_radius(&self, r: f64) -> f64 {
        r * self.distortion_factor(r * r)
    }

    /// The camera with its optical axis tilted up by `pitch_rad` (negative:
    /// down), within ±π/2.
    pub fn with_pitch(mut self, pitch_rad: f64) -> Result<Self, CameraError> {
        if !pitch_rad.is_finite() || pitch_rad.abs() >= std::f64::consts::FRAC_PI_2 {
            return Err(CameraError::NotFinite {
                field: "pitch (finite, within ±90°)",
                value: pitch_rad,
            });
        }
        self.pitch_rad = pitch_rad;
        Ok(self)
    }

    /// Image size `(width, height)` in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The angle one pixel spans at the principal point, radians.
    pub fn pixel_angle_rad(&self) -> f64 {
        1.0 / self.fx.max(self.fy)
    }

    fn distortion_factor(&self, r2: f64) -> f64 {
        1.0 + self.k1 * r2 + self.k2 * r2 * r2
    }

    /// The bearing of a pixel coordinate (beyond the distortion's monotone
    /// range, which [`Pinhole::new`] keeps outside the image, the ray of its
    /// edge).
    pub fn pixel_to_bearing(&self, u: f64, v: f64) -> Bearing {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let rd = xd.hypot(yd);
        let r = self.undistort_radius(rd);
        let scale = if rd > 0.0 { r / rd } else { 1.0 };
        let (x, y) = (xd * scale, yd * scale);
        // The level camera frame: forward 1, left −x, up −y; then the pitch
        // (forward towards up), then the yaw.
        let (sin_p, cos_p) = self.pitch_rad.sin_cos();
        let (forward, up) = (cos_p + y * sin_p, sin_p - y * cos_p);
        let left = -x;
        let (sin, cos) = self.yaw_rad.sin_cos();
        Bearing::from_vector([cos * forward - sin * left, sin * forward + cos * left, up])
            .expect("a ray of the optical half-space is not zero")
    }

    /// The pixel coordinate `(u, v)` where a bearing is seen; `None` behind
    /// the camera, beyond the distortion's range or outside the image.
    pub fn bearing_to_pixel(&self, bearing: &Bearing) -> Option<(f64, f64)> {
        let [bx, by, bz] = bearing.vector();
        let (sin, cos) = self.yaw_rad.sin_cos();
        let level_forward = cos * bx + sin * by;
        let left = -sin * bx + cos * by;
        // Undo the pitch: back to the optical axis and the image's up.
        let (sin_p, cos_p) = self.pitch_rad.sin_cos();
        let forward = cos_p * level_forward + sin_p * bz;
        let up = -sin_p * level_forward + cos_p * bz;
        if forward <= 0.0 {
            return None;
        }
        let (x, y) = (-left / forward, -up / forward);
        let r2 = x * x + y * y;
        if r2.sqrt() > self.max_radius {
            return None;
        }
        let factor = self.distortion_factor(r2);
        let (u, v) = (
            self.fx * x * factor + self.cx,
            self.fy * y * factor + self.cy,
        );
        let inside = |value: f64, size: u32| value >= -0.5 && value < f64::from(size) - 0.5;
        (inside(u, self.width) && inside(v, self.height)).then_some((u, v))
    }

    /// The undistorted radius `r` with `r (1 + k1 r² + k2 r⁴) = rd`, by
    /// Newton's method on the monotone branch (clamped to its end).
    fn undistort_radius(&self, rd: f64) -> f64 {
        if self.k1 == 0.0 && self.k2 == 0.0 {
            return rd;
        }
        let mut r = rd.min(self.max_radius);
        for _ in 0..50 {
            let r2 = r * r;
            let slope = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if slope <= 0.0 {
                break;
            }
            let step = (self.distorted_radius(r) - rd) / slope;
            r = (r - step).clamp(0.0, self.max_radius);
            if step.abs() < 1e-15 {
                break;
            }
        }
        r
    }
}

/// The first radius where `d/dr [r (1 + k1 r² + k2 r⁴)] = 1 + 3 k1 r² + 5
/// k2 r⁴` reaches zero (infinity when it never does).
fn monotone_radius(k1: f64, k2: f64) -> f64 {
    // Roots in s = r² of 5 k2 s² + 3 k1 s + 1 = 0; the smallest positive one.
    let roots: Vec<f64> = if k2 == 0.0 {
        if k1 < 0.0 {
            vec![-1.0 / (3.0 * k1)]
        } else {
            vec![]
        }
    } else {
        let discriminant = 9.0 * k1 * k1 - 20.0 * k2;
        if discriminant < 0.0 {
            vec![]
        } else {
            let root = discriminant.sqrt();
            vec![
                (-3.0 * k1 - root) / (10.0 * k2),
                (-3.0 * k1 + root) / (10.0 * k2),
            ]
        }
    };
    roots
        .into_iter()
        .filter(|s| *s > 0.0)
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn principal_point_looks_along_the_yaw_and_right_is_negative_azimuth() {
        let cam = Pinhole::new(640, 480, 500.0, 500.0, 320.0, 240.0, 0.0, 0.0, 0.3).expect("valid");
        let centre = cam.pixel_to_bearing(320.0, 240.0);
        assert!((centre.azimuth_rad() - 0.3).abs() < 1e-12);
        assert!(centre.elevation_rad().abs() < 1e-12);
        // 500 px right of the centre is 45° to the right (clockwise from above);
        // 500 px up is 45° up (seen at the same column, elevation atan(1)).
        let right = cam.pixel_to_bearing(820.0, 240.0);
        assert!((right.azimuth_rad() - (0.3 - FRAC_PI_2 / 2.0)).abs() < 1e-12);
        let up = cam.pixel_to_bearing(320.0, -260.0);
        assert!((up.elevation_rad() - FRAC_PI_2 / 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_pitched_camera_sees_its_axis_at_the_pitch_and_round_trips() {
        let cam = Pinhole::new(640, 480, 500.0, 500.0, 320.0, 240.0, 0.0, 0.0, 0.4)
            .expect("valid")
            .with_pitch(-0.05)
            .expect("pitch");
        let axis = cam.pixel_to_bearing(320.0, 240.0);
        assert!((axis.elevation_rad() + 0.05).abs() < 1e-12);
        assert!((axis.azimuth_rad() - 0.4).abs() < 1e-12);
        // A pixel 500 px up from the centre is 45° above the axis: 0.735 rad up.
        let up = cam.pixel_to_bearing(320.0, -260.0);
        assert!((up.elevation_rad() - (FRAC_PI_2 / 2.0 - 0.05)).abs() < 1e-9);
        for &(u, v) in &[(0.0, 0.0), (639.4, 479.4), (100.5, 400.25)] {
            let (u2, v2) = cam
                .bearing_to_pixel(&cam.pixel_to_bearing(u, v))
                .expect("inside");
            assert!(
                (u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9,
                "{u},{v} -> {u2},{v2}"
            );
        }
        assert!(
            Pinhole::new(640, 480, 500.0, 500.0, 320.0, 240.0, 0.0, 0.0, 0.0)
                .expect("valid")
                .with_pitch(2.0)
                .is_err()
        );
    }

    #[test]
    fn round_trip_with_and_without_distortion() {
        for (k1, k2) in [(0.0, 0.0), (-0.28, 0.07), (0.1, 0.01)] {
            let cam =
                Pinhole::new(640, 480, 420.0, 410.0, 318.2, 241.7, k1, k2, -1.0).expect("valid");
            for &(u, v) in &[(0.0, 0.0), (639.4, 479.4), (318.2, 241.7), (100.5, 400.25)] {
                let bearing = cam.pixel_to_bearing(u, v);
                let (u2, v2) = cam.bearing_to_pixel(&bearing).expect("inside");
                assert!(
                    (u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9,
                    "{k1} {k2}: {u},{v} -> {u2},{v2}"
                );
            }
            let behind = Bearing::from_angles(-1.0 + std::f64::consts::PI, 0.0);
            assert!(cam.bearing_to_pixel(&behind).is_none());
        }
    }

    #[test]
    fn distortion_that_folds_over_inside_the_image_is_refused() {
        // k1 = −0.5: the distorted radius peaks at r = sqrt(2/3), rd = 0.544;
        // a 100 × 100 image with f = 100 reaches rd = 0.71 in its corners,
        // one with f = 200 only 0.35.
        let folds = Pinhole::new(100, 100, 100.0, 100.0, 49.5, 49.5, -0.5, 0.0, 0.0);
        assert!(
            matches!(folds, Err(CameraError::DistortionFolds { .. })),
            "{folds:?}"
        );
        let cam = Pinhole::new(100, 100, 200.0, 200.0, 49.5, 49.5, -0.5, 0.0, 0.0).expect("valid");
        assert!((cam.max_radius - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
        let corner = cam.pixel_to_bearing(0.0, 0.0);
        let (u, v) = cam.bearing_to_pixel(&corner).expect("inside");
        assert!(u.abs() < 1e-9 && v.abs() < 1e-9);
        // Beyond the monotone range a bearing has no pixel.
        assert!(
            cam.bearing_to_pixel(&Bearing::from_angles(0.9, 0.0))
                .is_none()
        );
    }

    #[test]
    fn bad_intrinsics_are_refused() {
        assert!(matches!(
            Pinhole::new(10, 10, 0.0, 1.0, 5.0, 5.0, 0.0, 0.0, 0.0),
            Err(CameraError::NotPositive { field: "fx", .. })
        ));
        assert!(matches!(
            Pinhole::new(10, 10, 1.0, 1.0, f64::NAN, 5.0, 0.0, 0.0, 0.0),
            Err(CameraError::NotFinite { field: "cx", .. })
        ));
    }
}
