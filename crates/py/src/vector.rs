//! `n` environments of one configuration stepped together on rayon threads with the GIL
//! released, their observations written into arrays allocated once (the Python class
//! `tarmac.VectorEnv` wraps it in Gymnasium's `VectorEnv` API).
//!
//! Autoreset is Gymnasium's next-step mode: the step after an environment's episode ended resets
//! it (with the seed the caller passes for it) instead of applying its action, and reports reward
//! 0, not terminated, not truncated and the reset's info. [`VectorEnv::reset_envs`] resets chosen
//! environments at once, for the same-step mode the Python layer offers.

use numpy::IntoPyArray;
use numpy::{PyArray1, PyArray2, PyArray3, PyArray4, PyArrayMethods, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;
use serde_json::Value;

use crate::core::{Settings, Slot, StepOutcome, Vectors};
use crate::env::{check_route, info_dict, json_to_py, picture, reset_info, settings};
use crate::tarmac_err;

/// The most environments one `VectorEnv` holds (each keeps a world and a BEV buffer).
pub const MAX_ENVS: usize = 4096;

/// The most bytes of BEV observations one `VectorEnv` allocates.
pub const MAX_OBS_BYTES: u128 = 8 << 30;

/// What one environment did in one vector step.
enum Did {
    /// Nothing (not selected): its observation is left as it was.
    Kept,
    /// Reset (autoreset, or a `reset` call).
    Reset,
    /// Stepped; the episode summary when it ended.
    Stepped(StepOutcome, Option<Value>),
}

/// The compiled core of `tarmac.VectorEnv`.
#[pyclass(unsendable, module = "tarmac._native")]
pub struct VectorEnv {
    settings: Settings,
    slots: Vec<Slot>,
    /// The route index each environment drives.
    routes: Vec<usize>,
    /// Whether each environment's episode ended on the previous step (autoreset on the next).
    ended: Vec<bool>,
    bev: Py<PyArray4<u8>>,
    ego: Py<PyArray2<f32>>,
    target: Py<PyArray2<f32>>,
    radar: Py<PyArray2<f32>>,
    situation: Py<PyArray1<i64>>,
}

impl VectorEnv {
    /// Runs `work` on every environment on rayon threads without the GIL, each writing its BEV
    /// into its slice of the shared array, then stores the vectors; an environment for which
    /// `work` returns [`Did::Kept`] keeps its observation.
    fn run_all<F>(&mut self, py: Python<'_>, work: F) -> PyResult<Vec<Did>>
    where
        F: Fn(usize, &Settings, &mut Slot) -> Result<Did, String> + Send + Sync,
    {
        let len = self.settings.bev_len();
        let bev = self.bev.bind(py);
        // SAFETY: the array is this object's, allocated in `new` and never resized; nothing else
        // in this process writes it, and the GIL is released only for this call's duration.
        let buf = unsafe { bev.as_slice_mut() }.map_err(tarmac_err)?;
        let settings = &self.settings;
        let slots = &mut self.slots;
        let one = |i: usize, slot: &mut Slot, out: &mut [u8]| {
            let did = work(i, settings, slot)?;
            if matches!(did, Did::Kept) {
                return Ok((did, None));
            }
            let v = slot.observe(out)?;
            Ok((did, Some(v)))
        };
        let results: Vec<Result<(Did, Option<Vectors>), String>> = py.detach(|| {
            if slots.len() == 1 {
                // One world: on this thread, without a hand-off to the pool and back.
                return vec![one(0, &mut slots[0], buf)];
            }
            slots
                .par_iter_mut()
                .zip(buf.par_chunks_mut(len.max(1)))
                .enumerate()
                .map(|(i, (slot, out))| one(i, slot, out))
                .collect()
        });
        let mut dids = Vec::with_capacity(results.len());
        let ego = self.ego.bind(py);
        let target = self.target.bind(py);
        let radar = self.radar.bind(py);
        let situation = self.situation.bind(py);
        // SAFETY: as above, the arrays are this object's own.
        let (e, t, r, s) = unsafe {
            (
                ego.as_slice_mut().map_err(tarmac_err)?,
                target.as_slice_mut().map_err(tarmac_err)?,
                radar.as_slice_mut().map_err(tarmac_err)?,
                situation.as_slice_mut().map_err(tarmac_err)?,
            )
        };
        for (i, res) in results.into_iter().enumerate() {
            let (did, v) = res.map_err(|m| tarmac_err(format!("environment {i}: {m}")))?;
            let Some(v) = v else {
                dids.push(did);
                continue;
            };
            e[4 * i..4 * i + 4].copy_from_slice(&v.ego);
            t[4 * i..4 * i + 4].copy_from_slice(&v.target);
            r[8 * i..8 * i + 8].copy_from_slice(&v.radar);
            s[i] = i64::from(v.situation);
            dids.push(did);
        }
        Ok(dids)
    }

    /// Environment `i`'s slot.
    fn slot(&self, i: usize) -> PyResult<&Slot> {
        let n = self.slots.len();
        self.slots
            .get(i)
            .ok_or_else(|| PyValueError::new_err(format!("environment {i}: there are {n}")))
    }

    fn check_seeds(&self, seeds: &[u64]) -> PyResult<()> {
        if seeds.len() != self.slots.len() {
            return Err(PyValueError::new_err(format!(
                "{} seeds for {} environments",
                seeds.len(),
                self.slots.len()
            )));
        }
        Ok(())
    }
}

#[pymethods]
impl VectorEnv {
    /// `n` environments with the settings of `tarmac._native.Env`; environment `i` drives route
    /// index `env_routes[i]` (default `i` modulo the suite's route count).
    #[new]
    #[pyo3(signature = (
        n,
        routes = "random-Town01-20",
        traffic = "regular",
        size = 192,
        meters_per_pixel = 0.2,
        channels = None,
        reward = "progress-penalty",
        max_steps = None,
        env_routes = None,
        assets = None,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        n: usize,
        routes: &str,
        traffic: &str,
        size: usize,
        meters_per_pixel: f64,
        channels: Option<Vec<String>>,
        reward: &str,
        max_steps: Option<u64>,
        env_routes: Option<Vec<usize>>,
        assets: Option<String>,
    ) -> PyResult<VectorEnv> {
        crate::guard(|| {
            if n == 0 || n > MAX_ENVS {
                return Err(PyValueError::new_err(format!(
                    "n = {n}: a VectorEnv holds 1 to {MAX_ENVS} environments"
                )));
            }
            let settings = settings(
                routes,
                traffic,
                size,
                meters_per_pixel,
                channels,
                reward,
                max_steps,
                false,
                assets,
            )?;
            let count = settings.suite.routes.len();
            let env_routes = match env_routes {
                None => (0..n).map(|i| i % count).collect(),
                Some(r) if r.len() != n => {
                    return Err(PyValueError::new_err(format!(
                        "env_routes has {} entries for {n} environments",
                        r.len()
                    )));
                }
                Some(r) => r
                    .into_iter()
                    .map(|i| check_route(&settings, i))
                    .collect::<PyResult<_>>()?,
            };
            let (c, h, w) = settings.bev_shape();
            let bytes = (n as u128) * (settings.bev_len() as u128);
            if bytes > MAX_OBS_BYTES {
                return Err(PyValueError::new_err(format!(
                    "{n} environments of {c}×{h}×{w} BEVs need {bytes} bytes of observations; at most {} are allowed",
                    MAX_OBS_BYTES
                )));
            }
            let slots = (0..n)
                .map(|_| Slot::new(&settings))
                .collect::<Result<_, _>>()
                .map_err(tarmac_err)?;
            Ok(VectorEnv {
                slots,
                routes: env_routes,
                ended: vec![false; n],
                bev: PyArray4::zeros(py, [n, c, h, w], false).unbind(),
                ego: PyArray2::zeros(py, [n, 4], false).unbind(),
                target: PyArray2::zeros(py, [n, 4], false).unbind(),
                radar: PyArray2::zeros(py, [n, 8], false).unbind(),
                situation: PyArray1::zeros(py, [n], false).unbind(),
                settings,
            })
        })
    }

    /// The number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// `(C, H, W)` of one observed BEV.
    #[getter]
    fn bev_shape(&self) -> (usize, usize, usize) {
        self.settings.bev_shape()
    }

    /// The observed channels' names, in frame order.
    #[getter]
    fn channels(&self) -> Vec<&'static str> {
        self.settings.channel_names()
    }

    /// The suite's route ids, in order.
    #[getter]
    fn route_ids(&self) -> Vec<String> {
        self.settings.route_ids()
    }

    /// The route index each environment drives.
    #[getter]
    fn env_routes(&self) -> Vec<usize> {
        self.routes.clone()
    }

    /// The observation arrays, written in place by every `reset` and `step`: a dict of `bev`
    /// `uint8 [n, C, H, W]`, `ego`, `target` `float32 [n, 4]`, `radar` `float32 [n, 8]`,
    /// `situation` `int64 [n]`.
    fn buffers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("bev", self.bev.bind(py))?;
        d.set_item("ego", self.ego.bind(py))?;
        d.set_item("target", self.target.bind(py))?;
        d.set_item("radar", self.radar.bind(py))?;
        d.set_item("situation", self.situation.bind(py))?;
        Ok(d)
    }

    /// Resets every environment: environment `i` with `seeds[i]` on route `routes[i]` (default:
    /// its route). Returns the reset infos, one dict per environment.
    #[pyo3(signature = (seeds, routes = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<u64>,
        routes: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyList>> {
        crate::guard(|| {
            self.check_seeds(&seeds)?;
            if let Some(r) = routes {
                if r.len() != self.slots.len() {
                    return Err(PyValueError::new_err(format!(
                        "{} routes for {} environments",
                        r.len(),
                        self.slots.len()
                    )));
                }
                self.routes = r
                    .into_iter()
                    .map(|i| check_route(&self.settings, i))
                    .collect::<PyResult<_>>()?;
            }
            let routes = self.routes.clone();
            self.run_all(py, |i, s, slot| {
                slot.reset(s, seeds[i], routes[i])?;
                Ok(Did::Reset)
            })?;
            self.ended.iter_mut().for_each(|e| *e = false);
            let infos = PyList::empty(py);
            for slot in &self.slots {
                infos.append(reset_info(py, &self.settings, slot)?)?;
            }
            Ok(infos)
        })
    }

    /// Resets the environments `indices` (each at most once) with `seeds` (one each) on their
    /// routes, leaving the others as they are: the same-step autoreset. Returns their reset infos,
    /// in the order of `indices`.
    fn reset_envs<'py>(
        &mut self,
        py: Python<'py>,
        indices: Vec<usize>,
        seeds: Vec<u64>,
    ) -> PyResult<Bound<'py, PyList>> {
        crate::guard(|| {
            let n = self.slots.len();
            if indices.len() != seeds.len() {
                return Err(PyValueError::new_err(format!(
                    "{} seeds for {} environments",
                    seeds.len(),
                    indices.len()
                )));
            }
            let mut seed_of = vec![None; n];
            for (&i, &s) in indices.iter().zip(&seeds) {
                if i >= n || seed_of[i].is_some() {
                    return Err(PyValueError::new_err(format!(
                        "environment index {i}: expected distinct indices below {n}"
                    )));
                }
                seed_of[i] = Some(s);
            }
            let routes = self.routes.clone();
            self.run_all(py, |i, s, slot| match seed_of[i] {
                Some(seed) => {
                    slot.reset(s, seed, routes[i])?;
                    Ok(Did::Reset)
                }
                None => Ok(Did::Kept),
            })?;
            let infos = PyList::empty(py);
            for &i in &indices {
                self.ended[i] = false;
                infos.append(reset_info(py, &self.settings, &self.slots[i])?)?;
            }
            Ok(infos)
        })
    }

    /// Steps every environment with its row of `actions` (`float64 [n, 2]`, `(acc, steer)`);
    /// an environment whose episode ended on the previous step is reset with its entry of
    /// `reset_seeds` instead. Returns `(rewards, terminated, truncated, infos)`; the observation
    /// is in [`VectorEnv::buffers`].
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
        reset_seeds: Vec<u64>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyList>,
    )> {
        crate::guard(|| {
            let n = self.slots.len();
            self.check_seeds(&reset_seeds)?;
            let a = actions.as_array();
            if a.shape() != [n, 2] {
                return Err(PyValueError::new_err(format!(
                    "actions must have shape ({n}, 2), got {:?}",
                    a.shape()
                )));
            }
            let a: Vec<[f64; 2]> = a.outer_iter().map(|r| [r[0], r[1]]).collect();
            if let Some(bad) = a
                .iter()
                .position(|r| !(r[0].is_finite() && r[1].is_finite()))
            {
                return Err(PyValueError::new_err(format!(
                    "action {bad} ({}, {}) is not finite",
                    a[bad][0], a[bad][1]
                )));
            }
            let ended = self.ended.clone();
            let routes = self.routes.clone();
            let dids = self.run_all(py, |i, s, slot| {
                if ended[i] {
                    slot.reset(s, reset_seeds[i], routes[i])?;
                    return Ok(Did::Reset);
                }
                let out = slot.step(s, a[i][0], a[i][1])?;
                let summary = if out.terminated || out.truncated {
                    Some(slot.summary(s, out.end)?)
                } else {
                    None
                };
                Ok(Did::Stepped(out, summary))
            })?;
            let mut rewards = vec![0.0; n];
            let mut terminated = vec![false; n];
            let mut truncated = vec![false; n];
            let infos = PyList::empty(py);
            for (i, did) in dids.iter().enumerate() {
                let slot = &self.slots[i];
                match did {
                    Did::Reset | Did::Kept => {
                        self.ended[i] = false;
                        infos.append(reset_info(py, &self.settings, slot)?)?;
                    }
                    Did::Stepped(out, summary) => {
                        rewards[i] = out.reward;
                        terminated[i] = out.terminated;
                        truncated[i] = out.truncated;
                        self.ended[i] = out.terminated || out.truncated;
                        let info =
                            info_dict(py, &self.settings, slot, Some(&out.score), &out.events)?;
                        if let Some(summary) = summary {
                            info.set_item("episode", json_to_py(py, summary)?)?;
                        }
                        infos.append(info)?;
                    }
                }
            }
            Ok((
                rewards.into_pyarray(py),
                terminated.into_pyarray(py),
                truncated.into_pyarray(py),
                infos,
            ))
        })
    }

    /// Environment `i`'s observed BEV as an RGB picture, `uint8 [H, W, 3]`.
    fn render<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        crate::guard(|| picture(py, self.slot(i)?))
    }

    /// Environment `i`'s world state hash (hex), the `state_hash` of `tarmac eval`.
    fn state_hash(&self, i: usize) -> PyResult<String> {
        crate::guard(|| self.slot(i)?.state_hash().map_err(tarmac_err))
    }
}
