//! The stages together on rendered images (docs/homes.md §6, issue 3): SURF
//! matches between panoramas a few tens of centimetres apart mostly satisfy
//! the planar epipolar constraint of the ground-truth pose; panoramas of
//! different homes give few matches; and the fast matcher returns exactly
//! the naive reference's matches on these real `surf32` descriptors.

use dataset::{BearingPair, CameraModel, RelativePose};
use homesim::{HomesimConfig, Scenario};

/// Two pixels of a 1024-wide panorama, radians.
const TWO_PIXELS_RAD: f64 = 2.0 * std::f64::consts::TAU / 1024.0;

struct Extracted {
    features: features::Features,
    laplacian: Vec<bool>,
}

fn extract(scenario: &Scenario, run: usize, image: usize) -> Extracted {
    let picture = scenario.render(run, image);
    let features =
        features::extract(&picture, &features::SurfConfig::default(), true).expect("extracts");
    let laplacian = features
        .keypoints()
        .iter()
        .map(|k| k.laplacian_positive)
        .collect();
    Extracted {
        features,
        laplacian,
    }
}

fn set(e: &Extracted) -> correspondences::DescriptorSet<'_> {
    correspondences::DescriptorSet::new(
        e.features.descriptors(),
        e.features.dim(),
        Some(&e.laplacian),
    )
    .expect("valid descriptors")
}

/// The default matcher's matches, checked against the naive reference for
/// every first pass.
fn matches(a: &Extracted, b: &Extracted) -> Vec<correspondences::Match> {
    use correspondences::{FirstPass, MatchConfig};
    let config = MatchConfig::default();
    let naive =
        correspondences::match_descriptors_naive(&set(a), &set(b), &config).expect("matches");
    for first_pass in [
        FirstPass::F32,
        FirstPass::Int8,
        FirstPass::Int16,
        FirstPass::Bf16,
    ] {
        let config = MatchConfig {
            first_pass,
            ..config
        };
        let fast = correspondences::match_descriptors(&set(a), &set(b), &config).expect("matches");
        assert_eq!(
            fast.len(),
            naive.len(),
            "fast ({first_pass:?}) and naive matchers agree on real descriptors"
        );
        for (f, n) in fast.iter().zip(&naive) {
            assert_eq!((f.i, f.j), (n.i, n.j), "{first_pass:?}");
            assert!((f.distance - n.distance).abs() <= 1e-5, "{first_pass:?}");
        }
    }
    naive
}

#[test]
fn rendered_pairs_fit_the_ground_truth_and_homes_differ() {
    let scenario = Scenario::generate(&HomesimConfig::quick()).expect("quick scenario");
    let camera = CameraModel::Equirectangular(*scenario.camera());
    let runs = scenario.runs();
    // Pairs of consecutive-ish images of the same run, 0.2-0.6 m apart.
    let mut near = Vec::new();
    for (r, run) in runs.iter().enumerate() {
        let shots = &run.images;
        let mut k = 0;
        while k + 1 < shots.len()
            && near
                .iter()
                .filter(|p: &&(usize, usize, usize)| p.0 == r)
                .count()
                < 4
        {
            let partner = (k + 1..shots.len()).find(|&j| {
                let d = shots[k].true_pose.distance_m(&shots[j].true_pose);
                (0.2..=0.6).contains(&d)
            });
            if let Some(j) = partner {
                near.push((r, k, j));
                k = j + 7;
            } else {
                k += 1;
            }
        }
    }
    assert!(near.len() >= 8, "the quick runs hold near pairs: {near:?}");
    let (mut consistent, mut total, mut same_home_matches) = (0usize, 0usize, 0usize);
    for &(r, i, j) in &near {
        let (a, b) = (extract(&scenario, r, i), extract(&scenario, r, j));
        let found = matches(&a, &b);
        let truth =
            RelativePose::from_world(&runs[r].images[i].true_pose, &runs[r].images[j].true_pose);
        let model = pose::PlanarEssential::from_pose(&truth);
        let (bi, bj) = (a.features.bearings(&camera), b.features.bearings(&camera));
        for m in &found {
            let pair = BearingPair {
                in_i: bi[m.i as usize],
                in_j: bj[m.j as usize],
            };
            total += 1;
            consistent += usize::from(model.sampson_distance_rad(&pair) < TWO_PIXELS_RAD);
        }
        same_home_matches += found.len();
    }
    let fraction = consistent as f64 / total.max(1) as f64;
    eprintln!(
        "near pairs: {} pairs, {total} matches, {:.1} % within 2 px of the true epipolar geometry",
        near.len(),
        100.0 * fraction
    );
    assert!(
        fraction > 0.5,
        "most matches fit the true pose: {fraction:.3}"
    );

    // Cross-home pairs: image k of one evaluation run against image k of another.
    let evaluation: Vec<usize> = (0..runs.len())
        .filter(|&r| runs[r].role == dataset::RunRole::Evaluation)
        .collect();
    let mut cross_matches = 0usize;
    let mut cross_pairs = 0usize;
    for (x, &ra) in evaluation.iter().enumerate() {
        for &rb in &evaluation[x + 1..] {
            for k in [5usize, 25, 45] {
                let (a, b) = (extract(&scenario, ra, k), extract(&scenario, rb, k));
                cross_matches += matches(&a, &b).len();
                cross_pairs += 1;
            }
        }
    }
    let same_mean = same_home_matches as f64 / near.len() as f64;
    let cross_mean = cross_matches as f64 / cross_pairs as f64;
    eprintln!("matches per pair: near same-home {same_mean:.1}, cross-home {cross_mean:.1}");
    assert!(
        cross_mean < 0.3 * same_mean,
        "cross-home pairs give few matches: {cross_mean:.1} vs {same_mean:.1}"
    );
}
