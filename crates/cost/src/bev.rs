//! The BEV raster as the cost sees it: a dense `C × H × W` binary grid in the ego frame of SPEC §1.
//!
//! This crate does not depend on the BEV renderer; any `&[u8]` laid out channel-major (`[c][i][j]`)
//! with a resolution in metres per pixel is a frame. Any non-zero byte counts as 1.

/// Channel indices of the BEV (SPEC §1): the workspace's one channel table, from `tarmac-geom`.
pub mod channel {
    pub use tarmac_geom::channel::*;
}

/// Errors describing a malformed BEV frame.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BevError {
    /// The buffer length is not `C·H·W`.
    #[error("BEV buffer has {got} bytes, expected {channels}×{height}×{width} = {expected}")]
    Size {
        /// Bytes given.
        got: usize,
        /// `C·H·W`.
        expected: usize,
        /// C.
        channels: usize,
        /// H.
        height: usize,
        /// W.
        width: usize,
    },
    /// A dimension is zero.
    #[error("BEV has an empty dimension ({channels}×{height}×{width})")]
    Empty {
        /// C.
        channels: usize,
        /// H.
        height: usize,
        /// W.
        width: usize,
    },
    /// The resolution is not a positive finite number.
    #[error("BEV meters_per_pixel must be positive and finite, got {0}")]
    Resolution(f64),
}

/// A borrowed BEV frame: `data[(c·H + i)·W + j]` is pixel `(i, j)` of channel `c`.
#[derive(Debug, Clone, Copy)]
pub struct BevView<'a> {
    data: &'a [u8],
    channels: usize,
    height: usize,
    width: usize,
    meters_per_pixel: f64,
}

impl<'a> BevView<'a> {
    /// Wraps a channel-major buffer after checking its size and resolution.
    pub fn new(
        data: &'a [u8],
        channels: usize,
        height: usize,
        width: usize,
        meters_per_pixel: f64,
    ) -> Result<Self, BevError> {
        if channels == 0 || height == 0 || width == 0 {
            return Err(BevError::Empty {
                channels,
                height,
                width,
            });
        }
        let expected = channels * height * width;
        if data.len() != expected {
            return Err(BevError::Size {
                got: data.len(),
                expected,
                channels,
                height,
                width,
            });
        }
        if !(meters_per_pixel.is_finite() && meters_per_pixel > 0.0) {
            return Err(BevError::Resolution(meters_per_pixel));
        }
        Ok(Self {
            data,
            channels,
            height,
            width,
            meters_per_pixel,
        })
    }

    /// Number of channels `C`.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Height `H` (rows; row 0 is the farthest ahead).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Width `W` (columns; column 0 is the leftmost).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Metres per pixel.
    pub fn meters_per_pixel(&self) -> f64 {
        self.meters_per_pixel
    }

    /// The whole buffer.
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// One channel as an `H·W` row-major slice. Panics if `c ≥ C` (a programming error).
    pub fn channel(&self, c: usize) -> &'a [u8] {
        let n = self.height * self.width;
        &self.data[c * n..(c + 1) * n]
    }

    /// Centre of pixel `(i, j)` in the ego frame, `(forward, left)` metres (SPEC §1).
    pub fn pixel_center(&self, i: usize, j: usize) -> (f64, f64) {
        pixel_center(self.height, self.width, self.meters_per_pixel, i, j)
    }
}

pub use tarmac_geom::pixel_center;

/// An owned BEV frame (for frames loaded from files or built by tests and tools).
#[derive(Debug, Clone, PartialEq)]
pub struct Bev {
    data: Vec<u8>,
    channels: usize,
    height: usize,
    width: usize,
    meters_per_pixel: f64,
}

impl Bev {
    /// An all-zero frame.
    pub fn zeros(
        channels: usize,
        height: usize,
        width: usize,
        meters_per_pixel: f64,
    ) -> Result<Self, BevError> {
        Self::from_vec(
            vec![0; channels * height * width],
            channels,
            height,
            width,
            meters_per_pixel,
        )
    }

    /// Takes ownership of a channel-major buffer after the same checks as [`BevView::new`].
    pub fn from_vec(
        data: Vec<u8>,
        channels: usize,
        height: usize,
        width: usize,
        meters_per_pixel: f64,
    ) -> Result<Self, BevError> {
        BevView::new(&data, channels, height, width, meters_per_pixel)?;
        Ok(Self {
            data,
            channels,
            height,
            width,
            meters_per_pixel,
        })
    }

    /// Borrows the frame.
    pub fn view(&self) -> BevView<'_> {
        BevView {
            data: &self.data,
            channels: self.channels,
            height: self.height,
            width: self.width,
            meters_per_pixel: self.meters_per_pixel,
        }
    }

    /// Sets pixel `(c, i, j)` to `value` (non-zero = set). Panics on out-of-range indices.
    pub fn set(&mut self, c: usize, i: usize, j: usize, value: u8) {
        let idx = (c * self.height + i) * self.width + j;
        self.data[idx] = value;
    }

    /// Mutable access to the raw buffer, for renderers.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_centres_follow_spec() {
        let (f, l) = pixel_center(192, 192, 0.2, 191, 95);
        assert!((f - 0.1).abs() < 1e-12 && (l - 0.1).abs() < 1e-12);
        let (f, l) = pixel_center(192, 192, 0.2, 0, 0);
        assert!((f - 38.3).abs() < 1e-12 && (l - 19.1).abs() < 1e-12);
    }

    #[test]
    fn view_checks_sizes() {
        assert!(matches!(
            BevView::new(&[0; 5], 1, 2, 3, 0.2),
            Err(BevError::Size { .. })
        ));
        assert!(matches!(
            BevView::new(&[], 0, 2, 3, 0.2),
            Err(BevError::Empty { .. })
        ));
        assert!(matches!(
            BevView::new(&[0; 6], 1, 2, 3, 0.0),
            Err(BevError::Resolution(_))
        ));
        let v = BevView::new(&[0, 1, 2, 3, 4, 5, 6, 7], 2, 2, 2, 0.5).unwrap();
        assert_eq!(v.channel(1), &[4, 5, 6, 7]);
    }
}
