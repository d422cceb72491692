//! Configuration of the detector and descriptor.

use serde::{Deserialize, Serialize};

use crate::FeaturesError;

/// Which SURF descriptor to compute (docs/design.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DescriptorKind {
    /// 2×2 sub-regions × 8 values: Σdx and Σ|dx| split by the sign of dy, Σdy
    /// and Σ|dy| split by the sign of dx (SURF's "extended" layout on a
    /// coarser grid). The chapter's descriptor and the default.
    #[default]
    Surf32,
    /// The standard descriptor: 4×4 sub-regions × (Σdx, Σdy, Σ|dx|, Σ|dy|).
    Surf64,
    /// The extended descriptor: 4×4 sub-regions × the 8 split sums of `Surf32`.
    Surf128,
}

impl DescriptorKind {
    /// Number of values in one descriptor.
    pub fn dim(self) -> usize {
        match self {
            DescriptorKind::Surf32 => 32,
            DescriptorKind::Surf64 => 64,
            DescriptorKind::Surf128 => 128,
        }
    }

    /// Sub-regions per side of the 20s window.
    pub(crate) fn subregions(self) -> usize {
        match self {
            DescriptorKind::Surf32 => 2,
            DescriptorKind::Surf64 | DescriptorKind::Surf128 => 4,
        }
    }

    /// Whether sums are split by the sign of the other response.
    pub(crate) fn split(self) -> bool {
        !matches!(self, DescriptorKind::Surf64)
    }
}

/// Parameters of SURF extraction.
///
/// Filter sizes follow Bay et al. 2008, §4.1: in octave `o` (0-based) layer
/// `i` (0-based) uses the box filter of side `3 · (2^(o+1) · (i + 1) + 1)`
/// pixels: 9, 15, 21, 27 in the first octave, 15, 27, 39, 51 in the second,
/// 27, 51, 75, 99 in the third, and so on. The sampling step is
/// `initial_step · 2^o`. The detector scale is `σ = 1.2 · L / 9`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfConfig {
    /// Minimum determinant of the approximated Hessian for a keypoint, with
    /// intensities scaled to [0, 1] and box responses divided by the filter
    /// area (`L²`). Unitless; must be finite and ≥ 0. Default 0.0004
    /// (OpenSURF's default, in the same units; OpenCV's `hessianThreshold`
    /// works on 0..255 intensities, so OpenCV's 100 is about 0.0015 here).
    pub hessian_threshold: f32,
    /// Number of octaves, 1..=6. Default 4 (the paper's).
    pub octaves: u32,
    /// Layers per octave in which maxima are searched, 1..=6; each octave has
    /// `intervals + 2` filters. Default 2 (the paper's four filters per octave).
    pub intervals: u32,
    /// Sampling step of the first octave in pixels, 1..=8; it doubles with
    /// every octave. Default 1. Rolling a panorama by k columns reproduces
    /// its features exactly only when k and the width are multiples of the
    /// coarsest step `initial_step · 2^(octaves−1)`.
    pub initial_step: u32,
    /// Upright SURF (no orientation; image "up" is stable because the camera
    /// axis is vertical, docs/design.md §3). Default true. False: oriented SURF.
    pub upright: bool,
    /// Descriptor variant. Default `surf32`.
    pub descriptor: DescriptorKind,
}

impl Default for SurfConfig {
    fn default() -> Self {
        Self {
            hessian_threshold: 0.0004,
            octaves: 4,
            intervals: 2,
            initial_step: 1,
            upright: true,
            descriptor: DescriptorKind::Surf32,
        }
    }
}

impl SurfConfig {
    /// Checks every field's range; the error names the offending field.
    pub fn validate(&self) -> Result<(), FeaturesError> {
        if !(self.hessian_threshold.is_finite() && self.hessian_threshold >= 0.0) {
            return Err(FeaturesError::InvalidConfig {
                field: "hessian_threshold",
                value: self.hessian_threshold.to_string(),
                expected: "a finite value >= 0",
            });
        }
        let ranges: [(&'static str, u32, &'static str, u32, u32); 3] = [
            ("octaves", self.octaves, "1..=6", 1, 6),
            ("intervals", self.intervals, "1..=6", 1, 6),
            ("initial_step", self.initial_step, "1..=8", 1, 8),
        ];
        for (field, value, expected, lo, hi) in ranges {
            if !(lo..=hi).contains(&value) {
                return Err(FeaturesError::InvalidConfig {
                    field,
                    value: value.to_string(),
                    expected,
                });
            }
        }
        Ok(())
    }

    /// Side in pixels of the box filter of layer `layer` in octave `octave`
    /// (both 0-based): `3 · (2^(octave+1) · (layer + 1) + 1)` (Bay et al. §4.1).
    pub fn filter_size(&self, octave: u32, layer: u32) -> usize {
        3 * ((2usize << octave) * (layer as usize + 1) + 1)
    }

    /// Sampling step in pixels of octave `octave` (0-based).
    pub fn step(&self, octave: u32) -> usize {
        (self.initial_step as usize) << octave
    }

    /// The largest filter side used.
    pub(crate) fn largest_filter(&self) -> usize {
        self.filter_size(self.octaves - 1, self.intervals + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filter_sizes_are_the_papers() {
        let c = SurfConfig::default();
        let sizes: Vec<Vec<usize>> = (0..4)
            .map(|o| (0..4).map(|i| c.filter_size(o, i)).collect())
            .collect();
        assert_eq!(
            sizes,
            vec![
                vec![9, 15, 21, 27],
                vec![15, 27, 39, 51],
                vec![27, 51, 75, 99],
                vec![51, 99, 147, 195]
            ]
        );
        assert_eq!((0..4).map(|o| c.step(o)).collect::<Vec<_>>(), [1, 2, 4, 8]);
    }

    #[test]
    fn validate_names_the_field() {
        let bad = SurfConfig {
            octaves: 0,
            ..SurfConfig::default()
        };
        match bad.validate() {
            Err(FeaturesError::InvalidConfig { field, .. }) => assert_eq!(field, "octaves"),
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
        let bad = SurfConfig {
            hessian_threshold: f32::NAN,
            ..SurfConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(FeaturesError::InvalidConfig {
                field: "hessian_threshold",
                ..
            })
        ));
        let bad = SurfConfig {
            initial_step: 9,
            ..SurfConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(FeaturesError::InvalidConfig {
                field: "initial_step",
                ..
            })
        ));
        assert_eq!(SurfConfig::default().validate(), Ok(()));
    }

    #[test]
    fn config_reads_partial_json_and_refuses_unknown_fields() {
        let c: SurfConfig =
            serde_json::from_str(r#"{"descriptor": "surf64", "upright": false}"#).expect("valid");
        assert_eq!(c.descriptor, DescriptorKind::Surf64);
        assert!(!c.upright);
        assert_eq!(c.octaves, 4);
        assert!(serde_json::from_str::<SurfConfig>(r#"{"octave": 3}"#).is_err());
    }
}
