//! The driving environment: one ego on one route of a suite, stepped by actions from Python, with
//! the percept as observation and a Leaderboard-shaped reward (the world and its scoring are
//! [`crate::core`]'s).

use std::str::FromStr;

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray3, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde_json::Value;
use tarmac_bev::{BevConfig, Channel};
use tarmac_drive::PerceptConfig;
use tarmac_eval::{Assets, Suite, SuiteSpec};
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::scoring::{Infraction, RouteScore};

use crate::core::{Reward, Settings, Slot, Vectors};
use crate::tarmac_err;

/// The traffic level named `name`.
pub(crate) fn parse_traffic(name: &str) -> PyResult<TrafficLevel> {
    serde_json::from_value(Value::String(name.into())).map_err(|_| {
        PyValueError::new_err(format!(
            "traffic '{name}': expected one of empty, regular, dense"
        ))
    })
}

/// The BEV of `size` × `size` pixels at `meters_per_pixel` with `channels` (names of the channel
/// table; all twelve when `None`).
pub(crate) fn bev_config(
    size: usize,
    meters_per_pixel: f64,
    channels: Option<Vec<String>>,
) -> PyResult<BevConfig> {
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
    BevConfig::new(size, size, meters_per_pixel, channels)
        .map_err(|e| PyValueError::new_err(format!("BEV settings: {e}")))
}

/// The suite `routes` under the assets directory `assets` (the checkout's, or
/// `$TARMAC_ASSETS`, when `None`).
pub(crate) fn load_suite(routes: &str, assets: Option<String>) -> PyResult<Suite> {
    let root = assets.map_or_else(tarmac_learn::world::assets_dir, Into::into);
    let spec = SuiteSpec::from_str(routes).map_err(tarmac_err)?;
    let suite = Suite::load(&spec, &Assets::under(&root)).map_err(tarmac_err)?;
    if suite.routes.is_empty() {
        return Err(tarmac_err(format!("suite '{routes}' has no routes")));
    }
    Ok(suite)
}

/// The environment settings of the constructor arguments shared by `Env` and `VectorEnv`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn settings(
    routes: &str,
    traffic: &str,
    size: usize,
    meters_per_pixel: f64,
    channels: Option<Vec<String>>,
    reward: &str,
    max_steps: Option<u64>,
    privileged: bool,
    assets: Option<String>,
) -> PyResult<Settings> {
    let traffic = parse_traffic(traffic)?;
    let bev = bev_config(size, meters_per_pixel, channels)?;
    if max_steps == Some(0) {
        return Err(PyValueError::new_err("max_steps must be positive"));
    }
    let reward = Reward::parse(reward).map_err(PyValueError::new_err)?;
    let suite = load_suite(routes, assets)?;
    let percept = PerceptConfig {
        frames: vec![bev],
        ..PerceptConfig::default()
    };
    // Checks the percept settings once, before any slot exists.
    tarmac_drive::Perceiver::new(percept.clone()).map_err(tarmac_err)?;
    let scenario = Scenario {
        traffic,
        ..Scenario::default()
    };
    Ok(Settings::new(
        suite, scenario, percept, reward, max_steps, privileged,
    ))
}

/// A route index checked against the suite.
pub(crate) fn check_route(s: &Settings, route: usize) -> PyResult<usize> {
    let n = s.suite.routes.len();
    if route >= n {
        return Err(PyValueError::new_err(format!(
            "route index {route}: the suite has {n} routes"
        )));
    }
    Ok(route)
}

pub(crate) fn f32_array<'py>(py: Python<'py>, values: &[f32]) -> Bound<'py, PyArray1<f32>> {
    Array1::from(values.to_vec()).into_pyarray(py)
}

/// The observation dict of a BEV array and its vectors.
pub(crate) fn obs_dict<'py>(
    py: Python<'py>,
    bev: Bound<'py, PyAny>,
    v: &Vectors,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("bev", bev)?;
    d.set_item("ego", f32_array(py, &v.ego))?;
    d.set_item("target", f32_array(py, &v.target))?;
    d.set_item("radar", f32_array(py, &v.radar))?;
    d.set_item("situation", v.situation)?;
    Ok(d)
}

/// The step info of `slot`'s episode: time, steps, identity, the scores so far (`score`) and the
/// step's infractions.
pub(crate) fn info_dict<'py>(
    py: Python<'py>,
    s: &Settings,
    slot: &Slot,
    score: Option<&RouteScore>,
    events: &[Infraction],
) -> PyResult<Bound<'py, PyDict>> {
    let episode = slot.running().map_err(tarmac_err)?;
    let world = &episode.world;
    let d = PyDict::new(py);
    d.set_item("t", world.time())?;
    d.set_item("steps", world.steps())?;
    d.set_item("route", s.suite.route_key(episode.route))?;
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

/// The info of a reset: identity and the scores at the start.
pub(crate) fn reset_info<'py>(
    py: Python<'py>,
    s: &Settings,
    slot: &Slot,
) -> PyResult<Bound<'py, PyDict>> {
    let score = slot.running().map_err(tarmac_err)?.world.score();
    info_dict(py, s, slot, score.as_ref(), &[])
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

/// `slot`'s last observed BEV as an RGB picture, `uint8 [H, W, 3]`.
pub(crate) fn picture<'py>(py: Python<'py>, slot: &Slot) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let (w, h, rgb) = slot.render().map_err(tarmac_err)?;
    numpy::ndarray::Array3::from_shape_vec((h, w, 3), rgb)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| tarmac_err(format!("picture shape: {e}")))
}

/// Checks that an action is finite.
pub(crate) fn check_action(acc: f64, steer: f64) -> PyResult<()> {
    if !(acc.is_finite() && steer.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "action ({acc}, {steer}) is not finite"
        )));
    }
    Ok(())
}

/// The environment's compiled core (the Python class `tarmac.DriveEnv` wraps it).
#[pyclass(unsendable, module = "tarmac._native")]
pub struct Env {
    pub(crate) settings: Settings,
    pub(crate) slot: Slot,
}

impl Env {
    /// Whether privileged agents (the expert) may act in it.
    pub(crate) fn privileged(&self) -> bool {
        self.settings.privileged
    }

    /// A fresh observation dict of the running episode's world now.
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (c, h, w) = self.settings.bev_shape();
        let bev = PyArray3::<u8>::zeros(py, [c, h, w], false);
        // SAFETY: the array was just created here and no other reference to it exists.
        let buf = unsafe { bev.as_slice_mut() }.map_err(tarmac_err)?;
        let v = self.slot.observe(buf).map_err(tarmac_err)?;
        obs_dict(py, bev.into_any(), &v)
    }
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
        crate::guard(|| {
            let settings = settings(
                routes,
                traffic,
                size,
                meters_per_pixel,
                channels,
                reward,
                max_steps,
                privileged,
                assets,
            )?;
            let slot = Slot::new(&settings).map_err(tarmac_err)?;
            Ok(Env { settings, slot })
        })
    }

    /// Whether privileged agents (the expert) may act in it.
    #[getter(privileged)]
    fn privileged_getter(&self) -> bool {
        self.settings.privileged
    }

    /// `(C, H, W)` of the observed BEV.
    #[getter]
    fn bev_shape(&self) -> (usize, usize, usize) {
        self.settings.bev_shape()
    }

    /// The observed channels' names, in frame order.
    #[getter]
    fn channels(&self) -> Vec<&'static str> {
        self.settings.channel_names()
    }

    /// The suite's name (`lb1-devtest`, `random-Town01-20`, the route file's stem, ...).
    #[getter]
    fn suite(&self) -> &str {
        &self.settings.suite.name
    }

    /// The suite's route ids, in order (index them with `reset(route=...)`).
    #[getter]
    fn route_ids(&self) -> Vec<String> {
        self.settings.route_ids()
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
        crate::guard(|| {
            let route = check_route(&self.settings, route)?;
            self.slot
                .reset(&self.settings, seed, route)
                .map_err(tarmac_err)?;
            let obs = self.observe(py)?;
            let info = reset_info(py, &self.settings, &self.slot)?;
            Ok((obs, info))
        })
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
        crate::guard(|| {
            check_action(acc, steer)?;
            let out = self
                .slot
                .step(&self.settings, acc, steer)
                .map_err(tarmac_err)?;
            let obs = self.observe(py)?;
            let info = info_dict(
                py,
                &self.settings,
                &self.slot,
                Some(&out.score),
                &out.events,
            )?;
            if out.terminated || out.truncated {
                let summary = self
                    .slot
                    .summary(&self.settings, out.end)
                    .map_err(tarmac_err)?;
                info.set_item("episode", json_to_py(py, &summary)?)?;
            }
            Ok((obs, out.reward, out.terminated, out.truncated, info))
        })
    }

    /// The observed BEV as an RGB picture, `uint8 [H, W, 3]` (the legend of `tarmac bev render`).
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        crate::guard(|| picture(py, &self.slot))
    }

    /// The running episode's world state hash (hex), the `state_hash` of `tarmac eval`.
    fn state_hash(&self) -> PyResult<String> {
        crate::guard(|| self.slot.state_hash().map_err(tarmac_err))
    }
}
