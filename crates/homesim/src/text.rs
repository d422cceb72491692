//! Printed text for textures: seeded pseudo-words drawn with the bundled
//! DejaVu Sans (the workspace's `assets/fonts/`, with its licence), so book
//! spines, labels and posters carry the fine, irregular detail of real print
//! without any system font.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use rand::RngExt;
use rand_pcg::Pcg64Mcg;

static FONT_TTF: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();

fn font() -> Option<&'static FontRef<'static>> {
    FONT.get_or_init(|| FontRef::try_from_slice(FONT_TTF).ok())
        .as_ref()
}

const SYLLABLES: [&str; 32] = [
    "ka", "ro", "mi", "ten", "sa", "lu", "ver", "do", "an", "bel", "cor", "fi", "gra", "hu", "is",
    "jo", "lem", "mar", "no", "ost", "pa", "qui", "ris", "st", "tor", "ul", "vik", "wen", "xa",
    "yo", "zed", "en",
];

/// A pseudo-word of one to three syllables, capitalised or in capitals at random.
pub(crate) fn word(rng: &mut Pcg64Mcg) -> String {
    let n = rng.random_range(1..4);
    let mut w: String = (0..n)
        .map(|_| SYLLABLES[rng.random_range(0..SYLLABLES.len())])
        .collect();
    match rng.random_range(0..3) {
        0 => w = w.to_uppercase(),
        1 => {
            if let Some(first) = w.get(0..1) {
                w = first.to_uppercase() + &w[1..];
            }
        }
        _ => {}
    }
    w
}

/// One to `max_words` pseudo-words separated by spaces.
pub(crate) fn phrase(rng: &mut Pcg64Mcg, max_words: usize) -> String {
    let n = rng.random_range(1..=max_words.max(1));
    (0..n).map(|_| word(rng)).collect::<Vec<_>>().join(" ")
}

/// Where and how a line of text is drawn into an `n × n` texture.
pub(crate) struct Line<'a> {
    pub(crate) text: &'a str,
    /// Left end of the baseline, texels (before rotation).
    pub(crate) origin: [f32; 2],
    /// Height of the capitals, texels.
    pub(crate) px: f32,
    pub(crate) value: f32,
    /// Runs from the bottom of the texture to the top (a book spine).
    pub(crate) vertical: bool,
    /// Fit the text into this many texels of length (shrinking it if needed).
    pub(crate) max_len: f32,
}

/// Draws a line of text with coverage blending; clipped to the texture.
/// Returns the length drawn, texels (0 if the font is unavailable).
pub(crate) fn draw(img: &mut [f32], n: usize, line: &Line) -> f32 {
    let Some(font) = font() else { return 0.0 };
    let advance = |scale: PxScale| -> f32 {
        let scaled = font.as_scaled(scale);
        line.text
            .chars()
            .map(|c| scaled.h_advance(font.glyph_id(c)))
            .sum()
    };
    let mut scale = PxScale::from(line.px * 1.4);
    let len = advance(scale);
    if len > line.max_len && len > 0.0 {
        scale = PxScale::from(line.px * 1.4 * line.max_len / len);
    }
    let scaled = font.as_scaled(scale);
    let mut caret = 0.0f32;
    for c in line.text.chars() {
        let id = font.glyph_id(c);
        let glyph = id.with_scale_and_position(scale, point(caret, 0.0));
        caret += scaled.h_advance(id);
        let Some(outline) = font.outline_glyph(glyph) else {
            continue;
        };
        let bounds = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            // Glyph pixel in text coordinates: along the line, and up from the baseline (negative y).
            let tx = bounds.min.x + gx as f32;
            let ty = bounds.min.y + gy as f32;
            let (x, y) = if line.vertical {
                (line.origin[0] + ty, line.origin[1] - tx)
            } else {
                (line.origin[0] + tx, line.origin[1] + ty)
            };
            if x < 0.0 || y < 0.0 {
                return;
            }
            let (xi, yi) = (x as usize, y as usize);
            if xi < n && yi < n {
                let p = &mut img[yi * n + xi];
                *p += (line.value - *p) * coverage.clamp(0.0, 1.0);
            }
        });
    }
    caret
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_font_parses_and_text_marks_the_texture() {
        assert!(font().is_some(), "the bundled font parses");
        let n = 64;
        let mut img = vec![0.0f32; n * n];
        let drawn = draw(
            &mut img,
            n,
            &Line {
                text: "Hello",
                origin: [2.0, 30.0],
                px: 10.0,
                value: 1.0,
                vertical: false,
                max_len: 60.0,
            },
        );
        assert!(drawn > 10.0 && drawn <= 61.0, "{drawn}");
        let inked = img.iter().filter(|&&v| v > 0.5).count();
        assert!(inked > 30, "{inked} inked texels");
        // Nothing below the baseline but for descenders (none in "Hello").
        assert!(img[32 * n..].iter().all(|&v| v < 0.5));
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let a = phrase(&mut rng, 3);
        assert!(!a.is_empty() && a.split(' ').count() <= 3);
    }
}
