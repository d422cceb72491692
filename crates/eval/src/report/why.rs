//! "Look at why": one page per measure with its worst mistakes (the
//! highest-ranked links between homes, or between rooms on a one-home
//! dataset) and its best true links, each pair drawn with its matches
//! (RANSAC's inliers in green, the other matches in orange) and the scores
//! and ranks of every measure for that pair. People trust a measure when
//! they can see its failures.

use std::collections::HashMap;
use std::fmt::Write;
use std::path::Path;

use anyhow::{Context, Result};
use dataset::{BearingPair, PairId};
use image::{Rgb, RgbImage};

use super::html::{self, SubPage};
use crate::measures::ransac::RansacMeasure;
use crate::stages::dataset_stage::PreparedDataset;
use crate::stages::evaluation::{EvaluatedMeasure, MeasureEvaluation};
use crate::stages::features_stage::ImageFeatures;
use crate::stages::matching_stage;

/// Mistakes shown per measure.
pub const MISTAKES_SHOWN: usize = 4;
/// True links shown per measure.
pub const TRUE_LINKS_SHOWN: usize = 2;

/// What the pages are made from.
pub struct WhyInputs<'a> {
    /// The report folder.
    pub out_dir: &'a Path,
    /// The dataset.
    pub prepared: &'a PreparedDataset,
    /// Every image's features.
    pub features: &'a ImageFeatures,
    /// How pairs are matched (the pairs are matched again to draw them).
    pub matching: &'a correspondences::MatchConfig,
    /// The RANSAC measure, whose inliers are drawn.
    pub ransac: Option<&'a RansacMeasure>,
    /// Every measure evaluated.
    pub evaluations: &'a [MeasureEvaluation],
}

/// The pair indices of `scores` from the most similar down (ties keep
/// pair order, as the metrics rank them).
fn ranked(scores: &[f64]) -> Vec<u32> {
    let mut order: Vec<u32> = (0..scores.len() as u32).collect();
    order.sort_by(|&a, &b| {
        scores[b as usize]
            .total_cmp(&scores[a as usize])
            .then(a.cmp(&b))
    });
    order
}

/// The 1-based ranks of the pairs `wanted` (indices into `scores`) in the
/// order of [`ranked`], by counting the pairs ahead of each in one pass, so
/// that no full rank table is held.
fn ranks_of(scores: &[f64], wanted: &[usize]) -> Vec<usize> {
    let mut ranks = vec![1; wanted.len()];
    for (j, score) in scores.iter().enumerate() {
        for (rank, &w) in ranks.iter_mut().zip(wanted) {
            let ahead = match score.total_cmp(&scores[w]) {
                std::cmp::Ordering::Greater => true,
                std::cmp::Ordering::Equal => j < w,
                std::cmp::Ordering::Less => false,
            };
            *rank += usize::from(ahead);
        }
    }
    ranks
}

/// The index of `pair` among a measure's pairs (which are in canonical
/// order for the pairwise measures and FAB-MAP alike; a linear search
/// otherwise).
fn index_of(pair_ids: &[PairId], pair: PairId) -> Option<usize> {
    if pair_ids.is_sorted() {
        pair_ids.binary_search(&pair).ok()
    } else {
        pair_ids.iter().position(|&p| p == pair)
    }
}

/// The granularity a page judges links at: homes when the measure has
/// pairs across homes, else rooms (when there are rooms).
fn judged_by_rooms(measure: &EvaluatedMeasure) -> bool {
    measure.room_pairs.is_some() && measure.pairs.iter().all(|p| p.same_home())
}

/// A measure's top mistakes and top true links (pair indices), judged at
/// the page's granularity ([`judged_by_rooms`]).
fn choose(measure: &EvaluatedMeasure) -> (Vec<usize>, Vec<usize>) {
    let by_rooms = judged_by_rooms(measure);
    // Each pair's truth at the page's granularity: Some(true) a true
    // link, Some(false) a mistake, None not judged (another home on a
    // room page).
    let mut same_room: Vec<Option<bool>> = vec![None; measure.pairs.len()];
    if let Some(room_pairs) = &measure.room_pairs {
        for (p, &k) in room_pairs.pairs.iter().zip(&room_pairs.of_pair) {
            same_room[k] = Some(p.same_home());
        }
    }
    let verdict = |k: usize| -> Option<bool> {
        if by_rooms {
            same_room[k]
        } else {
            Some(measure.pairs[k].same_home())
        }
    };
    let mut mistakes = Vec::new();
    let mut true_links = Vec::new();
    for k in ranked(&measure.pairs.iter().map(|p| p.score).collect::<Vec<_>>()) {
        let k = k as usize;
        match verdict(k) {
            Some(false) if mistakes.len() < MISTAKES_SHOWN => mistakes.push(k),
            Some(true) if true_links.len() < TRUE_LINKS_SHOWN => true_links.push(k),
            _ => {}
        }
        if mistakes.len() == MISTAKES_SHOWN && true_links.len() == TRUE_LINKS_SHOWN {
            break;
        }
    }
    (mistakes, true_links)
}

/// Writes `why_<measure>.html` for every measure and the pictures they
/// show (under `why/`); returns the pages for the index's links.
pub fn write_pages(inputs: &WhyInputs<'_>) -> Result<Vec<SubPage>> {
    let folder = inputs.out_dir.join("why");
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    // First each measure's chosen pairs (one ranking held at a time), then
    // every measure's score and rank of every chosen pair.
    let chosen: Vec<(Vec<usize>, Vec<usize>)> = inputs
        .evaluations
        .iter()
        .map(|e| &e.measure)
        .map(choose)
        .collect();
    let mut shown: Vec<PairId> = inputs
        .evaluations
        .iter()
        .map(|e| &e.measure)
        .zip(&chosen)
        .flat_map(|(m, (a, b))| a.iter().chain(b).map(|&k| m.pair_ids[k]))
        .collect();
    shown.sort_unstable();
    shown.dedup();
    let scores_of_shown: Vec<HashMap<PairId, (f64, usize)>> = inputs
        .evaluations
        .iter()
        .map(|e| &e.measure)
        .map(|m| {
            let found: Vec<(PairId, usize)> = shown
                .iter()
                .filter_map(|&pair| index_of(&m.pair_ids, pair).map(|k| (pair, k)))
                .collect();
            let scores: Vec<f64> = m.pairs.iter().map(|p| p.score).collect();
            let wanted: Vec<usize> = found.iter().map(|&(_, k)| k).collect();
            let ranks = ranks_of(&scores, &wanted);
            found
                .iter()
                .zip(ranks)
                .map(|(&(pair, k), rank)| (pair, (scores[k], rank)))
                .collect()
        })
        .collect();
    let mut drawn: HashMap<PairId, String> = HashMap::new();
    let mut pages = Vec::new();
    for (m, measure) in inputs.evaluations.iter().map(|e| &e.measure).enumerate() {
        let by_rooms = judged_by_rooms(measure);
        let (mistakes, true_links) = &chosen[m];
        let unit = if by_rooms { "rooms" } else { "homes" };
        let title = format!("{}: its worst mistakes and best links", measure.label);
        let mut page = html::head(&title);
        let _ = writeln!(
            page,
            "<h1>{}</h1>\n<p><a href=\"index.html\">Back to the report.</a> The highest-ranked pairs \
             between different {unit} (mistakes) and of the same {} (true links) by {}. Lines join \
             the matches: green the inliers of RANSAC's pose, orange the other matches. The table \
             gives every measure's score and rank for the pair.</p>",
            html::escape(&title),
            &unit[..unit.len() - 1],
            html::escape(&measure.label)
        );
        for (heading, chosen) in [("Mistakes", mistakes), ("True links", true_links)] {
            let _ = writeln!(page, "<h2>{heading}</h2>");
            if chosen.is_empty() {
                let _ = writeln!(page, "<p>None among the ranked pairs.</p>");
            }
            for &k in chosen.iter() {
                let pair = measure.pair_ids[k];
                let file = match drawn.get(&pair) {
                    Some(file) => file.clone(),
                    None => {
                        let file = format!("why/pair_{}_{}.jpg", pair.lo().0, pair.hi().0);
                        draw_pair(inputs, pair, &inputs.out_dir.join(&file))?;
                        drawn.insert(pair, file.clone());
                        file
                    }
                };
                let _ = writeln!(
                    page,
                    "<figure><img src=\"{}\" alt=\"pair {}–{}\"><figcaption>{}</figcaption></figure>",
                    html::escape(&file),
                    pair.lo().0,
                    pair.hi().0,
                    html::escape(&describe(inputs, pair, scores_of_shown[m][&pair].1))
                );
                page.push_str(&html::markdown_to_html(&score_table(
                    inputs,
                    &scores_of_shown,
                    pair,
                )));
            }
        }
        page.push_str("</body></html>\n");
        let file = format!("why_{}.html", super::write::slug(&measure.label));
        dataset::write_atomic(&inputs.out_dir.join(&file), page.as_bytes())?;
        pages.push(SubPage {
            file,
            title: measure.label.clone(),
        });
    }
    Ok(pages)
}

/// The caption of a pair: its images, homes, rooms, distance and rank.
fn describe(inputs: &WhyInputs<'_>, pair: PairId, rank: usize) -> String {
    let dataset = &inputs.prepared.dataset;
    let image = |id: dataset::ImageId| {
        let record = &dataset.images[id.index()];
        let room = record
            .room
            .as_deref()
            .map_or(String::new(), |r| format!(", room {r}"));
        format!("{} ({}{room})", record.path, dataset.home_of(id))
    };
    let distance = if dataset.home_of(pair.lo()) == dataset.home_of(pair.hi()) {
        format!(
            ", cameras {:.2} m apart",
            dataset
                .camera_pose(pair.lo())
                .distance_m(&dataset.camera_pose(pair.hi()))
        )
    } else {
        String::new()
    };
    format!(
        "Rank {rank}: {} (top) and {} (bottom){distance}",
        image(pair.lo()),
        image(pair.hi())
    )
}

/// Every measure's score and rank for one pair, as a Markdown table.
fn score_table(
    inputs: &WhyInputs<'_>,
    scores_of_shown: &[HashMap<PairId, (f64, usize)>],
    pair: PairId,
) -> String {
    let mut table = String::from("| measure | score | rank | of |\n|---|---|---|---|\n");
    for (m, measure) in inputs.evaluations.iter().map(|e| &e.measure).enumerate() {
        match scores_of_shown[m].get(&pair) {
            Some(&(score, rank)) => {
                let _ = writeln!(
                    table,
                    "| {} | {score:.4} | {rank} | {} |",
                    measure.label,
                    measure.pairs.len()
                );
            }
            None => {
                let _ = writeln!(table, "| {} | – | not among its pairs | |", measure.label);
            }
        }
    }
    table
}

/// Draws a pair: image lo above image hi, a line per match, RANSAC's
/// inliers green and the other matches orange.
fn draw_pair(inputs: &WhyInputs<'_>, pair: PairId, path: &Path) -> Result<()> {
    let features = inputs.features;
    let matches = correspondences::match_descriptors(
        &matching_stage::descriptor_set(features, pair.lo(), inputs.matching),
        &matching_stage::descriptor_set(features, pair.hi(), inputs.matching),
        inputs.matching,
    )?;
    let bearings: Vec<BearingPair> = matches
        .iter()
        .map(|m| BearingPair {
            in_i: features.bearings[pair.lo().index()][m.i as usize],
            in_j: features.bearings[pair.hi().index()][m.j as usize],
        })
        .collect();
    let inliers = match inputs.ransac {
        Some(ransac) => {
            let mut rng = pose::pair_rng(ransac.seed, pair);
            match pose::estimate_planar_pose(&bearings, &ransac.config, &mut rng).fit {
                Some(fit) => {
                    pose::inlier_mask(&fit.essential, &bearings, ransac.config.threshold_rad)
                }
                None => vec![false; bearings.len()],
            }
        }
        None => vec![false; bearings.len()],
    };
    let mut picture = super::pictures::stacked(inputs.prepared, &[pair.lo(), pair.hi()])?;
    let offset = picture.height() as f64 / 2.0;
    let keypoints = |id: dataset::ImageId| features.per_image[id.index()].keypoints();
    // Outliers first, so that inliers are drawn on top.
    for pass in [false, true] {
        for (m, &inlier) in matches.iter().zip(&inliers) {
            if inlier != pass {
                continue;
            }
            let a = &keypoints(pair.lo())[m.i as usize];
            let b = &keypoints(pair.hi())[m.j as usize];
            let colour = if inlier {
                Rgb([40, 220, 60])
            } else {
                Rgb([255, 150, 0])
            };
            draw_line(
                &mut picture,
                (f64::from(a.x_px), f64::from(a.y_px)),
                (f64::from(b.x_px), f64::from(b.y_px) + offset),
                colour,
            );
        }
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    image::codecs::jpeg::JpegEncoder::new_with_quality(std::io::BufWriter::new(file), 80)
        .encode_image(&picture)
        .with_context(|| format!("writing {}", path.display()))
}

/// A straight line, one pixel wide, clipped to the picture.
fn draw_line(picture: &mut RgbImage, from: (f64, f64), to: (f64, f64), colour: Rgb<u8>) {
    let steps = (to.0 - from.0)
        .abs()
        .max((to.1 - from.1).abs())
        .ceil()
        .max(1.0) as usize;
    let (width, height) = (picture.width() as f64, picture.height() as f64);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (
            (from.0 + t * (to.0 - from.0)).round(),
            (from.1 + t * (to.1 - from.1)).round(),
        );
        if x >= 0.0 && y >= 0.0 && x < width && y < height {
            picture.put_pixel(x as u32, y as u32, colour);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_follow_the_scores_with_ties_in_pair_order() {
        // Scores 0.2, 0.9, 0.5, 0.9, -inf: ranked 1, 3, 2, 0, 4 by hand.
        let scores = [0.2, 0.9, 0.5, 0.9, f64::NEG_INFINITY];
        assert_eq!(ranked(&scores), vec![1, 3, 2, 0, 4]);
        assert_eq!(ranks_of(&scores, &[0, 1, 2, 3, 4]), vec![4, 1, 3, 2, 5]);
        assert_eq!(ranks_of(&scores, &[3]), vec![2]);
    }

    #[test]
    fn pairs_are_found_in_sorted_and_unsorted_lists() {
        let pair = |a, b| PairId::new(dataset::ImageId(a), dataset::ImageId(b)).expect("distinct");
        let sorted = [pair(0, 1), pair(0, 5), pair(2, 3)];
        assert_eq!(index_of(&sorted, pair(0, 5)), Some(1));
        assert_eq!(index_of(&sorted, pair(1, 5)), None);
        let unsorted = [pair(2, 3), pair(0, 1)];
        assert_eq!(index_of(&unsorted, pair(0, 1)), Some(1));
    }
}
