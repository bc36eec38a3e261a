//! The embedded urban-driving simulator that stands in for CARLA (SPEC §2).
//!
//! Map-independent building blocks live in their own modules: the ego's dynamic single-track
//! model ([`dynamics`]), CARLA-style controls ([`control`]), oriented-box collision tests
//! ([`collision`]), the radar occupancy sensor of thesis §5.2.3 ([`radar`]), traffic-light phase
//! controllers ([`lights`]), CARLA Leaderboard 1.0 scoring ([`scoring`]) and the state hash used
//! by determinism tests ([`hash`]).

pub mod agent;
pub mod collision;
pub mod control;
pub mod dynamics;
pub mod episode;
pub mod expert;
pub mod hash;
pub mod lights;
mod mechanics;
pub mod radar;
pub mod roads;
pub mod scenario;
pub mod scoring;
pub mod world;

pub use control::{Control, ControlWarning};
pub use dynamics::{Vehicle, VehicleParams, VehicleState};

/// The simulation time step, s (20 Hz, as in the thesis; SPEC §1).
pub const DT: f64 = 0.05;
