//! The driving environment: one ego on one route of a suite, stepped by actions from Python, with
//! the percept as observation and a Leaderboard-shaped reward.
//!
//! Worlds, routes and episode seeds are those of `tarmac eval`: route `i` of suite `S` reset with
//! seed `s` builds the world `tarmac eval --routes S --seeds s` builds for that route (the
//! [`episode_seed`] of `s` and `S/ID`, the same scenario and traffic), so an episode driven here
//! with a registry agent ends with the CLI's `state_hash`.

use std::collections::BTreeMap;
use std::str::FromStr;
use std::sync::Arc;

use numpy::ndarray::{Array1, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde_json::Value;
use tarmac_bev::{BevConfig, Channel};
use tarmac_drive::{Perceiver, PerceptConfig};
use tarmac_eval::{Assets, EndReason, Suite, SuiteSpec, episode_seed, traffic_name};
use tarmac_sim::Control;
use tarmac_sim::agent::Observation;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::scoring::RouteScore;
use tarmac_sim::world::World;

use crate::tarmac_err;

/// The reward of one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reward {
    /// Route progress this step (fraction of the route) times the infraction penalty so far: the
    /// shape of CaRL's reward, summing to about the driving score / 100 over an episode.
    ProgressPenalty,
    /// Route progress this step (fraction of the route) alone.
    Progress,
    /// 0 until the episode ends, then the driving score / 100 (sparse).
    DrivingScore,
}

impl Reward {
    fn parse(name: &str) -> PyResult<Reward> {
        match name {
            "progress-penalty" => Ok(Reward::ProgressPenalty),
            "progress" => Ok(Reward::Progress),
            "driving-score" => Ok(Reward::DrivingScore),
            other => Err(PyValueError::new_err(format!(
                "reward '{other}': expected one of progress-penalty, progress, driving-score"
            ))),
        }
    }
}

/// One running episode.
pub(crate) struct Episode {
    pub(crate) world: World,
    route: usize,
    seed: u64,
    episode_seed: u64,
    /// Route completion (0–100) after the previous step, for the progress reward.
    completion: f64,
    /// Distance driven, m.
    distance: f64,
    /// Set once the route ended or the step cap was reached.
    done: bool,
}

/// The environment's compiled core (the Python class `tarmac.DriveEnv` wraps it).
#[pyclass(unsendable, module = "tarmac._native")]
pub struct Env {
    suite: Suite,
    roads: BTreeMap<String, Arc<Roads>>,
    scenario: Scenario,
    perceiver: Perceiver,
    reward: Reward,
    max_steps: Option<u64>,
    /// Whether privileged agents (the expert) may act in it.
    #[pyo3(get)]
    pub(crate) privileged: bool,
    pub(crate) episode: Option<Episode>,
}

impl Env {
    /// The running episode, or an error telling to reset first.
    pub(crate) fn running(&self) -> PyResult<&Episode> {
        self.episode
            .as_ref()
            .ok_or_else(|| tarmac_err("the environment has no episode: call reset() first"))
    }

    fn roads_of(&mut self, town: &str) -> PyResult<Arc<Roads>> {
        if let Some(r) = self.roads.get(town) {
            return Ok(Arc::clone(r));
        }
        let net = self
            .suite
            .maps
            .get(town)
            .ok_or_else(|| tarmac_err(format!("the suite has no map of {town}")))?;
        let roads = Arc::new(Roads::new(Arc::clone(net)));
        self.roads.insert(town.to_string(), Arc::clone(&roads));
        Ok(roads)
    }

    /// The observation dict of the running episode's world now.
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let episode = self
            .episode
            .as_ref()
            .ok_or_else(|| tarmac_err("the environment has no episode: call reset() first"))?;
        let obs =
            Observation::of(&episode.world).ok_or_else(|| tarmac_err("the world has no ego"))?;
        let percept = self
            .perceiver
            .perceive(&obs)
            .map_err(tarmac_err)?
            .ok_or_else(|| tarmac_err("the world has no ego"))?;
        let frame = percept.main().dense().map_err(tarmac_err)?;
        let (c, h, w) = (frame.channels(), frame.height(), frame.width());
        let bev = Array3::from_shape_vec((c, h, w), frame.data().to_vec())
            .map_err(|e| tarmac_err(format!("BEV frame shape: {e}")))?;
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
        let d = PyDict::new(py);
        d.set_item("bev", bev.into_pyarray(py))?;
        d.set_item(
            "ego",
            f32_array(
                py,
                &[ego.x as f32, ego.y as f32, ego.yaw as f32, ego.v as f32],
            ),
        )?;
        d.set_item("target", f32_array(py, &target))?;
        let radar: Vec<f32> = percept.radar.iter().map(|&r| r as f32).collect();
        d.set_item("radar", f32_array(py, &radar))?;
        d.set_item("situation", situation)?;
        Ok(d)
    }

    /// The step info: time, steps, the scores so far (`score`, computed once by the caller) and
    /// the step's infractions.
    fn info<'py>(
        &self,
        py: Python<'py>,
        score: Option<&RouteScore>,
        events: &[tarmac_sim::scoring::Infraction],
    ) -> PyResult<Bound<'py, PyDict>> {
        let episode = self.running()?;
        let world = &episode.world;
        let d = PyDict::new(py);
        d.set_item("t", world.time())?;
        d.set_item("steps", world.steps())?;
        d.set_item("route", self.suite.route_key(episode.route))?;
        d.set_item("seed", episode.seed)?;
        d.set_item("episode_seed", episode.episode_seed)?;
        if let Some(score) = score {
            d.set_item("route_completion", score.route_completion)?;
            d.set_item("infraction_penalty", score.infraction_penalty)?;
            d.set_item("driving_score", score.driving_score)?;
        }
        let events = serde_json::to_value(events).map_err(tarmac_err)?;
        d.set_item("infractions", json_to_py(py, &events)?)?;
        Ok(d)
    }

    /// The episode's Leaderboard scores and identity, the keys of a `tarmac eval` result file.
    fn summary(&self, end: Option<EndReason>) -> PyResult<Value> {
        let episode = self.running()?;
        let world = &episode.world;
        let score = world
            .score()
            .ok_or_else(|| tarmac_err("the world has no route"))?;
        let monitor = world
            .monitor()
            .ok_or_else(|| tarmac_err("the world has no route"))?;
        let infractions = world
            .scored_infractions()
            .ok_or_else(|| tarmac_err("the world has no route"))?;
        let route = &self.suite.routes[episode.route];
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
            "traffic": traffic_name(self.scenario.traffic),
            "suite": self.suite.name,
            "route_id": route.id,
            "town": route.town,
            "seed": episode.seed,
            "episode_seed": episode.episode_seed,
        }))
    }
}

/// The observation's situation code: 0 drive, 1 stop at red, 2 turn.
fn situation_index(s: tarmac_cost::Situation) -> u8 {
    match s {
        tarmac_cost::Situation::Drive => 0,
        tarmac_cost::Situation::StopAtRed => 1,
        tarmac_cost::Situation::Turn => 2,
    }
}

fn f32_array<'py>(py: Python<'py>, values: &[f32]) -> Bound<'py, PyArray1<f32>> {
    Array1::from(values.to_vec()).into_pyarray(py)
}

/// A JSON value as the equal Python object (dicts, lists, str, int, float, bool, None).
pub(crate) fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match (n.as_u64(), n.as_i64()) {
            (Some(u), _) => u.into_pyobject(py)?.into_any(),
            (None, Some(i)) => i.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let d = PyDict::new(py);
            for (k, item) in map {
                d.set_item(k, json_to_py(py, item)?)?;
            }
            d.into_any()
        }
    })
}

#[pymethods]
impl Env {
    /// An environment on the routes of `routes` (`lb1-devtest`, `lb1-training`,
    /// `random-<TOWN>-<N>`, `FILE.xml` or `FILE.xml:ID`) at `traffic` (`empty`, `regular`,
    /// `dense`), observing a `size` × `size` BEV at `meters_per_pixel` with `channels` (names of
    /// the channel table; all twelve by default).
    #[new]
    #[pyo3(signature = (
        routes = "random-Town01-20",
        traffic = "regular",
        size = 192,
        meters_per_pixel = 0.2,
        channels = None,
        reward = "progress-penalty",
        max_steps = None,
        privileged = false,
        assets = None,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        routes: &str,
        traffic: &str,
        size: usize,
        meters_per_pixel: f64,
        channels: Option<Vec<String>>,
        reward: &str,
        max_steps: Option<u64>,
        privileged: bool,
        assets: Option<String>,
    ) -> PyResult<Env> {
        let traffic: TrafficLevel =
            serde_json::from_value(Value::String(traffic.into())).map_err(|_| {
                PyValueError::new_err(format!(
                    "traffic '{traffic}': expected one of empty, regular, dense"
                ))
            })?;
        let channels = match channels {
            None => Channel::ALL.to_vec(),
            Some(names) => names
                .iter()
                .map(|n| {
                    Channel::from_name(n).ok_or_else(|| {
                        PyValueError::new_err(format!(
                            "channel '{n}': expected names of the channel table ({})",
                            Channel::ALL.map(|c| c.name()).join(", ")
                        ))
                    })
                })
                .collect::<PyResult<_>>()?,
        };
        let bev = BevConfig::new(size, size, meters_per_pixel, channels)
            .map_err(|e| PyValueError::new_err(format!("BEV settings: {e}")))?;
        if max_steps == Some(0) {
            return Err(PyValueError::new_err("max_steps must be positive"));
        }
        let reward = Reward::parse(reward)?;
        let root = assets.map_or_else(tarmac_learn::world::assets_dir, Into::into);
        let spec = SuiteSpec::from_str(routes).map_err(tarmac_err)?;
        let suite = Suite::load(&spec, &Assets::under(&root)).map_err(tarmac_err)?;
        if suite.routes.is_empty() {
            return Err(tarmac_err(format!("suite '{routes}' has no routes")));
        }
        let perceiver = Perceiver::new(PerceptConfig {
            frames: vec![bev],
            ..PerceptConfig::default()
        })
        .map_err(tarmac_err)?;
        Ok(Env {
            suite,
            roads: BTreeMap::new(),
            scenario: Scenario {
                traffic,
                ..Scenario::default()
            },
            perceiver,
            reward,
            max_steps,
            privileged,
            episode: None,
        })
    }

    /// `(C, H, W)` of the observed BEV.
    #[getter]
    fn bev_shape(&self) -> (usize, usize, usize) {
        let c = &self.perceiver.config().frames[0];
        (c.num_channels(), c.height, c.width)
    }

    /// The observed channels' names, in frame order.
    #[getter]
    fn channels(&self) -> Vec<&'static str> {
        self.perceiver.config().frames[0]
            .channels
            .iter()
            .map(|c| c.name())
            .collect()
    }

    /// The suite's name (`lb1-devtest`, `random-Town01-20`, the route file's stem, ...).
    #[getter]
    fn suite(&self) -> &str {
        &self.suite.name
    }

    /// The suite's route ids, in order (index them with `reset(route=...)`).
    #[getter]
    fn route_ids(&self) -> Vec<String> {
        self.suite.routes.iter().map(|r| r.id.clone()).collect()
    }

    /// Starts an episode on route index `route` with the world `tarmac eval --seeds seed` builds
    /// for it; returns `(observation, info)`.
    #[pyo3(signature = (seed, route = 0))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
        route: usize,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        if route >= self.suite.routes.len() {
            return Err(PyValueError::new_err(format!(
                "route index {route}: the suite has {} routes",
                self.suite.routes.len()
            )));
        }
        let r = self.suite.routes[route].clone();
        let roads = self.roads_of(&r.town)?;
        let key = self.suite.route_key(route);
        let episode_seed = episode_seed(seed, &key);
        let world = World::new(
            roads,
            &self.scenario,
            episode_seed,
            Some((*r.route).clone()),
        )
        .map_err(|e| tarmac_err(format!("{key}: {e}")))?;
        self.episode = Some(Episode {
            world,
            route,
            seed,
            episode_seed,
            completion: 0.0,
            distance: 0.0,
            done: false,
        });
        let obs = self.observe(py)?;
        let score = self.running()?.world.score();
        let info = self.info(py, score.as_ref(), &[])?;
        Ok((obs, info))
    }

    /// Applies `(acc, steer)` (each in [−1, 1]; acc > 0 throttle, < 0 brake) for one 50 ms step;
    /// returns `(observation, reward, terminated, truncated, info)`. `terminated` on the
    /// Leaderboard 1.0 endings (completed, deviated, blocked, timed out), `truncated` at
    /// `max_steps`; the last info carries `episode`, the episode's scores.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        acc: f64,
        steer: f64,
    ) -> PyResult<(Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>)> {
        if !(acc.is_finite() && steer.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "action ({acc}, {steer}) is not finite"
            )));
        }
        let max_steps = self.max_steps;
        let reward_kind = self.reward;
        let episode = self
            .episode
            .as_mut()
            .ok_or_else(|| tarmac_err("the environment has no episode: call reset() first"))?;
        if episode.done {
            return Err(tarmac_err("the episode has ended: call reset() first"));
        }
        let control = Control::from_action(acc.clamp(-1.0, 1.0), steer.clamp(-1.0, 1.0));
        let before = episode.world.ego_state();
        let result = episode.world.step(control);
        if let (Some(b), Some(a)) = (before, result.ego) {
            episode.distance += (a.x - b.x).hypot(a.y - b.y);
        }
        let score = episode
            .world
            .score()
            .ok_or_else(|| tarmac_err("the world has no route"))?;
        let progress = (score.route_completion - episode.completion) / 100.0;
        episode.completion = score.route_completion;
        let terminated = result.route_end.is_some();
        let truncated = !terminated && max_steps.is_some_and(|m| episode.world.steps() >= m);
        episode.done = terminated || truncated;
        let reward = match reward_kind {
            Reward::ProgressPenalty => progress * score.infraction_penalty,
            Reward::Progress => progress,
            Reward::DrivingScore if episode.done => score.driving_score / 100.0,
            Reward::DrivingScore => 0.0,
        };
        let done = episode.done;
        let obs = self.observe(py)?;
        let info = self.info(py, Some(&score), &result.events)?;
        if done {
            let summary = self.summary(result.route_end.map(EndReason::from))?;
            info.set_item("episode", json_to_py(py, &summary)?)?;
        }
        Ok((obs, reward, terminated, truncated, info))
    }

    /// The observed BEV as an RGB picture, `uint8 [H, W, 3]` (the legend of `tarmac bev render`).
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let episode = self
            .episode
            .as_ref()
            .ok_or_else(|| tarmac_err("the environment has no episode: call reset() first"))?;
        let obs = Observation::of(&episode.world).ok_or_else(|| tarmac_err("no ego"))?;
        let percept = self
            .perceiver
            .perceive(&obs)
            .map_err(tarmac_err)?
            .ok_or_else(|| tarmac_err("no ego"))?;
        let main = percept.main();
        let img = tarmac_bev::legend::to_rgb(main.packed(), &main.config().channels)
            .map_err(tarmac_err)?;
        let (w, h) = img.dimensions();
        Array3::from_shape_vec((h as usize, w as usize, 3), img.into_raw())
            .map(|a| a.into_pyarray(py))
            .map_err(|e| tarmac_err(format!("picture shape: {e}")))
    }

    /// The running episode's world state hash (hex), the `state_hash` of `tarmac eval`.
    fn state_hash(&self) -> PyResult<String> {
        Ok(format!("{:016x}", self.running()?.world.state_hash()))
    }
}
