//! Driving one route × seed in the simulator with an agent of the caller's driver registry.
//!
//! The harness does not know the planners: the caller (the CLI) fills a
//! [`tarmac_drive::Registry`], and every task asks its entry for a fresh agent on its own worker
//! thread.
//! The episode loop is the simulator's [`tarmac_sim::episode::run_episode`]; this module adds the
//! per-step compute timing (mean and max) and turns its summary into a [`RouteResult`].

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use tarmac_drive::{Registry, Resolved};
use tarmac_route::Route;
use tarmac_sim::Control;
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::episode::{EpisodeOptions, run_episode};
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::world::World;

use crate::error::EvalError;
use crate::result::{EndReason, Protocol, RouteResult};
use crate::runner::{EpisodeSpec, RunConfig, RunSummary, run_tasks};
use crate::suite::Suite;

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
/// from `entry` until the route ends (or the first collision under
/// [`Protocol::HaltOnCollision`]).
pub fn drive(
    spec: &EpisodeSpec<'_>,
    roads: &Arc<Roads>,
    scenario: &Scenario,
    entry: &Resolved<'_>,
) -> Result<RouteResult, EvalError> {
    drive_watched(spec, roads, scenario, entry, |_, _| {})
}

/// [`drive`] with `on_step` called with the world and the step's result after every step: how
/// [`crate::explain`] replays a result. Watching changes nothing of the episode.
pub fn drive_watched(
    spec: &EpisodeSpec<'_>,
    roads: &Arc<Roads>,
    scenario: &Scenario,
    entry: &Resolved<'_>,
    on_step: impl FnMut(&World, &tarmac_sim::world::StepResult),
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
    let inner = entry
        .build(spec.episode_seed)
        .map_err(|e| fail(e.to_string()))?;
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
    let s = run_episode(&mut world, &mut agent, options, on_step)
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
    registry: &Registry,
    scenario: &Scenario,
) -> Result<RunSummary, EvalError> {
    evaluate_until(suite, cfg, registry, scenario, &AtomicBool::new(false))
}

/// [`evaluate`] that stops early once `stop` is set (an interrupt, a failing caller-side
/// driver): no episode starts after it, and an episode that ends after it is not written, since
/// whatever set it may have cut its driver short. Either is an [`EvalError::Episode`] saying the
/// run was stopped; the results written before stay, and a later run resumes from them.
pub fn evaluate_until(
    suite: &Suite,
    cfg: &RunConfig,
    registry: &Registry,
    scenario: &Scenario,
    stop: &AtomicBool,
) -> Result<RunSummary, EvalError> {
    let entry = registry.get(&cfg.agent)?;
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
        let fail = |what: String| EvalError::Episode {
            route: format!("{}/{}", spec.suite, spec.route.id),
            seed: spec.seed,
            what,
        };
        let stopped = || fail("the run was stopped".into());
        if stop.load(Ordering::SeqCst) {
            return Err(stopped());
        }
        let roads = roads
            .get(spec.route.town.as_str())
            .ok_or_else(|| fail(format!("the suite has no map of {}", spec.route.town)))?;
        let result = drive(spec, roads, scenario, &entry)?;
        if stop.load(Ordering::SeqCst) {
            return Err(stopped());
        }
        Ok(result)
    })
}
