//! The stage's output and its compact binary encoding.

use dataset::{Bearing, CameraModel};

use crate::FeaturesError;

/// One interest point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column, pixels, pixel centres at integers (OpenCV convention); in
    /// `[0, width)` for a wrapping panorama.
    pub x_px: f32,
    /// Row, pixels, pixel centres at integers.
    pub y_px: f32,
    /// Detector scale s = 1.2 · L / 9 for the (interpolated) filter side L,
    /// pixels (the paper's convention; descriptor windows are 20s wide).
    /// Note: on a Gaussian blob of standard deviation σ_b the box filters
    /// peak at s ≈ 0.67 σ_b, not at σ_b: use [`Keypoint::blob_sigma_px`]
    /// for the size of the structure found.
    pub scale: f32,
    /// Orientation, radians in image coordinates (x right, y down, so
    /// positive turns clockwise on screen), in (−π, π]; 0 for upright SURF.
    pub orientation_rad: f32,
    /// Interpolated determinant of the approximated Hessian (units of
    /// `SurfConfig::hessian_threshold`).
    pub response: f32,
    /// Sign of the Laplacian (trace of the Hessian) ≥ 0: a dark blob on a
    /// bright background. Matching only needs to compare descriptors of
    /// keypoints with the same sign (Bay et al. 2008, §4.3).
    pub laplacian_positive: bool,
}

/// `s / σ_b` at which the paper's box-filter determinant peaks on a Gaussian
/// blob of standard deviation σ_b, in the continuum limit of its filters.
///
/// A `Dxx` filter of side L = 3l is +1 on `[−3l/2, 3l/2] × [−l, l]` and −3
/// more on the centre lobe `[−l/2, l/2] × [−l, l]`; at a round blob's centre
/// `Dxx = Dyy` and `Dxy = 0`, so the area-normalised determinant is the square
/// of `Dxx / L²`, proportional to
/// `erf(u/√2) · (erf(3u/(2√2)) − 3 erf(u/(2√2))) / u²` with `u = l / σ_b`.
/// Its maximum is at u = 1.6821, and s = 1.2 · L / 9 = 0.4 l, so the peak is
/// at s = 0.6728 σ_b. The paper labels the 9 × 9 filter σ = 1.2, which
/// matches the Gaussian it approximates in zero crossings, not in the blob
/// size it answers to.
pub const SCALE_PER_BLOB_SIGMA: f32 = 0.6728;

impl Keypoint {
    /// σ of the Gaussian blob this keypoint's scale answers to, pixels:
    /// `scale / SCALE_PER_BLOB_SIGMA` (see [`SCALE_PER_BLOB_SIGMA`]). Between
    /// the coarse filter sizes of the upper octaves the interpolated scale
    /// carries a bias of up to about +12 % (see `tests/blobs.rs`).
    pub fn blob_sigma_px(&self) -> f32 {
        self.scale / SCALE_PER_BLOB_SIGMA
    }
}

/// The features of one image: keypoints and their descriptors.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    keypoints: Vec<Keypoint>,
    descriptors: Vec<f32>,
    dim: usize,
}

/// Magic bytes opening an encoded [`Features`].
const MAGIC: &[u8; 4] = b"SURF";
/// Version of the encoding written by [`Features::to_bytes`].
pub const FORMAT_VERSION: u32 = 1;
const HEADER_BYTES: usize = 16;
const KEYPOINT_BYTES: usize = 21;

impl Features {
    /// Features from keypoints and their row-major descriptors
    /// (`keypoints.len() × dim` values).
    pub fn new(
        keypoints: Vec<Keypoint>,
        descriptors: Vec<f32>,
        dim: usize,
    ) -> Result<Self, FeaturesError> {
        if keypoints.len().checked_mul(dim) != Some(descriptors.len()) {
            return Err(FeaturesError::DescriptorLength {
                keypoints: keypoints.len(),
                dim,
                descriptors: descriptors.len(),
            });
        }
        Ok(Self {
            keypoints,
            descriptors,
            dim,
        })
    }

    /// No features, descriptors of dimension `dim`.
    pub fn empty(dim: usize) -> Self {
        Self {
            keypoints: Vec::new(),
            descriptors: Vec::new(),
            dim,
        }
    }

    /// The keypoints, in a deterministic order (by row, then column, scale
    /// and response).
    pub fn keypoints(&self) -> &[Keypoint] {
        &self.keypoints
    }

    /// All descriptors, row-major: descriptor `i` is
    /// `descriptors()[i * dim .. (i + 1) * dim]`.
    pub fn descriptors(&self) -> &[f32] {
        &self.descriptors
    }

    /// The descriptor of keypoint `index`; `None` when out of range.
    pub fn descriptor(&self, index: usize) -> Option<&[f32]> {
        self.descriptors
            .get(index * self.dim..(index + 1) * self.dim)
    }

    /// Values per descriptor (32, 64 or 128).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of features, `F_i` of docs/design.md §3.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// Whether there are no features.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// The bearing of every keypoint through the camera model, in keypoint
    /// order.
    pub fn bearings(&self, camera: &CameraModel) -> Vec<Bearing> {
        self.keypoints
            .iter()
            .map(|k| camera.pixel_to_bearing(f64::from(k.x_px), f64::from(k.y_px)))
            .collect()
    }

    /// Compact little-endian encoding for the per-image cache: magic `SURF`,
    /// `u32` version, `u32` dim, `u32` count, then per keypoint five `f32`
    /// (x, y, scale, orientation, response) and one byte (Laplacian sign),
    /// then the descriptors as `f32`. The caller adds checksum and file.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out =
            Vec::with_capacity(HEADER_BYTES + self.len() * (KEYPOINT_BYTES + 4 * self.dim));
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        for n in [self.dim, self.len()] {
            out.extend_from_slice(&(n as u32).to_le_bytes());
        }
        for k in &self.keypoints {
            for v in [k.x_px, k.y_px, k.scale, k.orientation_rad, k.response] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.push(u8::from(k.laplacian_positive));
        }
        for v in &self.descriptors {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Decodes [`Features::to_bytes`]' output, checking magic, version,
    /// dimension, exact length and flags.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FeaturesError> {
        if bytes.len() < HEADER_BYTES || &bytes[..4] != MAGIC {
            return Err(FeaturesError::BadMagic {
                found: bytes[..bytes.len().min(4)].to_vec(),
                expected: MAGIC,
            });
        }
        let word = |at: usize| {
            u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let version = word(4);
        if version != FORMAT_VERSION {
            return Err(FeaturesError::UnsupportedVersion {
                found: version,
                expected: FORMAT_VERSION,
            });
        }
        let dim = word(8);
        if ![32, 64, 128].contains(&dim) {
            return Err(FeaturesError::BadDimension { found: dim });
        }
        let count = u64::from(word(12));
        let expected = HEADER_BYTES as u64 + count * (KEYPOINT_BYTES as u64 + 4 * u64::from(dim));
        if bytes.len() as u64 != expected {
            return Err(FeaturesError::EncodedLength {
                found: bytes.len(),
                expected,
            });
        }
        let (count, dim) = (count as usize, dim as usize);
        let float = |at: usize| {
            f32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let mut keypoints = Vec::with_capacity(count);
        for index in 0..count {
            let at = HEADER_BYTES + index * KEYPOINT_BYTES;
            let flag = bytes[at + 20];
            if flag > 1 {
                return Err(FeaturesError::BadFlag { index, found: flag });
            }
            keypoints.push(Keypoint {
                x_px: float(at),
                y_px: float(at + 4),
                scale: float(at + 8),
                orientation_rad: float(at + 12),
                response: float(at + 16),
                laplacian_positive: flag == 1,
            });
        }
        let start = HEADER_BYTES + count * KEYPOINT_BYTES;
        let descriptors = (0..count * dim).map(|i| float(start + 4 * i)).collect();
        Self::new(keypoints, descriptors, dim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Features {
        let keypoints = vec![
            Keypoint {
                x_px: 1.5,
                y_px: -0.25,
                scale: 2.0,
                orientation_rad: 0.5,
                response: 1e-3,
                laplacian_positive: true,
            },
            Keypoint {
                x_px: 1023.75,
                y_px: 100.0,
                scale: 13.2,
                orientation_rad: -3.0,
                response: 0.25,
                laplacian_positive: false,
            },
        ];
        let descriptors = (0..64).map(|i| i as f32 / 64.0).collect();
        Features::new(keypoints, descriptors, 32).expect("2 × 32 values")
    }

    #[test]
    fn encoding_round_trips_and_has_the_documented_length() {
        let f = sample();
        let bytes = f.to_bytes();
        assert_eq!(bytes.len(), 16 + 2 * (21 + 128));
        assert_eq!(&bytes[..4], b"SURF");
        assert_eq!(Features::from_bytes(&bytes), Ok(f));
        let empty = Features::empty(64);
        assert_eq!(Features::from_bytes(&empty.to_bytes()), Ok(empty));
    }

    #[test]
    fn decoding_refuses_damaged_input() {
        let bytes = sample().to_bytes();
        assert!(matches!(
            Features::from_bytes(&bytes[..bytes.len() - 1]),
            Err(FeaturesError::EncodedLength { expected: 314, .. })
        ));
        let mut extra = bytes.clone();
        extra.push(0);
        assert!(matches!(
            Features::from_bytes(&extra),
            Err(FeaturesError::EncodedLength { .. })
        ));
        assert!(matches!(
            Features::from_bytes(b"SUR"),
            Err(FeaturesError::BadMagic { .. })
        ));
        let mut v = bytes.clone();
        v[4] = 2;
        assert_eq!(
            Features::from_bytes(&v),
            Err(FeaturesError::UnsupportedVersion {
                found: 2,
                expected: 1
            })
        );
        let mut d = bytes.clone();
        d[8] = 33;
        assert_eq!(
            Features::from_bytes(&d),
            Err(FeaturesError::BadDimension { found: 33 })
        );
        let mut flag = bytes.clone();
        flag[16 + 20] = 7;
        assert_eq!(
            Features::from_bytes(&flag),
            Err(FeaturesError::BadFlag { index: 0, found: 7 })
        );
    }

    #[test]
    fn mismatched_descriptors_are_refused() {
        assert!(matches!(
            Features::new(sample().keypoints().to_vec(), vec![0.0; 63], 32),
            Err(FeaturesError::DescriptorLength {
                descriptors: 63,
                ..
            })
        ));
    }

    #[test]
    fn bearings_follow_the_camera_model() {
        // Centred 1024-column panorama: column 512 looks forward (azimuth 0),
        // column 256 looks left (+π/2, azimuth falls with the column).
        let camera = CameraModel::Equirectangular(
            dataset::Equirectangular::centred(1024, 256, 0.5, -0.5).expect("valid camera"),
        );
        let mk = |x_px: f32, y_px: f32| Keypoint {
            x_px,
            y_px,
            scale: 2.0,
            orientation_rad: 0.0,
            response: 1.0,
            laplacian_positive: false,
        };
        let f = Features::new(vec![mk(512.0, 127.5), mk(256.0, 127.5)], vec![0.0; 64], 32)
            .expect("sizes");
        let b = f.bearings(&camera);
        assert!(b[0].azimuth_rad().abs() < 1e-9 && b[0].elevation_rad().abs() < 1e-9);
        assert!((b[1].azimuth_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }
}
