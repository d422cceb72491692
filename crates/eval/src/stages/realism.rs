//! How realistic the dataset looks to the measures (the report's "Realism"
//! section): features per image by home, matches and RANSAC inliers against
//! the distance between the two poses within a home (same room or through
//! walls), and the tail of the matches and inliers of cross-home pairs,
//! which in real homes look like unrelated pairs (a handful of chance
//! matches, no consistent pose).
//!
//! For synthetic homes the tail is also shown for pairs that cannot alias
//! at all: evaluation images matched with the generator's unrelated
//! mosaics ([`homesim::unrelated_panorama`]).
//!
//! Inliers come from the RANSAC measure's similarity (Eq. 4.2:
//! `S_R = inliers / ½ (F_i + F_j)`), so they are counted as the measure
//! counted them; the control pairs run the same estimator.

use anyhow::{Context, Result};
use correspondences::{CorrespondenceStore, DescriptorSet, MatchConfig};
use dataset::{BearingPair, Dataset, ImageId, PairId, RunRole};
use rayon::prelude::*;
use serde::Serialize;

use crate::config::LoadedConfig;
use crate::measures::PairScore;
use crate::measures::ransac::RansacMeasure;
use crate::stages::features_stage::ImageFeatures;
use crate::stages::ground_truth::{PairTruth, home_names};
use crate::stages::matching_stage::descriptor_set;

/// Unrelated control images, and evaluation images each is matched with.
const CONTROL_IMAGES: u64 = 64;
const CONTROL_PARTNERS: usize = 256;

/// What the unrelated control pairs need: the generator of the synthetic
/// homes, the feature and matching settings, the RANSAC measure if it ran.
struct Control<'a> {
    /// The synthetic homes' generator config (its seed, camera and camera model).
    pub generator: &'a homesim::HomesimConfig,
    /// Feature extraction, as for the dataset's images.
    pub surf: &'a features::SurfConfig,
    /// Matching, as for the evaluation pairs.
    pub matching: &'a MatchConfig,
    /// The RANSAC measure with its chosen threshold.
    pub ransac: Option<&'a RansacMeasure>,
}

/// Upper edges of the distance bins, metres (the last bin is open).
const DISTANCE_EDGES_M: [f64; 6] = [0.5, 1.0, 2.0, 3.0, 5.0, 8.0];

/// The realism figures of a dataset.
#[derive(Clone, Debug, Serialize)]
pub struct Realism {
    /// Features per evaluation image, by home.
    pub features_per_image: Vec<HomeFeatures>,
    /// Same-home evaluation pairs by distance between the poses.
    pub by_distance: Vec<DistanceBin>,
    /// Cross-home evaluation pairs.
    pub cross_home: Tail,
    /// Same-home pairs more than the last distance edge apart: pairs of one
    /// home that rarely see the same things, for comparison.
    pub same_home_far: Tail,
    /// Evaluation images matched with unrelated mosaics (synthetic homes only).
    pub unrelated: Option<Tail>,
    /// Mean features per unrelated mosaic (chance matches grow with it).
    pub unrelated_mean_features: Option<f64>,
}

/// Features per image of one home's evaluation images.
#[derive(Clone, Debug, Serialize)]
pub struct HomeFeatures {
    /// The home.
    pub home: String,
    /// Evaluation images.
    pub images: u64,
    /// Mean features per image.
    pub mean: f64,
    /// 10th percentile (nearest rank).
    pub p10: u64,
    /// Median (nearest rank).
    pub median: u64,
    /// 90th percentile (nearest rank).
    pub p90: u64,
    /// Fewest.
    pub min: u64,
    /// Most.
    pub max: u64,
}

/// Same-home pairs within a range of distances.
#[derive(Clone, Debug, Serialize)]
pub struct DistanceBin {
    /// Lower end of the range, metres.
    pub from_m: f64,
    /// Upper end, metres (`None` for the open last bin).
    pub to_m: Option<f64>,
    /// Whether both images were taken in the same room (`None` where the
    /// dataset has no room labels: all pairs of the bin).
    pub same_room: Option<bool>,
    /// Pairs in the bin.
    pub pairs: u64,
    /// Median matches (nearest rank).
    pub median_matches: u64,
    /// Mean matches.
    pub mean_matches: f64,
    /// Median RANSAC inliers (0 without a RANSAC measure).
    pub median_inliers: u64,
    /// Mean RANSAC inliers.
    pub mean_inliers: f64,
}

/// The upper tail of matches and inliers over a set of pairs.
#[derive(Clone, Debug, Serialize)]
pub struct Tail {
    /// Pairs in the set.
    pub pairs: u64,
    /// Matches: median, 99th and 99.9th percentiles (nearest rank), most.
    pub matches: Quantiles,
    /// RANSAC inliers, likewise.
    pub inliers: Quantiles,
}

/// Nearest-rank percentiles of a count.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Quantiles {
    /// Median.
    pub median: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Most.
    pub max: u64,
}

/// The `q`-quantile (nearest rank: the smallest value with at least
/// `q · n` values at or below it) of sorted values; 0 when empty.
fn nearest_rank(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn quantiles(mut values: Vec<u64>) -> Quantiles {
    values.sort_unstable();
    Quantiles {
        median: nearest_rank(&values, 0.5),
        p99: nearest_rank(&values, 0.99),
        p999: nearest_rank(&values, 0.999),
        max: values.last().copied().unwrap_or(0),
    }
}

fn mean(values: &[u64]) -> f64 {
    values.iter().sum::<u64>() as f64 / values.len().max(1) as f64
}

/// Computes the realism figures of the evaluation pairs (`store`, `truth`).
/// `ransac` holds the RANSAC measure and its scores of the evaluation
/// pairs (in pair-list order), if it ran; the control pairs of synthetic
/// homes are rendered from `loaded`'s generator.
pub fn compute(
    loaded: &LoadedConfig,
    dataset: &Dataset,
    features: &ImageFeatures,
    store: &CorrespondenceStore,
    truth: &[PairTruth],
    ransac: Option<(&RansacMeasure, &[PairScore])>,
) -> Result<Realism> {
    let homes = &home_names(dataset);
    let generator = loaded.homesim()?;
    let control = generator.as_ref().map(|generator| Control {
        generator,
        surf: &loaded.config.features,
        matching: &loaded.config.matching,
        ransac: ransac.map(|(measure, _)| measure),
    });
    let control = control.as_ref();
    let ransac = ransac.map(|(_, scores)| scores);
    let features_per_image = homes
        .iter()
        .map(|home| {
            let mut counts: Vec<u64> = (0..dataset.runs.len())
                .filter(|&r| {
                    dataset.runs[r].home == *home && dataset.runs[r].role == RunRole::Evaluation
                })
                .flat_map(|r| dataset.run_images(r))
                .map(|i| features.per_image[i.index()].len() as u64)
                .collect();
            counts.sort_unstable();
            HomeFeatures {
                home: home.clone(),
                images: counts.len() as u64,
                mean: mean(&counts),
                p10: nearest_rank(&counts, 0.1),
                median: nearest_rank(&counts, 0.5),
                p90: nearest_rank(&counts, 0.9),
                min: counts.first().copied().unwrap_or(0),
                max: counts.last().copied().unwrap_or(0),
            }
        })
        .collect();

    let labelled = dataset.images.iter().any(|i| i.room.is_some());
    let bins = DISTANCE_EDGES_M.len() + 1;
    let groups = if labelled { 2 } else { 1 };
    let mut matches_by = vec![Vec::new(); bins * groups];
    let mut inliers_by = vec![Vec::new(); bins * groups];
    let (mut cross_m, mut cross_i, mut far_m, mut far_i) = (vec![], vec![], vec![], vec![]);
    for (k, t) in truth.iter().enumerate() {
        let matches = store
            .get(k as u64)
            .context("reading the correspondence store")?
            .len() as u64;
        let inliers = ransac.map_or(0, |scores| {
            let f = |id: dataset::ImageId| features.per_image[id.index()].len() as f64;
            let mean_features = 0.5 * (f(t.pair.lo()) + f(t.pair.hi()));
            (scores[k].similarity * mean_features).round() as u64
        });
        if t.home_i != t.home_j {
            cross_m.push(matches);
            cross_i.push(inliers);
            continue;
        }
        let bin = DISTANCE_EDGES_M
            .iter()
            .position(|&edge| t.baseline_m < edge)
            .unwrap_or(DISTANCE_EDGES_M.len());
        if bin == DISTANCE_EDGES_M.len() {
            far_m.push(matches);
            far_i.push(inliers);
        }
        let group = if labelled {
            let room = |id: dataset::ImageId| dataset.images[id.index()].room.as_deref();
            usize::from(room(t.pair.lo()) != room(t.pair.hi()))
        } else {
            0
        };
        matches_by[group * bins + bin].push(matches);
        inliers_by[group * bins + bin].push(inliers);
    }
    let unrelated = control
        .map(|c| unrelated_tail(dataset, features, c))
        .transpose()?;
    let mut by_distance = Vec::new();
    for group in 0..groups {
        for bin in 0..bins {
            let m = &mut matches_by[group * bins + bin];
            let i = &mut inliers_by[group * bins + bin];
            m.sort_unstable();
            i.sort_unstable();
            by_distance.push(DistanceBin {
                from_m: if bin == 0 {
                    0.0
                } else {
                    DISTANCE_EDGES_M[bin - 1]
                },
                to_m: DISTANCE_EDGES_M.get(bin).copied(),
                same_room: labelled.then_some(group == 0),
                pairs: m.len() as u64,
                median_matches: nearest_rank(m, 0.5),
                mean_matches: mean(m),
                median_inliers: nearest_rank(i, 0.5),
                mean_inliers: mean(i),
            });
        }
    }
    Ok(Realism {
        features_per_image,
        by_distance,
        cross_home: Tail {
            pairs: cross_m.len() as u64,
            matches: quantiles(cross_m),
            inliers: quantiles(cross_i),
        },
        same_home_far: Tail {
            pairs: far_m.len() as u64,
            matches: quantiles(far_m),
            inliers: quantiles(far_i),
        },
        unrelated_mean_features: unrelated.as_ref().map(|u| u.1),
        unrelated: unrelated.map(|u| u.0),
    })
}

/// Matches and RANSAC inliers of evaluation images (evenly spaced) against
/// the generator's unrelated mosaics, and the mosaics' mean feature count.
fn unrelated_tail(dataset: &Dataset, features: &ImageFeatures, c: &Control) -> Result<(Tail, f64)> {
    let wraps = dataset.camera.wraps_horizontally();
    let controls: Vec<features::Features> = (0..CONTROL_IMAGES)
        .into_par_iter()
        .map(|k| -> Result<features::Features> {
            let image = homesim::unrelated_panorama(c.generator, k)
                .context("rendering an unrelated control image")?;
            features::extract(&image, c.surf, wraps).context("features of a control image")
        })
        .collect::<Result<_>>()?;
    let signs: Vec<Vec<bool>> = controls
        .iter()
        .map(|f| f.keypoints().iter().map(|k| k.laplacian_positive).collect())
        .collect();
    let bearings: Vec<Vec<dataset::Bearing>> = controls
        .iter()
        .map(|f| f.bearings(&dataset.camera))
        .collect();
    let evaluation: Vec<ImageId> = (0..dataset.runs.len())
        .filter(|&r| dataset.runs[r].role == RunRole::Evaluation)
        .flat_map(|r| dataset.run_images(r))
        .collect();
    let step = (evaluation.len() / CONTROL_PARTNERS).max(1);
    let partners: Vec<ImageId> = evaluation
        .iter()
        .step_by(step)
        .take(CONTROL_PARTNERS)
        .copied()
        .collect();
    let first_control = u32::try_from(dataset.images.len()).context("image ids are u32")?;
    let counts: Vec<(u64, u64)> = (0..controls.len() * partners.len())
        .into_par_iter()
        .map(|index| -> Result<(u64, u64)> {
            let (k, partner) = (index / partners.len(), partners[index % partners.len()]);
            let gating = c.matching.laplacian_gating.then(|| signs[k].as_slice());
            let control = DescriptorSet::new(controls[k].descriptors(), controls[k].dim(), gating)
                .context("control descriptors")?;
            let matches = correspondences::match_descriptors(
                &control,
                &descriptor_set(features, partner, c.matching),
                c.matching,
            )
            .context("matching a control pair")?;
            let inliers = c.ransac.map_or(0, |ransac| {
                let pairs: Vec<BearingPair> = matches
                    .iter()
                    .map(|m| BearingPair {
                        in_i: bearings[k][m.i as usize],
                        in_j: features.bearings[partner.index()][m.j as usize],
                    })
                    .collect();
                let id = ImageId(first_control + k as u32);
                let pair = PairId::new(id, partner).expect("a control is not an evaluation image");
                let mut rng = pose::pair_rng(ransac.seed, pair);
                let (f_c, f_p) = (controls[k].len(), features.per_image[partner.index()].len());
                pose::ransac_similarity(&pairs, f_c, f_p, &ransac.config, &mut rng).inliers as u64
            });
            Ok((matches.len() as u64, inliers))
        })
        .collect::<Result<_>>()?;
    let lengths: Vec<u64> = controls.iter().map(|f| f.len() as u64).collect();
    let tail = Tail {
        pairs: counts.len() as u64,
        matches: quantiles(counts.iter().map(|c| c.0).collect()),
        inliers: quantiles(counts.iter().map(|c| c.1).collect()),
    };
    Ok((tail, mean(&lengths)))
}

/// The realism section of `tables.md`.
pub fn markdown(r: &Realism) -> String {
    let mut s = String::from("## Realism of the dataset\n\n");
    s.push_str("Features per evaluation image, by home:\n\n");
    s.push_str("| home | images | mean | p10 | median | p90 | min | max |\n|---|---|---|---|---|---|---|---|\n");
    for h in &r.features_per_image {
        s.push_str(&format!(
            "| {} | {} | {:.0} | {} | {} | {} | {} | {} |\n",
            h.home, h.images, h.mean, h.p10, h.median, h.p90, h.min, h.max
        ));
    }
    s.push_str(
        "\nSame-home pairs by distance between the two poses: matches and RANSAC inliers \
         (median / mean). They should fall with distance, and faster through walls.\n\n",
    );
    s.push_str("| distance | rooms | pairs | matches | inliers |\n|---|---|---|---|---|\n");
    for b in &r.by_distance {
        let range = match b.to_m {
            Some(to) => format!("{:.1}–{:.1} m", b.from_m, to),
            None => format!("> {:.1} m", b.from_m),
        };
        let rooms = match b.same_room {
            Some(true) => "same",
            Some(false) => "different",
            None => "–",
        };
        s.push_str(&format!(
            "| {range} | {rooms} | {} | {} / {:.1} | {} / {:.1} |\n",
            b.pairs, b.median_matches, b.mean_matches, b.median_inliers, b.mean_inliers
        ));
    }
    s.push_str(
        "\nThe tail of cross-home pairs (which should look like unrelated pairs) beside \
         same-home pairs far apart and, for synthetic homes, evaluation images matched with \
         mosaics of textures no home has:\n\n",
    );
    s.push_str("| pairs | count | matches: median / p99 / p99.9 / max | inliers: median / p99 / p99.9 / max |\n|---|---|---|---|\n");
    let unrelated = r.unrelated.as_ref().map(|t| ("unrelated mosaics", t));
    let rows = [
        ("cross-home", &r.cross_home),
        ("same home, far apart", &r.same_home_far),
    ];
    for (name, t) in rows.into_iter().chain(unrelated) {
        let q = |q: &Quantiles| format!("{} / {} / {} / {}", q.median, q.p99, q.p999, q.max);
        s.push_str(&format!(
            "| {name} | {} | {} | {} |\n",
            t.pairs,
            q(&t.matches),
            q(&t.inliers)
        ));
    }
    if let Some(f) = r.unrelated_mean_features {
        s.push_str(&format!(
            "\nThe mosaics have {f:.0} features per image on average; chance matches grow with \
             the feature counts of both images.\n"
        ));
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_by_hand() {
        // 1..=10: the median is the 5th value, p90 the 9th, p99 the 10th.
        let v: Vec<u64> = (1..=10).collect();
        assert_eq!(nearest_rank(&v, 0.5), 5);
        assert_eq!(nearest_rank(&v, 0.9), 9);
        assert_eq!(nearest_rank(&v, 0.99), 10);
        assert_eq!(nearest_rank(&v, 0.0), 1);
        assert_eq!(nearest_rank(&[], 0.5), 0);
        let q = quantiles(vec![7, 0, 3, 3, 100]);
        assert_eq!(
            q,
            Quantiles {
                median: 3,
                p99: 100,
                p999: 100,
                max: 100
            }
        );
    }
}
