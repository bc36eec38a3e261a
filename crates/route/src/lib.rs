//! Routing for Tarmac (SPEC §2 "Routes", thesis §3.1 and §5.2.4): A* over the lane graph of a
//! [`tarmac_map::RoadNetwork`] between two world poses, giving a dense [`Route`] (waypoints ≤ 1 m
//! apart along lane centrelines, their lanes, cumulative distance, CARLA `RoadOption`-style
//! [`Command`]s), CARLA-style sparse [`Target`]s, and the route lanes the BEV renders; Leaderboard
//! 1.0 route files ([`lb1`]) expanded the same way; random routes for evaluation suites.
//!
//! ```no_run
//! use std::sync::Arc;
//! use tarmac_route::RoutePlanner;
//! let net = Arc::new(tarmac_map::RoadNetwork::from_file("assets/maps/Town03.xodr")?);
//! let planner = RoutePlanner::new(net);
//! let route = planner.plan((-80.0, -135.0, None), (150.0, 0.0, None))?;
//! println!("{} m, {} targets", route.length_m, route.targets.len());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Model and choices
//! - **Graph**: nodes are driving lanes. Edges are successor links (cost: the distance driven) and
//!   legal lane changes into same-direction driving neighbours (where the road mark allows
//!   crossing, never inside junctions; cost: the distance driven plus [`LANE_CHANGE_PENALTY`]).
//! - **Snapping**: a pose goes to the nearest driving-lane centreline whose travel direction is
//!   within 90° of its yaw (any direction without a yaw), at most [`MAX_SNAP_DISTANCE`] away; the
//!   route starts and ends there, mid-lane.
//! - **Lane changes** are interpolated with a smoothstep blend between the two centrelines over
//!   [`LANE_CHANGE_LENGTH`] m of travel (down to [`MIN_LANE_CHANGE_LENGTH`] where room is short).
//! - **Commands**: `LaneFollow` on ordinary lanes; through a junction (a run of waypoints on
//!   junction lanes) `Straight` when the heading changes by less than [`STRAIGHT_THRESHOLD`]
//!   (35°, CARLA's threshold), else `Left` / `Right` by the sign of the change; `ChangeLaneLeft` /
//!   `ChangeLaneRight` during a lane change.
//! - **Sparse targets**: at the first waypoint of every command segment (so at every junction entry
//!   and lane change), every [`TARGET_SPACING`] (50 m) within a segment, and at the end — CARLA
//!   Leaderboard agents downsample their global plan the same way.
//! - **Frames**: world = OpenDRIVE frame everywhere; [`lb1`] converts CARLA coordinates on load
//!   and back on export.

mod astar;
mod error;
mod graph;
pub mod lb1;
mod route;
mod sample;

pub use astar::PlanOptions;
pub use error::RouteError;
pub use graph::{
    LANE_CHANGE_LENGTH, LANE_CHANGE_PENALTY, LanePosition, MAX_SNAP_DISTANCE, MAX_YAW_DIFF,
    MIN_LANE_CHANGE_LENGTH, RoutePlanner, wrap_angle,
};
pub use route::{
    Command, Route, RouteLocation, RoutePoint, SNAP_SLACK, STRAIGHT_THRESHOLD, Segment,
    TARGET_SPACING, Target, WAYPOINT_SPACING, turn_command,
};
pub use sample::{DEFAULT_MAX_LEN, DEFAULT_MIN_LEN, SAMPLE_TRIES};
