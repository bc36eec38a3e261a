//! Ego truths for data collection: the simulator's dynamic single-track model
//! ([`tarmac_sim::Vehicle`], SPEC §2 — deliberately *not* the kinematic bicycle being fitted).
//!
//! [`PlaneTruth`] drives it on an unbounded flat plane: random spawn pose in a 200 m square and a
//! random initial speed; episodes end only at the step limit. The dynamics are invariant to
//! position and heading, so the transitions are those of driving on a map; what a map adds is
//! where episodes end (collisions, leaving the road).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tarmac_sim::{Control, Vehicle, VehicleParams};

use crate::collect::{EgoTruth, TruthStep};

/// The ego state `(x, y, yaw, v)` of a simulated vehicle, `v` the speed (magnitude of velocity).
pub fn ego_state(v: &Vehicle) -> [f64; 4] {
    [v.state.x, v.state.y, v.state.yaw, v.state.speed()]
}

/// The dynamic vehicle on a flat, obstacle-free plane.
#[derive(Debug, Clone)]
pub struct PlaneTruth {
    params: VehicleParams,
    vehicle: Vehicle,
    /// Initial speeds are drawn uniformly from `[0, max_spawn_speed]` m/s.
    pub max_spawn_speed: f64,
}

impl PlaneTruth {
    /// A plane truth with the simulator's default ego vehicle and spawn speeds up to 10 m/s.
    pub fn new(params: VehicleParams) -> Self {
        Self {
            vehicle: Vehicle::new(params.clone(), 0.0, 0.0, 0.0, 0.0),
            params,
            max_spawn_speed: 10.0,
        }
    }
}

impl Default for PlaneTruth {
    fn default() -> Self {
        Self::new(VehicleParams::default())
    }
}

impl EgoTruth for PlaneTruth {
    fn town(&self) -> String {
        "plane".into()
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) -> [f64; 4] {
        let x = rng.random_range(-100.0..100.0);
        let y = rng.random_range(-100.0..100.0);
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let v = rng.random_range(0.0..=self.max_spawn_speed);
        self.vehicle = Vehicle::new(self.params.clone(), x, y, yaw, v);
        ego_state(&self.vehicle)
    }

    fn step(&mut self, control: Control) -> TruthStep {
        self.vehicle.step(control);
        TruthStep {
            state: ego_state(&self.vehicle),
            collided: false,
            done: false,
        }
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "model": "tarmac_sim::Vehicle (dynamic single-track)",
            "world": "flat plane",
            "max_spawn_speed": self.max_spawn_speed,
            "params": self.params,
        })
    }
}
