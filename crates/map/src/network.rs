//! [`RoadNetwork`]: the parsed file plus lanes as first-class objects (dense [`LaneId`]s, sampled
//! centrelines and borders, a lane graph in travel direction, neighbours with lane-change rules).

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

use tarmac_geom::wrap_angle;

use crate::error::MapError;
use crate::features::{self, CrosswalkArea, MarkLine, SignalInfo, SignalKind};
use crate::geometry::{Pose2, RefPoint, lane_inner_outer, ref_point, section_borders};
use crate::model::*;
use crate::parse;
use crate::query::SpatialIndex;

/// Maximum spacing (m) of the sampled lane centrelines and borders, measured along the lane.
pub const SAMPLE_STEP: f64 = 0.5;

/// Two places whose heights differ by more than this (m) are on different levels: a bridge and
/// the road under it (clearances are 4.5 m and more, a car is under 2 m tall).
pub const LEVEL_SEPARATION: f64 = 3.0;

/// Whether heights `a` and `b` (m) are on the same level ([`LEVEL_SEPARATION`]).
pub fn same_level(a: f64, b: f64) -> bool {
    (a - b).abs() <= LEVEL_SEPARATION
}

/// Most lane samples (points per lane, summed over all lanes) a network may need. The largest
/// bundled town needs about 1 % of it; the bound stops a small hostile file from asking for
/// gigabytes.
pub const MAX_LANE_SAMPLES: usize = 10_000_000;

/// Cap on the curve-length factor `1 + κ·t` used to choose the sampling step: beyond it the
/// lane border folds over itself anyway.
const MAX_STRETCH: f64 = 20.0;

/// A lane named by its place in the file: road index (into [`RoadNetwork::roads`]), lane-section
/// index within the road, and OpenDRIVE lane id (> 0 left, < 0 right of the reference line).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LaneRef {
    /// Road index.
    pub road: usize,
    /// Lane-section index within the road.
    pub section: usize,
    /// OpenDRIVE lane id (never 0: the centre lane has no area).
    pub lane: i32,
}

/// Dense index of a lane (every lane of every section except centre lanes), `0..num_lanes()`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub struct LaneId(pub u32);

impl LaneId {
    /// The index as `usize`.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Static facts about one lane.
#[derive(Clone, Debug, PartialEq)]
pub struct LaneInfo {
    /// Where it is in the file.
    pub lane_ref: LaneRef,
    /// Lane type (`driving`, `sidewalk`, ...).
    pub kind: LaneType,
    /// Road s at the start of its lane section.
    pub s_start: f64,
    /// Road s at the end of its lane section.
    pub s_end: f64,
    /// `true` when traffic runs towards increasing s (right lanes under right-hand traffic).
    pub forward: bool,
    /// Junction index, when the lane is on a connecting road inside a junction.
    pub junction: Option<usize>,
    /// Length of the sampled centreline (m).
    pub length: f64,
}

/// One sample of a lane centreline, ordered in travel direction.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CenterPoint {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Travel-direction heading (rad, CCW from +x), including the lateral offset's slope.
    pub yaw: f64,
    /// Road s of the sample.
    pub s: f64,
    /// Lane width here (m).
    pub width: f64,
    /// Distance along the centreline from its first point (m).
    pub dist: f64,
    /// Height of the road's reference line here (m, the road's elevation profile): what tells
    /// a bridge from the road it crosses, which share the plan.
    pub z: f64,
}

/// Left or right, seen in a lane's travel direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// To the left of the travel direction.
    Left,
    /// To the right of the travel direction.
    Right,
}

/// A stretch of one road mark along a lane border.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkSpan {
    /// Road s where the stretch starts.
    pub s_start: f64,
    /// Road s where it ends.
    pub s_end: f64,
    /// Mark type.
    pub kind: RoadMarkType,
    /// Mark colour.
    pub color: RoadMarkColor,
    /// Painted width (m) if the file gives one.
    pub width: Option<f64>,
    /// Whether crossing this mark from the lane to the neighbour is allowed (see
    /// [`crossing_allowed`]).
    pub crossing_allowed: bool,
}

/// The adjacent lane on one side, in the same lane section.
#[derive(Clone, Debug, PartialEq)]
pub struct Neighbor {
    /// The neighbouring lane.
    pub lane: LaneId,
    /// `true` when it carries traffic in the same direction (a lane change target);
    /// `false` across the centre line.
    pub same_direction: bool,
    /// The road marks on the shared border, in increasing s.
    pub marks: Vec<MarkSpan>,
}

impl Neighbor {
    /// Whether a lane change into this neighbour is legal at road coordinate `s`: same direction
    /// and the mark there allows crossing.
    pub fn change_allowed_at(&self, s: f64) -> bool {
        self.same_direction
            && self
                .marks
                .iter()
                .rev()
                .find(|m| m.s_start <= s)
                .or(self.marks.first())
                .is_some_and(|m| m.crossing_allowed)
    }
}

/// Whether a vehicle may cross a road mark from lane `from` to lane `to` (adjacent lane ids).
///
/// The mark's `laneChange` attribute decides when present (`increase` = towards the higher id).
/// Without it: no mark, broken, broken-broken and Botts' dots allow; solid, double solid, kerb,
/// grass and the mixed solid/broken types forbid (mixed types are conservative because their
/// side convention varies between tools).
pub fn crossing_allowed(mark: &RoadMark, from: i32, to: i32) -> bool {
    match mark.lane_change {
        Some(LaneChange::Both) => true,
        Some(LaneChange::None) => false,
        Some(LaneChange::Increase) => to > from,
        Some(LaneChange::Decrease) => to < from,
        None => matches!(
            mark.kind,
            RoadMarkType::None
                | RoadMarkType::Broken
                | RoadMarkType::BrokenBroken
                | RoadMarkType::BottsDots
        ),
    }
}

/// Sampled geometry and graph of one lane.
#[derive(Clone, Debug)]
pub(crate) struct LaneData {
    pub(crate) info: LaneInfo,
    pub(crate) center: Vec<CenterPoint>,
    /// Border at the larger t, in increasing s.
    pub(crate) left: Vec<[f64; 2]>,
    /// Border at the smaller t, in increasing s.
    pub(crate) right: Vec<[f64; 2]>,
    pub(crate) successors: Vec<LaneId>,
    pub(crate) predecessors: Vec<LaneId>,
    pub(crate) left_neighbor: Option<Neighbor>,
    pub(crate) right_neighbor: Option<Neighbor>,
}

/// A loaded OpenDRIVE road network.
///
/// Frames and units: the world frame is OpenDRIVE's (x east, y north, yaw CCW from +x, metres and
/// radians, no CARLA y flip). Road coordinates are `(s, t)`: s along the road's reference line
/// from its start, t to the left of it. Right lanes (id < 0) carry traffic towards increasing s,
/// left lanes against it (CARLA's right-hand traffic); a road with `rule="LHT"` is the mirror.
#[derive(Clone, Debug)]
pub struct RoadNetwork {
    pub(crate) file: String,
    pub(crate) odr: OpenDrive,
    pub(crate) lanes: Vec<LaneData>,
    /// `section_base[road][section]`: LaneId of the section's first lane (left lanes 1..n, then
    /// right lanes -1..-m).
    section_base: Vec<Vec<u32>>,
    road_index: HashMap<String, usize>,
    signals: Vec<SignalInfo>,
    crosswalks: Vec<CrosswalkArea>,
    junction_areas: Vec<Vec<[f64; 2]>>,
    pub(crate) index: OnceLock<SpatialIndex>,
    marks: OnceLock<Vec<MarkLine>>,
}

impl RoadNetwork {
    /// Loads an `.xodr` file from disk.
    pub fn from_file(path: impl AsRef<Path>) -> Result<RoadNetwork, MapError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bytes = tarmac_fs::read_limited(path, tarmac_fs::MAX_INPUT_BYTES).map_err(|cause| {
            MapError::Io {
                file: name.clone(),
                cause,
            }
        })?;
        RoadNetwork::from_bytes(&bytes, &name)
    }

    /// Loads from raw bytes; `name` is the file name used in error messages.
    pub fn from_bytes(bytes: &[u8], name: &str) -> Result<RoadNetwork, MapError> {
        let odr = parse::parse_bytes(bytes, name)?;
        RoadNetwork::build(odr, name)
    }

    /// Derives lanes, samples and the lane graph from a parsed (hence validated) file.
    fn build(odr: OpenDrive, name: &str) -> Result<RoadNetwork, MapError> {
        let mut budget = MAX_LANE_SAMPLES;
        let mut section_base = Vec::with_capacity(odr.roads.len());
        let mut lanes = Vec::new();
        let mut next = 0u32;
        for (ri, road) in odr.roads.iter().enumerate() {
            let mut bases = Vec::with_capacity(road.sections.len());
            for k in 0..road.sections.len() {
                bases.push(next);
                let n = section_steps(road, k);
                let sec = &road.sections[k];
                budget = budget.saturating_sub((n + 1) * (sec.left.len() + sec.right.len()));
                if budget == 0 {
                    return Err(MapError::TooLarge {
                        file: name.to_string(),
                        message: format!(
                            "sampling the lanes every {SAMPLE_STEP} m needs more than {MAX_LANE_SAMPLES} points (at road {})",
                            road.id
                        ),
                    });
                }
                let sampled = sample_section(road, ri, k, n);
                next += sampled.len() as u32;
                lanes.extend(sampled);
            }
            section_base.push(bases);
        }
        let road_index = odr
            .roads
            .iter()
            .enumerate()
            .map(|(i, r)| (r.id.clone(), i))
            .collect();
        let mut net = RoadNetwork {
            file: name.to_string(),
            odr,
            lanes,
            section_base,
            road_index,
            signals: Vec::new(),
            crosswalks: Vec::new(),
            junction_areas: Vec::new(),
            index: OnceLock::new(),
            marks: OnceLock::new(),
        };
        net.link_lanes();
        net.find_neighbors();
        net.signals = features::build_signals(&net);
        net.crosswalks = features::build_crosswalks(&net);
        net.junction_areas = features::build_junction_areas(&net);
        Ok(net)
    }

    /// Traffic lights, stop and yield signs, in file order, with the lanes they govern.
    pub fn signals(&self) -> &[SignalInfo] {
        &self.signals
    }

    /// The traffic lights only.
    pub fn traffic_lights(&self) -> impl Iterator<Item = &SignalInfo> + '_ {
        self.signals
            .iter()
            .filter(|s| s.kind == SignalKind::TrafficLight)
    }

    /// The signal with the given file id.
    pub fn signal(&self, id: &str) -> Option<&SignalInfo> {
        self.signals.iter().find(|s| s.id == id)
    }

    /// Crosswalk polygons (world frame).
    pub fn crosswalks(&self) -> &[CrosswalkArea] {
        &self.crosswalks
    }

    /// The area of junction `j`: the convex hull (counter-clockwise) of the borders of its
    /// connecting driving lanes. Empty for a junction without connecting driving lanes or a bad
    /// index.
    pub fn junction_area(&self, j: usize) -> &[[f64; 2]] {
        self.junction_areas.get(j).map_or(&[], |a| a.as_slice())
    }

    /// Every painted road mark as world polylines, broken marks already cut into dashes
    /// ([`crate::DEFAULT_DASH`] m line, [`crate::DEFAULT_GAP`] m gap unless the record's `<type><line>` says
    /// otherwise). Marks of type `none`, `grass` and unknown types are left out; kerbs are
    /// included (kind [`RoadMarkType::Curb`]). Computed on first call.
    pub fn road_marks(&self) -> &[MarkLine] {
        self.marks.get_or_init(|| features::build_marks(self))
    }

    /// The file name the network was loaded from.
    pub fn file_name(&self) -> &str {
        &self.file
    }

    /// The parsed file (header, roads, junctions, controllers) as plain data.
    pub fn opendrive(&self) -> &OpenDrive {
        &self.odr
    }

    /// All roads; a road index is a position in this slice.
    pub fn roads(&self) -> &[Road] {
        &self.odr.roads
    }

    /// All junctions; a junction index is a position in this slice.
    pub fn junctions(&self) -> &[Junction] {
        &self.odr.junctions
    }

    /// The index of the road with OpenDRIVE id `id`.
    pub fn road_index(&self, id: &str) -> Option<usize> {
        self.road_index.get(id).copied()
    }

    /// Number of lanes (centre lanes excluded); LaneIds are `0..num_lanes()`.
    pub fn num_lanes(&self) -> usize {
        self.lanes.len()
    }

    /// All lane ids.
    pub fn lane_ids(&self) -> impl Iterator<Item = LaneId> + '_ {
        (0..self.lanes.len() as u32).map(LaneId)
    }

    /// All lanes of type `driving`.
    pub fn driving_lanes(&self) -> impl Iterator<Item = LaneId> + '_ {
        self.lane_ids()
            .filter(|&l| self.lane(l).kind == LaneType::Driving)
    }

    /// Facts about a lane. Panics if `id` is not from this network.
    pub fn lane(&self, id: LaneId) -> &LaneInfo {
        &self.lanes[id.index()].info
    }

    /// The dense id of a lane, if it exists.
    pub fn lane_id(&self, r: LaneRef) -> Option<LaneId> {
        let base = *self.section_base.get(r.road)?.get(r.section)?;
        let sec = &self.odr.roads[r.road].sections[r.section];
        let nl = sec.left.len() as i32;
        let nr = sec.right.len() as i32;
        let off = match r.lane {
            i if i > 0 && i <= nl => i - 1,
            i if i < 0 && i.unsigned_abs() <= nr as u32 => nl + i.unsigned_abs() as i32 - 1,
            _ => return None,
        };
        Some(LaneId(base + off as u32))
    }

    /// Centreline samples in travel direction, at most [`SAMPLE_STEP`] apart, first and last at the
    /// lane section's ends.
    pub fn centerline(&self, id: LaneId) -> &[CenterPoint] {
        &self.lanes[id.index()].center
    }

    /// The lane's borders `(left, right)` sampled in increasing s (left = larger t). For a
    /// polygon, walk `left` then `right` reversed.
    pub fn lane_border_polylines(&self, id: LaneId) -> (&[[f64; 2]], &[[f64; 2]]) {
        let d = &self.lanes[id.index()];
        (&d.left, &d.right)
    }

    /// The lane's outline as a closed ring (left border forward, right border backward).
    pub fn lane_polygon(&self, id: LaneId) -> Vec<[f64; 2]> {
        let d = &self.lanes[id.index()];
        d.left.iter().chain(d.right.iter().rev()).copied().collect()
    }

    /// Lanes that traffic in `id` continues into (in travel direction, across sections, road links
    /// and junction connections). Links join only lanes of the same type.
    pub fn successors(&self, id: LaneId) -> &[LaneId] {
        &self.lanes[id.index()].successors
    }

    /// Lanes whose traffic continues into `id`.
    pub fn predecessors(&self, id: LaneId) -> &[LaneId] {
        &self.lanes[id.index()].predecessors
    }

    /// The adjacent lane on the given side (seen in travel direction), with the marks between.
    pub fn neighbor(&self, id: LaneId, side: Side) -> Option<&Neighbor> {
        let d = &self.lanes[id.index()];
        match side {
            Side::Left => d.left_neighbor.as_ref(),
            Side::Right => d.right_neighbor.as_ref(),
        }
    }

    /// The reference line of a road at s: position, heading and curvature. `None` for a bad index.
    pub fn reference_point(&self, road: usize, s: f64) -> Option<RefPoint> {
        self.odr.roads.get(road).map(|r| ref_point(r, s))
    }

    /// Inner and outer border offsets `(t_inner, t_outer)` of a lane at road s (clamped to its
    /// section), evaluated analytically. Inner is the side towards the reference line.
    pub fn lane_borders(&self, lane: LaneRef, s: f64) -> Option<(f64, f64)> {
        self.lane_id(lane)?;
        let road = &self.odr.roads[lane.road];
        let (s0, s1) = road.section_range(lane.section);
        let s = s.clamp(s0, s1);
        let (inner, outer) = lane_inner_outer(road, &road.sections[lane.section], lane.lane, s, s1);
        Some((inner.0, outer.0))
    }

    /// Centre point of a lane at road s (clamped to its section), with the heading of the
    /// centreline in the direction of **increasing s** (add π for lanes with `forward == false`).
    /// Analytic: `hdg_ref + atan2(t', 1 − κ t)` with t the centre offset.
    pub fn lane_center(&self, lane: LaneRef, s: f64) -> Option<Pose2> {
        let b = self.lane_t(lane, s)?;
        let t = 0.5 * (b.inner.0 + b.outer.0);
        let dt = 0.5 * (b.inner.1 + b.outer.1);
        Some(b.reference.offset_pose(t, dt))
    }

    fn lane_t(&self, lane: LaneRef, s: f64) -> Option<LaneT> {
        self.lane_id(lane)?;
        let road = &self.odr.roads[lane.road];
        let (s0, s1) = road.section_range(lane.section);
        let s = s.clamp(s0, s1);
        let (inner, outer) = lane_inner_outer(road, &road.sections[lane.section], lane.lane, s, s1);
        Some(LaneT {
            reference: ref_point(road, s),
            inner,
            outer,
        })
    }

    /// Dense id of lane `lane` in the first (`Start`) or last (`End`) section of `road`.
    fn lane_at_end(&self, road: usize, end: ContactPoint, lane: i32) -> Option<LaneId> {
        let section = match end {
            ContactPoint::Start => 0,
            ContactPoint::End => self.odr.roads[road].sections.len() - 1,
        };
        self.lane_id(LaneRef {
            road,
            section,
            lane,
        })
    }

    fn road_end_point(&self, road: usize, end: ContactPoint) -> [f64; 2] {
        let r = &self.odr.roads[road];
        let p = ref_point(
            r,
            if end == ContactPoint::Start {
                0.0
            } else {
                r.length
            },
        );
        [p.x, p.y]
    }

    /// The end of `road` nearest to the `end` of `other` (used where the file leaves it implicit).
    fn nearest_end(&self, road: usize, other: usize, end: ContactPoint) -> ContactPoint {
        let q = self.road_end_point(other, end);
        let d = |e| {
            let p = self.road_end_point(road, e);
            (p[0] - q[0]).hypot(p[1] - q[1])
        };
        if d(ContactPoint::Start) <= d(ContactPoint::End) {
            ContactPoint::Start
        } else {
            ContactPoint::End
        }
    }

    /// Builds successor/predecessor lists from lane links, road links and junction connections.
    fn link_lanes(&mut self) {
        // Undirected joins between lane ends; turned into directed edges by travel direction.
        let mut joins: Vec<(LaneId, ContactPoint, LaneId, ContactPoint)> = Vec::new();
        for (ri, road) in self.odr.roads.iter().enumerate() {
            let last = road.sections.len() - 1;
            for (k, sec) in road.sections.iter().enumerate() {
                for lane in sec.left.iter().chain(&sec.right) {
                    let Some(me) = self.lane_id(LaneRef {
                        road: ri,
                        section: k,
                        lane: lane.id,
                    }) else {
                        continue;
                    };
                    for (link, here, next_k, link_target) in [
                        (
                            lane.successor,
                            ContactPoint::End,
                            (k < last).then_some(k + 1),
                            road.successor,
                        ),
                        (
                            lane.predecessor,
                            ContactPoint::Start,
                            k.checked_sub(1),
                            road.predecessor,
                        ),
                    ] {
                        let Some(j) = link else { continue };
                        let other = match next_k {
                            Some(nk) => {
                                let there = if here == ContactPoint::End {
                                    ContactPoint::Start
                                } else {
                                    ContactPoint::End
                                };
                                self.lane_id(LaneRef {
                                    road: ri,
                                    section: nk,
                                    lane: j,
                                })
                                .map(|o| (o, there))
                            }
                            None => match link_target {
                                Some(LinkTarget::Road { road: r2, contact }) => {
                                    let cp =
                                        contact.unwrap_or_else(|| self.nearest_end(r2, ri, here));
                                    self.lane_at_end(r2, cp, j).map(|o| (o, cp))
                                }
                                // Lane links into a junction are resolved through its connections.
                                Some(LinkTarget::Junction(_)) | None => None,
                            },
                        };
                        if let Some((o, there)) = other {
                            joins.push((me, here, o, there));
                        }
                    }
                }
            }
        }
        for (ji, junction) in self.odr.junctions.iter().enumerate() {
            for c in &junction.connections {
                let inc = &self.odr.roads[c.incoming_road];
                let at_end = inc.successor == Some(LinkTarget::Junction(ji));
                let at_start = inc.predecessor == Some(LinkTarget::Junction(ji));
                let end = match (at_start, at_end) {
                    (true, false) => ContactPoint::Start,
                    (false, true) => ContactPoint::End,
                    _ => self.nearest_end(c.incoming_road, c.connecting_road, c.contact_point),
                };
                for &(from, to) in &c.lane_links {
                    if let (Some(a), Some(b)) = (
                        self.lane_at_end(c.incoming_road, end, from),
                        self.lane_at_end(c.connecting_road, c.contact_point, to),
                    ) {
                        joins.push((a, end, b, c.contact_point));
                    }
                }
            }
        }
        let exit = |l: &LaneInfo| {
            if l.forward {
                ContactPoint::End
            } else {
                ContactPoint::Start
            }
        };
        let entry = |l: &LaneInfo| {
            if l.forward {
                ContactPoint::Start
            } else {
                ContactPoint::End
            }
        };
        let mut edges = Vec::new();
        for (a, ea, b, eb) in joins {
            let (ia, ib) = (&self.lanes[a.index()].info, &self.lanes[b.index()].info);
            if ia.kind != ib.kind || a == b {
                continue;
            }
            if ea == exit(ia) && eb == entry(ib) {
                edges.push((a, b));
            } else if eb == exit(ib) && ea == entry(ia) {
                edges.push((b, a));
            }
        }
        edges.sort();
        edges.dedup();
        for (a, b) in edges {
            self.lanes[a.index()].successors.push(b);
            self.lanes[b.index()].predecessors.push(a);
        }
    }

    fn find_neighbors(&mut self) {
        for i in 0..self.lanes.len() {
            let info = self.lanes[i].info.clone();
            let r = info.lane_ref;
            let road = &self.odr.roads[r.road];
            let sec = &road.sections[r.section];
            // Travel-left is towards higher ids for forward lanes, lower ids for backward lanes.
            let up = if r.lane == -1 { 1 } else { r.lane + 1 };
            let down = if r.lane == 1 { -1 } else { r.lane - 1 };
            let (left_id, right_id) = if info.forward { (up, down) } else { (down, up) };
            let make = |nid: i32| -> Option<Neighbor> {
                let n = self.lane_id(LaneRef { lane: nid, ..r })?;
                // The shared border is the outer border of the lane nearer the centre; across the
                // centre line it is the centre lane's mark.
                let mark_lane = if nid.signum() != r.lane.signum() {
                    sec.center.as_ref()
                } else if nid.abs() < r.lane.abs() {
                    sec.lane(nid)
                } else {
                    sec.lane(r.lane)
                };
                let (s0, s1) = road.section_range(r.section);
                let marks = mark_lane.map_or_else(Vec::new, |ml| {
                    mark_spans(&ml.road_marks, s0, s1, r.lane, nid)
                });
                let same_direction = self.lanes[n.index()].info.forward == info.forward;
                Some(Neighbor {
                    lane: n,
                    same_direction,
                    marks,
                })
            };
            let left = make(left_id);
            let right = make(right_id);
            self.lanes[i].left_neighbor = left;
            self.lanes[i].right_neighbor = right;
        }
    }
}

struct LaneT {
    reference: RefPoint,
    inner: (f64, f64),
    outer: (f64, f64),
}

/// Road-mark records of a section turned into s-spans, with crossing rules from `from` to `to`.
pub(crate) fn mark_spans(
    marks: &[RoadMark],
    s0: f64,
    s1: f64,
    from: i32,
    to: i32,
) -> Vec<MarkSpan> {
    marks
        .iter()
        .enumerate()
        .filter_map(|(i, m)| {
            let a = (s0 + m.s_offset).clamp(s0, s1);
            let b = marks
                .get(i + 1)
                .map_or(s1, |n| (s0 + n.s_offset).clamp(s0, s1));
            (b > a || (marks.len() == 1)).then(|| MarkSpan {
                s_start: a,
                s_end: b,
                kind: m.kind,
                color: m.color,
                width: m.width,
                crossing_allowed: crossing_allowed(m, from, to),
            })
        })
        .collect()
}

/// [`wrap_angle`], except that a non-finite heading becomes 0 (sampled yaws must stay finite).
fn wrap_yaw(a: f64) -> f64 {
    let r = wrap_angle(a);
    if r.is_finite() { r } else { 0.0 }
}

/// Samples every lane of section `k` of road `ri` (left lanes 1..n, then right lanes -1..-m).
/// Number of sample intervals for section `k` of `road`: the reference length stretched by the
/// outermost border's extra length on curves (capped at [`MAX_STRETCH`]), over [`SAMPLE_STEP`].
fn section_steps(road: &Road, k: usize) -> usize {
    let sec = &road.sections[k];
    let (s0, s1) = road.section_range(k);
    let (mut left, mut right) = (Vec::new(), Vec::new());
    // Step count: the outermost border may be longer than the reference line on curves.
    let mut stretch: f64 = 1.0;
    for s in [s0, 0.5 * (s0 + s1), s1] {
        let off = section_borders(road, sec, s, s1, &mut left, &mut right);
        let tmax = left
            .iter()
            .chain(&right)
            .map(|b| b.0.abs())
            .fold(off.0.abs(), f64::max);
        let kmax = road
            .geometries
            .iter()
            .filter(|g| g.s <= s1 && g.s + g.length >= s0)
            .map(|g| {
                crate::geometry::geometry_at(g, 0.0)
                    .curvature
                    .abs()
                    .max(crate::geometry::geometry_at(g, g.length).curvature.abs())
            })
            .fold(0.0, f64::max);
        stretch = stretch.max(1.0 + kmax * tmax);
    }
    let stretch = stretch.min(MAX_STRETCH);
    (((s1 - s0) * stretch / (SAMPLE_STEP * 0.98)).ceil() as usize).max(1)
}

/// Samples every lane of section `k` of road `ri` (left lanes 1..n, then right lanes -1..-m) with
/// `n` intervals.
fn sample_section(road: &Road, ri: usize, k: usize, n: usize) -> Vec<LaneData> {
    let sec = &road.sections[k];
    let (s0, s1) = road.section_range(k);
    let (mut left, mut right) = (Vec::new(), Vec::new());
    let junction = road.junction;
    let lane_ids: Vec<i32> = sec.left.iter().chain(&sec.right).map(|l| l.id).collect();
    let mut out: Vec<LaneData> = lane_ids
        .iter()
        .map(|&id| {
            let lane = sec
                .lane(id)
                .map(|l| l.kind.clone())
                .unwrap_or(LaneType::None);
            let forward = (id < 0) == (road.rule == TrafficRule::Rht);
            LaneData {
                info: LaneInfo {
                    lane_ref: LaneRef {
                        road: ri,
                        section: k,
                        lane: id,
                    },
                    kind: lane,
                    s_start: s0,
                    s_end: s1,
                    forward,
                    junction,
                    length: 0.0,
                },
                center: Vec::with_capacity(n + 1),
                left: Vec::with_capacity(n + 1),
                right: Vec::with_capacity(n + 1),
                successors: Vec::new(),
                predecessors: Vec::new(),
                left_neighbor: None,
                right_neighbor: None,
            }
        })
        .collect();
    for j in 0..=n {
        let s = if j == n {
            s1
        } else {
            s0 + (s1 - s0) * j as f64 / n as f64
        };
        let rp = ref_point(road, s);
        let z = eval_piecewise(&road.elevation, s).0;
        let off = section_borders(road, sec, s, s1, &mut left, &mut right);
        for (idx, d) in out.iter_mut().enumerate() {
            let id = lane_ids[idx];
            let (side, kk) = if id > 0 {
                (&left, id as usize)
            } else {
                (&right, id.unsigned_abs() as usize)
            };
            let inner = if kk == 1 { off } else { side[kk - 2] };
            let outer = side[kk - 1];
            let (hi, lo) = if id > 0 {
                (outer, inner)
            } else {
                (inner, outer)
            };
            d.left.push(rp.offset(hi.0));
            d.right.push(rp.offset(lo.0));
            let t = 0.5 * (inner.0 + outer.0);
            let pose = rp.offset_pose(t, 0.5 * (inner.1 + outer.1));
            d.center.push(CenterPoint {
                x: pose.x,
                y: pose.y,
                yaw: pose.yaw,
                s,
                width: (outer.0 - inner.0).abs(),
                dist: 0.0,
                z,
            });
        }
    }
    for d in &mut out {
        if !d.info.forward {
            d.center.reverse();
            for p in &mut d.center {
                p.yaw = wrap_yaw(p.yaw + std::f64::consts::PI);
            }
        } else {
            for p in &mut d.center {
                p.yaw = wrap_yaw(p.yaw);
            }
        }
        let mut dist = 0.0;
        for i in 1..d.center.len() {
            let (a, b) = (d.center[i - 1], d.center[i]);
            dist += (b.x - a.x).hypot(b.y - a.y);
            d.center[i].dist = dist;
        }
        d.info.length = dist;
    }
    out
}
