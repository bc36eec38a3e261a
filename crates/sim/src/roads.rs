//! The simulator's precomputed view of a road network: driving lanes with their centrelines,
//! successors, speed caps and junction conflicts, the traffic lights, and sidewalks.
//!
//! Built once per map (share it between worlds with `Arc`); everything the step needs is a plain
//! indexed array so the hot loop never hashes or allocates.
//!
//! **Traffic lights.** Where the map has signals (every bundled town but Town03 and Town05), its
//! traffic lights govern the lanes their `<signalReference>`s name, with the stop line at each
//! governed lane's start; a light no reference names governs the lanes of its own `validity` on
//! the junction road it stands on (Town10HD's 955 and 956). The signals of one junction form one
//! controller, one group per OpenDRIVE controller (signals switched together), the signals
//! without a controller grouped by the road they stand on. Where the map has none, one
//! controller is inferred per junction with three or more incoming roads, one group per incoming
//! road, the stop line being the start of each junction lane entered from that road (SPEC §2);
//! those lights are named `"<junction id>/<incoming road id>"`. Junction lanes that leave the
//! same incoming lane as a lit one share its light. Stop signs (OpenDRIVE 206) come from the map
//! the same way.
//!
//! **Junction conflicts.** Two lanes of the same junction conflict when their centrelines come
//! closer than [`CONFLICT_DISTANCE`] anywhere (crossing, merging or diverging paths). Vehicles
//! reserve their junction lanes before entering (see [`crate::world`]), which keeps NPCs from
//! colliding inside junctions.

use std::sync::Arc;

use tarmac_geom::wrap_angle;
pub use tarmac_map::same_level;
use tarmac_map::{LaneId, LaneType, RoadNetwork, SignalKind};

/// Centrelines of two junction lanes closer than this (m) conflict: a vehicle width (2.1 m) plus
/// margin.
pub const CONFLICT_DISTANCE: f64 = 2.8;

/// Lateral acceleration (m/s²) the NPCs accept in curves, which caps their speed per lane.
pub const COMFORT_LATERAL_ACCEL: f64 = 2.0;

/// Index of a driving lane in [`Roads::lanes`] (not the map's [`LaneId`]).
pub type LaneIx = u32;

/// A point of a lane centreline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Travel heading (rad).
    pub yaw: f64,
    /// Distance from the lane start (m).
    pub dist: f64,
    /// Lane width (m).
    pub width: f64,
    /// Height (m): only compared, to tell a bridge from the road under it (see
    /// [`same_level`]).
    pub z: f64,
}

/// One driving lane as the simulator sees it.
#[derive(Debug, Clone)]
pub struct Lane {
    /// The map's id.
    pub id: LaneId,
    /// Centreline in travel direction.
    pub points: Vec<PathPoint>,
    /// Length (m).
    pub length: f64,
    /// Driving successors.
    pub successors: Vec<LaneIx>,
    /// Driving predecessors.
    pub predecessors: Vec<LaneIx>,
    /// Junction index (map's) if the lane is inside a junction.
    pub junction: Option<usize>,
    /// Speed cap from curvature, m/s.
    pub speed_cap: f64,
    /// For junction lanes: the light `(index into Roads::lights)` governing entry, if any.
    pub light: Option<u32>,
    /// Index into [`Roads::stop_signs`] of a stop sign at this lane's start, if any.
    pub stop_sign: Option<u32>,
    /// For junction lanes: the other lanes of the same junction it conflicts with (sorted).
    pub conflicts: Vec<LaneIx>,
    /// Per entry of `conflicts`: the distance along this lane (m) from which on its centreline
    /// stays farther than [`CONFLICT_DISTANCE`] from the other's, the end of the conflict zone.
    /// A vehicle whose rear is past it can no longer meet one on the other lane.
    pub conflict_ends: Vec<f64>,
    /// Same-direction driving neighbours `(left, right)` a lane change may target, with whether
    /// the marking allows the change (checked at the lane's middle).
    pub change_targets: [Option<LaneIx>; 2],
    /// For a lane with a single successor: the other lanes whose only successor is that one too,
    /// in the successor's order of predecessors; where this lane merges with them.
    pub merges_with: Vec<LaneIx>,
    /// For a lane that ends beside a neighbour that goes on (a lane drop): how far along it a
    /// vehicle may drive before it has narrowed into that neighbour (their centrelines closer
    /// than [`CONFLICT_DISTANCE`]), or its length. Vehicles on it change lanes before this.
    pub drop_end: Option<f64>,
    /// Road index and OpenDRIVE lane id sign (for "same road, same direction" tests).
    pub road: usize,
    /// Whether traffic runs with increasing road s.
    pub forward: bool,
}

/// A stop line: the start of a junction lane, across its width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopLine {
    /// The junction lane it guards.
    pub lane: LaneIx,
    /// Left end (world).
    pub left: [f64; 2],
    /// Right end (world).
    pub right: [f64; 2],
    /// Travel heading across it.
    pub yaw: f64,
}

/// Where a vehicle's front, following a route, crosses a [`StopLine`] ([`StopLine::crossing_along`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineCrossing {
    /// The distance along the route of the first route point whose front is past the line
    /// (at least 0): a waypoint's spacing beyond the line at most.
    pub at_point: f64,
    /// The distance along the route at which the front reaches the line, between that point and
    /// the one before it (at least 0).
    pub at_line: f64,
}

impl StopLine {
    /// Where the front of a vehicle at `(x, y, yaw)` with half-length `half_len`, following the
    /// route points `pts` (from its place on the route, `here` metres along it), crosses this line
    /// in its direction of travel within `range` metres (the line's middle within `range` of the
    /// vehicle, the crossing within `range` along the route); the front follows each point's
    /// heading. `None` when it does not.
    pub fn crossing_along(
        &self,
        pts: &[tarmac_route::RoutePoint],
        here: f64,
        (x, y, yaw): (f64, f64, f64),
        half_len: f64,
        range: f64,
    ) -> Option<LineCrossing> {
        let mid = [
            0.5 * (self.left[0] + self.right[0]),
            0.5 * (self.left[1] + self.right[1]),
        ];
        if (mid[0] - x).hypot(mid[1] - y) > range || (self.yaw - yaw).cos() < 0.0 {
            return None;
        }
        let (sy, cy) = yaw.sin_cos();
        let (mut prev, mut prev_d) = ([x + cy * half_len, y + sy * half_len], 0.0);
        for pt in pts {
            let d = pt.dist - here;
            if d > range {
                return None;
            }
            let cur = [
                pt.x + pt.yaw.cos() * half_len,
                pt.y + pt.yaw.sin() * half_len,
            ];
            if tarmac_geom::segments_cross(prev, cur, self.left, self.right) {
                // The ends' signed distances from the line give where between them it lies.
                let side = |q: [f64; 2]| {
                    (self.right[0] - self.left[0]) * (q[1] - self.left[1])
                        - (self.right[1] - self.left[1]) * (q[0] - self.left[0])
                };
                let (s0, s1) = (side(prev), side(cur));
                return Some(LineCrossing {
                    at_point: d.max(0.0),
                    at_line: (prev_d + (d - prev_d) * s0 / (s0 - s1)).max(0.0),
                });
            }
            (prev, prev_d) = (cur, d.max(0.0));
        }
        None
    }
}

/// One light: a group of one junction's controller.
#[derive(Debug, Clone)]
pub struct Light {
    /// Id, `"<junction id>/<incoming road id>"`.
    pub id: String,
    /// Controller index (into [`Roads::controllers`]).
    pub controller: u32,
    /// Group within the controller.
    pub group: u32,
    /// Its stop lines (one per governed junction lane).
    pub stop_lines: Vec<StopLine>,
    /// Ids of the map's traffic-light signals that show this light's state (the keys the BEV
    /// scene format uses); empty where the map has no signals (Town03, Town05).
    pub signal_ids: Vec<String>,
}

/// A stop sign from the map: vehicles must come to a standstill before crossing its lines.
#[derive(Debug, Clone)]
pub struct StopSign {
    /// The map's signal id.
    pub id: String,
    /// Its stop lines (the starts of the governed lanes).
    pub stop_lines: Vec<StopLine>,
}

/// A junction's controller: which lights it cycles, in group order.
#[derive(Debug, Clone)]
pub struct ControllerInfo {
    /// The map's junction index (`usize::MAX` for signals the map ties to no junction).
    pub junction: usize,
    /// Light indices, one per group.
    pub lights: Vec<u32>,
}

/// A sidewalk lane for pedestrians.
#[derive(Debug, Clone)]
pub struct Sidewalk {
    /// The map's id.
    pub id: LaneId,
    /// Centreline (direction as the map gives it; pedestrians walk both ways).
    pub points: Vec<PathPoint>,
    /// Length (m).
    pub length: f64,
    /// Sidewalks continuing at the end.
    pub next: Vec<u32>,
    /// Sidewalks continuing at the start.
    pub prev: Vec<u32>,
    /// The sidewalk on the other side of the same road (same section), for crossing.
    pub opposite: Option<u32>,
    /// Per centreline point: whether it lies on a driving lane (sidewalk lanes that cross the
    /// carriageway inside junctions, as Town03's do).
    pub on_road: Vec<bool>,
}

/// The precomputed view (see the module docs).
#[derive(Debug)]
pub struct Roads {
    /// The map.
    pub net: Arc<RoadNetwork>,
    /// Driving lanes.
    pub lanes: Vec<Lane>,
    /// Map lane id → driving lane index.
    pub lane_index: Vec<Option<LaneIx>>,
    /// Lights.
    pub lights: Vec<Light>,
    /// Controllers.
    pub controllers: Vec<ControllerInfo>,
    /// Stop signs.
    pub stop_signs: Vec<StopSign>,
    /// Sidewalks.
    pub sidewalks: Vec<Sidewalk>,
    /// Total driving-lane length outside junctions, km.
    pub lane_km: f64,
    /// Places a parked car fits `(x, y, yaw, z)`: every 7 m along parking lanes (≥ 2 m wide)
    /// and shoulders (≥ 2.2 m wide), where a 4.5 × 1.9 m car reaches onto no driving lane.
    pub parking_spots: Vec<[f64; 4]>,
    /// World bounds `[min_x, min_y, max_x, max_y]` of all lanes, with a margin.
    pub bounds: [f64; 4],
}

fn path_points(net: &RoadNetwork, id: LaneId) -> Vec<PathPoint> {
    net.centerline(id)
        .iter()
        .map(|c| PathPoint {
            x: c.x,
            y: c.y,
            yaw: c.yaw,
            dist: c.dist,
            width: c.width,
            z: c.z,
        })
        .collect()
}

fn min_distance(a: &[PathPoint], b: &[PathPoint]) -> f64 {
    let bbox = |p: &[PathPoint]| {
        p.iter()
            .fold([f64::MAX, f64::MAX, f64::MIN, f64::MIN], |m, q| {
                [m[0].min(q.x), m[1].min(q.y), m[2].max(q.x), m[3].max(q.y)]
            })
    };
    let (ba, bb) = (bbox(a), bbox(b));
    let gap = (ba[0] - bb[2])
        .max(bb[0] - ba[2])
        .max(ba[1] - bb[3])
        .max(bb[1] - ba[3]);
    if gap > CONFLICT_DISTANCE {
        return f64::INFINITY;
    }
    let mut best = f64::INFINITY;
    for p in a {
        for q in b {
            best = best.min((p.x - q.x).hypot(p.y - q.y));
        }
    }
    best
}

fn speed_cap(points: &[PathPoint]) -> f64 {
    // Curvature from heading change over ~2 m windows.
    let mut kappa: f64 = 0.0;
    for w in points.windows(5) {
        let ds = w[4].dist - w[0].dist;
        if ds > 0.5 {
            let mut dyaw = w[4].yaw - w[0].yaw;
            dyaw = wrap_angle(dyaw);
            kappa = kappa.max(dyaw.abs() / ds);
        }
    }
    if kappa > 1e-6 {
        (COMFORT_LATERAL_ACCEL / kappa).sqrt()
    } else {
        f64::INFINITY
    }
}

impl Roads {
    /// Builds the view of `net`, step by step: driving lanes and their links, junction
    /// conflicts, lights (inferred, or the map's signals), stop signs, shared lights, sidewalks,
    /// parking spots and the bounds.
    pub fn new(net: Arc<RoadNetwork>) -> Roads {
        net.prepare_queries();
        let (mut lanes, lane_index) = driving_lanes(&net);
        link_lanes(&net, &lane_index, &mut lanes);
        add_merges(&mut lanes);
        add_lane_drops(&mut lanes);
        let by_junction = junction_members(&net, &lanes);
        add_conflicts(&by_junction, &mut lanes);
        let map_has_signals = net.signals().iter().any(|sig| !sig.stops.is_empty());
        let (mut lights, mut controllers) = if map_has_signals {
            (Vec::new(), Vec::new())
        } else {
            infer_lights(&net, &by_junction, &mut lanes)
        };
        let (stop_signs, orphans) = map_signals(&net, &lane_index, &mut lanes, &mut lights);
        orphan_lights(
            &net,
            &lane_index,
            &orphans,
            &mut lanes,
            &mut lights,
            &mut controllers,
        );
        share_lights(&mut lanes, &mut lights);
        let sidewalks = sidewalks(&net);
        let parking_spots = parking_spots(&net);
        let lane_km = lanes
            .iter()
            .filter(|l| l.junction.is_none())
            .map(|l| l.length)
            .sum::<f64>()
            / 1000.0;
        let bounds = bounds(&lanes, &sidewalks);
        Roads {
            net,
            lanes,
            lane_index,
            lights,
            controllers,
            stop_signs,
            sidewalks,
            lane_km,
            parking_spots,
            bounds,
        }
    }

    /// The driving-lane index of a map lane, if it is a driving lane.
    pub fn index_of(&self, id: LaneId) -> Option<LaneIx> {
        self.lane_index.get(id.index()).copied().flatten()
    }
}

/// The driving lanes with at least two centreline points (no links yet), and the map lane id →
/// driving lane index table.
fn driving_lanes(net: &RoadNetwork) -> (Vec<Lane>, Vec<Option<LaneIx>>) {
    let mut lane_index = vec![None; net.num_lanes()];
    let mut lanes = Vec::new();
    for id in net.driving_lanes() {
        let points = path_points(net, id);
        if points.len() < 2 {
            continue;
        }
        lane_index[id.index()] = Some(lanes.len() as LaneIx);
        let info = net.lane(id);
        lanes.push(Lane {
            id,
            length: points[points.len() - 1].dist,
            speed_cap: speed_cap(&points),
            points,
            successors: Vec::new(),
            predecessors: Vec::new(),
            junction: info.junction,
            light: None,
            stop_sign: None,
            conflicts: Vec::new(),
            conflict_ends: Vec::new(),
            change_targets: [None, None],
            merges_with: Vec::new(),
            drop_end: None,
            road: info.lane_ref.road,
            forward: info.forward,
        });
    }
    (lanes, lane_index)
}

/// Successors, predecessors and lane-change targets (none inside junctions) of every lane.
fn link_lanes(net: &RoadNetwork, lane_index: &[Option<LaneIx>], lanes: &mut [Lane]) {
    for lane in lanes {
        let id = lane.id;
        let succ: Vec<LaneIx> = net
            .successors(id)
            .iter()
            .filter_map(|s| lane_index[s.index()])
            .collect();
        let pred: Vec<LaneIx> = net
            .predecessors(id)
            .iter()
            .filter_map(|s| lane_index[s.index()])
            .collect();
        let mut targets = [None, None];
        for (k, side) in [tarmac_map::Side::Left, tarmac_map::Side::Right]
            .into_iter()
            .enumerate()
        {
            if let Some(nb) = net.neighbor(id, side) {
                let info = net.lane(id);
                let mid = 0.5 * (info.s_start + info.s_end);
                if net.lane(nb.lane).kind == LaneType::Driving && nb.change_allowed_at(mid) {
                    targets[k] = lane_index[nb.lane.index()];
                }
            }
        }
        lane.successors = succ;
        lane.predecessors = pred;
        lane.change_targets = if lane.junction.is_some() {
            [None, None]
        } else {
            targets
        };
    }
}

/// Which lanes merge with which ([`Lane::merges_with`]).
fn add_merges(lanes: &mut [Lane]) {
    for i in 0..lanes.len() {
        let [succ] = lanes[i].successors[..] else {
            continue;
        };
        let with: Vec<LaneIx> = lanes[succ as usize]
            .predecessors
            .iter()
            .copied()
            .filter(|&p| p as usize != i && lanes[p as usize].successors[..] == [succ])
            .collect();
        lanes[i].merges_with = with;
    }
}

/// Where each lane drop ([`Lane::drop_end`]) narrows into the neighbour that goes on.
fn add_lane_drops(lanes: &mut [Lane]) {
    for i in 0..lanes.len() {
        let lane = &lanes[i];
        if !lane.successors.is_empty() || lane.junction.is_some() {
            continue;
        }
        let mut end: Option<f64> = None;
        for t in lane.change_targets.into_iter().flatten() {
            let target = &lanes[t as usize];
            if target.successors.is_empty() {
                continue;
            }
            let narrowed = lane.points.iter().find(|p| {
                target
                    .points
                    .iter()
                    .any(|q| (p.x - q.x).hypot(p.y - q.y) < CONFLICT_DISTANCE)
            });
            let here = narrowed.map_or(lane.length, |p| p.dist);
            end = Some(end.map_or(here, |e| e.min(here)));
        }
        lanes[i].drop_end = end;
    }
}

/// The lanes of each of the map's junctions.
fn junction_members(net: &RoadNetwork, lanes: &[Lane]) -> Vec<Vec<LaneIx>> {
    let mut by_junction: Vec<Vec<LaneIx>> = vec![Vec::new(); net.junctions().len()];
    for (ix, lane) in lanes.iter().enumerate() {
        if let Some(j) = lane.junction
            && j < by_junction.len()
        {
            by_junction[j].push(ix as LaneIx);
        }
    }
    by_junction
}

/// Junction conflicts: lanes of one junction whose centrelines come within
/// [`CONFLICT_DISTANCE`] (sorted lists, symmetric), with where each lane's conflict zone ends.
fn add_conflicts(by_junction: &[Vec<LaneIx>], lanes: &mut [Lane]) {
    let mut found: Vec<Vec<(LaneIx, f64)>> = vec![Vec::new(); lanes.len()];
    for members in by_junction {
        for (i, &a) in members.iter().enumerate() {
            for &b in &members[i + 1..] {
                let (pa, pb) = (&lanes[a as usize].points, &lanes[b as usize].points);
                if min_distance(pa, pb) < CONFLICT_DISTANCE {
                    found[a as usize].push((b, conflict_end(pa, pb)));
                    found[b as usize].push((a, conflict_end(pb, pa)));
                }
            }
        }
    }
    for (lane, mut f) in lanes.iter_mut().zip(found) {
        f.sort_unstable_by_key(|e| e.0);
        lane.conflicts = f.iter().map(|e| e.0).collect();
        lane.conflict_ends = f.iter().map(|e| e.1).collect();
    }
}

/// The distance along `a` past its last centreline point within [`CONFLICT_DISTANCE`] of `b`'s
/// centreline (the next point's, which is the first one clear for good).
fn conflict_end(a: &[PathPoint], b: &[PathPoint]) -> f64 {
    let near = |p: &PathPoint| {
        b.iter()
            .any(|q| (p.x - q.x).hypot(p.y - q.y) < CONFLICT_DISTANCE)
    };
    match a.iter().rposition(near) {
        Some(k) => a.get(k + 1).unwrap_or(&a[k]).dist,
        None => 0.0,
    }
}

/// The stop line across the start of `lane` (index `q`).
fn stop_line_of(lane: &Lane, q: LaneIx) -> StopLine {
    let p0 = lane.points[0];
    let (sn, cs) = p0.yaw.sin_cos();
    let hw = 0.5 * p0.width;
    StopLine {
        lane: q,
        left: [p0.x - sn * hw, p0.y + cs * hw],
        right: [p0.x + sn * hw, p0.y - cs * hw],
        yaw: p0.yaw,
    }
}

/// Lights for a map without signals: one controller per junction with ≥ 3 incoming roads, one
/// group per road.
fn infer_lights(
    net: &RoadNetwork,
    by_junction: &[Vec<LaneIx>],
    lanes: &mut [Lane],
) -> (Vec<Light>, Vec<ControllerInfo>) {
    let mut lights = Vec::new();
    let mut controllers = Vec::new();
    for (j, members) in by_junction.iter().enumerate() {
        let mut incoming: Vec<usize> = Vec::new();
        for &m in members {
            for &p in &lanes[m as usize].predecessors {
                let pl = &lanes[p as usize];
                if pl.junction.is_none() && !incoming.contains(&pl.road) {
                    incoming.push(pl.road);
                }
            }
        }
        incoming.sort_unstable();
        if incoming.len() < 3 {
            continue;
        }
        let controller = controllers.len() as u32;
        let mut group_lights = Vec::new();
        for (g, &road) in incoming.iter().enumerate() {
            let light_ix = lights.len() as u32;
            let mut stop_lines = Vec::new();
            for &m in members {
                let from_road = lanes[m as usize].predecessors.iter().any(|&p| {
                    lanes[p as usize].road == road && lanes[p as usize].junction.is_none()
                });
                if !from_road {
                    continue;
                }
                stop_lines.push(stop_line_of(&lanes[m as usize], m));
                lanes[m as usize].light = Some(light_ix);
            }
            lights.push(Light {
                id: format!("{}/{}", net.junctions()[j].id, net.roads()[road].id),
                controller,
                group: g as u32,
                stop_lines,
                signal_ids: Vec::new(),
            });
            group_lights.push(light_ix);
        }
        controllers.push(ControllerInfo {
            junction: j,
            lights: group_lights,
        });
    }
    (lights, controllers)
}

/// Which signals switch together: those of one OpenDRIVE controller (an index into the map's
/// controllers) or, for signals without one, those standing on the same road (an index into its
/// roads).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum SwitchedWith {
    Controller(usize),
    Road(usize),
}

/// A traffic-light signal no light governs the lanes of: `(junction, what it switches with,
/// signal index)`.
type Orphan = (Option<usize>, SwitchedWith, usize);

/// The map's signals: a traffic light shows the state of the light that governs its lanes (those
/// on lanes no light governs come back as orphans, sorted); stop signs become
/// [`StopSign`]s on the lanes without a light.
fn map_signals(
    net: &RoadNetwork,
    lane_index: &[Option<LaneIx>],
    lanes: &mut [Lane],
    lights: &mut [Light],
) -> (Vec<StopSign>, Vec<Orphan>) {
    let mut stop_signs = Vec::new();
    let mut orphans: Vec<Orphan> = Vec::new();
    for (si, sig) in net.signals().iter().enumerate() {
        let governed: Vec<LaneIx> = sig
            .stops
            .iter()
            .filter_map(|st| lane_index[st.lane.index()])
            .collect();
        match sig.kind {
            SignalKind::TrafficLight => {
                match governed.iter().find_map(|&q| lanes[q as usize].light) {
                    Some(l) => lights[l as usize].signal_ids.push(sig.id.clone()),
                    None if !governed.is_empty() => {
                        let with = sig
                            .controller
                            .map_or(SwitchedWith::Road(sig.road), SwitchedWith::Controller);
                        orphans.push((sig.junction, with, si))
                    }
                    None => {}
                }
            }
            SignalKind::Stop => {
                let k = stop_signs.len() as u32;
                let mut lines = Vec::new();
                for &q in &governed {
                    if lanes[q as usize].light.is_none() {
                        lanes[q as usize].stop_sign = Some(k);
                        lines.push(stop_line_of(&lanes[q as usize], q));
                    }
                }
                if !lines.is_empty() {
                    stop_signs.push(StopSign {
                        id: sig.id.clone(),
                        stop_lines: lines,
                    });
                }
            }
            SignalKind::Yield => {}
        }
    }
    orphans.sort();
    (stop_signs, orphans)
}

/// Lights for the orphan signals (every traffic light of a map with signals): a controller of
/// their own per junction, one group per OpenDRIVE controller (signals switched together), the
/// signals without one grouped by the road they stand on.
fn orphan_lights(
    net: &RoadNetwork,
    lane_index: &[Option<LaneIx>],
    orphans: &[Orphan],
    lanes: &mut [Lane],
    lights: &mut Vec<Light>,
    controllers: &mut Vec<ControllerInfo>,
) {
    let mut k = 0;
    while k < orphans.len() {
        let junction = orphans[k].0;
        let controller = controllers.len() as u32;
        let mut group_lights: Vec<u32> = Vec::new();
        while k < orphans.len() && orphans[k].0 == junction {
            // Signals that switch together form one group.
            let switched_with = orphans[k].1;
            let light_ix = lights.len() as u32;
            let mut stop_lines = Vec::new();
            let mut ids = Vec::new();
            while k < orphans.len() && orphans[k].0 == junction && orphans[k].1 == switched_with {
                let sig = &net.signals()[orphans[k].2];
                for st in &sig.stops {
                    if let Some(q) = lane_index[st.lane.index()]
                        && lanes[q as usize].light.is_none()
                    {
                        lanes[q as usize].light = Some(light_ix);
                        stop_lines.push(stop_line_of(&lanes[q as usize], q));
                    }
                }
                ids.push(sig.id.clone());
                k += 1;
            }
            if !stop_lines.is_empty() {
                lights.push(Light {
                    id: format!("signal/{}", ids.join("+")),
                    controller,
                    group: group_lights.len() as u32,
                    stop_lines,
                    signal_ids: ids,
                });
                group_lights.push(light_ix);
            }
        }
        if !group_lights.is_empty() {
            controllers.push(ControllerInfo {
                junction: junction.unwrap_or(usize::MAX),
                lights: group_lights,
            });
        }
    }
}

/// Junction lanes leaving an incoming lane whose other junction lanes have a light share it
/// (Town03 puts some right-turn lanes in a separate, controller-less junction whose entry
/// coincides with the lit one's stop line).
fn share_lights(lanes: &mut [Lane], lights: &mut [Light]) {
    for p in 0..lanes.len() {
        if lanes[p].junction.is_some() {
            continue;
        }
        let succ = lanes[p].successors.clone();
        let Some(light) = succ.iter().find_map(|&q| lanes[q as usize].light) else {
            continue;
        };
        for &q in &succ {
            let lane = &mut lanes[q as usize];
            if lane.junction.is_some() && lane.light.is_none() {
                lane.light = Some(light);
                lights[light as usize]
                    .stop_lines
                    .push(stop_line_of(lane, q));
            }
        }
    }
}

/// The sidewalk lanes, linked to their continuations and to the sidewalk opposite.
fn sidewalks(net: &RoadNetwork) -> Vec<Sidewalk> {
    let mut side_index = vec![None; net.num_lanes()];
    let mut sidewalks = Vec::new();
    for id in net.lane_ids() {
        if net.lane(id).kind != LaneType::Sidewalk {
            continue;
        }
        let points = path_points(net, id);
        if points.len() < 2 {
            continue;
        }
        side_index[id.index()] = Some(sidewalks.len() as u32);
        let on_road = points
            .iter()
            .map(|q| {
                net.lanes_at_level(q.x, q.y, q.z)
                    .iter()
                    .any(|&l| net.lane(l).kind == LaneType::Driving)
            })
            .collect();
        sidewalks.push(Sidewalk {
            id,
            on_road,
            length: points[points.len() - 1].dist,
            points,
            next: Vec::new(),
            prev: Vec::new(),
            opposite: None,
        });
    }
    for walk in &mut sidewalks {
        let id = walk.id;
        walk.next = net
            .successors(id)
            .iter()
            .filter_map(|s| side_index[s.index()])
            .collect();
        walk.prev = net
            .predecessors(id)
            .iter()
            .filter_map(|s| side_index[s.index()])
            .collect();
        let r = net.lane(id).lane_ref;
        // The outermost sidewalk on the other side of the same section.
        let opposite = (1..=20).rev().find_map(|n| {
            let lane = if r.lane > 0 { -n } else { n };
            let other = net.lane_id(tarmac_map::LaneRef { lane, ..r })?;
            side_index[other.index()]
        });
        walk.opposite = opposite;
    }
    sidewalks
}

/// Every 7 m along parking lanes (≥ 2 m wide) and shoulders (≥ 2.2 m wide), where a
/// 4.5 × 1.9 m car reaches onto no driving lane.
fn parking_spots(net: &RoadNetwork) -> Vec<[f64; 4]> {
    let mut parking_spots = Vec::new();
    for id in net.lane_ids() {
        let kind = &net.lane(id).kind;
        if !matches!(kind, LaneType::Parking | LaneType::Shoulder) {
            continue;
        }
        let min_width = if *kind == LaneType::Parking { 2.0 } else { 2.2 };
        let pts = net.centerline(id);
        let mut next = 4.0;
        for c in pts {
            if c.dist >= next && c.dist + 4.0 <= pts[pts.len() - 1].dist {
                // The car's box (4.5 × 1.9 m) must not reach onto any driving lane.
                let car = crate::collision::Obb::new(c.x, c.y, c.yaw, 4.5, 1.9);
                let mut probes = car.corners().to_vec();
                probes.push([c.x, c.y]);
                let on_driving = probes.iter().any(|q| {
                    net.lanes_at(q[0], q[1])
                        .iter()
                        .any(|&l| net.lane(l).kind == LaneType::Driving)
                });
                if c.width >= min_width && !on_driving {
                    parking_spots.push([c.x, c.y, c.yaw, c.z]);
                }
                next = c.dist + 7.0;
            }
        }
    }
    parking_spots
}

/// World bounds of all lanes and sidewalks with a 50 m margin.
fn bounds(lanes: &[Lane], sidewalks: &[Sidewalk]) -> [f64; 4] {
    let mut bounds = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    for p in lanes
        .iter()
        .flat_map(|l| l.points.iter())
        .chain(sidewalks.iter().flat_map(|s| s.points.iter()))
    {
        bounds = [
            bounds[0].min(p.x),
            bounds[1].min(p.y),
            bounds[2].max(p.x),
            bounds[3].max(p.y),
        ];
    }
    if lanes.is_empty() {
        bounds = [0.0, 0.0, 1.0, 1.0];
    }
    let margin = 50.0;
    [
        bounds[0] - margin,
        bounds[1] - margin,
        bounds[2] + margin,
        bounds[3] + margin,
    ]
}

/// The height at distance `s` along a centreline, on the segment `cursor` that [`pose_on`]
/// found for `s`.
pub fn height_on(points: &[PathPoint], s: f64, cursor: u32) -> f64 {
    let i = (cursor as usize).min(points.len().saturating_sub(2));
    let Some((a, b)) = points.get(i).zip(points.get(i + 1)) else {
        return points.first().map_or(0.0, |p| p.z);
    };
    let seg = b.dist - a.dist;
    let u = if seg > 1e-9 {
        ((s - a.dist) / seg).clamp(0.0, 1.0)
    } else {
        0.0
    };
    a.z + u * (b.z - a.z)
}

/// Pose `(x, y, yaw)` at distance `s` along a centreline, `cursor` being a segment hint.
pub fn pose_on(points: &[PathPoint], s: f64, cursor: &mut u32) -> (f64, f64, f64) {
    let n = points.len();
    let mut i = (*cursor as usize).min(n - 2);
    while i + 2 < n && points[i + 1].dist < s {
        i += 1;
    }
    while i > 0 && points[i].dist > s {
        i -= 1;
    }
    *cursor = i as u32;
    let (a, b) = (points[i], points[i + 1]);
    let seg = b.dist - a.dist;
    let u = if seg > 1e-9 {
        ((s - a.dist) / seg).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut dyaw = b.yaw - a.yaw;
    dyaw = wrap_angle(dyaw);
    (
        a.x + u * (b.x - a.x),
        a.y + u * (b.y - a.y),
        a.yaw + u * dyaw,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn town(name: &str) -> Arc<RoadNetwork> {
        let path = format!(
            "{}/../../assets/maps/{name}.xodr",
            env!("CARGO_MANIFEST_DIR")
        );
        Arc::new(RoadNetwork::from_file(path).expect("bundled town loads"))
    }

    #[test]
    fn town01_view_has_lanes_lights_and_conflicts() {
        let roads = Roads::new(town("Town01"));
        assert!(roads.lanes.len() > 100);
        assert!(!roads.lights.is_empty());
        // Every light belongs to a controller with at least 3 groups.
        for c in &roads.controllers {
            assert!(c.lights.len() >= 3);
        }
        // Conflicts are symmetric and only within junctions.
        for (i, l) in roads.lanes.iter().enumerate() {
            for &c in &l.conflicts {
                assert!(
                    roads.lanes[c as usize]
                        .conflicts
                        .binary_search(&(i as u32))
                        .is_ok()
                );
                assert_eq!(roads.lanes[c as usize].junction, l.junction);
            }
        }
        // Successor chains connect: each lane's end meets its successor's start.
        for l in &roads.lanes {
            let end = l.points[l.points.len() - 1];
            for &s in &l.successors {
                let st = roads.lanes[s as usize].points[0];
                assert!((end.x - st.x).hypot(end.y - st.y) < 0.05);
            }
        }
        assert!(roads.lane_km > 3.0, "{}", roads.lane_km);
        // Every one of Town01's 36 map lights shows some light's state.
        let mapped: usize = roads.lights.iter().map(|l| l.signal_ids.len()).sum();
        assert_eq!(mapped, net_signals(&roads));
    }

    fn net_signals(roads: &Roads) -> usize {
        roads
            .net
            .traffic_lights()
            .filter(|s| !s.stops.is_empty())
            .count()
    }

    #[test]
    fn town07_has_stop_signs_on_junction_lanes() {
        let roads = Roads::new(town("Town07"));
        assert!(!roads.stop_signs.is_empty());
        for (k, sign) in roads.stop_signs.iter().enumerate() {
            for sl in &sign.stop_lines {
                assert_eq!(roads.lanes[sl.lane as usize].stop_sign, Some(k as u32));
            }
        }
        let mapped: usize = roads.lights.iter().map(|l| l.signal_ids.len()).sum();
        assert_eq!(mapped, net_signals(&roads));
    }

    #[test]
    fn town10hd_lights_without_references_govern_their_own_junction_road() {
        let roads = Roads::new(town("Town10HD"));
        // Every traffic light of the map governs lanes, 955 and 956 included, which no
        // `<signalReference>` names and no OpenDRIVE controller lists.
        assert_eq!(net_signals(&roads), roads.net.traffic_lights().count());
        let mapped: usize = roads.lights.iter().map(|l| l.signal_ids.len()).sum();
        assert_eq!(mapped, net_signals(&roads));
        // The two stand on one road and switch together: one light, in the controller of the
        // junction their road belongs to, beside that junction's own controllers' groups.
        let light = roads
            .lights
            .iter()
            .find(|l| l.signal_ids.iter().any(|id| id == "955"))
            .expect("a light shows signal 955");
        let mut ids = light.signal_ids.clone();
        ids.sort();
        assert_eq!(ids, ["955", "956"]);
        assert_eq!(light.stop_lines.len(), 2);
        let siblings = roads
            .lights
            .iter()
            .filter(|l| l.controller == light.controller)
            .count();
        assert_eq!(
            siblings, 3,
            "junction 468: controllers 972 and 974, and the road-516 pair"
        );
        for sl in &light.stop_lines {
            let lane = &roads.lanes[sl.lane as usize];
            assert!(lane.junction.is_some());
            assert_eq!(roads.net.roads()[lane.road].id, "516");
        }
    }

    #[test]
    fn pose_lookup_interpolates_with_a_cursor() {
        let pts: Vec<PathPoint> = (0..5)
            .map(|i| PathPoint {
                x: i as f64,
                y: 0.0,
                yaw: 0.0,
                dist: i as f64,
                width: 3.0,
                z: 0.5 * i as f64,
            })
            .collect();
        let mut c = 0;
        assert_eq!(pose_on(&pts, 2.5, &mut c), (2.5, 0.0, 0.0));
        assert_eq!(c, 2);
        assert_eq!(pose_on(&pts, 0.5, &mut c).0, 0.5);
        assert_eq!(pose_on(&pts, 9.0, &mut c).0, 4.0);
    }
}
