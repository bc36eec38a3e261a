//! Distance from a point to a line segment.

/// Squared distance from `p` to the segment `a b` (to `a` when the segment has no length).
pub fn segment_distance_2(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let u = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (p[0] - a[0] - u * dx, p[1] - a[1] - u * dy);
    ex * ex + ey * ey
}

#[cfg(test)]
mod tests {
    use super::segment_distance_2;

    #[test]
    fn nearest_point_is_inside_or_an_end() {
        let (a, b) = ([0.0, 0.0], [4.0, 0.0]);
        assert_eq!(segment_distance_2(a, b, [2.0, 3.0]), 9.0);
        assert_eq!(segment_distance_2(a, b, [-3.0, 4.0]), 25.0);
        assert_eq!(segment_distance_2(a, b, [7.0, -4.0]), 25.0);
        assert_eq!(segment_distance_2(a, a, [3.0, 4.0]), 25.0);
    }
}
