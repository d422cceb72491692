//! Gaussian blobs of known position and σ are found there, at the scale the
//! box filters predict and with their σ recovered within 15 %.

mod common;

use common::{Blob, render};
use features::{SCALE_PER_BLOB_SIGMA, SurfConfig, extract};

/// Scale s = 1.2 L / 9 at which the paper's box-filter determinant (here
/// `Dxx²`, since `Dxx = Dyy` and `Dxy = 0` at a round blob's centre) peaks on
/// a Gaussian blob of `sigma`, found by brute-force summation of the filter
/// weights against the analytic blob over all admissible filter sides
/// L = 9, 15, 21, … and a parabola through the best three. Independent of the
/// crate: no integral image, octaves, sampling or interpolation code.
fn predicted_scale(sigma: f64) -> f64 {
    let response = |filter: i64| {
        let l = filter / 3;
        let b = (filter - 1) / 2;
        let mut sum = 0.0;
        for y in -(l - 1)..l {
            for x in -b..=b {
                let inner = (-(l / 2)..=(-(l / 2) + l - 1)).contains(&x);
                let w = if inner { -2.0 } else { 1.0 };
                sum += w * (-((x * x + y * y) as f64) / (2.0 * sigma * sigma)).exp();
            }
        }
        (sum / (filter * filter) as f64).powi(2)
    };
    let sizes: Vec<i64> = (1..45).map(|k| 3 * (2 * k + 1)).collect();
    let values: Vec<f64> = sizes.iter().map(|&l| response(l)).collect();
    let k = (1..values.len() - 1)
        .max_by(|&a, &b| values[a].total_cmp(&values[b]))
        .expect("non-empty");
    let (a, b, c) = (values[k - 1], values[k], values[k + 1]);
    let offset = 0.5 * (a - c) / (a - 2.0 * b + c);
    1.2 * (sizes[k] as f64 + 6.0 * offset) / 9.0
}

#[test]
fn each_blob_is_detected_at_its_position_and_predicted_scale() {
    // Sub-pixel centres; spacing keeps the responses of neighbours apart.
    let sigmas = [3.0, 4.5, 6.5, 9.0, 13.0, 18.0];
    let xs = [60.3, 130.7, 220.4, 335.2, 490.6, 720.1];
    let ys = [200.6, 199.2, 200.45, 201.8, 200.0, 199.7];
    let dark: Vec<Blob> = (0..6)
        .map(|i| Blob {
            x: xs[i],
            y: ys[i],
            sigma: sigmas[i],
            amplitude: -170.0,
        })
        .collect();
    let bright: Vec<Blob> = dark
        .iter()
        .map(|b| Blob {
            amplitude: 170.0,
            ..*b
        })
        .collect();
    for (background, blobs, laplacian_positive) in [(30.0, &bright, false), (220.0, &dark, true)] {
        let image = render(900, 400, background, blobs, false);
        let features = extract(&image, &SurfConfig::default(), false).expect("valid config");
        for b in blobs.iter() {
            let best = features
                .keypoints()
                .iter()
                .filter(|k| (f64::from(k.x_px) - b.x).hypot(f64::from(k.y_px) - b.y) < 2.0)
                .max_by(|p, q| p.response.total_cmp(&q.response))
                .unwrap_or_else(|| panic!("blob {b:?} not detected: {:?}", features.keypoints()));
            let err_px = (f64::from(best.x_px) - b.x).hypot(f64::from(best.y_px) - b.y);
            let expected = predicted_scale(b.sigma);
            let ratio = f64::from(best.scale) / expected;
            let sigma_error = f64::from(best.blob_sigma_px()) / b.sigma - 1.0;
            eprintln!(
                "blob σ_b={:4.1} bg={background:3}: position error {err_px:.3} px, scale {:.3} (box-filter prediction {expected:.3}, ratio {ratio:.3}; scale/σ_b {:.3}), blob σ error {:+.1} %",
                b.sigma,
                best.scale,
                f64::from(best.scale) / b.sigma,
                100.0 * sigma_error
            );
            assert!(
                err_px <= 0.5,
                "blob {b:?}: keypoint {best:?} is {err_px} px away"
            );
            assert!(
                (ratio - 1.0).abs() <= 0.15,
                "blob {b:?}: keypoint {best:?}, predicted scale {expected}"
            );
            assert!(
                sigma_error.abs() <= 0.15,
                "blob {b:?}: keypoint {best:?} gives σ {}",
                best.blob_sigma_px()
            );
            // A bright blob has a negative Laplacian, a dark one a positive.
            assert_eq!(
                best.laplacian_positive, laplacian_positive,
                "{b:?} {best:?}"
            );
        }
    }
}

#[test]
fn the_prediction_is_scale_covariant() {
    // The box-filter prediction itself must scale with σ (up to the
    // discreteness of small filters): s/σ_b constant within 10 %.
    let ratios: Vec<f64> = [4.0, 8.0, 16.0, 32.0]
        .iter()
        .map(|&s| predicted_scale(s) / s)
        .collect();
    for r in &ratios {
        assert!((r / ratios[3] - 1.0).abs() < 0.1, "{ratios:?}");
    }
}

#[test]
fn the_continuum_constant_is_the_limit_of_the_discrete_filters() {
    // SCALE_PER_BLOB_SIGMA comes from the erf expression in its doc comment;
    // the brute-force sum over the discrete filters must approach it as the
    // filters grow (their ±1 px quantisation of the lobes fades as 1/L).
    let at = |sigma: f64| predicted_scale(sigma) / sigma;
    let constant = f64::from(SCALE_PER_BLOB_SIGMA);
    let error_8 = (at(8.0) / constant - 1.0).abs();
    let error_32 = (at(32.0) / constant - 1.0).abs();
    assert!(error_32 < 0.02, "s/σ_b at σ_b = 32: {}", at(32.0));
    assert!(error_32 <= error_8, "{error_8} then {error_32}");
}
