//! Integer binning of angles, keypoints, correspondences and poses
//! (docs/design.md §4.3): `bin(α) = ⌊(α mod 2π) / w⌋` with `w = 2π / N`.
//!
//! The same arithmetic serves training and test time. It is split into a
//! per-keypoint step ([`LutBinning::keypoint`], once per image) and a
//! per-correspondence step ([`LutBinning::correspondence`], one `atan2` per
//! correspondence), so that the per-pair vote over N² poses needs no
//! trigonometry at all.

use std::f64::consts::TAU;

use dataset::{Bearing, BearingPair, RelativePose};

use crate::{LutConfig, LutError, ZDefinition};

/// The binning of one LUT configuration: N and the z definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LutBinning {
    n_bins: u16,
    z_definition: ZDefinition,
}

/// One keypoint's share of a correspondence's bins, computed once per image.
#[derive(Clone, Copy, Debug, PartialEq)]
///
/// Made only by [`LutBinning::keypoint`], so its elevation term is never NaN.
pub struct KeypointBin {
    azimuth_bin: u16,
    elevation_term: f64,
}

impl KeypointBin {
    /// `A = bin(a)` of the keypoint's azimuth, in `0..N`.
    pub fn azimuth_bin(&self) -> u16 {
        self.azimuth_bin
    }

    /// The elevation's input to z: `tan e` for
    /// [`ZDefinition::TanElevationAtan2`], `e` (radians) for
    /// [`ZDefinition::ElevationAtan2`].
    pub fn elevation_term(&self) -> f64 {
        self.elevation_term
    }
}

/// One correspondence reduced to its three integer bins `(A_i, A_j, Z)`
/// (docs/design.md §4.3). Plain data: the bins must be below the N of the table they
/// are used with, which every consumer checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BinnedCorrespondence {
    /// `A_i = bin(a_i)`, the azimuth bin in image i.
    pub a_i: u16,
    /// `A_j = bin(a_j)`, the azimuth bin in image j.
    pub a_j: u16,
    /// `Z = bin(z)`, e.g. `z = atan2(tan e_i, tan e_j)`.
    pub z: u16,
}

/// A pose bin `(Θ, Φ) = (bin(θ), bin(φ))` of the N × N pose grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PoseBin {
    /// `Θ = bin(θ)`, in `0..N`.
    pub theta_bin: u16,
    /// `Φ = bin(φ)`, in `0..N`.
    pub phi_bin: u16,
}

impl LutBinning {
    /// The binning of a configuration (validated here).
    pub fn new(config: &LutConfig) -> Result<Self, LutError> {
        config.validate()?;
        Ok(Self {
            n_bins: config.n_bins,
            z_definition: config.z_definition,
        })
    }

    /// N, the number of bins per axis.
    pub fn n_bins(&self) -> u16 {
        self.n_bins
    }

    /// The z definition.
    pub fn z_definition(&self) -> ZDefinition {
        self.z_definition
    }

    /// The bin width `w = 2π / N`, radians.
    pub fn bin_width_rad(&self) -> f64 {
        TAU / f64::from(self.n_bins)
    }

    /// `bin(α) = ⌊(α mod 2π) / w⌋` (docs/design.md §4.3); `None` for a non-finite angle.
    ///
    /// `rem_euclid` can round a tiny negative angle up to 2π itself, and the
    /// division can round up to N; both belong to the last bin, so the result
    /// is clamped to `N − 1`.
    pub fn bin_angle(&self, angle_rad: f64) -> Option<u16> {
        if !angle_rad.is_finite() {
            return None;
        }
        let bin = (angle_rad.rem_euclid(TAU) / self.bin_width_rad()).floor();
        // `bin` is in [0, N] and N ≤ 256, so the cast is exact.
        Some((bin as u16).min(self.n_bins - 1))
    }

    /// The centre `(bin + ½) w` of a bin, wrapped to `[-π, π)`, radians.
    pub fn bin_centre_rad(&self, bin: u16) -> f64 {
        dataset::wrap_angle((f64::from(bin) + 0.5) * self.bin_width_rad())
    }

    /// The per-keypoint part of the binning: the azimuth bin and the
    /// elevation's input to z.
    pub fn keypoint(&self, bearing: &Bearing) -> Result<KeypointBin, LutError> {
        let azimuth_rad = bearing.azimuth_rad();
        let azimuth_bin = self
            .bin_angle(azimuth_rad)
            .ok_or(LutError::NonFiniteAngle {
                what: "azimuth",
                value_rad: azimuth_rad,
            })?;
        let elevation_rad = bearing.elevation_rad();
        if !elevation_rad.is_finite() {
            return Err(LutError::NonFiniteAngle {
                what: "elevation",
                value_rad: elevation_rad,
            });
        }
        let elevation_term = match self.z_definition {
            ZDefinition::TanElevationAtan2 => elevation_rad.tan(),
            ZDefinition::ElevationAtan2 => elevation_rad,
        };
        Ok(KeypointBin {
            azimuth_bin,
            elevation_term,
        })
    }

    /// Combines two keypoints' bins into a correspondence's `(A_i, A_j, Z)`
    /// with `Z = bin(atan2(term_i, term_j))`. The swapped correspondence of
    /// the reverse pair (j, i) is `correspondence(in_j, in_i)`.
    ///
    /// Both keypoints must come from this binning.
    pub fn correspondence(&self, in_i: &KeypointBin, in_j: &KeypointBin) -> BinnedCorrespondence {
        let z_rad = in_i.elevation_term.atan2(in_j.elevation_term);
        BinnedCorrespondence {
            a_i: in_i.azimuth_bin,
            a_j: in_j.azimuth_bin,
            z: self
                .bin_angle(z_rad)
                .expect("atan2 of two non-NaN terms (made by `keypoint`) is finite"),
        }
    }

    /// Bins one bearing pair: `keypoint` on both bearings, then `correspondence`.
    pub fn bin_pair(&self, pair: &BearingPair) -> Result<BinnedCorrespondence, LutError> {
        Ok(self.correspondence(&self.keypoint(&pair.in_i)?, &self.keypoint(&pair.in_j)?))
    }

    /// The pose bin `(bin(θ), bin(φ))` of a relative pose.
    pub fn pose_bin(&self, pose: &RelativePose) -> Result<PoseBin, LutError> {
        let theta_bin = self
            .bin_angle(pose.theta_rad)
            .ok_or(LutError::NonFiniteAngle {
                what: "theta",
                value_rad: pose.theta_rad,
            })?;
        let phi_bin = self
            .bin_angle(pose.phi_rad)
            .ok_or(LutError::NonFiniteAngle {
                what: "phi",
                value_rad: pose.phi_rad,
            })?;
        Ok(PoseBin { theta_bin, phi_bin })
    }

    /// The pose at the centre of a pose bin.
    pub fn pose_bin_centre(&self, bin: PoseBin) -> RelativePose {
        RelativePose::new(
            self.bin_centre_rad(bin.theta_bin),
            self.bin_centre_rad(bin.phi_bin),
        )
    }

    /// Checks that every correspondence's bins are below N.
    pub(crate) fn check_bins(
        &self,
        correspondences: &[BinnedCorrespondence],
    ) -> Result<(), LutError> {
        check_bins_below(self.n_bins, correspondences)
    }
}

/// Checks that every correspondence's bins are below `n`.
pub(crate) fn check_bins_below(
    n: u16,
    correspondences: &[BinnedCorrespondence],
) -> Result<(), LutError> {
    match correspondences
        .iter()
        .position(|c| c.a_i >= n || c.a_j >= n || c.z >= n)
    {
        None => Ok(()),
        Some(index) => {
            let c = correspondences[index];
            Err(LutError::BinOutOfRange {
                index,
                a_i: c.a_i,
                a_j: c.a_j,
                z: c.z,
                n_bins: n,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, PI};

    use super::*;

    fn binning(n_bins: u16) -> LutBinning {
        LutBinning::new(&LutConfig {
            n_bins,
            ..LutConfig::default()
        })
        .expect("valid config")
    }

    #[test]
    fn bin_angle_by_hand() {
        let b = binning(16);
        let w = TAU / 16.0;
        assert_eq!(b.bin_angle(0.0), Some(0));
        assert_eq!(b.bin_angle(0.5 * w), Some(0));
        assert_eq!(b.bin_angle(3.0 * w + 1e-9), Some(3));
        assert_eq!(b.bin_angle(3.0 * w - 1e-9), Some(2));
        assert_eq!(b.bin_angle(PI), Some(8));
        assert_eq!(b.bin_angle(-PI), Some(8), "-π ≡ π");
        assert_eq!(b.bin_angle(-1e-9), Some(15), "just below 0 is the last bin");
        assert_eq!(
            b.bin_angle(-1e-300),
            Some(15),
            "rem_euclid rounds to 2π: clamped"
        );
        assert_eq!(b.bin_angle(TAU - 1e-12), Some(15));
        assert_eq!(b.bin_angle(TAU), Some(0));
        assert_eq!(b.bin_angle(-FRAC_PI_2), Some(12));
        assert_eq!(b.bin_angle(5.0 * TAU + w * 1.5), Some(1));
        assert_eq!(b.bin_angle(f64::NAN), None);
        assert_eq!(b.bin_angle(f64::INFINITY), None);
    }

    #[test]
    fn bin_centres_lie_inside_their_bins() {
        let b = binning(128);
        for bin in 0..128 {
            assert_eq!(b.bin_angle(b.bin_centre_rad(bin)), Some(bin));
        }
        assert!((binning(4).bin_centre_rad(0) - PI / 4.0).abs() < 1e-15);
        assert!((binning(4).bin_centre_rad(3) + PI / 4.0).abs() < 1e-15);
    }

    #[test]
    fn correspondence_bins_by_hand() {
        let b = binning(8);
        // a_i = 100°, e_i = 20°; a_j = -30°, e_j = 20°: z = atan2(t, t) = 45°.
        let pair = BearingPair {
            in_i: Bearing::from_angles(100f64.to_radians(), 20f64.to_radians()),
            in_j: Bearing::from_angles(-30f64.to_radians(), 20f64.to_radians()),
        };
        let c = b.bin_pair(&pair).expect("finite");
        // 100° / 45° = 2.2 → 2; 330° / 45° = 7.3 → 7; 45° sits on the edge of
        // bins 0 and 1, atan2 rounds it to either side, so test a clear case too.
        assert_eq!((c.a_i, c.a_j), (2, 7));
        assert!(c.z == 0 || c.z == 1);
        // e_i = 10°, e_j = -30°: z = atan2(tan 10°, -tan 30°) ≈ 163°: bin 3.
        let pair = BearingPair {
            in_i: Bearing::from_angles(0.0, 10f64.to_radians()),
            in_j: Bearing::from_angles(0.0, -30f64.to_radians()),
        };
        assert_eq!(b.bin_pair(&pair).expect("finite").z, 3);
        let elevation = binning(8);
        let elevation = LutBinning {
            z_definition: ZDefinition::ElevationAtan2,
            ..elevation
        };
        // atan2(10°, -30°) ≈ 161.6°: bin 3 too, and atan2(-10°, -30°) ≈ -161.6° → bin 4.
        let kp_i = elevation
            .keypoint(&Bearing::from_angles(0.0, -10f64.to_radians()))
            .expect("finite");
        assert!((kp_i.elevation_term + 10f64.to_radians()).abs() < 1e-12);
        let kp_j = elevation
            .keypoint(&Bearing::from_angles(0.0, -30f64.to_radians()))
            .expect("finite");
        assert_eq!(elevation.correspondence(&kp_i, &kp_j).z, 4);
    }

    #[test]
    fn pose_bins_and_out_of_range_bins() {
        let b = binning(16);
        let pose = RelativePose::new(-0.1, 2.0);
        // -0.1 rad → 2π - 0.1 = 6.183 / 0.3927 = 15.7 → 15; 2.0 / 0.3927 = 5.09 → 5.
        assert_eq!(
            b.pose_bin(&pose),
            Ok(PoseBin {
                theta_bin: 15,
                phi_bin: 5
            })
        );
        let centre = b.pose_bin_centre(PoseBin {
            theta_bin: 15,
            phi_bin: 5,
        });
        assert!((centre.theta_rad + 0.5 * TAU / 16.0).abs() < 1e-12);
        assert!(
            b.pose_bin(&RelativePose {
                theta_rad: f64::NAN,
                phi_rad: 0.0
            })
            .is_err()
        );
        let ok = BinnedCorrespondence {
            a_i: 15,
            a_j: 0,
            z: 3,
        };
        let bad = BinnedCorrespondence {
            a_i: 1,
            a_j: 2,
            z: 16,
        };
        assert_eq!(b.check_bins(&[ok, ok]), Ok(()));
        assert_eq!(
            b.check_bins(&[ok, bad]),
            Err(LutError::BinOutOfRange {
                index: 1,
                a_i: 1,
                a_j: 2,
                z: 16,
                n_bins: 16
            })
        );
    }
}
