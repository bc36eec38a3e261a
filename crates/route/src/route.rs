//! [`Route`]: the dense, annotated result of planning, and how it is built from A* legs.

use std::collections::BTreeSet;

use tarmac_map::{LaneId, RoadNetwork, Side};

use crate::astar::{Found, Leg, PlanOptions};
use crate::error::RouteError;
use crate::graph::{LanePosition, RoutePlanner, lerp_angle, wrap_angle};

/// Lanes whose centreline is at most this much (m) farther from a pose than the nearest one are
/// snapping candidates too (junction connections overlap; the search picks the one that fits).
pub const SNAP_SLACK: f64 = 0.5;

/// Largest spacing (m, along the path) of dense route waypoints; always below 1 m.
pub const WAYPOINT_SPACING: f64 = 0.9;

/// A heading change through a junction smaller than this (rad, 35°) is [`Command::Straight`];
/// larger ones are [`Command::Left`] (counter-clockwise) or [`Command::Right`]. Same threshold as
/// CARLA's `GlobalRoutePlanner._turn_decision`.
pub const STRAIGHT_THRESHOLD: f64 = 35.0 * std::f64::consts::PI / 180.0;

/// Sparse targets are at most this far apart (m, along the route) within one command segment,
/// like the 50 m `downsample_route` factor of CARLA Leaderboard agents.
pub const TARGET_SPACING: f64 = 50.0;

/// A high-level navigation command, CARLA's `RoadOption`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum Command {
    /// Turn left through a junction.
    Left,
    /// Turn right through a junction.
    Right,
    /// Go straight through a junction.
    Straight,
    /// Follow the current lane.
    LaneFollow,
    /// Change into the lane on the left.
    ChangeLaneLeft,
    /// Change into the lane on the right.
    ChangeLaneRight,
}

impl Command {
    /// CARLA's `RoadOption` name (`LEFT`, `LANEFOLLOW`, ...), used in JSON output.
    pub fn carla_name(self) -> &'static str {
        match self {
            Command::Left => "LEFT",
            Command::Right => "RIGHT",
            Command::Straight => "STRAIGHT",
            Command::LaneFollow => "LANEFOLLOW",
            Command::ChangeLaneLeft => "CHANGELANELEFT",
            Command::ChangeLaneRight => "CHANGELANERIGHT",
        }
    }
}

/// One dense route waypoint (world frame, OpenDRIVE coordinates).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RoutePoint {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading of the route here (rad, CCW from +x).
    pub yaw: f64,
    /// The lane the point is on (during a lane change: the source lane for the first half, the
    /// target lane after).
    pub lane: LaneId,
    /// Distance along the route from its first point (m).
    pub dist: f64,
    /// The command in force at this point.
    pub command: Command,
}

/// A maximal run of waypoints with the same command: `points[start..=end]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Segment {
    /// Index of the first waypoint.
    pub start: usize,
    /// Index of the last waypoint (inclusive).
    pub end: usize,
    /// The command.
    pub command: Command,
}

/// A sparse target `(x, y, yaw, command)` as the agent sees it (thesis §3.1).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Target {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// The command of the route from this target on.
    pub command: Command,
    /// Index of the dense waypoint the target sits on.
    pub index: usize,
    /// Distance along the route (m).
    pub dist: f64,
}

/// A planned route: dense waypoints along lane centrelines with lanes, distances and commands,
/// CARLA-style sparse targets, and the set of lanes the ego may drive in.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Route {
    /// Dense waypoints, consecutive ones at most [`WAYPOINT_SPACING`] apart.
    pub points: Vec<RoutePoint>,
    /// Runs of equal command covering `points`.
    pub segments: Vec<Segment>,
    /// Sparse targets: one at the first waypoint of every segment, then every
    /// [`TARGET_SPACING`] m within a segment, and one at the last waypoint.
    pub targets: Vec<Target>,
    /// Total length (m) = the last waypoint's `dist`.
    pub length_m: f64,
    /// "Route lanes" (sorted): every lane a waypoint lies on, plus the same-direction driving
    /// lanes reachable from the non-junction ones by legal lane changes (transitively). The BEV's
    /// route channel and the "outside route lanes" check use it.
    pub route_lanes: Vec<LaneId>,
}

/// Where a world point is relative to a route (see [`Route::locate`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RouteLocation {
    /// Index of the segment start waypoint of the closest piece `points[index]..points[index+1]`.
    pub index: usize,
    /// Distance along the route of the projection (m).
    pub dist: f64,
    /// Distance from the point to the route polyline (m).
    pub offset: f64,
}

impl Route {
    /// Whether `lane` is one of the route lanes.
    pub fn is_route_lane(&self, lane: LaneId) -> bool {
        self.route_lanes.binary_search(&lane).is_ok()
    }

    /// Projects `(x, y)` onto the route polyline, searching the waypoints `from..from + window`
    /// (pass the previous result's `index` and a window of a few tens of waypoints to track a
    /// moving vehicle without jumping to another pass of the same road; `usize::MAX` searches all).
    /// `None` for a route without points.
    pub fn locate(&self, x: f64, y: f64, from: usize, window: usize) -> Option<RouteLocation> {
        let n = self.points.len();
        if n == 0 {
            return None;
        }
        if n == 1 {
            let p = &self.points[0];
            return Some(RouteLocation {
                index: 0,
                dist: 0.0,
                offset: (p.x - x).hypot(p.y - y),
            });
        }
        let lo = from.min(n - 2);
        let hi = lo.saturating_add(window).min(n - 1);
        let mut best: Option<RouteLocation> = None;
        for i in lo..hi.max(lo + 1) {
            let (a, b) = (&self.points[i], &self.points[i + 1]);
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            let l2 = dx * dx + dy * dy;
            let u = if l2 > 0.0 {
                (((x - a.x) * dx + (y - a.y) * dy) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let off = (a.x + u * dx - x).hypot(a.y + u * dy - y);
            if best.is_none_or(|b| off < b.offset) {
                best = Some(RouteLocation {
                    index: i,
                    dist: a.dist + u * (b.dist - a.dist),
                    offset: off,
                });
            }
        }
        best
    }

    /// The first target strictly ahead of route distance `dist` (the last target once past it):
    /// what an agent at that progress is told to drive to.
    pub fn next_target(&self, dist: f64) -> Option<&Target> {
        self.targets
            .iter()
            .find(|t| t.dist > dist + 1e-9)
            .or(self.targets.last())
    }
}

impl RoutePlanner {
    /// Plans a route from one world pose to another (x, y, optional yaw; OpenDRIVE frame), with
    /// legal lane changes only.
    ///
    /// Each pose is snapped to the nearest driving lane whose travel direction agrees with its yaw
    /// (within 90°; any direction without a yaw); lanes within [`SNAP_SLACK`] of the nearest are
    /// candidates too, and the search picks the pair that gives the shortest route. The route
    /// starts and ends there, mid-lane.
    pub fn plan(
        &self,
        from: (f64, f64, Option<f64>),
        to: (f64, f64, Option<f64>),
    ) -> Result<Route, RouteError> {
        self.plan_through(&[from, to], &PlanOptions::STRICT)
    }

    /// Plans through a sequence of poses (at least two), routing between consecutive ones and
    /// concatenating: how a Leaderboard route file is expanded. Each leg starts where the
    /// previous one ended.
    pub fn plan_through(
        &self,
        poses: &[(f64, f64, Option<f64>)],
        opts: &PlanOptions,
    ) -> Result<Route, RouteError> {
        if poses.len() < 2 {
            return Err(RouteError::TooFewWaypoints(poses.len()));
        }
        let cands = poses
            .iter()
            .map(|&(x, y, yaw)| self.snap_candidates(x, y, yaw, SNAP_SLACK))
            .collect::<Result<Vec<_>, _>>()?;
        let (start, legs) = self.legs_through(&cands, opts).map_err(|(i, e)| match e {
            RouteError::NoRoute { .. } => RouteError::NoRoute {
                from: [poses[i].0, poses[i].1],
                to: [poses[i + 1].0, poses[i + 1].1],
            },
            e => e,
        })?;
        Ok(self.build_route(&start, &legs))
    }

    /// Legs through consecutive poses, each given as its snap candidates, and the chosen first
    /// position; on failure the index of the pair that could not be connected.
    ///
    /// A Viterbi pass over the candidates: each search starts from all candidates of one pose
    /// (with their best cost so far) and prices every candidate of the next, so a tie at a
    /// junction entry (the incoming lane's end and several connecting lanes' starts coincide) is
    /// settled by what comes after, not greedily.
    pub(crate) fn legs_through(
        &self,
        cands: &[Vec<LanePosition>],
        opts: &PlanOptions,
    ) -> Result<(LanePosition, Vec<Leg>), (usize, RouteError)> {
        // steps[i][j]: how candidate j of pose i+1 is best reached (from candidate `start` of pose i).
        let mut steps: Vec<Vec<Option<Found>>> = Vec::with_capacity(cands.len());
        let mut costs: Vec<Option<f64>> = cands[0].iter().map(|_| Some(0.0)).collect();
        for i in 0..cands.len() - 1 {
            let (starts, index): (Vec<(LanePosition, f64)>, Vec<usize>) = cands[i]
                .iter()
                .zip(&costs)
                .enumerate()
                .filter_map(|(k, (c, g))| g.map(|g| ((*c, g), k)))
                .unzip();
            let mut found = self.search(&starts, &cands[i + 1], opts);
            for f in found.iter_mut().flatten() {
                f.start = index[f.start];
            }
            costs = found.iter().map(|f| f.as_ref().map(|f| f.cost)).collect();
            if costs.iter().all(Option::is_none) {
                let (a, b) = (&cands[i][0], &cands[i + 1][0]);
                return Err((
                    i,
                    RouteError::NoRoute {
                        from: [a.x, a.y],
                        to: [b.x, b.y],
                    },
                ));
            }
            steps.push(found);
        }
        // Backtrack from the cheapest candidate of the last pose.
        let mut j = costs
            .iter()
            .enumerate()
            .filter_map(|(j, c)| c.map(|c| (j, c)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(j, _)| j);
        let mut parts = Vec::with_capacity(steps.len());
        for step in steps.iter_mut().rev() {
            let Some(f) = step[j].take() else {
                break;
            };
            j = f.start;
            parts.push(f.legs);
        }
        let legs = parts.into_iter().rev().flatten().collect();
        Ok((cands[0][j], legs))
    }

    /// Turns legs into the dense, annotated [`Route`].
    pub(crate) fn build_route(&self, start: &LanePosition, legs: &[Leg]) -> Route {
        let mut pts: Vec<RoutePoint> = Vec::new();
        let push = |pts: &mut Vec<RoutePoint>, x: f64, y: f64, yaw: f64, lane, cmd| {
            if let Some(last) = pts.last() {
                let d = (x - last.x).hypot(y - last.y);
                if d < 0.05 {
                    return;
                }
                let dist = last.dist + d;
                pts.push(RoutePoint {
                    x,
                    y,
                    yaw,
                    lane,
                    dist,
                    command: cmd,
                });
            } else {
                pts.push(RoutePoint {
                    x,
                    y,
                    yaw,
                    lane,
                    dist: 0.0,
                    command: cmd,
                });
            }
        };
        let p0 = self.at(start.lane, start.dist);
        push(
            &mut pts,
            p0.x,
            p0.y,
            p0.yaw,
            start.lane,
            Command::LaneFollow,
        );
        for leg in legs {
            match *leg {
                Leg::Follow { lane, from, to } => {
                    let n = ((to - from) / WAYPOINT_SPACING).ceil().max(1.0) as usize;
                    for i in 0..=n {
                        let p = self.at(lane, from + (to - from) * i as f64 / n as f64);
                        push(&mut pts, p.x, p.y, p.yaw, lane, Command::LaneFollow);
                    }
                }
                Leg::Change {
                    from_lane,
                    to_lane,
                    side,
                    a,
                    b,
                    to_dist,
                } => {
                    let cmd = match side {
                        Side::Left => Command::ChangeLaneLeft,
                        Side::Right => Command::ChangeLaneRight,
                    };
                    let along = b - a;
                    let end_src = self.at(from_lane, b);
                    let end_dst = self.at(to_lane, to_dist);
                    let width = (end_dst.x - end_src.x).hypot(end_dst.y - end_src.y);
                    // Smoothstep blend: the lateral slope peaks at 1.5·width/along; sample densely
                    // enough that the chord stays under the waypoint spacing.
                    let slope = 1.5 * width / along.max(1e-6);
                    let step = WAYPOINT_SPACING / (1.0 + slope * slope).sqrt();
                    let n = (along / step).ceil().max(1.0) as usize;
                    for i in 0..=n {
                        let u = i as f64 / n as f64;
                        let src = self.at(from_lane, a + along * u);
                        let dst_d = if i == n {
                            to_dist
                        } else {
                            self.dist_at_s(to_lane, src.s)
                        };
                        let dst = self.at(to_lane, dst_d);
                        let sig = u * u * (3.0 - 2.0 * u);
                        let dsig = 6.0 * u * (1.0 - u);
                        let x = src.x + sig * (dst.x - src.x);
                        let y = src.y + sig * (dst.y - src.y);
                        let heading = lerp_angle(src.yaw, dst.yaw, sig);
                        // Signed lateral gap (+ = left of the heading).
                        let lat = heading.cos() * (dst.y - src.y) - heading.sin() * (dst.x - src.x);
                        let yaw = wrap_angle(heading + (dsig * lat / along.max(1e-6)).atan());
                        let lane = if u < 0.5 { from_lane } else { to_lane };
                        push(&mut pts, x, y, yaw, lane, cmd);
                    }
                }
            }
        }
        assign_junction_commands(&self.net, &mut pts);
        let segments = segments_of(&pts);
        let targets = targets_of(&pts, &segments);
        let route_lanes = self.route_lanes(start.lane, legs);
        let length_m = pts.last().map_or(0.0, |p| p.dist);
        Route {
            points: pts,
            segments,
            targets,
            length_m,
            route_lanes,
        }
    }

    /// Route lanes: the lanes the legs drive on (also those too short to hold a waypoint) plus,
    /// from non-junction ones, every same-direction driving lane reachable by legal lane changes.
    fn route_lanes(&self, start: LaneId, legs: &[Leg]) -> Vec<LaneId> {
        let mut set = BTreeSet::from([start]);
        for leg in legs {
            match *leg {
                Leg::Follow { lane, .. } => {
                    set.insert(lane);
                }
                Leg::Change {
                    from_lane, to_lane, ..
                } => {
                    set.insert(from_lane);
                    set.insert(to_lane);
                }
            }
        }
        let mut stack: Vec<LaneId> = set
            .iter()
            .copied()
            .filter(|&l| self.net.lane(l).junction.is_none())
            .collect();
        while let Some(l) = stack.pop() {
            for e in self.changes[l.index()]
                .iter()
                .filter(|e| !e.spans.is_empty())
            {
                if set.insert(e.to) {
                    stack.push(e.to);
                }
            }
        }
        set.into_iter().collect()
    }
}

/// Gives every maximal run of junction waypoints a turn command from the heading change between
/// the waypoint before the run (or its first one) and its last waypoint.
fn assign_junction_commands(net: &RoadNetwork, pts: &mut [RoutePoint]) {
    let in_junction = |p: &RoutePoint| net.lane(p.lane).junction.is_some();
    let mut i = 0;
    while i < pts.len() {
        if !in_junction(&pts[i]) || pts[i].command != Command::LaneFollow {
            i += 1;
            continue;
        }
        let mut j = i;
        while j + 1 < pts.len() && in_junction(&pts[j + 1]) {
            j += 1;
        }
        let entry = if i > 0 { pts[i - 1].yaw } else { pts[i].yaw };
        let cmd = turn_command(wrap_angle(pts[j].yaw - entry));
        for p in &mut pts[i..=j] {
            p.command = cmd;
        }
        i = j + 1;
    }
}

/// The junction command for a heading change `dyaw` (rad, CCW positive).
pub fn turn_command(dyaw: f64) -> Command {
    if dyaw.abs() < STRAIGHT_THRESHOLD {
        Command::Straight
    } else if dyaw > 0.0 {
        Command::Left
    } else {
        Command::Right
    }
}

fn segments_of(pts: &[RoutePoint]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (i, p) in pts.iter().enumerate() {
        match out.last_mut() {
            Some(s) if s.command == p.command => s.end = i,
            _ => out.push(Segment {
                start: i,
                end: i,
                command: p.command,
            }),
        }
    }
    out
}

fn targets_of(pts: &[RoutePoint], segments: &[Segment]) -> Vec<Target> {
    let target = |i: usize| {
        let p = &pts[i];
        Target {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
            command: p.command,
            index: i,
            dist: p.dist,
        }
    };
    let mut out = Vec::new();
    for s in segments {
        out.push(target(s.start));
        let mut last = pts[s.start].dist;
        for (i, p) in pts.iter().enumerate().take(s.end + 1).skip(s.start + 1) {
            if p.dist - last >= TARGET_SPACING {
                out.push(target(i));
                last = p.dist;
            }
        }
    }
    if let Some(i) = pts.len().checked_sub(1)
        && out.last().is_none_or(|t| t.index != i)
    {
        out.push(target(i));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turn_thresholds() {
        assert_eq!(turn_command(0.3), Command::Straight);
        assert_eq!(turn_command(-0.6), Command::Straight);
        assert_eq!(turn_command(1.5), Command::Left);
        assert_eq!(turn_command(-1.5), Command::Right);
    }
}
