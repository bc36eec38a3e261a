//! The bit-packed BEV frame: 1 bit per pixel per channel.
//!
//! Layout: channel-major, then row-major; each row is `⌈W/64⌉` little-endian `u64` words and pixel
//! `(i, j)` of channel `c` is bit `j % 64` of word `c·H·⌈W/64⌉ + i·⌈W/64⌉ + j / 64`. Bits past `W` in
//! the last word of a row are always 0. A 12 × 192 × 192 frame is 12·192·3 words = 55,296 bytes.
//! Whole-word access ([`BevFrame::row_words_mut`]) is what makes rasterising spans and sampling
//! static layers cheap.

use crate::config::BevConfig;
use crate::error::{BevError, Result};

/// A binary `[C, H, W]` raster, bit-packed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BevFrame {
    channels: usize,
    height: usize,
    width: usize,
    words_per_row: usize,
    words: Vec<u64>,
}

/// The eight dense 0/1 pixels of each byte of a packed row (least significant bit first): the
/// lookup table of [`BevFrame::write_dense_u8`].
const BYTE_PIXELS: [[u8; 8]; 256] = {
    let mut table = [[0u8; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let mut bit = 0;
        while bit < 8 {
            table[b][bit] = ((b >> bit) & 1) as u8;
            bit += 1;
        }
        b += 1;
    }
    table
};

/// [`BYTE_PIXELS`] as `f32` 0.0/1.0 values: the table of [`BevFrame::write_dense_f32`].
const BYTE_PIXELS_F32: [[f32; 8]; 256] = {
    let mut table = [[0.0f32; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let mut bit = 0;
        while bit < 8 {
            table[b][bit] = BYTE_PIXELS[b][bit] as f32;
            bit += 1;
        }
        b += 1;
    }
    table
};

impl BevFrame {
    /// An all-zero frame of `channels × height × width`.
    pub fn new(channels: usize, height: usize, width: usize) -> BevFrame {
        let words_per_row = width.div_ceil(64);
        BevFrame {
            channels,
            height,
            width,
            words_per_row,
            words: vec![0; channels * height * words_per_row],
        }
    }

    /// An all-zero frame shaped like `config`.
    pub fn for_config(config: &BevConfig) -> BevFrame {
        BevFrame::new(config.num_channels(), config.height, config.width)
    }

    /// Channels `C`.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Rows `H`.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Columns `W`.
    pub fn width(&self) -> usize {
        self.width
    }

    /// `u64` words per row (`⌈W/64⌉`).
    pub fn words_per_row(&self) -> usize {
        self.words_per_row
    }

    /// Bytes held by the packed bits (55,296 for 12 × 192 × 192).
    pub fn byte_len(&self) -> usize {
        self.words.len() * 8
    }

    /// The packed words (layout in the module docs).
    pub fn words(&self) -> &[u64] {
        &self.words
    }

    /// Clears every bit, keeping the allocation.
    pub fn clear(&mut self) {
        self.words.fill(0);
    }

    fn word_index(&self, c: usize, i: usize, j: usize) -> usize {
        (c * self.height + i) * self.words_per_row + j / 64
    }

    /// The bit of pixel `(i, j)` of channel `c`. Panics when out of range (a programming error).
    pub fn get(&self, c: usize, i: usize, j: usize) -> bool {
        assert!(c < self.channels && i < self.height && j < self.width);
        (self.words[self.word_index(c, i, j)] >> (j % 64)) & 1 == 1
    }

    /// Sets the bit of pixel `(i, j)` of channel `c` to `value`. Panics when out of range.
    pub fn set(&mut self, c: usize, i: usize, j: usize, value: bool) {
        assert!(c < self.channels && i < self.height && j < self.width);
        let k = self.word_index(c, i, j);
        let bit = 1u64 << (j % 64);
        if value {
            self.words[k] |= bit;
        } else {
            self.words[k] &= !bit;
        }
    }

    /// The words of row `i` of channel `c`.
    pub fn row_words(&self, c: usize, i: usize) -> &[u64] {
        let k = (c * self.height + i) * self.words_per_row;
        &self.words[k..k + self.words_per_row]
    }

    /// The words of row `i` of channel `c`, mutable. Callers must keep the bits past `W` zero
    /// ([`BevFrame::row_tail_mask`]).
    pub fn row_words_mut(&mut self, c: usize, i: usize) -> &mut [u64] {
        let k = (c * self.height + i) * self.words_per_row;
        &mut self.words[k..k + self.words_per_row]
    }

    /// All rows of channel `c` as one word slice (`H · words_per_row` words).
    pub fn channel_words(&self, c: usize) -> &[u64] {
        let n = self.height * self.words_per_row;
        &self.words[c * n..(c + 1) * n]
    }

    /// All rows of channel `c`, mutable (same caveat as [`BevFrame::row_words_mut`]).
    pub fn channel_words_mut(&mut self, c: usize) -> &mut [u64] {
        let n = self.height * self.words_per_row;
        &mut self.words[c * n..(c + 1) * n]
    }

    /// The mask of valid bits in word `k` of a row (all ones except in the last word when `W` is
    /// not a multiple of 64).
    pub fn row_tail_mask(&self, k: usize) -> u64 {
        let valid = self.width.saturating_sub(k * 64).min(64);
        if valid == 64 {
            u64::MAX
        } else {
            (1u64 << valid) - 1
        }
    }

    /// Number of set pixels in channel `c`.
    pub fn count(&self, c: usize) -> usize {
        self.channel_words(c)
            .iter()
            .map(|w| w.count_ones() as usize)
            .sum()
    }

    /// Writes the frame as dense `f32` 0.0/1.0 values in `[C, H, W]` order into `out`
    /// (length `C·H·W`), without allocating: the hot path of feeding a network.
    pub fn write_dense_f32(&self, out: &mut [f32]) {
        self.write_dense(out, &BYTE_PIXELS_F32);
    }

    /// Writes the frame as dense `u8` 0/1 values in `[C, H, W]` order into `out` (length `C·H·W`):
    /// the observation of every step (the cost, the Python environment).
    pub fn write_dense_u8(&self, out: &mut [u8]) {
        self.write_dense(out, &BYTE_PIXELS);
    }

    /// The dense writers' one loop, eight pixels per lookup in `table` (the pixels of each byte
    /// value). Written by hand because the bit-by-bit loop it replaced was an environment step's
    /// largest cost.
    fn write_dense<T: Copy + From<u8>>(&self, out: &mut [T], table: &[[T; 8]; 256]) {
        assert_eq!(out.len(), self.channels * self.height * self.width);
        for (row, dst) in out.chunks_exact_mut(self.width.max(1)).enumerate() {
            let words = &self.words[row * self.words_per_row..(row + 1) * self.words_per_row];
            let mut full = dst.chunks_exact_mut(64);
            for (pixels, &word) in (&mut full).zip(words) {
                for (group, byte) in pixels.chunks_exact_mut(8).zip(word.to_le_bytes()) {
                    group.copy_from_slice(&table[usize::from(byte)]);
                }
            }
            let tail = full.into_remainder();
            let done = tail.len() - tail.len() % 8;
            if let Some(&word) = words.get(self.width / 64) {
                let mut groups = tail.chunks_exact_mut(8);
                for (group, byte) in (&mut groups).zip(word.to_le_bytes()) {
                    group.copy_from_slice(&table[usize::from(byte)]);
                }
                for (j, d) in groups.into_remainder().iter_mut().enumerate() {
                    *d = T::from(((word >> (done + j)) & 1) as u8);
                }
            }
        }
    }

    /// The frame as a dense `[C, H, W]` vector of 0.0/1.0.
    pub fn to_dense_f32(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.channels * self.height * self.width];
        self.write_dense_f32(&mut v);
        v
    }

    /// The frame as a dense `[C, H, W]` vector of 0/1 bytes.
    pub fn to_dense_u8(&self) -> Vec<u8> {
        let mut v = vec![0; self.channels * self.height * self.width];
        self.write_dense_u8(&mut v);
        v
    }

    /// A frame from dense `[C, H, W]` values; any non-zero value is a set pixel.
    pub fn from_dense_u8(
        channels: usize,
        height: usize,
        width: usize,
        data: &[u8],
    ) -> Result<BevFrame> {
        if data.len() != channels * height * width {
            return Err(BevError::ImageSize(format!(
                "{} values for a {channels}×{height}×{width} frame",
                data.len()
            )));
        }
        let mut f = BevFrame::new(channels, height, width);
        for (row, src) in data.chunks_exact(width.max(1)).enumerate() {
            let base = row * f.words_per_row;
            for (j, &v) in src.iter().enumerate() {
                f.words[base + j / 64] |= u64::from(v != 0) << (j % 64);
            }
        }
        Ok(f)
    }

    /// A frame holding only the channels at `indices` (in that order) — e.g. the world model's
    /// subset out of a full 12-channel frame.
    pub fn select_channels(&self, indices: &[usize]) -> BevFrame {
        let mut f = BevFrame::new(indices.len(), self.height, self.width);
        for (k, &c) in indices.iter().enumerate() {
            f.channel_words_mut(k)
                .copy_from_slice(self.channel_words(c));
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_frame_is_55296_bytes() {
        let f = BevFrame::for_config(&BevConfig::default());
        assert_eq!(f.byte_len(), 55_296);
    }

    /// The table-driven dense unpacking equals `get` pixel by pixel, for widths that are and are
    /// not multiples of 8 and of 64.
    #[test]
    fn dense_bytes_equal_every_pixel() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for &(c, h, w) in &[(2, 3, 64), (3, 4, 70), (1, 5, 13), (2, 2, 136), (1, 1, 7)] {
            let mut f = BevFrame::new(c, h, w);
            for k in 0..c {
                for i in 0..h {
                    for j in 0..w {
                        state ^= state << 13;
                        state ^= state >> 7;
                        state ^= state << 17;
                        f.set(k, i, j, state & 1 == 1);
                    }
                }
            }
            let d = f.to_dense_u8();
            for k in 0..c {
                for i in 0..h {
                    for j in 0..w {
                        assert_eq!(d[(k * h + i) * w + j] == 1, f.get(k, i, j), "{c}x{h}x{w}");
                    }
                }
            }
            assert!(d.iter().all(|&v| v <= 1));
            let df = f.to_dense_f32();
            assert!(d.iter().zip(&df).all(|(&a, &b)| f32::from(a) == b));
        }
    }

    #[test]
    fn set_get_and_dense_roundtrip() {
        let mut f = BevFrame::new(3, 5, 70);
        f.set(0, 0, 0, true);
        f.set(1, 4, 69, true);
        f.set(2, 2, 64, true);
        f.set(2, 2, 63, true);
        f.set(2, 2, 63, false);
        assert!(f.get(0, 0, 0) && f.get(1, 4, 69) && f.get(2, 2, 64) && !f.get(2, 2, 63));
        assert_eq!((f.count(0), f.count(1), f.count(2)), (1, 1, 1));
        let d = f.to_dense_u8();
        assert_eq!(d[4 * 70 + 69 + 5 * 70], 1);
        assert_eq!(d.iter().map(|&v| v as usize).sum::<usize>(), 3);
        let g = BevFrame::from_dense_u8(3, 5, 70, &d).unwrap();
        assert_eq!(f, g);
        let df = f.to_dense_f32();
        assert_eq!(df[2 * 5 * 70 + 2 * 70 + 64], 1.0);
        assert_eq!(f.row_tail_mask(1), (1 << 6) - 1);
        let s = f.select_channels(&[2, 0]);
        assert!(s.get(0, 2, 64) && s.get(1, 0, 0));
    }
}
