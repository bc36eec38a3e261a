//! Exact rasterisation primitives: polygons, oriented boxes, discs and thick polylines.
//!
//! Written by hand rather than taken from a drawing crate (tiny-skia, imageproc): this is the hot
//! path of every BEV frame, the output is bit-packed, and the semantics must be exact — **a pixel
//! is set iff its centre lies inside the shape**. Anti-aliasing rasterisers answer a different
//! question (coverage), and OpenCV-style line drawing thickens shapes by up to a pixel.
//!
//! All primitives work in *pixel space* `(u, v)`: `u` grows along columns, `v` along rows, and the
//! centre of pixel `(row i, column j)` is `(j + 0.5, i + 0.5)`. An [`Affine`] maps metric
//! coordinates (world or ego frame) to pixel space; for the BEV it encodes SPEC §1's pixel-centre
//! formula.
//!
//! Fill rule: **even-odd**, evaluated exactly like the classic crossing-number test (PNPOLY): for
//! the centre `(x, y)`, an edge `a → b` counts when `(a.y > y) != (b.y > y)` and `x` is left of the
//! edge's crossing `x_int = (b.x − a.x)(y − a.y)/(b.y − a.y) + a.x`; the centre is inside when the
//! count is odd. The scanline fill computes the same crossings with the same arithmetic, so it
//! agrees with the per-pixel test bit for bit (the property tests check this). For simple
//! polygons, convex or concave, even-odd and non-zero agree; they differ only for self-overlapping
//! outlines, where even-odd leaves the doubly covered part empty. Unions of shapes are drawn by
//! filling each shape separately (the sinks OR spans in).
//!
//! Polygons with a non-finite coordinate are skipped (drawn as empty), never a panic.

/// A point in pixel space or in metres, `[x, y]`.
pub type Pt = [f64; 2];

/// A target that receives horizontal spans of set pixels.
pub trait SpanSink {
    /// Number of rows.
    fn rows(&self) -> usize;
    /// Number of columns.
    fn cols(&self) -> usize;
    /// Sets pixels `j0 .. j1` (exclusive) of row `row`; `j0 < j1 <= cols`, `row < rows`.
    fn fill_span(&mut self, row: usize, j0: usize, j1: usize);
}

/// A mutable view of one bit-packed channel: rows of `words_per_row` `u64` words, bit `j % 64` of
/// word `j / 64` is column `j` (the [`crate::BevFrame`] layout).
pub struct BitPlane<'a> {
    words: &'a mut [u64],
    rows: usize,
    cols: usize,
    words_per_row: usize,
}

impl<'a> BitPlane<'a> {
    /// Wraps `words` (`rows · ⌈cols/64⌉` words).
    pub fn new(words: &'a mut [u64], rows: usize, cols: usize) -> BitPlane<'a> {
        let words_per_row = cols.div_ceil(64);
        assert_eq!(words.len(), rows * words_per_row);
        BitPlane {
            words,
            rows,
            cols,
            words_per_row,
        }
    }
}

impl SpanSink for BitPlane<'_> {
    fn rows(&self) -> usize {
        self.rows
    }
    fn cols(&self) -> usize {
        self.cols
    }
    #[inline]
    fn fill_span(&mut self, row: usize, j0: usize, j1: usize) {
        let r = &mut self.words[row * self.words_per_row..(row + 1) * self.words_per_row];
        set_bit_span(r, j0, j1);
    }
}

/// Sets bits `j0 .. j1` of a packed row.
#[inline]
pub fn set_bit_span(row: &mut [u64], j0: usize, j1: usize) {
    if j0 >= j1 {
        return;
    }
    let (w0, b0) = (j0 / 64, j0 % 64);
    let (w1, b1) = (j1 / 64, j1 % 64);
    if w0 == w1 {
        row[w0] |= ((1u64 << (b1 - b0)) - 1) << b0;
    } else {
        row[w0] |= u64::MAX << b0;
        for w in &mut row[w0 + 1..w1] {
            *w = u64::MAX;
        }
        if b1 > 0 {
            row[w1] |= (1u64 << b1) - 1;
        }
    }
}

/// A map from metric coordinates to pixel space that preserves shapes up to a uniform scale
/// (rotation, scale, translation, possibly a mirror): `(u, v) = M·(p − origin) + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    origin: Pt,
    m: [f64; 4],
    t: Pt,
    /// Pixels per metre.
    scale: f64,
}

impl Affine {
    /// World (OpenDRIVE frame) → BEV pixel space for an ego at `(x, y)` heading `yaw`, frame
    /// `height × width` at `res` metres per pixel (SPEC §1): the point `fwd` metres ahead and
    /// `left` metres to the left lands at `u = W/2 − left/res`, `v = H − fwd/res`.
    pub fn ego_bev(x: f64, y: f64, yaw: f64, height: usize, width: usize, res: f64) -> Affine {
        let (s, c) = yaw.sin_cos();
        // fwd = dx·c + dy·s, left = −dx·s + dy·c.
        Affine {
            origin: [x, y],
            m: [s / res, -c / res, -c / res, -s / res],
            t: [width as f64 / 2.0, height as f64],
            scale: 1.0 / res,
        }
    }

    /// World → the pixel space of an axis-aligned grid whose corner `(x0, y0)` is pixel-space
    /// `(0, 0)`: column = ⌊(x − x0)/res⌋, row = ⌊(y − y0)/res⌋ (rows grow with +y).
    pub fn world_grid(x0: f64, y0: f64, res: f64) -> Affine {
        Affine {
            origin: [x0, y0],
            m: [1.0 / res, 0.0, 0.0, 1.0 / res],
            t: [0.0, 0.0],
            scale: 1.0 / res,
        }
    }

    /// Maps one point.
    #[inline]
    pub fn apply(&self, p: Pt) -> Pt {
        let dx = p[0] - self.origin[0];
        let dy = p[1] - self.origin[1];
        [
            self.m[0] * dx + self.m[1] * dy + self.t[0],
            self.m[2] * dx + self.m[3] * dy + self.t[1],
        ]
    }

    /// Pixels per metre (lengths and radii scale by this).
    pub fn scale(&self) -> f64 {
        self.scale
    }
}

#[derive(Clone, Copy, Debug)]
struct Crossing {
    row: u32,
    x: f64,
}

/// The smallest integer `k` with `k + 0.5 >= y`, i.e. the first pixel centre at or after `y`,
/// clamped into `[0, n]`.
#[inline]
fn first_center_at_or_after(y: f64, n: usize) -> usize {
    let n_f = n as f64;
    if y.is_nan() || y > n_f {
        return n;
    }
    if y <= 0.5 {
        return 0;
    }
    // 0.5 < y <= n: k is in 1..=n.
    let mut k = (y - 0.5).ceil() as i64;
    if (k as f64) + 0.5 < y {
        k += 1;
    }
    if ((k - 1) as f64) + 0.5 >= y {
        k -= 1;
    }
    (k.max(0) as usize).min(n)
}

/// The cells `[first, end)` of `0..n` whose centres `k + 0.5` satisfy `lo <= k + 0.5 < hi`.
#[inline]
fn center_range(lo: f64, hi: f64, n: usize) -> (usize, usize) {
    (
        first_center_at_or_after(lo, n),
        first_center_at_or_after(hi, n),
    )
}

/// Reusable scratch for the rasteriser. Keep one per thread and reuse it: after the first few
/// shapes its buffers have grown to size and no primitive allocates again.
#[derive(Default, Debug)]
pub struct Rasterizer {
    crossings: Vec<Crossing>,
    points: Vec<Pt>,
}

impl Rasterizer {
    /// An empty rasteriser.
    pub fn new() -> Rasterizer {
        Rasterizer::default()
    }

    /// Fills the polygon `pts` (pixel space, implicitly closed, even-odd) into `sink`.
    pub fn fill_polygon<S: SpanSink>(&mut self, sink: &mut S, pts: &[Pt]) {
        fill_rings(&mut self.crossings, sink, &[pts]);
    }

    /// Fills several rings as one even-odd shape (so an inner ring cuts a hole).
    pub fn fill_rings<S: SpanSink>(&mut self, sink: &mut S, rings: &[&[Pt]]) {
        fill_rings(&mut self.crossings, sink, rings);
    }

    /// Fills the polygon `pts` given in metres, mapped through `map`.
    pub fn fill_polygon_mapped<S: SpanSink>(&mut self, sink: &mut S, map: &Affine, pts: &[Pt]) {
        self.points.clear();
        self.points.extend(pts.iter().map(|&p| map.apply(p)));
        fill_rings(&mut self.crossings, sink, &[&self.points]);
    }

    /// Fills the oriented box centred at `(x, y)` (metres), heading `yaw`, `length` along the
    /// heading and `width` across it, mapped through `map`.
    #[allow(clippy::too_many_arguments)]
    pub fn fill_box_mapped<S: SpanSink>(
        &mut self,
        sink: &mut S,
        map: &Affine,
        x: f64,
        y: f64,
        yaw: f64,
        length: f64,
        width: f64,
    ) {
        let corners = box_corners(x, y, yaw, length, width);
        let px = corners.map(|p| map.apply(p));
        fill_rings(&mut self.crossings, sink, &[&px]);
    }

    /// Fills the open disc of centre `c` and radius `r` (pixel space): a pixel is set iff
    /// `|centre − c| < r`.
    pub fn fill_disc<S: SpanSink>(&mut self, sink: &mut S, c: Pt, r: f64) {
        fill_disc(sink, c, r);
    }

    /// Fills the disc of centre `c` and radius `r` given in metres, mapped through `map`.
    pub fn fill_disc_mapped<S: SpanSink>(&mut self, sink: &mut S, map: &Affine, c: Pt, r: f64) {
        fill_disc(sink, map.apply(c), r * map.scale());
    }

    /// Strokes the polyline `pts` (pixel space) with a band of total `width`: the union of one
    /// rectangle per segment (butt ends) and a disc of diameter `width` at every interior vertex
    /// (round joins, so bends have no notches).
    pub fn stroke_polyline<S: SpanSink>(&mut self, sink: &mut S, pts: &[Pt], width: f64) {
        stroke(&mut self.crossings, sink, pts, width);
    }

    /// Strokes the polyline `pts` given in metres (width in metres), mapped through `map`.
    pub fn stroke_polyline_mapped<S: SpanSink>(
        &mut self,
        sink: &mut S,
        map: &Affine,
        pts: &[Pt],
        width: f64,
    ) {
        self.points.clear();
        self.points.extend(pts.iter().map(|&p| map.apply(p)));
        stroke(&mut self.crossings, sink, &self.points, width * map.scale());
    }
}

/// The four corners of an oriented box (counter-clockwise from front-left).
pub fn box_corners(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> [Pt; 4] {
    let (s, c) = yaw.sin_cos();
    let (hl, hw) = (length / 2.0, width / 2.0);
    let f = [c * hl, s * hl];
    let l = [-s * hw, c * hw];
    [
        [x + f[0] + l[0], y + f[1] + l[1]],
        [x - f[0] + l[0], y - f[1] + l[1]],
        [x - f[0] - l[0], y - f[1] - l[1]],
        [x + f[0] - l[0], y + f[1] - l[1]],
    ]
}

fn fill_rings<S: SpanSink>(crossings: &mut Vec<Crossing>, sink: &mut S, rings: &[&[Pt]]) {
    let (rows, cols) = (sink.rows(), sink.cols());
    if rows == 0 || cols == 0 {
        return;
    }
    if rings
        .iter()
        .any(|r| r.iter().any(|p| !(p[0].is_finite() && p[1].is_finite())))
    {
        return;
    }
    crossings.clear();
    for ring in rings {
        let n = ring.len();
        if n < 3 {
            continue;
        }
        for k in 0..n {
            // PNPOLY order: `a` is vertex k, `b` the previous vertex.
            let a = ring[k];
            let b = ring[(k + n - 1) % n];
            if a[1] == b[1] {
                continue;
            }
            let (lo, hi) = if a[1] < b[1] {
                (a[1], b[1])
            } else {
                (b[1], a[1])
            };
            let (r0, r1) = center_range(lo, hi, rows);
            for r in r0..r1 {
                let yc = r as f64 + 0.5;
                let x = (b[0] - a[0]) * (yc - a[1]) / (b[1] - a[1]) + a[0];
                crossings.push(Crossing { row: r as u32, x });
            }
        }
    }
    if crossings.is_empty() {
        return;
    }
    crossings.sort_unstable_by(|p, q| p.row.cmp(&q.row).then(p.x.total_cmp(&q.x)));
    for pair in crossings.chunks_exact(2) {
        // Rows always hold an even number of crossings (closed rings), so pairs never straddle rows.
        let (j0, j1) = center_range(pair[0].x, pair[1].x, cols);
        if j0 < j1 {
            sink.fill_span(pair[0].row as usize, j0, j1);
        }
    }
}

fn fill_disc<S: SpanSink>(sink: &mut S, c: Pt, r: f64) {
    let (rows, cols) = (sink.rows(), sink.cols());
    if !(c[0].is_finite() && c[1].is_finite() && r.is_finite()) || r <= 0.0 || cols == 0 {
        return;
    }
    let r2 = r * r;
    let (r0, r1) = center_range(c[1] - r - 1.0, c[1] + r + 1.0, rows);
    for row in r0..r1 {
        let dy = row as f64 + 0.5 - c[1];
        let dy2 = dy * dy;
        if dy2 >= r2 {
            continue;
        }
        let inside = |j: i64| {
            let dx = j as f64 + 0.5 - c[0];
            dx * dx + dy2 < r2
        };
        let h = (r2 - dy2).sqrt();
        let n = cols as i64;
        // Start from the analytic chord (clamped to the grid) and fix the ends with the exact
        // predicate; the loops run at most a step or two.
        let mut j0 = ((c[0] - h - 0.5).ceil() as i64).clamp(0, n);
        while j0 > 0 && inside(j0 - 1) {
            j0 -= 1;
        }
        while j0 < n && !inside(j0) && (j0 as f64 + 0.5) < c[0] {
            j0 += 1;
        }
        if j0 >= n || !inside(j0) {
            continue;
        }
        let mut j1 = ((c[0] + h - 0.5).floor() as i64)
            .saturating_add(1)
            .clamp(j0, n);
        while j1 < n && inside(j1) {
            j1 += 1;
        }
        while j1 > j0 && !inside(j1 - 1) {
            j1 -= 1;
        }
        if j0 < j1 {
            sink.fill_span(row, j0 as usize, j1 as usize);
        }
    }
}

fn stroke<S: SpanSink>(crossings: &mut Vec<Crossing>, sink: &mut S, pts: &[Pt], width: f64) {
    if !(width.is_finite() && width > 0.0) {
        return;
    }
    let hw = width / 2.0;
    for (k, seg) in pts.windows(2).enumerate() {
        let (a, b) = (seg[0], seg[1]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if !(len > 0.0 && len.is_finite()) {
            continue;
        }
        let n = [-dy / len * hw, dx / len * hw];
        let quad = [
            [a[0] + n[0], a[1] + n[1]],
            [b[0] + n[0], b[1] + n[1]],
            [b[0] - n[0], b[1] - n[1]],
            [a[0] - n[0], a[1] - n[1]],
        ];
        fill_rings(crossings, sink, &[&quad]);
        if k + 2 < pts.len() {
            fill_disc(sink, b, hw);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A dense boolean grid, the reference sink.
    struct Grid {
        rows: usize,
        cols: usize,
        cells: Vec<bool>,
    }

    impl Grid {
        fn new(rows: usize, cols: usize) -> Grid {
            Grid {
                rows,
                cols,
                cells: vec![false; rows * cols],
            }
        }
    }

    impl SpanSink for Grid {
        fn rows(&self) -> usize {
            self.rows
        }
        fn cols(&self) -> usize {
            self.cols
        }
        fn fill_span(&mut self, row: usize, j0: usize, j1: usize) {
            assert!(j0 < j1 && j1 <= self.cols && row < self.rows);
            for j in j0..j1 {
                self.cells[row * self.cols + j] = true;
            }
        }
    }

    /// The per-pixel crossing-number test (PNPOLY), the brute-force reference.
    fn pnpoly(pts: &[Pt], x: f64, y: f64) -> bool {
        let n = pts.len();
        let mut inside = false;
        for k in 0..n {
            let a = pts[k];
            let b = pts[(k + n - 1) % n];
            if (a[1] > y) != (b[1] > y) {
                let x_int = (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0];
                if x < x_int {
                    inside = !inside;
                }
            }
        }
        inside
    }

    fn brute<F: Fn(f64, f64) -> bool>(rows: usize, cols: usize, f: F) -> Vec<bool> {
        let mut v = vec![false; rows * cols];
        for i in 0..rows {
            for j in 0..cols {
                v[i * cols + j] = f(j as f64 + 0.5, i as f64 + 0.5);
            }
        }
        v
    }

    fn pt() -> impl Strategy<Value = Pt> {
        (-10.0f64..50.0, -10.0f64..50.0).prop_map(|(x, y)| [x, y])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// Arbitrary polygons (concave, self-intersecting, partly outside) match PNPOLY exactly.
        #[test]
        fn polygon_matches_pnpoly(pts in prop::collection::vec(pt(), 3..12)) {
            let mut g = Grid::new(40, 37);
            Rasterizer::new().fill_polygon(&mut g, &pts);
            let want = brute(40, 37, |x, y| pnpoly(&pts, x, y));
            prop_assert_eq!(g.cells, want);
        }

        /// Pixel-aligned vertices (the worst case for ties) also match.
        #[test]
        fn aligned_polygon_matches_pnpoly(
            pts in prop::collection::vec((0i32..60, 0i32..60), 3..9)
        ) {
            let pts: Vec<Pt> = pts.iter().map(|&(a, b)| [a as f64 * 0.5, b as f64 * 0.5]).collect();
            let mut g = Grid::new(31, 29);
            Rasterizer::new().fill_polygon(&mut g, &pts);
            prop_assert_eq!(g.cells, brute(31, 29, |x, y| pnpoly(&pts, x, y)));
        }

        /// Discs match the per-pixel distance test exactly.
        #[test]
        fn disc_matches_distance(c in pt(), r in 0.0f64..20.0) {
            let mut g = Grid::new(40, 37);
            Rasterizer::new().fill_disc(&mut g, c, r);
            let want = brute(40, 37, |x, y| (x - c[0]).powi(2) + (y - c[1]).powi(2) < r * r);
            prop_assert_eq!(g.cells, want);
        }

        /// Oriented boxes equal the union of the pixels whose centre is inside, checked in the box's
        /// own frame away from its boundary (1e-9 px) where rounding could differ.
        #[test]
        fn box_matches_local_frame_test(
            x in 0.0f64..30.0, y in 0.0f64..30.0, yaw in -4.0f64..4.0,
            l in 0.1f64..20.0, w in 0.1f64..10.0,
        ) {
            let map = Affine::world_grid(0.0, 0.0, 1.0);
            let mut g = Grid::new(30, 30);
            Rasterizer::new().fill_box_mapped(&mut g, &map, x, y, yaw, l, w);
            let (s, c) = yaw.sin_cos();
            for i in 0..30 {
                for j in 0..30 {
                    let (dx, dy) = (j as f64 + 0.5 - x, i as f64 + 0.5 - y);
                    let (a, b) = ((dx * c + dy * s).abs() - l / 2.0, (-dx * s + dy * c).abs() - w / 2.0);
                    if a.abs() < 1e-9 || b.abs() < 1e-9 { continue; }
                    prop_assert_eq!(g.cells[i * 30 + j], a < 0.0 && b < 0.0, "pixel {} {}", i, j);
                }
            }
        }

        /// A stroked polyline equals the union of its segment rectangles and joint discs.
        #[test]
        fn stroke_is_union_of_parts(pts in prop::collection::vec(pt(), 2..6), w in 0.2f64..6.0) {
            let mut g = Grid::new(40, 40);
            Rasterizer::new().stroke_polyline(&mut g, &pts, w);
            let want = brute(40, 40, |x, y| {
                pts.windows(2).any(|s| {
                    let (a, b) = (s[0], s[1]);
                    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                    let len = dx.hypot(dy);
                    if len == 0.0 { return false; }
                    let n = [-dy / len * w / 2.0, dx / len * w / 2.0];
                    let q = [[a[0]+n[0], a[1]+n[1]], [b[0]+n[0], b[1]+n[1]],
                             [b[0]-n[0], b[1]-n[1]], [a[0]-n[0], a[1]-n[1]]];
                    pnpoly(&q, x, y)
                }) || pts[1..pts.len() - 1].iter().any(|p| {
                    (x - p[0]).powi(2) + (y - p[1]).powi(2) < (w / 2.0) * (w / 2.0)
                })
            });
            prop_assert_eq!(g.cells, want);
        }

        /// The bit-packed sink sets exactly the spans the reference sink sets.
        #[test]
        fn bitplane_matches_grid(pts in prop::collection::vec(pt(), 3..8)) {
            let (rows, cols) = (20, 130);
            let pts: Vec<Pt> = pts.iter().map(|p| [p[0] * 3.0, p[1] * 0.5]).collect();
            let mut g = Grid::new(rows, cols);
            Rasterizer::new().fill_polygon(&mut g, &pts);
            let mut words = vec![0u64; rows * 3];
            Rasterizer::new().fill_polygon(&mut BitPlane::new(&mut words, rows, cols), &pts);
            for i in 0..rows {
                for j in 0..cols {
                    prop_assert_eq!((words[i * 3 + j / 64] >> (j % 64)) & 1 == 1, g.cells[i * cols + j]);
                }
                prop_assert_eq!(words[i * 3 + 2] >> 2, 0, "bits past the width stay clear");
            }
        }
    }

    #[test]
    fn non_finite_and_degenerate_shapes_draw_nothing() {
        let mut g = Grid::new(10, 10);
        let mut r = Rasterizer::new();
        r.fill_polygon(&mut g, &[[1.0, 1.0], [f64::NAN, 5.0], [5.0, 5.0]]);
        r.fill_polygon(&mut g, &[[1.0, 1.0], [5.0, 5.0]]);
        r.fill_disc(&mut g, [5.0, 5.0], f64::INFINITY);
        r.stroke_polyline(&mut g, &[[1.0, 1.0], [1.0, 1.0]], 2.0);
        assert!(g.cells.iter().all(|&c| !c));
    }

    #[test]
    fn half_open_unit_square_sets_one_pixel() {
        // The square [2,3]×[4,5] contains exactly the centre (2.5, 4.5).
        let mut g = Grid::new(10, 10);
        Rasterizer::new().fill_polygon(&mut g, &[[2.0, 4.0], [3.0, 4.0], [3.0, 5.0], [2.0, 5.0]]);
        let set: Vec<usize> = (0..100).filter(|&k| g.cells[k]).collect();
        assert_eq!(set, vec![4 * 10 + 2]);
    }

    #[test]
    fn ego_map_follows_spec_pixel_centres() {
        let (h, w, res) = (192, 192, 0.2);
        let yaw: f64 = 0.7;
        let (ex, ey) = (100.0, -50.0);
        let m = Affine::ego_bev(ex, ey, yaw, h, w, res);
        for (i, j) in [(0usize, 0usize), (191, 95), (50, 170)] {
            let fwd = (h as f64 - 0.5 - i as f64) * res;
            let left = (w as f64 / 2.0 - 0.5 - j as f64) * res;
            let wx = ex + fwd * yaw.cos() - left * yaw.sin();
            let wy = ey + fwd * yaw.sin() + left * yaw.cos();
            let [u, v] = m.apply([wx, wy]);
            assert!((u - (j as f64 + 0.5)).abs() < 1e-9 && (v - (i as f64 + 0.5)).abs() < 1e-9);
        }
    }
}
