//! Timelapses of RGB frames: animated GIFs (streamed, one frame at a time) and PNG strips/grids.
//!
//! Shared by the whole project (the simulator's `--gif`, the MPC timelapse, world-model figures):
//! the API takes plain [`RgbImage`]s, whatever drew them. GIF frames whose image has at most 256
//! distinct colours (every BEV frame, and most figures) are encoded with an exact palette — no
//! dithering, no colour shift; richer images fall back to the `gif` crate's NeuQuant quantiser.
//! Files are written atomically: the GIF goes to a temporary file renamed on [`GifWriter::finish`].

use std::path::{Path, PathBuf};

use tarmac_fs::AtomicFile;

use ::image::RgbImage;

use crate::error::{BevError, Result};

/// Writes an animated, looping GIF frame by frame.
pub struct GifWriter {
    path: PathBuf,
    encoder: Option<gif::Encoder<AtomicFile>>,
    width: u16,
    height: u16,
    delay_cs: u16,
    frames: usize,
    palette: Vec<[u8; 3]>,
    indices: Vec<u8>,
}

impl GifWriter {
    /// Starts a `width × height` GIF at `path`, each frame shown for `delay_cs` hundredths of a
    /// second (5 for the simulator's 20 Hz), looping forever.
    pub fn create(path: &Path, width: u32, height: u32, delay_cs: u16) -> Result<GifWriter> {
        let (Ok(w), Ok(h)) = (u16::try_from(width), u16::try_from(height)) else {
            return Err(BevError::ImageSize(format!(
                "{width}×{height} is larger than a GIF allows (65535)"
            )));
        };
        if w == 0 || h == 0 {
            return Err(BevError::ImageSize("GIF frames cannot be empty".into()));
        }
        crate::legend::check_image_size(u64::from(width), u64::from(height))?;
        let gif_err = |e: gif::EncodingError| BevError::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let file = AtomicFile::create(path).map_err(|error| BevError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let mut encoder = gif::Encoder::new(file, w, h, &[]).map_err(gif_err)?;
        encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        Ok(GifWriter {
            path: path.to_path_buf(),
            encoder: Some(encoder),
            width: w,
            height: h,
            delay_cs,
            frames: 0,
            palette: Vec::with_capacity(256),
            indices: Vec::new(),
        })
    }

    /// Appends one frame; it must have the size given to [`GifWriter::create`].
    pub fn push(&mut self, img: &RgbImage) -> Result<()> {
        if img.width() != u32::from(self.width) || img.height() != u32::from(self.height) {
            return Err(BevError::ImageSize(format!(
                "frame {} is {}×{}, the GIF is {}×{}",
                self.frames,
                img.width(),
                img.height(),
                self.width,
                self.height
            )));
        }
        let mut frame = if self.exact_palette(img.as_raw()) {
            let palette: Vec<u8> = self.palette.iter().flatten().copied().collect();
            gif::Frame::from_palette_pixels(
                self.width,
                self.height,
                std::mem::take(&mut self.indices),
                palette,
                None,
            )
        } else {
            gif::Frame::from_rgb_speed(self.width, self.height, img.as_raw(), 10)
        };
        frame.delay = self.delay_cs;
        let encoder = self.encoder.as_mut().expect("encoder lives until finish");
        encoder.write_frame(&frame).map_err(|e| BevError::Image {
            path: self.path.clone(),
            reason: e.to_string(),
        })?;
        if let std::borrow::Cow::Owned(v) = frame.buffer {
            self.indices = v;
        }
        self.frames += 1;
        Ok(())
    }

    /// Builds the exact palette and index buffer of `rgb`; false when it has over 256 colours.
    fn exact_palette(&mut self, rgb: &[u8]) -> bool {
        self.palette.clear();
        self.indices.clear();
        let mut last: Option<([u8; 3], u8)> = None;
        for px in rgb.chunks_exact(3) {
            let c = [px[0], px[1], px[2]];
            let idx = match last {
                Some((lc, li)) if lc == c => li,
                _ => match self.palette.iter().position(|&p| p == c) {
                    Some(k) => k as u8,
                    None if self.palette.len() < 256 => {
                        self.palette.push(c);
                        (self.palette.len() - 1) as u8
                    }
                    None => return false,
                },
            };
            last = Some((c, idx));
            self.indices.push(idx);
        }
        true
    }

    /// Number of frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Finishes the file and moves it into place.
    pub fn finish(mut self) -> Result<()> {
        let io_err = |error| BevError::Io {
            path: self.path.clone(),
            error,
        };
        let encoder = self.encoder.take().expect("encoder lives until finish");
        let file = encoder.into_inner().map_err(|e| BevError::Image {
            path: self.path.clone(),
            reason: e.to_string(),
        })?;
        file.commit().map_err(io_err)
    }
}

/// Lays `frames` (all the same size) out left to right, top to bottom, `columns` per row, with
/// `gap` white pixels between them.
pub fn grid(frames: &[RgbImage], columns: usize, gap: u32) -> Result<RgbImage> {
    let first = frames
        .first()
        .ok_or_else(|| BevError::ImageSize("no frames to lay out".into()))?;
    let (w, h) = first.dimensions();
    if let Some((k, f)) = frames
        .iter()
        .enumerate()
        .find(|(_, f)| f.dimensions() != (w, h))
    {
        return Err(BevError::ImageSize(format!(
            "frame {k} is {}×{}, frame 0 is {w}×{h}",
            f.width(),
            f.height()
        )));
    }
    let cols = columns.clamp(1, frames.len()) as u32;
    let rows = frames.len().div_ceil(cols as usize) as u32;
    let mut out = RgbImage::from_pixel(
        cols * w + (cols - 1) * gap,
        rows * h + (rows - 1) * gap,
        ::image::Rgb([255, 255, 255]),
    );
    for (k, f) in frames.iter().enumerate() {
        let (c, r) = (k as u32 % cols, k as u32 / cols);
        ::image::imageops::replace(
            &mut out,
            f,
            i64::from(c * (w + gap)),
            i64::from(r * (h + gap)),
        );
    }
    Ok(out)
}

/// Writes `frames` as one PNG strip (`columns` per row; `frames.len()` for a single row).
pub fn save_png_strip(frames: &[RgbImage], columns: usize, gap: u32, path: &Path) -> Result<()> {
    crate::legend::save_png(&grid(frames, columns, gap)?, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tarmac-bev-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn gif_roundtrips_exact_colours() {
        let dir = tmpdir("gif");
        let path = dir.join("t.gif");
        let mut w = GifWriter::create(&path, 4, 3, 5).unwrap();
        let a = RgbImage::from_fn(4, 3, |x, y| ::image::Rgb([x as u8 * 60, y as u8 * 90, 7]));
        let b = RgbImage::from_pixel(4, 3, ::image::Rgb([148, 0, 211]));
        w.push(&a).unwrap();
        w.push(&b).unwrap();
        assert!(w.push(&RgbImage::new(3, 3)).is_err());
        assert!(!path.exists(), "nothing at the target before finish");
        w.finish().unwrap();

        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
        let mut n = 0;
        while let Some(f) = dec.read_next_frame().unwrap() {
            let want = if n == 0 { &a } else { &b };
            for (px, q) in f.buffer.chunks_exact(4).zip(want.pixels()) {
                assert_eq!(&px[..3], &q.0);
            }
            assert_eq!(f.delay, 5);
            n += 1;
        }
        assert_eq!(n, 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn many_colour_frames_fall_back_to_quantiser() {
        let dir = tmpdir("gifq");
        let path = dir.join("q.gif");
        let mut w = GifWriter::create(&path, 32, 32, 10).unwrap();
        let img = RgbImage::from_fn(32, 32, |x, y| ::image::Rgb([x as u8 * 8, y as u8 * 8, 128]));
        w.push(&img).unwrap();
        w.finish().unwrap();
        assert!(std::fs::metadata(&path).unwrap().len() > 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn dropped_writer_leaves_nothing() {
        let dir = tmpdir("gifd");
        let path = dir.join("d.gif");
        {
            let mut w = GifWriter::create(&path, 2, 2, 5).unwrap();
            w.push(&RgbImage::new(2, 2)).unwrap();
        }
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn grid_layout() {
        let a = RgbImage::from_pixel(2, 2, ::image::Rgb([1, 2, 3]));
        let g = grid(&[a.clone(), a.clone(), a.clone()], 2, 1).unwrap();
        assert_eq!(g.dimensions(), (5, 5));
        assert_eq!(g.get_pixel(2, 0).0, [255, 255, 255]);
        assert_eq!(g.get_pixel(3, 0).0, [1, 2, 3]);
        assert_eq!(g.get_pixel(4, 4).0, [255, 255, 255]);
        assert!(grid(&[a, RgbImage::new(1, 1)], 2, 0).is_err());
        assert!(grid(&[], 2, 0).is_err());
    }
}
