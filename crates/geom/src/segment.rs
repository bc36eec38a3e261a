//! Distance from a point to a line segment, and whether two segments cross.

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

/// Whether segment `p1 p2` properly crosses segment `q1 q2` (touching or collinear segments do
/// not cross).
pub fn segments_cross(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

#[cfg(test)]
mod tests {
    use super::{segment_distance_2, segments_cross};

    #[test]
    fn crossing_is_proper() {
        let (a, b) = ([0.0, 0.0], [4.0, 0.0]);
        assert!(segments_cross(a, b, [2.0, -1.0], [2.0, 1.0]));
        assert!(segments_cross([2.0, -1.0], [2.0, 1.0], a, b));
        // Apart, touching at an end, and collinear overlapping: no crossing.
        assert!(!segments_cross(a, b, [5.0, -1.0], [5.0, 1.0]));
        assert!(!segments_cross(a, b, [4.0, 0.0], [4.0, 2.0]));
        assert!(!segments_cross(a, b, [1.0, 0.0], [6.0, 0.0]));
    }

    #[test]
    fn nearest_point_is_inside_or_an_end() {
        let (a, b) = ([0.0, 0.0], [4.0, 0.0]);
        assert_eq!(segment_distance_2(a, b, [2.0, 3.0]), 9.0);
        assert_eq!(segment_distance_2(a, b, [-3.0, 4.0]), 25.0);
        assert_eq!(segment_distance_2(a, b, [7.0, -4.0]), 25.0);
        assert_eq!(segment_distance_2(a, a, [3.0, 4.0]), 25.0);
    }
}
