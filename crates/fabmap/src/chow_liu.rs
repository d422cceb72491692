//! The Chow-Liu tree over word occurrences, built exactly as openFABMAP's
//! `ChowLiuTree::make` builds it (Chow and Liu 1968; Cummins and Newman
//! 2008, §3.2), and its CSV layout (`chow_liu_tree.csv`).
//!
//! The chapter gives no equation for the tree (it cites FAB-MAP 2.0); the
//! details below are openFABMAP's and decide the reference outputs:
//! * marginals are smoothed: P(z_q = 1) = 0.98 n_q / N + 0.01;
//! * the score of a pair (a, b) is Σ_{u,v} J(u,v) ln(J(u,v) / (P(z_a=u) P(z_b=v)))
//!   with J the raw (unsmoothed) joint frequency and the smoothed marginals,
//!   terms with J = 0 skipped: not quite the mutual information;
//! * scores are rounded to f32 and pairs below the bound dropped;
//! * pairs in (a, b) order, a < b, are stably sorted by descending score;
//! * Kruskal's rule; the tree must span all V words;
//! * the root is the lower word of the strongest pair;
//! * conditionals P(z_q = 1 | z_p = v) = 0.98 count(q=1, p=v) / count(p=v) + 0.01,
//!   or 0.01 when no image has p = v; the root's equal its marginal.

use std::collections::VecDeque;
use std::fmt::Write as _;

use rayon::prelude::*;

use crate::FabmapError;
use crate::bow::{BowSet, WordId};
use crate::format::{FULL_DIGITS, push_g};

/// A rooted tree over the V words with the probabilities FAB-MAP uses.
#[derive(Clone, Debug, PartialEq)]
pub struct ChowLiuTree {
    root: WordId,
    parent: Vec<WordId>,
    marginal: Vec<f64>,
    given_parent_present: Vec<f64>,
    given_parent_absent: Vec<f64>,
}

/// A candidate edge: words a < b and their f32-rounded score.
#[derive(Clone, Copy, Debug)]
struct Edge {
    a: u32,
    b: u32,
    score: f32,
}

impl ChowLiuTree {
    /// A tree from its four per-word rows (the lines of `chow_liu_tree.csv`):
    /// parent word (the root is its own parent), P(z_q = 1),
    /// P(z_q = 1 | z_parent = 1), P(z_q = 1 | z_parent = 0). Error unless
    /// the rows have one length V >= 2, there is exactly one root, every
    /// word reaches it, and every probability lies in [0, 1].
    pub fn from_parts(
        parent: Vec<WordId>,
        marginal: Vec<f64>,
        given_parent_present: Vec<f64>,
        given_parent_absent: Vec<f64>,
    ) -> Result<Self, FabmapError> {
        let v = parent.len();
        if v < 2 {
            return Err(FabmapError::TooFewWords { found: v });
        }
        for (name, row) in [
            ("P(z_q = 1)", &marginal),
            ("P(z_q = 1 | z_parent = 1)", &given_parent_present),
            ("P(z_q = 1 | z_parent = 0)", &given_parent_absent),
        ] {
            if row.len() != v {
                return Err(FabmapError::VocabularyMismatch {
                    what: name,
                    expected: v,
                    found: row.len(),
                });
            }
            if let Some(q) = row.iter().position(|p| !(0.0..=1.0).contains(p)) {
                return Err(FabmapError::InvalidTree {
                    word: q,
                    reason: format!("{name} = {}: expected a probability in [0, 1]", row[q]),
                });
            }
        }
        let mut root = None;
        for (q, p) in parent.iter().enumerate() {
            if p.index() >= v {
                return Err(FabmapError::InvalidTree {
                    word: q,
                    reason: format!("parent {} is not a word: expected < V = {v}", p.0),
                });
            }
            if p.index() == q {
                if let Some(r) = root {
                    return Err(FabmapError::InvalidTree {
                        word: q,
                        reason: format!("second root (first is {r}): expected exactly one"),
                    });
                }
                root = Some(q);
            }
        }
        let root = root.ok_or_else(|| FabmapError::InvalidTree {
            word: 0,
            reason: "no word is its own parent: expected exactly one root".into(),
        })?;
        // Every word must reach the root; walking more than V steps means a cycle.
        let mut reaches_root = vec![false; v];
        reaches_root[root] = true;
        for start in 0..v {
            let mut path = Vec::new();
            let mut q = start;
            while !reaches_root[q] {
                if path.len() > v {
                    return Err(FabmapError::InvalidTree {
                        word: start,
                        reason: "its ancestors form a cycle: expected a path to the root".into(),
                    });
                }
                path.push(q);
                q = parent[q].index();
            }
            for q in path {
                reaches_root[q] = true;
            }
        }
        Ok(Self {
            root: WordId(u32::try_from(root).expect("root < V, and V words index as u32")),
            parent,
            marginal,
            given_parent_present,
            given_parent_absent,
        })
    }

    /// Vocabulary size V.
    pub fn vocabulary_size(&self) -> usize {
        self.parent.len()
    }

    /// The root word (its own parent).
    pub fn root(&self) -> WordId {
        self.root
    }

    /// Parent of each word; the root's is itself.
    pub fn parents(&self) -> &[WordId] {
        &self.parent
    }

    /// P(z_q = 1) per word (smoothed).
    pub fn marginals(&self) -> &[f64] {
        &self.marginal
    }

    /// P(z_q = 1 | z_parent = 1) per word; the root's equals its marginal.
    pub fn given_parent_present(&self) -> &[f64] {
        &self.given_parent_present
    }

    /// P(z_q = 1 | z_parent = 0) per word; the root's equals its marginal.
    pub fn given_parent_absent(&self) -> &[f64] {
        &self.given_parent_absent
    }

    /// The tree in the layout of `chow_liu_tree.csv`: 4 lines of V
    /// comma-separated values (parents as integers, then the three
    /// probability rows with `%.17g`), each line ending in `\n`.
    pub fn to_csv(&self) -> String {
        let v = self.vocabulary_size();
        let mut out = String::with_capacity(v * 4 * 20);
        for (q, p) in self.parent.iter().enumerate() {
            if q > 0 {
                out.push(',');
            }
            write!(out, "{}", p.0).expect("writing to a String cannot fail");
        }
        out.push('\n');
        for row in [
            &self.marginal,
            &self.given_parent_present,
            &self.given_parent_absent,
        ] {
            for (q, p) in row.iter().enumerate() {
                if q > 0 {
                    out.push(',');
                }
                push_g(&mut out, *p, FULL_DIGITS);
            }
            out.push('\n');
        }
        out
    }

    /// Reads the layout of [`ChowLiuTree::to_csv`] and validates it as
    /// [`ChowLiuTree::from_parts`] does.
    pub fn from_csv(text: &str) -> Result<Self, FabmapError> {
        let lines: Vec<&str> = text.lines().collect();
        if lines.len() != 4 {
            return Err(FabmapError::BadTreeCsv {
                line: lines.len().min(4) + 1,
                reason: format!("{} lines: expected 4", lines.len()),
            });
        }
        let parent = lines[0]
            .split(',')
            .map(|t| {
                t.trim()
                    .parse::<u32>()
                    .map(WordId)
                    .map_err(|_| FabmapError::BadTreeCsv {
                        line: 1,
                        reason: format!("{t:?} is not a word index"),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut rows = Vec::with_capacity(3);
        for (k, line_text) in lines[1..].iter().enumerate() {
            let row = line_text
                .split(',')
                .map(|t| {
                    t.trim()
                        .parse::<f64>()
                        .map_err(|_| FabmapError::BadTreeCsv {
                            line: k + 2,
                            reason: format!("{t:?} is not a number"),
                        })
                })
                .collect::<Result<Vec<_>, _>>()?;
            rows.push(row);
        }
        let absent = rows.pop().expect("3 probability rows were pushed");
        let present = rows.pop().expect("3 probability rows were pushed");
        let marginal = rows.pop().expect("3 probability rows were pushed");
        Self::from_parts(parent, marginal, present, absent)
    }
}

/// Smoothed marginal P(z = 1) = 0.98 n / N + 0.01, evaluated in openFABMAP's
/// order ((0.98 n) / N + 0.01) so the doubles agree bit for bit.
fn smoothed_marginal(count: u32, images: u32) -> f64 {
    0.98 * f64::from(count) / f64::from(images) + 0.01
}

/// Smoothed conditional 0.98 count / total + 0.01, or 0.01 when total = 0.
fn smoothed_conditional(count: u32, total: u32) -> f64 {
    if total == 0 {
        0.01
    } else {
        0.98 * f64::from(count) / f64::from(total) + 0.01
    }
}

/// openFABMAP's pair score (see the module docs), from the counts
/// n_a, n_b, n_ab (images holding a, b, both) of N images. Terms in the
/// order 00, 01, 10, 11 as openFABMAP adds them.
fn pair_score(n_a: u32, n_b: u32, n_ab: u32, images: u32, p_a: f64, p_b: f64) -> f64 {
    let n = f64::from(images);
    let n11 = n_ab;
    let n10 = n_a - n_ab;
    let n01 = n_b - n_ab;
    let n00 = images - n_a - n_b + n_ab;
    let mut score = 0.0;
    for (count, pa, pb) in [
        (n00, 1.0 - p_a, 1.0 - p_b),
        (n01, 1.0 - p_a, p_b),
        (n10, p_a, 1.0 - p_b),
        (n11, p_a, p_b),
    ] {
        if count != 0 {
            let joint = f64::from(count) / n;
            score += joint * (joint / (pa * pb)).ln();
        }
    }
    score
}

/// The largest vocabulary a tree is built over: every word pair is scored
/// and up to all of them kept (12 bytes each), 2.4 GB at 20 000 words.
pub const MAX_TREE_VOCABULARY: usize = 20_000;

/// Builds the tree from training bags of words exactly as openFABMAP does
/// (module docs). `lower_info_bound` (nats) drops weaker pairs; openFABMAP's
/// default is 0.0005. Errors: no training image, V < 2, or the kept pairs
/// do not span the vocabulary.
pub fn train_chow_liu(
    training: &BowSet,
    lower_info_bound: f64,
) -> Result<ChowLiuTree, FabmapError> {
    let v = training.vocabulary_size();
    if v < 2 {
        return Err(FabmapError::TooFewWords { found: v });
    }
    if v > MAX_TREE_VOCABULARY {
        return Err(FabmapError::TreeTooLarge {
            found: v,
            pairs: (v as u64) * (v as u64 - 1) / 2,
            max: MAX_TREE_VOCABULARY,
        });
    }
    let images = training.images();
    if images.is_empty() {
        return Err(FabmapError::NoTrainingImages);
    }
    let n_images = u32::try_from(images.len()).expect("fewer than 2^32 training images");
    // Postings: the images holding each word.
    let mut postings: Vec<Vec<u32>> = vec![Vec::new(); v];
    for (i, image) in images.iter().enumerate() {
        let i = u32::try_from(i).expect("fewer than 2^32 training images");
        for w in image.words() {
            postings[w.index()].push(i);
        }
    }
    let counts: Vec<u32> = postings
        .iter()
        .map(|p| u32::try_from(p.len()).expect("count <= number of images"))
        .collect();
    let marginal: Vec<f64> = counts
        .iter()
        .map(|&n| smoothed_marginal(n, n_images))
        .collect();

    // Scores of all pairs (a, b), a < b, row by row in parallel; each row
    // counts its co-occurrences from the postings of a. Rows are collected in
    // order, so the edge list is in (a, b) order whatever the thread count.
    let rows: Vec<Vec<Edge>> = (0..v)
        .into_par_iter()
        .map_init(
            || vec![0u32; v],
            |joint, a| {
                for &i in &postings[a] {
                    for w in images[i as usize].words() {
                        joint[w.index()] += 1;
                    }
                }
                let mut row = Vec::new();
                for b in a + 1..v {
                    let score = pair_score(
                        counts[a],
                        counts[b],
                        joint[b],
                        n_images,
                        marginal[a],
                        marginal[b],
                    );
                    // openFABMAP stores the score as f32 and compares that with the bound.
                    let score = score as f32;
                    if f64::from(score) >= lower_info_bound {
                        row.push(Edge {
                            a: a as u32,
                            b: b as u32,
                            score,
                        });
                    }
                }
                for &i in &postings[a] {
                    for w in images[i as usize].words() {
                        joint[w.index()] = 0;
                    }
                }
                row
            },
        )
        .collect();
    let mut edges: Vec<Edge> = rows.into_iter().flatten().collect();
    // Stable: tied scores keep (a, b) order, as std::list::sort does.
    edges.sort_by(|x, y| y.score.total_cmp(&x.score));

    let kept = kruskal(v, &edges);
    if kept.len() != v - 1 {
        return Err(FabmapError::TreeDoesNotSpan {
            kept: kept.len(),
            expected: v - 1,
            lower_info_bound,
        });
    }
    let root = kept[0].a as usize;

    // Orient the tree away from the root.
    let mut adjacency: Vec<Vec<u32>> = vec![Vec::new(); v];
    for e in &kept {
        adjacency[e.a as usize].push(e.b);
        adjacency[e.b as usize].push(e.a);
    }
    let mut parent: Vec<Option<usize>> = vec![None; v];
    parent[root] = Some(root);
    let mut queue = VecDeque::from([root]);
    while let Some(q) = queue.pop_front() {
        for &child in &adjacency[q] {
            let child = child as usize;
            if parent[child].is_none() {
                parent[child] = Some(q);
                queue.push_back(child);
            }
        }
    }

    let mut parents = Vec::with_capacity(v);
    let mut given_present = Vec::with_capacity(v);
    let mut given_absent = Vec::with_capacity(v);
    for q in 0..v {
        let p = parent[q].expect("a spanning tree reaches every word");
        parents.push(WordId(p as u32));
        if p == q {
            given_present.push(marginal[q]);
            given_absent.push(marginal[q]);
        } else {
            let both = count_common(&postings[q], &postings[p]);
            given_present.push(smoothed_conditional(both, counts[p]));
            given_absent.push(smoothed_conditional(counts[q] - both, n_images - counts[p]));
        }
    }
    ChowLiuTree::from_parts(parents, marginal, given_present, given_absent)
}

/// Kruskal's rule over edges in priority order: keeps each edge that joins
/// two components (the same edges openFABMAP's group relabelling keeps).
fn kruskal(v: usize, edges: &[Edge]) -> Vec<Edge> {
    let mut component: Vec<u32> = (0..v as u32).collect();
    fn find(component: &mut [u32], mut q: u32) -> u32 {
        while component[q as usize] != q {
            let up = component[component[q as usize] as usize];
            component[q as usize] = up;
            q = up;
        }
        q
    }
    let mut kept = Vec::with_capacity(v.saturating_sub(1));
    for e in edges {
        let ra = find(&mut component, e.a);
        let rb = find(&mut component, e.b);
        if ra != rb {
            component[rb as usize] = ra;
            kept.push(*e);
            if kept.len() + 1 == v {
                break;
            }
        }
    }
    kept
}

/// Number of common entries of two ascending lists.
fn count_common(x: &[u32], y: &[u32]) -> u32 {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < x.len() && j < y.len() {
        match x[i].cmp(&y[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                i += 1;
                j += 1;
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bow::BagOfWords;

    fn set(v: usize, images: &[&[u32]]) -> BowSet {
        BowSet::new(
            v,
            images
                .iter()
                .map(|w| BagOfWords::from_unsorted(w.iter().map(|&q| WordId(q)).collect()))
                .collect(),
        )
        .expect("words < v")
    }

    #[test]
    fn three_words_by_hand() {
        // Words 0 and 1 always together (2 of 4 images), word 2 in image 0 only.
        let training = set(3, &[&[0, 1, 2], &[0, 1], &[], &[]]);
        let tree = train_chow_liu(&training, 0.0005).expect("spans");
        // P(z=1) = 0.98 * n / 4 + 0.01.
        assert!((tree.marginals()[0] - 0.5).abs() < 1e-15);
        assert!((tree.marginals()[2] - 0.255).abs() < 1e-15);
        // Strongest pair (0, 1): root 0, 1's parent 0.
        assert_eq!(tree.root(), WordId(0));
        assert_eq!(tree.parents()[0], WordId(0));
        assert_eq!(tree.parents()[1], WordId(0));
        // Pairs (0, 2) and (1, 2) tie exactly; (0, 2) comes first.
        assert_eq!(tree.parents()[2], WordId(0));
        // P(z1 = 1 | z0 = 1) = 0.98 * 2 / 2 + 0.01; P(z1 = 1 | z0 = 0) = 0.01.
        assert!((tree.given_parent_present()[1] - 0.99).abs() < 1e-15);
        assert!((tree.given_parent_absent()[1] - 0.01).abs() < 1e-15);
        // P(z2 = 1 | z0 = 1) = 0.98 * 1 / 2 + 0.01.
        assert!((tree.given_parent_present()[2] - 0.5).abs() < 1e-15);
        assert_eq!(tree.given_parent_present()[0], tree.marginals()[0]);
    }

    #[test]
    fn pair_score_matches_hand_value() {
        // n_a = n_b = n_ab = 2 of 4: J11 = J00 = 0.5, smoothed P = 0.5,
        // score = 2 * 0.5 ln(0.5 / 0.25) = ln 2.
        let s = pair_score(2, 2, 2, 4, 0.5, 0.5);
        assert!((s - std::f64::consts::LN_2).abs() < 1e-15);
    }

    #[test]
    fn no_span_is_an_error() {
        let training = set(3, &[&[0, 1, 2], &[0, 1], &[], &[]]);
        assert!(matches!(
            train_chow_liu(&training, 10.0),
            Err(FabmapError::TreeDoesNotSpan {
                kept: 0,
                expected: 2,
                ..
            })
        ));
    }

    #[test]
    fn from_parts_rejects_cycles_and_two_roots() {
        let p = vec![0.5; 3];
        let cycle = vec![WordId(0), WordId(2), WordId(1)];
        assert!(matches!(
            ChowLiuTree::from_parts(cycle, p.clone(), p.clone(), p.clone()),
            Err(FabmapError::InvalidTree { word: 1, .. })
        ));
        let two_roots = vec![WordId(0), WordId(1), WordId(1)];
        assert!(matches!(
            ChowLiuTree::from_parts(two_roots, p.clone(), p.clone(), p),
            Err(FabmapError::InvalidTree { word: 1, .. })
        ));
    }
}
