//! Errors of route planning and route-file loading.

use thiserror::Error;

/// Everything that can go wrong when planning a route or reading/writing a route file.
///
/// File errors name the file and the line of the offending element, planning errors name the
/// pose that could not be placed or the pair that could not be connected.
#[derive(Debug, Error)]
pub enum RouteError {
    /// A pose is farther than [`crate::MAX_SNAP_DISTANCE`] from every driving lane whose
    /// direction agrees with its yaw.
    #[error(
        "point ({x:.2}, {y:.2}) is off the map: no driving lane{dir} within {max:.1} m",
        dir = if *with_yaw { " in its direction" } else { "" }
    )]
    OffMap {
        /// World x of the pose (OpenDRIVE frame).
        x: f64,
        /// World y of the pose (OpenDRIVE frame).
        y: f64,
        /// Whether the yaw constrained the search.
        with_yaw: bool,
        /// The search radius (m).
        max: f64,
    },
    /// The lane graph has no path from `from` to `to` (one-way streets, dead ends).
    #[error("no route from ({:.2}, {:.2}) to ({:.2}, {:.2}) in the lane graph", from[0], from[1], to[0], to[1])]
    NoRoute {
        /// Start (x, y).
        from: [f64; 2],
        /// Goal (x, y).
        to: [f64; 2],
    },
    /// A route needs at least two poses.
    #[error("a route needs at least two waypoints, got {0}")]
    TooFewWaypoints(usize),
    /// A route-file problem located in the file.
    #[error("{file}:{line}: {what}")]
    File {
        /// The file name.
        file: String,
        /// 1-based line of the offending element (0 when not known).
        line: u32,
        /// What is wrong, naming the element.
        what: String,
    },
    /// A waypoint of a route file could not be planned through.
    #[error("{file}:{line}: route '{route}', waypoint {index}: {cause}")]
    Waypoint {
        /// The file name.
        file: String,
        /// 1-based line of the `<waypoint>` element.
        line: u32,
        /// The route id.
        route: String,
        /// 0-based index of the waypoint in its route.
        index: usize,
        /// The planning error (in the message, not chained, so `{:#}` prints it once).
        cause: Box<RouteError>,
    },
    /// Reading or writing a file failed.
    #[error("{file}: {cause}")]
    Io {
        /// The file name.
        file: String,
        /// The I/O error (in the message, not chained, so `{:#}` prints it once).
        cause: std::io::Error,
    },
    /// Random route sampling found no route in the length range.
    #[error("no route between {min_m} m and {max_m} m found after {tries} random tries")]
    SamplingFailed {
        /// Minimum length (m).
        min_m: f64,
        /// Maximum length (m).
        max_m: f64,
        /// Number of start/goal pairs tried.
        tries: usize,
    },
}
