//! Comparing rasters: the "within one pixel" tolerance and "any pixel set" downsampling.
//!
//! Used to check that sampled static layers agree with exact polygon filling, and that a frame
//! rendered at a coarse resolution agrees with a fine frame downsampled.

use crate::frame::BevFrame;

/// Pixels of channel `oc` of `other` (`H × W`) that are not within one pixel of channel `c` of
/// `reference`: a pixel is fine when `reference` takes the same value somewhere in its
/// 8-neighbourhood, i.e. `erode(reference) ⊆ other ⊆ dilate(reference)`.
///
/// `reference` is either the same size as `other` (neighbourhoods are clipped at the frame
/// border) or has a one-pixel margin all round (`(H + 2) × (W + 2)`, pixel `(i, j)` of `other`
/// being `(i + 1, j + 1)` of `reference`), which also judges border pixels fairly when a shape's
/// edge lies just outside the frame. Returns the offending `(row, column)`s.
pub fn not_within_one_pixel(
    reference: &BevFrame,
    c: usize,
    other: &BevFrame,
    oc: usize,
) -> Vec<(usize, usize)> {
    let (h, w) = (other.height(), other.width());
    let margin = if (reference.height(), reference.width()) == (h + 2, w + 2) {
        1
    } else {
        assert_eq!(
            (reference.height(), reference.width()),
            (h, w),
            "reference must be H × W or (H + 2) × (W + 2)"
        );
        0
    };
    let (rh, rw) = (reference.height() as i64, reference.width() as i64);
    let mut bad = Vec::new();
    for i in 0..h {
        for j in 0..w {
            let o = other.get(oc, i, j);
            let (ci, cj) = ((i + margin) as i64, (j + margin) as i64);
            let mut found = false;
            'search: for a in ci - 1..=ci + 1 {
                for b in cj - 1..=cj + 1 {
                    if a >= 0
                        && b >= 0
                        && a < rh
                        && b < rw
                        && reference.get(c, a as usize, b as usize) == o
                    {
                        found = true;
                        break 'search;
                    }
                }
            }
            if !found {
                bad.push((i, j));
            }
        }
    }
    bad
}

/// `frame` downsampled by an integer `factor`: an output pixel is set when any of the
/// `factor × factor` input pixels it covers is set. `H` and `W` must be multiples of `factor`.
pub fn downsample_any(frame: &BevFrame, factor: usize) -> BevFrame {
    let f = factor.max(1);
    assert!(frame.height().is_multiple_of(f) && frame.width().is_multiple_of(f));
    let (h, w) = (frame.height() / f, frame.width() / f);
    let mut out = BevFrame::new(frame.channels(), h, w);
    for c in 0..frame.channels() {
        for i in 0..frame.height() {
            for j in 0..frame.width() {
                if frame.get(c, i, j) {
                    out.set(c, i / f, j / f, true);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_and_downsampling() {
        let mut a = BevFrame::new(1, 6, 6);
        for i in 1..5 {
            for j in 1..4 {
                a.set(0, i, j, true);
            }
        }
        let mut b = a.clone();
        b.set(0, 1, 4, true); // grown by one pixel at the boundary: fine
        assert!(not_within_one_pixel(&a, 0, &b, 0).is_empty());
        b.set(0, 5, 5, false);
        let mut far = a.clone();
        far.set(0, 5, 5, true); // two pixels from the shape: not fine
        assert_eq!(not_within_one_pixel(&a, 0, &far, 0), vec![(5, 5)]);
        let d = downsample_any(&a, 2);
        assert_eq!((d.height(), d.width()), (3, 3));
        assert!(d.get(0, 0, 0) && d.get(0, 2, 1) && !d.get(0, 0, 2));
    }
}
