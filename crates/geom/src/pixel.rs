//! The BEV pixel ↔ ego-frame transform of SPEC §1.
//!
//! Pixel `(i, j)` (row `i` from the top, column `j` from the left) of an `H × W` raster at `res`
//! metres per pixel has its centre at `fwd = (H − 0.5 − i)·res`, `left = (W/2 − 0.5 − j)·res`: the
//! ego reference point is the midpoint of the bottom edge, the ego heads up the image and its
//! left is the image's left.

/// Ego-frame coordinates `(fwd, left)` in metres of the centre of pixel `(i, j)` of an
/// `height × width` raster at `res` m/px (SPEC §1).
pub fn pixel_center(height: usize, width: usize, res: f64, i: usize, j: usize) -> (f64, f64) {
    (
        (height as f64 - 0.5 - i as f64) * res,
        (width as f64 / 2.0 - 0.5 - j as f64) * res,
    )
}

/// The inverse of [`pixel_center`]: continuous pixel coordinates `(u, v)` of the ego-frame point
/// `(fwd, left)`, `u` growing to the right (columns) and `v` downwards (rows), so that the centre
/// of pixel `(i, j)` is `(j + 0.5, i + 0.5)`.
pub fn ego_to_pixel(height: usize, width: usize, res: f64, fwd: f64, left: f64) -> (f64, f64) {
    (width as f64 / 2.0 - left / res, height as f64 - fwd / res)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_spec_and_inverts() {
        // Bottom-centre pixels straddle the reference point.
        let (f, l) = pixel_center(192, 192, 0.2, 191, 95);
        assert!((f - 0.1).abs() < 1e-12 && (l - 0.1).abs() < 1e-12);
        let (f, l) = pixel_center(192, 192, 0.2, 191, 96);
        assert!((f - 0.1).abs() < 1e-12 && (l + 0.1).abs() < 1e-12);
        let (f, l) = pixel_center(192, 192, 0.2, 0, 0);
        assert!((f - 38.3).abs() < 1e-9 && (l - 19.1).abs() < 1e-9);
        for (h, w, res) in [(192, 192, 0.2), (64, 96, 0.6), (5, 3, 1.0)] {
            for (i, j) in [(0, 0), (h / 2, w - 1), (h - 1, w / 3)] {
                let (f, l) = pixel_center(h, w, res, i, j);
                let (u, v) = ego_to_pixel(h, w, res, f, l);
                assert!((u - (j as f64 + 0.5)).abs() < 1e-9);
                assert!((v - (i as f64 + 0.5)).abs() < 1e-9);
            }
        }
    }
}
