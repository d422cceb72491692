//! Procedural and photographic textures with mip-maps (`docs/homes.md` §3).
//!
//! Values are linear albedo in [0, 1]. Every procedural texture is a pure
//! function of its [`TextureSpec`] and the texture size, and tiles seamlessly
//! (periodic noise, motifs that divide the side), so walls can repeat it.

use std::sync::OnceLock;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::HomesimError;

/// Real photographs embedded in the crate (licences in
/// `assets/textures/README.md`): name and encoded bytes.
const PHOTOS: [(&str, &[u8]); 11] = [
    ("brick", include_bytes!("../assets/textures/brick.png")),
    ("gravel", include_bytes!("../assets/textures/gravel.png")),
    ("grass", include_bytes!("../assets/textures/grass.png")),
    ("chelsea", include_bytes!("../assets/textures/chelsea.png")),
    ("coffee", include_bytes!("../assets/textures/coffee.png")),
    ("rocket", include_bytes!("../assets/textures/rocket.jpg")),
    ("camera", include_bytes!("../assets/textures/camera.png")),
    (
        "hubble",
        include_bytes!("../assets/textures/hubble_deep_field.jpg"),
    ),
    (
        "clock",
        include_bytes!("../assets/textures/clock_motion.png"),
    ),
    ("coins", include_bytes!("../assets/textures/coins.png")),
    ("text", include_bytes!("../assets/textures/text.png")),
];

/// How many cells each photo is cut into per axis. Every cell belongs to
/// one home of a scenario ([`photo_cells`]), and a home's crops stay inside
/// its own cells, so no two homes show the same part of a photo.
pub(crate) const PHOTO_CELLS: u8 = 3;

/// A decoded photo at its own resolution: linear grey values, row-major.
struct Photo {
    values: Vec<f32>,
    width: usize,
    height: usize,
}

impl Photo {
    /// Bilinear sample at pixel coordinates (pixel centres at integer + 0.5), clamped.
    fn sample(&self, x: f32, y: f32) -> f32 {
        let x = (x - 0.5).clamp(0.0, (self.width - 1) as f32);
        let y = (y - 0.5).clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let v = |xx: usize, yy: usize| self.values[yy * self.width + xx];
        let top = v(x0, y0) + (v(x1, y0) - v(x0, y0)) * fx;
        let bottom = v(x0, y1) + (v(x1, y1) - v(x0, y1)) * fx;
        top + (bottom - top) * fy
    }
}

static DECODED: OnceLock<Result<Vec<Photo>, String>> = OnceLock::new();

fn photos() -> Result<&'static [Photo], HomesimError> {
    DECODED
        .get_or_init(|| {
            PHOTOS
                .iter()
                .map(|(name, bytes)| {
                    let img = image::load_from_memory(bytes)
                        .map_err(|e| format!("{name}: {e}"))?
                        .to_luma8();
                    let values = img
                        .as_raw()
                        .iter()
                        .map(|&v| (v as f32 / 255.0).powf(2.2))
                        .collect();
                    Ok(Photo {
                        values,
                        width: img.width() as usize,
                        height: img.height() as usize,
                    })
                })
                .collect()
        })
        .as_deref()
        .map_err(|message| HomesimError::Texture {
            what: "embedded photo".into(),
            message: message.clone(),
        })
}

/// Number of embedded photos.
pub(crate) const PHOTO_COUNT: usize = PHOTOS.len();

/// A crop of an embedded photo with a turn and a tone change: the
/// photographic pool that never runs out (`docs/homes.md` §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PhotoCrop {
    /// Index into the embedded photos.
    pub(crate) photo: u8,
    /// The cell of the photo (row-major in a [`PHOTO_CELLS`]² grid) the crop lies in.
    pub(crate) cell: u8,
    /// The crop in the photo, as fractions of its width and height: `[u0, v0, u1, v1]`.
    pub(crate) rect: [f32; 4],
    /// Quarter turns (0–3), plus 4 for a mirror image.
    pub(crate) turn: u8,
    /// Tone change: value = gain · value^gamma.
    pub(crate) gain: f32,
    pub(crate) gamma: f32,
}

impl PhotoCrop {
    /// A random crop inside `cell` of `photo`: at least half the cell's side.
    pub(crate) fn random(photo: u8, cell: u8, rng: &mut Pcg64Mcg) -> Self {
        let c = PHOTO_CELLS as f32;
        let (cx, cy) = (
            (cell % PHOTO_CELLS) as f32 / c,
            (cell / PHOTO_CELLS) as f32 / c,
        );
        let w = rng.random_range(0.5..=1.0f32) / c;
        let h = rng.random_range(0.5..=1.0f32) / c;
        let u0 = cx + rng.random_range(0.0..=1.0 / c - w);
        let v0 = cy + rng.random_range(0.0..=1.0 / c - h);
        Self {
            photo,
            cell,
            rect: [u0, v0, u0 + w, v0 + h],
            turn: rng.random_range(0..8),
            gain: rng.random_range(0.6..1.15),
            gamma: rng.random_range(0.7..1.4),
        }
    }

    /// Width / height of the crop as shown (after the turn).
    pub(crate) fn aspect(&self) -> Result<f64, HomesimError> {
        let photo = photo(self.photo as usize)?;
        let w = (self.rect[2] - self.rect[0]) as f64 * photo.width as f64;
        let h = (self.rect[3] - self.rect[1]) as f64 * photo.height as f64;
        Ok(if self.turn % 2 == 1 { h / w } else { w / h })
    }

    fn build(&self, n: usize) -> Result<Vec<f32>, HomesimError> {
        let photo = photo(self.photo as usize)?;
        let [u0, v0, u1, v1] = self.rect;
        let mut out = vec![0.0; n * n];
        for y in 0..n {
            for x in 0..n {
                let (s, t) = ((x as f32 + 0.5) / n as f32, (y as f32 + 0.5) / n as f32);
                let (s, t) = if self.turn >= 4 { (1.0 - s, t) } else { (s, t) };
                let (s, t) = match self.turn % 4 {
                    0 => (s, t),
                    1 => (t, 1.0 - s),
                    2 => (1.0 - s, 1.0 - t),
                    _ => (1.0 - t, s),
                };
                let px = (u0 + (u1 - u0) * s) * photo.width as f32;
                let py = (v0 + (v1 - v0) * t) * photo.height as f32;
                out[y * n + x] =
                    (self.gain * photo.sample(px, py).powf(self.gamma)).clamp(0.0, 1.0);
            }
        }
        Ok(out)
    }
}

fn photo(index: usize) -> Result<&'static Photo, HomesimError> {
    photos()?.get(index).ok_or(HomesimError::Texture {
        what: format!("photo {index}"),
        message: format!("only {} photos are embedded", PHOTOS.len()),
    })
}

/// What a texture looks like; the seed makes it unique.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum TextureSpec {
    /// Plain paint of the given brightness with faint noise (few features).
    Paint { albedo: f32, seed: u64 },
    /// A repeating motif (repetitive structure).
    Wallpaper { albedo: f32, seed: u64 },
    /// Blobs, strokes, shapes and sometimes a printed title at several
    /// scales (rich in features).
    Poster { seed: u64 },
    /// Rows of book spines with printed titles on shelves.
    Bookshelf { seed: u64 },
    /// Square tiles with grout lines.
    Tiles { albedo: f32, seed: u64 },
    /// Planks with wood grain.
    Wood { albedo: f32, seed: u64 },
    /// A window: frame and glazing bars in one of many layouts over a view
    /// outside (sky, buildings, trees), brighter than any lit wall.
    Window { seed: u64 },
    /// Woven cloth with faint stripes (sofas, beds, curtains).
    Fabric { albedo: f32, seed: u64 },
    /// Head, shirt and trousers of a person, to be stretched over a box side.
    Person { seed: u64 },
    /// A crop of an embedded photograph (posters, rugs, pictures).
    PhotoCrop(PhotoCrop),
    /// Foliage: overlapping leaves on a dark ground (plants).
    Leaves { seed: u64 },
    /// Cupboard doors and drawers with gaps and handles (kitchen fronts,
    /// wardrobes, cabinets).
    Fronts { albedo: f32, seed: u64 },
    /// A door leaf in one of several panel styles, with a handle.
    Door { albedo: f32, seed: u64 },
    /// Radiator ribs: narrow vertical fins.
    Ribs { albedo: f32, seed: u64 },
    /// Packaging: colour bands, a brand word, small print, a logo (boxes,
    /// bottles, tins on surfaces).
    Label { seed: u64 },
    /// A uniform value (markers).
    Uniform { albedo: f32 },
}

impl TextureSpec {
    /// Side of the texture, pixels, given the configured `texture_px`: small
    /// objects' textures at half size, uniform ones tiny.
    pub(crate) fn side(&self, texture_px: u32) -> u32 {
        match self {
            TextureSpec::Label { .. } | TextureSpec::Leaves { .. } | TextureSpec::Person { .. } => {
                (texture_px / 2).max(16)
            }
            TextureSpec::Uniform { .. } => 4,
            _ => texture_px,
        }
    }

    /// What makes this texture unique, for checking that homes share none:
    /// the seed of a procedural texture, the photo cell of a crop, `None`
    /// for generic ones (uniform values).
    #[cfg(test)]
    pub(crate) fn content(&self) -> Option<(u64, u64)> {
        use TextureSpec::*;
        match *self {
            Paint { seed, .. }
            | Wallpaper { seed, .. }
            | Poster { seed }
            | Bookshelf { seed }
            | Tiles { seed, .. }
            | Wood { seed, .. }
            | Window { seed }
            | Fabric { seed, .. }
            | Person { seed }
            | Leaves { seed }
            | Fronts { seed, .. }
            | Door { seed, .. }
            | Ribs { seed, .. }
            | Label { seed } => Some((0, seed)),
            PhotoCrop(crop) => Some((1 + crop.photo as u64, crop.cell as u64)),
            Uniform { .. } => None,
        }
    }
}

/// One mip level: `side × side` values, row-major.
struct Level {
    side: u32,
    values: Vec<f32>,
}

/// A square texture with its mip chain (level 0 full size, each next level
/// the 2×2 box average of the previous).
pub(crate) struct Texture {
    levels: Vec<Level>,
}

impl Texture {
    /// Builds the texture of a spec at `side × side` pixels.
    pub(crate) fn build(spec: &TextureSpec, side: u32) -> Result<Self, HomesimError> {
        let n = side as usize;
        let values = match *spec {
            TextureSpec::Paint { albedo, seed } => paint(n, albedo, seed),
            TextureSpec::Wallpaper { albedo, seed } => wallpaper(n, albedo, seed),
            TextureSpec::Poster { seed } => poster(n, seed),
            TextureSpec::Bookshelf { seed } => bookshelf(n, seed),
            TextureSpec::Tiles { albedo, seed } => tiles(n, albedo, seed),
            TextureSpec::Wood { albedo, seed } => wood(n, albedo, seed),
            TextureSpec::Window { seed } => window(n, seed),
            TextureSpec::Fabric { albedo, seed } => fabric(n, albedo, seed),
            TextureSpec::Person { seed } => person(n, seed),
            TextureSpec::PhotoCrop(crop) => crop.build(n)?,
            TextureSpec::Leaves { seed } => leaves(n, seed),
            TextureSpec::Fronts { albedo, seed } => fronts(n, albedo, seed),
            TextureSpec::Label { seed } => label(n, seed),
            TextureSpec::Door { albedo, seed } => door(n, albedo, seed),
            TextureSpec::Ribs { albedo, seed } => ribs(n, albedo, seed),
            TextureSpec::Uniform { albedo } => vec![albedo; n * n],
        };
        Ok(Self::from_level0(side, values))
    }

    fn from_level0(side: u32, values: Vec<f32>) -> Self {
        let mut levels = vec![Level { side, values }];
        while let Some(last) = levels.last()
            && last.side > 1
        {
            let s = last.side as usize;
            let h = s / 2;
            let mut next = vec![0.0f32; h * h];
            for y in 0..h {
                for x in 0..h {
                    let a = &last.values;
                    next[y * h + x] = 0.25
                        * (a[2 * y * s + 2 * x]
                            + a[2 * y * s + 2 * x + 1]
                            + a[(2 * y + 1) * s + 2 * x]
                            + a[(2 * y + 1) * s + 2 * x + 1]);
                }
            }
            levels.push(Level {
                side: h as u32,
                values: next,
            });
        }
        Self { levels }
    }

    /// Side of level 0, pixels.
    pub(crate) fn side(&self) -> u32 {
        self.levels[0].side
    }

    /// Mean value of level 0 (the value seen from very far away).
    #[cfg(test)]
    pub(crate) fn mean(&self) -> f32 {
        let last = self
            .levels
            .last()
            .expect("a texture has at least one level");
        last.values[0]
    }

    /// Bilinear sample at level-0 texel coordinates `(u, v)` (0 = left/top
    /// edge, `side` = right/bottom edge) on the mip level whose texel matches
    /// `footprint` level-0 texels. `wrap` repeats the texture, otherwise the
    /// edge texels are clamped.
    #[inline]
    pub(crate) fn sample(&self, u: f64, v: f64, footprint: f32, wrap: bool) -> f32 {
        // floor(log2(footprint · √2)) from the float's exponent: round-to-nearest level.
        let bits = (footprint * std::f32::consts::SQRT_2).max(1.0).to_bits();
        let level = (((bits >> 23) & 0xff) as usize)
            .saturating_sub(127)
            .min(self.levels.len() - 1);
        let lv = &self.levels[level];
        let scale = 1.0 / (1u32 << level) as f64;
        let x = u * scale - 0.5;
        let y = v * scale - 0.5;
        // floor() by truncation after an offset: a call to floor is not
        // inlined on baseline x86-64, and coordinates stay far above -OFFSET.
        const OFFSET: i64 = 1 << 30;
        let xi = (x + OFFSET as f64) as i64 - OFFSET;
        let yi = (y + OFFSET as f64) as i64 - OFFSET;
        let fx = (x - xi as f64) as f32;
        let fy = (y - yi as f64) as f32;
        let side = lv.side as i64;
        let (x0, x1, y0, y1) = if wrap {
            let m = side - 1;
            let x0 = xi & m;
            let y0 = yi & m;
            (x0, (x0 + 1) & m, y0, (y0 + 1) & m)
        } else {
            let c = |a: i64| a.clamp(0, side - 1);
            (c(xi), c(xi + 1), c(yi), c(yi + 1))
        };
        let s = lv.side as usize;
        let vals = &lv.values;
        let (r0, r1) = (y0 as usize * s, y1 as usize * s);
        let a = vals[r0 + x0 as usize];
        let b = vals[r0 + x1 as usize];
        let c = vals[r1 + x0 as usize];
        let d = vals[r1 + x1 as usize];
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        top + (bottom - top) * fy
    }
}

fn rng(seed: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed)
}

/// Periodic value noise with `cells` lattice cells across the texture,
/// smoothstep-interpolated, values in [0, 1].
fn value_noise(n: usize, cells: usize, rng: &mut Pcg64Mcg) -> Vec<f32> {
    let cells = cells.clamp(1, n);
    let lattice: Vec<f32> = (0..cells * cells).map(|_| rng.random::<f32>()).collect();
    let mut out = vec![0.0; n * n];
    for y in 0..n {
        let gy = y as f32 * cells as f32 / n as f32;
        // Non-negative, so truncation is floor.
        let iy = gy as usize % cells;
        let fy = smooth(gy - (gy as usize) as f32);
        let iy1 = (iy + 1) % cells;
        for x in 0..n {
            let gx = x as f32 * cells as f32 / n as f32;
            let ix = gx as usize % cells;
            let fx = smooth(gx - (gx as usize) as f32);
            let ix1 = (ix + 1) % cells;
            let a = lattice[iy * cells + ix];
            let b = lattice[iy * cells + ix1];
            let c = lattice[iy1 * cells + ix];
            let d = lattice[iy1 * cells + ix1];
            let top = a + (b - a) * fx;
            let bottom = c + (d - c) * fx;
            out[y * n + x] = top + (bottom - top) * fy;
        }
    }
    out
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Fractal noise: octaves of value noise, centred on 0, amplitude about ±0.5.
fn fractal_noise(n: usize, base_cells: usize, octaves: usize, rng: &mut Pcg64Mcg) -> Vec<f32> {
    let mut out = vec![0.0; n * n];
    let mut amplitude = 0.5;
    let mut total = 0.0;
    for o in 0..octaves {
        let layer = value_noise(n, base_cells << o, rng);
        for (acc, v) in out.iter_mut().zip(layer) {
            *acc += amplitude * (v - 0.5);
        }
        total += amplitude;
        amplitude *= 0.5;
    }
    for v in &mut out {
        *v /= total;
    }
    out
}

fn paint(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let noise = fractal_noise(n, 2, 4, &mut r);
    noise
        .iter()
        .map(|v| (albedo * (1.0 + 0.06 * v)).clamp(0.0, 1.0))
        .collect()
}

/// Fills a shape given by its signed-distance-like inside test, with
/// coverage anti-aliasing by 2×2 subsamples.
fn fill(
    img: &mut [f32],
    n: usize,
    value: f32,
    wrap: bool,
    bbox: [f32; 4],
    inside: impl Fn(f32, f32) -> bool,
) {
    let [x0, y0, x1, y1] = bbox;
    let (xa, xb) = (x0.floor() as i64, x1.ceil() as i64);
    let (ya, yb) = (y0.floor() as i64, y1.ceil() as i64);
    for yi in ya..=yb {
        for xi in xa..=xb {
            let mut cover = 0.0;
            for (dx, dy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                if inside(xi as f32 + dx, yi as f32 + dy) {
                    cover += 0.25;
                }
            }
            if cover == 0.0 {
                continue;
            }
            let (x, y) = if wrap {
                (xi.rem_euclid(n as i64), yi.rem_euclid(n as i64))
            } else if xi < 0 || yi < 0 || xi >= n as i64 || yi >= n as i64 {
                continue;
            } else {
                (xi, yi)
            };
            let p = &mut img[y as usize * n + x as usize];
            *p += (value - *p) * cover;
        }
    }
}

fn circle(img: &mut [f32], n: usize, c: [f32; 2], r: f32, value: f32, wrap: bool) {
    let bbox = [c[0] - r, c[1] - r, c[0] + r, c[1] + r];
    fill(img, n, value, wrap, bbox, |x, y| {
        (x - c[0]).powi(2) + (y - c[1]).powi(2) <= r * r
    });
}

fn rect(img: &mut [f32], n: usize, r: [f32; 4], value: f32, wrap: bool) {
    fill(img, n, value, wrap, r, |x, y| {
        x >= r[0] && x <= r[2] && y >= r[1] && y <= r[3]
    });
}

/// A thick segment from `a` to `b`.
fn stroke(img: &mut [f32], n: usize, a: [f32; 2], b: [f32; 2], w: f32, value: f32, wrap: bool) {
    let bbox = [
        a[0].min(b[0]) - w,
        a[1].min(b[1]) - w,
        a[0].max(b[0]) + w,
        a[1].max(b[1]) + w,
    ];
    let d = [b[0] - a[0], b[1] - a[1]];
    let len_sq = (d[0] * d[0] + d[1] * d[1]).max(1e-6);
    fill(img, n, value, wrap, bbox, |x, y| {
        let t = (((x - a[0]) * d[0] + (y - a[1]) * d[1]) / len_sq).clamp(0.0, 1.0);
        let px = a[0] + t * d[0] - x;
        let py = a[1] + t * d[1] - y;
        px * px + py * py <= 0.25 * w * w
    });
}

fn triangle(img: &mut [f32], n: usize, p: [[f32; 2]; 3], value: f32) {
    let bbox = [
        p[0][0].min(p[1][0]).min(p[2][0]),
        p[0][1].min(p[1][1]).min(p[2][1]),
        p[0][0].max(p[1][0]).max(p[2][0]),
        p[0][1].max(p[1][1]).max(p[2][1]),
    ];
    let edge = |a: [f32; 2], b: [f32; 2], x: f32, y: f32| {
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
    };
    fill(img, n, value, false, bbox, |x, y| {
        let e0 = edge(p[0], p[1], x, y);
        let e1 = edge(p[1], p[2], x, y);
        let e2 = edge(p[2], p[0], x, y);
        (e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0) || (e0 <= 0.0 && e1 <= 0.0 && e2 <= 0.0)
    });
}

fn wallpaper(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let repeats = [4usize, 8][r.random_range(0..2)].min(n / 8).max(1);
    let tile = n / repeats;
    let mut motif = vec![albedo; tile * tile];
    let contrast = r.random_range(0.12..0.3f32);
    let t = tile as f32;
    let shapes = r.random_range(2..5);
    for _ in 0..shapes {
        let value =
            (albedo + contrast * if r.random_bool(0.5) { 1.0 } else { -1.0 }).clamp(0.02, 0.98);
        let c = [r.random_range(0.0..t), r.random_range(0.0..t)];
        match r.random_range(0..3) {
            0 => circle(
                &mut motif,
                tile,
                c,
                r.random_range(0.06..0.2) * t,
                value,
                true,
            ),
            1 => {
                let h = r.random_range(0.05..0.2) * t;
                let bbox = [c[0] - h, c[1] - h, c[0] + h, c[1] + h];
                fill(&mut motif, tile, value, true, bbox, |x, y| {
                    (x - c[0]).abs() + (y - c[1]).abs() <= h
                });
            }
            _ => {
                let w = r.random_range(0.03..0.08) * t;
                stroke(&mut motif, tile, [c[0], 0.0], [c[0], t], w, value, true);
            }
        }
    }
    let noise = fractal_noise(n, 4, 3, &mut r);
    (0..n * n)
        .map(|i| {
            let (x, y) = (i % n, i / n);
            (motif[(y % tile) * tile + x % tile] * (1.0 + 0.04 * noise[i])).clamp(0.0, 1.0)
        })
        .collect()
}

fn poster(n: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let a = r.random_range(0.1..0.8f32);
    let b = r.random_range(0.1..0.8f32);
    let mut img: Vec<f32> = (0..n * n)
        .map(|i| a + (b - a) * ((i / n) as f32 / nf))
        .collect();
    // Soft blobs at large scales.
    for _ in 0..r.random_range(3..7) {
        let c = [r.random_range(0.0..nf), r.random_range(0.0..nf)];
        let s = r.random_range(0.08..0.3) * nf;
        let v = r.random_range(0.02..0.95f32);
        let (x0, x1) = (
            (c[0] - 2.5 * s).max(0.0) as usize,
            ((c[0] + 2.5 * s) as usize).min(n),
        );
        let (y0, y1) = (
            (c[1] - 2.5 * s).max(0.0) as usize,
            ((c[1] + 2.5 * s) as usize).min(n),
        );
        for y in y0..y1 {
            for x in x0..x1 {
                let d2 = (x as f32 - c[0]).powi(2) + (y as f32 - c[1]).powi(2);
                let w = (-d2 / (2.0 * s * s)).exp();
                let p = &mut img[y * n + x];
                *p += (v - *p) * w;
            }
        }
    }
    // Shapes and strokes at several scales, coarse to fine.
    for scale in [0.25f32, 0.12, 0.06, 0.03] {
        for _ in 0..r.random_range(3..8) {
            let c = [r.random_range(0.0..nf), r.random_range(0.0..nf)];
            let s = scale * nf * r.random_range(0.5..1.5);
            let v = r.random_range(0.02..0.98f32);
            match r.random_range(0..4) {
                0 => circle(&mut img, n, c, s * 0.5, v, false),
                1 => rect(
                    &mut img,
                    n,
                    [
                        c[0] - s * 0.5,
                        c[1] - s * 0.3,
                        c[0] + s * 0.5,
                        c[1] + s * 0.3,
                    ],
                    v,
                    false,
                ),
                2 => {
                    let p = [
                        c,
                        [c[0] + r.random_range(-s..s), c[1] + r.random_range(-s..s)],
                        [c[0] + r.random_range(-s..s), c[1] + r.random_range(-s..s)],
                    ];
                    triangle(&mut img, n, p, v);
                }
                _ => {
                    let e = [
                        c[0] + r.random_range(-s..s) * 2.0,
                        c[1] + r.random_range(-s..s) * 2.0,
                    ];
                    stroke(&mut img, n, c, e, (s * 0.15).max(1.5), v, false);
                }
            }
        }
    }
    // A printed title on some.
    if r.random_bool(0.5) {
        let title = crate::text::phrase(&mut r, 3);
        let y = if r.random_bool(0.5) {
            nf * 0.2
        } else {
            nf * 0.9
        };
        crate::text::draw(
            &mut img,
            n,
            &crate::text::Line {
                text: &title,
                origin: [nf * 0.08, y],
                px: nf * r.random_range(0.05..0.11f32),
                value: if r.random_bool(0.5) { 0.03 } else { 0.95 },
                vertical: false,
                max_len: nf * 0.84,
            },
        );
    }
    // A frame.
    let frame = (nf * 0.03).max(1.0);
    let fv = r.random_range(0.05..0.6f32);
    for (x0, y0, x1, y1) in [
        (0.0, 0.0, nf, frame),
        (0.0, nf - frame, nf, nf),
        (0.0, 0.0, frame, nf),
        (nf - frame, 0.0, nf, nf),
    ] {
        rect(&mut img, n, [x0, y0, x1 - 0.01, y1 - 0.01], fv, false);
    }
    img
}

fn bookshelf(n: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let back = r.random_range(0.04..0.12f32);
    let board = r.random_range(0.3..0.6f32);
    let mut img = vec![back; n * n];
    let shelves = 4;
    let row = nf / shelves as f32;
    let board_px = (row * 0.08).max(1.0);
    for s in 0..shelves {
        let top = s as f32 * row;
        let bottom = top + row - board_px;
        rect(
            &mut img,
            n,
            [0.0, bottom, nf, top + row - 0.01],
            board,
            false,
        );
        let mut x = r.random_range(0.0..nf * 0.05);
        while x < nf {
            let w = r.random_range(nf / 60.0..nf / 18.0).max(1.0);
            if r.random_bool(0.08) {
                x += w * 2.0;
                continue;
            }
            let h = r.random_range(0.6..0.92) * (row - board_px);
            let v = r.random_range(0.08..0.85f32);
            rect(
                &mut img,
                n,
                [x, bottom - h, (x + w - 0.6).min(nf - 0.01), bottom],
                v,
                false,
            );
            if r.random_bool(0.6) && w > 4.0 {
                let title = crate::text::phrase(&mut r, 2);
                let ink = if v > 0.45 { 0.04 } else { 0.9 };
                crate::text::draw(
                    &mut img,
                    n,
                    &crate::text::Line {
                        text: &title,
                        origin: [x + w * 0.75, bottom - h * 0.08],
                        px: w * 0.45,
                        value: ink,
                        vertical: true,
                        max_len: h * 0.84,
                    },
                );
            } else if r.random_bool(0.5) && w > 3.0 {
                let label_y = bottom - h * r.random_range(0.3..0.8);
                let lv = if v > 0.5 { v - 0.35 } else { v + 0.35 };
                rect(
                    &mut img,
                    n,
                    [x + 0.5, label_y, x + w - 1.2, label_y + (h * 0.08).max(1.0)],
                    lv,
                    false,
                );
            }
            x += w;
        }
    }
    img
}

fn tiles(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let count = [4usize, 8][r.random_range(0..2)].min(n / 4).max(1);
    let tile = n / count;
    let grout = (tile / 16).max(1);
    let grout_v = (albedo * r.random_range(0.5..0.8)).clamp(0.0, 1.0);
    let jitter: Vec<f32> = (0..count * count)
        .map(|_| r.random_range(-0.06..0.06f32))
        .collect();
    let noise = fractal_noise(n, 8, 2, &mut r);
    (0..n * n)
        .map(|i| {
            let (x, y) = (i % n, i / n);
            if x % tile < grout || y % tile < grout {
                grout_v
            } else {
                let j = jitter[(y / tile) * count + x / tile];
                (albedo * (1.0 + j + 0.05 * noise[i])).clamp(0.0, 1.0)
            }
        })
        .collect()
}

fn wood(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let planks = 4;
    let plank = n / planks;
    let shade: Vec<f32> = (0..planks).map(|_| r.random_range(0.85..1.15f32)).collect();
    let warp = fractal_noise(n, 2, 3, &mut r);
    let fine = fractal_noise(n, 16, 2, &mut r);
    let freq = r.random_range(20.0..40.0f32) * std::f32::consts::TAU / n as f32;
    (0..n * n)
        .map(|i| {
            let y = i / n;
            let p = y / plank;
            if y.is_multiple_of(plank) {
                return albedo * 0.5;
            }
            let grain = ((y as f32 + 18.0 * warp[i] + p as f32 * 7.0) * freq).sin();
            (albedo * shade[p] * (1.0 + 0.12 * grain + 0.06 * fine[i])).clamp(0.0, 1.0)
        })
        .collect()
}

/// A window: a view outside in one of many frame layouts. Values above 1
/// are radiance brighter than a white wall in full light, so the sky clips
/// as in a real exposure while darker things outside stay visible.
fn window(n: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let mut img = outdoor_view(n, &mut r);
    let frame_v = r.random_range(0.25..0.8f32);
    let w = nf * r.random_range(0.025..0.07f32);
    let columns = r.random_range(1..5usize);
    let transom = r
        .random_bool(0.4)
        .then(|| nf * r.random_range(0.2..0.35f32));
    let rows = r.random_range(1..4usize);
    let mut bars = vec![
        [0.0, 0.0, nf, w],
        [0.0, nf - w, nf, nf],
        [0.0, 0.0, w, nf],
        [nf - w, 0.0, nf, nf],
    ];
    let below = transom.unwrap_or(0.0);
    if let Some(t) = transom {
        bars.push([0.0, t - w * 0.5, nf, t + w * 0.5]);
    }
    for k in 1..columns {
        let x = nf * k as f32 / columns as f32;
        bars.push([x - w * 0.5, below, x + w * 0.5, nf]);
    }
    // Thin glazing bars (muntins) in some windows.
    if r.random_bool(0.35) {
        let thin = (w * 0.35).max(1.0);
        for k in 1..rows {
            let y = below + (nf - below) * k as f32 / rows as f32;
            bars.push([0.0, y - thin * 0.5, nf, y + thin * 0.5]);
        }
    }
    for [x0, y0, x1, y1] in bars {
        rect(&mut img, n, [x0, y0, x1 - 0.01, y1 - 0.01], frame_v, false);
    }
    // A handle on one casement.
    if r.random_bool(0.6) {
        let x = nf * r.random_range(0.1..0.9f32);
        let y = below + (nf - below) * r.random_range(0.4..0.6f32);
        rect(
            &mut img,
            n,
            [x - w * 0.3, y - w * 1.5, x + w * 0.3, y + w * 1.5],
            frame_v * 0.5,
            false,
        );
    }
    img
}

/// The view through a window: bright sky with clouds, a horizon, buildings
/// with their own windows, trees and hedges, a lawn or a street.
fn outdoor_view(n: usize, r: &mut Pcg64Mcg) -> Vec<f32> {
    let nf = n as f32;
    let horizon = nf * r.random_range(0.35..0.8f32);
    let sky_top = r.random_range(2.0..3.0f32);
    let sky_low = r.random_range(1.4..2.2f32);
    let ground_v = r.random_range(0.25..0.7f32);
    let noise = fractal_noise(n, 4, 4, r);
    let mut img: Vec<f32> = (0..n * n)
        .map(|i| {
            let y = (i / n) as f32;
            if y < horizon {
                sky_top + (sky_low - sky_top) * y / horizon + 0.4 * noise[i]
            } else {
                ground_v * (1.0 + 0.5 * noise[i])
            }
        })
        .collect();
    for _ in 0..r.random_range(0..5) {
        let c = [r.random_range(0.0..nf), r.random_range(0.0..horizon)];
        circle(
            &mut img,
            n,
            c,
            nf * r.random_range(0.04..0.12),
            sky_top * 1.1,
            false,
        );
    }
    for _ in 0..r.random_range(0..5) {
        let bw = nf * r.random_range(0.1..0.45f32);
        let bh = nf * r.random_range(0.1..0.5f32);
        let x0 = r.random_range(-0.2 * nf..nf);
        let v = r.random_range(0.35..1.3f32);
        let top = horizon - bh;
        rect(&mut img, n, [x0, top, x0 + bw, horizon + 2.0], v, false);
        let (cols, rows) = (r.random_range(2..7), r.random_range(1..6));
        let wv = if r.random_bool(0.5) { v * 0.4 } else { v * 1.6 };
        for cx in 0..cols {
            for cy in 0..rows {
                let wx = x0 + bw * (cx as f32 + 0.25) / cols as f32;
                let wy = top + bh * (cy as f32 + 0.2) / rows as f32;
                rect(
                    &mut img,
                    n,
                    [
                        wx,
                        wy,
                        wx + bw * 0.5 / cols as f32,
                        wy + bh * 0.5 / rows as f32,
                    ],
                    wv,
                    false,
                );
            }
        }
    }
    for _ in 0..r.random_range(1..8) {
        let x = r.random_range(0.0..nf);
        let size = nf * r.random_range(0.05..0.2f32);
        let v = r.random_range(0.08..0.45f32);
        let trunk = size * 0.15;
        rect(
            &mut img,
            n,
            [x - trunk, horizon - size, x + trunk, horizon + 1.0],
            v * 0.7,
            false,
        );
        for _ in 0..6 {
            let c = [
                x + r.random_range(-size..size) * 0.7,
                horizon - size * r.random_range(0.9..1.8),
            ];
            circle(
                &mut img,
                n,
                c,
                size * r.random_range(0.35..0.7),
                v * r.random_range(0.8..1.2),
                false,
            );
        }
    }
    img
}

/// Leaves: many overlapping ellipses of varied size, angle and brightness
/// over a dark ground, with a few stems.
fn leaves(n: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let ground = r.random_range(0.02..0.08f32);
    let hue = r.random_range(0.12..0.35f32);
    let mut img = vec![ground; n * n];
    for _ in 0..r.random_range(4..9) {
        let a = [r.random_range(0.0..nf), nf];
        let b = [r.random_range(0.0..nf), r.random_range(0.0..nf * 0.5)];
        stroke(&mut img, n, a, b, nf * 0.015 + 1.0, hue * 0.6, false);
    }
    let count = r.random_range(60..160);
    for _ in 0..count {
        let c = [r.random_range(0.0..nf), r.random_range(0.0..nf)];
        let len = nf * r.random_range(0.03..0.11f32);
        let wid = len * r.random_range(0.25..0.55f32);
        let (sin, cos) = r.random_range(0.0..std::f32::consts::PI).sin_cos();
        let v = (hue * r.random_range(0.4..1.8f32)).clamp(0.02, 0.9);
        let bbox = [c[0] - len, c[1] - len, c[0] + len, c[1] + len];
        fill(&mut img, n, v, false, bbox, |x, y| {
            let (dx, dy) = (x - c[0], y - c[1]);
            let (u, w) = (dx * cos + dy * sin, -dx * sin + dy * cos);
            (u / len).powi(2) + (w / wid).powi(2) <= 1.0
        });
    }
    img
}

/// Cupboard fronts: a grid of doors and drawers with dark gaps, each panel
/// a little different, with bar or knob handles and sometimes an inset border.
fn fronts(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let gap_v = albedo * r.random_range(0.15..0.4f32);
    let mut img = vec![gap_v; n * n];
    let grain = fractal_noise(n, 8, 3, &mut r);
    let columns = r.random_range(1..5usize);
    let drawer_rows = r.random_range(0..4usize);
    let drawer_h = nf * r.random_range(0.12..0.2f32);
    let gap = (nf * 0.012).max(1.0);
    let knob = r.random_bool(0.4);
    let inset = r.random_bool(0.4);
    let handle_v = if r.random_bool(0.5) { 0.08 } else { 0.85 };
    let mut panels = Vec::new();
    for c in 0..columns {
        let x0 = nf * c as f32 / columns as f32 + gap;
        let x1 = nf * (c + 1) as f32 / columns as f32 - gap;
        for d in 0..drawer_rows {
            let y0 = drawer_h * d as f32 + gap;
            panels.push(([x0, y0, x1, y0 + drawer_h - 2.0 * gap], true));
        }
        panels.push((
            [x0, drawer_h * drawer_rows as f32 + gap, x1, nf - gap],
            false,
        ));
    }
    for (k, (p, drawer)) in panels.iter().enumerate() {
        let shade = albedo * r.random_range(0.92..1.08f32);
        let [x0, y0, x1, y1] = *p;
        if x1 - x0 < 2.0 || y1 - y0 < 2.0 {
            continue;
        }
        for y in y0.max(0.0) as usize..(y1 as usize).min(n) {
            for x in x0.max(0.0) as usize..(x1 as usize).min(n) {
                img[y * n + x] = (shade * (1.0 + 0.08 * grain[y * n + x])).clamp(0.0, 1.0);
            }
        }
        if inset && !drawer {
            let m = (x1 - x0).min(y1 - y0) * 0.12;
            let line = (nf * 0.006).max(1.0);
            let v = shade * 0.75;
            for bar in [
                [x0 + m, y0 + m, x1 - m, y0 + m + line],
                [x0 + m, y1 - m - line, x1 - m, y1 - m],
                [x0 + m, y0 + m, x0 + m + line, y1 - m],
                [x1 - m - line, y0 + m, x1 - m, y1 - m],
            ] {
                rect(&mut img, n, bar, v, false);
            }
        }
        let (cx, cy) = if *drawer {
            (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        } else if k % 2 == 0 {
            (x1 - (x1 - x0) * 0.12, y0 + (y1 - y0) * 0.25)
        } else {
            (x0 + (x1 - x0) * 0.12, y0 + (y1 - y0) * 0.25)
        };
        if knob {
            circle(
                &mut img,
                n,
                [cx, cy],
                (nf * 0.015).max(1.0),
                handle_v,
                false,
            );
        } else if *drawer {
            let hw = (x1 - x0) * 0.2;
            rect(
                &mut img,
                n,
                [cx - hw, cy - 1.0, cx + hw, cy + 1.0],
                handle_v,
                false,
            );
        } else {
            let hh = (y1 - y0) * 0.08;
            rect(
                &mut img,
                n,
                [cx - 1.0, cy - hh, cx + 1.0, cy + hh],
                handle_v,
                false,
            );
        }
    }
    img
}

/// A door leaf: flush or with two to six inset panels or a glazed top,
/// faint grain, and a lever handle at the usual height (texture row 0.47 of
/// a 2 m leaf).
fn door(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let grain = fractal_noise(n, 4, 3, &mut r);
    let mut img: Vec<f32> = grain
        .iter()
        .map(|g| (albedo * (1.0 + 0.05 * g)).clamp(0.0, 1.0))
        .collect();
    let (cols, rows, glazed) = match r.random_range(0..5) {
        0 => (0, 0, false),
        1 => (2, 1, false),
        2 => (2, 2, false),
        3 => (2, 3, false),
        _ => (1, 2, true),
    };
    let line = (nf * 0.012).max(1.0);
    let edge_v = albedo * r.random_range(0.6..0.8);
    let margin = nf * 0.12;
    for c in 0..cols {
        for k in 0..rows {
            let w = (nf - 2.0 * margin) / cols as f32;
            let h = (nf - 2.0 * margin) / rows as f32;
            let x0 = margin + w * c as f32 + line * 2.0;
            let y0 = margin + h * k as f32 + line * 2.0;
            let (x1, y1) = (x0 + w - line * 4.0, y0 + h - line * 4.0);
            if glazed && k == 0 {
                rect(
                    &mut img,
                    n,
                    [x0, y0, x1, y1],
                    r.random_range(0.15..0.35),
                    false,
                );
            }
            for bar in [
                [x0, y0, x1, y0 + line],
                [x0, y1 - line, x1, y1],
                [x0, y0, x0 + line, y1],
                [x1 - line, y0, x1, y1],
            ] {
                rect(&mut img, n, bar, edge_v, false);
            }
        }
    }
    let handle_v = if albedo > 0.5 { 0.1 } else { 0.85 };
    let hy = nf * 0.47;
    rect(
        &mut img,
        n,
        [nf * 0.82, hy - line, nf * 0.95, hy + line],
        handle_v,
        false,
    );
    rect(
        &mut img,
        n,
        [nf * 0.9, hy - line * 3.0, nf * 0.94, hy + line * 3.0],
        handle_v,
        false,
    );
    img
}

/// Radiator fins: vertical ribs with a highlight and a shadow each.
fn ribs(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let period = [6usize, 8, 12][r.random_range(0..3)].min(n).max(2);
    (0..n * n)
        .map(|i| {
            let x = (i % n) % period;
            let t = x as f32 / period as f32;
            (albedo * (0.75 + 0.4 * (t * std::f32::consts::PI).sin())).clamp(0.0, 1.0)
        })
        .collect()
}

/// Packaging: a base colour, bands, a brand word in large print, lines of
/// small print and a logo.
fn label(n: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let nf = n as f32;
    let base = r.random_range(0.05..0.9f32);
    let mut img = vec![base; n * n];
    for _ in 0..r.random_range(0..4) {
        let y = r.random_range(0.0..nf);
        let h = nf * r.random_range(0.04..0.2f32);
        rect(
            &mut img,
            n,
            [0.0, y, nf - 0.01, y + h],
            r.random_range(0.05..0.95f32),
            false,
        );
    }
    let ink = if base > 0.45 {
        r.random_range(0.02..0.2f32)
    } else {
        r.random_range(0.6..0.95f32)
    };
    let brand = crate::text::word(&mut r);
    let y = nf * r.random_range(0.3..0.6f32);
    crate::text::draw(
        &mut img,
        n,
        &crate::text::Line {
            text: &brand,
            origin: [nf * 0.08, y],
            px: nf * r.random_range(0.12..0.22f32),
            value: ink,
            vertical: false,
            max_len: nf * 0.84,
        },
    );
    let small = nf * 0.06;
    let mut line_y = y + small * 2.5;
    while line_y < nf - small {
        let text = crate::text::phrase(&mut r, 4);
        crate::text::draw(
            &mut img,
            n,
            &crate::text::Line {
                text: &text,
                origin: [nf * 0.08, line_y],
                px: small,
                value: ink,
                vertical: false,
                max_len: nf * 0.84,
            },
        );
        line_y += small * 1.8;
    }
    if r.random_bool(0.6) {
        let c = [
            nf * r.random_range(0.2..0.8f32),
            nf * r.random_range(0.08..0.25f32),
        ];
        circle(
            &mut img,
            n,
            c,
            nf * r.random_range(0.05..0.12f32),
            1.0 - base,
            false,
        );
    }
    img
}

/// Cloth: a weave with faint noise, and in most cases a pattern that
/// tiles with the texture: stripes, checks, dots or a scattered floral
/// print, each in its own contrast.
fn fabric(n: usize, albedo: f32, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let noise = fractal_noise(n, 8, 3, &mut r);
    let period = [8usize, 16, 32, 64][r.random_range(0..4)].min(n).max(2);
    let contrast = r.random_range(0.15..0.45f32);
    let pattern = r.random_range(0..5);
    let mut img: Vec<f32> = (0..n * n)
        .map(|i| {
            let (x, y) = (i % n, i / n);
            let weave = if (x + y) % 2 == 0 { 0.03 } else { -0.03 };
            let band = |c: usize| (c % period) < period / 3;
            let motif = match pattern {
                1 if band(x) => -contrast,
                2 if band(x) != band(y) => -contrast,
                2 if band(x) && band(y) => -contrast * 1.6,
                _ => 0.0,
            };
            (albedo * (1.0 + weave + motif + 0.1 * noise[i])).clamp(0.0, 1.0)
        })
        .collect();
    let ink = (albedo
        * if r.random_bool(0.5) {
            1.0 - contrast * 1.5
        } else {
            1.0 + contrast * 1.5
        })
    .clamp(0.02, 0.98);
    match pattern {
        3 => {
            // Dots on a grid, wrapping.
            let step = n / (n / period).max(1);
            for gy in (0..n).step_by(step.max(1)) {
                for gx in (0..n).step_by(step.max(1)) {
                    let c = [gx as f32 + step as f32 * 0.5, gy as f32 + step as f32 * 0.5];
                    circle(&mut img, n, c, step as f32 * 0.22, ink, true);
                }
            }
        }
        4 => {
            // A scattered print of petals round a centre.
            for _ in 0..r.random_range(12..40) {
                let c = [r.random_range(0.0..n as f32), r.random_range(0.0..n as f32)];
                let size = n as f32 * r.random_range(0.03..0.07f32);
                for k in 0..5 {
                    let a = k as f32 * std::f32::consts::TAU / 5.0;
                    let p = [c[0] + size * a.cos(), c[1] + size * a.sin()];
                    circle(&mut img, n, p, size * 0.55, ink, true);
                }
                circle(&mut img, n, c, size * 0.4, albedo, true);
            }
        }
        _ => {}
    }
    img
}

fn person(n: usize, seed: u64) -> Vec<f32> {
    let mut r = rng(seed);
    let head = r.random_range(0.25..0.45f32);
    let shirt = r.random_range(0.05..0.7f32);
    let trousers = r.random_range(0.03..0.3f32);
    let stripes = r.random_bool(0.5);
    let noise = fractal_noise(n, 8, 2, &mut r);
    (0..n * n)
        .map(|i| {
            let (x, y) = (i % n, i / n);
            let fy = y as f32 / n as f32;
            let fx = x as f32 / n as f32;
            let base = if fy < 0.13 {
                if (0.3..0.7).contains(&fx) { head } else { 0.0 }
            } else if fy < 0.52 {
                if stripes && (y / (n / 16).max(1)).is_multiple_of(2) {
                    shirt * 0.6
                } else {
                    shirt
                }
            } else {
                trousers
            };
            (base * (1.0 + 0.1 * noise[i])).clamp(0.0, 1.0)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient_energy(t: &Texture) -> f64 {
        let l = &t.levels[0];
        let s = l.side as usize;
        let mut e = 0.0;
        for y in 0..s - 1 {
            for x in 0..s - 1 {
                let v = l.values[y * s + x] as f64;
                e += (l.values[y * s + x + 1] as f64 - v).powi(2)
                    + (l.values[(y + 1) * s + x] as f64 - v).powi(2);
            }
        }
        e / (s * s) as f64
    }

    #[test]
    fn mip_chain_preserves_the_mean_and_sampling_interpolates() {
        let t = Texture::from_level0(4, (0..16).map(|i| i as f32).collect());
        assert_eq!(t.levels.len(), 3);
        assert_eq!(t.mean(), 7.5);
        // Texel (1, 0) holds 1 and (2, 0) holds 2; its centres are at u = 1.5 and 2.5.
        assert!((t.sample(2.0, 0.5, 1.0, false) - 1.5).abs() < 1e-6);
        // Wrapping: between texel (3, 0) = 3 and (0, 0) = 0.
        assert!((t.sample(4.0, 0.5, 1.0, true) - 1.5).abs() < 1e-6);
        // A footprint of 4 texels reads the 1×1 level: the mean.
        assert!((t.sample(1.0, 1.0, 4.0, true) - 7.5).abs() < 1e-6);
    }

    #[test]
    fn posters_are_richer_than_paint_and_photos_decode() {
        let paint = Texture::build(
            &TextureSpec::Paint {
                albedo: 0.6,
                seed: 1,
            },
            128,
        )
        .expect("builds");
        let poster = Texture::build(&TextureSpec::Poster { seed: 1 }, 128).expect("builds");
        let shelf = Texture::build(&TextureSpec::Bookshelf { seed: 2 }, 128).expect("builds");
        assert!(gradient_energy(&poster) > 20.0 * gradient_energy(&paint));
        assert!(gradient_energy(&shelf) > 20.0 * gradient_energy(&paint));
        for photo in 0..PHOTO_COUNT as u8 {
            let crop = PhotoCrop {
                photo,
                cell: 4,
                rect: [1.0 / 3.0, 1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0],
                turn: 0,
                gain: 1.0,
                gamma: 1.0,
            };
            let texture = Texture::build(&TextureSpec::PhotoCrop(crop), 64).expect("decodes");
            assert_eq!(texture.side(), 64);
            assert!(gradient_energy(&texture) > gradient_energy(&paint));
        }
        // chelsea.png is 451 × 300 (README table): the middle cell keeps the
        // photo's aspect, and a quarter turn inverts it.
        let mut crop = PhotoCrop {
            photo: 3,
            cell: 4,
            rect: [1.0 / 3.0, 1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0],
            turn: 0,
            gain: 1.0,
            gamma: 1.0,
        };
        assert!((crop.aspect().expect("decodes") - 451.0 / 300.0).abs() < 1e-6);
        crop.turn = 1;
        assert!((crop.aspect().expect("decodes") - 300.0 / 451.0).abs() < 1e-6);
    }

    #[test]
    fn a_quarter_turn_of_a_crop_rotates_its_texels() {
        let mut crop = PhotoCrop {
            photo: 0,
            cell: 0,
            rect: [0.0, 0.0, 1.0 / 3.0, 1.0 / 3.0],
            turn: 0,
            gain: 1.0,
            gamma: 1.0,
        };
        let n = 16;
        let upright = crop.build(n).expect("decodes");
        crop.turn = 2;
        let half_turn = crop.build(n).expect("decodes");
        crop.turn = 4;
        let mirrored = crop.build(n).expect("decodes");
        for y in 0..n {
            for x in 0..n {
                let v = upright[y * n + x];
                assert!((half_turn[(n - 1 - y) * n + (n - 1 - x)] - v).abs() < 1e-5);
                assert!((mirrored[y * n + (n - 1 - x)] - v).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn random_crops_stay_inside_their_cell() {
        let mut rng = rng(5);
        for cell in 0..PHOTO_CELLS * PHOTO_CELLS {
            for _ in 0..50 {
                let crop = PhotoCrop::random(2, cell, &mut rng);
                let c = PHOTO_CELLS as f32;
                let (cx, cy) = (
                    (cell % PHOTO_CELLS) as f32 / c,
                    (cell / PHOTO_CELLS) as f32 / c,
                );
                let [u0, v0, u1, v1] = crop.rect;
                let eps = 1e-6;
                assert!(u0 >= cx - eps && u1 <= cx + 1.0 / c + eps && u1 > u0);
                assert!(v0 >= cy - eps && v1 <= cy + 1.0 / c + eps && v1 > v0);
            }
        }
    }

    #[test]
    fn textures_are_deterministic_and_seed_dependent() {
        let a = Texture::build(
            &TextureSpec::Wallpaper {
                albedo: 0.5,
                seed: 9,
            },
            64,
        )
        .expect("builds");
        let b = Texture::build(
            &TextureSpec::Wallpaper {
                albedo: 0.5,
                seed: 9,
            },
            64,
        )
        .expect("builds");
        let c = Texture::build(
            &TextureSpec::Wallpaper {
                albedo: 0.5,
                seed: 10,
            },
            64,
        )
        .expect("builds");
        assert_eq!(a.levels[0].values, b.levels[0].values);
        assert_ne!(a.levels[0].values, c.levels[0].values);
    }
}
