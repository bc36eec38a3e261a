//! Running one closed-loop episode (a route with an agent) and its summary, the shape of
//! `drive`'s `summary.json` and of each evaluation result (SPEC §9).

use serde::Serialize;

use crate::agent::{Agent, Observation};
use crate::control::Control;
use crate::scoring::{Infraction, InfractionsPerKm, RouteEnd};
use crate::world::{StepResult, World};

/// How an episode is run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeOptions {
    /// The thesis's protocol (§5.2.4): stop at the first collision. Leaderboard 1.0 keeps going.
    pub halt_on_collision: bool,
    /// A hard cap on steps in addition to the route's own timeout (`None`: the timeout only).
    pub max_steps: Option<u64>,
}

/// The outcome of one episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeSummary {
    /// The agent's name.
    pub agent: String,
    /// Route completion, 0–100.
    pub route_completion: f64,
    /// Infraction penalty, 0–1.
    pub infraction_penalty: f64,
    /// Driving score, 0–100.
    pub driving_score: f64,
    /// Every infraction, in order (including the outside-route-lanes summary).
    pub infractions: Vec<Infraction>,
    /// Infractions per completed km (Leaderboard 1.0 keys).
    pub infractions_per_km: InfractionsPerKm,
    /// Whether the ego collided with anything.
    pub collided: bool,
    /// Whether the route ended as blocked.
    pub blocked: bool,
    /// How the route ended (`null` if it was cut short by the step cap or a halt).
    pub route_end: Option<RouteEnd>,
    /// Whether the episode was halted at the first collision.
    pub halted_on_collision: bool,
    /// Distance the ego drove, m.
    pub distance_m: f64,
    /// Route length, m.
    pub route_length_m: f64,
    /// Steps simulated.
    pub steps: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time of the whole episode, s.
    pub wall_s: f64,
    /// Mean wall-clock time of the agent per step, ms.
    pub agent_ms_per_step: f64,
    /// Steps whose control had to be repaired (NaN or out of range).
    pub control_warnings: u64,
    /// Hash of the final world state (bit-exact determinism check).
    pub state_hash: String,
}

/// Runs `agent` on `world` until the route ends (completed, deviated, blocked, timed out), the
/// first collision with `halt_on_collision`, or `max_steps`. `on_step` sees the world and the
/// step result after every step (for recorders such as a GIF writer). `None` for a world without
/// ego or route.
pub fn run_episode(
    world: &mut World,
    agent: &mut dyn Agent,
    options: EpisodeOptions,
    mut on_step: impl FnMut(&World, &StepResult),
) -> Option<EpisodeSummary> {
    world.route()?;
    let start = std::time::Instant::now();
    let mut agent_time = 0.0;
    let mut distance = 0.0;
    let mut warnings = 0;
    let mut collided = false;
    let mut halted = false;
    let mut end = None;
    loop {
        let t0 = std::time::Instant::now();
        let control = match Observation::of(world) {
            Some(obs) => agent.act(&obs),
            None => Control::BRAKE,
        };
        agent_time += t0.elapsed().as_secs_f64();
        let before = world.ego_state()?;
        let result = world.step(control);
        let after = result.ego?;
        distance += (after.x - before.x).hypot(after.y - before.y);
        if result.warning.any() {
            warnings += 1;
        }
        if result.events.iter().any(|e| e.other.is_some()) {
            collided = true;
        }
        on_step(world, &result);
        if let Some(e) = result.route_end {
            end = Some(e);
            break;
        }
        if collided && options.halt_on_collision {
            halted = true;
            break;
        }
        if options.max_steps.is_some_and(|m| world.steps() >= m) {
            break;
        }
    }
    let score = world.score()?;
    let monitor = world.monitor()?;
    let infractions = world.scored_infractions()?;
    let steps = world.steps();
    Some(EpisodeSummary {
        agent: agent.name().to_string(),
        route_completion: score.route_completion,
        infraction_penalty: score.infraction_penalty,
        driving_score: score.driving_score,
        infractions,
        infractions_per_km: score.infractions_per_km,
        collided,
        blocked: end == Some(RouteEnd::Blocked),
        route_end: end,
        halted_on_collision: halted,
        distance_m: distance,
        route_length_m: monitor.length(),
        steps,
        sim_time_s: world.time(),
        wall_s: start.elapsed().as_secs_f64(),
        agent_ms_per_step: 1000.0 * agent_time / steps.max(1) as f64,
        control_warnings: warnings,
        state_hash: format!("{:016x}", world.state_hash()),
    })
}
