//! Camera models: pixels to bearings and back (docs/design.md §1).
//!
//! Pixel coordinates are continuous `(u, v)` = (column, row) with the centre
//! of pixel `(c, r)` at `(c, r)` exactly (OpenCV's convention), so a
//! keypoint's sub-pixel position converts directly.
//!
//! Three models: the equirectangular panorama ([`Equirectangular`], what the
//! synthetic homes render and what the measures were tuned on), the pinhole
//! camera of perspective datasets ([`Pinhole`]) and Scaramuzza's
//! omnidirectional model as OCamCalib calibrates it ([`Omnidirectional`],
//! the catadioptric camera of the chapter's robots). Everything downstream
//! talks to the camera through [`CameraModel::pixel_to_bearing`] and
//! [`CameraModel::bearing_to_pixel`]. A [`PanoramaView`] reads a
//! full-sphere panorama as an elevation band, or unwarps an
//! omnidirectional image, when the image is loaded.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::geometry::{Bearing, wrap_angle};

mod ocamcalib;
mod panorama;
mod pinhole;

pub use ocamcalib::{CalibrationError, MirrorAxis, Omnidirectional};
pub use panorama::{MAX_SUPERSAMPLING, PanoramaView};
pub use pinhole::Pinhole;

/// How azimuth changes when the column index grows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AzimuthDirection {
    /// Azimuth grows with the column: the panorama seen from outside.
    Increasing,
    /// Azimuth falls with the column: the usual panorama seen from inside,
    /// where the image's right is the robot's right (clockwise from above).
    Decreasing,
}

/// An equirectangular panorama: columns are equal steps of azimuth over the
/// full circle, rows equal steps of elevation between two limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Equirectangular {
    width: u32,
    height: u32,
    elevation_top_rad: f64,
    elevation_bottom_rad: f64,
    azimuth_column0_rad: f64,
    direction: AzimuthDirection,
}

/// Why camera parameters were refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    /// A size is zero.
    #[error("{field} must be at least 1 pixel, got {value}")]
    ZeroSize {
        /// The parameter's name.
        field: &'static str,
        /// The value given.
        value: u32,
    },
    /// An elevation limit is out of range or the limits are in the wrong order.
    #[error(
        "elevation limits must satisfy 90 >= top > bottom >= -90 degrees, got top {top_deg} and bottom {bottom_deg}"
    )]
    BadElevation {
        /// Elevation of the top edge of the first row, degrees.
        top_deg: f64,
        /// Elevation of the bottom edge of the last row, degrees.
        bottom_deg: f64,
    },
    /// A value is not finite.
    #[error("{field} must be finite, got {value}")]
    NotFinite {
        /// The parameter's name.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// Radial distortion folds over (two radii map to one pixel) inside the image.
    #[error(
        "the radial distortion folds over inside the image: its corners reach the normalised radius {corner_radius:.3}, the distortion is monotone only up to {max_radius:.3}"
    )]
    DistortionFolds {
        /// The distorted normalised radius of the image's farthest corner.
        corner_radius: f64,
        /// The largest distorted radius of the monotone range.
        max_radius: f64,
    },
    /// A value that must be positive is not.
    #[error("{field} must be positive, got {value}")]
    NotPositive {
        /// The parameter's name.
        field: &'static str,
        /// The value given.
        value: f64,
    },
}

impl Equirectangular {
    /// A panorama `width × height` pixels.
    ///
    /// `elevation_top_rad` is the elevation of the top edge of row 0 and
    /// `elevation_bottom_rad` that of the bottom edge of the last row (a full
    /// sphere is `+π/2` to `−π/2`). `azimuth_column0_rad` is the azimuth of the
    /// centre of column 0.
    pub fn new(
        width: u32,
        height: u32,
        elevation_top_rad: f64,
        elevation_bottom_rad: f64,
        azimuth_column0_rad: f64,
        direction: AzimuthDirection,
    ) -> Result<Self, CameraError> {
        if width == 0 {
            return Err(CameraError::ZeroSize {
                field: "width",
                value: width,
            });
        }
        if height == 0 {
            return Err(CameraError::ZeroSize {
                field: "height",
                value: height,
            });
        }
        for (field, value) in [
            ("elevation_top", elevation_top_rad),
            ("elevation_bottom", elevation_bottom_rad),
            ("azimuth", azimuth_column0_rad),
        ] {
            if !value.is_finite() {
                return Err(CameraError::NotFinite { field, value });
            }
        }
        let quarter = std::f64::consts::FRAC_PI_2 + 1e-12;
        if !(elevation_top_rad <= quarter
            && elevation_bottom_rad >= -quarter
            && elevation_top_rad > elevation_bottom_rad)
        {
            return Err(CameraError::BadElevation {
                top_deg: elevation_top_rad.to_degrees(),
                bottom_deg: elevation_bottom_rad.to_degrees(),
            });
        }
        Ok(Self {
            width,
            height,
            elevation_top_rad,
            elevation_bottom_rad,
            azimuth_column0_rad: wrap_angle(azimuth_column0_rad),
            direction,
        })
    }

    /// The panorama with the centre column looking forward (azimuth 0) and
    /// azimuth falling with the column, as the synthetic homes render it.
    pub fn centred(
        width: u32,
        height: u32,
        elevation_top_rad: f64,
        elevation_bottom_rad: f64,
    ) -> Result<Self, CameraError> {
        // Column width/2 has azimuth 0, so column 0 has azimuth +π.
        let azimuth_column0 = (width as f64 / 2.0) * TAU / width as f64;
        Self::new(
            width,
            height,
            elevation_top_rad,
            elevation_bottom_rad,
            azimuth_column0,
            AzimuthDirection::Decreasing,
        )
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Elevation of the top edge of row 0, radians.
    pub fn elevation_top_rad(&self) -> f64 {
        self.elevation_top_rad
    }

    /// Elevation of the bottom edge of the last row, radians.
    pub fn elevation_bottom_rad(&self) -> f64 {
        self.elevation_bottom_rad
    }

    /// Azimuth of the centre of column 0, radians.
    pub fn azimuth_column0_rad(&self) -> f64 {
        self.azimuth_column0_rad
    }

    /// How azimuth changes with the column.
    pub fn direction(&self) -> AzimuthDirection {
        self.direction
    }

    /// Azimuth step per column, radians (always positive).
    pub fn azimuth_step_rad(&self) -> f64 {
        TAU / self.width as f64
    }

    /// Elevation step per row, radians (always positive).
    pub fn elevation_step_rad(&self) -> f64 {
        (self.elevation_top_rad - self.elevation_bottom_rad) / self.height as f64
    }

    fn sign(&self) -> f64 {
        match self.direction {
            AzimuthDirection::Increasing => 1.0,
            AzimuthDirection::Decreasing => -1.0,
        }
    }

    /// Azimuth of a (continuous) column coordinate, wrapped to `[-π, π)`.
    pub fn column_to_azimuth_rad(&self, u: f64) -> f64 {
        wrap_angle(self.azimuth_column0_rad + self.sign() * u * self.azimuth_step_rad())
    }

    /// Elevation of a (continuous) row coordinate.
    pub fn row_to_elevation_rad(&self, v: f64) -> f64 {
        self.elevation_top_rad - (v + 0.5) * self.elevation_step_rad()
    }

    /// Column coordinate of an azimuth, in `[-0.5, width − 0.5)` (the seam sits
    /// half a pixel left of column 0's centre).
    pub fn azimuth_to_column(&self, azimuth_rad: f64) -> f64 {
        let steps = self.sign() * wrap_angle(azimuth_rad - self.azimuth_column0_rad)
            / self.azimuth_step_rad();
        let width = self.width as f64;
        let u = steps.rem_euclid(width);
        if u >= width - 0.5 { u - width } else { u }
    }

    /// Row coordinate of an elevation (may fall outside the image).
    pub fn elevation_to_row(&self, elevation_rad: f64) -> f64 {
        (self.elevation_top_rad - elevation_rad) / self.elevation_step_rad() - 0.5
    }
}

/// A camera model of a dataset, chosen by the `model` key of its
/// `[camera]` table.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraModel {
    /// An equirectangular panorama.
    Equirectangular(Equirectangular),
    /// A pinhole camera with radial distortion.
    Pinhole(Pinhole),
    /// An omnidirectional camera calibrated with OCamCalib.
    Omnidirectional(Omnidirectional),
}

impl CameraModel {
    /// The bearing of a pixel coordinate (see the module docs for the
    /// convention). Every pixel of the image has one: the pinhole model
    /// refuses distortion that folds over inside the image, the
    /// omnidirectional model's polynomial is defined everywhere.
    pub fn pixel_to_bearing(&self, u: f64, v: f64) -> Bearing {
        match self {
            CameraModel::Equirectangular(cam) => {
                Bearing::from_angles(cam.column_to_azimuth_rad(u), cam.row_to_elevation_rad(v))
            }
            CameraModel::Pinhole(cam) => cam.pixel_to_bearing(u, v),
            CameraModel::Omnidirectional(cam) => cam.pixel_to_bearing(u, v),
        }
    }

    /// The pixel coordinate `(u, v)` where a bearing is seen; `None` when the
    /// bearing falls outside the image.
    pub fn bearing_to_pixel(&self, bearing: &Bearing) -> Option<(f64, f64)> {
        match self {
            CameraModel::Equirectangular(cam) => {
                let v = cam.elevation_to_row(bearing.elevation_rad());
                if v < -0.5 || v >= cam.height as f64 - 0.5 {
                    return None;
                }
                Some((cam.azimuth_to_column(bearing.azimuth_rad()), v))
            }
            CameraModel::Pinhole(cam) => cam.bearing_to_pixel(bearing),
            CameraModel::Omnidirectional(cam) => cam.bearing_to_pixel(bearing),
        }
    }

    /// Image size `(width, height)` in pixels.
    pub fn size(&self) -> (u32, u32) {
        match self {
            CameraModel::Equirectangular(cam) => (cam.width, cam.height),
            CameraModel::Pinhole(cam) => cam.size(),
            CameraModel::Omnidirectional(cam) => cam.size(),
        }
    }

    /// Whether the image wraps around horizontally (column `width` is column 0).
    pub fn wraps_horizontally(&self) -> bool {
        matches!(self, CameraModel::Equirectangular(_))
    }

    /// The angle one pixel spans near the horizon, radians: the unit of the
    /// RANSAC threshold sweep (docs/design.md §4.2).
    pub fn pixel_angle_rad(&self) -> f64 {
        match self {
            CameraModel::Equirectangular(cam) => cam.azimuth_step_rad(),
            CameraModel::Pinhole(cam) => cam.pixel_angle_rad(),
            CameraModel::Omnidirectional(cam) => cam.pixel_angle_rad(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn panorama() -> Equirectangular {
        Equirectangular::centred(1024, 256, 40f64.to_radians(), -40f64.to_radians()).expect("valid")
    }

    #[test]
    fn centred_panorama_by_hand() {
        let cam = panorama();
        // Centre column looks forward; a quarter to the right is azimuth -π/2 (the robot's right).
        assert!(cam.column_to_azimuth_rad(512.0).abs() < 1e-12);
        assert!((cam.column_to_azimuth_rad(768.0) + FRAC_PI_2).abs() < 1e-12);
        assert!((cam.column_to_azimuth_rad(256.0) - FRAC_PI_2).abs() < 1e-12);
        assert_eq!(cam.column_to_azimuth_rad(0.0), -PI);
        // Row 127.5 (between the two middle rows) is the horizon.
        assert!(cam.row_to_elevation_rad(127.5).abs() < 1e-12);
        assert!((cam.row_to_elevation_rad(-0.5) - 40f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn pixel_bearing_round_trip_both_directions() {
        for direction in [AzimuthDirection::Increasing, AzimuthDirection::Decreasing] {
            let cam = CameraModel::Equirectangular(
                Equirectangular::new(800, 200, 0.6, -0.9, 1.3, direction).expect("valid"),
            );
            for &(u, v) in &[(0.0, 0.0), (-0.49, 10.0), (799.4, 199.4), (400.25, 100.75)] {
                let b = cam.pixel_to_bearing(u, v);
                let (u2, v2) = cam.bearing_to_pixel(&b).expect("inside");
                assert!(
                    (u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9,
                    "{u},{v} -> {u2},{v2}"
                );
            }
            let above = Bearing::from_angles(0.0, 0.7);
            assert!(cam.bearing_to_pixel(&above).is_none());
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert_eq!(
            Equirectangular::new(0, 10, 0.5, -0.5, 0.0, AzimuthDirection::Increasing),
            Err(CameraError::ZeroSize {
                field: "width",
                value: 0
            })
        );
        assert!(matches!(
            Equirectangular::new(10, 10, -0.5, 0.5, 0.0, AzimuthDirection::Increasing),
            Err(CameraError::BadElevation { .. })
        ));
        assert!(matches!(
            Equirectangular::new(10, 10, 0.5, -0.5, f64::NAN, AzimuthDirection::Increasing),
            Err(CameraError::NotFinite { .. })
        ));
    }
}
