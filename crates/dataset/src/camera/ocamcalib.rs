//! Scaramuzza's omnidirectional camera model, as the OCamCalib toolbox
//! calibrates it (Scaramuzza, Martinelli and Siegwart, "A Toolbox for Easily
//! Calibrating Omnidirectional Cameras", IROS 2006): the model of the
//! chapter's catadioptric robots and of many fisheye cameras.
//!
//! A pixel at row `r` and column `c` is moved to the sensor plane by the
//! centre `(xc, yc)` (row, column) and the affine matrix `A = [[c, d], [e,
//! 1]]`: `(x, y) = A⁻¹ (r − xc, c − yc)`. Its ray in the model's frame is
//! `(x, y, f(ρ))` with `ρ = |(x, y)|` and the calibrated polynomial `f(ρ) =
//! a0 + a1 ρ + a2 ρ² + …` (`a0 < 0`). The inverse mapping is computed from
//! the same polynomial by Newton's method, starting from the calibration's
//! fitted inverse polynomial, so the two directions agree exactly.
//!
//! The model's z axis is the mirror's axis. With `axis = up` (a camera
//! looking up into its mirror) z is the robot's up and the robot-frame
//! bearing is `Rz(yaw) (x, y, z)`; with `axis = down` it is `Rz(yaw) (x,
//! −y, −z)`. `yaw` is the robot-frame azimuth of the model's x axis (the
//! image's row direction).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::geometry::Bearing;

/// Which way the model's z axis points on the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum MirrorAxis {
    /// The model's z axis is the robot's up (a camera looking up into a mirror).
    #[default]
    Up,
    /// The model's z axis is the robot's down.
    Down,
}

/// An OCamCalib calibration on the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Omnidirectional {
    width: u32,
    height: u32,
    /// The direct polynomial `f(ρ)`, lowest order first.
    polynomial: Vec<f64>,
    /// The calibration's fitted inverse, `ρ(θ)` with θ the angle of the ray
    /// above the sensor plane, lowest order first (a starting point only).
    inverse_polynomial: Vec<f64>,
    centre_row: f64,
    centre_column: f64,
    affine: [f64; 3],
    axis: MirrorAxis,
    yaw_rad: f64,
}

/// Why a calibration file was refused; `line` is 1-based.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("line {line}: {message}")]
pub struct CalibrationError {
    /// The line of the problem (0: the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

fn calibration_error(line: usize, message: impl Into<String>) -> CalibrationError {
    CalibrationError {
        line,
        message: message.into(),
    }
}

/// The most polynomial coefficients a calibration may give (OCamCalib
/// writes 5 direct and 10–25 inverse coefficients).
const MAX_COEFFICIENTS: usize = 64;

fn evaluate(polynomial: &[f64], x: f64) -> f64 {
    polynomial.iter().rev().fold(0.0, |sum, a| sum * x + a)
}

fn derivative(polynomial: &[f64], x: f64) -> f64 {
    polynomial
        .iter()
        .enumerate()
        .skip(1)
        .rev()
        .fold(0.0, |sum, (k, a)| sum * x + k as f64 * a)
}

impl Omnidirectional {
    /// Reads OCamCalib's `calib_results.txt`: the direct polynomial, the
    /// inverse polynomial (each as a count followed by the coefficients),
    /// the centre (row, column), the affine parameters `c d e` and the
    /// image size (height, width), each on its own line, with `#` comment
    /// lines and blank lines between them.
    pub fn from_calibration_text(
        text: &str,
        axis: MirrorAxis,
        yaw_rad: f64,
    ) -> Result<Self, CalibrationError> {
        let mut records = Vec::new();
        for (k, line) in text.lines().enumerate() {
            let trimmed = line.trim();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                continue;
            }
            let values: Result<Vec<f64>, _> =
                trimmed.split_whitespace().map(str::parse::<f64>).collect();
            let values = values
                .map_err(|_| calibration_error(k + 1, format!("not numbers: {trimmed:?}")))?;
            if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
                return Err(calibration_error(
                    k + 1,
                    format!("must be finite, got {bad}"),
                ));
            }
            records.push((k + 1, values));
            if records.len() == 5 {
                break;
            }
        }
        const NAMES: [&str; 5] = [
            "the direct polynomial",
            "the inverse polynomial",
            "the centre (row, column)",
            "the affine parameters c d e",
            "the image size (height, width)",
        ];
        if records.len() < 5 {
            return Err(calibration_error(
                0,
                format!("ends before {}", NAMES[records.len()]),
            ));
        }
        let polynomial_of = |(line, values): &(usize, Vec<f64>), name: &str| {
            let count = values[0];
            let n = values.len() - 1;
            if count.fract() != 0.0 || count < 2.0 || count as usize != n || n > MAX_COEFFICIENTS {
                return Err(calibration_error(
                    *line,
                    format!(
                        "{name}: the count {count} must be a whole number from 2 to {MAX_COEFFICIENTS} followed by that many coefficients (found {n})"
                    ),
                ));
            }
            Ok(values[1..].to_vec())
        };
        let polynomial = polynomial_of(&records[0], NAMES[0])?;
        let inverse_polynomial = polynomial_of(&records[1], NAMES[1])?;
        let exactly = |index: usize, count: usize| {
            let (line, values) = &records[index];
            if values.len() == count {
                Ok(values.clone())
            } else {
                Err(calibration_error(
                    *line,
                    format!(
                        "{}: expected {count} numbers, found {}",
                        NAMES[index],
                        values.len()
                    ),
                ))
            }
        };
        let centre = exactly(2, 2)?;
        let affine = exactly(3, 3)?;
        let size = exactly(4, 2)?;
        let whole = |value: f64| {
            (value.fract() == 0.0 && value >= 1.0 && value <= f64::from(u32::MAX))
                .then_some(value as u32)
        };
        let (Some(height), Some(width)) = (whole(size[0]), whole(size[1])) else {
            return Err(calibration_error(
                records[4].0,
                format!(
                    "{}: must be whole numbers of pixels, got {size:?}",
                    NAMES[4]
                ),
            ));
        };
        if polynomial[0] >= 0.0 {
            return Err(calibration_error(
                records[0].0,
                format!(
                    "{}: the constant term must be negative, got {}",
                    NAMES[0], polynomial[0]
                ),
            ));
        }
        let determinant = affine[0] - affine[1] * affine[2];
        if determinant.abs() < 1e-6 {
            return Err(calibration_error(
                records[3].0,
                format!("{}: c − d e = {determinant} is not invertible", NAMES[3]),
            ));
        }
        let corner =
            (f64::from(height) + centre[0].abs()).hypot(f64::from(width) + centre[1].abs());
        if !evaluate(&polynomial, corner / determinant.abs().min(1.0)).is_finite() {
            return Err(calibration_error(
                records[0].0,
                format!("{}: not finite over the image", NAMES[0]),
            ));
        }
        if !yaw_rad.is_finite() {
            return Err(calibration_error(
                0,
                format!("yaw must be finite, got {yaw_rad}"),
            ));
        }
        Ok(Self {
            width,
            height,
            polynomial,
            inverse_polynomial,
            centre_row: centre[0],
            centre_column: centre[1],
            affine: [affine[0], affine[1], affine[2]],
            axis,
            yaw_rad,
        })
    }

    /// Reads a calibration file (see [`Omnidirectional::from_calibration_text`]).
    pub fn from_calibration_file(
        path: &Path,
        axis: MirrorAxis,
        yaw_rad: f64,
    ) -> Result<Self, CalibrationError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| calibration_error(0, e.to_string()))?;
        Self::from_calibration_text(&text, axis, yaw_rad)
    }

    /// Image size `(width, height)` in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The angle one pixel spans radially on the horizon of the model,
    /// radians.
    pub fn pixel_angle_rad(&self) -> f64 {
        let rho = self.horizon_radius();
        // dθ/dρ on the horizon, from θ = atan2(f(ρ), ρ): (ρ f' − f) / (ρ² + f²) with f = 0.
        let slope = derivative(&self.polynomial, rho) / rho;
        slope.abs().max(f64::MIN_POSITIVE)
    }

    fn horizon_radius(&self) -> f64 {
        self.radius_of_angle(0.0).unwrap_or(1.0).max(1e-9)
    }

    fn robot_to_model(&self, vector: [f64; 3]) -> [f64; 3] {
        let (sin, cos) = self.yaw_rad.sin_cos();
        let x = cos * vector[0] + sin * vector[1];
        let y = -sin * vector[0] + cos * vector[1];
        match self.axis {
            MirrorAxis::Up => [x, y, vector[2]],
            MirrorAxis::Down => [x, -y, -vector[2]],
        }
    }

    fn model_to_robot(&self, vector: [f64; 3]) -> [f64; 3] {
        let [x, y, z] = match self.axis {
            MirrorAxis::Up => vector,
            MirrorAxis::Down => [vector[0], -vector[1], -vector[2]],
        };
        let (sin, cos) = self.yaw_rad.sin_cos();
        [cos * x - sin * y, sin * x + cos * y, z]
    }

    /// The bearing of a pixel coordinate `(u, v)` = (column, row).
    pub fn pixel_to_bearing(&self, u: f64, v: f64) -> Bearing {
        let [c, d, e] = self.affine;
        let inverse_determinant = 1.0 / (c - d * e);
        let (dr, dc) = (v - self.centre_row, u - self.centre_column);
        let x = inverse_determinant * (dr - d * dc);
        let y = inverse_determinant * (-e * dr + c * dc);
        let z = evaluate(&self.polynomial, x.hypot(y));
        // z is the negative constant term at the centre and finite wherever
        // the polynomial is (checked over the image when the file was read).
        Bearing::from_vector(self.model_to_robot([x, y, z]))
            .unwrap_or_else(|| Bearing::from_angles(0.0, -std::f64::consts::FRAC_PI_2))
    }

    /// The sensor radius ρ whose ray has the angle `theta` above the sensor
    /// plane: the root of `f(ρ) cos θ − ρ sin θ` nearest the calibration's
    /// inverse polynomial, refined by Newton's method. `None` when Newton
    /// does not converge to a positive radius.
    fn radius_of_angle(&self, theta: f64) -> Option<f64> {
        let (sin, cos) = theta.sin_cos();
        let mut rho = evaluate(&self.inverse_polynomial, theta);
        if !(rho.is_finite() && rho > 0.0) {
            rho = 1.0;
        }
        for _ in 0..60 {
            let value = evaluate(&self.polynomial, rho) * cos - rho * sin;
            let slope = derivative(&self.polynomial, rho) * cos - sin;
            if slope == 0.0 || !slope.is_finite() {
                return None;
            }
            let step = value / slope;
            rho -= step;
            if !rho.is_finite() {
                return None;
            }
            if step.abs() < 1e-10 * rho.abs().max(1.0) {
                return (rho > 0.0).then_some(rho);
            }
        }
        None
    }

    /// The pixel coordinate `(u, v)` where a bearing is seen; `None` outside
    /// the image or where the model has no pixel.
    pub fn bearing_to_pixel(&self, bearing: &Bearing) -> Option<(f64, f64)> {
        let [x, y, z] = self.robot_to_model(bearing.vector());
        let norm = x.hypot(y);
        let (row, column) = if norm < 1e-12 {
            (self.centre_row, self.centre_column)
        } else {
            let rho = self.radius_of_angle(z.atan2(norm))?;
            let (sx, sy) = (x / norm * rho, y / norm * rho);
            let [c, d, e] = self.affine;
            (
                sx * c + sy * d + self.centre_row,
                sx * e + sy + self.centre_column,
            )
        };
        let inside = |value: f64, size: u32| value >= -0.5 && value < f64::from(size) - 0.5;
        (inside(column, self.width) && inside(row, self.height)).then_some((column, row))
    }

    /// The calibration's own inverse polynomial at the angle of a bearing
    /// (the fitted approximation the toolbox's `world2cam` uses): for
    /// checking a calibration against its own fit.
    pub fn fitted_pixel(&self, bearing: &Bearing) -> (f64, f64) {
        let [x, y, z] = self.robot_to_model(bearing.vector());
        let norm = x.hypot(y).max(1e-12);
        let rho = evaluate(&self.inverse_polynomial, z.atan2(norm));
        let (sx, sy) = (x / norm * rho, y / norm * rho);
        let [c, d, e] = self.affine;
        (
            sx * e + sy + self.centre_column,
            sx * c + sy * d + self.centre_row,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A calibration of a fisheye camera as the toolbox writes it (numbers
    /// of the same shape as a real 1920×1080 calibration; the inverse is the
    /// toolbox's least-squares fit, so it agrees with the direct polynomial
    /// to a fraction of a pixel, not exactly).
    pub(crate) const FISHEYE: &str = "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). These are used by cam2world

5 -4.271522e+02 0.000000e+00 6.974094e-04 3.648088e-07 -2.319179e-10 

#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). These are used by world2cam

13 713.258515 587.007774 264.919003 267.235159 225.145671 200.260587 212.514356 309.618429 424.323396 391.827242 218.589259 66.820197 8.607287 

#center: \"row\" and \"column\", starting from 0 (C convention)

522.593375 949.509793

#affine parameters \"c\", \"d\", \"e\"

1.000997 0.000342 0.000249

#image size: \"height\" and \"width\"

1080 1920
";

    #[test]
    fn the_file_is_read_field_by_field() {
        let cam =
            Omnidirectional::from_calibration_text(FISHEYE, MirrorAxis::Up, 0.0).expect("valid");
        assert_eq!(cam.size(), (1920, 1080));
        assert_eq!(cam.polynomial.len(), 5);
        assert_eq!(cam.inverse_polynomial.len(), 13);
        assert_eq!(
            (cam.centre_row, cam.centre_column),
            (522.593375, 949.509793)
        );
        // The centre pixel looks along −z: down for a camera whose z is up.
        let centre = cam.pixel_to_bearing(949.509793, 522.593375);
        assert!((centre.elevation_rad() + std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn round_trip_is_exact_and_agrees_with_the_fitted_inverse() {
        for (axis, yaw) in [(MirrorAxis::Up, 0.0), (MirrorAxis::Down, 2.0)] {
            let cam = Omnidirectional::from_calibration_text(FISHEYE, axis, yaw).expect("valid");
            let mut checked = 0;
            for row in (20..1080).step_by(97) {
                for column in (20..1920).step_by(131) {
                    let (u, v) = (column as f64 + 0.25, row as f64 - 0.4);
                    let bearing = cam.pixel_to_bearing(u, v);
                    let Some((u2, v2)) = cam.bearing_to_pixel(&bearing) else {
                        continue;
                    };
                    assert!(
                        (u - u2).abs() < 1e-6 && (v - v2).abs() < 1e-6,
                        "{u},{v} -> {u2},{v2}"
                    );
                    let (uf, vf) = cam.fitted_pixel(&bearing);
                    assert!((u - uf).hypot(v - vf) < 1.0, "fit {u},{v} -> {uf},{vf}");
                    checked += 1;
                }
            }
            assert!(checked > 100, "{checked}");
        }
    }

    #[test]
    fn elevation_grows_with_the_radius_for_an_upward_mirror_axis() {
        let cam =
            Omnidirectional::from_calibration_text(FISHEYE, MirrorAxis::Up, 0.0).expect("valid");
        let mut previous = -10.0;
        for k in 0..9 {
            let b = cam.pixel_to_bearing(949.5 + 100.0 * k as f64, 522.6);
            assert!(b.elevation_rad() > previous);
            previous = b.elevation_rad();
        }
        // The model's y axis (columns) is the robot's left for yaw 0: azimuth +π/2.
        let b = cam.pixel_to_bearing(1500.0, 522.593375);
        assert!((b.azimuth_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
    }

    #[test]
    fn bad_files_name_their_line() {
        let short = FISHEYE.replace("1080 1920\n", "");
        let error =
            Omnidirectional::from_calibration_text(&short, MirrorAxis::Up, 0.0).expect_err("short");
        assert!(error.message.contains("image size"), "{error}");
        let miscounted = FISHEYE.replace("5 -4.27", "6 -4.27");
        let error = Omnidirectional::from_calibration_text(&miscounted, MirrorAxis::Up, 0.0)
            .expect_err("count");
        assert_eq!(error.line, 3, "{error}");
        let word = FISHEYE.replace("1.000997", "one");
        let error =
            Omnidirectional::from_calibration_text(&word, MirrorAxis::Up, 0.0).expect_err("word");
        assert_eq!(error.line, 15, "{error}");
        let positive = FISHEYE.replace("5 -4.27", "5 4.27");
        assert!(Omnidirectional::from_calibration_text(&positive, MirrorAxis::Up, 0.0).is_err());
    }
}
