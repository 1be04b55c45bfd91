//! The fixed palette, colour quantisation, changed-pixel boxes and PNG stills.

#[allow(unused_imports)]
use super::*;

/// The GIF's index for "unchanged since the last frame".
pub(super) const TRANSPARENT: u8 = 255;

/// The fixed palette: the drawing's colours, their blends with white (anti-aliased edges), a
/// grey ramp (text) and a 5 × 5 × 5 colour cube for everything else.
pub(super) struct Palette {
    pub(super) colors: Vec<[u8; 3]>,
    pub(super) exact: usize,
}

impl Palette {
    pub(super) fn new() -> Palette {
        let mut colors: Vec<[u8; 3]> = colors::ALL.iter().map(|c| [c.0, c.1, c.2]).collect();
        let exact = colors.len();
        for c in colors::ALL.iter().skip(1) {
            for a in [0.25, 0.5, 0.75] {
                let mix = |v: u8| (v as f64 * a + 255.0 * (1.0 - a)).round() as u8;
                colors.push([mix(c.0), mix(c.1), mix(c.2)]);
            }
        }
        for i in 0..=16u32 {
            let v = (i * 255 / 16) as u8;
            colors.push([v, v, v]);
        }
        for r in 0..5u32 {
            for g in 0..5u32 {
                for b in 0..5u32 {
                    let l = |v: u32| (v * 255 / 4) as u8;
                    colors.push([l(r), l(g), l(b)]);
                }
            }
        }
        debug_assert!(colors.len() < 255);
        Palette { colors, exact }
    }

    /// 256 × RGB, index 255 the transparent one.
    pub(super) fn flat(&self) -> Vec<u8> {
        let mut v = vec![0u8; 256 * 3];
        for (i, c) in self.colors.iter().enumerate() {
            v[3 * i..3 * i + 3].copy_from_slice(c);
        }
        v
    }

    pub(super) fn nearest(&self, c: [u8; 3]) -> u8 {
        if let Some(i) = self.colors[..self.exact].iter().position(|&e| e == c) {
            return i as u8;
        }
        let d = |e: &[u8; 3]| {
            (0..3)
                .map(|k| (e[k] as i32 - c[k] as i32).pow(2))
                .sum::<i32>()
        };
        let mut best = 0;
        for (i, e) in self.colors.iter().enumerate() {
            if d(e) < d(&self.colors[best]) {
                best = i;
            }
        }
        best as u8
    }

    pub(super) fn quantizer(self) -> Quantizer {
        Quantizer {
            palette: self,
            table: vec![TRANSPARENT; 1 << 15],
        }
    }
}

/// RGB → palette index through a table of 5 bits per channel, filled as colours are seen; the
/// drawing's own colours map to themselves exactly.
pub(super) struct Quantizer {
    pub(super) palette: Palette,
    pub(super) table: Vec<u8>,
}

impl Quantizer {
    #[inline]
    pub(super) fn index(&mut self, c: [u8; 3]) -> u8 {
        let bin = ((c[0] as usize >> 3) << 10) | ((c[1] as usize >> 3) << 5) | (c[2] as usize >> 3);
        let i = self.table[bin];
        if i != TRANSPARENT {
            return i;
        }
        self.fill(bin, c)
    }

    /// The index of a colour whose bin has not been seen yet (and the bin's entry filled).
    #[cold]
    #[inline(never)]
    fn fill(&mut self, bin: usize, c: [u8; 3]) -> u8 {
        // a drawing colour if one falls in the bin (they fall in distinct bins, see the test),
        // else the palette colour nearest to the bin's centre
        let exact = colors::ALL
            .iter()
            .position(|e| (e.0 >> 3, e.1 >> 3, e.2 >> 3) == (c[0] >> 3, c[1] >> 3, c[2] >> 3));
        let i = match exact {
            Some(i) => i as u8,
            None => self
                .palette
                .nearest([(c[0] & !7) | 4, (c[1] & !7) | 4, (c[2] & !7) | 4]),
        };
        self.table[bin] = i;
        i
    }

    pub(super) fn map(&mut self, rgb: &[u8], out: &mut [u8]) {
        for (px, o) in rgb.chunks_exact(3).zip(out.iter_mut()) {
            *o = self.index([px[0], px[1], px[2]]);
        }
    }
}

/// Bounding box (x0, y0, x1, y1), inclusive, of the pixels (`bpp` bytes each) that differ
/// between two `w × h` images; x1 < x0 if none.
#[cfg(test)]
pub(super) fn changed_box(
    a: &[u8],
    b: &[u8],
    w: usize,
    h: usize,
    bpp: usize,
) -> (usize, usize, usize, usize) {
    changed_spans(a, b, w, h, bpp, &mut Vec::new())
}

/// [`changed_box`], and in `spans` each row's first and last differing pixel (`None`: the row
/// is unchanged).
pub(super) fn changed_spans(
    a: &[u8],
    b: &[u8],
    w: usize,
    h: usize,
    bpp: usize,
    spans: &mut Vec<Option<(usize, usize)>>,
) -> (usize, usize, usize, usize) {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    let stride = w * bpp;
    spans.clear();
    for y in 0..h {
        let (ra, rb) = (
            &a[y * stride..(y + 1) * stride],
            &b[y * stride..(y + 1) * stride],
        );
        if ra == rb {
            spans.push(None);
            continue;
        }
        let (first, last) = (
            first_difference(ra, rb) / bpp,
            last_difference(ra, rb) / bpp,
        );
        spans.push(Some((first, last)));
        x0 = x0.min(first);
        x1 = x1.max(last);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if y0 == h {
        (1, 0, 0, 0)
    } else {
        (x0, y0, x1, y1)
    }
}

/// Index of the first byte where two slices of equal length differ (0 if none), eight bytes
/// at a time.
pub(super) fn first_difference(a: &[u8], b: &[u8]) -> usize {
    let n = a.len().min(b.len());
    let mut i = 0;
    while i + 8 <= n {
        let (x, y) = (word(a, i), word(b, i));
        if x != y {
            return i + ((x ^ y).trailing_zeros() / 8) as usize;
        }
        i += 8;
    }
    (i..n).find(|&k| a[k] != b[k]).unwrap_or(0)
}

/// Index of the last byte where two slices of equal length differ (`len − 1` if none), eight
/// bytes at a time.
pub(super) fn last_difference(a: &[u8], b: &[u8]) -> usize {
    let n = a.len().min(b.len());
    let mut end = n;
    while end >= 8 {
        let (x, y) = (word(a, end - 8), word(b, end - 8));
        if x != y {
            return end - 1 - ((x ^ y).leading_zeros() / 8) as usize;
        }
        end -= 8;
    }
    (0..end).rev().find(|&k| a[k] != b[k]).unwrap_or(n - 1)
}

/// The eight bytes at `i`, little-endian (byte `i` the lowest).
fn word(s: &[u8], i: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&s[i..i + 8]);
    u64::from_le_bytes(w)
}

pub(super) fn write_png(path: &Path, rgb: &[u8], w: u32, h: u32) -> Result<(), ReplayError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let png_err = |e: png::EncodingError| ReplayError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)
}
