//! Roll invariance at the seam of a panorama (docs/design.md §3: the image wraps
//! around in azimuth).

mod common;

use common::{Blob, random_blobs, render};
use features::{DescriptorKind, Features, SurfConfig, extract};

const WIDTH: u32 = 1024;
const HEIGHT: u32 = 256;

/// Rolls the image right by `k` columns: column x moves to (x + k) mod w.
fn roll(image: &image::GrayImage, k: u32) -> image::GrayImage {
    image::GrayImage::from_fn(image.width(), image.height(), |x, y| {
        *image.get_pixel((x + image.width() - k) % image.width(), y)
    })
}

/// A seeded textured panorama with blobs placed on the seams that rolling
/// by each of `rolls` creates (original column w − k becomes column 0).
fn panorama(rolls: &[u32]) -> image::GrayImage {
    let mut blobs = random_blobs(WIDTH, HEIGHT, 160, (2.5, 14.0), 17);
    for &k in rolls {
        for (y, sigma) in [(70.3, 4.0), (128.6, 9.0), (190.2, 6.0)] {
            blobs.push(Blob {
                x: f64::from(WIDTH - k) + 0.3,
                y,
                sigma,
                amplitude: 80.0,
            });
        }
    }
    render(WIDTH, HEIGHT, 120.0, &blobs, true)
}

/// Every keypoint of `a` shifted by `k` columns is a keypoint of `b`, one to
/// one, with the same row, scale, orientation and descriptor (1e-4).
fn assert_shifted(a: &Features, b: &Features, k: u32) {
    assert_eq!(a.len(), b.len(), "roll {k}: keypoint counts differ");
    let w = WIDTH as f32;
    let mut used = vec![false; b.len()];
    for (i, p) in a.keypoints().iter().enumerate() {
        let x = (p.x_px + k as f32) % w;
        let j = b
            .keypoints()
            .iter()
            .enumerate()
            .position(|(j, q)| {
                let dx = (q.x_px - x).abs();
                !used[j]
                    && dx.min(w - dx) < 1e-3
                    && (q.y_px - p.y_px).abs() < 1e-4
                    && (q.scale - p.scale).abs() < 1e-5
            })
            .unwrap_or_else(|| panic!("roll {k}: keypoint {p:?} has no shifted copy"));
        used[j] = true;
        let q = &b.keypoints()[j];
        assert!(
            (q.orientation_rad - p.orientation_rad).abs() < 1e-5,
            "roll {k}: {p:?} vs {q:?}"
        );
        assert_eq!(q.laplacian_positive, p.laplacian_positive);
        let (da, db) = (
            a.descriptor(i).expect("in range"),
            b.descriptor(j).expect("in range"),
        );
        let worst = da
            .iter()
            .zip(db)
            .map(|(u, v)| (u - v).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst < 1e-4,
            "roll {k}: descriptor of {p:?} differs by {worst}"
        );
    }
}

#[test]
fn rolling_a_panorama_shifts_its_features() {
    // Multiples of the coarsest sampling step (8 with the defaults).
    let rolls = [8, 200, 512, 1000];
    let image = panorama(&rolls);
    for config in [
        SurfConfig::default(),
        SurfConfig {
            upright: false,
            descriptor: DescriptorKind::Surf64,
            ..SurfConfig::default()
        },
    ] {
        let original = extract(&image, &config, true).expect("valid config");
        assert!(
            original.len() > 100,
            "texture too poor: {} keypoints",
            original.len()
        );
        for &k in &rolls {
            let rolled = extract(&roll(&image, k), &config, true).expect("valid config");
            // The seam of the rolled image cuts through the blobs placed at
            // original column w − k: some keypoints sit right on it.
            let on_seam = rolled
                .keypoints()
                .iter()
                .filter(|p| p.x_px < 2.0 || p.x_px > WIDTH as f32 - 2.0)
                .count();
            assert!(
                on_seam >= 2,
                "roll {k}: only {on_seam} keypoints on the seam"
            );
            assert_shifted(&original, &rolled, k);
        }
    }
}

#[test]
fn without_wrap_the_seam_loses_features() {
    // Control: the same panorama treated as a flat image cannot see across
    // the edges, so the blobs cut by the edge of a rolled copy are lost.
    let image = panorama(&[512]);
    let config = SurfConfig::default();
    let wrapped = extract(&roll(&image, 512), &config, true).expect("valid");
    let flat = extract(&roll(&image, 512), &config, false).expect("valid");
    // Without wrap, the smallest triple of filters (9, 15, 21) needs its ±1
    // neighbours' 21-pixel filter inside the image: x ≥ 1 + 10 − 0.5 (the
    // interpolated offset stays below half a step).
    let near_edge = |f: &Features| {
        f.keypoints()
            .iter()
            .filter(|p| p.x_px < 10.0 || p.x_px > WIDTH as f32 - 10.0)
            .count()
    };
    assert!(
        near_edge(&wrapped) > near_edge(&flat),
        "{} vs {}",
        near_edge(&wrapped),
        near_edge(&flat)
    );
    assert_eq!(
        near_edge(&flat),
        0,
        "a flat image has no keypoints within 10 px of its edges"
    );
}

#[test]
fn any_roll_is_exact_at_step_one_and_close_in_the_coarse_octaves() {
    // Octave o samples every 2^o-th column (initial step 1), so a roll by k
    // keeps an octave's sample grid on the content only when 2^o divides k.
    // With one octave (step 1) every roll is exact; with the default four,
    // a roll by an odd k moves the coarse octaves' samples relative to the
    // content and their keypoints move by the interpolation's error.
    let rolls = [3, 101, 517];
    let image = panorama(&rolls);
    let one_octave = SurfConfig {
        octaves: 1,
        ..SurfConfig::default()
    };
    let original = extract(&image, &one_octave, true).expect("valid config");
    assert!(original.len() > 15, "{} keypoints", original.len());
    for &k in &rolls {
        let rolled = extract(&roll(&image, k), &one_octave, true).expect("valid config");
        assert_shifted(&original, &rolled, k);
    }

    let config = SurfConfig::default();
    let original = extract(&image, &config, true).expect("valid config");
    let w = WIDTH as f32;
    for &k in &rolls {
        let rolled = extract(&roll(&image, k), &config, true).expect("valid config");
        let close = original
            .keypoints()
            .iter()
            .filter(|p| {
                let x = (p.x_px + k as f32) % w;
                rolled.keypoints().iter().any(|q| {
                    let dx = (q.x_px - x).abs();
                    dx.min(w - dx).hypot(q.y_px - p.y_px) < 0.1 * p.scale
                        && (q.scale / p.scale - 1.0).abs() < 0.1
                })
            })
            .count();
        let fraction = close as f64 / original.len() as f64;
        eprintln!(
            "roll {k}: {close} of {} keypoints within 0.1 s and 10 % scale ({} in the rolled image)",
            original.len(),
            rolled.len()
        );
        assert!(fraction > 0.9, "roll {k}: only {fraction:.3} close");
    }
}
