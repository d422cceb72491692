//! The stage's configuration.

use serde::{Deserialize, Serialize};

use crate::FabmapError;
use crate::inference::{BayesModel, DetectorModel, FabmapVersion};
use crate::vocabulary::VocabularyConfig;

/// FAB-MAP settings; the defaults are openFABMAP's as used for the
/// reference fixtures (docs/design.md §4.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FabmapConfig {
    /// `fabmap2` (inverted index, new place from the training images) or
    /// `fabmap1` (full evaluation, mean-field new place). Default `fabmap2`.
    pub version: FabmapVersion,
    /// `chow_liu` (words conditioned on their tree parent) or `naive`
    /// (independent words). Default `chow_liu`.
    pub model: BayesModel,
    /// Detector model P(z = 1 | e = 1), a probability. Default 0.39.
    pub p_z_given_e: f64,
    /// Detector model P(z = 1 | e = 0), a probability. Default 0.0.
    pub p_z_given_not_e: f64,
    /// Chow-Liu pairs scoring below this (nats) are dropped. Default 0.0005.
    pub lower_info_bound: f64,
    /// How the vocabulary is learnt. Default k-means, k = 2000.
    pub vocabulary: VocabularyConfig,
    /// Seed of every random choice (k-means++ initialisation). Default 20240611.
    pub seed: u64,
}

impl Default for FabmapConfig {
    fn default() -> Self {
        Self {
            version: FabmapVersion::Fabmap2,
            model: BayesModel::ChowLiu,
            p_z_given_e: 0.39,
            p_z_given_not_e: 0.0,
            lower_info_bound: 0.0005,
            vocabulary: VocabularyConfig::default(),
            seed: 20240611,
        }
    }
}

impl FabmapConfig {
    /// Error naming the field if a value is out of range.
    pub fn validate(&self) -> Result<(), FabmapError> {
        for (field, value) in [
            ("p_z_given_e", self.p_z_given_e),
            ("p_z_given_not_e", self.p_z_given_not_e),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(FabmapError::InvalidConfig {
                    field,
                    value: value.to_string(),
                    expected: "a probability in [0, 1]",
                });
            }
        }
        if self.p_z_given_e <= self.p_z_given_not_e {
            return Err(FabmapError::InvalidConfig {
                field: "p_z_given_e",
                value: self.p_z_given_e.to_string(),
                expected: "greater than p_z_given_not_e (a word must be evidence for its generator)",
            });
        }
        if !(self.lower_info_bound.is_finite() && self.lower_info_bound >= 0.0) {
            return Err(FabmapError::InvalidConfig {
                field: "lower_info_bound",
                value: self.lower_info_bound.to_string(),
                expected: "a finite value >= 0",
            });
        }
        self.vocabulary.validate()
    }

    /// The detector model of these settings.
    pub fn detector(&self) -> DetectorModel {
        DetectorModel {
            p_z_given_e: self.p_z_given_e,
            p_z_given_not_e: self.p_z_given_not_e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_out_of_range_names_field() {
        assert!(FabmapConfig::default().validate().is_ok());
        let bad = FabmapConfig {
            p_z_given_e: 1.5,
            ..FabmapConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(FabmapError::InvalidConfig {
                field: "p_z_given_e",
                ..
            })
        ));
        let bad = FabmapConfig {
            lower_info_bound: -1.0,
            ..FabmapConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(FabmapError::InvalidConfig {
                field: "lower_info_bound",
                ..
            })
        ));
        let bad = FabmapConfig {
            vocabulary: VocabularyConfig::KMeans {
                k: 0,
                max_iterations: 10,
                tolerance: 0.0,
            },
            ..FabmapConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(FabmapError::InvalidConfig {
                field: "vocabulary.k",
                ..
            })
        ));
    }

    #[test]
    fn toml_with_tagged_choices() {
        let config: FabmapConfig = toml::from_str(
            "version = \"fabmap1\"\nmodel = \"naive\"\n[vocabulary]\nmethod = \"kmeans\"\nk = 500\n",
        )
        .expect("valid TOML");
        assert_eq!(config.version, FabmapVersion::Fabmap1);
        assert_eq!(config.model, BayesModel::Naive);
        assert_eq!(
            config.vocabulary,
            VocabularyConfig::KMeans {
                k: 500,
                max_iterations: 100,
                tolerance: 1e-4
            }
        );
        assert_eq!(config.p_z_given_e, 0.39);
        let sequential: FabmapConfig =
            toml::from_str("[vocabulary]\nmethod = \"modified_sequential\"\n").expect("valid TOML");
        assert_eq!(
            sequential.vocabulary,
            VocabularyConfig::ModifiedSequential {
                cluster_radius: 0.45
            }
        );
        assert!(toml::from_str::<FabmapConfig>("pz_ge = 0.39\n").is_err());
        assert!(
            toml::from_str::<FabmapConfig>("[vocabulary]\nmethod = \"kmeans\"\nkk = 3\n").is_err()
        );
        assert!(toml::from_str::<FabmapConfig>("version = \"fabmap3\"\n").is_err());
    }
}
