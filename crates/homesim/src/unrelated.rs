//! Images that cannot alias with any home: a panorama-sized mosaic of
//! procedural textures (posters, labels, book spines, fabric, leaves, wood,
//! fronts) drawn from seeds that no home draws, with no photo crop and no
//! room geometry, through the same camera (blur, gamma, sensor noise). The
//! report matches them with evaluation images to show what matches and
//! RANSAC inliers between truly unrelated images look like, next to the
//! cross-home pairs (`docs/homes.md` §6).

use image::GrayImage;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::config::HomesimConfig;
use crate::scene::mix;
use crate::texture::{Texture, TextureSpec};
use crate::{HomesimError, render};

/// Keeps the control images' seeds apart from every home's.
const UNRELATED_SALT: u64 = 0x0a11_a5ed_c0de;

/// The `index`-th unrelated image for a scenario's config: the camera's
/// size, a pure function of `(config.seed, index)`.
pub fn unrelated_panorama(config: &HomesimConfig, index: u64) -> Result<GrayImage, HomesimError> {
    config.validate()?;
    let (w, h) = (
        config.camera.width_px as usize,
        config.camera.height_px as usize,
    );
    let mut rng = Pcg64Mcg::seed_from_u64(mix(&[config.seed, UNRELATED_SALT, index]));
    let side = (config.texture_px / 2).max(16);
    let background = rng.random_range(0.15..0.6f32);
    // Column-major radiance, as the renderer accumulates it.
    let mut accum = vec![background; w * h];
    let tiles = rng.random_range(10..22);
    for _ in 0..tiles {
        let seed = mix(&[config.seed, UNRELATED_SALT, index, rng.random::<u64>()]);
        let albedo = rng.random_range(0.15..0.85f32);
        let spec = match rng.random_range(0..7) {
            0 => TextureSpec::Poster { seed },
            1 => TextureSpec::Label { seed },
            2 => TextureSpec::Bookshelf { seed },
            3 => TextureSpec::Fabric { albedo, seed },
            4 => TextureSpec::Leaves { seed },
            5 => TextureSpec::Wood { albedo, seed },
            _ => TextureSpec::Fronts { albedo, seed },
        };
        let texture = Texture::build(&spec, side)?;
        let tw = rng.random_range(w / 40..w / 6).max(4);
        let th = rng.random_range(h / 8..h / 2).max(4);
        let x0 = rng.random_range(0..w);
        let y0 = rng.random_range(0..h - th.min(h - 1));
        let light = rng.random_range(0.4..1.0f32);
        let s = side as f64;
        let foot = (s / tw.min(th) as f64) as f32;
        for dx in 0..tw {
            let c = (x0 + dx) % w;
            let u = (dx as f64 + 0.5) / tw as f64 * s;
            for dy in 0..th.min(h - y0) {
                let v = (dy as f64 + 0.5) / th as f64 * s;
                accum[c * h + y0 + dy] = texture.sample(u, v, foot, false) * light;
            }
        }
    }
    Ok(render::expose(
        config,
        &mut accum,
        w,
        h,
        config.render.exposure as f32,
        mix(&[config.seed, UNRELATED_SALT, index, 0x4e]),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unrelated_images_are_seeded_textured_and_distinct() {
        let config = HomesimConfig::tiny();
        let a = unrelated_panorama(&config, 0).expect("renders");
        let b = unrelated_panorama(&config, 0).expect("renders");
        let c = unrelated_panorama(&config, 1).expect("renders");
        assert_eq!(a.dimensions(), (256, 64));
        assert_eq!(a.as_raw(), b.as_raw());
        assert_ne!(a.as_raw(), c.as_raw());
        // Texture, not a flat field: many distinct grey levels.
        let mut levels = std::collections::BTreeSet::new();
        levels.extend(a.as_raw().iter().copied());
        assert!(levels.len() > 60, "{} grey levels", levels.len());
    }
}
