//! OpenDRIVE XML → [`OpenDrive`], on `roxmltree`.
//!
//! The parser is strict about what Tarmac uses (geometry, lanes, links, signals, controllers,
//! crosswalks) and ignores every other element. Every failure is a [`MapError`] naming the file,
//! the line and the element; nothing here panics on any input.

use std::collections::HashMap;

use roxmltree::{Document, Node};

use crate::error::MapError;
use crate::model::*;

/// How far (m) a `<laneSection>`'s `s` may lie outside its road's `[0, length]` (rounding in
/// exported files); anything further is an error naming the section.
const SECTION_SLACK: f64 = 1.0;

/// Upper bound on a road's length (m). Longer roads are rejected as implausible: a single CARLA
/// road is at most a few hundred metres, and the bound keeps sampling finite on hostile input.
pub const MAX_ROAD_LENGTH: f64 = 100_000.0;

/// Largest magnitude accepted for any number in the file. Real maps stay far below it (world
/// coordinates of a few km, small polynomial coefficients); the bound keeps every derived
/// quantity finite.
pub const MAX_ABS_VALUE: f64 = 1e9;

/// Parses raw file bytes. `file` is the name used in error messages.
pub fn parse_bytes(bytes: &[u8], file: &str) -> Result<OpenDrive, MapError> {
    let text = std::str::from_utf8(bytes).map_err(|e| MapError::NotUtf8 {
        file: file.to_string(),
        offset: e.valid_up_to(),
    })?;
    parse_str(text, file)
}

/// Parses OpenDRIVE text. `file` is the name used in error messages.
pub fn parse_str(text: &str, file: &str) -> Result<OpenDrive, MapError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim().is_empty() {
        return Err(MapError::Empty {
            file: file.to_string(),
        });
    }
    let doc = Document::parse(text).map_err(|e| {
        let pos = e.pos();
        MapError::Xml {
            file: file.to_string(),
            line: pos.row,
            column: pos.col,
            message: e.to_string(),
        }
    })?;
    Parser { file, doc: &doc }.run()
}

struct Parser<'a, 'input> {
    file: &'a str,
    doc: &'a Document<'input>,
}

/// Lookup tables built before the main pass, so links can be resolved to indices.
struct Ids<'i> {
    roads: HashMap<&'i str, usize>,
    junctions: HashMap<&'i str, usize>,
    controllers: HashMap<&'i str, usize>,
}

fn children<'a, 'i>(node: Node<'a, 'i>, tag: &'a str) -> impl Iterator<Item = Node<'a, 'i>> + 'a {
    node.children().filter(move |c| c.has_tag_name(tag))
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|c| c.has_tag_name(tag))
}

impl<'a, 'input> Parser<'a, 'input> {
    fn err(&self, node: Node, place: &str, message: impl Into<String>) -> MapError {
        let pos = self.doc.text_pos_at(node.range().start);
        MapError::Invalid {
            file: self.file.to_string(),
            line: pos.row,
            element: place.to_string(),
            message: message.into(),
        }
    }

    fn attr<'n>(
        &self,
        node: Node<'n, 'input>,
        place: &str,
        name: &str,
    ) -> Result<&'n str, MapError> {
        node.attribute(name)
            .ok_or_else(|| self.err(node, place, format!("missing attribute '{name}'")))
    }

    fn num(&self, node: Node, place: &str, name: &str) -> Result<f64, MapError> {
        let raw = self.attr(node, place, name)?;
        self.to_num(node, place, name, raw)
    }

    fn opt_num(&self, node: Node, place: &str, name: &str) -> Result<Option<f64>, MapError> {
        match node.attribute(name) {
            None => Ok(None),
            Some(raw) if raw.trim().is_empty() => Ok(None),
            Some(raw) => self.to_num(node, place, name, raw).map(Some),
        }
    }

    fn num_or(&self, node: Node, place: &str, name: &str, default: f64) -> Result<f64, MapError> {
        Ok(self.opt_num(node, place, name)?.unwrap_or(default))
    }

    fn to_num(&self, node: Node, place: &str, name: &str, raw: &str) -> Result<f64, MapError> {
        match raw.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v.abs() <= MAX_ABS_VALUE => Ok(v),
            Ok(v) if v.is_finite() => Err(self.err(
                node,
                place,
                format!(
                    "attribute '{name}' is out of range (|value| > {MAX_ABS_VALUE:e}): '{raw}'"
                ),
            )),
            _ => Err(self.err(
                node,
                place,
                format!("attribute '{name}' is not a finite number: '{raw}'"),
            )),
        }
    }

    fn int(&self, node: Node, place: &str, name: &str) -> Result<i32, MapError> {
        let raw = self.attr(node, place, name)?;
        raw.trim().parse::<i32>().map_err(|_| {
            self.err(
                node,
                place,
                format!("attribute '{name}' is not an integer: '{raw}'"),
            )
        })
    }

    fn poly3(&self, node: Node, place: &str, s_name: &str) -> Result<Poly3, MapError> {
        Ok(Poly3 {
            s: self.num(node, place, s_name)?,
            a: self.num(node, place, "a")?,
            b: self.num(node, place, "b")?,
            c: self.num(node, place, "c")?,
            d: self.num(node, place, "d")?,
        })
    }

    fn contact(
        &self,
        node: Node,
        place: &str,
        name: &str,
    ) -> Result<Option<ContactPoint>, MapError> {
        match node.attribute(name) {
            None => Ok(None),
            Some("start") => Ok(Some(ContactPoint::Start)),
            Some("end") => Ok(Some(ContactPoint::End)),
            Some(other) => Err(self.err(
                node,
                place,
                format!("attribute '{name}' must be 'start' or 'end', not '{other}'"),
            )),
        }
    }

    fn orientation(&self, node: Node, place: &str) -> Result<Orientation, MapError> {
        match node.attribute("orientation").map(str::trim) {
            None | Some("none") | Some("") => Ok(Orientation::None),
            Some("+") => Ok(Orientation::Plus),
            Some("-") => Ok(Orientation::Minus),
            Some(o) => Err(self.err(
                node,
                place,
                format!("attribute 'orientation' must be '+', '-' or 'none', not '{o}'"),
            )),
        }
    }

    fn run(&self) -> Result<OpenDrive, MapError> {
        let root = self.doc.root_element();
        if !root.has_tag_name("OpenDRIVE") {
            return Err(self.err(
                root,
                &format!("<{}>", root.tag_name().name()),
                "the root element must be <OpenDRIVE>",
            ));
        }
        let mut ids = Ids {
            roads: HashMap::new(),
            junctions: HashMap::new(),
            controllers: HashMap::new(),
        };
        for (tag, map) in [
            ("road", &mut ids.roads),
            ("junction", &mut ids.junctions),
            ("controller", &mut ids.controllers),
        ] {
            for node in children(root, tag) {
                let place = format!("<{tag}>");
                let id = self.attr(node, &place, "id")?;
                if map.insert(id, map.len()).is_some() {
                    return Err(self.err(
                        node,
                        &format!("<{tag}> {id}"),
                        format!("duplicate {tag} id '{id}'"),
                    ));
                }
            }
        }
        // Without a header or a road, this is not a road network (an empty `<OpenDRIVE/>` used to
        // load as one with nothing on it).
        let header = match child(root, "header") {
            Some(h) => self.header(h)?,
            None => return Err(self.err(root, "<OpenDRIVE>", "missing <header>")),
        };
        if children(root, "road").next().is_none() {
            return Err(self.err(
                root,
                "<OpenDRIVE>",
                "no <road>: the file holds no road network",
            ));
        }
        let controllers = children(root, "controller")
            .map(|n| self.controller(n))
            .collect::<Result<Vec<_>, _>>()?;
        let roads = children(root, "road")
            .map(|n| self.road(n, &ids))
            .collect::<Result<Vec<_>, _>>()?;
        let junctions = children(root, "junction")
            .map(|n| self.junction(n, &ids))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(OpenDrive {
            header,
            roads,
            junctions,
            controllers,
        })
    }

    fn header(&self, n: Node) -> Result<Header, MapError> {
        let p = "<header>";
        let rev = |name: &str| -> Result<u32, MapError> {
            match n.attribute(name) {
                None => Ok(0),
                Some(raw) => raw.trim().parse().map_err(|_| {
                    self.err(
                        n,
                        p,
                        format!("attribute '{name}' is not an integer: '{raw}'"),
                    )
                }),
            }
        };
        Ok(Header {
            rev_major: rev("revMajor")?,
            rev_minor: rev("revMinor")?,
            name: n.attribute("name").unwrap_or_default().to_string(),
            vendor: n.attribute("vendor").unwrap_or_default().to_string(),
            date: n.attribute("date").unwrap_or_default().to_string(),
            north: self.num_or(n, p, "north", 0.0)?,
            south: self.num_or(n, p, "south", 0.0)?,
            east: self.num_or(n, p, "east", 0.0)?,
            west: self.num_or(n, p, "west", 0.0)?,
        })
    }

    fn controller(&self, n: Node) -> Result<Controller, MapError> {
        let id = self.attr(n, "<controller>", "id")?.to_string();
        let place = format!("<controller> {id}");
        let sequence = match n.attribute("sequence") {
            None => None,
            Some(raw) => Some(raw.trim().parse().map_err(|_| {
                self.err(
                    n,
                    &place,
                    format!("attribute 'sequence' is not an integer: '{raw}'"),
                )
            })?),
        };
        let mut signal_ids: Vec<String> = Vec::new();
        for c in children(n, "control") {
            let sid = self.attr(c, &format!("<control> in controller {id}"), "signalId")?;
            if !signal_ids.iter().any(|s| s == sid) {
                signal_ids.push(sid.to_string());
            }
        }
        Ok(Controller {
            name: n.attribute("name").unwrap_or_default().to_string(),
            id,
            sequence,
            signal_ids,
        })
    }

    fn link(&self, n: Node, place: &str, ids: &Ids) -> Result<LinkTarget, MapError> {
        let kind = self.attr(n, place, "elementType")?;
        let target = self.attr(n, place, "elementId")?;
        match kind {
            "road" => {
                let road = *ids.roads.get(target).ok_or_else(|| {
                    self.err(
                        n,
                        place,
                        format!("links to road '{target}', which does not exist"),
                    )
                })?;
                Ok(LinkTarget::Road {
                    road,
                    contact: self.contact(n, place, "contactPoint")?,
                })
            }
            "junction" => {
                let j = *ids.junctions.get(target).ok_or_else(|| {
                    self.err(
                        n,
                        place,
                        format!("links to junction '{target}', which does not exist"),
                    )
                })?;
                Ok(LinkTarget::Junction(j))
            }
            other => Err(self.err(
                n,
                place,
                format!("attribute 'elementType' must be 'road' or 'junction', not '{other}'"),
            )),
        }
    }

    fn road(&self, n: Node, ids: &Ids) -> Result<Road, MapError> {
        let id = self.attr(n, "<road>", "id")?.to_string();
        let rp = format!("<road> {id}");
        let length = self.num(n, &rp, "length")?;
        if !(0.0..=MAX_ROAD_LENGTH).contains(&length) {
            return Err(self.err(
                n,
                &rp,
                format!("length {length} is outside [0, {MAX_ROAD_LENGTH}] m"),
            ));
        }
        let junction = match n.attribute("junction").map(str::trim) {
            None | Some("-1") | Some("") => None,
            Some(j) => Some(*ids.junctions.get(j).ok_or_else(|| {
                self.err(
                    n,
                    &rp,
                    format!("belongs to junction '{j}', which does not exist"),
                )
            })?),
        };
        let rule = match n.attribute("rule") {
            Some("LHT") => TrafficRule::Lht,
            _ => TrafficRule::Rht,
        };
        let (mut predecessor, mut successor) = (None, None);
        if let Some(link) = child(n, "link") {
            if let Some(p) = child(link, "predecessor") {
                predecessor = Some(self.link(p, &format!("<predecessor> in road {id}"), ids)?);
            }
            if let Some(s) = child(link, "successor") {
                successor = Some(self.link(s, &format!("<successor> in road {id}"), ids)?);
            }
        }
        let plan = child(n, "planView").ok_or_else(|| self.err(n, &rp, "missing <planView>"))?;
        let geometries = children(plan, "geometry")
            .map(|g| self.geometry(g, &id))
            .collect::<Result<Vec<_>, _>>()?;
        if geometries.is_empty() {
            return Err(self.err(plan, &format!("<planView> in road {id}"), "no <geometry>"));
        }
        check_sorted(geometries.iter().map(|g| g.s)).map_err(|i| {
            let node = children(plan, "geometry").nth(i).unwrap_or(plan);
            self.err(
                node,
                &format!("<geometry> in road {id}"),
                "geometries are not sorted by s",
            )
        })?;
        let mut elevation = Vec::new();
        if let Some(ep) = child(n, "elevationProfile") {
            for e in children(ep, "elevation") {
                elevation.push(self.poly3(e, &format!("<elevation> in road {id}"), "s")?);
            }
        }
        let lanes = child(n, "lanes").ok_or_else(|| self.err(n, &rp, "missing <lanes>"))?;
        let mut lane_offsets = Vec::new();
        for o in children(lanes, "laneOffset") {
            lane_offsets.push(self.poly3(o, &format!("<laneOffset> in road {id}"), "s")?);
        }
        sort_records(&mut lane_offsets);
        let sections = children(lanes, "laneSection")
            .map(|s| self.section(s, &id))
            .collect::<Result<Vec<_>, _>>()?;
        if sections.is_empty() {
            return Err(self.err(lanes, &format!("<lanes> in road {id}"), "no <laneSection>"));
        }
        // A section starting off the road (`s = -1e9`) would be sampled over its whole made-up
        // length and end as "network too large" with no place named; say where it is instead.
        if let Some(i) = sections
            .iter()
            .position(|sec| !(-SECTION_SLACK..=length + SECTION_SLACK).contains(&sec.s))
        {
            let node = children(lanes, "laneSection").nth(i).unwrap_or(lanes);
            return Err(self.err(
                node,
                &format!("<laneSection> in road {id}"),
                format!(
                    "attribute 's' = {} is outside the road's length, [0, {length}] m",
                    sections[i].s
                ),
            ));
        }
        check_sorted(sections.iter().map(|s| s.s)).map_err(|i| {
            let node = children(lanes, "laneSection").nth(i).unwrap_or(lanes);
            self.err(
                node,
                &format!("<laneSection> in road {id}"),
                "lane sections are not sorted by s",
            )
        })?;
        let mut signals = Vec::new();
        let mut signal_references = Vec::new();
        if let Some(sig) = child(n, "signals") {
            for s in children(sig, "signal") {
                signals.push(self.signal(s, &id)?);
            }
            for r in children(sig, "signalReference") {
                signal_references.push(self.signal_reference(r, &id)?);
            }
        }
        let mut crosswalks = Vec::new();
        if let Some(objs) = child(n, "objects") {
            for o in children(objs, "object").filter(|o| o.attribute("type") == Some("crosswalk")) {
                crosswalks.push(self.crosswalk(o, &id)?);
            }
        }
        Ok(Road {
            name: n.attribute("name").unwrap_or_default().to_string(),
            id,
            length,
            junction,
            predecessor,
            successor,
            rule,
            geometries,
            elevation,
            lane_offsets,
            sections,
            signals,
            signal_references,
            crosswalks,
        })
    }

    fn geometry(&self, g: Node, road: &str) -> Result<Geometry, MapError> {
        let p = format!("<geometry> in road {road}");
        let length = self.num(g, &p, "length")?;
        if !(0.0..=MAX_ROAD_LENGTH).contains(&length) {
            return Err(self.err(
                g,
                &p,
                format!("length {length} is outside [0, {MAX_ROAD_LENGTH}] m"),
            ));
        }
        let shape = g.children().find(|c| c.is_element()).ok_or_else(|| {
            self.err(
                g,
                &p,
                "no shape element (line, arc, spiral, poly3, paramPoly3)",
            )
        })?;
        let sp = format!("<{}> in road {road}", shape.tag_name().name());
        let kind = match shape.tag_name().name() {
            "line" => GeometryKind::Line,
            "arc" => GeometryKind::Arc {
                curvature: self.num(shape, &sp, "curvature")?,
            },
            "spiral" => GeometryKind::Spiral {
                curv_start: self.num(shape, &sp, "curvStart")?,
                curv_end: self.num(shape, &sp, "curvEnd")?,
            },
            "poly3" => GeometryKind::Poly3 {
                a: self.num(shape, &sp, "a")?,
                b: self.num(shape, &sp, "b")?,
                c: self.num(shape, &sp, "c")?,
                d: self.num(shape, &sp, "d")?,
            },
            "paramPoly3" => {
                let mut u = [0.0; 4];
                let mut v = [0.0; 4];
                for (i, k) in ["a", "b", "c", "d"].iter().enumerate() {
                    u[i] = self.num(shape, &sp, &format!("{k}U"))?;
                    v[i] = self.num(shape, &sp, &format!("{k}V"))?;
                }
                let p_range = match shape.attribute("pRange") {
                    None | Some("normalized") => PRange::Normalized,
                    Some("arcLength") => PRange::ArcLength,
                    Some(o) => {
                        return Err(self.err(
                            shape,
                            &sp,
                            format!(
                                "attribute 'pRange' must be 'arcLength' or 'normalized', not '{o}'"
                            ),
                        ));
                    }
                };
                GeometryKind::ParamPoly3 { u, v, p_range }
            }
            other => return Err(self.err(shape, &p, format!("unknown geometry type <{other}>"))),
        };
        Ok(Geometry {
            s: self.num(g, &p, "s")?,
            x: self.num(g, &p, "x")?,
            y: self.num(g, &p, "y")?,
            hdg: self.num(g, &p, "hdg")?,
            length,
            kind,
        })
    }

    fn section(&self, n: Node, road: &str) -> Result<LaneSection, MapError> {
        let p = format!("<laneSection> in road {road}");
        let s = self.num(n, &p, "s")?;
        let single_side = matches!(n.attribute("singleSide"), Some("true") | Some("1"));
        let mut left = Vec::new();
        let mut right = Vec::new();
        let mut center = None;
        for (side, out) in [("left", &mut left), ("right", &mut right)] {
            if let Some(sn) = child(n, side) {
                for l in children(sn, "lane") {
                    out.push(self.lane(l, road)?);
                }
            }
        }
        if let Some(c) = child(n, "center")
            && let Some(l) = child(c, "lane")
        {
            center = Some(self.lane(l, road)?);
        }
        left.sort_by_key(|l| l.id);
        right.sort_by_key(|l| -l.id);
        // Ids must be exactly 1..=n on the left and -1..=-n on the right, so lanes can be indexed.
        let sides: [(&[Lane], i32); 2] = [(&left, 1), (&right, -1)];
        for (lanes, sign) in sides {
            for (k, lane) in lanes.iter().enumerate() {
                let want = sign * (k as i32 + 1);
                if lane.id != want {
                    let node = children(n, "left")
                        .chain(children(n, "right"))
                        .flat_map(|side| children(side, "lane"))
                        .find(|l| {
                            l.attribute("id").and_then(|v| v.trim().parse::<i32>().ok())
                                == Some(lane.id)
                        })
                        .unwrap_or(n);
                    return Err(self.err(
                        node,
                        &format!("<lane> {} in road {road}", lane.id),
                        format!(
                            "lane ids on the {} must be {}: expected {want}",
                            if sign > 0 { "left" } else { "right" },
                            if sign > 0 {
                                "1, 2, 3, ..."
                            } else {
                                "-1, -2, -3, ..."
                            }
                        ),
                    ));
                }
            }
        }
        if let Some(c) = &center
            && c.id != 0
        {
            return Err(self.err(
                n,
                &p,
                format!("the centre lane must have id 0, not {}", c.id),
            ));
        }
        Ok(LaneSection {
            s,
            single_side,
            left,
            center,
            right,
        })
    }

    fn lane(&self, n: Node, road: &str) -> Result<Lane, MapError> {
        let id = self.int(n, &format!("<lane> in road {road}"), "id")?;
        let kind = LaneType::from_attr(n.attribute("type").unwrap_or("none"));
        let level = matches!(n.attribute("level"), Some("true") | Some("1"));
        let mut widths = Vec::new();
        for w in children(n, "width") {
            widths.push(self.poly3(
                w,
                &format!("<width> in lane {id} of road {road}"),
                "sOffset",
            )?);
        }
        let mut borders = Vec::new();
        for b in children(n, "border") {
            borders.push(self.poly3(
                b,
                &format!("<border> in lane {id} of road {road}"),
                "sOffset",
            )?);
        }
        sort_records(&mut widths);
        sort_records(&mut borders);
        let mut road_marks = Vec::new();
        for m in children(n, "roadMark") {
            road_marks.push(self.road_mark(m, id, road)?);
        }
        road_marks.sort_by(|a, b| a.s_offset.total_cmp(&b.s_offset));
        let (mut predecessor, mut successor) = (None, None);
        if let Some(link) = child(n, "link") {
            if let Some(pn) = child(link, "predecessor") {
                predecessor = Some(self.int(
                    pn,
                    &format!("<predecessor> in lane {id} of road {road}"),
                    "id",
                )?);
            }
            if let Some(sn) = child(link, "successor") {
                successor = Some(self.int(
                    sn,
                    &format!("<successor> in lane {id} of road {road}"),
                    "id",
                )?);
            }
        }
        Ok(Lane {
            id,
            kind,
            level,
            widths,
            borders,
            road_marks,
            predecessor,
            successor,
        })
    }

    fn road_mark(&self, m: Node, lane: i32, road: &str) -> Result<RoadMark, MapError> {
        let p = format!("<roadMark> in lane {lane} of road {road}");
        let color = match m.attribute("color") {
            None | Some("standard") | Some("white") => RoadMarkColor::White,
            Some("yellow") => RoadMarkColor::Yellow,
            Some(_) => RoadMarkColor::Other,
        };
        let lane_change = match m.attribute("laneChange") {
            None => None,
            Some("increase") => Some(LaneChange::Increase),
            Some("decrease") => Some(LaneChange::Decrease),
            Some("both") => Some(LaneChange::Both),
            Some("none") => Some(LaneChange::None),
            Some(o) => {
                return Err(self.err(
                    m,
                    &p,
                    format!(
                        "attribute 'laneChange' must be increase, decrease, both or none, not '{o}'"
                    ),
                ));
            }
        };
        let mut lines = Vec::new();
        if let Some(t) = child(m, "type") {
            for l in children(t, "line") {
                let lp = format!("<line> in a road mark of lane {lane} of road {road}");
                lines.push(RoadMarkLine {
                    length: self.num_or(l, &lp, "length", 0.0)?.max(0.0),
                    space: self.num_or(l, &lp, "space", 0.0)?.max(0.0),
                    t_offset: self.num_or(l, &lp, "tOffset", 0.0)?,
                    s_offset: self.num_or(l, &lp, "sOffset", 0.0)?,
                    width: self.opt_num(l, &lp, "width")?,
                });
            }
        }
        Ok(RoadMark {
            s_offset: self.num(m, &p, "sOffset")?,
            kind: RoadMarkType::from_attr(m.attribute("type").unwrap_or("none")),
            weight: m.attribute("weight").map(str::to_string),
            color,
            width: self.opt_num(m, &p, "width")?,
            lane_change,
            lines,
        })
    }

    fn validity(&self, n: Node, place: &str) -> Result<Vec<Validity>, MapError> {
        children(n, "validity")
            .map(|v| {
                Ok(Validity {
                    from_lane: self.int(v, place, "fromLane")?,
                    to_lane: self.int(v, place, "toLane")?,
                })
            })
            .collect()
    }

    fn signal(&self, n: Node, road: &str) -> Result<Signal, MapError> {
        let id = self
            .attr(n, &format!("<signal> in road {road}"), "id")?
            .to_string();
        let p = format!("<signal> {id} in road {road}");
        Ok(Signal {
            name: n.attribute("name").unwrap_or_default().to_string(),
            kind: n.attribute("type").unwrap_or("-1").to_string(),
            subtype: n.attribute("subtype").unwrap_or("-1").to_string(),
            s: self.num(n, &p, "s")?,
            t: self.num(n, &p, "t")?,
            z_offset: self.num_or(n, &p, "zOffset", 0.0)?,
            h_offset: self.num_or(n, &p, "hOffset", 0.0)?,
            orientation: self.orientation(n, &p)?,
            dynamic: n.attribute("dynamic") == Some("yes"),
            validity: self.validity(n, &format!("<validity> in signal {id} of road {road}"))?,
            id,
        })
    }

    fn signal_reference(&self, n: Node, road: &str) -> Result<SignalReference, MapError> {
        let p = format!("<signalReference> in road {road}");
        Ok(SignalReference {
            id: self.attr(n, &p, "id")?.to_string(),
            s: self.num(n, &p, "s")?,
            t: self.num(n, &p, "t")?,
            orientation: self.orientation(n, &p)?,
            validity: self.validity(
                n,
                &format!("<validity> in a signalReference of road {road}"),
            )?,
        })
    }

    fn crosswalk(&self, n: Node, road: &str) -> Result<Crosswalk, MapError> {
        let id = self
            .attr(n, &format!("<object> in road {road}"), "id")?
            .to_string();
        let p = format!("<object> {id} in road {road}");
        let mut outline = Vec::new();
        if let Some(o) = child(n, "outline") {
            for c in children(o, "cornerLocal") {
                let cp = format!("<cornerLocal> in object {id} of road {road}");
                outline.push([self.num(c, &cp, "u")?, self.num(c, &cp, "v")?]);
            }
        }
        Ok(Crosswalk {
            name: n.attribute("name").unwrap_or_default().to_string(),
            s: self.num(n, &p, "s")?,
            t: self.num(n, &p, "t")?,
            hdg: self.num_or(n, &p, "hdg", 0.0)?,
            outline,
            id,
        })
    }

    fn junction(&self, n: Node, ids: &Ids) -> Result<Junction, MapError> {
        let id = self.attr(n, "<junction>", "id")?.to_string();
        let mut connections = Vec::new();
        for c in children(n, "connection") {
            let p = format!("<connection> in junction {id}");
            let road_ref = |name: &str| -> Result<usize, MapError> {
                let r = self.attr(c, &p, name)?;
                ids.roads.get(r).copied().ok_or_else(|| {
                    self.err(
                        c,
                        &p,
                        format!("attribute '{name}' names road '{r}', which does not exist"),
                    )
                })
            };
            let incoming_road = road_ref("incomingRoad")?;
            let connecting_road = road_ref("connectingRoad")?;
            let contact_point = self
                .contact(c, &p, "contactPoint")?
                .ok_or_else(|| self.err(c, &p, "missing attribute 'contactPoint'"))?;
            let mut lane_links = Vec::new();
            for l in children(c, "laneLink") {
                let lp = format!("<laneLink> in junction {id}");
                lane_links.push((self.int(l, &lp, "from")?, self.int(l, &lp, "to")?));
            }
            connections.push(Connection {
                id: c.attribute("id").unwrap_or_default().to_string(),
                incoming_road,
                connecting_road,
                contact_point,
                lane_links,
            });
        }
        let mut controllers = Vec::new();
        for c in children(n, "controller") {
            let p = format!("<controller> in junction {id}");
            let cid = self.attr(c, &p, "id")?;
            let k = *ids.controllers.get(cid).ok_or_else(|| {
                self.err(
                    c,
                    &p,
                    format!("names controller '{cid}', which does not exist"),
                )
            })?;
            controllers.push(k);
        }
        Ok(Junction {
            name: n.attribute("name").unwrap_or_default().to_string(),
            id,
            connections,
            controllers,
        })
    }
}

/// Ok if non-decreasing; else the index of the first element out of order.
fn check_sorted(values: impl Iterator<Item = f64>) -> Result<(), usize> {
    let mut prev = f64::NEG_INFINITY;
    for (i, v) in values.enumerate() {
        if v < prev {
            return Err(i);
        }
        prev = v;
    }
    Ok(())
}

fn sort_records(records: &mut [Poly3]) {
    records.sort_by(|a, b| a.s.total_cmp(&b.s));
}
