//! [`MetricsConfig`]: the evaluation's parameters.

use serde::{Deserialize, Serialize};

use crate::{LinkIntensity, MetricsError, scaled_k};

/// The most bootstrap replicates a run may ask for (each holds one onset
/// per measure; 100 000 already fixes a 95 % interval's ends to a pair).
pub const MAX_BOOTSTRAP_REPLICATES: u32 = 100_000;

/// How K, the number of top-ranked pairs of the confusion matrix and the
/// connectivity graph, is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TopK {
    /// Scale the chapter's K with the number of evaluated pairs
    /// ([`scaled_k`]).
    Scaled {
        /// The chapter's K (30 000 for the pairwise measures, Table 4.1).
        k_chapter: usize,
        /// The chapter's number of evaluated pairs (13·10⁵, §4.4.2).
        pairs_chapter: usize,
    },
    /// A fixed K.
    Fixed {
        /// K, in pairs.
        k: usize,
    },
}

impl Default for TopK {
    fn default() -> Self {
        TopK::Scaled {
            k_chapter: 30_000,
            pairs_chapter: 1_300_000,
        }
    }
}

impl TopK {
    /// K for a run with `pairs` evaluated pairs.
    pub fn resolve(&self, pairs: usize) -> Result<usize, MetricsError> {
        match *self {
            TopK::Scaled {
                k_chapter,
                pairs_chapter,
            } => scaled_k(k_chapter, pairs_chapter, pairs),
            TopK::Fixed { k } => Ok(k),
        }
    }
}

/// Parameters of the evaluation (docs/design.md §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// K of the top-K confusion matrix and links. Default: scaled from the
    /// chapter's 30 000 of 1 300 000 pairs.
    pub top_k: TopK,
    /// Intensity of the connectivity-graph links. Default: `score` (the
    /// chapter's).
    pub link_intensity: LinkIntensity,
    /// Bootstrap replicates of the onset interval, count. Default: 1000.
    pub bootstrap_replicates: u32,
    /// Coverage of the onset interval, fraction in (0, 1). Default: 0.95.
    pub confidence: f64,
    /// Seed of the bootstrap. Default: 20_240_408.
    pub seed: u64,
    /// A pose is correct when `|wrap(θ̂ − θ_gt)|` is below this, radians
    /// (chapter §4.4.1); the caller passes it to [`crate::pose_success`]
    /// when filling [`crate::ScoredPair::pose_correct`]. Default: 0.5.
    pub pose_success_threshold_rad: f64,
    /// Recall limit of the zoomed ROC (Fig. 4.5(b)), fraction. Default: 0.10.
    pub zoom_recall_max: f64,
    /// False-alarm-rate limit of the zoomed ROC (Fig. 4.5(b)), fraction.
    /// Default: 0.0003.
    pub zoom_false_alarm_rate_max: f64,
    /// Recall at which the false-alarm rate is reported (docs/design.md §6), fraction.
    /// Default: 0.07.
    pub report_at_recall: f64,
    /// False-alarm rate at which the recall is reported, fraction. Default:
    /// 0.0003 (the zoom's edge).
    pub report_at_false_alarm_rate: f64,
    /// Not in the chapter: two images show the **same place** when they are
    /// in the same home and their cameras are at most this far apart,
    /// metres. The same-place probability is trained for this event and
    /// calibration is measured against it (beside "same home"). Default:
    /// 2.0: in the synthetic homes, same-room pairs 1–2 m apart still share
    /// twice the RANSAC inliers of pairs 3–8 m apart (`docs/measures.md`).
    pub same_place_radius_m: f64,
    /// Two images of one home are **another place** when their cameras are
    /// at least this far apart, metres (images of two homes always are).
    /// Pairs between the two radii may or may not see the same scene: they
    /// are left out of the same-place training and calibration, as place
    /// recognition benchmarks leave out the band between their positive
    /// and negative radii. Default: 4.0, twice the same-place radius.
    pub other_place_radius_m: f64,
    /// Equal-width bins of the reliability diagrams. Default: 10.
    pub calibration_bins: usize,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig {
            top_k: TopK::default(),
            link_intensity: LinkIntensity::Score,
            bootstrap_replicates: 1000,
            confidence: 0.95,
            seed: 20_240_408,
            pose_success_threshold_rad: 0.5,
            zoom_recall_max: 0.10,
            zoom_false_alarm_rate_max: 0.0003,
            report_at_recall: 0.07,
            report_at_false_alarm_rate: 0.0003,
            same_place_radius_m: 2.0,
            other_place_radius_m: 4.0,
            calibration_bins: 10,
        }
    }
}

fn invalid(field: &'static str, value: impl ToString, expected: &'static str) -> MetricsError {
    MetricsError::InvalidConfig {
        field,
        value: value.to_string(),
        expected,
    }
}

/// `Ok` iff `value` is in (0, 1].
fn check_fraction(field: &'static str, value: f64) -> Result<(), MetricsError> {
    if value > 0.0 && value <= 1.0 {
        Ok(())
    } else {
        Err(invalid(field, value, "a fraction in (0, 1]"))
    }
}

impl MetricsConfig {
    /// Whether two images `distance_m` apart in the same home (or in two
    /// homes) are the same place (`Some(true)`), another place
    /// (`Some(false)`), or in the band between the two radii (`None`).
    pub fn same_place(&self, same_home: bool, distance_m: f64) -> Option<bool> {
        if !same_home || distance_m >= self.other_place_radius_m {
            Some(false)
        } else if distance_m <= self.same_place_radius_m {
            Some(true)
        } else {
            None
        }
    }

    /// Checks every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), MetricsError> {
        match self.top_k {
            TopK::Scaled {
                k_chapter,
                pairs_chapter,
            } => {
                if k_chapter == 0 {
                    return Err(invalid("top_k.k_chapter", k_chapter, "at least 1"));
                }
                if pairs_chapter == 0 {
                    return Err(invalid("top_k.pairs_chapter", pairs_chapter, "at least 1"));
                }
            }
            TopK::Fixed { k } => {
                if k == 0 {
                    return Err(invalid("top_k.k", k, "at least 1"));
                }
            }
        }
        if self.bootstrap_replicates == 0 || self.bootstrap_replicates > MAX_BOOTSTRAP_REPLICATES {
            return Err(invalid(
                "bootstrap_replicates",
                self.bootstrap_replicates,
                "from 1 to 100 000",
            ));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(invalid(
                "confidence",
                self.confidence,
                "a fraction in (0, 1)",
            ));
        }
        let threshold = self.pose_success_threshold_rad;
        if !(threshold > 0.0 && threshold <= std::f64::consts::PI) {
            return Err(invalid(
                "pose_success_threshold_rad",
                threshold,
                "an angle in (0, π] rad",
            ));
        }
        check_fraction("zoom_recall_max", self.zoom_recall_max)?;
        check_fraction("zoom_false_alarm_rate_max", self.zoom_false_alarm_rate_max)?;
        check_fraction("report_at_recall", self.report_at_recall)?;
        check_fraction(
            "report_at_false_alarm_rate",
            self.report_at_false_alarm_rate,
        )?;
        if !(self.same_place_radius_m.is_finite() && self.same_place_radius_m > 0.0) {
            return Err(invalid(
                "same_place_radius_m",
                self.same_place_radius_m,
                "a distance > 0 m",
            ));
        }
        if !(self.other_place_radius_m.is_finite()
            && self.other_place_radius_m >= self.same_place_radius_m)
        {
            return Err(invalid(
                "other_place_radius_m",
                self.other_place_radius_m,
                "a distance at least same_place_radius_m",
            ));
        }
        if !(1..=1000).contains(&self.calibration_bins) {
            return Err(invalid(
                "calibration_bins",
                self.calibration_bins,
                "1 to 1000 bins",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_follows_the_chapter() {
        let config = MetricsConfig::default();
        assert_eq!(config.validate(), Ok(()));
        assert_eq!(config.top_k.resolve(1_300_000), Ok(30_000));
        assert_eq!(config.pose_success_threshold_rad, 0.5);
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let field_of = |config: MetricsConfig| match config.validate() {
            Err(MetricsError::InvalidConfig { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        };
        let base = MetricsConfig::default();
        assert_eq!(
            field_of(MetricsConfig {
                confidence: 1.0,
                ..base.clone()
            }),
            "confidence"
        );
        assert_eq!(
            field_of(MetricsConfig {
                bootstrap_replicates: 0,
                ..base.clone()
            }),
            "bootstrap_replicates"
        );
        assert_eq!(
            field_of(MetricsConfig {
                pose_success_threshold_rad: f64::NAN,
                ..base.clone()
            }),
            "pose_success_threshold_rad"
        );
        assert_eq!(
            field_of(MetricsConfig {
                zoom_false_alarm_rate_max: 0.0,
                ..base.clone()
            }),
            "zoom_false_alarm_rate_max"
        );
        assert_eq!(
            field_of(MetricsConfig {
                report_at_recall: 1.5,
                ..base.clone()
            }),
            "report_at_recall"
        );
        assert_eq!(
            field_of(MetricsConfig {
                top_k: TopK::Fixed { k: 0 },
                ..base
            }),
            "top_k.k"
        );
    }

    #[test]
    fn serde_fills_defaults_and_rejects_unknown_fields() {
        let config: MetricsConfig =
            serde_json::from_str(r#"{"top_k": {"kind": "fixed", "k": 3000}, "seed": 5}"#)
                .expect("valid json");
        assert_eq!(config.top_k, TopK::Fixed { k: 3000 });
        assert_eq!(config.seed, 5);
        assert_eq!(config.bootstrap_replicates, 1000);
        assert!(serde_json::from_str::<MetricsConfig>(r#"{"top_kk": 1}"#).is_err());
        assert!(
            serde_json::from_str::<MetricsConfig>(
                r#"{"top_k": {"kind": "fixed", "k": 1, "x": 2}}"#
            )
            .is_err()
        );
        let text = serde_json::to_string(&MetricsConfig::default()).expect("serialisable");
        let back: MetricsConfig = serde_json::from_str(&text).expect("round trip");
        assert_eq!(back, MetricsConfig::default());
    }
}
