//! The radar occupancy sensor of thesis §5.2.3 (SPEC §2).
//!
//! `n` radars (8 by default) sit on the perimeter of the ego's box at equal angular steps
//! (45°), radar `k` looking outwards at `k·360°/n` counter-clockwise from the heading (0 = front,
//! 2 = left, 4 = rear, 6 = right with eight radars). Each is mounted where the ray from the box
//! centre in its direction leaves the box. A radar sees a planar sector: its field of view
//! (5°) around its direction, out to its range (10 m). The reading is the distance from the mount
//! point to the nearest point of any obstacle inside that sector, or 0 when the sector is empty,
//! as in the thesis; an obstacle touching the mount reads [`MIN_READING`] so that 0 keeps meaning
//! "nothing". [`proximity`] gives the encoding `1 − d/range` (0 for nothing, → 1 when touching).
//!
//! The sector distance is exact (not ray-sampled): for a convex obstacle the nearest point of
//! `obstacle ∩ sector` lies on an obstacle edge's closest point, an obstacle vertex, or where a
//! sector boundary ray crosses the obstacle's outline, and every such candidate is checked.

use serde::{Deserialize, Serialize};

use crate::collision::{Obb, Shape};

/// Reading for an obstacle that touches the radar (m), so that 0 still means "no hit".
pub const MIN_READING: f64 = 0.01;

/// Layout of the radar ring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadarConfig {
    /// Number of radars, at equal angular steps starting at the front (8).
    pub count: usize,
    /// Full horizontal field of view of each radar, rad (5°).
    pub fov: f64,
    /// Range, m (10).
    pub range: f64,
}

impl Default for RadarConfig {
    fn default() -> Self {
        RadarConfig {
            count: 8,
            fov: 5f64.to_radians(),
            range: 10.0,
        }
    }
}

/// The proximity encoding of one reading: `1 − d/range` for a hit, 0 for none.
pub fn proximity(reading: f64, range: f64) -> f64 {
    if reading > 0.0 {
        (1.0 - reading / range).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// One radar's pose: mount point and unit viewing direction in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarPose {
    /// Mount point, world (x, y).
    pub origin: [f64; 2],
    /// Unit viewing direction, world.
    pub direction: [f64; 2],
}

impl RadarConfig {
    /// The world pose of radar `k` on the box `ego`.
    pub fn pose(&self, ego: &Obb, k: usize) -> RadarPose {
        let theta = std::f64::consts::TAU * k as f64 / self.count.max(1) as f64;
        let (s, c) = theta.sin_cos();
        // Where the ray from the centre leaves the box, in the box frame.
        let tx = if c.abs() > 1e-12 {
            ego.half_length / c.abs()
        } else {
            f64::INFINITY
        };
        let ty = if s.abs() > 1e-12 {
            ego.half_width / s.abs()
        } else {
            f64::INFINITY
        };
        let t = tx.min(ty);
        let (f, l) = ego.axes();
        let (u, v) = (t * c, t * s);
        RadarPose {
            origin: [ego.x + u * f[0] + v * l[0], ego.y + u * f[1] + v * l[1]],
            direction: [c * f[0] + s * l[0], c * f[1] + s * l[1]],
        }
    }

    /// Fills `out[k]` (for `k < min(count, out.len())`) with radar `k`'s reading on the box
    /// `ego` among `obstacles` (the ego itself must not be among them). Allocates nothing.
    pub fn read<'a>(
        &self,
        ego: &Obb,
        obstacles: impl Iterator<Item = &'a Shape> + Clone,
        out: &mut [f64],
    ) {
        for (k, slot) in out.iter_mut().enumerate().take(self.count) {
            let pose = self.pose(ego, k);
            let mut best = f64::INFINITY;
            for shape in obstacles.clone() {
                best = best.min(sector_distance(&pose, 0.5 * self.fov, self.range, shape));
            }
            *slot = if best <= self.range {
                best.max(MIN_READING)
            } else {
                0.0
            };
        }
    }
}

/// Distance from the radar to the nearest point of `shape` inside its sector (half-angle
/// `half_fov`), or `∞` if none lies within `range`.
pub fn sector_distance(pose: &RadarPose, half_fov: f64, range: f64, shape: &Shape) -> f64 {
    let [dx, dy] = pose.direction;
    // Radar frame: a = along the beam, b = to its left.
    let local = |x: f64, y: f64| {
        let (px, py) = (x - pose.origin[0], y - pose.origin[1]);
        [px * dx + py * dy, -px * dy + py * dx]
    };
    let (sin_h, cos_h) = half_fov.sin_cos();
    let in_sector = |p: [f64; 2]| p[0] > 0.0 && p[1].abs() <= p[0] * sin_h / cos_h;
    let rays = [[cos_h, sin_h], [cos_h, -sin_h]];
    let d = match shape {
        Shape::Box(obb) => {
            let c = local(obb.x, obb.y);
            if c[0].hypot(c[1]) - obb.bounding_radius() > range {
                return f64::INFINITY;
            }
            let corners = obb.corners().map(|p| local(p[0], p[1]));
            polygon_sector_distance(&corners, in_sector, &rays)
        }
        Shape::Disc(disc) => {
            let c = local(disc.x, disc.y);
            disc_sector_distance(c, disc.radius, in_sector, &rays)
        }
    };
    if d <= range { d } else { f64::INFINITY }
}

fn polygon_sector_distance(
    corners: &[[f64; 2]; 4],
    in_sector: impl Fn([f64; 2]) -> bool,
    rays: &[[f64; 2]; 2],
) -> f64 {
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    // Apex inside the (counter-clockwise) polygon: touching.
    if (0..4).all(|i| cross(corners[i], corners[(i + 1) % 4], [0.0, 0.0]) >= 0.0) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for i in 0..4 {
        let (p, q) = (corners[i], corners[(i + 1) % 4]);
        if in_sector(p) {
            best = best.min(p[0].hypot(p[1]));
        }
        // Closest point of the edge to the apex.
        let e = [q[0] - p[0], q[1] - p[1]];
        let len2 = e[0] * e[0] + e[1] * e[1];
        if len2 > 0.0 {
            let t = (-(p[0] * e[0] + p[1] * e[1]) / len2).clamp(0.0, 1.0);
            let c = [p[0] + t * e[0], p[1] + t * e[1]];
            if in_sector(c) {
                best = best.min(c[0].hypot(c[1]));
            }
        }
        // Sector boundary rays crossing the edge: solve s·r = p + t·e, s ≥ 0, t ∈ [0, 1].
        for r in rays {
            let denom = r[0] * e[1] - r[1] * e[0];
            if denom.abs() < 1e-12 {
                continue;
            }
            let s = (p[0] * e[1] - p[1] * e[0]) / denom;
            let t = (p[0] * r[1] - p[1] * r[0]) / denom;
            if s >= 0.0 && (0.0..=1.0).contains(&t) {
                best = best.min(s);
            }
        }
    }
    best
}

fn disc_sector_distance(
    c: [f64; 2],
    radius: f64,
    in_sector: impl Fn([f64; 2]) -> bool,
    rays: &[[f64; 2]; 2],
) -> f64 {
    let dist = c[0].hypot(c[1]);
    if dist <= radius {
        return 0.0;
    }
    if in_sector(c) {
        return dist - radius;
    }
    let mut best = f64::INFINITY;
    for r in rays {
        let along = c[0] * r[0] + c[1] * r[1];
        let perp2 = dist * dist - along * along;
        let disc = radius * radius - perp2;
        if disc >= 0.0 {
            let s = along - disc.sqrt();
            if s >= 0.0 {
                best = best.min(s);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision::Disc;

    fn ego() -> Obb {
        Obb::new(0.0, 0.0, 0.0, 4.9, 2.1)
    }

    fn readings(obstacles: &[Shape]) -> [f64; 8] {
        let mut out = [0.0; 8];
        RadarConfig::default().read(&ego(), obstacles.iter(), &mut out);
        out
    }

    #[test]
    fn mounts_sit_on_the_box_outline() {
        let cfg = RadarConfig::default();
        let front = cfg.pose(&ego(), 0);
        assert!((front.origin[0] - 2.45).abs() < 1e-12 && front.origin[1].abs() < 1e-12);
        let left = cfg.pose(&ego(), 2);
        assert!(left.origin[0].abs() < 1e-12 && (left.origin[1] - 1.05).abs() < 1e-12);
        // The diagonal ray leaves through the side (the box is longer than wide).
        let fl = cfg.pose(&ego(), 1);
        assert!((fl.origin[0] - 1.05).abs() < 1e-12 && (fl.origin[1] - 1.05).abs() < 1e-12);
    }

    #[test]
    fn car_ahead_reads_its_rear_bumper_distance() {
        let car = Shape::Box(Obb::new(2.45 + 4.0 + 2.45, 0.0, 0.0, 4.9, 2.1));
        let r = readings(&[car]);
        assert!((r[0] - 4.0).abs() < 1e-9, "{r:?}");
        assert!(r[1..].iter().all(|&d| d == 0.0), "{r:?}");
        assert!((proximity(r[0], 10.0) - 0.6).abs() < 1e-9);
        assert_eq!(proximity(0.0, 10.0), 0.0);
    }

    #[test]
    fn the_narrow_beam_misses_offset_objects_and_clips_range() {
        // 1.5 m to the side of the front beam at 5 m: the 2.5° half-angle covers only 0.22 m.
        let ped = Shape::Disc(Disc {
            x: 2.45 + 5.0,
            y: 1.5,
            radius: 0.3,
        });
        assert_eq!(readings(&[ped])[0], 0.0);
        // Beyond range.
        let far = Shape::Disc(Disc {
            x: 2.45 + 10.5,
            y: 0.0,
            radius: 0.3,
        });
        assert_eq!(readings(&[far])[0], 0.0);
    }

    #[test]
    fn edge_of_beam_hit_uses_the_boundary_ray() {
        // A disc whose centre is outside the beam but that reaches into it.
        let a = 5.0;
        let half = 2.5f64.to_radians();
        let r = 0.3;
        let ped = Disc {
            x: 2.45 + a,
            y: a * half.tan() + 0.2,
            radius: r,
        };
        let d = readings(&[Shape::Disc(ped)])[0];
        assert!(d > 0.0);
        // The hit point lies on the boundary ray at distance d and on the circle.
        let hit = [2.45 + d * half.cos(), d * half.sin()];
        assert!(((hit[0] - ped.x).hypot(hit[1] - ped.y) - r).abs() < 1e-9);
    }

    #[test]
    fn nearest_of_several_obstacles_and_rear_and_side_radars() {
        let behind = Shape::Box(Obb::new(-2.45 - 3.0 - 2.45, 0.0, 0.0, 4.9, 2.1));
        let left_ped = Shape::Disc(Disc {
            x: 0.0,
            y: 1.05 + 2.0 + 0.3,
            radius: 0.3,
        });
        let left_far = Shape::Disc(Disc {
            x: 0.0,
            y: 1.05 + 6.0 + 0.3,
            radius: 0.3,
        });
        let r = readings(&[behind, left_far, left_ped]);
        assert!((r[4] - 3.0).abs() < 1e-9, "{r:?}");
        assert!((r[2] - 2.0).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn a_rotated_box_corner_in_the_beam_is_found() {
        // A box rotated 45° whose corner points at the front radar, 3 m away.
        let half_diag = 1.0f64.hypot(1.0);
        let b = Obb::new(
            2.45 + 3.0 + half_diag,
            0.0,
            std::f64::consts::FRAC_PI_4,
            2.0,
            2.0,
        );
        let d = readings(&[Shape::Box(b)])[0];
        assert!((d - 3.0).abs() < 1e-9, "{d}");
    }

    #[test]
    fn touching_reads_the_minimum_not_zero() {
        let car = Shape::Box(Obb::new(2.45 + 2.0, 0.0, 0.0, 4.9, 2.1));
        assert_eq!(readings(&[car])[0], MIN_READING);
    }

    /// Slab-method distance along a unit ray from `o` to the box, if it hits.
    fn ray_box(o: [f64; 2], d: [f64; 2], b: &Obb) -> Option<f64> {
        let (ou, ov) = b.to_local(o[0], o[1]);
        let (f, l) = b.axes();
        let (du, dv) = (d[0] * f[0] + d[1] * f[1], d[0] * l[0] + d[1] * l[1]);
        let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
        for (p, dir, h) in [(ou, du, b.half_length), (ov, dv, b.half_width)] {
            if dir.abs() < 1e-15 {
                if p.abs() > h {
                    return None;
                }
            } else {
                let (t1, t2) = ((-h - p) / dir, (h - p) / dir);
                lo = lo.max(t1.min(t2));
                hi = hi.min(t1.max(t2));
            }
        }
        (lo <= hi).then_some(lo)
    }

    proptest::proptest! {
        /// The exact sector distance agrees with the minimum over 2001 rays fanned across the
        /// field of view (to the fan's angular resolution) and is never farther than it.
        #[test]
        fn sector_distance_matches_a_fan_of_rays(
            x in -12.0..12.0f64, y in -12.0..12.0f64, yaw in -3.2..3.2f64, k in 0usize..8,
        ) {
            let cfg = RadarConfig::default();
            let b = Obb::new(x, y, yaw, 4.9, 2.1);
            proptest::prop_assume!(!b.overlaps(&ego()));
            let pose = cfg.pose(&ego(), k);
            let exact = sector_distance(&pose, 0.5 * cfg.fov, cfg.range, &Shape::Box(b));
            let base = pose.direction[1].atan2(pose.direction[0]);
            let mut fan = f64::INFINITY;
            for i in 0..=2000 {
                let a = base + cfg.fov * (i as f64 / 2000.0 - 0.5);
                if let Some(t) = ray_box(pose.origin, [a.cos(), a.sin()], &b) {
                    fan = fan.min(t);
                }
            }
            let fan = if fan <= cfg.range { fan } else { f64::INFINITY };
            if fan.is_finite() {
                proptest::prop_assert!(exact <= fan + 1e-9);
                proptest::prop_assert!(fan - exact < 0.01, "exact {} fan {}", exact, fan);
            } else {
                // No ray hits: at most a corner grazing the sector near the end of its range.
                proptest::prop_assert!(exact.is_infinite() || exact > cfg.range - 0.05, "exact {}", exact);
            }
        }
    }
}
