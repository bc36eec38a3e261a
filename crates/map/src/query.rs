//! World point → lane queries, through `rstar` R-trees built on first use.
//!
//! Two kinds of tree entries, each covering up to [`CHUNK`] consecutive sample intervals of one
//! lane (fewer, fatter entries make the trees several times faster to build and to search than
//! one entry per interval):
//! * *cells*: the lane area between those border samples (for every lane of a type other than
//!   `none`), for exact point-in-lane tests;
//! * *centre chunks*: the lane's centreline over the same stretch, for nearest-lane search.
//!
//! A point inside a lane is always given that lane (a nearest-centre search alone would pick a
//! narrow neighbour near the border); outside all lanes, the nearest centreline wins.

use rstar::{AABB, Envelope, PointDistance, RTree, RTreeObject};
use tarmac_geom::segment_distance_2;

use crate::geometry::ref_point;
use crate::model::LaneType;
use crate::network::{LaneId, RoadNetwork, same_level};

/// Sample intervals per tree entry.
const CHUNK: usize = 4;

fn envelope_of(points: &[[f64; 2]]) -> AABB<[f64; 2]> {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    AABB::from_corners(lo, hi)
}

/// The area of a lane between border samples `j0 ..= j0 + n` (in increasing s): a closed ring,
/// left border forward then right border backward.
#[derive(Debug, Clone)]
struct Cell {
    lane: u32,
    j0: u32,
    len: u8,
    ring: [[f64; 2]; 2 * (CHUNK + 1)],
    env: AABB<[f64; 2]>,
}

impl Cell {
    fn ring(&self) -> &[[f64; 2]] {
        &self.ring[..usize::from(self.len)]
    }
}

impl RTreeObject for Cell {
    type Envelope = AABB<[f64; 2]>;
    fn envelope(&self) -> Self::Envelope {
        self.env
    }
}

impl PointDistance for Cell {
    fn distance_2(&self, p: &[f64; 2]) -> f64 {
        if self.contains_point(p) {
            0.0
        } else {
            self.env.distance_2(p)
        }
    }

    fn contains_point(&self, p: &[f64; 2]) -> bool {
        self.env.contains_point(p) && in_ring(self.ring(), *p)
    }
}

/// A stretch of a lane centreline: points `j0 ..= j0 + n` of the travel-order centreline.
#[derive(Debug, Clone)]
struct CentreChunk {
    lane: u32,
    j0: u32,
    len: u8,
    pts: [[f64; 2]; CHUNK + 1],
    env: AABB<[f64; 2]>,
}

impl CentreChunk {
    /// Squared distance to the nearest segment, and that segment's index in the centreline.
    fn nearest(&self, p: [f64; 2]) -> (f64, u32) {
        let mut best = (f64::INFINITY, self.j0);
        for k in 0..usize::from(self.len) - 1 {
            let d = segment_distance_2(self.pts[k], self.pts[k + 1], p);
            if d < best.0 {
                best = (d, self.j0 + k as u32);
            }
        }
        best
    }
}

impl RTreeObject for CentreChunk {
    type Envelope = AABB<[f64; 2]>;
    fn envelope(&self) -> Self::Envelope {
        self.env
    }
}

impl PointDistance for CentreChunk {
    fn distance_2(&self, p: &[f64; 2]) -> f64 {
        self.nearest(*p).0
    }
}

/// The spatial index of a network (built lazily by the first query).
#[derive(Debug, Clone)]
pub(crate) struct SpatialIndex {
    cells: RTree<Cell>,
    driving: RTree<CentreChunk>,
    parking: RTree<CentreChunk>,
    all: RTree<CentreChunk>,
}

impl SpatialIndex {
    pub(crate) fn build(net: &RoadNetwork) -> SpatialIndex {
        let mut cells = Vec::new();
        let mut driving = Vec::new();
        let mut parking = Vec::new();
        let mut all = Vec::new();
        for id in net.lane_ids() {
            let info = net.lane(id);
            if info.kind == LaneType::None {
                continue;
            }
            let (left, right) = net.lane_border_polylines(id);
            let mut j0 = 0;
            while j0 + 1 < left.len() {
                let j1 = (j0 + CHUNK).min(left.len() - 1);
                let mut ring = [[0.0; 2]; 2 * (CHUNK + 1)];
                let mut len = 0;
                for p in left[j0..=j1].iter().chain(right[j0..=j1].iter().rev()) {
                    ring[len] = *p;
                    len += 1;
                }
                let env = envelope_of(&ring[..len]);
                cells.push(Cell {
                    lane: id.0,
                    j0: j0 as u32,
                    len: len as u8,
                    ring,
                    env,
                });
                j0 = j1;
            }
            let c = net.centerline(id);
            let mut j0 = 0;
            while j0 + 1 < c.len() {
                let j1 = (j0 + CHUNK).min(c.len() - 1);
                let mut pts = [[0.0; 2]; CHUNK + 1];
                for (k, q) in c[j0..=j1].iter().enumerate() {
                    pts[k] = [q.x, q.y];
                }
                let len = j1 - j0 + 1;
                let env = envelope_of(&pts[..len]);
                let chunk = CentreChunk {
                    lane: id.0,
                    j0: j0 as u32,
                    len: len as u8,
                    pts,
                    env,
                };
                match info.kind {
                    LaneType::Driving => driving.push(chunk.clone()),
                    LaneType::Parking => parking.push(chunk.clone()),
                    _ => {}
                }
                all.push(chunk);
                j0 = j1;
            }
        }
        SpatialIndex {
            cells: RTree::bulk_load(cells),
            driving: RTree::bulk_load(driving),
            parking: RTree::bulk_load(parking),
            all: RTree::bulk_load(all),
        }
    }
}

/// A world point expressed relative to a lane.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LanePoint {
    /// The lane.
    pub lane: LaneId,
    /// Road s of the projection (within the lane's section).
    pub s: f64,
    /// Road t (lateral offset from the reference line, + left).
    pub t: f64,
    /// Signed lateral offset from the lane centre, positive to the left of the travel direction.
    pub offset: f64,
    /// Distance from the point to the lane's sampled centreline (m).
    pub distance: f64,
    /// Whether the point lies inside the lane's area.
    pub inside: bool,
    /// The lane's width at the projection (m).
    pub width: f64,
    /// The travel-direction heading of the centreline segment nearest the point (rad).
    pub heading: f64,
}

/// What is on the ground at a world point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Surface {
    /// A `driving` lane (the one given; where lanes overlap, e.g. in junctions, any of them).
    Driving(LaneId),
    /// A `sidewalk` lane.
    Sidewalk(LaneId),
    /// Another lane type (shoulder, parking, median, border, bidirectional, ...).
    Other(LaneId),
    /// No lane (lanes of type `none` count as no surface).
    Offroad,
}

/// Points this close (m) to a cell's edge count as inside it, so a point on the shared edge of two
/// cells is never lost to rounding.
const EDGE_EPS: f64 = 1e-9;

/// Point in a closed ring (crossing number; right for concave rings, as on the inside of tight
/// bends), with points on the boundary counted as inside.
fn in_ring(ring: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = ring.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
        || (0..n).any(|i| segment_distance_2(ring[i], ring[(i + 1) % n], p) <= EDGE_EPS * EDGE_EPS)
}

impl RoadNetwork {
    fn index(&self) -> &SpatialIndex {
        self.index.get_or_init(|| SpatialIndex::build(self))
    }

    /// Builds the spatial index now instead of at the first query (e.g. before timing queries).
    pub fn prepare_queries(&self) {
        self.index();
    }

    /// Lanes (of any type but `none`) whose area contains the point, without duplicates.
    pub fn lanes_at(&self, x: f64, y: f64) -> Vec<LaneId> {
        let mut out: Vec<LaneId> = self
            .index()
            .cells
            .locate_all_at_point(&[x, y])
            .map(|c| LaneId(c.lane))
            .collect();
        out.sort();
        out.dedup();
        out
    }

    /// Like [`RoadNetwork::lanes_at`], keeping only the lanes at the level of height `z`: a
    /// bridge and the road under it share the plan, not the level.
    pub fn lanes_at_level(&self, x: f64, y: f64, z: f64) -> Vec<LaneId> {
        let mut out = self.lanes_at(x, y);
        out.retain(|&id| same_level(self.height_on(id, x, y), z));
        out
    }

    /// The height (m) of lane `id` at its centreline sample nearest to `(x, y)`.
    pub fn height_on(&self, id: LaneId, x: f64, y: f64) -> f64 {
        let mut best = (f64::INFINITY, 0.0);
        for c in self.centerline(id) {
            let d = (c.x - x).powi(2) + (c.y - y).powi(2);
            if d < best.0 {
                best = (d, c.z);
            }
        }
        best.1
    }

    /// What is on the ground at `(x, y)`: driving beats sidewalk beats other lane types.
    pub fn surface_at(&self, x: f64, y: f64) -> Surface {
        let mut best = Surface::Offroad;
        let rank = |s: &Surface| match s {
            Surface::Driving(_) => 3,
            Surface::Sidewalk(_) => 2,
            Surface::Other(_) => 1,
            Surface::Offroad => 0,
        };
        for c in self.index().cells.locate_all_at_point(&[x, y]) {
            let id = LaneId(c.lane);
            let cand = match self.lane(id).kind {
                LaneType::Driving => return Surface::Driving(id),
                LaneType::Sidewalk => Surface::Sidewalk(id),
                _ => Surface::Other(id),
            };
            if rank(&cand) > rank(&best) {
                best = cand;
            }
        }
        best
    }

    /// The driving lane at or nearest to `(x, y)`: a driving lane containing the point if there is
    /// one (the one whose centreline is nearest, where lanes overlap, e.g. in junctions), else the
    /// driving lane with the nearest centreline. `None` only for a network without driving lanes.
    pub fn nearest_driving_lane(&self, x: f64, y: f64) -> Option<LanePoint> {
        self.nearest_in(x, y, true)
    }

    /// Like [`RoadNetwork::nearest_driving_lane`] over lanes of every type except `none`.
    pub fn nearest_lane(&self, x: f64, y: f64) -> Option<LanePoint> {
        self.nearest_in(x, y, false)
    }

    /// The parking lane whose centreline is nearest to `(x, y)`; `None` for a network without
    /// parking lanes.
    pub fn nearest_parking_lane(&self, x: f64, y: f64) -> Option<LanePoint> {
        let p = [x, y];
        let chunk = self.index().parking.nearest_neighbor(&p)?;
        let (d2, seg) = chunk.nearest(p);
        Some(self.project(LaneId(chunk.lane), seg as usize, p, d2.sqrt()))
    }

    fn nearest_in(&self, x: f64, y: f64, driving_only: bool) -> Option<LanePoint> {
        let p = [x, y];
        let idx = self.index();
        // (squared distance, lane, centreline segment)
        let mut best: Option<(f64, u32, u32)> = None;
        for c in idx.cells.locate_all_at_point(&p) {
            let id = LaneId(c.lane);
            let info = self.lane(id);
            if driving_only && info.kind != LaneType::Driving {
                continue;
            }
            // Border samples j0..=j1 (increasing s) are centreline points j0..=j1 (forward
            // lanes) or n-1-j1..=n-1-j0 (backward lanes).
            let centre = self.centerline(id);
            let n = centre.len();
            let j1 = c.j0 as usize + usize::from(c.len) / 2 - 1;
            let (k0, k1) = if info.forward {
                (c.j0 as usize, j1)
            } else {
                (n - 1 - j1, n - 1 - c.j0 as usize)
            };
            for k in k0..k1 {
                let d = segment_distance_2(
                    [centre[k].x, centre[k].y],
                    [centre[k + 1].x, centre[k + 1].y],
                    p,
                );
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, c.lane, k as u32));
                }
            }
        }
        let (d2, lane, seg) = match best {
            Some(b) => b,
            None => {
                let tree = if driving_only { &idx.driving } else { &idx.all };
                let chunk = tree.nearest_neighbor(&p)?;
                let (d2, seg) = chunk.nearest(p);
                (d2, chunk.lane, seg)
            }
        };
        Some(self.project(LaneId(lane), seg as usize, p, d2.sqrt()))
    }

    /// Projects `p` onto lane `id` near centreline segment `seg`: s from the segment, refined by
    /// two Newton steps on the reference line; then t and the offset from the lane centre.
    fn project(&self, id: LaneId, seg: usize, p: [f64; 2], distance: f64) -> LanePoint {
        let info = self.lane(id);
        let c = self.centerline(id);
        let (a, b) = (c[seg], c[seg + 1]);
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let len2 = dx * dx + dy * dy;
        let u = if len2 > 0.0 {
            (((p[0] - a.x) * dx + (p[1] - a.y) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let road = &self.odr.roads[info.lane_ref.road];
        let mut s = a.s + u * (b.s - a.s);
        let mut t = 0.0;
        for _ in 0..3 {
            let rp = ref_point(road, s);
            let (sn, cs) = rp.hdg.sin_cos();
            let (ex, ey) = (p[0] - rp.x, p[1] - rp.y);
            t = -ex * sn + ey * cs;
            let along = ex * cs + ey * sn;
            let scale = (1.0 - rp.curvature * t).max(0.1);
            let next = (s + along / scale).clamp(info.s_start, info.s_end);
            let done = (next - s).abs() < 1e-7;
            s = next;
            if done {
                break;
            }
        }
        let (ti, to) = self.lane_borders(info.lane_ref, s).unwrap_or((t, t));
        let centre = 0.5 * (ti + to);
        let offset = if info.forward { t - centre } else { centre - t };
        let inside = (t - ti) * (t - to) <= 0.0;
        LanePoint {
            lane: id,
            s,
            t,
            offset,
            distance,
            inside,
            width: (to - ti).abs(),
            heading: dy.atan2(dx),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::in_ring;

    #[test]
    fn ring_containment() {
        let q = [[0.0, 1.0], [2.0, 1.0], [2.0, 0.0], [0.0, 0.0]];
        assert!(in_ring(&q, [1.0, 0.5]));
        assert!(!in_ring(&q, [2.5, 0.5]));
        assert!(!in_ring(&q, [1.0, -0.1]));
        // On the boundary counts as inside.
        assert!(in_ring(&q, [2.0, 0.5]) && in_ring(&q, [0.0, 0.0]));
        // A concave ring (the inside of a sharp bend).
        let c = [[0.0, 0.0], [4.0, 0.0], [1.0, 1.0], [0.0, 4.0]];
        assert!(in_ring(&c, [0.5, 0.5]));
        assert!(!in_ring(&c, [2.0, 2.0]));
    }
}
