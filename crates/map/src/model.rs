//! The OpenDRIVE data model as parsed: plain data, f64, no derived geometry.
//!
//! Road, junction, signal and controller ids are kept as the file's strings (CARLA uses integers,
//! the standard allows any string). Roads and junctions are also addressed by their dense index
//! in [`OpenDrive::roads`] / [`OpenDrive::junctions`]; links are resolved to those indices by the
//! loader, which rejects links to elements that do not exist.

/// A cubic polynomial record `a + b·ds + c·ds² + d·ds³` valid from `s` on (`ds = s_query − s`).
///
/// Used for lane offsets and elevation (where `s` is the road's s) and for lane widths and borders
/// (where `s` is the `sOffset` from the start of the lane section).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Poly3 {
    /// Start of validity (road s, or sOffset within the lane section).
    pub s: f64,
    /// Constant term.
    pub a: f64,
    /// Linear term.
    pub b: f64,
    /// Quadratic term.
    pub c: f64,
    /// Cubic term.
    pub d: f64,
}

impl Poly3 {
    /// Value at local coordinate `ds` (distance from [`Poly3::s`]).
    pub fn value(&self, ds: f64) -> f64 {
        self.a + ds * (self.b + ds * (self.c + ds * self.d))
    }

    /// First derivative at local coordinate `ds`.
    pub fn slope(&self, ds: f64) -> f64 {
        self.b + ds * (2.0 * self.c + ds * 3.0 * self.d)
    }
}

/// Evaluates a piecewise cubic (records sorted by `s`) at `s`: the last record with `record.s <= s`
/// applies (the first one before its start). Returns `(value, derivative)`; `(0, 0)` when empty.
pub fn eval_piecewise(records: &[Poly3], s: f64) -> (f64, f64) {
    eval_piecewise_at(records, s, false)
}

/// Like [`eval_piecewise`], but with `left_limit` a record starting exactly at `s` is not yet in
/// force: the limit from below. Used at the end of a lane section, where a new lane-offset record
/// may start with a jump that belongs to the next section.
pub fn eval_piecewise_at(records: &[Poly3], s: f64, left_limit: bool) -> (f64, f64) {
    if records.is_empty() {
        return (0.0, 0.0);
    }
    let i = if left_limit {
        records.partition_point(|r| r.s < s)
    } else {
        records.partition_point(|r| r.s <= s)
    }
    .saturating_sub(1);
    let r = &records[i];
    let ds = s - r.s;
    (r.value(ds), r.slope(ds))
}

/// The `<header>` of the file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Header {
    /// `revMajor` (1 for every OpenDRIVE 1.x file).
    pub rev_major: u32,
    /// `revMinor` (4 for the CARLA towns).
    pub rev_minor: u32,
    /// `name`.
    pub name: String,
    /// `vendor`.
    pub vendor: String,
    /// `date`.
    pub date: String,
    /// `north` bound (m).
    pub north: f64,
    /// `south` bound (m).
    pub south: f64,
    /// `east` bound (m).
    pub east: f64,
    /// `west` bound (m).
    pub west: f64,
}

/// Which end of a road a link touches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ContactPoint {
    /// s = 0.
    Start,
    /// s = length.
    End,
}

/// What a road link points to (resolved to a dense index).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkTarget {
    /// Another road, index into [`OpenDrive::roads`], touched at the given end.
    Road {
        /// Road index.
        road: usize,
        /// Which end of that road; `None` when the file omits `contactPoint`.
        contact: Option<ContactPoint>,
    },
    /// A junction, index into [`OpenDrive::junctions`].
    Junction(usize),
}

/// Traffic rule of a road: which side vehicles keep to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TrafficRule {
    /// Right-hand traffic (default, CARLA): right lanes (id < 0) run with increasing s.
    #[default]
    Rht,
    /// Left-hand traffic: left lanes (id > 0) run with increasing s.
    Lht,
}

/// `pRange` of a `paramPoly3`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PRange {
    /// p runs over [0, length].
    ArcLength,
    /// p runs over [0, 1].
    Normalized,
}

/// The shape of one plan-view geometry record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GeometryKind {
    /// A straight line.
    Line,
    /// Constant curvature (1/m, positive = turning left).
    Arc {
        /// Curvature.
        curvature: f64,
    },
    /// Clothoid: curvature linear in s from `curv_start` to `curv_end`.
    Spiral {
        /// Curvature at the start.
        curv_start: f64,
        /// Curvature at the end.
        curv_end: f64,
    },
    /// Cubic `v(u) = a + b u + c u² + d u³` in the local (u along hdg, v left) frame.
    Poly3 {
        /// Constant term.
        a: f64,
        /// Linear term.
        b: f64,
        /// Quadratic term.
        c: f64,
        /// Cubic term.
        d: f64,
    },
    /// Parametric cubic `u(p), v(p)` in the local frame.
    ParamPoly3 {
        /// u coefficients a..d.
        u: [f64; 4],
        /// v coefficients a..d.
        v: [f64; 4],
        /// Range of the parameter p.
        p_range: PRange,
    },
}

/// One `<geometry>` record of a road's plan view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    /// Start s on the road.
    pub s: f64,
    /// Start x (m).
    pub x: f64,
    /// Start y (m).
    pub y: f64,
    /// Start heading (rad).
    pub hdg: f64,
    /// Length along the curve (m).
    pub length: f64,
    /// Shape.
    pub kind: GeometryKind,
}

/// The `type` of a lane (only the kinds Tarmac treats differently are distinguished).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum LaneType {
    /// `driving`: vehicles drive here.
    Driving,
    /// `sidewalk`: pedestrians walk here.
    Sidewalk,
    /// `shoulder`.
    Shoulder,
    /// `border`.
    Border,
    /// `parking`.
    Parking,
    /// `median`.
    Median,
    /// `bidirectional`.
    Bidirectional,
    /// `none` (e.g. the centre lane, or empty space).
    None,
    /// Any other type, spelled as in the file.
    Other(String),
}

impl LaneType {
    /// Parses the `type` attribute.
    pub fn from_attr(s: &str) -> LaneType {
        match s {
            "driving" => LaneType::Driving,
            "sidewalk" => LaneType::Sidewalk,
            "shoulder" => LaneType::Shoulder,
            "border" => LaneType::Border,
            "parking" => LaneType::Parking,
            "median" => LaneType::Median,
            "bidirectional" => LaneType::Bidirectional,
            "none" => LaneType::None,
            other => LaneType::Other(other.to_string()),
        }
    }

    /// The OpenDRIVE spelling.
    pub fn as_str(&self) -> &str {
        match self {
            LaneType::Driving => "driving",
            LaneType::Sidewalk => "sidewalk",
            LaneType::Shoulder => "shoulder",
            LaneType::Border => "border",
            LaneType::Parking => "parking",
            LaneType::Median => "median",
            LaneType::Bidirectional => "bidirectional",
            LaneType::None => "none",
            LaneType::Other(s) => s,
        }
    }
}

/// The `type` of a road mark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RoadMarkType {
    /// No painted line.
    None,
    /// One solid line.
    Solid,
    /// One broken (dashed) line.
    Broken,
    /// Two solid lines.
    SolidSolid,
    /// Solid (left, seen along +s) and broken (right).
    SolidBroken,
    /// Broken (left) and solid (right).
    BrokenSolid,
    /// Two broken lines.
    BrokenBroken,
    /// Botts' dots.
    BottsDots,
    /// Grass edge.
    Grass,
    /// A kerb.
    Curb,
    /// Any other spelling (`custom`, `edge`, ...), treated as not painted.
    Other,
}

impl RoadMarkType {
    /// Parses the `type` attribute.
    pub fn from_attr(s: &str) -> RoadMarkType {
        match s {
            "none" => RoadMarkType::None,
            "solid" => RoadMarkType::Solid,
            "broken" => RoadMarkType::Broken,
            "solid solid" => RoadMarkType::SolidSolid,
            "solid broken" => RoadMarkType::SolidBroken,
            "broken solid" => RoadMarkType::BrokenSolid,
            "broken broken" => RoadMarkType::BrokenBroken,
            "botts dots" => RoadMarkType::BottsDots,
            "grass" => RoadMarkType::Grass,
            "curb" => RoadMarkType::Curb,
            _ => RoadMarkType::Other,
        }
    }
}

/// Colour of a road mark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum RoadMarkColor {
    /// `standard` or `white` (also used when the attribute is missing).
    #[default]
    White,
    /// `yellow`.
    Yellow,
    /// Any other colour.
    Other,
}

/// `laneChange` attribute of a road mark: in which direction crossing it is allowed. Lane ids grow
/// from right to left, so `Increase` allows crossing from lane `i` to the lane with the next higher id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LaneChange {
    /// Towards the higher lane id only.
    Increase,
    /// Towards the lower lane id only.
    Decrease,
    /// Both ways.
    Both,
    /// Not allowed.
    None,
}

/// One `<line>` of an explicit road-mark `<type>` (dash pattern).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoadMarkLine {
    /// Dash length (m).
    pub length: f64,
    /// Gap length (m).
    pub space: f64,
    /// Lateral offset from the lane border (m).
    pub t_offset: f64,
    /// Offset of the first dash from the record start (m).
    pub s_offset: f64,
    /// Line width (m), if given.
    pub width: Option<f64>,
}

/// A `<roadMark>` record on a lane's outer border.
#[derive(Clone, Debug, PartialEq)]
pub struct RoadMark {
    /// Start of validity from the lane section start.
    pub s_offset: f64,
    /// Type.
    pub kind: RoadMarkType,
    /// `weight` (`standard` / `bold`), as spelled.
    pub weight: Option<String>,
    /// Colour.
    pub color: RoadMarkColor,
    /// Painted width (m), if given.
    pub width: Option<f64>,
    /// `laneChange`, if given.
    pub lane_change: Option<LaneChange>,
    /// Explicit dash pattern from a `<type><line/></type>` child, if any.
    pub lines: Vec<RoadMarkLine>,
}

/// A `<lane>` of a lane section.
#[derive(Clone, Debug, PartialEq)]
pub struct Lane {
    /// Lane id: > 0 left of the reference line, < 0 right, 0 the centre lane.
    pub id: i32,
    /// Type.
    pub kind: LaneType,
    /// `level` attribute.
    pub level: bool,
    /// Width records (sOffset from the section start), sorted.
    pub widths: Vec<Poly3>,
    /// Border records (sOffset from the section start), sorted; used when there are no widths.
    pub borders: Vec<Poly3>,
    /// Road marks on the lane's outer border (for the centre lane: on the reference line), sorted.
    pub road_marks: Vec<RoadMark>,
    /// Lane id in the previous section / predecessor road.
    pub predecessor: Option<i32>,
    /// Lane id in the next section / successor road.
    pub successor: Option<i32>,
}

/// A `<laneSection>`.
#[derive(Clone, Debug, PartialEq)]
pub struct LaneSection {
    /// Start s on the road.
    pub s: f64,
    /// `singleSide`.
    pub single_side: bool,
    /// Left lanes, ordered by id from 1 outwards.
    pub left: Vec<Lane>,
    /// The centre lane (id 0), if given.
    pub center: Option<Lane>,
    /// Right lanes, ordered by id from -1 outwards.
    pub right: Vec<Lane>,
}

impl LaneSection {
    /// The lane with the given id, if any.
    pub fn lane(&self, id: i32) -> Option<&Lane> {
        match id {
            0 => self.center.as_ref(),
            i if i > 0 => self.left.get(i as usize - 1).filter(|l| l.id == i),
            i => self
                .right
                .get(i.unsigned_abs() as usize - 1)
                .filter(|l| l.id == i),
        }
    }
}

/// `<validity fromLane toLane>`: the lanes a signal applies to (inclusive range of lane ids).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Validity {
    /// First lane id.
    pub from_lane: i32,
    /// Last lane id.
    pub to_lane: i32,
}

/// Orientation of a signal relative to the road: which travel direction it faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orientation {
    /// `+`: valid for traffic in +s direction.
    Plus,
    /// `-`: valid for traffic in −s direction.
    Minus,
    /// `none`: both directions.
    None,
}

/// A `<signal>` placed on a road.
#[derive(Clone, Debug, PartialEq)]
pub struct Signal {
    /// Id (unique in the file).
    pub id: String,
    /// Name (CARLA: `Signal_3Light_Post01`, `Sign_Stop`, ...).
    pub name: String,
    /// `type` (`1000001` traffic light, `206` stop, `205` yield in the CARLA towns).
    pub kind: String,
    /// `subtype`.
    pub subtype: String,
    /// Road s.
    pub s: f64,
    /// Lateral offset t.
    pub t: f64,
    /// `zOffset` (m).
    pub z_offset: f64,
    /// `hOffset`: heading relative to the road direction given by the orientation (rad).
    pub h_offset: f64,
    /// Orientation.
    pub orientation: Orientation,
    /// `dynamic="yes"`.
    pub dynamic: bool,
    /// Lanes it applies to on its own road.
    pub validity: Vec<Validity>,
}

/// A `<signalReference>`: an existing signal (by id) that also governs lanes of this road.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalReference {
    /// Id of the referenced signal.
    pub id: String,
    /// Road s of the reference.
    pub s: f64,
    /// Lateral offset t.
    pub t: f64,
    /// Orientation.
    pub orientation: Orientation,
    /// Lanes of this road it applies to.
    pub validity: Vec<Validity>,
}

/// An `<object type="crosswalk">` with its outline.
#[derive(Clone, Debug, PartialEq)]
pub struct Crosswalk {
    /// Object id.
    pub id: String,
    /// Object name.
    pub name: String,
    /// Road s of the object origin.
    pub s: f64,
    /// Lateral offset t of the origin.
    pub t: f64,
    /// Heading of the local u axis relative to the road direction at s (rad).
    pub hdg: f64,
    /// Outline corners `(u, v)` in the object's local frame (m); may repeat the first corner last.
    pub outline: Vec<[f64; 2]>,
}

/// A `<road>`.
#[derive(Clone, Debug, PartialEq)]
pub struct Road {
    /// Id.
    pub id: String,
    /// Name.
    pub name: String,
    /// Length of the reference line (m).
    pub length: f64,
    /// Junction index if this is a connecting road inside a junction.
    pub junction: Option<usize>,
    /// What precedes s = 0.
    pub predecessor: Option<LinkTarget>,
    /// What follows s = length.
    pub successor: Option<LinkTarget>,
    /// Traffic rule (`rule` attribute).
    pub rule: TrafficRule,
    /// Plan-view geometries, sorted by s.
    pub geometries: Vec<Geometry>,
    /// Elevation records: the height of the reference line, which separates levels (bridges).
    pub elevation: Vec<Poly3>,
    /// Lane offset records, sorted by s.
    pub lane_offsets: Vec<Poly3>,
    /// Lane sections, sorted by s.
    pub sections: Vec<LaneSection>,
    /// Signals placed on this road.
    pub signals: Vec<Signal>,
    /// References to signals that govern lanes of this road.
    pub signal_references: Vec<SignalReference>,
    /// Crosswalk objects on this road.
    pub crosswalks: Vec<Crosswalk>,
}

impl Road {
    /// Start and end s of lane section `k`.
    pub fn section_range(&self, k: usize) -> (f64, f64) {
        let s0 = self.sections[k].s;
        let s1 = self.sections.get(k + 1).map_or(self.length, |n| n.s);
        (s0, s1.max(s0))
    }
}

/// A `<connection>` of a junction.
#[derive(Clone, Debug, PartialEq)]
pub struct Connection {
    /// Connection id.
    pub id: String,
    /// Road index of the incoming road.
    pub incoming_road: usize,
    /// Road index of the connecting road (inside the junction).
    pub connecting_road: usize,
    /// Which end of the connecting road touches the incoming road.
    pub contact_point: ContactPoint,
    /// `(from, to)` lane ids: from the incoming road's lane to the connecting road's lane.
    pub lane_links: Vec<(i32, i32)>,
}

/// A `<junction>`.
#[derive(Clone, Debug, PartialEq)]
pub struct Junction {
    /// Id.
    pub id: String,
    /// Name.
    pub name: String,
    /// Connections.
    pub connections: Vec<Connection>,
    /// Indices into [`OpenDrive::controllers`] of the controllers it references, in file order.
    pub controllers: Vec<usize>,
}

/// A top-level `<controller>`: a group of signals switched together.
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    /// Id.
    pub id: String,
    /// Name.
    pub name: String,
    /// `sequence` attribute, if any (CARLA: phase order within a junction).
    pub sequence: Option<u32>,
    /// Ids of the controlled signals (deduplicated, file order).
    pub signal_ids: Vec<String>,
}

/// A whole parsed file.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct OpenDrive {
    /// The header.
    pub header: Header,
    /// Roads in file order.
    pub roads: Vec<Road>,
    /// Junctions in file order.
    pub junctions: Vec<Junction>,
    /// Controllers in file order.
    pub controllers: Vec<Controller>,
}
