//! Why a run stood still or collided: [`explain`] replays a result file's episode from its seed
//! (the same world, the same agent: the same episode, which the replay's state hash confirms)
//! and reports each standstill with the chain of what the ego waits for ([`WaitChain`]: the
//! leader, the leader's own reason, the junction reservation and who holds it, the light and
//! when it changes, a wait-for cycle) and the vehicles it holds up, and each collision with who
//! moved into whom and both actors' motion in the seconds before.

use std::collections::VecDeque;
use std::sync::Arc;

use serde::Serialize;
use tarmac_drive::Registry;
use tarmac_sim::collision::ObjectKind;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::world::{Cause, EGO_ID, WaitChain, Why, World};

use crate::error::EvalError;
use crate::plan::episode_seed;
use crate::result::{EndReason, RouteResult};
use crate::runner::EpisodeSpec;
use crate::suite::Suite;

/// What [`explain`] looks for.
#[derive(Debug, Clone, PartialEq)]
pub struct ExplainOptions {
    /// A standstill is the ego below 0.1 m/s for at least this long (s); it is diagnosed once it
    /// has lasted this long, and again at the end of the episode if it lasts until then.
    pub still_s: f64,
    /// How far back a collision's history goes (s).
    pub history_s: f64,
    /// Further times (s) at which to diagnose the ego, whatever it does then.
    pub at: Vec<f64>,
    /// The longest wait-for chain followed.
    pub max_links: usize,
}

impl Default for ExplainOptions {
    fn default() -> Self {
        ExplainOptions {
            still_s: 10.0,
            history_s: 3.0,
            at: Vec::new(),
            max_links: 32,
        }
    }
}

/// The diagnosis of one replayed result.
#[derive(Debug, Clone, Serialize)]
pub struct Explanation {
    /// The result file's agent, suite, route, town and seeds.
    pub agent: String,
    /// The suite.
    pub suite: String,
    /// The route's id.
    pub route_id: String,
    /// The route's town.
    pub town: String,
    /// The global seed.
    pub seed: u64,
    /// How the route ended.
    pub end: EndReason,
    /// The driving score.
    pub driving_score: f64,
    /// Whether the replay ended in the result's state hash (the same episode).
    pub replay_matches: bool,
    /// Every standstill of at least [`ExplainOptions::still_s`].
    pub standstills: Vec<Standstill>,
    /// Every collision of the ego.
    pub collisions: Vec<CollisionReport>,
    /// The diagnoses at [`ExplainOptions::at`].
    pub moments: Vec<Moment>,
}

/// One standstill of the ego.
#[derive(Debug, Clone, Serialize)]
pub struct Standstill {
    /// When the ego stopped (s).
    pub from_s: f64,
    /// When it moved again, or the episode's end (s).
    pub to_s: f64,
    /// Whether it lasted until the end of the episode.
    pub until_end: bool,
    /// The diagnosis once the standstill had lasted [`ExplainOptions::still_s`].
    pub early: Moment,
    /// The diagnosis at the end of the episode, when the standstill lasted until then.
    pub at_end: Option<Moment>,
}

/// The wait-for chain from the ego at one time, and who the ego holds up.
#[derive(Debug, Clone, Serialize)]
pub struct Moment {
    /// Simulation time (s).
    pub t: f64,
    /// What the ego waits for, and on.
    pub chain: WaitChain,
    /// The vehicles standing still for the ego (their obstacle is the ego), nearest first: an
    /// ego stopped across other lanes shows up here as the queues it starts.
    pub held_up: Vec<Why>,
}

/// Below this speed (m/s) a vehicle stands still: the ego for a standstill, the others for
/// [`held_up_by_ego`].
const STILL_SPEED: f64 = 0.1;

/// The vehicles of `world` standing still ([`STILL_SPEED`]) whose obstacle is the ego, nearest
/// to it first.
fn held_up_by_ego(world: &World) -> Vec<Why> {
    let Some(ego) = world.ego_state() else {
        return Vec::new();
    };
    let mut held: Vec<(f64, Why)> = world
        .vehicles()
        .filter_map(|v| world.why(v.id))
        .filter(|w| {
            w.speed < STILL_SPEED && matches!(w.cause, Cause::Vehicle { id } if id == EGO_ID)
        })
        .map(|w| ((w.pose[0] - ego.x).hypot(w.pose[1] - ego.y), w))
        .collect();
    held.sort_by(|a, b| a.0.total_cmp(&b.0));
    held.into_iter().map(|(_, w)| w).collect()
}

/// One collision of the ego.
#[derive(Debug, Clone, Serialize)]
pub struct CollisionReport {
    /// Simulation time of the contact (s).
    pub t: f64,
    /// The other actor's id.
    pub other: u32,
    /// What it is.
    pub kind: ObjectKind,
    /// Who moved into whom.
    pub moved_into: Mover,
    /// The ego's speed towards the other at the contact (m/s).
    pub ego_closing: f64,
    /// The other's speed towards the ego at the contact (m/s).
    pub other_closing: f64,
    /// Both actors every half second before the contact, oldest first.
    pub history: Vec<Snapshot>,
}

/// Who moved into whom in a collision: the party whose speed towards the other was more than
/// twice the other's, or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mover {
    /// The ego drove into the other.
    Ego,
    /// The other drove into the ego.
    Other,
    /// Neither was twice the other's closing speed.
    Both,
}

/// The ego and the other party of a collision at one time.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// Simulation time (s).
    pub t: f64,
    /// The ego's `x, y, yaw, speed`.
    pub ego: [f64; 4],
    /// The other's `x, y, yaw, speed` (`None` where it did not exist or is static).
    pub other: Option<[f64; 4]>,
    /// What the ego's speed answered to then ([`World::why`]).
    pub ego_why: Option<Why>,
}

/// Every actor's `x, y, yaw, speed` at one time, and the ego's diagnosis.
struct Frame {
    t: f64,
    actors: Vec<(u32, [f64; 4])>,
    ego_why: Option<Why>,
    world: World,
}

impl Frame {
    fn of(world: &World) -> Frame {
        let mut actors: Vec<(u32, [f64; 4])> = world
            .vehicles()
            .map(|v| (v.id, [v.obb.x, v.obb.y, v.obb.yaw, v.speed]))
            .chain(
                world
                    .pedestrians()
                    .map(|p| (p.id, [p.disc.x, p.disc.y, p.yaw, p.speed])),
            )
            .collect();
        if let Some(e) = world.ego_state() {
            actors.push((EGO_ID, [e.x, e.y, e.yaw, e.v]));
        }
        Frame {
            t: world.time(),
            actors,
            ego_why: world.why(EGO_ID),
            world: world.clone(),
        }
    }

    fn actor(&self, id: u32) -> Option<[f64; 4]> {
        self.actors.iter().find(|a| a.0 == id).map(|a| a.1)
    }
}

/// The steps between two frames of a collision's history (half a second).
const FRAME_EVERY: u64 = 10;

/// Replays `result` (a result file's content) on `suite` (the suite it names, loaded) with its
/// agent from `registry` and `scenario`'s settings (as the run that wrote it), and explains its
/// standstills and collisions. `on_moment` is called with the world and a label
/// (`standstill-1`, `standstill-1-end`, `collision-2`, `collision-2-before-1.0s`, `at-12.5s`) at
/// every diagnosed time, for pictures.
pub fn explain(
    result: &RouteResult,
    suite: &Suite,
    registry: &Registry,
    scenario: &Scenario,
    options: &ExplainOptions,
    mut on_moment: impl FnMut(&World, &str),
) -> Result<Explanation, EvalError> {
    let route_at = suite
        .routes
        .iter()
        .position(|r| r.id == result.route_id)
        .ok_or_else(|| EvalError::Episode {
            route: format!("{}/{}", result.suite, result.route_id),
            seed: result.seed,
            what: format!("suite `{}` has no route `{}`", suite.name, result.route_id),
        })?;
    let route = &suite.routes[route_at];
    let expected_seed = episode_seed(result.seed, &suite.route_key(route_at));
    if expected_seed != result.episode_seed || route.town != result.town {
        return Err(EvalError::Episode {
            route: format!("{}/{}", result.suite, result.route_id),
            seed: result.seed,
            what: format!(
                "the result says episode seed {} in {}, but route `{}` of suite `{}` gives {} in \
                 {}: it was written by another suite",
                result.episode_seed, result.town, route.id, suite.name, expected_seed, route.town
            ),
        });
    }
    let map = suite
        .maps
        .get(&route.town)
        .ok_or_else(|| EvalError::Episode {
            route: format!("{}/{}", result.suite, result.route_id),
            seed: result.seed,
            what: format!("the suite has no map of {}", route.town),
        })?;
    let roads = Arc::new(Roads::new(Arc::clone(map)));
    let entry = registry.get(&result.agent)?;
    let spec = EpisodeSpec {
        agent: &result.agent,
        traffic: result.traffic,
        protocol: result.protocol,
        suite: &suite.name,
        route,
        map,
        seed: result.seed,
        episode_seed: result.episode_seed,
    };
    let keep = (options.history_s / (FRAME_EVERY as f64 * tarmac_sim::DT)).ceil() as usize + 1;
    let mut frames: VecDeque<Frame> = VecDeque::new();
    let mut standstills: Vec<Standstill> = Vec::new();
    let mut collisions: Vec<CollisionReport> = Vec::new();
    let mut moments: Vec<Moment> = Vec::new();
    let mut at: Vec<f64> = options.at.clone();
    at.sort_by(f64::total_cmp);
    let mut at = at.into_iter().peekable();
    let mut still_since: Option<f64> = None;
    let mut open = false;
    let moment = |world: &World| Moment {
        t: world.time(),
        chain: world.wait_chain(EGO_ID, options.max_links),
        held_up: held_up_by_ego(world),
    };
    let replayed =
        crate::episode::drive_watched(&spec, &roads, scenario, &entry, |world, step| {
            let t = world.time();
            let Some(ego) = step.ego else { return };
            // Standstills.
            if ego.v.abs() < STILL_SPEED {
                let since = *still_since.get_or_insert(t);
                if !open && t - since >= options.still_s {
                    open = true;
                    let label = format!("standstill-{}", standstills.len() + 1);
                    on_moment(world, &label);
                    standstills.push(Standstill {
                        from_s: since,
                        to_s: t,
                        until_end: false,
                        early: moment(world),
                        at_end: None,
                    });
                }
            } else {
                still_since = None;
                open = false;
            }
            let n = standstills.len();
            if open && let Some(s) = standstills.last_mut() {
                s.to_s = t;
                if step.route_end.is_some() {
                    s.until_end = true;
                    on_moment(world, &format!("standstill-{n}-end"));
                    s.at_end = Some(moment(world));
                }
            }
            // Requested times.
            while at.peek().is_some_and(|&a| a <= t) {
                at.next();
                on_moment(world, &format!("at-{t:.1}s"));
                moments.push(moment(world));
            }
            // Collisions, with the history before them.
            for other in step.events.iter().filter_map(|e| e.other) {
                let k = collisions.len() + 1;
                for f in &frames {
                    on_moment(&f.world, &format!("collision-{k}-before-{:.1}s", t - f.t));
                }
                on_moment(world, &format!("collision-{k}"));
                let now = Frame::of(world);
                collisions.push(collision_report(other.id, other.kind, &frames, &now));
            }
            if world.steps().is_multiple_of(FRAME_EVERY) {
                frames.push_back(Frame::of(world));
                while frames.len() > keep {
                    frames.pop_front();
                }
            }
        })?;
    Ok(Explanation {
        agent: result.agent.clone(),
        suite: result.suite.clone(),
        route_id: result.route_id.clone(),
        town: result.town.clone(),
        seed: result.seed,
        end: result.end,
        driving_score: result.driving_score,
        replay_matches: replayed.state_hash == result.state_hash,
        standstills,
        collisions,
        moments,
    })
}

/// The report of a contact with actor `other` at frame `now`, with `history` before it.
fn collision_report(
    other: u32,
    kind: ObjectKind,
    history: &VecDeque<Frame>,
    now: &Frame,
) -> CollisionReport {
    let ego = now.actor(EGO_ID).unwrap_or([0.0; 4]);
    let them = now.actor(other);
    let (ego_closing, other_closing) = match them {
        Some(o) => {
            let (dx, dy) = (o[0] - ego[0], o[1] - ego[1]);
            let d = dx.hypot(dy).max(1e-9);
            let (ux, uy) = (dx / d, dy / d);
            let toward = |a: [f64; 4], sign: f64| sign * a[3] * (a[2].cos() * ux + a[2].sin() * uy);
            (toward(ego, 1.0).max(0.0), toward(o, -1.0).max(0.0))
        }
        // A static obstacle does not move.
        None => {
            let speed = ego[3];
            (speed, 0.0)
        }
    };
    let moved_into = if ego_closing > 2.0 * other_closing {
        Mover::Ego
    } else if other_closing > 2.0 * ego_closing {
        Mover::Other
    } else {
        Mover::Both
    };
    let snapshot = |f: &Frame| Snapshot {
        t: f.t,
        ego: f.actor(EGO_ID).unwrap_or([0.0; 4]),
        other: f.actor(other),
        ego_why: f.ego_why.clone(),
    };
    CollisionReport {
        t: now.t,
        other,
        kind,
        moved_into,
        ego_closing,
        other_closing,
        history: history.iter().chain([now]).map(snapshot).collect(),
    }
}
