//! The replay's header text (it changes every frame): drawn with the pixels plotters draws for
//! a left/top-anchored `Text` in the embedded font, but each glyph's coverage rasterised once
//! per replay instead of once per frame.

use std::collections::HashMap;

use ab_glyph::{Font, FontRef, ScaleFont};
use plotters::backend::RGBPixel;
use plotters::prelude::*;

/// A glyph as plotters' ab_glyph font draws it: its row offset and its pixels (column, row,
/// coverage) from the outline's bounding box.
struct Glyph {
    y_shift: i32,
    pixels: Vec<(u32, u32, f32)>,
}

/// Rasterised glyphs of one size of the embedded font.
pub(super) struct GlyphCache {
    font: FontRef<'static>,
    size: f64,
    glyphs: HashMap<char, Option<Glyph>>,
}

impl GlyphCache {
    /// The embedded font at `size` pixels (plotters' font size).
    pub(super) fn new(size: f64) -> Result<GlyphCache, String> {
        let font = FontRef::try_from_slice(crate::plot::FONT_BYTES).map_err(|e| e.to_string())?;
        Ok(GlyphCache {
            font,
            size,
            glyphs: HashMap::new(),
        })
    }

    /// Draw `text` with its top-left corner at `pos` in `color` on `buf` (`w × h` RGB): the
    /// steps of plotters' `DrawingBackend::draw_text` with the ab_glyph font (kerning, advances
    /// truncated to whole pixels, each pixel blended at its coverage).
    pub(super) fn draw(
        &mut self,
        buf: &mut [u8],
        (w, h): (u32, u32),
        text: &str,
        pos: (i32, i32),
        color: &RGBColor,
    ) -> Result<(), String> {
        let mut backend = BitMapBackend::<RGBPixel>::with_buffer_and_format(buf, (w, h))
            .map_err(|e| e.to_string())?;
        let color = color.to_backend_color();
        let font = self.font.as_scaled(self.size as f32);
        let size = self.size;
        let mut x_shift = 0f32;
        let mut prev = None;
        for c in text.chars() {
            if let Some(pc) = prev {
                x_shift += font.kern(font.glyph_id(pc), font.glyph_id(c));
            }
            prev = Some(c);
            let glyph = self.glyphs.entry(c).or_insert_with(|| {
                font.outline_glyph(font.scaled_glyph(c)).map(|q| {
                    let rect = q.px_bounds();
                    let mut pixels = Vec::new();
                    q.draw(|x, y, a| pixels.push((x, y, a)));
                    Glyph {
                        y_shift: ((size as f32) / 2.0 + rect.min.y) as i32,
                        pixels,
                    }
                })
            });
            if let Some(g) = glyph {
                let xs = x_shift as i32;
                for &(x, y, a) in &g.pixels {
                    let (px, py) = (pos.0 + (x as i32 + xs), pos.1 + (y as i32 + g.y_shift));
                    if px >= 0 && px < w as i32 && py >= 0 && py < h as i32 {
                        backend
                            .draw_pixel((px, py), color.mix(a as f64))
                            .map_err(|e| e.to_string())?;
                    }
                }
            }
            x_shift += font.h_advance(font.glyph_id(c));
        }
        Ok(())
    }
}
