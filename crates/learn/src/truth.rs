//! Ego truths for data collection: the simulator's dynamic single-track model
//! ([`tarmac_sim::Vehicle`], SPEC §2 — deliberately *not* the kinematic bicycle being fitted).
//!
//! - [`WorldTruth`] is the real thing: the ego in a [`World`] on a CARLA town with traffic,
//!   spawned at the start of a random route (a random lane position, at rest); an episode ends at
//!   the first collision (vehicle, pedestrian, static layout) or when the world ends the route
//!   (30 m off the route, blocked, timed out).
//! - [`PlaneTruth`] drives the same vehicle on an unbounded flat plane (random pose and initial
//!   speed; episodes end only at the step limit). The dynamics are invariant to position and
//!   heading, so its transitions are those of a map without the map's episode ends; the training
//!   benchmark uses it because it needs no town.
//!
//! [`expert_episode`] records the simulator's expert driving a route, for the rollouts under
//! realistic actions (thesis Fig. 4.5).

use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tarmac_route::RoutePlanner;
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::expert::Expert;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::scoring::InfractionKind;
use tarmac_sim::world::{EgoState, World};
use tarmac_sim::{Control, Vehicle, VehicleParams};

use crate::collect::{EgoTruth, TruthStep};
use crate::data::Episode;
use crate::error::{LearnError, Result};

fn world_state(e: EgoState) -> [f64; 4] {
    [e.x, e.y, e.yaw, e.v]
}

/// Tries of random routes before a reset gives up (a town whose planner never finds a route).
const ROUTE_TRIES: usize = 20;

/// The ego in a simulated town with traffic.
pub struct WorldTruth {
    town: String,
    roads: Arc<Roads>,
    planner: RoutePlanner,
    scenario: Scenario,
    world: Option<World>,
}

impl WorldTruth {
    /// A truth on `town` (its lanes and route planner), with the world built from `scenario` for
    /// every episode (its `route` should be a random route; traffic as given).
    pub fn new(town: String, roads: Arc<Roads>, planner: RoutePlanner, scenario: Scenario) -> Self {
        Self {
            town,
            roads,
            planner,
            scenario,
            world: None,
        }
    }

    /// Loads the town at `xodr` (named `town` in manifests) and builds a truth on it.
    pub fn load(town: String, xodr: &std::path::Path, scenario: Scenario) -> Result<Self> {
        let net = tarmac_map::RoadNetwork::from_file(xodr).map_err(|e| LearnError::Truth {
            town: town.clone(),
            message: format!("{}: {e}", xodr.display()),
        })?;
        let net = Arc::new(net);
        let roads = Arc::new(Roads::new(Arc::clone(&net)));
        let planner = RoutePlanner::new(net);
        Ok(Self::new(town, roads, planner, scenario))
    }

    /// Builds a world seeded from `rng` with the ego at the start of a random route (at rest).
    pub fn spawn(&self, rng: &mut ChaCha8Rng) -> Result<World> {
        let mut last = String::new();
        for _ in 0..ROUTE_TRIES {
            let seed: u64 = rng.random();
            let built = self
                .scenario
                .plan_route(&self.planner, seed)
                .map_err(|e| e.to_string())
                .and_then(|route| {
                    World::new(Arc::clone(&self.roads), &self.scenario, seed, route)
                        .map_err(|e| e.to_string())
                });
            match built {
                Ok(world) if world.ego_state().is_some() => return Ok(world),
                Ok(_) => last = "the scenario has no ego route".into(),
                Err(e) => last = e,
            }
        }
        Err(LearnError::Truth {
            town: self.town.clone(),
            message: format!("no episode could be started in {ROUTE_TRIES} tries: {last}"),
        })
    }
}

fn is_collision(kind: InfractionKind) -> bool {
    matches!(
        kind,
        InfractionKind::CollisionsPedestrian
            | InfractionKind::CollisionsVehicle
            | InfractionKind::CollisionsLayout
    )
}

impl EgoTruth for WorldTruth {
    fn town(&self) -> String {
        self.town.clone()
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) -> Result<[f64; 4]> {
        let world = self.spawn(rng)?;
        let state = world
            .ego_state()
            .map(world_state)
            .ok_or_else(|| LearnError::Truth {
                town: self.town.clone(),
                message: "the world has no ego".into(),
            })?;
        self.world = Some(world);
        Ok(state)
    }

    fn step(&mut self, control: Control) -> TruthStep {
        let Some(world) = self.world.as_mut() else {
            return TruthStep {
                state: [0.0; 4],
                collided: false,
                done: true,
            };
        };
        let result = world.step(control);
        let collided = result.events.iter().any(|e| is_collision(e.kind));
        match result.ego {
            Some(ego) => TruthStep {
                state: world_state(ego),
                collided,
                done: collided || result.route_end.is_some(),
            },
            None => TruthStep {
                state: [0.0; 4],
                collided,
                done: true,
            },
        }
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "model": "tarmac_sim::World ego (dynamic single-track)",
            "world": self.town,
            "scenario": self.scenario,
        })
    }
}

/// Records the simulator's expert driving `world`'s route for up to `steps` steps (or until the
/// route ends or the ego collides), as an episode whose actions are the expert's controls mapped
/// to model actions by thesis eq. 4.11 (`acc = throttle` or `−brake`).
pub fn expert_episode(world: &mut World, steps: usize) -> Episode {
    driven_episode(world, &mut Expert::new(), steps)
}

/// [`expert_episode`] with `driver` at the wheel (a planner agent gives its own closed loop:
/// the states it visits under the actions it executes).
pub fn driven_episode(world: &mut World, driver: &mut dyn Agent, steps: usize) -> Episode {
    let (mut states, mut actions, mut controls) = (Vec::new(), Vec::new(), Vec::new());
    let mut collided = false;
    for _ in 0..steps {
        let Some(obs) = Observation::of(world) else {
            break;
        };
        let control = driver.act(&obs);
        let (control, _) = control.sanitized();
        let acc = if control.throttle > 0.0 {
            control.throttle
        } else {
            -control.brake
        };
        states.push(world_state(obs.ego));
        actions.push([acc, control.steer]);
        controls.push([control.throttle, control.brake, control.steer]);
        let result = world.step(control);
        if result.events.iter().any(|e| is_collision(e.kind)) {
            collided = true;
            break;
        }
        if result.route_end.is_some() {
            break;
        }
    }
    Episode {
        states: ndarray::Array2::from_shape_fn((states.len(), 4), |(i, j)| states[i][j]),
        actions: ndarray::Array2::from_shape_fn((actions.len(), 2), |(i, j)| actions[i][j]),
        controls: ndarray::Array2::from_shape_fn((controls.len(), 3), |(i, j)| controls[i][j]),
        collided,
    }
}

/// The ego state `(x, y, yaw, v)` of a bare vehicle, `v` its speed (magnitude of velocity).
fn vehicle_state(v: &Vehicle) -> [f64; 4] {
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

    fn reset(&mut self, rng: &mut ChaCha8Rng) -> Result<[f64; 4]> {
        let x = rng.random_range(-100.0..100.0);
        let y = rng.random_range(-100.0..100.0);
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let v = rng.random_range(0.0..=self.max_spawn_speed);
        self.vehicle = Vehicle::new(self.params.clone(), x, y, yaw, v);
        Ok(vehicle_state(&self.vehicle))
    }

    fn step(&mut self, control: Control) -> TruthStep {
        self.vehicle.step(control);
        TruthStep {
            state: vehicle_state(&self.vehicle),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::{CollectConfig, collect_episode};

    /// Random-action episodes in Town01 with traffic: the ego starts at rest on a lane, moves,
    /// and an episode ends by the step limit, a collision or the route's end; the expert drives.
    #[test]
    fn world_truth_collects_on_town01() {
        let xodr = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town01.xodr");
        let mut truth = WorldTruth::load(
            "Town01".into(),
            std::path::Path::new(xodr),
            Scenario::default(),
        )
        .unwrap();
        let config = CollectConfig {
            max_steps: 120,
            ..CollectConfig::default()
        };
        for seed in 0..3 {
            let ep = collect_episode(&mut truth, &config, seed).unwrap();
            assert!(ep.len() > 10 && ep.len() <= 120, "{}", ep.len());
            assert_eq!(ep.states[[0, 3]], 0.0);
            let moved = (ep.states[[ep.len() - 1, 0]] - ep.states[[0, 0]])
                .hypot(ep.states[[ep.len() - 1, 1]] - ep.states[[0, 1]]);
            assert!(moved > 0.5, "moved {moved} m");
        }
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(4);
        let mut world = truth.spawn(&mut rng).unwrap();
        let ep = expert_episode(&mut world, 200);
        assert!(ep.len() > 100);
        assert!(ep.states[[ep.len() - 1, 3]] > 1.0, "the expert drives off");
    }
}
