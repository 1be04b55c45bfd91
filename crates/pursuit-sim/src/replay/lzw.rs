//! GIF's LZW compression (variable-width codes, least significant bit first, 8-bit symbols),
//! with a fast path for long runs of one symbol — the "unchanged" (transparent) pixels that
//! make up most of a replay frame after the first.
//!
//! The code stream is the classic one (the same decisions as Go's `compress/lzw` writer): a
//! clear code first, a code emitted whenever the current string plus the next symbol is not in
//! the table, the width growing when the next code reaches a power of two, a clear code when
//! the table is full. The fast path only skips the table look-ups of a run whose strings are
//! already known (the strings `s`, `ss`, `sss`, … of the run symbol `s` and their codes are
//! kept in a side table), so it emits exactly the codes the plain algorithm would.

const LIT_WIDTH: u32 = 8;
const CLEAR: u32 = 1 << LIT_WIDTH;
const EOI: u32 = CLEAR + 1;
const MAX_CODE: u32 = (1 << 12) - 1;
const TABLE_BITS: u32 = 14;
const TABLE_MASK: u32 = (1 << TABLE_BITS) - 1;
const EMPTY: u32 = u32::MAX;

/// An LZW encoder whose tables are reused from frame to frame.
pub struct Lzw {
    /// Open-addressing hash table: `(prefix code << 8 | symbol) << 12 | code`.
    table: Vec<u32>,
    /// `runs[k]`: the code of the run symbol repeated `k` times (k ≥ 2), for `k ≤ run_max`.
    runs: Vec<u16>,
    run_max: usize,
    hi: u32,
    width: u32,
    overflow: u32,
    acc: u64,
    nbits: u32,
}

impl Lzw {
    pub fn new() -> Lzw {
        Lzw {
            table: vec![EMPTY; 1 << TABLE_BITS],
            runs: vec![0; MAX_CODE as usize + 2],
            run_max: 1,
            hi: EOI,
            width: LIT_WIDTH + 1,
            overflow: CLEAR << 1,
            acc: 0,
            nbits: 0,
        }
    }

    fn reset(&mut self) {
        self.table.fill(EMPTY);
        self.run_max = 1;
        self.hi = EOI;
        self.width = LIT_WIDTH + 1;
        self.overflow = CLEAR << 1;
    }

    #[inline]
    fn put(&mut self, code: u32, out: &mut Vec<u8>) {
        self.acc |= u64::from(code) << self.nbits;
        self.nbits += self.width;
        while self.nbits >= 8 {
            out.push(self.acc as u8);
            self.acc >>= 8;
            self.nbits -= 8;
        }
    }

    /// The next code is taken; false if the table was full (and has been cleared).
    #[inline]
    fn inc_hi(&mut self, out: &mut Vec<u8>) -> bool {
        self.hi += 1;
        if self.hi == self.overflow {
            self.width += 1;
            self.overflow <<= 1;
        }
        if self.hi == MAX_CODE {
            self.put(CLEAR, out);
            self.reset();
            return false;
        }
        true
    }

    /// Append the image data of `data` (symbols) to `out`: the minimum code size byte (8) then
    /// the LZW bytes (not yet cut into sub-blocks). `run` is the symbol whose runs are
    /// fast-pathed.
    pub fn encode(&mut self, data: &[u8], run: u8, out: &mut Vec<u8>) {
        self.reset();
        self.acc = 0;
        self.nbits = 0;
        out.push(LIT_WIDTH as u8);
        self.put(CLEAR, out);
        let Some((&first, rest)) = data.split_first() else {
            self.put(EOI, out);
            self.flush(out);
            return;
        };
        let mut code = u32::from(first);
        // k if `code` is the run symbol repeated k times, else 0
        let mut k = usize::from(first == run);
        let mut i = 0;
        while i < rest.len() {
            let x = rest[i];
            if x == run && k > 0 && k < self.run_max {
                // jump along the run as far as known strings reach
                let room = self.run_max - k;
                let n = run_length(&rest[i..], run, room);
                k += n;
                code = u32::from(self.runs[k]);
                i += n;
                continue;
            }
            let key = code << 8 | u32::from(x);
            let mut h = (key >> 12 ^ key) & TABLE_MASK;
            let mut hit = None;
            loop {
                let t = self.table[h as usize];
                if t == EMPTY {
                    break;
                }
                if t >> 12 == key {
                    hit = Some(t & MAX_CODE);
                    break;
                }
                h = (h + 1) & TABLE_MASK;
            }
            i += 1;
            if let Some(c) = hit {
                code = c;
                k = if k > 0 && x == run { k + 1 } else { 0 };
                continue;
            }
            self.put(code, out);
            let extends_run = k > 0 && x == run;
            code = u32::from(x);
            let grew = k + 1;
            k = usize::from(x == run);
            if !self.inc_hi(out) {
                continue;
            }
            self.table[h as usize] = key << 12 | self.hi;
            if extends_run {
                self.runs[grew] = self.hi as u16;
                self.run_max = grew;
            }
        }
        self.put(code, out);
        self.inc_hi(out);
        self.put(EOI, out);
        self.flush(out);
    }

    fn flush(&mut self, out: &mut Vec<u8>) {
        if self.nbits > 0 {
            out.push(self.acc as u8);
        }
        self.acc = 0;
        self.nbits = 0;
    }
}

/// How many bytes at the start of `s`, at most `max`, equal `b` (eight at a time).
#[inline]
fn run_length(s: &[u8], b: u8, max: usize) -> usize {
    let s = &s[..max.min(s.len())];
    let splat = u64::from_ne_bytes([b; 8]);
    let mut chunks = s.chunks_exact(8);
    let mut n = 0;
    for c in &mut chunks {
        let mut w = [0u8; 8];
        w.copy_from_slice(c);
        let x = u64::from_le_bytes(w) ^ splat;
        if x != 0 {
            return n + (x.trailing_zeros() / 8) as usize;
        }
        n += 8;
    }
    n + chunks.remainder().iter().take_while(|&&c| c == b).count()
}

#[cfg(test)]
mod tests {
    #[test]
    fn run_length_counts_the_leading_run() {
        let s: Vec<u8> = (0..40)
            .map(|i| if i == 19 || i == 37 { 3 } else { 255 })
            .collect();
        for start in 0..s.len() {
            for max in 0..=s.len() + 2 {
                let want = s[start..]
                    .iter()
                    .take(max)
                    .take_while(|&&b| b == 255)
                    .count();
                assert_eq!(
                    super::run_length(&s[start..], 255, max),
                    want,
                    "{start} {max}"
                );
            }
        }
    }

    use super::*;
    use std::borrow::Cow;

    /// Encode `data` as a one-frame GIF with our LZW and decode it with the gif crate.
    fn roundtrip(data: &[u8], w: u16, h: u16) -> Vec<u8> {
        let mut lzw = Lzw::new();
        let mut buf = Vec::new();
        lzw.encode(data, 255, &mut buf);
        let palette: Vec<u8> = (0..=255u8).flat_map(|i| [i, i, i]).collect();
        let mut file = Vec::new();
        {
            let mut enc = gif::Encoder::new(&mut file, w, h, &palette).unwrap();
            enc.write_lzw_pre_encoded_frame(&gif::Frame {
                width: w,
                height: h,
                buffer: Cow::Borrowed(&buf),
                ..gif::Frame::default()
            })
            .unwrap();
        }
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut dec = opts.read_info(&file[..]).unwrap();
        dec.read_next_frame().unwrap().unwrap().buffer.to_vec()
    }

    #[test]
    fn decodes_to_the_input() {
        let mut x = 12345u32;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        let (w, h) = (300u16, 200u16);
        let n = w as usize * h as usize;
        // random symbols (many table resets)
        let random: Vec<u8> = (0..n).map(|_| rnd() as u8).collect();
        // long runs of the run symbol with sparse others, as in a replay frame
        let sparse: Vec<u8> = (0..n)
            .map(|_| {
                if rnd() % 50 == 0 {
                    (rnd() % 8) as u8
                } else {
                    255
                }
            })
            .collect();
        // one long run, then a few symbols
        let mut runs = vec![255u8; n];
        runs[n - 3..].copy_from_slice(&[1, 255, 2]);
        // runs of a symbol that is not fast-pathed
        let other: Vec<u8> = (0..n)
            .map(|i| if (i / 700) % 2 == 0 { 7 } else { 255 })
            .collect();
        for (name, d) in [
            ("random", random),
            ("sparse", sparse),
            ("runs", runs),
            ("other", other),
        ] {
            assert_eq!(roundtrip(&d, w, h), d, "{name}");
        }
        assert_eq!(roundtrip(&[255], 1, 1), vec![255]);
        assert_eq!(roundtrip(&[3], 1, 1), vec![3]);
    }
}
