//! Geometry and materials the renderer works on: axis-aligned rectangles in
//! the floor plan, boxes standing on (or floating above) the floor, and the
//! materials and textures of their faces.

use crate::HomesimError;
use crate::texture::{Texture, TextureSpec};

/// An axis-aligned rectangle in a home's floor plan (world frame), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    /// Smallest x, metres.
    pub x0_m: f64,
    /// Smallest y, metres.
    pub y0_m: f64,
    /// Largest x, metres.
    pub x1_m: f64,
    /// Largest y, metres.
    pub y1_m: f64,
}

impl Rect {
    /// The rectangle between two corners (any order).
    pub fn new(xa: f64, ya: f64, xb: f64, yb: f64) -> Self {
        Self {
            x0_m: xa.min(xb),
            y0_m: ya.min(yb),
            x1_m: xa.max(xb),
            y1_m: ya.max(yb),
        }
    }

    /// Extent along x, metres.
    pub fn width_m(&self) -> f64 {
        self.x1_m - self.x0_m
    }

    /// Extent along y, metres.
    pub fn depth_m(&self) -> f64 {
        self.y1_m - self.y0_m
    }

    /// Centre `(x, y)`, metres.
    pub fn centre_m(&self) -> (f64, f64) {
        (0.5 * (self.x0_m + self.x1_m), 0.5 * (self.y0_m + self.y1_m))
    }

    /// Whether a point lies inside or on the border.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        x_m >= self.x0_m && x_m <= self.x1_m && y_m >= self.y0_m && y_m <= self.y1_m
    }

    /// Distance from a point to the rectangle (0 inside), metres.
    pub fn distance_m(&self, x_m: f64, y_m: f64) -> f64 {
        let dx = (self.x0_m - x_m).max(x_m - self.x1_m).max(0.0);
        let dy = (self.y0_m - y_m).max(y_m - self.y1_m).max(0.0);
        (dx * dx + dy * dy).sqrt()
    }

    /// The rectangle grown by `margin_m` on every side (shrunk if negative).
    pub fn grown(&self, margin_m: f64) -> Self {
        Self {
            x0_m: self.x0_m - margin_m,
            y0_m: self.y0_m - margin_m,
            x1_m: self.x1_m + margin_m,
            y1_m: self.y1_m + margin_m,
        }
    }

    /// Whether the two rectangles overlap with less than `gap_m` between them.
    pub fn near(&self, other: &Rect, gap_m: f64) -> bool {
        self.x0_m < other.x1_m + gap_m
            && other.x0_m < self.x1_m + gap_m
            && self.y0_m < other.y1_m + gap_m
            && other.y0_m < self.y1_m + gap_m
    }

    /// Whether `other` lies completely inside.
    pub fn encloses(&self, other: &Rect) -> bool {
        other.x0_m >= self.x0_m
            && other.x1_m <= self.x1_m
            && other.y0_m >= self.y0_m
            && other.y1_m <= self.y1_m
    }
}

/// Index of a material in the scenario's material table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct MatId(pub(crate) u32);

/// How a texture is laid on a face.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Mapping {
    /// Repeated in world coordinates; one copy of the texture spans `size_m`.
    Tiled { size_m: f32 },
    /// Stretched once over the whole face (posters, windows, people).
    Fit,
}

/// What a face is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Material {
    pub(crate) texture: u32,
    pub(crate) mapping: Mapping,
    /// Emits light (windows, markers): not shaded by the light direction.
    pub(crate) emissive: bool,
}

/// A box: a plan rectangle extruded from `z0_m` to `z1_m`. Walls, door
/// lintels, posters and windows (thin boxes in front of a wall), furniture,
/// people and markers are all boxes, so the caster needs one intersection
/// routine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Block {
    pub(crate) rect: Rect,
    pub(crate) z0_m: f64,
    pub(crate) z1_m: f64,
    /// Materials of the side faces, facing −x, +x, −y, +y.
    pub(crate) sides: [MatId; 4],
    /// Material of the top face; `None` where it is never seen (walls).
    pub(crate) top: Option<MatId>,
    /// Material of the bottom face; `None` for boxes standing on the floor.
    pub(crate) bottom: Option<MatId>,
}

impl Block {
    pub(crate) fn uniform(rect: Rect, z0_m: f64, z1_m: f64, mat: MatId) -> Self {
        Self {
            rect,
            z0_m,
            z1_m,
            sides: [mat; 4],
            top: Some(mat),
            bottom: (z0_m > 0.0).then_some(mat),
        }
    }
}

/// All textures and materials of a scenario, deduplicated, so that homes can
/// share them.
#[derive(Default)]
pub(crate) struct Library {
    pub(crate) specs: Vec<TextureSpec>,
    pub(crate) materials: Vec<Material>,
}

impl Library {
    /// The material of a texture spec with a mapping, created on first use.
    pub(crate) fn material(
        &mut self,
        spec: TextureSpec,
        mapping: Mapping,
        emissive: bool,
    ) -> MatId {
        let texture = match self.specs.iter().position(|s| *s == spec) {
            Some(i) => i,
            None => {
                self.specs.push(spec);
                self.specs.len() - 1
            }
        } as u32;
        let material = Material {
            texture,
            mapping,
            emissive,
        };
        let index = match self.materials.iter().position(|m| *m == material) {
            Some(i) => i,
            None => {
                self.materials.push(material);
                self.materials.len() - 1
            }
        };
        MatId(index as u32)
    }

    /// Builds every texture, each at its own size for `texture_px` (see
    /// [`TextureSpec::side`]). Textures are pure functions of their specs,
    /// so the work is split over the machine's threads in fixed chunks and
    /// the result does not depend on how many there are.
    pub(crate) fn build_textures(&self, texture_px: u32) -> Result<Vec<Texture>, HomesimError> {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let chunk = self.specs.len().div_ceil(threads).max(1);
        let built: Vec<Result<Vec<Texture>, HomesimError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .specs
                .chunks(chunk)
                .map(|specs| {
                    scope.spawn(move || {
                        specs
                            .iter()
                            .map(|s| Texture::build(s, s.side(texture_px)))
                            .collect::<Result<Vec<_>, _>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("texture building does not panic"))
                .collect()
        });
        let mut out = Vec::with_capacity(self.specs.len());
        for part in built {
            out.extend(part?);
        }
        Ok(out)
    }
}

/// A 64-bit mix of a list of words (SplitMix64 finaliser over a running
/// state): derives independent seeds for homes, runs, images and items.
pub(crate) fn mix(words: &[u64]) -> u64 {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for &w in words {
        state = state.wrapping_add(w).wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        state = z ^ (z >> 31);
    }
    state
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rect_distance_by_hand() {
        let r = Rect::new(2.0, 1.0, 0.0, 0.0);
        assert_eq!(r.distance_m(1.0, 0.5), 0.0);
        assert!((r.distance_m(5.0, 5.0) - 5.0).abs() < 1e-12); // (3, 4) from the corner
        assert!((r.distance_m(-0.5, 0.5) - 0.5).abs() < 1e-12);
        assert!(r.near(&Rect::new(2.05, 0.0, 3.0, 1.0), 0.1));
        assert!(!r.near(&Rect::new(2.2, 0.0, 3.0, 1.0), 0.1));
    }

    #[test]
    fn library_deduplicates() {
        let mut lib = Library::default();
        let spec = TextureSpec::Paint {
            albedo: 0.5,
            seed: 3,
        };
        let a = lib.material(spec, Mapping::Fit, false);
        let b = lib.material(spec, Mapping::Fit, false);
        let c = lib.material(spec, Mapping::Tiled { size_m: 1.0 }, false);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(lib.specs.len(), 1);
        assert_ne!(mix(&[1, 2]), mix(&[2, 1]));
    }
}
