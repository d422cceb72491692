//! `LutConfig`: the LUT measure's configuration (docs/design.md §4.3).

use serde::{Deserialize, Serialize};

use crate::LutError;

/// Largest supported number of bins per axis. The table holds `N³` 8-bit levels
/// and `N³` 64-bit counts, so N = 256 already needs 144 MiB.
pub const MAX_BINS: u16 = 256;

/// How the third table coordinate `z` is computed from the two elevations.
///
/// Serialised as a snake-case string, e.g. `z_definition = "tan_elevation_atan2"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZDefinition {
    /// `z = atan2(tan e_i, tan e_j)` (docs/design.md §2, the default): with it the planar
    /// epipolar constraint reads `cos z · sin x − sin z · sin y = 0` exactly.
    #[default]
    TanElevationAtan2,
    /// `z = atan2(e_i, e_j)`: the elevations themselves instead of their
    /// tangents. Equal to the default to first order near the horizon; an
    /// option for comparison, not the design's choice (docs/design.md §2).
    ElevationAtan2,
}

impl ZDefinition {
    /// The tag stored in the table file.
    pub(crate) fn tag(self) -> u32 {
        match self {
            ZDefinition::TanElevationAtan2 => 1,
            ZDefinition::ElevationAtan2 => 2,
        }
    }

    /// The definition stored under `tag`, if any.
    pub(crate) fn from_tag(tag: u32) -> Option<Self> {
        match tag {
            1 => Some(ZDefinition::TanElevationAtan2),
            2 => Some(ZDefinition::ElevationAtan2),
            _ => None,
        }
    }
}

/// Configuration of the LUT measure (docs/design.md §4.3). `LUT128` is the default;
/// `LUT16` is `n_bins = 16`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LutConfig {
    /// Number of bins N per axis, over the full circle, for the table axes
    /// (x, y, z) and the pose grid (θ, φ) alike; bin width `2π/N`.
    /// Range 2..=256. Default 128.
    pub n_bins: u16,
    /// Additive smoothing α of the histogram, in counts per bin:
    /// `h = (count + α) / Σ(count + α)`. Finite and > 0. Default 1.0.
    pub alpha: f64,
    /// Training pairs whose baseline is below this are skipped, metres.
    /// Finite and ≥ 0. Default 0.1.
    pub min_baseline_m: f64,
    /// Definition of the z coordinate. Default `tan_elevation_atan2`.
    pub z_definition: ZDefinition,
    /// Not in the chapter: the standard deviation of a Gaussian kernel
    /// that smooths the training counts over neighbouring cells (circular
    /// in x, y and z) before α is added, radians, in `[0, π/4]`; 0 (the
    /// default, the chapter's table) smooths nothing. A kernel density
    /// estimate: a fine table (N = 128, a few counts per cell) trades
    /// resolution for less noise, the same width for every N.
    pub kernel_rad: f64,
}

impl Default for LutConfig {
    fn default() -> Self {
        Self {
            n_bins: 128,
            alpha: 1.0,
            min_baseline_m: 0.1,
            z_definition: ZDefinition::TanElevationAtan2,
            kernel_rad: 0.0,
        }
    }
}

impl LutConfig {
    /// The `LUT16` preset: the default with 16 bins.
    pub fn lut16() -> Self {
        Self {
            n_bins: 16,
            ..Self::default()
        }
    }

    /// The first field in which two configurations differ, with both
    /// values printed: `(field, self's, other's)`.
    pub(crate) fn first_difference(
        &self,
        other: &LutConfig,
    ) -> Option<(&'static str, String, String)> {
        let differ = |field, a: String, b: String| Some((field, a, b));
        if self.n_bins != other.n_bins {
            return differ("n_bins", self.n_bins.to_string(), other.n_bins.to_string());
        }
        if self.alpha.to_bits() != other.alpha.to_bits() {
            return differ("alpha", self.alpha.to_string(), other.alpha.to_string());
        }
        if self.min_baseline_m.to_bits() != other.min_baseline_m.to_bits() {
            return differ(
                "min_baseline_m",
                self.min_baseline_m.to_string(),
                other.min_baseline_m.to_string(),
            );
        }
        if self.z_definition != other.z_definition {
            return differ(
                "z_definition",
                format!("{:?}", self.z_definition),
                format!("{:?}", other.z_definition),
            );
        }
        if self.kernel_rad.to_bits() != other.kernel_rad.to_bits() {
            return differ(
                "kernel_rad",
                self.kernel_rad.to_string(),
                other.kernel_rad.to_string(),
            );
        }
        None
    }

    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), LutError> {
        if !(2..=MAX_BINS).contains(&self.n_bins) {
            return Err(LutError::InvalidConfig {
                field: "n_bins",
                value: self.n_bins.to_string(),
                expected: "2..=256",
            });
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(LutError::InvalidConfig {
                field: "alpha",
                value: self.alpha.to_string(),
                expected: "a finite count > 0",
            });
        }
        if !(self.kernel_rad >= 0.0 && self.kernel_rad <= std::f64::consts::FRAC_PI_4) {
            return Err(LutError::InvalidConfig {
                field: "kernel_rad",
                value: self.kernel_rad.to_string(),
                expected: "an angle in [0, π/4] rad",
            });
        }
        if !(self.min_baseline_m.is_finite() && self.min_baseline_m >= 0.0) {
            return Err(LutError::InvalidConfig {
                field: "min_baseline_m",
                value: self.min_baseline_m.to_string(),
                expected: "a finite distance >= 0 m",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_lut128_and_valid() {
        let config = LutConfig::default();
        assert_eq!(config.n_bins, 128);
        assert_eq!(config.alpha, 1.0);
        assert_eq!(config.min_baseline_m, 0.1);
        assert_eq!(config.z_definition, ZDefinition::TanElevationAtan2);
        assert_eq!(config.kernel_rad, 0.0);
        assert_eq!(config.validate(), Ok(()));
        assert_eq!(LutConfig::lut16().validate(), Ok(()));
    }

    #[test]
    fn validate_names_the_field() {
        let field_of = |config: LutConfig| match config.validate() {
            Err(LutError::InvalidConfig { field, .. }) => field,
            other => panic!("expected InvalidConfig, got {other:?}"),
        };
        let base = LutConfig::default();
        assert_eq!(field_of(LutConfig { n_bins: 1, ..base }), "n_bins");
        assert_eq!(
            field_of(LutConfig {
                n_bins: 257,
                ..base
            }),
            "n_bins"
        );
        assert_eq!(field_of(LutConfig { alpha: 0.0, ..base }), "alpha");
        assert_eq!(
            field_of(LutConfig {
                alpha: f64::NAN,
                ..base
            }),
            "alpha"
        );
        assert_eq!(
            field_of(LutConfig {
                min_baseline_m: -0.1,
                ..base
            }),
            "min_baseline_m"
        );
        assert_eq!(
            field_of(LutConfig {
                kernel_rad: 1.0,
                ..base
            }),
            "kernel_rad"
        );
    }

    #[test]
    fn toml_round_trip_and_unknown_fields() {
        let config: LutConfig = toml::from_str("n_bins = 16\nz_definition = \"elevation_atan2\"\n")
            .expect("valid TOML");
        assert_eq!(config.n_bins, 16);
        assert_eq!(config.alpha, 1.0, "missing fields take their defaults");
        assert_eq!(config.z_definition, ZDefinition::ElevationAtan2);
        assert!(toml::from_str::<LutConfig>("bins = 16\n").is_err());
        let text = toml::to_string(&LutConfig::default()).expect("serialisable");
        assert_eq!(
            toml::from_str::<LutConfig>(&text).expect("round trip"),
            LutConfig::default()
        );
    }

    #[test]
    fn z_definition_tags_round_trip() {
        for z in [ZDefinition::TanElevationAtan2, ZDefinition::ElevationAtan2] {
            assert_eq!(ZDefinition::from_tag(z.tag()), Some(z));
        }
        assert_eq!(ZDefinition::from_tag(0), None);
    }
}
