//! SURF features (Speeded-Up Robust Features), written from Bay, Ess,
//! Tuytelaars and Van Gool, "Speeded-Up Robust Features (SURF)", CVIU
//! 110(3), 2008, as docs/design.md §3 fixes them for the chapter (§4.4.2: "the images
//! were compared using SURF features with a small descriptor of only 32
//! values"; the features feed the measures of §4.2, starting with Eq. 4.1).
//!
//! * Input: an 8-bit grey image ([`image::GrayImage`]; [`to_gray`] converts
//!   8-bit colour images and refuses 16-bit and float ones), a
//!   [`SurfConfig`], and whether the image wraps around horizontally (an
//!   equirectangular panorama: column `width` is column 0).
//! * Output: [`Features`]: keypoints (position, scale, orientation,
//!   response, Laplacian sign) and row-major descriptors; `F_i` of the
//!   chapter's Eq. 4.1 is [`Features::len`]. [`Features::bearings`] turns the
//!   positions into bearings through the dataset's camera model.
//!
//! The pipeline: integral image (padded on both sides by copies of the other
//! edge when the image wraps, so that filters and descriptors see across the
//! seam); Fast-Hessian responses `Dxx·Dyy − (0.9·Dxy)²` of box filters
//! normalised by their area, with the paper's filter sizes (9, 15, 21, 27;
//! then 15, 27, 39, 51; …) and sampling steps doubling per octave; 3×3×3
//! non-maximum suppression above a threshold; quadratic interpolation of
//! position and scale; optional orientation (sliding π/3 window); Haar
//! wavelet descriptors `surf32` (default), `surf64` or `surf128`, unit length.
//!
//! Choices the paper leaves open, and departures (each also noted at the
//! code):
//! * Intensities are scaled to [0, 1], so `hessian_threshold` is in
//!   OpenSURF's units (default 0.0004).
//! * Haar responses are integrated at sub-pixel positions (bilinear reads of
//!   the integral image) instead of at the nearest pixel; boxes that leave
//!   the image are clipped (pixels outside count as zero), as in OpenSURF.
//! * Extrema whose interpolated offset is half a sample or more in position
//!   or scale are rejected (OpenSURF's rule).
//! * `Keypoint::scale` follows the paper (s = 1.2 L / 9). On a Gaussian
//!   blob of standard deviation σ_b the box filters peak at s ≈ 0.67 σ_b,
//!   not σ_b (derivation at [`SCALE_PER_BLOB_SIGMA`]);
//!   [`Keypoint::blob_sigma_px`] gives σ_b. `tests/blobs.rs` checks both
//!   against Gaussian blobs.
//! * Rolling a panorama by k columns reproduces its features bit for bit
//!   when k and the width are multiples of the coarsest sampling step (8
//!   by default); for other k, the octaves whose step divides k stay exact
//!   and the coarser ones sample the content at other points, so their
//!   keypoints move by the interpolation's error (`tests/roll.rs`: about
//!   92 % within a tenth of their scale, the rest near the threshold).
//!
//! Extraction of one image is single-threaded; parallelise over images.
//!
//! ```
//! use features::{SurfConfig, extract};
//! use image::{GrayImage, Luma};
//!
//! // A dark disc-like blob (σ ≈ 4 px) on a bright 128×96 background.
//! let image = GrayImage::from_fn(128, 96, |x, y| {
//!     let d_sq = (x as f32 - 64.0).powi(2) + (y as f32 - 48.0).powi(2);
//!     Luma([(220.0 - 180.0 * (-d_sq / 32.0).exp()) as u8])
//! });
//! let features = extract(&image, &SurfConfig::default(), false).unwrap();
//! let k = &features.keypoints()[0];
//! assert!((k.x_px - 64.0).abs() < 0.5 && (k.y_px - 48.0).abs() < 0.5);
//! assert!(k.laplacian_positive); // dark blob: positive Laplacian
//! assert_eq!(features.dim(), 32);
//! ```

mod config;
mod descriptor;
mod detector;
mod error;
mod features;
mod integral;

pub use config::{DescriptorKind, SurfConfig};
pub use error::FeaturesError;
pub use features::{FORMAT_VERSION, Features, Keypoint, SCALE_PER_BLOB_SIGMA};

use image::{DynamicImage, GrayImage};

use crate::descriptor::DescriptorWeights;
use crate::integral::Integral;

/// The version of the extractor's output: bump it whenever [`extract`]
/// gives other features for the same image and configuration (caches of
/// features are keyed by it). `tests/fingerprint.rs` holds the hash of the
/// output on a fixture beside it, so a change without a bump fails a test.
pub const EXTRACTOR_VERSION: u32 = 2;

/// Extracts SURF features from `image`.
///
/// `wrap_horizontally`: the image is a full panorama whose left and right
/// edges meet (take it from `CameraModel::wraps_horizontally`). Then
/// detection and description see across the seam, and rolling the image by
/// `k` columns gives the same features shifted by `k` (exactly when `k` and
/// the width are multiples of the coarsest sampling step,
/// `initial_step · 2^(octaves−1)`, 8 by default).
///
/// Empty, constant and tiny images give no features. Keypoints are sorted by
/// row, column, scale and response.
pub fn extract(
    image: &GrayImage,
    config: &SurfConfig,
    wrap_horizontally: bool,
) -> Result<Features, FeaturesError> {
    config.validate()?;
    let kind = config.descriptor;
    let dim = kind.dim();
    let smallest = config.filter_size(0, 2);
    if (image.width() as usize) < smallest || (image.height() as usize) < smallest {
        return Ok(Features::empty(dim));
    }
    let pad = if wrap_horizontally {
        wrap_padding(config)
    } else {
        0
    };
    let ii = Integral::new(image, pad);
    let mut candidates = detector::detect(&ii, config, wrap_horizontally);
    let width = ii.width();
    candidates.sort_by(|a, b| {
        a.y_px()
            .total_cmp(&b.y_px())
            .then(
                a.x_px(width, wrap_horizontally)
                    .total_cmp(&b.x_px(width, wrap_horizontally)),
            )
            .then(a.scale.total_cmp(&b.scale))
            .then(a.response.total_cmp(&b.response))
    });
    let weights = DescriptorWeights::new();
    let mut descriptors = vec![0.0f32; candidates.len() * dim];
    let mut keypoints = Vec::with_capacity(candidates.len());
    for (c, out) in candidates.iter().zip(descriptors.chunks_exact_mut(dim)) {
        let orientation_rad = if config.upright {
            0.0
        } else {
            descriptor::orientation(&ii, c, &weights)
        };
        descriptor::describe(&ii, c, orientation_rad, kind, &weights, out);
        keypoints.push(Keypoint {
            x_px: c.x_px(width, wrap_horizontally),
            y_px: c.y_px(),
            scale: c.scale,
            orientation_rad,
            response: c.response,
            laplacian_positive: c.laplacian_positive,
        });
    }
    Features::new(keypoints, descriptors, dim)
}

/// Columns copied from the opposite edge on each side of a wrapping image:
/// enough for the largest detector filter and for the largest descriptor
/// window (half-diagonal 10√2·s plus the Haar half-size when oriented, 10·s
/// plus it when upright; the orientation disc, 6s + 2s, is smaller).
fn wrap_padding(config: &SurfConfig) -> usize {
    let largest = config.largest_filter();
    let max_scale = 1.2 * largest as f32 / 9.0;
    let window = if config.upright { 11.0 } else { 15.2 };
    let step = config.step(config.octaves - 1) as f32;
    let descriptor_reach = (window * max_scale + step).ceil() as usize + 2;
    descriptor_reach.max(largest / 2 + 2)
}

/// Converts a decoded image to 8-bit grey: 8-bit grey is used as is, 8-bit
/// grey+alpha drops alpha, 8-bit RGB/RGBA use `image`'s luma weights
/// (Rec. 709: 0.2126 R + 0.7152 G + 0.0722 B) and drop alpha. 16-bit and
/// float images are refused rather than silently requantised.
pub fn to_gray(image: &DynamicImage) -> Result<GrayImage, FeaturesError> {
    match image {
        DynamicImage::ImageLuma8(g) => Ok(g.clone()),
        DynamicImage::ImageLumaA8(_) | DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => {
            Ok(image.to_luma8())
        }
        other => Err(FeaturesError::UnsupportedPixelFormat {
            format: format!("{:?}", other.color()),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_constant_and_tiny_images_give_no_features() {
        let config = SurfConfig::default();
        for (w, h) in [(0, 0), (0, 10), (10, 0), (1, 1), (20, 14), (14, 300)] {
            for wrap in [false, true] {
                let f = extract(&GrayImage::new(w, h), &config, wrap).expect("valid config");
                assert!(f.is_empty(), "{w}×{h}");
                assert_eq!(f.dim(), 32);
            }
        }
        let constant = GrayImage::from_pixel(300, 200, image::Luma([137]));
        for wrap in [false, true] {
            assert!(extract(&constant, &config, wrap).expect("valid").is_empty());
        }
    }

    #[test]
    fn narrow_wrapping_images_work_without_panicking() {
        // Narrower than the wrap padding (hundreds of columns): the padding
        // repeats the image several times around.
        let image = GrayImage::from_fn(24, 300, |x, y| {
            image::Luma([((x * 37 + y * 11) % 200 + (y / 40) * 7) as u8])
        });
        for upright in [true, false] {
            let config = SurfConfig {
                upright,
                ..SurfConfig::default()
            };
            let f = extract(&image, &config, true).expect("valid config");
            assert!(
                f.keypoints().iter().all(|k| (0.0..24.0).contains(&k.x_px)),
                "{:?}",
                f.keypoints()
            );
            assert_eq!(f.descriptors().len(), f.len() * 32);
        }
    }

    #[test]
    fn invalid_config_is_refused_before_any_work() {
        let config = SurfConfig {
            intervals: 0,
            ..SurfConfig::default()
        };
        assert!(matches!(
            extract(&GrayImage::new(64, 64), &config, false),
            Err(FeaturesError::InvalidConfig {
                field: "intervals",
                ..
            })
        ));
    }

    #[test]
    fn pixel_formats_convert_or_fail_clearly() {
        let rgb =
            DynamicImage::ImageRgb8(image::RgbImage::from_pixel(4, 3, image::Rgb([255, 0, 0])));
        let g = to_gray(&rgb).expect("8-bit RGB converts");
        // Rec. 709 red weight: 0.2126 · 255 ≈ 54.
        assert_eq!(g.get_pixel(0, 0)[0], 54);
        let grey = DynamicImage::ImageLuma8(GrayImage::from_pixel(2, 2, image::Luma([9])));
        assert_eq!(to_gray(&grey).expect("grey").get_pixel(1, 1)[0], 9);
        let deep = DynamicImage::ImageLuma16(image::ImageBuffer::new(2, 2));
        match to_gray(&deep) {
            Err(FeaturesError::UnsupportedPixelFormat { format }) => {
                assert!(format.contains("16"), "{format}")
            }
            other => panic!("expected UnsupportedPixelFormat, got {other:?}"),
        }
        let float = DynamicImage::ImageRgb32F(image::ImageBuffer::new(2, 2));
        assert!(matches!(
            to_gray(&float),
            Err(FeaturesError::UnsupportedPixelFormat { .. })
        ));
    }
}
