//! Static layers: shapes that never move, pre-rendered once into a world-frame raster and sampled
//! through the ego pose every frame.
//!
//! The world raster ([`StaticRaster`]) is an axis-aligned grid over the map (the BEV's own
//! resolution by default, 0.2 m/px; any resolution may be chosen). Each cell holds a *class*: the
//! set of static items (a lane, a junction area, a lane marking, a light's governed lane area, a
//! stop line, ...) whose shapes contain the cell centre, exactly as the rasteriser decides
//! ([`crate::raster`]). Items are plain `u32` ids chosen by the caller; overlapping items (lanes
//! crossing in a junction) simply make a class with several members. The number of distinct
//! classes in a town is small (thousands), so a cell is a `u16`.
//!
//! Per frame, a lookup table ([`StaticRaster::build_lut`]) maps each class to up to 8 output bits
//! (road, markings, route lanes, ...). What depends on the route or on light states lives only in
//! this table, so a new route or a light switching costs one pass over the classes, not a new
//! raster — and one raster can be shared by every environment of a process.
//!
//! **Sampling is nearest**: a BEV pixel takes the class of the world cell containing its centre
//! (whose centre is the nearest cell centre). A BEV pixel therefore differs from exact polygon
//! filling only when a shape boundary passes within `res_world·√2/2` of its centre — less than one
//! BEV pixel at equal resolutions; the tests check the differences are all at boundary pixels.
//! Coordinates step along each row in 32.32 fixed point (error ≤ 2⁻²⁴ cells over a row), which
//! keeps the loop free of float→int conversions. Sampling allocates nothing.

use std::collections::HashMap;

use crate::config::BevConfig;
use crate::error::{BevError, Result};
use crate::frame::BevFrame;
use crate::raster::{Affine, Pt, Rasterizer, SpanSink};

/// Largest accepted raster (cells), to turn a unit mistake into an error instead of an OOM.
pub const MAX_CELLS: usize = 150_000_000;

/// An axis-aligned world raster of static-item classes (see the module docs).
#[derive(Clone, Debug)]
pub struct StaticRaster {
    x0: f64,
    y0: f64,
    res: f64,
    cols: usize,
    rows: usize,
    cells: Vec<u16>,
    /// Class id → its sorted member items. Class 0 is the empty set.
    classes: Vec<Vec<u32>>,
}

impl StaticRaster {
    /// World x of the grid's west edge.
    pub fn x0(&self) -> f64 {
        self.x0
    }
    /// World y of the grid's south edge.
    pub fn y0(&self) -> f64 {
        self.y0
    }
    /// Metres per cell.
    pub fn res(&self) -> f64 {
        self.res
    }
    /// Grid size `(cols, rows)`.
    pub fn size(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }
    /// Bytes held by the cells.
    pub fn byte_len(&self) -> usize {
        self.cells.len() * 2
    }

    /// The class of the cell containing world point `(x, y)` (0 outside the grid).
    pub fn class_at(&self, x: f64, y: f64) -> u16 {
        let u = ((x - self.x0) / self.res).floor();
        let v = ((y - self.y0) / self.res).floor();
        if u >= 0.0 && v >= 0.0 && (u as usize) < self.cols && (v as usize) < self.rows {
            self.cells[v as usize * self.cols + u as usize]
        } else {
            0
        }
    }

    /// The member items of each class, indexed by class id.
    pub fn classes(&self) -> &[Vec<u32>] {
        &self.classes
    }

    /// Fills `lut` with, for each class, `class_bits(members)` of its member items (classes past
    /// the raster's count get 0). Allocation-free.
    pub fn build_lut(&self, lut: &mut Lut, mut class_bits: impl FnMut(&[u32]) -> u8) {
        lut.0.fill(0);
        for (entry, items) in lut.0.iter_mut().zip(&self.classes) {
            *entry = class_bits(items);
        }
    }

    /// Samples the raster into `frame` for an ego at `(x, y)` heading `yaw`, frame geometry from
    /// `config`. Output bit `b` of the class's `lut` entry goes to frame channel `slots[b]` (when
    /// `Some`), *overwriting* those channels; `complement = Some((b, slot))` also writes the
    /// negation of bit `b` to `slot` (offroad = NOT road, exactly). `lut` must come from
    /// [`StaticRaster::build_lut`] on this raster.
    pub fn sample_into(
        &self,
        lut: &Lut,
        pose: (f64, f64, f64),
        config: &BevConfig,
        slots: &[Option<usize>; 8],
        complement: Option<(usize, usize)>,
        frame: &mut BevFrame,
    ) {
        let lut = &*lut.0;
        assert!(frame.height() == config.height && frame.width() == config.width);
        let (ex, ey, yaw) = pose;
        let (s, c) = yaw.sin_cos();
        let res = config.meters_per_pixel;
        let (h, w) = (config.height, config.width);
        let wpr = frame.words_per_row();
        const ONE: f64 = (1u64 << 32) as f64;
        // Per column step in cells, 32.32 fixed point.
        let k = res / self.res;
        let du = (k * s * ONE).round() as i64;
        let dv = (-k * c * ONE).round() as i64;
        let mut used: [(usize, usize); 8] = [(0, 0); 8];
        let mut n_used = 0;
        for (b, slot) in slots.iter().enumerate() {
            if let Some(slot) = *slot {
                used[n_used] = (b, slot);
                n_used += 1;
            }
        }
        let used = &used[..n_used];
        let (cols, rows) = (self.cols as u64, self.rows as u64);
        for i in 0..h {
            let fwd = (h as f64 - 0.5 - i as f64) * res;
            let left = (w as f64 / 2.0 - 0.5) * res;
            let px = ex + fwd * c - left * s;
            let py = ey + fwd * s + left * c;
            let mut u = ((px - self.x0) / self.res * ONE).floor() as i64;
            let mut v = ((py - self.y0) / self.res * ONE).floor() as i64;
            // When both ends of the row fall inside the grid, every pixel between does (the
            // grid is convex and the steps are exact integers): skip the per-pixel bounds test.
            let inside = |u: i64, v: i64| ((u >> 32) as u64) < cols && ((v >> 32) as u64) < rows;
            let last = (w as i64 - 1).max(0);
            let all_inside = inside(u, v)
                && inside(
                    u.wrapping_add(du.wrapping_mul(last)),
                    v.wrapping_add(dv.wrapping_mul(last)),
                );
            for word in 0..wpr {
                let n = (w - word * 64).min(64);
                let mut bytes = [0u8; 64];
                if all_inside {
                    for byte in bytes.iter_mut().take(n) {
                        let (cu, cv) = ((u >> 32) as usize, (v >> 32) as usize);
                        *byte = lut[self.cells[cv * self.cols + cu] as usize];
                        u = u.wrapping_add(du);
                        v = v.wrapping_add(dv);
                    }
                } else {
                    for byte in bytes.iter_mut().take(n) {
                        if inside(u, v) {
                            let (cu, cv) = ((u >> 32) as usize, (v >> 32) as usize);
                            *byte = lut[self.cells[cv * self.cols + cu] as usize];
                        }
                        u = u.wrapping_add(du);
                        v = v.wrapping_add(dv);
                    }
                }
                let mut lanes = [0u64; 8];
                let mut comp = 0u64;
                for (g, chunk) in bytes.chunks_exact(8).enumerate() {
                    let x = u64::from_le_bytes(chunk.try_into().expect("8 bytes"));
                    for (slot_bits, &(b, _)) in lanes.iter_mut().zip(used) {
                        *slot_bits |= gather_bit(x, b) << (8 * g);
                    }
                    if let Some((b, _)) = complement {
                        comp |= gather_bit(x, b) << (8 * g);
                    }
                }
                let tail = if n == 64 { u64::MAX } else { (1u64 << n) - 1 };
                for (&bits, &(_, slot)) in lanes.iter().zip(used) {
                    frame.row_words_mut(slot, i)[word] = bits & tail;
                }
                if let Some((_, slot)) = complement {
                    frame.row_words_mut(slot, i)[word] = !comp & tail;
                }
            }
        }
    }
}

/// A class → output-bits table for [`StaticRaster::sample_into`]: one byte for every possible
/// class id (64 KiB), so the per-pixel lookup needs no bounds check.
#[derive(Clone, Debug)]
pub struct Lut(Box<[u8; 1 << 16]>);

impl Default for Lut {
    fn default() -> Lut {
        Lut(Box::new([0; 1 << 16]))
    }
}

impl Lut {
    /// The bits of class `class`.
    pub fn get(&self, class: u16) -> u8 {
        self.0[class as usize]
    }
}

/// Packs bit `b` of each of the 8 bytes of `x` into the low 8 bits (byte `k` → bit `k`).
#[inline]
fn gather_bit(x: u64, b: usize) -> u64 {
    (((x >> b) & 0x0101_0101_0101_0101).wrapping_mul(0x0102_0408_1020_4080)) >> 56
}

/// Builds a [`StaticRaster`] by filling item shapes one after another.
pub struct StaticRasterBuilder {
    raster: StaticRaster,
    intern: HashMap<Vec<u32>, u16>,
    transitions: HashMap<(u16, u32), u16>,
    rasterizer: Rasterizer,
    error: Option<String>,
}

impl StaticRasterBuilder {
    /// A raster covering the world rectangle `min .. max` (metres) at `res` metres per cell.
    pub fn new(min: Pt, max: Pt, res: f64) -> Result<StaticRasterBuilder> {
        let finite = [res, min[0], min[1], max[0], max[1]]
            .iter()
            .all(|v| v.is_finite());
        if !finite || res <= 0.0 || max[0] <= min[0] || max[1] <= min[1] {
            return Err(BevError::Config(format!(
                "static raster over {min:?}..{max:?} at {res} m/cell"
            )));
        }
        let cols = ((max[0] - min[0]) / res).ceil() as usize;
        let rows = ((max[1] - min[1]) / res).ceil() as usize;
        if cols.saturating_mul(rows) > MAX_CELLS {
            return Err(BevError::Config(format!(
                "static raster of {cols}×{rows} cells at {res} m/cell is too large (max {MAX_CELLS})"
            )));
        }
        let mut intern = HashMap::new();
        intern.insert(Vec::new(), 0);
        Ok(StaticRasterBuilder {
            raster: StaticRaster {
                x0: min[0],
                y0: min[1],
                res,
                cols,
                rows,
                cells: vec![0; cols * rows],
                classes: vec![Vec::new()],
            },
            intern,
            transitions: HashMap::new(),
            rasterizer: Rasterizer::new(),
            error: None,
        })
    }

    /// The world → grid map of the raster being built.
    pub fn affine(&self) -> Affine {
        Affine::world_grid(self.raster.x0, self.raster.y0, self.raster.res)
    }

    /// Adds `item` to every cell whose centre lies inside the polygon `pts` (world metres).
    pub fn fill_polygon(&mut self, item: u32, pts: &[Pt]) {
        let map = self.affine();
        let mut sink = ClassSink::new(self, item);
        let mut rz = std::mem::take(&mut sink.builder.rasterizer);
        rz.fill_polygon_mapped(&mut sink, &map, pts);
        self.rasterizer = rz;
    }

    /// Adds `item` to every cell whose centre lies within the stroke of `pts` of total `width`
    /// (metres; see [`Rasterizer::stroke_polyline`]).
    pub fn stroke_polyline(&mut self, item: u32, pts: &[Pt], width: f64) {
        let map = self.affine();
        let mut sink = ClassSink::new(self, item);
        let mut rz = std::mem::take(&mut sink.builder.rasterizer);
        rz.stroke_polyline_mapped(&mut sink, &map, pts, width);
        self.rasterizer = rz;
    }

    /// The items already drawn at world point `(x, y)` (empty outside the grid).
    pub fn items_at(&self, x: f64, y: f64) -> &[u32] {
        &self.raster.classes[self.raster.class_at(x, y) as usize]
    }

    /// The finished raster; fails when the shapes produced more than 65,535 distinct classes.
    pub fn build(self) -> Result<StaticRaster> {
        match self.error {
            Some(e) => Err(BevError::Config(e)),
            None => Ok(self.raster),
        }
    }

    /// The class `class ∪ {item}`, interned.
    fn add(&mut self, class: u16, item: u32) -> u16 {
        if let Some(&c) = self.transitions.get(&(class, item)) {
            return c;
        }
        let members = &self.raster.classes[class as usize];
        let next = match members.binary_search(&item) {
            Ok(_) => class,
            Err(pos) => {
                let mut set = members.clone();
                set.insert(pos, item);
                match self.intern.get(&set) {
                    Some(&c) => c,
                    None => {
                        let id = self.raster.classes.len();
                        if id > u16::MAX as usize {
                            self.error.get_or_insert_with(|| {
                                "more than 65535 distinct overlaps of static shapes".into()
                            });
                            return class;
                        }
                        self.raster.classes.push(set.clone());
                        self.intern.insert(set, id as u16);
                        id as u16
                    }
                }
            }
        };
        self.transitions.insert((class, item), next);
        next
    }
}

/// Span sink that adds one item to the class of each covered cell.
struct ClassSink<'a> {
    builder: &'a mut StaticRasterBuilder,
    item: u32,
    last: Option<(u16, u16)>,
}

impl<'a> ClassSink<'a> {
    fn new(builder: &'a mut StaticRasterBuilder, item: u32) -> ClassSink<'a> {
        ClassSink {
            builder,
            item,
            last: None,
        }
    }
}

impl SpanSink for ClassSink<'_> {
    fn rows(&self) -> usize {
        self.builder.raster.rows
    }
    fn cols(&self) -> usize {
        self.builder.raster.cols
    }
    fn fill_span(&mut self, row: usize, j0: usize, j1: usize) {
        let cols = self.builder.raster.cols;
        for k in row * cols + j0..row * cols + j1 {
            let old = self.builder.raster.cells[k];
            let new = match self.last {
                Some((o, n)) if o == old => n,
                _ => {
                    let n = self.builder.add(old, self.item);
                    self.last = Some((old, n));
                    n
                }
            };
            self.builder.raster.cells[k] = new;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare::not_within_one_pixel;
    use crate::raster::BitPlane;
    use proptest::prelude::*;

    #[test]
    fn gather_bit_packs_every_pattern() {
        for pattern in 0u32..256 {
            let mut x = 0u64;
            for k in 0..8 {
                if pattern >> k & 1 == 1 {
                    x |= 0b100 << (8 * k);
                }
                x |= 0b1 << (8 * k); // noise in another bit
            }
            assert_eq!(gather_bit(x, 2), pattern as u64);
            assert_eq!(gather_bit(x, 0), 0xff);
        }
    }

    fn shapes() -> Vec<(u32, Vec<Pt>)> {
        vec![
            // A concave L-shaped "road" and an overlapping quad, a thin diagonal strip.
            (
                0,
                vec![
                    [0.0, 0.0],
                    [60.0, 0.0],
                    [60.0, 8.0],
                    [8.0, 8.0],
                    [8.0, 50.0],
                    [0.0, 50.0],
                ],
            ),
            (1, vec![[4.0, 4.0], [30.0, 2.0], [34.0, 30.0], [10.0, 26.0]]),
            (
                2,
                vec![[12.0, 30.0], [40.0, 45.0], [40.6, 44.2], [12.6, 29.2]],
            ),
        ]
    }

    fn build(res: f64) -> StaticRaster {
        let mut b = StaticRasterBuilder::new([-20.0, -20.0], [80.0, 80.0], res).unwrap();
        for (item, pts) in shapes() {
            b.fill_polygon(item, &pts);
        }
        b.build().unwrap()
    }

    #[test]
    fn classes_record_overlaps() {
        let r = build(0.2);
        assert_eq!(r.class_at(-5.0, -5.0), 0);
        let c = r.class_at(6.0, 6.0);
        assert_eq!(r.classes()[c as usize], vec![0, 1]);
        let c = r.class_at(20.0, 5.0);
        assert_eq!(r.classes()[c as usize], vec![0, 1]);
        let c = r.class_at(20.0, 20.0);
        assert_eq!(r.classes()[c as usize], vec![1]);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Sampling through any ego pose differs from exact filling only at boundary pixels, for the
        /// world raster at the BEV resolution and at half of it.
        #[test]
        fn sampling_within_one_pixel_of_exact(
            x in -10.0f64..40.0, y in -10.0f64..40.0, yaw in -3.2f64..3.2, fine in any::<bool>()
        ) {
            let config = BevConfig::new(96, 96, 0.2, vec![crate::Channel::Road]).unwrap();
            let raster = build(if fine { 0.1 } else { 0.2 });
            let mut lut = Lut::default();
            for item in 0..3u32 {
                raster.build_lut(&mut lut, |members| u8::from(members.contains(&item)));
                let mut sampled = BevFrame::for_config(&config);
                let mut slots = [None; 8];
                slots[0] = Some(0);
                raster.sample_into(&lut, (x, y, yaw), &config, &slots, None, &mut sampled);

                // The exact view with a one-pixel margin all round.
                let mut exact = BevFrame::new(1, 98, 98);
                let map = Affine::ego_bev(x, y, yaw, 97, 98, 0.2);
                let pts = &shapes()[item as usize].1;
                let mut plane = BitPlane::new(exact.channel_words_mut(0), 98, 98);
                Rasterizer::new().fill_polygon_mapped(&mut plane, &map, pts);
                let bad = not_within_one_pixel(&exact, 0, &sampled, 0);
                prop_assert!(bad.is_empty(), "item {}: {:?}", item, bad);
            }
        }
    }

    #[test]
    fn complement_is_exact_and_tail_bits_clear() {
        let config = BevConfig::new(
            40,
            70,
            0.5,
            vec![crate::Channel::Road, crate::Channel::Offroad],
        )
        .unwrap();
        let raster = build(0.25);
        let mut lut = Lut::default();
        raster.build_lut(&mut lut, |members| u8::from(!members.is_empty()));
        let mut f = BevFrame::for_config(&config);
        let mut slots = [None; 8];
        slots[0] = Some(0);
        raster.sample_into(&lut, (5.0, 3.0, 0.3), &config, &slots, Some((0, 1)), &mut f);
        assert!(f.count(0) > 100 && f.count(1) > 100);
        for i in 0..40 {
            for j in 0..70 {
                assert_ne!(f.get(0, i, j), f.get(1, i, j));
            }
            assert_eq!(f.row_words(1, i)[1] >> 6, 0);
        }
    }

    #[test]
    fn rejects_bad_extent() {
        assert!(StaticRasterBuilder::new([0.0, 0.0], [0.0, 10.0], 0.1).is_err());
        assert!(StaticRasterBuilder::new([0.0, 0.0], [10.0, 10.0], 0.0).is_err());
        assert!(StaticRasterBuilder::new([0.0, 0.0], [1e6, 1e6], 0.01).is_err());
    }
}
