//! The routing lane graph: driving lanes as nodes, successor links and legal lane changes as
//! edges, a spatial index of the driving-lane centrelines for snapping poses, and interpolation
//! along centrelines.

use std::sync::Arc;

use rstar::RTree;
use rstar::primitives::{GeomWithData, Line};
use tarmac_map::{CenterPoint, LaneId, LaneType, RoadNetwork, Side};

use crate::error::RouteError;

/// Farthest a pose may be from a driving-lane centreline and still be snapped onto it (m).
///
/// The Leaderboard 1.0 files have two Town04 waypoints 9.3 m off the nearest centre line; every
/// other waypoint is within 1.6 m.
pub const MAX_SNAP_DISTANCE: f64 = 10.0;

/// A pose's yaw must agree with the snapped lane's travel direction within this angle (rad, 90°).
pub const MAX_YAW_DIFF: f64 = std::f64::consts::FRAC_PI_2;

/// Nominal distance (m, along the lane) over which a lane change is interpolated.
pub const LANE_CHANGE_LENGTH: f64 = 15.0;

/// Shortest lane change (m) used where the lane section, the legal stretch of the marking or the
/// goal leave less room than [`LANE_CHANGE_LENGTH`].
pub const MIN_LANE_CHANGE_LENGTH: f64 = 5.0;

/// Extra cost (m) of a lane change on top of the distance driven during it.
///
/// It discourages needless weaving, and it exceeds every lane width in CARLA's towns, so the
/// straight-line distance to the goal stays a consistent A* heuristic across the lateral jump.
pub const LANE_CHANGE_PENALTY: f64 = 10.0;

/// A place on a driving lane: the result of snapping a world pose.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LanePosition {
    /// The lane.
    pub lane: LaneId,
    /// Distance along the lane's centreline from its start in travel direction (m).
    pub dist: f64,
    /// Road s of the point.
    pub s: f64,
    /// The point on the centreline (x, y) and its travel heading.
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Travel heading of the lane there (rad).
    pub yaw: f64,
    /// Distance from the snapped pose to the centreline (m).
    pub offset: f64,
}

/// An interval `[a, b]` of distance along a lane where changing into a neighbour is legal.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Span {
    pub(crate) a: f64,
    pub(crate) b: f64,
}

/// A lane change of a lane into its same-direction driving neighbour on one side.
#[derive(Clone, Debug)]
pub(crate) struct ChangeEdge {
    pub(crate) side: Side,
    pub(crate) to: LaneId,
    /// Legal stretches along the source lane, increasing and disjoint (empty where the marking
    /// forbids crossing everywhere).
    pub(crate) spans: Vec<Span>,
}

type Segment = GeomWithData<Line<[f64; 2]>, (u32, u32)>;

/// The road network prepared for routing. Build once per town (tens of milliseconds), then plan
/// as many routes as needed; `Send + Sync`, share it with `Arc`.
#[derive(Debug)]
pub struct RoutePlanner {
    pub(crate) net: Arc<RoadNetwork>,
    /// Per lane: possible lane changes with their legal stretches (none legal on junction lanes;
    /// no edges for non-driving lanes).
    pub(crate) changes: Vec<Vec<ChangeEdge>>,
    /// Per lane: driving successors.
    pub(crate) succ: Vec<Vec<LaneId>>,
    segments: RTree<Segment>,
}

impl RoutePlanner {
    /// Prepares `net` for routing: lane-change edges from the road marks and an R-tree over the
    /// driving lanes' centreline segments.
    ///
    /// The map crate's own nearest-lane query ignores travel direction; snapping a pose needs the
    /// nearest lane *whose direction agrees with the yaw*, so this index walks candidates in order of
    /// distance.
    pub fn new(net: Arc<RoadNetwork>) -> RoutePlanner {
        let n = net.num_lanes();
        let driving: Vec<bool> = (0..n)
            .map(|i| net.lane(LaneId(i as u32)).kind == LaneType::Driving)
            .collect();
        let mut changes = vec![Vec::new(); n];
        let mut succ = vec![Vec::new(); n];
        let mut segs = Vec::new();
        for id in net.driving_lanes() {
            let i = id.index();
            succ[i] = net
                .successors(id)
                .iter()
                .copied()
                .filter(|s| driving[s.index()])
                .collect();
            let c = net.centerline(id);
            for (j, w) in c.windows(2).enumerate() {
                segs.push(Segment::new(
                    Line::new([w[0].x, w[0].y], [w[1].x, w[1].y]),
                    (id.0, j as u32),
                ));
            }
            let in_junction = net.lane(id).junction.is_some();
            for side in [Side::Left, Side::Right] {
                let Some(nb) = net.neighbor(id, side) else {
                    continue;
                };
                if !nb.same_direction || !driving[nb.lane.index()] {
                    continue;
                }
                // Inside junctions a change is never legal (CARLA's planner does not change lanes
                // there either); the edge exists for relaxed route-file planning only.
                let spans = if in_junction {
                    Vec::new()
                } else {
                    legal_spans(&net, id, nb)
                };
                changes[i].push(ChangeEdge {
                    side,
                    to: nb.lane,
                    spans,
                });
            }
        }
        RoutePlanner {
            segments: RTree::bulk_load(segs),
            net,
            changes,
            succ,
        }
    }

    /// The road network.
    pub fn net(&self) -> &Arc<RoadNetwork> {
        &self.net
    }

    /// Snaps a world point to the nearest driving lane; with `yaw`, only lanes whose travel
    /// heading there is within [`MAX_YAW_DIFF`] of it count. Fails with
    /// [`RouteError::OffMap`] beyond [`MAX_SNAP_DISTANCE`].
    pub fn snap(&self, x: f64, y: f64, yaw: Option<f64>) -> Result<LanePosition, RouteError> {
        let max2 = MAX_SNAP_DISTANCE * MAX_SNAP_DISTANCE;
        for (seg, d2) in self.segments.nearest_neighbor_iter_with_distance_2(&[x, y]) {
            if d2 > max2 {
                break;
            }
            if let Some(p) = self.project_on(seg.data, x, y, yaw) {
                return Ok(p);
            }
        }
        Err(RouteError::OffMap {
            x,
            y,
            with_yaw: yaw.is_some(),
            max: MAX_SNAP_DISTANCE,
        })
    }

    /// Every driving lane a point may be snapped to: per lane its closest point, for lanes no more
    /// than `slack` m farther than the closest one (and, with `yaw`, heading within
    /// [`MAX_YAW_DIFF`] of it), closest first. Overlapping lanes (junction connections, lane
    /// sections meeting) all come back, so the search can pick the one that continues the route.
    pub fn snap_candidates(
        &self,
        x: f64,
        y: f64,
        yaw: Option<f64>,
        slack: f64,
    ) -> Result<Vec<LanePosition>, RouteError> {
        let best = self.snap(x, y, yaw)?;
        let limit = best.offset + slack;
        let mut out = vec![best];
        for (seg, d2) in self.segments.nearest_neighbor_iter_with_distance_2(&[x, y]) {
            if d2.sqrt() > limit {
                break;
            }
            if out.iter().any(|c| c.lane.0 == seg.data.0) {
                continue;
            }
            if let Some(p) = self.project_on(seg.data, x, y, yaw) {
                out.push(p);
            }
        }
        Ok(out)
    }

    /// Projects onto centreline segment `(lane, j)`; `None` when `yaw` disagrees with it.
    fn project_on(
        &self,
        (lane, j): (u32, u32),
        x: f64,
        y: f64,
        yaw: Option<f64>,
    ) -> Option<LanePosition> {
        let lane = LaneId(lane);
        let c = self.net.centerline(lane);
        let (p0, p1) = (&c[j as usize], &c[j as usize + 1]);
        let (dx, dy) = (p1.x - p0.x, p1.y - p0.y);
        let l2 = dx * dx + dy * dy;
        let u = if l2 > 0.0 {
            (((x - p0.x) * dx + (y - p0.y) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let heading = lerp_angle(p0.yaw, p1.yaw, u);
        if yaw.is_some_and(|yaw| wrap_angle(yaw - heading).abs() > MAX_YAW_DIFF) {
            return None;
        }
        let px = p0.x + u * dx;
        let py = p0.y + u * dy;
        Some(LanePosition {
            lane,
            dist: p0.dist + u * (p1.dist - p0.dist),
            s: p0.s + u * (p1.s - p0.s),
            x: px,
            y: py,
            yaw: heading,
            offset: (px - x).hypot(py - y),
        })
    }

    /// Length of a lane's centreline (m).
    pub(crate) fn len(&self, lane: LaneId) -> f64 {
        self.net.lane(lane).length
    }

    /// The centreline point at distance `d` along `lane` (clamped), linearly interpolated.
    pub(crate) fn at(&self, lane: LaneId, d: f64) -> CenterPoint {
        interpolate(self.net.centerline(lane), d)
    }

    /// Distance along `lane` of its centreline point at road coordinate `s` (clamped).
    pub(crate) fn dist_at_s(&self, lane: LaneId, s: f64) -> f64 {
        let c = self.net.centerline(lane);
        let first = c[0].s;
        let last = c[c.len() - 1].s;
        let increasing = last >= first;
        // Position of s in the (monotone) sequence of sample s values.
        let k = c.partition_point(|p| if increasing { p.s < s } else { p.s > s });
        if k == 0 {
            return 0.0;
        }
        if k >= c.len() {
            return c[c.len() - 1].dist;
        }
        let (p0, p1) = (&c[k - 1], &c[k]);
        let ds = p1.s - p0.s;
        let u = if ds.abs() > 1e-12 {
            ((s - p0.s) / ds).clamp(0.0, 1.0)
        } else {
            0.0
        };
        p0.dist + u * (p1.dist - p0.dist)
    }
}

/// The stretches along `lane` (as distance from its start) where changing into `nb` is legal.
fn legal_spans(net: &RoadNetwork, lane: LaneId, nb: &tarmac_map::Neighbor) -> Vec<Span> {
    let info = net.lane(lane);
    let c = net.centerline(lane);
    let mut spans: Vec<Span> = Vec::new();
    // Walk the centreline samples; a sample is legal when the mark at its road s allows crossing.
    let mut open: Option<f64> = None;
    for p in c {
        if nb.change_allowed_at(p.s.clamp(info.s_start, info.s_end)) {
            if open.is_none() {
                open = Some(p.dist);
            }
        } else if let Some(a) = open.take() {
            spans.push(Span { a, b: p.dist });
        }
    }
    if let Some(a) = open {
        spans.push(Span { a, b: info.length });
    }
    spans.retain(|s| s.b - s.a >= MIN_LANE_CHANGE_LENGTH);
    spans
}

/// Linear interpolation of a centreline at distance `d` (clamped to the lane).
pub(crate) fn interpolate(c: &[CenterPoint], d: f64) -> CenterPoint {
    let k = c.partition_point(|p| p.dist < d);
    if k == 0 {
        return c[0];
    }
    if k >= c.len() {
        return c[c.len() - 1];
    }
    let (p0, p1) = (&c[k - 1], &c[k]);
    let span = p1.dist - p0.dist;
    let u = if span > 1e-12 {
        (d - p0.dist) / span
    } else {
        0.0
    };
    CenterPoint {
        x: p0.x + u * (p1.x - p0.x),
        y: p0.y + u * (p1.y - p0.y),
        yaw: lerp_angle(p0.yaw, p1.yaw, u),
        s: p0.s + u * (p1.s - p0.s),
        width: p0.width + u * (p1.width - p0.width),
        dist: d,
        z: p0.z + u * (p1.z - p0.z),
    }
}

pub use tarmac_geom::wrap_angle;

/// Interpolates from angle `a` to `b` along the shorter arc.
pub(crate) fn lerp_angle(a: f64, b: f64, u: f64) -> f64 {
    wrap_angle(a + u * wrap_angle(b - a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
        assert!((lerp_angle(3.0, -3.0, 0.5).abs() - std::f64::consts::PI).abs() < 1e-9);
    }
}
