//! Reading an image file as the panorama the measures work on: a full-sphere
//! equirectangular panorama cut to an elevation band and resized, or an
//! omnidirectional image unwarped, in one resampling step at load time.
//!
//! Every target pixel is the mean of `k × k` bilinear samples of the source
//! image at the bearings of a regular grid inside the target pixel, with
//! `k` the number of source pixels one target pixel spans (at most
//! [`MAX_SUPERSAMPLING`]), so shrinking does not alias. A sample outside
//! the source image or outside its mask does not count; a target pixel
//! with no sample takes the nearest valid pixel of its column (the band
//! should lie inside the camera's field of view; [`PanoramaView::coverage`]
//! says how much of it does).

use image::GrayImage;

use crate::camera::{CameraModel, Equirectangular};
use crate::geometry::Bearing;

/// The largest supersampling factor per axis.
pub const MAX_SUPERSAMPLING: u32 = 4;

/// One bilinear sample: the top-left source pixel and the weights of the
/// right and lower neighbours.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sample {
    column: u32,
    row: u32,
    right: f32,
    down: f32,
}

/// A precomputed map from a source camera's image to a panorama.
#[derive(Clone, Debug, PartialEq)]
pub struct PanoramaView {
    target: Equirectangular,
    source_size: (u32, u32),
    /// For target pixel `p`, its samples are `samples[starts[p]..starts[p + 1]]`.
    starts: Vec<u32>,
    samples: Vec<Sample>,
    supersampling: u32,
    /// Whether the source's last column neighbours its first.
    wraps: bool,
}

impl PanoramaView {
    /// The map from `source`'s image to `target`, with an optional mask of
    /// the source (non-zero: the pixel sees the scene; same size as the
    /// source image).
    pub fn new(
        source: &CameraModel,
        target: Equirectangular,
        mask: Option<&GrayImage>,
    ) -> Result<Self, String> {
        let source_size = source.size();
        if let Some(mask) = mask
            && mask.dimensions() != source_size
        {
            return Err(format!(
                "the mask is {}x{}, the camera's image {}x{}",
                mask.width(),
                mask.height(),
                source_size.0,
                source_size.1
            ));
        }
        let supersampling = supersampling_factor(source, &target);
        let (width, height) = (target.width(), target.height());
        let k = supersampling as f64;
        let mut starts = Vec::with_capacity((width * height) as usize + 1);
        let mut samples =
            Vec::with_capacity((width * height * supersampling * supersampling) as usize);
        for v in 0..height {
            for u in 0..width {
                starts.push(samples.len() as u32);
                for sv in 0..supersampling {
                    for su in 0..supersampling {
                        let tu = u as f64 - 0.5 + (su as f64 + 0.5) / k;
                        let tv = v as f64 - 0.5 + (sv as f64 + 0.5) / k;
                        let bearing = Bearing::from_angles(
                            target.column_to_azimuth_rad(tu),
                            target.row_to_elevation_rad(tv),
                        );
                        if let Some(sample) = bilinear_sample(source, &bearing, mask) {
                            samples.push(sample);
                        }
                    }
                }
            }
        }
        starts.push(samples.len() as u32);
        Ok(Self {
            target,
            source_size,
            starts,
            samples,
            supersampling,
            wraps: source.wraps_horizontally(),
        })
    }

    /// The panorama the view produces.
    pub fn target(&self) -> &Equirectangular {
        &self.target
    }

    /// The source image size the view expects.
    pub fn source_size(&self) -> (u32, u32) {
        self.source_size
    }

    /// Samples per target pixel and axis.
    pub fn supersampling(&self) -> u32 {
        self.supersampling
    }

    /// The fraction of target pixels that see the source image (1 when the
    /// band lies inside the camera's field of view and mask).
    pub fn coverage(&self) -> f64 {
        let covered = self.starts.windows(2).filter(|w| w[1] > w[0]).count();
        covered as f64 / (self.starts.len() - 1) as f64
    }

    /// The panorama of one source image (which must have the source size).
    pub fn apply(&self, source: &GrayImage) -> GrayImage {
        debug_assert_eq!(source.dimensions(), self.source_size);
        let (width, height) = (self.target.width(), self.target.height());
        let (source_width, source_height) = self.source_size;
        let pixel = |column: u32, row: u32| -> f32 {
            let column = if self.wraps {
                column % source_width
            } else {
                column.min(source_width - 1)
            };
            let row = row.min(source_height - 1);
            f32::from(source.get_pixel(column, row).0[0])
        };
        let mut values = vec![f32::NAN; (width * height) as usize];
        for (p, value) in values.iter_mut().enumerate() {
            let chosen = &self.samples[self.starts[p] as usize..self.starts[p + 1] as usize];
            if chosen.is_empty() {
                continue;
            }
            let sum: f32 = chosen
                .iter()
                .map(|s| {
                    let top = pixel(s.column, s.row) * (1.0 - s.right)
                        + pixel(s.column + 1, s.row) * s.right;
                    let bottom = pixel(s.column, s.row + 1) * (1.0 - s.right)
                        + pixel(s.column + 1, s.row + 1) * s.right;
                    top * (1.0 - s.down) + bottom * s.down
                })
                .sum();
            *value = sum / chosen.len() as f32;
        }
        fill_columns(&mut values, width as usize, height as usize);
        GrayImage::from_fn(width, height, |u, v| {
            let value = values[(v * width + u) as usize];
            image::Luma([if value.is_nan() {
                0
            } else {
                value.round().clamp(0.0, 255.0) as u8
            }])
        })
    }
}

/// The number of source pixels a target pixel spans along either axis, the
/// largest over the band's top, horizon and bottom, rounded up and clamped to `1..=MAX`.
fn supersampling_factor(source: &CameraModel, target: &Equirectangular) -> u32 {
    let (azimuth_step, elevation_step) = (target.azimuth_step_rad(), target.elevation_step_rad());
    let elevations = [
        target.row_to_elevation_rad(0.0),
        0.0f64.clamp(target.elevation_bottom_rad(), target.elevation_top_rad()),
        target.row_to_elevation_rad(target.height() as f64 - 1.0),
    ];
    let mut span: f64 = 1.0;
    for elevation in elevations {
        for azimuth in [0.0, 2.0, -2.0] {
            let here = source.bearing_to_pixel(&Bearing::from_angles(azimuth, elevation));
            for (da, de) in [
                (azimuth_step, 0.0),
                (0.0, elevation_step.copysign(-elevation)),
            ] {
                let there =
                    source.bearing_to_pixel(&Bearing::from_angles(azimuth + da, elevation + de));
                if let (Some(a), Some(b)) = (here, there) {
                    let mut du = (a.0 - b.0).abs();
                    let (width, _) = source.size();
                    if source.wraps_horizontally() {
                        du = du.min(width as f64 - du);
                    }
                    span = span.max(du.hypot(a.1 - b.1));
                }
            }
        }
    }
    (span.ceil() as u32).clamp(1, MAX_SUPERSAMPLING)
}

fn bilinear_sample(
    source: &CameraModel,
    bearing: &Bearing,
    mask: Option<&GrayImage>,
) -> Option<Sample> {
    let (u, v) = source.bearing_to_pixel(bearing)?;
    let (width, height) = source.size();
    if let Some(mask) = mask {
        let column = (u.round().max(0.0) as u32).min(width - 1);
        let row = (v.round().max(0.0) as u32).min(height - 1);
        if mask.get_pixel(column, row).0[0] == 0 {
            return None;
        }
    }
    let u = if source.wraps_horizontally() {
        u.rem_euclid(width as f64)
    } else {
        u.clamp(0.0, width as f64 - 1.0)
    };
    let v = v.clamp(0.0, height as f64 - 1.0);
    let (column, row) = (u.floor(), v.floor());
    Some(Sample {
        column: column as u32,
        row: row as u32,
        right: (u - column) as f32,
        down: (v - row) as f32,
    })
}

/// Gives every missing (NaN) value the nearest present value of its column.
fn fill_columns(values: &mut [f32], width: usize, height: usize) {
    for u in 0..width {
        let present: Vec<usize> = (0..height)
            .filter(|&v| !values[v * width + u].is_nan())
            .collect();
        if present.is_empty() {
            continue;
        }
        let mut next = 0;
        for v in 0..height {
            while next + 1 < present.len() && present[next + 1] <= v {
                next += 1;
            }
            let nearest = if next + 1 < present.len()
                && present[next + 1].abs_diff(v) < present[next].abs_diff(v)
            {
                present[next + 1]
            } else {
                present[next]
            };
            values[v * width + u] = values[nearest * width + u];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::AzimuthDirection;

    fn band() -> Equirectangular {
        Equirectangular::centred(64, 16, 40f64.to_radians(), -40f64.to_radians()).expect("valid")
    }

    fn sphere(width: u32) -> CameraModel {
        CameraModel::Equirectangular(
            Equirectangular::centred(
                width,
                width / 2,
                std::f64::consts::FRAC_PI_2,
                -std::f64::consts::FRAC_PI_2,
            )
            .expect("valid"),
        )
    }

    #[test]
    fn identity_view_reproduces_the_image() {
        let target = band();
        let source = CameraModel::Equirectangular(target);
        let view = PanoramaView::new(&source, target, None).expect("view");
        assert_eq!(view.supersampling(), 1);
        let image = GrayImage::from_fn(64, 16, |u, v| image::Luma([(u * 3 + v * 7) as u8]));
        assert_eq!(view.apply(&image), image);
    }

    #[test]
    fn a_full_sphere_band_shows_what_the_sphere_shows_at_each_bearing() {
        // A full sphere 4× as fine as the band: each band pixel averages 4×4
        // samples. A source image that is a function of elevation and
        // azimuth gives the band the same function, to within interpolation.
        let source = sphere(256);
        let target = band();
        let view = PanoramaView::new(&source, target, None).expect("view");
        assert_eq!(view.supersampling(), 4);
        assert_eq!(view.coverage(), 1.0);
        let CameraModel::Equirectangular(sphere_camera) = source else {
            unreachable!()
        };
        let brightness =
            |azimuth: f64, elevation: f64| 128.0 + 60.0 * elevation.sin() + 40.0 * azimuth.cos();
        let image = GrayImage::from_fn(256, 128, |u, v| {
            let value = brightness(
                sphere_camera.column_to_azimuth_rad(u as f64),
                sphere_camera.row_to_elevation_rad(v as f64),
            );
            image::Luma([value.round() as u8])
        });
        let out = view.apply(&image);
        for v in 0..16 {
            for u in 0..64 {
                let expected = brightness(
                    target.column_to_azimuth_rad(u as f64),
                    target.row_to_elevation_rad(v as f64),
                );
                let got = f64::from(out.get_pixel(u, v).0[0]);
                assert!(
                    (got - expected).abs() <= 2.0,
                    "({u},{v}): {got} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn an_increasing_source_is_mirrored_into_the_decreasing_band() {
        // A bright column at the source's azimuth +π/2 lands on the band's
        // column of azimuth +π/2 (column 16 of 64, left of the centre).
        let source_camera = Equirectangular::new(
            256,
            128,
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
            -std::f64::consts::PI,
            AzimuthDirection::Increasing,
        )
        .expect("valid");
        let bright = source_camera
            .azimuth_to_column(std::f64::consts::FRAC_PI_2)
            .round() as u32;
        let image = GrayImage::from_fn(256, 128, |u, _| {
            image::Luma([if u.abs_diff(bright) <= 2 { 250 } else { 10 }])
        });
        let view = PanoramaView::new(&CameraModel::Equirectangular(source_camera), band(), None)
            .expect("view");
        let out = view.apply(&image);
        let brightest = (0..64)
            .max_by_key(|&u| out.get_pixel(u, 8).0[0])
            .expect("columns");
        assert_eq!(brightest, 16);
    }

    #[test]
    fn masked_rows_take_the_nearest_valid_row() {
        let target = band();
        let source = CameraModel::Equirectangular(target);
        let mask = GrayImage::from_fn(64, 16, |_, v| image::Luma([if v < 4 { 0 } else { 255 }]));
        let view = PanoramaView::new(&source, target, Some(&mask)).expect("view");
        assert_eq!(view.coverage(), 0.75);
        let image = GrayImage::from_fn(64, 16, |_, v| image::Luma([v as u8 * 10]));
        let out = view.apply(&image);
        for v in 0..4 {
            assert_eq!(out.get_pixel(5, v).0[0], 40);
        }
        assert_eq!(out.get_pixel(5, 9).0[0], 90);
        let wrong = GrayImage::new(3, 3);
        assert!(PanoramaView::new(&source, target, Some(&wrong)).is_err());
    }
}
