//! Map features in the world frame: road-mark polylines, signals (traffic lights, stop and yield
//! signs) with the lanes they govern and their stop lines, crosswalk polygons, junction areas.

use crate::geometry::{Pose2, ref_point};
use crate::model::{
    LaneType, Orientation, RoadMarkColor, RoadMarkLine, RoadMarkType, SignalReference,
};
use crate::network::{LaneId, LaneRef, RoadNetwork};

/// Painted width used when a road mark gives none (m); CARLA's RoadRunner lines are 0.1–0.15 m.
pub const DEFAULT_MARK_WIDTH: f64 = 0.15;
/// Dash length of a broken mark without an explicit `<type><line>` (m), as CARLA/RoadRunner paint.
pub const DEFAULT_DASH: f64 = 3.0;
/// Gap between dashes of a broken mark without an explicit `<type><line>` (m).
pub const DEFAULT_GAP: f64 = 6.0;

/// One painted line (or one dash of a broken line) in world coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkLine {
    /// Type of the road-mark record it comes from (e.g. `SolidSolid` for each of its two lines).
    pub kind: RoadMarkType,
    /// Colour.
    pub color: RoadMarkColor,
    /// Painted width (m).
    pub width: f64,
    /// Whether this is a dash of a broken line (else a continuous line or a kerb).
    pub dashed: bool,
    /// The lane whose outer border carries the mark; `None` for the centre lane's mark.
    pub lane: Option<LaneId>,
    /// Road index.
    pub road: usize,
    /// Junction index when the road is inside a junction.
    pub junction: Option<usize>,
    /// The polyline (≥ 2 points).
    pub points: Vec<[f64; 2]>,
}

/// What a signal is, from its OpenDRIVE `type`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum SignalKind {
    /// `1000001`: a traffic light.
    TrafficLight,
    /// `206`: a stop sign.
    Stop,
    /// `205`: a yield sign.
    Yield,
}

/// Where traffic in a governed lane must stop: the lane's start in travel direction.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StopLine {
    /// The governed lane (a driving lane, usually a junction's connecting lane).
    pub lane: LaneId,
    /// Centre of the stop line, with the lane's travel heading.
    pub pose: Pose2,
    /// Lane width there (the stop line runs across it, perpendicular to `pose.yaw`).
    pub width: f64,
}

impl StopLine {
    /// The two ends of the stop line `(left, right)` seen in travel direction.
    pub fn ends(&self) -> ([f64; 2], [f64; 2]) {
        let (sn, cs) = self.pose.yaw.sin_cos();
        let h = 0.5 * self.width;
        (
            [self.pose.x - h * sn, self.pose.y + h * cs],
            [self.pose.x + h * sn, self.pose.y - h * cs],
        )
    }
}

/// A traffic light, stop or yield sign with the lanes it governs.
#[derive(Clone, Debug, PartialEq)]
pub struct SignalInfo {
    /// Signal id from the file (the key for light states).
    pub id: String,
    /// Kind.
    pub kind: SignalKind,
    /// Name from the file (e.g. `Signal_3Light_Post01`).
    pub name: String,
    /// Road index where the signal stands.
    pub road: usize,
    /// World position of the signal and the heading it faces: road heading at s (+π for
    /// orientation `-`) plus `hOffset`.
    pub pose: Pose2,
    /// Controller index into `opendrive().controllers` (lights switched together), if any.
    pub controller: Option<usize>,
    /// The junction it controls, if known (through its controller or its governed lanes).
    pub junction: Option<usize>,
    /// One stop line per governed driving lane, from the `<signalReference>`s naming this signal
    /// (their `validity` lane ranges, on the lane section where traffic enters the road), or,
    /// where none names it and it stands on a junction's connecting road, from its own
    /// `validity` on that road.
    pub stops: Vec<StopLine>,
}

/// A crosswalk area in world coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct CrosswalkArea {
    /// Object id from the file.
    pub id: String,
    /// Road index the object belongs to.
    pub road: usize,
    /// The outline (open ring: the first corner is not repeated).
    pub polygon: Vec<[f64; 2]>,
}

pub(crate) fn build_crosswalks(net: &RoadNetwork) -> Vec<CrosswalkArea> {
    let mut out = Vec::new();
    for (ri, road) in net.roads().iter().enumerate() {
        for cw in &road.crosswalks {
            let rp = ref_point(road, cw.s);
            let [ox, oy] = rp.offset(cw.t);
            let (sn, cs) = (rp.hdg + cw.hdg).sin_cos();
            let mut polygon: Vec<[f64; 2]> = cw
                .outline
                .iter()
                .map(|&[u, v]| [ox + u * cs - v * sn, oy + u * sn + v * cs])
                .collect();
            if polygon.len() > 1 && polygon.first() == polygon.last() {
                polygon.pop();
            }
            if polygon.len() >= 3 {
                out.push(CrosswalkArea {
                    id: cw.id.clone(),
                    road: ri,
                    polygon,
                });
            }
        }
    }
    out
}

pub(crate) fn build_signals(net: &RoadNetwork) -> Vec<SignalInfo> {
    let odr = net.opendrive();
    let mut out = Vec::new();
    for (ri, road) in odr.roads.iter().enumerate() {
        for sig in &road.signals {
            let kind = match sig.kind.as_str() {
                "1000001" => SignalKind::TrafficLight,
                "206" => SignalKind::Stop,
                "205" => SignalKind::Yield,
                _ => continue,
            };
            let rp = ref_point(road, sig.s);
            let [x, y] = rp.offset(sig.t);
            let flip = if sig.orientation == Orientation::Minus {
                std::f64::consts::PI
            } else {
                0.0
            };
            let pose = Pose2 {
                x,
                y,
                yaw: rp.hdg + flip + sig.h_offset,
            };
            let controller = odr
                .controllers
                .iter()
                .position(|c| c.signal_ids.contains(&sig.id));
            let mut governing: Vec<(usize, SignalReference)> = odr
                .roads
                .iter()
                .enumerate()
                .flat_map(|(rj, other)| {
                    other
                        .signal_references
                        .iter()
                        .filter(|r| r.id == sig.id)
                        .map(move |r| (rj, r.clone()))
                })
                .collect();
            if governing.is_empty() && road.junction.is_some() {
                // A signal no reference names, standing on a junction's connecting road, governs
                // the lanes its own validity names there (Town10HD's lights 955 and 956).
                governing.push((
                    ri,
                    SignalReference {
                        id: sig.id.clone(),
                        s: sig.s,
                        t: sig.t,
                        orientation: sig.orientation,
                        validity: sig.validity.clone(),
                    },
                ));
            }
            let mut stops: Vec<StopLine> = Vec::new();
            for (rj, r) in &governing {
                for lane_id in governed_lane_ids(&odr.roads[*rj], r) {
                    let Some(id) = entry_lane(net, *rj, lane_id) else {
                        continue;
                    };
                    if stops.iter().any(|s| s.lane == id) {
                        continue;
                    }
                    let p = net.centerline(id)[0];
                    stops.push(StopLine {
                        lane: id,
                        pose: Pose2 {
                            x: p.x,
                            y: p.y,
                            yaw: p.yaw,
                        },
                        width: p.width,
                    });
                }
            }
            let junction = controller
                .and_then(|c| {
                    odr.junctions
                        .iter()
                        .position(|j| j.controllers.contains(&c))
                })
                .or_else(|| stops.iter().find_map(|s| net.lane(s.lane).junction));
            out.push(SignalInfo {
                id: sig.id.clone(),
                kind,
                name: sig.name.clone(),
                road: ri,
                pose,
                controller,
                junction,
                stops,
            });
        }
    }
    out
}

/// Lane ids named by a reference's validity ranges (all non-centre lanes of the orientation's
/// direction when it has none).
fn governed_lane_ids(road: &crate::model::Road, r: &SignalReference) -> Vec<i32> {
    if r.validity.is_empty() {
        let sec = &road.sections[0];
        let plus = road.rule == crate::model::TrafficRule::Rht;
        return sec
            .left
            .iter()
            .chain(&sec.right)
            .map(|l| l.id)
            .filter(|&id| match r.orientation {
                Orientation::Plus => (id < 0) == plus,
                Orientation::Minus => (id > 0) == plus,
                Orientation::None => true,
            })
            .collect();
    }
    let mut ids = Vec::new();
    for v in &r.validity {
        let (a, b) = (v.from_lane.min(v.to_lane), v.from_lane.max(v.to_lane));
        // Bound the range: a hostile file could name ±2³¹.
        for id in a.max(-1000)..=b.min(1000) {
            if id != 0 && !ids.contains(&id) {
                ids.push(id);
            }
        }
    }
    ids
}

/// The driving lane `lane_id` of road `road` on the section where its traffic enters the road.
fn entry_lane(net: &RoadNetwork, road: usize, lane_id: i32) -> Option<LaneId> {
    let n = net.roads()[road].sections.len();
    let first = net.lane_id(LaneRef {
        road,
        section: 0,
        lane: lane_id,
    })?;
    let section = if net.lane(first).forward { 0 } else { n - 1 };
    let id = net.lane_id(LaneRef {
        road,
        section,
        lane: lane_id,
    })?;
    (net.lane(id).kind == LaneType::Driving).then_some(id)
}

/// Convex hull (counter-clockwise, Andrew's monotone chain) of a point set.
pub(crate) fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Per junction: the convex hull of the borders of its connecting driving lanes.
pub(crate) fn build_junction_areas(net: &RoadNetwork) -> Vec<Vec<[f64; 2]>> {
    let mut pts: Vec<Vec<[f64; 2]>> = vec![Vec::new(); net.junctions().len()];
    for id in net.driving_lanes() {
        if let Some(j) = net.lane(id).junction {
            let (l, r) = net.lane_border_polylines(id);
            pts[j].extend_from_slice(l);
            pts[j].extend_from_slice(r);
        }
    }
    pts.into_iter().map(convex_hull).collect()
}

/// Cumulative arc length of a polyline.
fn cumulative(points: &[[f64; 2]]) -> Vec<f64> {
    let mut d = Vec::with_capacity(points.len());
    let mut acc = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            acc += (p[0] - points[i - 1][0]).hypot(p[1] - points[i - 1][1]);
        }
        d.push(acc);
    }
    d
}

/// The part of a polyline between arc lengths `a < b` (interpolated ends).
fn sub_polyline(points: &[[f64; 2]], cum: &[f64], a: f64, b: f64) -> Vec<[f64; 2]> {
    let at = |d: f64| -> [f64; 2] {
        let i = cum.partition_point(|&c| c <= d).clamp(1, points.len() - 1);
        let (p, q) = (points[i - 1], points[i]);
        let span = cum[i] - cum[i - 1];
        let u = if span > 0.0 {
            ((d - cum[i - 1]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        [p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])]
    };
    let mut out = vec![at(a)];
    for (i, &c) in cum.iter().enumerate() {
        if c > a && c < b {
            out.push(points[i]);
        }
    }
    out.push(at(b));
    out
}

/// Shifts a polyline sideways by `d` (positive to its left), using per-vertex normals.
fn shift(points: &[[f64; 2]], d: f64) -> Vec<[f64; 2]> {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i.saturating_sub(1)], points[(i + 1).min(n - 1)]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = dx.hypot(dy);
            if len > 0.0 {
                [points[i][0] - d * dy / len, points[i][1] + d * dx / len]
            } else {
                points[i]
            }
        })
        .collect()
}

/// The lines a mark type paints: (lateral offset in units of the mark width, dashed), left first
/// (larger t). For mixed types the first word is the left line: `solid broken` = solid left.
fn mark_lines(kind: RoadMarkType) -> &'static [(f64, bool)] {
    match kind {
        RoadMarkType::Solid | RoadMarkType::Curb => &[(0.0, false)],
        RoadMarkType::Broken | RoadMarkType::BottsDots => &[(0.0, true)],
        RoadMarkType::SolidSolid => &[(1.0, false), (-1.0, false)],
        RoadMarkType::SolidBroken => &[(1.0, false), (-1.0, true)],
        RoadMarkType::BrokenSolid => &[(1.0, true), (-1.0, false)],
        RoadMarkType::BrokenBroken => &[(1.0, true), (-1.0, true)],
        RoadMarkType::None | RoadMarkType::Grass | RoadMarkType::Other => &[],
    }
}

/// A border polyline with the lane carrying it (`None`: centre lane) and its road-mark records.
type MarkedBorder<'a> = (Option<LaneId>, &'a [crate::model::RoadMark], &'a [[f64; 2]]);

pub(crate) fn build_marks(net: &RoadNetwork) -> Vec<MarkLine> {
    let mut out = Vec::new();
    for (ri, road) in net.roads().iter().enumerate() {
        for (k, sec) in road.sections.iter().enumerate() {
            let (s0, s1) = road.section_range(k);
            // Every lane's outer border, and the centre lane's mark on the lane offset line.
            let mut borders: Vec<MarkedBorder> = Vec::new();
            for lane in sec.left.iter().chain(&sec.right) {
                let Some(id) = net.lane_id(LaneRef {
                    road: ri,
                    section: k,
                    lane: lane.id,
                }) else {
                    continue;
                };
                let (l, r) = net.lane_border_polylines(id);
                borders.push((Some(id), &lane.road_marks, if lane.id > 0 { l } else { r }));
            }
            if let Some(c) = &sec.center {
                let inner = net
                    .lane_id(LaneRef {
                        road: ri,
                        section: k,
                        lane: 1,
                    })
                    .map(|id| net.lane_border_polylines(id).1)
                    .or_else(|| {
                        net.lane_id(LaneRef {
                            road: ri,
                            section: k,
                            lane: -1,
                        })
                        .map(|id| net.lane_border_polylines(id).0)
                    });
                if let Some(line) = inner {
                    borders.push((None, &c.road_marks, line));
                }
            }
            for (lane, marks, line) in borders {
                if line.len() < 2 {
                    continue;
                }
                let cum = cumulative(line);
                // Samples are uniform in s, so s maps linearly to the sample index.
                let n = (line.len() - 1) as f64;
                let dist_at = |s: f64| {
                    let f = if s1 > s0 {
                        ((s - s0) / (s1 - s0) * n).clamp(0.0, n)
                    } else {
                        0.0
                    };
                    let i = (f.floor() as usize).min(line.len() - 2);
                    cum[i] + (f - i as f64) * (cum[i + 1] - cum[i])
                };
                for (m_i, m) in marks.iter().enumerate() {
                    let a = dist_at(s0 + m.s_offset);
                    let b = marks
                        .get(m_i + 1)
                        .map_or(cum[cum.len() - 1], |nm| dist_at(s0 + nm.s_offset));
                    if b - a < 1e-6 {
                        continue;
                    }
                    let width = m.width.filter(|w| *w > 0.0).unwrap_or(DEFAULT_MARK_WIDTH);
                    let piece = sub_polyline(line, &cum, a, b);
                    for &(off, dashed) in mark_lines(m.kind) {
                        let base = if off == 0.0 {
                            piece.clone()
                        } else {
                            shift(&piece, off * width)
                        };
                        let mut push = |points: Vec<[f64; 2]>, dashed: bool| {
                            out.push(MarkLine {
                                kind: m.kind,
                                color: m.color,
                                width,
                                dashed,
                                lane,
                                road: ri,
                                junction: road.junction,
                                points,
                            })
                        };
                        if !dashed {
                            push(base, false);
                            continue;
                        }
                        let pattern = m
                            .lines
                            .first()
                            .filter(|l| l.length > 0.0)
                            .copied()
                            .unwrap_or(RoadMarkLine {
                                length: DEFAULT_DASH,
                                space: DEFAULT_GAP,
                                t_offset: 0.0,
                                s_offset: 0.0,
                                width: None,
                            });
                        let bc = cumulative(&base);
                        let total = bc[bc.len() - 1];
                        let period = pattern.length + pattern.space.max(0.0);
                        let mut d = pattern.s_offset.clamp(0.0, total);
                        while d < total {
                            let e = (d + pattern.length).min(total);
                            if e - d > 1e-3 {
                                push(sub_polyline(&base, &bc, d, e), true);
                            }
                            d += period;
                        }
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_inner_points() {
        let h = convex_hull(vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [0.5, 0.5],
            [0.2, 0.9],
        ]);
        assert_eq!(h.len(), 4);
        let area: f64 = (0..h.len())
            .map(|i| {
                let (a, b) = (h[i], h[(i + 1) % h.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            / 2.0;
        assert!((area - 1.0).abs() < 1e-12, "ccw area {area}");
    }

    #[test]
    fn sub_polyline_and_shift() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];
        let cum = cumulative(&pts);
        let s = sub_polyline(&pts, &cum, 0.5, 2.25);
        assert_eq!(s, vec![[0.5, 0.0], [1.0, 0.0], [2.0, 0.0], [2.25, 0.0]]);
        let up = shift(&s, 0.2);
        assert!(up.iter().all(|p| (p[1] - 0.2).abs() < 1e-12));
    }
}
