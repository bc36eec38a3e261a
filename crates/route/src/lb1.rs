//! CARLA Leaderboard 1.0 route files: `<routes><route id town><waypoint x y z pitch roll yaw/>…`.
//!
//! The files are in CARLA's left-handed frame; loading converts every waypoint to the world
//! (OpenDRIVE) frame, `x = x_carla`, `y = −y_carla`, `yaw = −yaw_carla_deg` in radians (SPEC §1),
//! and writing converts back. Each route expands into a dense [`Route`] by planning between
//! consecutive waypoints ([`RouteSpec::plan`]).

use std::path::Path;

use crate::astar::PlanOptions;
use crate::error::RouteError;
use crate::graph::RoutePlanner;
use crate::route::{Route, SNAP_SLACK};

/// The towns a route file may name (the CARLA towns the project bundles).
pub const SUPPORTED_TOWNS: [&str; 8] = [
    "Town01", "Town02", "Town03", "Town04", "Town05", "Town06", "Town07", "Town10HD",
];

/// One `<waypoint>` of a route file, converted to the world frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FileWaypoint {
    /// World x (m) = CARLA x.
    pub x: f64,
    /// World y (m) = −CARLA y.
    pub y: f64,
    /// Height (m).
    pub z: f64,
    /// World yaw (rad, CCW) = −CARLA yaw (degrees, clockwise).
    pub yaw: f64,
    /// CARLA pitch (degrees), kept for writing the file back.
    pub pitch: f64,
    /// CARLA roll (degrees), kept for writing the file back.
    pub roll: f64,
    /// 1-based line of the element in its file (0 for waypoints not read from a file).
    pub line: u32,
}

impl FileWaypoint {
    /// A waypoint from a world pose (pitch, roll and z zero), e.g. for exporting a planned route.
    pub fn from_world(x: f64, y: f64, yaw: f64) -> FileWaypoint {
        FileWaypoint {
            x,
            y,
            z: 0.0,
            yaw,
            pitch: 0.0,
            roll: 0.0,
            line: 0,
        }
    }

    /// The pose in CARLA coordinates: `(x, y, yaw_degrees)`.
    pub fn to_carla(&self) -> (f64, f64, f64) {
        (self.x, -self.y, -self.yaw.to_degrees())
    }
}

/// One `<route>` of a file.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RouteSpec {
    /// The route's `id` attribute.
    pub id: String,
    /// The route's `town` attribute (one of [`SUPPORTED_TOWNS`]).
    pub town: String,
    /// The waypoints, in order, world frame.
    pub waypoints: Vec<FileWaypoint>,
    /// Attributes of the optional `<weather>` element, in file order.
    pub weather: Option<Vec<(String, String)>>,
    /// File the route was read from (empty when built in memory).
    pub file: String,
    /// 1-based line of the `<route>` element (0 when built in memory).
    pub line: u32,
}

impl RouteSpec {
    /// A route spec from a planned route, with the route's sparse targets as waypoints (what a
    /// Leaderboard file holds: key points that planning expands again).
    pub fn from_route(id: &str, town: &str, route: &Route) -> RouteSpec {
        RouteSpec {
            id: id.to_string(),
            town: town.to_string(),
            waypoints: route
                .targets
                .iter()
                .map(|t| FileWaypoint::from_world(t.x, t.y, t.yaw))
                .collect(),
            weather: None,
            file: String::new(),
            line: 0,
        }
    }

    /// Plans the dense route through the waypoints. Like CARLA's own route interpolation, the
    /// waypoints' yaw is not used for snapping (several files' yaws are wrong), and lane changes
    /// across solid lines are allowed at a high cost ([`PlanOptions::ROUTE_FILE`]). Errors name
    /// the file, the line and the waypoint that could not be placed or reached.
    pub fn plan(&self, planner: &RoutePlanner) -> Result<Route, RouteError> {
        if self.waypoints.len() < 2 {
            return Err(RouteError::File {
                file: self.file.clone(),
                line: self.line,
                what: format!(
                    "<route id=\"{}\"> needs at least two <waypoint>s, has {}",
                    self.id,
                    self.waypoints.len()
                ),
            });
        }
        let wrap = |index: usize, source: RouteError| RouteError::Waypoint {
            file: self.file.clone(),
            line: self.waypoints[index].line,
            route: self.id.clone(),
            index,
            cause: Box::new(source),
        };
        let cands = self
            .waypoints
            .iter()
            .enumerate()
            .map(|(i, w)| {
                planner
                    .snap_candidates(w.x, w.y, None, SNAP_SLACK)
                    .map_err(|e| wrap(i, e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let (start, legs) = planner
            .legs_through(&cands, &PlanOptions::ROUTE_FILE)
            .map_err(|(i, e)| wrap(i + 1, e))?;
        let route = planner.build_route(&start, &legs);
        // Waypoints that all snap to one place plan to a route of no length, which the simulator
        // could only refuse later without naming the file ("at least two distinct waypoints").
        if route.length_m.is_nan() || route.length_m <= 0.0 {
            return Err(RouteError::File {
                file: self.file.clone(),
                line: self.line,
                what: format!(
                    "<route id=\"{}\"> has no length: its {} waypoints (lines {}) are all at \
                     one place",
                    self.id,
                    self.waypoints.len(),
                    self.waypoints
                        .iter()
                        .map(|w| w.line.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        }
        // Waypoints against their lanes' direction each plan a loop around the block: a few
        // thousand of them make a route of thousands of km that would be driven for hours.
        if route.length_m > MAX_ROUTE_LENGTH_M {
            return Err(RouteError::File {
                file: self.file.clone(),
                line: self.line,
                what: format!(
                    "<route id=\"{}\"> plans to {:.0} km through its {} waypoints; at most {:.0} km \
                     is allowed (do consecutive waypoints follow the lanes' direction?)",
                    self.id,
                    route.length_m / 1000.0,
                    self.waypoints.len(),
                    MAX_ROUTE_LENGTH_M / 1000.0
                ),
            });
        }
        Ok(route)
    }
}

/// The longest route a route file may plan to (100 km; Leaderboard routes are a few km).
pub const MAX_ROUTE_LENGTH_M: f64 = 100_000.0;

/// Reads a Leaderboard 1.0 route file.
pub fn load_routes(path: impl AsRef<Path>) -> Result<Vec<RouteSpec>, RouteError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let bytes = tarmac_fs::read_limited(path, tarmac_fs::MAX_INPUT_BYTES).map_err(|source| {
        RouteError::Io {
            file: file.clone(),
            cause: source,
        }
    })?;
    let text = std::str::from_utf8(&bytes).map_err(|e| RouteError::File {
        file: file.clone(),
        line: 0,
        what: format!("not UTF-8 text (byte {})", e.valid_up_to()),
    })?;
    parse_routes(text, &file)
}

/// Parses route-file text; `file` names it in errors.
pub fn parse_routes(text: &str, file: &str) -> Result<Vec<RouteSpec>, RouteError> {
    let err = |line: u32, what: String| RouteError::File {
        file: file.to_string(),
        line,
        what,
    };
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| err(e.pos().row, format!("malformed XML: {e}")))?;
    // roxmltree's `text_pos_at` scans from the start of the text on every call, which made a
    // file of thousands of waypoints quadratic; the newline offsets, once, make it a search.
    let newlines: Vec<usize> = text
        .bytes()
        .enumerate()
        .filter(|&(_, b)| b == b'\n')
        .map(|(i, _)| i)
        .collect();
    let line_of = |n: roxmltree::Node| {
        let before = newlines.partition_point(|&i| i < n.range().start);
        u32::try_from(before + 1).unwrap_or(u32::MAX)
    };
    let root = doc.root_element();
    if root.tag_name().name() != "routes" {
        return Err(err(
            line_of(root),
            format!(
                "expected root element <routes>, found <{}>",
                root.tag_name().name()
            ),
        ));
    }
    let mut out = Vec::new();
    let mut first_line_of_id = std::collections::HashMap::new();
    for r in root.children().filter(|n| n.is_element()) {
        if r.tag_name().name() != "route" {
            continue;
        }
        let line = line_of(r);
        let attr = |name: &str| {
            r.attribute(name)
                .ok_or_else(|| err(line, format!("<route> is missing attribute '{name}'")))
        };
        let id = attr("id")?.to_string();
        // Results and `FILE:ID` are keyed by the id: a second route of the same id would
        // overwrite the first one's result, or be picked silently.
        if let Some(first) = first_line_of_id.insert(id.clone(), line) {
            return Err(err(
                line,
                format!("<route id=\"{id}\"> repeats the id of the route at line {first}"),
            ));
        }
        let town = attr("town")?.to_string();
        if !SUPPORTED_TOWNS.contains(&town.as_str()) {
            return Err(err(
                line,
                format!(
                    "<route id=\"{id}\"> names unknown town '{town}' (known: {})",
                    SUPPORTED_TOWNS.join(", ")
                ),
            ));
        }
        let mut waypoints = Vec::new();
        let mut weather = None;
        for w in r.children().filter(|n| n.is_element()) {
            match w.tag_name().name() {
                "waypoint" => waypoints.push(parse_waypoint(w, line_of(w), &err)?),
                "weather" => {
                    weather = Some(
                        w.attributes()
                            .map(|a| (a.name().to_string(), a.value().to_string()))
                            .collect(),
                    )
                }
                _ => {}
            }
        }
        out.push(RouteSpec {
            id,
            town,
            waypoints,
            weather,
            file: file.to_string(),
            line,
        });
    }
    Ok(out)
}

fn parse_waypoint(
    w: roxmltree::Node,
    line: u32,
    err: &impl Fn(u32, String) -> RouteError,
) -> Result<FileWaypoint, RouteError> {
    let num = |name: &str, required: bool| -> Result<f64, RouteError> {
        match w.attribute(name) {
            None if required => Err(err(
                line,
                format!("<waypoint> is missing attribute '{name}'"),
            )),
            None => Ok(0.0),
            Some(v) => match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(err(
                    line,
                    format!("<waypoint> attribute {name}=\"{v}\" is not a finite number"),
                )),
            },
        }
    };
    let (x, y) = (num("x", true)?, num("y", true)?);
    Ok(FileWaypoint {
        x,
        y: -y,
        z: num("z", false)?,
        yaw: -num("yaw", false)?.to_radians(),
        pitch: num("pitch", false)?,
        roll: num("roll", false)?,
        line,
    })
}

/// Renders routes as a Leaderboard 1.0 route file (CARLA coordinates).
pub fn routes_to_xml(routes: &[RouteSpec]) -> String {
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<routes>\n");
    for r in routes {
        s.push_str(&format!(
            "   <route id=\"{}\" town=\"{}\">\n",
            esc(&r.id),
            esc(&r.town)
        ));
        if let Some(weather) = &r.weather {
            s.push_str("      <weather");
            for (k, v) in weather {
                s.push_str(&format!(" {}=\"{}\"", esc(k), esc(v)));
            }
            s.push_str(" />\n");
        }
        for w in &r.waypoints {
            let (x, y, yaw) = w.to_carla();
            s.push_str(&format!(
                "      <waypoint pitch=\"{}\" roll=\"{}\" x=\"{x}\" y=\"{y}\" yaw=\"{yaw}\" z=\"{}\" />\n",
                w.pitch, w.roll, w.z
            ));
        }
        s.push_str("   </route>\n");
    }
    s.push_str("</routes>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"<?xml version="1.0"?>
<routes>
   <route id="7" town="Town01">
      <weather cloudiness="5.0" />
      <waypoint pitch="0.0" roll="0.0" x="1.5" y="2.5" yaw="90.0" z="0.0" />
      <waypoint x="3" y="-4" />
   </route>
</routes>
"#;

    #[test]
    fn parses_and_converts_frames() {
        let r = parse_routes(OK, "t.xml").unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].id, "7");
        assert_eq!(r[0].line, 3);
        let w = r[0].waypoints[0];
        assert_eq!((w.x, w.y), (1.5, -2.5));
        assert!((w.yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(w.line, 5);
        assert_eq!(r[0].waypoints[1].y, 4.0);
        assert_eq!(r[0].weather.as_ref().unwrap()[0].0, "cloudiness");
    }

    #[test]
    fn duplicate_route_ids_are_an_error_naming_both_lines() {
        let text = "<routes>\n<route id=\"0\" town=\"Town01\"><waypoint x=\"0\" y=\"0\"/></route>\n\
                    <route id=\"1\" town=\"Town01\"/>\n<route id=\"0\" town=\"Town02\"/>\n</routes>\n";
        let e = parse_routes(text, "dup.xml").unwrap_err().to_string();
        assert!(e.contains("dup.xml") && e.contains('4'), "{e}");
        assert!(e.contains("repeats the id of the route at line 2"), "{e}");
    }

    #[test]
    fn waypoint_lines_are_right_on_long_lines_and_many_lines() {
        // 16,000 waypoints on one line took 12.7 s with roxmltree's `text_pos_at` (quadratic).
        let one_line: String = (0..16_000)
            .map(|i| format!("<waypoint x=\"{i}\" y=\"0\"/>"))
            .collect();
        let text = format!(
            "<routes>\n<route id=\"a\" town=\"Town01\">{one_line}</route>\n\
             <route id=\"b\" town=\"Town01\">\n<waypoint x=\"1\" y=\"2\"/>\n\n<waypoint x=\"3\" y=\"4\"/>\n</route>\n</routes>"
        );
        let r = parse_routes(&text, "long.xml").unwrap();
        assert_eq!(r[0].waypoints.len(), 16_000);
        assert!(r[0].waypoints.iter().all(|w| w.line == 2));
        assert_eq!(
            (r[1].line, r[1].waypoints[0].line, r[1].waypoints[1].line),
            (3, 4, 6)
        );
    }

    #[test]
    fn round_trips_through_xml() {
        let r = parse_routes(OK, "t.xml").unwrap();
        let back = parse_routes(&routes_to_xml(&r), "u.xml").unwrap();
        assert_eq!(back[0].waypoints.len(), 2);
        for (a, b) in r[0].waypoints.iter().zip(&back[0].waypoints) {
            assert!((a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12);
            assert!((a.yaw - b.yaw).abs() < 1e-12);
        }
        assert_eq!(back[0].weather, r[0].weather);
    }

    fn error_of(text: &str) -> String {
        parse_routes(text, "bad.xml").unwrap_err().to_string()
    }

    #[test]
    fn bad_input_names_file_and_line() {
        let e = error_of("<routes><route id=\"1\" town=\"Town01\"><waypoint x=\"1\"");
        assert!(e.starts_with("bad.xml:1: malformed XML"), "{e}");
        let e = error_of(
            "<routes>\n<route id=\"1\" town=\"Town01\">\n<waypoint x=\"1\" />\n</route></routes>",
        );
        assert_eq!(e, "bad.xml:3: <waypoint> is missing attribute 'y'");
        let e = error_of("<routes>\n<route id=\"1\">\n</route></routes>");
        assert_eq!(e, "bad.xml:2: <route> is missing attribute 'town'");
        let e = error_of("<routes>\n<route id=\"1\" town=\"Town99\">\n</route></routes>");
        assert!(
            e.starts_with("bad.xml:2: <route id=\"1\"> names unknown town 'Town99'"),
            "{e}"
        );
        let e = error_of(
            "<routes>\n<route id=\"1\" town=\"Town01\">\n<waypoint x=\"nan\" y=\"0\"/>\n</route></routes>",
        );
        assert_eq!(
            e,
            "bad.xml:3: <waypoint> attribute x=\"nan\" is not a finite number"
        );
        let e = error_of("<scenarios/>");
        assert!(e.contains("expected root element <routes>"), "{e}");
        assert!(error_of("").contains("malformed XML"));
    }
}
