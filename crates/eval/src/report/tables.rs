//! `tables.md`: the chapter's Tables 4.1–4.3 with our numbers beside the
//! chapter's.

use std::fmt::Write;

use crate::stages::PerPairTiming;

use super::{CHAPTER, MeasureSummary, Summary};

fn chapter_row(label: &str) -> Option<&'static (&'static str, u64, &'static str, &'static str)> {
    CHAPTER.iter().find(|row| row.0 == label)
}

fn onset_cell(m: &MeasureSummary) -> String {
    let o = &m.metrics.home.onset;
    format!("{} [{}, {}]", o.onset, o.lower, o.upper)
}

/// Renders the Markdown tables.
pub fn markdown(summary: &Summary, timings: &[PerPairTiming], same_place_radius_m: f64) -> String {
    let mut out = String::new();
    let all: Vec<&MeasureSummary> = summary
        .measures
        .iter()
        .chain(summary.fabmap.as_ref())
        .collect();
    let homes = &summary.dataset.homes;
    let _ = writeln!(
        out,
        "# {}: the chapter's tables, ours beside the chapter's\n",
        summary.name
    );
    let provenance = if summary.dataset.synthetic {
        "The homes are the project's synthetic ones, so the numbers differ from the chapter's; \
         the ordering of the measures is what should carry over."
    } else {
        "A recorded dataset: the chapter's numbers beside ours come from other homes and \
         another robot."
    };
    let _ = writeln!(
        out,
        "Dataset `{}`: {} evaluation pairs ({} same-home). {provenance}\n",
        summary.dataset.name,
        summary.dataset.evaluation_pairs,
        summary.measures.first().map_or(0, |m| m.metrics.positives),
    );
    protocol_note(&mut out, summary);

    let _ = writeln!(
        out,
        "## Table 4.2: onset (correct links before the first wrong one)\n"
    );
    let _ = writeln!(
        out,
        "| measure | onset [95 % bootstrap interval] | pairs | chapter's onset |"
    );
    let _ = writeln!(out, "|---|---|---|---|");
    for m in &all {
        let chapter = chapter_row(&m.label).map_or("–".to_string(), |r| r.1.to_string());
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} |",
            m.label,
            onset_cell(m),
            m.metrics.pairs,
            chapter
        );
    }
    let ordering = &summary.ordering;
    if evaluation_homes(summary) < 2 {
        let _ = writeln!(
            out,
            "\nNo ordering by onset: with one home every link is correct.\n"
        );
    } else {
        let _ = writeln!(
            out,
            "\nOrdering by onset, best first: ours {}; the chapter's {}. {}\n",
            ordering.ours.join(" > "),
            ordering.chapter.join(" > "),
            if ordering.same {
                "They agree."
            } else {
                "They differ: on this dataset the chapter's ordering does not carry over (README.md, \"Results\", discusses why)."
            }
        );
    }

    room_table(&mut out, &all, summary.dataset.rooms.len());

    let _ = writeln!(out, "## Table 4.1: links among the top K pairs, by home\n");
    for m in &all {
        let c = &m.metrics.confusion;
        let cross: u64 = (0..c.homes)
            .flat_map(|a| ((a + 1)..c.homes).map(move |b| (a, b)))
            .map(|(a, b)| c.counts[a * c.homes + b])
            .sum();
        let chapter = chapter_row(&m.label).map_or("–", |r| r.2);
        let _ = writeln!(
            out,
            "**{}**, top {} (cross-home links: {}; the chapter: {})\n",
            m.label, c.k, cross, chapter
        );
        let _ = writeln!(out, "| | {} |", homes.join(" | "));
        let _ = writeln!(out, "|---|{}", "---|".repeat(homes.len()));
        for (a, row) in c.rows().iter().enumerate() {
            let cells: Vec<String> = row.iter().map(u64::to_string).collect();
            let name = homes.get(a).map_or("?", String::as_str);
            let _ = writeln!(out, "| {} | {} |", name, cells.join(" | "));
        }
        if let Some(cut) = &c.tie_cut {
            let _ = writeln!(out, "\nRank K cuts a tie block: {cut:?}.");
        }
        let _ = writeln!(out);
    }

    let _ = writeln!(out, "## ROC read-outs (Eq. 4.6–4.9, Fig. 4.5–4.6)\n");
    let _ = writeln!(
        out,
        "| measure | home AUC | home zoom partial area | pose AUC | pose FA rate at recall 0.07 | pose onset |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    let fmt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.4}"));
    let fmt_fa = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.5}"));
    for m in &all {
        let pose = m.metrics.pose.as_ref();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            m.label,
            fmt(m.metrics.home.area),
            fmt(m.metrics.home.zoom_partial_area),
            fmt(pose.and_then(|p| p.area)),
            fmt_fa(pose.and_then(|p| p.false_alarm_rate_at_recall)),
            pose.map_or("–".to_string(), |p| p.onset.onset.to_string()),
        );
    }
    let _ = writeln!(
        out,
        "\nThe chapter: pose false-alarm rate at recall 0.07 is about 0.00086 for RANSAC and 0.00033 for LUT16.\n"
    );

    pose_distance_table(&mut out, &all, summary);
    calibration_table(&mut out, &all, same_place_radius_m);
    occupancy_table(&mut out, &summary.lut_tables);

    let _ = writeln!(
        out,
        "## Table 4.3: time per pair (measured in this run, not in summary.json)\n"
    );
    let _ = writeln!(
        out,
        "| what | pairs timed | mean (µs) | median (µs) | chapter (ms) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|");
    for t in timings {
        let chapter = if t.label == "matching" {
            "0.3"
        } else {
            chapter_row(&t.label).map_or("–", |r| r.3)
        };
        let _ = writeln!(
            out,
            "| {} | {} | {:.2} | {:.2} | {} |",
            t.label, t.pairs, t.mean_us, t.median_us, chapter
        );
    }
    out.push_str(&crate::stages::realism::markdown(&summary.realism));
    out
}

/// The homes that evaluation runs drive through (a training dataset's
/// homes are listed too but never evaluated).
fn evaluation_homes(summary: &Summary) -> usize {
    let homes: std::collections::BTreeSet<&str> = summary
        .dataset
        .runs
        .iter()
        .filter(|run| run.role == "evaluation")
        .map(|run| run.home.as_str())
        .collect();
    homes.len()
}

/// How the evaluated pairs and FAB-MAP's images were chosen, and what a
/// single home means for the home-recognition tables.
fn protocol_note(out: &mut String, summary: &Summary) {
    let p = &summary.dataset.protocol;
    let pairs = if p.pair_fraction >= 1.0 {
        format!(
            "every one of the {} pairs of evaluation images",
            p.all_evaluation_pairs
        )
    } else {
        format!(
            "a fraction {} of the {} pairs of evaluation images",
            p.pair_fraction, p.all_evaluation_pairs
        )
    };
    let pairs_why = if p.pair_fraction_by_default {
        format!(
            " (the default: every pair up to {} pairs, a tenth beyond, as the chapter)",
            crate::config::ALL_PAIRS_UP_TO
        )
    } else {
        " (`[pairs] fraction`)".to_string()
    };
    let every_why = if p.fabmap_every_by_default {
        format!(
            " (the default: every 10th from {} evaluation images, as the chapter, else every image)",
            crate::config::FABMAP_EVERY_10TH_FROM
        )
    } else {
        " (`[fabmap_protocol] every`)".to_string()
    };
    let fabmap = match p.fabmap_every {
        1 => "every evaluation image".to_string(),
        k => format!("every {k}th evaluation image"),
    };
    let _ = writeln!(
        out,
        "Evaluated: {pairs}{pairs_why}. FAB-MAP sees {fabmap}{every_why}.\n"
    );
    if p.files_in_both_roles > 0 {
        let _ = writeln!(
            out,
            "**Training shares {} image files with the evaluation**: the LUT tables, the same-place \
             models, the RANSAC threshold and the FAB-MAP vocabulary learned from the pairs they are \
             evaluated on, so the learned measures' numbers (the LUT's poses above all) are \
             memorised, not estimated. Give the dataset a training run of other images.\n",
            p.files_in_both_roles
        );
    }
    if evaluation_homes(summary) < 2 {
        let _ = writeln!(
            out,
            "**One home only**: every pair is a same-home pair, so home recognition (Tables 4.1–4.2, \
             the home ROC) cannot tell the measures apart and the ordering below means nothing. \
             Read room recognition and pose success instead.\n"
        );
    }
}

/// Pose success of same-home pairs by camera distance: meaningful on any
/// dataset, also one without cross-home pairs (where the pose ROC is not).
fn pose_distance_table(out: &mut String, all: &[&MeasureSummary], summary: &Summary) {
    let measures: Vec<(&str, &Vec<crate::stages::evaluation::PoseSuccessBin>)> = all
        .iter()
        .filter_map(|m| {
            m.pose_by_distance
                .as_ref()
                .map(|bins| (m.label.as_str(), bins))
        })
        .collect();
    let Some((_, first)) = measures.first() else {
        return;
    };
    let threshold = summary.config["evaluation"]["pose_success_threshold_rad"]
        .as_f64()
        .map_or(String::new(), |t| format!(" within {t} rad"));
    let _ = writeln!(out, "## Pose success by distance\n");
    let _ = writeln!(
        out,
        "Same-home pairs whose estimated θ is{threshold} of the truth (a pair without a pose fails), \
         by the distance between the cameras. Brackets: the lowest and highest rate over {} \
         RANSAC seeds (`[ransac] pose_seeds`); the LUT measures do not depend on a seed.\n",
        summary.dataset.protocol.ransac_pose_seeds
    );
    let range = |b: &crate::stages::evaluation::PoseSuccessBin| match b.to_m {
        Some(to) => format!("{}–{} m", b.from_m, to),
        None => format!("≥ {} m", b.from_m),
    };
    let headers: Vec<String> = first
        .iter()
        .map(|b| format!("{} ({} pairs)", range(b), b.pairs))
        .collect();
    let _ = writeln!(out, "| measure | {} |", headers.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(headers.len()));
    for (label, bins) in &measures {
        let cells: Vec<String> = bins
            .iter()
            .map(|b| match (b.pairs, b.correct_over_seeds) {
                (0, _) => "–".to_string(),
                (n, None) => format!("{:.2}", b.correct as f64 / n as f64),
                (n, Some((low, high))) => format!(
                    "{:.2} [{:.2}–{:.2}]",
                    b.correct as f64 / n as f64,
                    low as f64 / n as f64,
                    high as f64 / n as f64
                ),
            })
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out);
}

/// Room recognition within homes: the home tables' numbers with "same
/// room" as the correct link.
fn room_table(out: &mut String, all: &[&MeasureSummary], rooms: usize) {
    if all.iter().all(|m| m.rooms.is_none()) {
        return;
    }
    let _ = writeln!(out, "## Room recognition within homes\n");
    let _ = writeln!(
        out,
        "Pairs of one home whose images both have a room ({rooms} rooms); a link is correct when \
         both images are of the same room. Cross-room links are counted in the top K of these pairs.\n"
    );
    let _ = writeln!(
        out,
        "| measure | onset [95 % bootstrap interval] | pairs | same-room pairs | cross-room links in top K | room AUC |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    for m in all {
        let Some(r) = &m.rooms else { continue };
        let c = &r.confusion;
        let cross = c.cross_home_links();
        let _ = writeln!(
            out,
            "| {} | {} [{}, {}] | {} | {} | {} of {} | {} |",
            m.label,
            r.home.onset.onset,
            r.home.onset.lower,
            r.home.onset.upper,
            r.pairs,
            r.positives,
            cross,
            c.links(),
            r.home.area.map_or("–".to_string(), |v| format!("{v:.4}")),
        );
    }
    let _ = writeln!(out);
}

/// How the training counts fill each LUT table.
fn occupancy_table(out: &mut String, tables: &[super::LutTableSummary]) {
    if tables.is_empty() {
        return;
    }
    let _ = writeln!(out, "## LUT tables: how the training fills them\n");
    let _ = writeln!(
        out,
        "| table | cells | correspondences counted | per cell | empty cells | median count | share of h from α |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    for t in tables {
        let o = &t.occupancy;
        let _ = writeln!(
            out,
            "| LUT{} | {} | {} | {:.2} | {:.1} % | {} | {:.1} % |",
            t.n_bins,
            o.cells,
            o.correspondences,
            o.counts_per_cell,
            100.0 * o.empty_cells as f64 / o.cells as f64,
            o.median_count,
            100.0 * o.smoothing_share
        );
    }
    let files: Vec<String> = tables
        .iter()
        .map(|t| format!("LUT{} `{}`", t.n_bins, t.file))
        .collect();
    let _ = writeln!(
        out,
        "\nThe table files, in the cache folder (`eval pose --lut <cache>/<file>` scores pairs with them): {}.\n",
        files.join(", ")
    );
}

/// Bins of a reliability diagram that the calibration read-out counts.
pub const CALIBRATION_MIN_PAIRS: u64 = 100;

/// The calibration of every probabilistic measure against both events.
fn calibration_table(out: &mut String, all: &[&MeasureSummary], radius_m: f64) {
    let calibrated: Vec<_> = all
        .iter()
        .filter_map(|m| Some((m.label.as_str(), m.calibration.as_ref()?)))
        .collect();
    if calibrated.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "## Calibration of the probabilistic measures (not in the chapter)\n"
    );
    let _ = writeln!(
        out,
        "A measure whose similarity is a probability should come true as often as it says. \
         Two events: *same home*, and *same place* (same home, cameras within {radius_m} m). \
         Eq. 4.5 and the `-rot`/`-win` posteriors are probabilities of a pose *given* the same \
         place, so neither event is theirs; `-same` predicts the same place; FAB-MAP's \
         p(L_j | Z_i) is over its own pairs. Lower is better for the Brier score and the \
         log-loss (nats); the gap is the largest |observed − predicted| over the reliability \
         bins with at least {CALIBRATION_MIN_PAIRS} pairs.\n"
    );
    let _ = writeln!(
        out,
        "| measure | pairs | same home: Brier | log-loss | gap | same place: Brier | log-loss | gap |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    let gap = |c: &metrics::Calibration| {
        c.max_gap(CALIBRATION_MIN_PAIRS)
            .map_or("–".to_string(), |g| format!("{g:.3}"))
    };
    for (label, c) in &calibrated {
        let _ = writeln!(
            out,
            "| {label} | {} | {:.4} | {:.3} | {} | {:.4} | {:.3} | {} |",
            c.same_home.pairs,
            c.same_home.brier,
            c.same_home.log_loss,
            gap(&c.same_home),
            c.same_place.brier,
            c.same_place.log_loss,
            gap(&c.same_place),
        );
    }
    let _ = writeln!(
        out,
        "\nThe same-place calibration within each home and across homes (Brier / gap): a \
         prior fitted to all pairs is too low within a home and too high across homes.\n"
    );
    let mut groups: Vec<&str> = Vec::new();
    for (_, c) in &calibrated {
        for (group, _) in &c.same_place_by_home {
            if !groups.contains(&group.as_str()) {
                groups.push(group);
            }
        }
    }
    let _ = writeln!(out, "| measure | {} |", groups.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(groups.len()));
    for (label, c) in &calibrated {
        let cells: Vec<String> = groups
            .iter()
            .map(|group| {
                c.same_place_by_home
                    .iter()
                    .find(|(g, _)| g == group)
                    .map_or("–".to_string(), |(_, g)| {
                        format!("{:.4} / {}", g.brier, gap(g))
                    })
            })
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out);
}
