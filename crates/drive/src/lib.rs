//! The driving contract between the simulator's world and its drivers.
//!
//! - [`percept`]: the [`Percept`] a non-privileged driver gets each step (BEV frames at the
//!   sizes, resolutions and channels it asked for, ego state, route target in the ego frame with
//!   desired speed and situation, radar, parking sensors, next light, time) and the
//!   [`Perceiver`] that renders it once per step.
//! - [`rules`]: the [`DriveRules`] every driver shares (target on the route, desired speed, speed
//!   governor and steer limit).
//! - [`recovery`]: the manoeuvre that backs a planner agent out of a dead end its forward-only
//!   plans cannot leave.
//! - [`situation`]: the weight rule that reads the route's own stop line from the frame.
//! - [`driver`]: the [`Driver`] trait and the [`Perceiving`] adapter that runs one in the
//!   simulator; privileged drivers implement the simulator's `Agent` directly.
//! - [`registry`]: drivers by name, filled by the crates that define them.
//! - [`view`]: the bridge from the simulator's world to the BEV renderer.
//! - [`script`]: scripted actors for the thesis scenarios, drawn into every frame.

pub mod driver;
pub mod error;
pub mod percept;
pub mod recovery;
pub mod registry;
pub mod rules;
pub mod script;
pub mod situation;
pub mod view;

pub use driver::{Driver, Perceiving};
pub use error::DriveError;
pub use percept::{
    LIGHT_RANGE, LightAhead, PerceivedFrame, Perceiver, Percept, PerceptConfig, RoutePercept,
};
pub use recovery::Recovery;
pub use registry::{DriverContext, Entry, Registry, Resolved};
pub use rules::{DriveRules, HandRules, TargetMode, target_in_ego_frame};
pub use script::ScriptedActors;
pub use situation::{RouteSituationalWeights, bearing_situation, route_situation};
pub use view::SimView;
