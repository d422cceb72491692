//! Real photographs: the Oxford "graf" pair with its ground-truth homography
//! (fixture and provenance in `tests/fixtures/graf/`). Not panoramas: no wrap.

use features::{DescriptorKind, Features, Keypoint, SurfConfig, extract, to_gray};

/// The fixture folder, found at run time (cargo sets `CARGO_MANIFEST_DIR`
/// for the tests it runs), so a test binary reused from a build folder
/// shared by several checkouts reads this checkout's files.
fn fixtures() -> String {
    let crate_dir = std::env::var("CARGO_MANIFEST_DIR").expect("run by cargo");
    format!("{crate_dir}/tests/fixtures/graf")
}

fn load(name: &str) -> image::GrayImage {
    let image = image::open(format!("{}/{name}", fixtures())).expect("fixture present");
    to_gray(&image).expect("8-bit RGB")
}

/// The nine numbers between `<data>` and `</data>` of OpenCV's FileStorage XML.
fn homography() -> [f64; 9] {
    let xml =
        std::fs::read_to_string(format!("{}/H1to3p.xml", fixtures())).expect("fixture present");
    let start = xml.find("<data>").expect("a data element") + "<data>".len();
    let end = xml.find("</data>").expect("a data element");
    let values: Vec<f64> = xml[start..end]
        .split_whitespace()
        .map(|v| v.parse().expect("a number"))
        .collect();
    values.try_into().expect("nine numbers")
}

fn project(h: &[f64; 9], k: &Keypoint) -> (f64, f64) {
    let (x, y) = (f64::from(k.x_px), f64::from(k.y_px));
    let w = h[6] * x + h[7] * y + h[8];
    (
        (h[0] * x + h[1] * y + h[2]) / w,
        (h[3] * x + h[4] * y + h[5]) / w,
    )
}

fn distance_sq(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(u, v)| (u - v) * (u - v)).sum()
}

/// Nearest neighbour of each descriptor of `a` in `b`: (index, best
/// squared distance, second best squared distance).
fn nearest(a: &Features, b: &Features) -> Vec<(usize, f32, f32)> {
    (0..a.len())
        .map(|i| {
            let d = a.descriptor(i).expect("in range");
            let (mut best, mut first, mut second) = (0, f32::INFINITY, f32::INFINITY);
            for j in 0..b.len() {
                if std::env::var("SIGN").is_ok()
                    && a.keypoints()[i].laplacian_positive != b.keypoints()[j].laplacian_positive
                {
                    continue;
                }
                let e = distance_sq(d, b.descriptor(j).expect("in range"));
                if e < first {
                    (best, second, first) = (j, first, e);
                } else if e < second {
                    second = e;
                }
            }
            (best, first, second)
        })
        .collect()
}

/// Brute-force L2 matching with Lowe's ratio test (0.8) and a mutual check
/// (docs/design.md §3's default matching, written here independently of the
/// correspondences crate).
fn matches(a: &Features, b: &Features) -> Vec<(usize, usize)> {
    let ab = nearest(a, b);
    let ba = nearest(b, a);
    ab.iter()
        .enumerate()
        .filter(|&(i, &(j, first, second))| first < 0.64 * second && ba[j].0 == i)
        .map(|(i, &(j, _, _))| (i, j))
        .collect()
}

/// Repeatability, match count and fraction of matches within 3 px of the
/// homography projection.
struct Figures {
    keypoints: (usize, usize),
    repeatability: f64,
    matches: usize,
    precision: f64,
}

fn measure(g1: &image::GrayImage, g3: &image::GrayImage, config: &SurfConfig) -> Figures {
    let (w3, h3) = (f64::from(g3.width()), f64::from(g3.height()));
    let h = homography();
    let f1 = extract(g1, config, false).expect("valid config");
    let f3 = extract(g3, config, false).expect("valid config");
    // Repeatability: keypoints of image 1 projecting inside image 3 that have
    // a keypoint of image 3 within 3 px of the projection, over the smaller
    // of (image-1 keypoints projecting inside, image-3 keypoints).
    let inside: Vec<(f64, f64)> = f1
        .keypoints()
        .iter()
        .map(|k| project(&h, k))
        .filter(|&(x, y)| (0.0..w3).contains(&x) && (0.0..h3).contains(&y))
        .collect();
    let near =
        |x: f64, y: f64, q: &Keypoint| (f64::from(q.x_px) - x).hypot(f64::from(q.y_px) - y) <= 3.0;
    let repeated = inside
        .iter()
        .filter(|&&(x, y)| f3.keypoints().iter().any(|q| near(x, y, q)))
        .count();
    let m = matches(&f1, &f3);
    let correct = m
        .iter()
        .filter(|&&(i, j)| {
            let (x, y) = project(&h, &f1.keypoints()[i]);
            near(x, y, &f3.keypoints()[j])
        })
        .count();
    Figures {
        keypoints: (f1.len(), f3.len()),
        repeatability: repeated as f64 / inside.len().min(f3.len()).max(1) as f64,
        matches: m.len(),
        precision: correct as f64 / m.len().max(1) as f64,
    }
}

/// graf 1→3 combines a ~30° viewpoint change with an in-plane rotation of
/// about 20° (the homography's upper-left block), beyond upright SURF's
/// tolerance of about ±15° (Bay et al. 2008, §4.1), so the asserted figures
/// use oriented SURF; upright figures are printed for the record.
/// Threshold 0.004 (OpenCV's `hessianThreshold` ≈ 260).
#[test]
fn graf_matches_land_on_their_homography_projection() {
    let (g1, g3) = (load("graf1.png"), load("graf3.png"));
    for (upright, hessian_threshold) in [(false, 0.004), (true, 0.004), (true, 0.0004)] {
        for kind in [DescriptorKind::Surf64, DescriptorKind::Surf32] {
            let config = SurfConfig {
                descriptor: kind,
                upright,
                hessian_threshold,
                ..SurfConfig::default()
            };
            let f = measure(&g1, &g3, &config);
            eprintln!(
                "graf {kind:?} upright={upright} threshold={hessian_threshold}: {} / {} keypoints, repeatability {:.1} %, {} matches, {:.1} % within 3 px",
                f.keypoints.0,
                f.keypoints.1,
                100.0 * f.repeatability,
                f.matches,
                100.0 * f.precision
            );
            if !upright {
                assert!(
                    f.repeatability >= 0.3,
                    "{kind:?}: repeatability {:.3}",
                    f.repeatability
                );
                assert!(f.matches >= 40, "{kind:?}: only {} matches", f.matches);
                assert!(
                    f.precision >= 0.5,
                    "{kind:?}: only {:.1} % of matches within 3 px",
                    100.0 * f.precision
                );
            }
        }
    }
}
