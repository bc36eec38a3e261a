//! The environment's core, free of Python: the settings one configuration shares
//! ([`Settings`]) and one world slot ([`Slot`]) that resets, steps, scores and writes its
//! observation into caller-owned buffers. [`crate::env::Env`] holds one slot,
//! [`crate::vector::VectorEnv`] many, stepped on rayon threads without the GIL.
//!
//! Worlds, routes and episode seeds are those of `tarmac eval`: route `i` of suite `S` reset with
//! seed `s` builds the world `tarmac eval --routes S --seeds s` builds for that route (the
//! [`episode_seed`] of `s` and `S/ID`, the same scenario and traffic), so an episode driven here
//! with a registry agent ends with the CLI's `state_hash`.

use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};

use serde_json::Value;
use tarmac_bev::BevConfig;
use tarmac_drive::{Perceiver, Percept, PerceptConfig};
use tarmac_eval::{EndReason, Suite, episode_seed, traffic_name};
use tarmac_sim::Control;
use tarmac_sim::agent::Observation;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::scoring::{Infraction, RouteScore};
use tarmac_sim::world::World;

/// The reward of one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Reward {
    /// Route progress this step (fraction of the route) times the infraction penalty so far: the
    /// shape of CaRL's reward, summing to about the driving score / 100 over an episode.
    ProgressPenalty,
    /// Route progress this step (fraction of the route) alone.
    Progress,
    /// 0 until the episode ends, then the driving score / 100 (sparse).
    DrivingScore,
}

impl Reward {
    /// The reward named `name`, or the message listing the names.
    pub(crate) fn parse(name: &str) -> Result<Reward, String> {
        match name {
            "progress-penalty" => Ok(Reward::ProgressPenalty),
            "progress" => Ok(Reward::Progress),
            "driving-score" => Ok(Reward::DrivingScore),
            other => Err(format!(
                "reward '{other}': expected one of progress-penalty, progress, driving-score"
            )),
        }
    }
}

/// What every environment of one configuration shares.
pub(crate) struct Settings {
    /// The routes (and their maps).
    pub(crate) suite: Suite,
    /// The simulator's road view of each town of the suite, built on first use.
    roads: BTreeMap<String, OnceLock<Arc<Roads>>>,
    /// Traffic level and the rest of the world's settings.
    pub(crate) scenario: Scenario,
    /// What each step's observation renders (one frame, the BEV).
    pub(crate) percept: PerceptConfig,
    /// The reward.
    pub(crate) reward: Reward,
    /// The step cap (truncation), if any.
    pub(crate) max_steps: Option<u64>,
    /// Whether privileged agents (the expert) may act in it.
    pub(crate) privileged: bool,
}

impl Settings {
    /// Settings over `suite` (which must have routes); the BEV is `percept`'s first frame.
    pub(crate) fn new(
        suite: Suite,
        scenario: Scenario,
        percept: PerceptConfig,
        reward: Reward,
        max_steps: Option<u64>,
        privileged: bool,
    ) -> Settings {
        let roads = suite
            .maps
            .keys()
            .map(|t| (t.clone(), OnceLock::new()))
            .collect();
        Settings {
            suite,
            roads,
            scenario,
            percept,
            reward,
            max_steps,
            privileged,
        }
    }

    /// The road view of `town`, built once and shared by every slot.
    fn roads_of(&self, town: &str) -> Result<Arc<Roads>, String> {
        let cell = self
            .roads
            .get(town)
            .ok_or_else(|| format!("the suite has no map of {town}"))?;
        let net = &self.suite.maps[town];
        Ok(Arc::clone(
            cell.get_or_init(|| Arc::new(Roads::new(Arc::clone(net)))),
        ))
    }

    /// The observed BEV's configuration.
    pub(crate) fn bev(&self) -> &BevConfig {
        &self.percept.frames[0]
    }

    /// `(C, H, W)` of the observed BEV.
    pub(crate) fn bev_shape(&self) -> (usize, usize, usize) {
        let c = self.bev();
        (c.num_channels(), c.height, c.width)
    }

    /// The observed channels' names, in frame order.
    pub(crate) fn channel_names(&self) -> Vec<&'static str> {
        self.bev().channels.iter().map(|c| c.name()).collect()
    }

    /// The suite's route ids, in order.
    pub(crate) fn route_ids(&self) -> Vec<String> {
        self.suite.routes.iter().map(|r| r.id.clone()).collect()
    }

    /// Bytes of one observed BEV, `C·H·W`.
    pub(crate) fn bev_len(&self) -> usize {
        let (c, h, w) = self.bev_shape();
        c * h * w
    }
}

/// The observation's vectors besides the BEV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Vectors {
    /// World `x, y` (m), heading (rad), speed (m/s).
    pub(crate) ego: [f32; 4],
    /// The route target in the ego frame (`x` forward, `y` left, m; heading, rad) and the
    /// desired speed (m/s); zeros without a target.
    pub(crate) target: [f32; 4],
    /// The radar ring's ranges (m, 0 = nothing).
    pub(crate) radar: [f32; 8],
    /// 0 drive, 1 stop at a red light, 2 turn.
    pub(crate) situation: u8,
}

/// The observation of `percept`: its main frame's dense bytes into `bev` (length `C·H·W`) and
/// the vectors returned.
pub(crate) fn write_observation(percept: &Percept<'_>, bev: &mut [u8]) -> Result<Vectors, String> {
    let frame = percept.main().dense().map_err(|e| e.to_string())?;
    let data = frame.data();
    if data.len() != bev.len() {
        return Err(format!(
            "BEV buffer holds {} bytes, the frame has {}",
            bev.len(),
            data.len()
        ));
    }
    bev.copy_from_slice(data);
    let ego = percept.ego;
    let (target, situation) = match &percept.route {
        Some(r) => (
            [
                r.target.x as f32,
                r.target.y as f32,
                r.target.yaw.unwrap_or(0.0) as f32,
                r.desired_speed as f32,
            ],
            situation_index(r.situation),
        ),
        None => ([0.0; 4], 0),
    };
    Ok(Vectors {
        ego: [ego.x as f32, ego.y as f32, ego.yaw as f32, ego.v as f32],
        target,
        radar: percept.radar.map(|r| r as f32),
        situation,
    })
}

/// The observation's situation code: 0 drive, 1 stop at red, 2 turn.
fn situation_index(s: tarmac_cost::Situation) -> u8 {
    match s {
        tarmac_cost::Situation::Drive => 0,
        tarmac_cost::Situation::StopAtRed => 1,
        tarmac_cost::Situation::Turn => 2,
    }
}

/// The control of a model action `(acc, steer)`, each clamped to [−1, 1] (acc > 0 throttle,
/// < 0 brake): what the environment applies and what a Python policy's action becomes.
pub(crate) fn action_control(acc: f64, steer: f64) -> Control {
    Control::from_action(acc.clamp(-1.0, 1.0), steer.clamp(-1.0, 1.0))
}

/// One running episode.
pub(crate) struct Episode {
    pub(crate) world: World,
    pub(crate) route: usize,
    pub(crate) seed: u64,
    pub(crate) episode_seed: u64,
    /// Route completion (0–100) after the previous step, for the progress reward.
    completion: f64,
    /// Distance driven, m.
    distance: f64,
    /// Set once the route ended or the step cap was reached.
    pub(crate) done: bool,
}

/// What one step did.
pub(crate) struct StepOutcome {
    pub(crate) reward: f64,
    /// Ended on a Leaderboard 1.0 ending.
    pub(crate) terminated: bool,
    /// Stopped at the step cap.
    pub(crate) truncated: bool,
    /// The scores after the step.
    pub(crate) score: RouteScore,
    /// The step's infractions.
    pub(crate) events: Vec<Infraction>,
    /// The Leaderboard ending, on the step the route ended.
    pub(crate) end: Option<EndReason>,
}

/// The error of a slot asked for an episode before its first reset.
fn no_episode() -> String {
    "the environment has no episode: call reset() first".into()
}

/// One world and its perceiver.
pub(crate) struct Slot {
    perceiver: Perceiver,
    pub(crate) episode: Option<Episode>,
}

impl Slot {
    /// A slot without an episode.
    pub(crate) fn new(settings: &Settings) -> Result<Slot, String> {
        Ok(Slot {
            perceiver: Perceiver::new(settings.percept.clone()).map_err(|e| e.to_string())?,
            episode: None,
        })
    }

    /// The running episode, or the message telling to reset first.
    pub(crate) fn running(&self) -> Result<&Episode, String> {
        self.episode.as_ref().ok_or_else(no_episode)
    }

    /// Starts an episode on route index `route` (in range) with the world `tarmac eval --seeds
    /// seed` builds for it.
    pub(crate) fn reset(&mut self, s: &Settings, seed: u64, route: usize) -> Result<(), String> {
        let r = &s.suite.routes[route];
        let roads = s.roads_of(&r.town)?;
        let key = s.suite.route_key(route);
        let episode_seed = episode_seed(seed, &key);
        let world = World::new(roads, &s.scenario, episode_seed, Some((*r.route).clone()))
            .map_err(|e| format!("{key}: {e}"))?;
        self.episode = Some(Episode {
            world,
            route,
            seed,
            episode_seed,
            completion: 0.0,
            distance: 0.0,
            done: false,
        });
        Ok(())
    }

    /// Applies the finite action `(acc, steer)` for one 50 ms step.
    pub(crate) fn step(
        &mut self,
        s: &Settings,
        acc: f64,
        steer: f64,
    ) -> Result<StepOutcome, String> {
        let episode = self.episode.as_mut().ok_or_else(no_episode)?;
        if episode.done {
            return Err("the episode has ended: call reset() first".into());
        }
        let before = episode.world.ego_state();
        let result = episode.world.step(action_control(acc, steer));
        if let (Some(b), Some(a)) = (before, result.ego) {
            episode.distance += (a.x - b.x).hypot(a.y - b.y);
        }
        let score = episode
            .world
            .score()
            .ok_or_else(|| "the world has no route".to_string())?;
        let progress = (score.route_completion - episode.completion) / 100.0;
        episode.completion = score.route_completion;
        let terminated = result.route_end.is_some();
        let truncated = !terminated && s.max_steps.is_some_and(|m| episode.world.steps() >= m);
        episode.done = terminated || truncated;
        let reward = match s.reward {
            Reward::ProgressPenalty => progress * score.infraction_penalty,
            Reward::Progress => progress,
            Reward::DrivingScore if episode.done => score.driving_score / 100.0,
            Reward::DrivingScore => 0.0,
        };
        Ok(StepOutcome {
            reward,
            terminated,
            truncated,
            score,
            events: result.events,
            end: result.route_end.map(EndReason::from),
        })
    }

    /// Perceives the running episode's world now: the BEV into `bev` (length `C·H·W`), the
    /// vectors returned.
    pub(crate) fn observe(&mut self, bev: &mut [u8]) -> Result<Vectors, String> {
        let episode = self.episode.as_ref().ok_or_else(no_episode)?;
        let obs = Observation::of(&episode.world).ok_or("the world has no ego")?;
        let percept = self
            .perceiver
            .perceive(&obs)
            .map_err(|e| e.to_string())?
            .ok_or("the world has no ego")?;
        write_observation(&percept, bev)
    }

    /// The last observed BEV as an RGB picture `(width, height, bytes)` (the legend of `tarmac
    /// bev render`), from the frame [`Slot::observe`] rendered: every reset and step observes.
    pub(crate) fn render(&self) -> Result<(usize, usize, Vec<u8>), String> {
        self.running()?;
        let main = self
            .perceiver
            .last_main()
            .ok_or("nothing was observed yet")?;
        let img = tarmac_bev::legend::to_rgb(main.packed(), &main.config().channels)
            .map_err(|e| e.to_string())?;
        let (w, h) = img.dimensions();
        Ok((w as usize, h as usize, img.into_raw()))
    }

    /// The running episode's world state hash (hex), the `state_hash` of `tarmac eval`.
    pub(crate) fn state_hash(&self) -> Result<String, String> {
        Ok(format!("{:016x}", self.running()?.world.state_hash()))
    }

    /// The episode's Leaderboard scores and identity, the keys of a `tarmac eval` result file.
    pub(crate) fn summary(&self, s: &Settings, end: Option<EndReason>) -> Result<Value, String> {
        let episode = self.running()?;
        let world = &episode.world;
        let no_route = || "the world has no route".to_string();
        let score = world.score().ok_or_else(no_route)?;
        let monitor = world.monitor().ok_or_else(no_route)?;
        let infractions = world.scored_infractions().ok_or_else(no_route)?;
        let route = &s.suite.routes[episode.route];
        Ok(serde_json::json!({
            "route_completion": score.route_completion,
            "infraction_penalty": score.infraction_penalty,
            "driving_score": score.driving_score,
            "infractions": infractions,
            "infractions_per_km": score.infractions_per_km,
            "distance_m": episode.distance,
            "steps": world.steps(),
            "end": end,
            "route_length_m": monitor.length(),
            "sim_time_s": world.time(),
            "state_hash": format!("{:016x}", world.state_hash()),
            "traffic": traffic_name(s.scenario.traffic),
            "suite": s.suite.name,
            "route_id": route.id,
            "town": route.town,
            "seed": episode.seed,
            "episode_seed": episode.episode_seed,
        }))
    }
}
