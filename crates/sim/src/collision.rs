//! Collision geometry: oriented boxes (vehicles, static obstacles) and discs (pedestrians), their
//! overlap tests, and a contact tracker that turns per-step overlaps into "contact began" events.
//!
//! Box–box overlap uses the separating-axis theorem with the four edge normals of two
//! rectangles; touching (zero-area) contact counts as overlap.

use serde::{Deserialize, Serialize};
use tarmac_geom::segment_distance_2;

/// What kind of thing an actor or obstacle is, for collision events and scoring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectKind {
    /// A vehicle (NPC or ego).
    Vehicle,
    /// A pedestrian.
    Pedestrian,
    /// A static obstacle (parked car, map object): Leaderboard 1.0's "layout".
    Static,
}

/// An oriented rectangle in the world plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obb {
    /// Centre, world x (m).
    pub x: f64,
    /// Centre, world y (m).
    pub y: f64,
    /// Heading of the long axis, rad, counter-clockwise from +x.
    pub yaw: f64,
    /// Half of the length along the heading, m.
    pub half_length: f64,
    /// Half of the width across the heading, m.
    pub half_width: f64,
}

/// A disc (pedestrians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Disc {
    /// Centre, world x (m).
    pub x: f64,
    /// Centre, world y (m).
    pub y: f64,
    /// Radius, m.
    pub radius: f64,
}

/// Either collision shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// An oriented box.
    Box(Obb),
    /// A disc.
    Disc(Disc),
}

impl Obb {
    /// A box of full `length × width` centred at `(x, y)` with heading `yaw`.
    pub fn new(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> Obb {
        Obb {
            x,
            y,
            yaw,
            half_length: 0.5 * length,
            half_width: 0.5 * width,
        }
    }

    /// Unit vectors of the box's forward and left axes.
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.yaw.sin_cos();
        ([c, s], [-s, c])
    }

    /// The four corners, counter-clockwise starting front-left.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (f, l) = self.axes();
        let (a, b) = (self.half_length, self.half_width);
        let p = |sf: f64, sl: f64| {
            [
                self.x + sf * a * f[0] + sl * b * l[0],
                self.y + sf * a * f[1] + sl * b * l[1],
            ]
        };
        [p(1.0, 1.0), p(-1.0, 1.0), p(-1.0, -1.0), p(1.0, -1.0)]
    }

    /// Radius of the circle that contains the box (for cheap rejection).
    pub fn bounding_radius(&self) -> f64 {
        self.half_length.hypot(self.half_width)
    }

    /// `(x, y)` in this box's frame: (forward, left) from its centre.
    pub fn to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let (f, l) = self.axes();
        let (dx, dy) = (x - self.x, y - self.y);
        (dx * f[0] + dy * f[1], dx * l[0] + dy * l[1])
    }

    /// Half the extent of the box projected on the unit axis `axis`.
    fn projected_radius(&self, axis: [f64; 2]) -> f64 {
        let (f, l) = self.axes();
        self.half_length * (f[0] * axis[0] + f[1] * axis[1]).abs()
            + self.half_width * (l[0] * axis[0] + l[1] * axis[1]).abs()
    }

    /// Whether two boxes overlap or touch (separating-axis test).
    pub fn overlaps(&self, other: &Obb) -> bool {
        let (dx, dy) = (other.x - self.x, other.y - self.y);
        let reach = self.bounding_radius() + other.bounding_radius();
        if dx * dx + dy * dy > reach * reach {
            return false;
        }
        let (f1, l1) = self.axes();
        let (f2, l2) = other.axes();
        [f1, l1, f2, l2].into_iter().all(|axis| {
            let distance = (dx * axis[0] + dy * axis[1]).abs();
            distance <= self.projected_radius(axis) + other.projected_radius(axis)
        })
    }

    /// Whether the box overlaps or touches a disc.
    pub fn overlaps_disc(&self, disc: &Disc) -> bool {
        let (u, v) = self.to_local(disc.x, disc.y);
        let du = u.abs() - self.half_length;
        let dv = v.abs() - self.half_width;
        let (du, dv) = (du.max(0.0), dv.max(0.0));
        du * du + dv * dv <= disc.radius * disc.radius
    }

    /// Whether a disc of `radius` moved in a straight line from `a` to `b` touches the box on the
    /// way: the distance between the segment and the box is at most `radius`.
    pub fn swept_disc_touches(&self, a: [f64; 2], b: [f64; 2], radius: f64) -> bool {
        let (hl, hw) = (self.half_length, self.half_width);
        let p = self.to_local(a[0], a[1]);
        let q = self.to_local(b[0], b[1]);
        // The segment meets the box (Liang–Barsky clipping against the four sides).
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        let mut meets = true;
        for (step, lo, hi, start) in [(dx, -hl, hl, p.0), (dy, -hw, hw, p.1)] {
            if step.abs() < 1e-12 {
                if start < lo || start > hi {
                    meets = false;
                }
                continue;
            }
            let (mut ta, mut tb) = ((lo - start) / step, (hi - start) / step);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
        if meets && t0 <= t1 {
            return true;
        }
        // Apart, the nearest pair has a vertex of one shape: an end of the segment against the
        // box, or a corner of the box against the segment.
        let to_box = |(u, v): (f64, f64)| {
            let (du, dv) = ((u.abs() - hl).max(0.0), (v.abs() - hw).max(0.0));
            du * du + dv * dv
        };
        let to_segment = |(u, v): (f64, f64)| segment_distance_2([p.0, p.1], [q.0, q.1], [u, v]);
        let corners = [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)];
        let nearest = corners
            .into_iter()
            .map(to_segment)
            .chain([to_box(p), to_box(q)])
            .fold(f64::INFINITY, f64::min);
        nearest <= radius * radius
    }
}

impl Disc {
    /// Whether two discs overlap or touch.
    pub fn overlaps(&self, other: &Disc) -> bool {
        let r = self.radius + other.radius;
        (self.x - other.x).powi(2) + (self.y - other.y).powi(2) <= r * r
    }
}

impl Shape {
    /// Whether two shapes overlap or touch.
    pub fn overlaps(&self, other: &Shape) -> bool {
        match (self, other) {
            (Shape::Box(a), Shape::Box(b)) => a.overlaps(b),
            (Shape::Box(a), Shape::Disc(d)) | (Shape::Disc(d), Shape::Box(a)) => a.overlaps_disc(d),
            (Shape::Disc(a), Shape::Disc(b)) => a.overlaps(b),
        }
    }
}

/// Convenience: the shape of a disc obstacle.
impl From<Disc> for Shape {
    fn from(d: Disc) -> Shape {
        Shape::Disc(d)
    }
}

/// Convenience: the shape of a box obstacle.
impl From<Obb> for Shape {
    fn from(b: Obb) -> Shape {
        Shape::Box(b)
    }
}

/// Turns per-step overlaps into contact-began events: a pair reported in consecutive steps is one
/// contact, reported once, when it begins.
///
/// Pairs are `(a, b)` with `a < b` (normalised on insertion). Storage is two sorted vectors reused
/// across steps, so the tracker allocates only when more pairs touch than ever before and its
/// output order is deterministic.
#[derive(Debug, Clone, Default)]
pub struct ContactTracker {
    previous: Vec<(u32, u32)>,
    current: Vec<(u32, u32)>,
}

impl ContactTracker {
    /// An empty tracker.
    pub fn new() -> ContactTracker {
        ContactTracker::default()
    }

    /// Records that `a` and `b` overlap in the step being evaluated.
    pub fn touch(&mut self, a: u32, b: u32) {
        self.current.push((a.min(b), a.max(b)));
    }

    /// Ends the step: calls `began` for every pair that touches now but did not in the previous
    /// step (in ascending pair order), then makes this step the previous one.
    pub fn finish_step(&mut self, mut began: impl FnMut(u32, u32)) {
        self.current.sort_unstable();
        self.current.dedup();
        for &pair in &self.current {
            if self.previous.binary_search(&pair).is_err() {
                began(pair.0, pair.1);
            }
        }
        std::mem::swap(&mut self.previous, &mut self.current);
        self.current.clear();
    }

    /// Whether `a` and `b` were touching at the end of the last finished step.
    pub fn touching(&self, a: u32, b: u32) -> bool {
        self.previous.binary_search(&(a.min(b), a.max(b))).is_ok()
    }

    /// Forgets every contact (e.g. after a respawn).
    pub fn clear(&mut self) {
        self.previous.clear();
        self.current.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_4;

    #[test]
    fn a_swept_disc_touches_a_box_it_passes_through_or_grazes() {
        // A 4 × 2 box turned by 30°, probed in its own frame through `world`.
        let b = Obb::new(3.0, -1.0, std::f64::consts::FRAC_PI_6, 4.0, 2.0);
        let (f, l) = b.axes();
        let world = |u: f64, v: f64| [b.x + u * f[0] + v * l[0], b.y + u * f[1] + v * l[1]];
        // Straight through the middle, and ends inside.
        assert!(b.swept_disc_touches(world(-5.0, 0.0), world(5.0, 0.0), 0.0));
        assert!(b.swept_disc_touches(world(0.5, 0.2), world(0.6, 0.3), 0.0));
        // Passing the long side 0.5 m off: touches with radius 0.6, not with 0.4.
        assert!(b.swept_disc_touches(world(-5.0, 1.5), world(5.0, 1.5), 0.6));
        assert!(!b.swept_disc_touches(world(-5.0, 1.5), world(5.0, 1.5), 0.4));
        // Diagonally past a corner: the corner is nearest, √2·0.5 ≈ 0.707 m away.
        let (a, c) = (world(2.0, 2.0), world(3.0, 1.0));
        assert!(b.swept_disc_touches(a, c, 0.72));
        assert!(!b.swept_disc_touches(a, c, 0.69));
        // Stopping short of the box, and a point (no length).
        assert!(!b.swept_disc_touches(world(-9.0, 0.0), world(-2.5, 0.0), 0.4));
        assert!(b.swept_disc_touches(world(-2.3, 0.0), world(-2.3, 0.0), 0.4));
        // Agrees with discs sampled along the way.
        for k in 0..200 {
            let ang = k as f64 * 0.37;
            let (p, q) = (
                [ang.cos() * 6.0, ang.sin() * 4.0],
                [-(ang * 1.3).sin() * 5.0, 1.0],
            );
            let sampled = (0..=2000).any(|i| {
                let t = i as f64 / 2000.0;
                let disc = Disc {
                    x: p[0] + t * (q[0] - p[0]),
                    y: p[1] + t * (q[1] - p[1]),
                    radius: 0.3,
                };
                b.overlaps_disc(&disc)
            });
            let swept = b.swept_disc_touches(p, q, 0.3);
            // Sampling can only miss a graze, never invent one.
            assert!(swept || !sampled, "{p:?} → {q:?}");
            if swept && !sampled {
                assert!(b.swept_disc_touches(p, q, 0.32), "{p:?} → {q:?}");
            }
        }
    }

    #[test]
    fn boxes_side_by_side_touch_or_not() {
        let a = Obb::new(0.0, 0.0, 0.0, 4.0, 2.0);
        assert!(a.overlaps(&Obb::new(0.0, 1.99, 0.0, 4.0, 2.0)));
        assert!(a.overlaps(&Obb::new(0.0, 2.0, 0.0, 4.0, 2.0)));
        assert!(!a.overlaps(&Obb::new(0.0, 2.01, 0.0, 4.0, 2.0)));
    }

    #[test]
    fn rotated_corner_case_needs_the_other_boxes_axes() {
        // A diamond whose tip points at the box's corner region: the bounding circles overlap,
        // and the first box's axes alone would not separate them.
        let a = Obb::new(0.0, 0.0, 0.0, 2.0, 2.0);
        let d = 2.0f64.sqrt();
        let b = Obb::new(2.0, 2.0, FRAC_PI_4, 2.0, 2.0);
        // Projections on `a`'s own axes overlap (b reaches down to x = y = 2 − √2 < 1) ...
        assert!(2.0 - d < 1.0);
        // ... but b's diagonal axis separates them.
        assert!(!a.overlaps(&b));
        let c = Obb::new(1.0 + d - 0.3, 0.0, FRAC_PI_4, 2.0, 2.0);
        assert!(a.overlaps(&c));
    }

    #[test]
    fn disc_against_box_corner() {
        let a = Obb::new(0.0, 0.0, 0.0, 4.0, 2.0);
        let r = 0.3;
        let on_diagonal = |t: f64| Disc {
            x: 2.0 + t,
            y: 1.0 + t,
            radius: r,
        };
        let t = r / 2.0f64.sqrt();
        assert!(a.overlaps_disc(&on_diagonal(t - 1e-6)));
        assert!(!a.overlaps_disc(&on_diagonal(t + 1e-6)));
        assert!(Shape::Disc(on_diagonal(0.0)).overlaps(&Shape::Box(a)));
    }

    #[test]
    fn contacts_are_reported_once_when_they_begin() {
        let mut t = ContactTracker::new();
        let mut events = Vec::new();
        t.touch(3, 1);
        t.finish_step(|a, b| events.push((a, b)));
        t.touch(1, 3);
        t.touch(2, 5);
        t.finish_step(|a, b| events.push((a, b)));
        t.finish_step(|a, b| events.push((a, b)));
        t.touch(1, 3);
        t.finish_step(|a, b| events.push((a, b)));
        assert_eq!(events, vec![(1, 3), (2, 5), (1, 3)]);
        assert!(t.touching(3, 1) && !t.touching(2, 5));
    }

    /// Reference test: two rectangles overlap iff a corner of one lies in the other or two edges
    /// cross (brute force over points and segments).
    fn brute_force(a: &Obb, b: &Obb) -> bool {
        let inside = |o: &Obb, p: [f64; 2]| {
            let (u, v) = o.to_local(p[0], p[1]);
            u.abs() <= o.half_length + 1e-9 && v.abs() <= o.half_width + 1e-9
        };
        let (ca, cb) = (a.corners(), b.corners());
        if ca.iter().any(|&p| inside(b, p)) || cb.iter().any(|&p| inside(a, p)) {
            return true;
        }
        let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
            (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
        };
        (0..4).any(|i| {
            (0..4).any(|j| {
                let (p1, p2) = (ca[i], ca[(i + 1) % 4]);
                let (q1, q2) = (cb[j], cb[(j + 1) % 4]);
                cross(p1, p2, q1) * cross(p1, p2, q2) < 0.0
                    && cross(q1, q2, p1) * cross(q1, q2, p2) < 0.0
            })
        })
    }

    proptest! {
        #[test]
        fn sat_agrees_with_brute_force(
            x in -6.0..6.0f64, y in -6.0..6.0f64, yaw in -3.2..3.2f64,
            yaw0 in -3.2..3.2f64, l in 0.5..5.0f64, w in 0.5..3.0f64,
        ) {
            let a = Obb::new(0.0, 0.0, yaw0, 4.9, 2.1);
            let b = Obb::new(x, y, yaw, l, w);
            // Skip near-touching configurations where the two tests' tolerances differ.
            let shrunk = Obb { half_length: b.half_length - 1e-6, half_width: b.half_width - 1e-6, ..b };
            let grown = Obb { half_length: b.half_length + 1e-6, half_width: b.half_width + 1e-6, ..b };
            prop_assume!(a.overlaps(&shrunk) == a.overlaps(&grown));
            prop_assert_eq!(a.overlaps(&b), brute_force(&a, &b));
        }
    }
}
