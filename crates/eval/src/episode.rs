//! Driving one route × seed in the simulator, and the agent registry the caller passes in.
//!
//! The harness does not know the planners: the caller (the CLI) builds an [`AgentRegistry`] of
//! named factories, and every task asks the factory for a fresh agent on its own worker thread.
//! The episode loop is the simulator's [`tarmac_sim::episode::run_episode`]; this module adds the
//! per-step compute timing (mean and max) and turns its summary into a [`RouteResult`].

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::time::Instant;

use tarmac_map::RoadNetwork;
use tarmac_route::Route;
use tarmac_sim::Control;
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::episode::{EpisodeOptions, run_episode};
use tarmac_sim::expert::Expert;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::world::World;

use crate::error::EvalError;
use crate::result::{EndReason, Protocol, RouteResult};
use crate::runner::{EpisodeSpec, RunConfig, RunSummary, run_tasks};
use crate::suite::Suite;

/// What a factory knows when it builds an agent for one episode.
#[derive(Debug, Clone, Copy)]
pub struct AgentContext<'a> {
    /// The registry name asked for.
    pub name: &'a str,
    /// The route's town name.
    pub town: &'a str,
    /// The town's road network.
    pub map: &'a Arc<RoadNetwork>,
    /// The planned route the ego will drive.
    pub route: &'a Arc<Route>,
    /// The episode's world seed (for agents that sample).
    pub episode_seed: u64,
}

/// Builds a fresh agent for one episode; an `Err` is a message naming what is missing (e.g. a
/// model file).
pub type AgentFactory = dyn Fn(&AgentContext<'_>) -> Result<Box<dyn Agent>, String> + Send + Sync;

/// Agents by name, for `--agent`.
#[derive(Default)]
pub struct AgentRegistry {
    factories: BTreeMap<String, Box<AgentFactory>>,
}

impl std::fmt::Debug for AgentRegistry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.factories.keys()).finish()
    }
}

impl AgentRegistry {
    /// An empty registry.
    pub fn new() -> AgentRegistry {
        AgentRegistry::default()
    }

    /// A registry with the simulator's privileged `expert`.
    pub fn with_expert() -> AgentRegistry {
        let mut r = AgentRegistry::new();
        r.register("expert", |_| Ok(Box::new(Expert::new())));
        r
    }

    /// Adds (or replaces) the agent `name`.
    pub fn register(
        &mut self,
        name: &str,
        factory: impl Fn(&AgentContext<'_>) -> Result<Box<dyn Agent>, String> + Send + Sync + 'static,
    ) {
        self.factories.insert(name.to_string(), Box::new(factory));
    }

    /// The registered names, sorted.
    pub fn names(&self) -> Vec<String> {
        self.factories.keys().cloned().collect()
    }

    /// The factory of `name`, or [`EvalError::UnknownAgent`] listing the known ones.
    pub fn get(&self, name: &str) -> Result<&AgentFactory, EvalError> {
        self.factories
            .get(name)
            .map(|f| f.as_ref())
            .ok_or_else(|| EvalError::UnknownAgent {
                name: name.to_string(),
                known: self.names(),
            })
    }
}

/// Wraps an agent to time each control computation.
struct Timed {
    inner: Box<dyn Agent>,
    total_s: f64,
    max_s: f64,
    calls: u64,
}

impl Agent for Timed {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn act(&mut self, obs: &Observation<'_>) -> Control {
        let start = Instant::now();
        let control = self.inner.act(obs);
        let dt = start.elapsed().as_secs_f64();
        self.total_s += dt;
        self.max_s = self.max_s.max(dt);
        self.calls += 1;
        control
    }
}

/// Drives one episode: a world on `roads` with `scenario`'s settings at the spec's traffic
/// level, seeded with the episode seed, the ego on the spec's route, driven by a fresh agent
/// from `factory` until the route ends (or the first collision under
/// [`Protocol::HaltOnCollision`]).
pub fn drive(
    spec: &EpisodeSpec<'_>,
    roads: &Arc<Roads>,
    scenario: &Scenario,
    factory: &AgentFactory,
) -> Result<RouteResult, EvalError> {
    let fail = |what: String| EvalError::Episode {
        route: format!("{}/{}", spec.suite, spec.route.id),
        seed: spec.seed,
        what,
    };
    let scenario = Scenario {
        traffic: spec.traffic,
        ..scenario.clone()
    };
    let mut world = World::new(
        Arc::clone(roads),
        &scenario,
        spec.episode_seed,
        Some(Route::clone(&spec.route.route)),
    )
    .map_err(|e| fail(e.to_string()))?;
    let ctx = AgentContext {
        name: spec.agent,
        town: &spec.route.town,
        map: spec.map,
        route: &spec.route.route,
        episode_seed: spec.episode_seed,
    };
    let inner = factory(&ctx).map_err(|e| fail(format!("agent '{}': {e}", spec.agent)))?;
    let mut agent = Timed {
        inner,
        total_s: 0.0,
        max_s: 0.0,
        calls: 0,
    };
    let options = EpisodeOptions {
        halt_on_collision: spec.protocol == Protocol::HaltOnCollision,
        max_steps: None,
    };
    let s = run_episode(&mut world, &mut agent, options, |_, _| {})
        .ok_or_else(|| fail("the world has no ego or route".into()))?;
    let end = match (s.route_end, s.halted_on_collision) {
        (Some(e), _) => EndReason::from(e),
        (None, true) => EndReason::Collision,
        (None, false) => return Err(fail("the episode stopped without an end".into())),
    };
    Ok(RouteResult {
        route_completion: s.route_completion,
        infraction_penalty: s.infraction_penalty,
        driving_score: s.driving_score,
        infractions: s.infractions,
        collided: s.collided,
        blocked: s.blocked,
        distance_m: s.distance_m,
        steps: s.steps,
        end,
        route_length_m: s.route_length_m,
        sim_time_s: s.sim_time_s,
        infractions_per_km: s.infractions_per_km,
        control_warnings: s.control_warnings,
        state_hash: s.state_hash,
        compute_ms_mean: 1000.0 * agent.total_s / agent.calls.max(1) as f64,
        compute_ms_max: 1000.0 * agent.max_s,
        wall_s: s.wall_s,
        agent: spec.agent.to_string(),
        traffic: spec.traffic,
        protocol: spec.protocol,
        suite: spec.suite.to_string(),
        route_id: spec.route.id.clone(),
        town: spec.route.town.clone(),
        seed: spec.seed,
        episode_seed: spec.episode_seed,
        tarmac_version: env!("CARGO_PKG_VERSION").to_string(),
    })
}

/// Runs `cfg` over `suite` in the simulator with the agent `cfg.agent` from `registry`:
/// [`run_tasks`] with [`drive`]. `scenario` supplies everything but the traffic level and the
/// route (light timings, pedestrians' jaywalking, the ego's parameters; `Scenario::default()`
/// for the standard setting). The simulator's road view of each town is built once and shared.
pub fn evaluate(
    suite: &Suite,
    cfg: &RunConfig,
    registry: &AgentRegistry,
    scenario: &Scenario,
) -> Result<RunSummary, EvalError> {
    let factory = registry.get(&cfg.agent)?;
    let towns: BTreeSet<&str> = suite.routes.iter().map(|r| r.town.as_str()).collect();
    let roads: BTreeMap<&str, Arc<Roads>> = towns
        .into_iter()
        .filter_map(|t| {
            suite
                .maps
                .get(t)
                .map(|net| (t, Arc::new(Roads::new(Arc::clone(net)))))
        })
        .collect();
    run_tasks(suite, cfg, |spec| {
        let roads = roads
            .get(spec.route.town.as_str())
            .ok_or_else(|| EvalError::Episode {
                route: format!("{}/{}", spec.suite, spec.route.id),
                seed: spec.seed,
                what: format!("the suite has no map of {}", spec.route.town),
            })?;
        drive(spec, roads, scenario, factory)
    })
}
