//! Road networks loaded from OpenDRIVE (`.xodr`) files: lane geometry in f64, lanes as
//! first-class objects with a lane graph in travel direction, and the map features the simulator
//! and the BEV renderer need.
//!
//! Load with [`RoadNetwork::from_file`] (or [`RoadNetwork::from_bytes`] for data in memory);
//! every problem with the input is a [`MapError`] naming the file, the line and the element.
//!
//! # Frames and units
//! World frame = OpenDRIVE's inertial frame: x east, y north, yaw counter-clockwise from +x;
//! metres and radians (CARLA's left-handed frame is `y_carla = −y`, converted by callers). Road
//! coordinates `(s, t)`: s along a road's reference line from its start, t to its left. Right
//! lanes (id < 0) carry traffic towards increasing s, left lanes (id > 0) against it (CARLA's
//! right-hand traffic); a road with `rule="LHT"` is mirrored. Geometry is planar; heights come
//! from the roads' elevation profiles (each centreline sample's `z`) and serve one purpose: to
//! tell levels apart ([`LEVEL_SEPARATION`]), so that a bridge and the road it crosses do not meet.
//!
//! # Why not the `xodr` crate
//! The `xodr` crate (0.8) parses OpenDRIVE and bakes every road into f32 polylines, lane graph and
//! routing at load time. Tarmac needs analytic f64 queries at arbitrary `(road, lane, s)`
//! (lane centre and heading including the lateral offset's slope, borders, projections), exact
//! element positions in error messages, and control over sampling, none of which the baked f32
//! representation can give back. So this crate has its own loader on `roxmltree` and evaluates
//! geometry (line, arc, spiral, poly3, paramPoly3, lane offsets, widths, borders) analytically.

mod error;
mod features;
pub mod geometry;
pub mod model;
mod network;
pub mod parse;
mod query;

pub use error::MapError;
pub use features::{
    CrosswalkArea, DEFAULT_DASH, DEFAULT_GAP, DEFAULT_MARK_WIDTH, MarkLine, SignalInfo, SignalKind,
    StopLine,
};
pub use geometry::{Pose2, RefPoint};
pub use model::{LaneType, RoadMarkColor, RoadMarkType};
pub use network::{
    CenterPoint, LEVEL_SEPARATION, LaneId, LaneInfo, LaneRef, MAX_LANE_SAMPLES, MarkSpan, Neighbor,
    RoadNetwork, SAMPLE_STEP, Side, crossing_allowed, same_level,
};
pub use query::{LanePoint, Surface};
