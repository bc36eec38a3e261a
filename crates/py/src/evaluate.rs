//! Closed-loop evaluation from Python: `tarmac.evaluate(policy, ...)` runs a registry agent or a
//! Python callable over a suite's route × seed tasks with the runner of `tarmac eval`
//! (`tarmac_eval::evaluate_until`, stopped through `Stop`), so the result files, their names, sharding, resume, the merged
//! tables and the episode seeds are the CLI's.
//!
//! A Python policy is a non-privileged driver: each step it gets the observation dict of
//! `tarmac.DriveEnv` and returns `(acc, steer)`, applied as the environment applies an action.
//! Episodes run on the runner's threads; each policy call takes the GIL, the simulation and the
//! BEV run without it. The first exception a policy raises stops the run (no result is written
//! for the episodes it was in) and is re-raised; Ctrl-C stops it the same way. Completed
//! episodes' files stay, and running again resumes from them.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use numpy::{PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tarmac_drive::{Driver, Percept, PerceptConfig, Registry};
use tarmac_eval::{
    EvalError, Protocol, RESULTS_MD, RUNS_DIR, RunConfig, RunSummary, SeedRange, Shard,
    evaluate_until, merge_dir,
};
use tarmac_sim::Control;
use tarmac_sim::scenario::Scenario;

use crate::core::{action_control, write_observation};
use crate::env::{bev_config, json_to_py, load_suite, obs_dict, parse_traffic};
use crate::tarmac_err;

/// Why a run stops early: the first policy exception, or an interrupt.
#[derive(Default)]
struct Stop {
    requested: AtomicBool,
    error: Mutex<Option<PyErr>>,
}

impl Stop {
    fn stopped(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }

    /// Records `err` (the first one is kept) and stops the run.
    fn fail(&self, err: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        slot.get_or_insert(err);
        self.requested.store(true, Ordering::SeqCst);
    }
}

/// A Python callable as a driver.
struct PyPolicy {
    policy: Arc<Py<PyAny>>,
    percept: PerceptConfig,
    shape: (usize, usize, usize),
    stop: Arc<Stop>,
}

impl PyPolicy {
    fn act(&self, percept: &Percept<'_>) -> PyResult<Control> {
        Python::attach(|py| {
            let (c, h, w) = self.shape;
            let bev = PyArray3::<u8>::zeros(py, [c, h, w], false);
            // SAFETY: the array was just created here and no other reference to it exists.
            let buf = unsafe { bev.as_slice_mut() }.map_err(tarmac_err)?;
            let v = write_observation(percept, buf).map_err(tarmac_err)?;
            let obs = obs_dict(py, bev.into_any(), &v)?;
            let action = self.policy.bind(py).call1((obs,))?;
            let (acc, steer): (f64, f64) = action.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "the policy must return (acc, steer), two numbers; it returned {}",
                    action
                        .repr()
                        .map_or_else(|_| "an unprintable object".into(), |r| r.to_string())
                ))
            })?;
            if !(acc.is_finite() && steer.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "the policy returned a non-finite action ({acc}, {steer})"
                )));
            }
            Ok(action_control(acc, steer))
        })
    }
}

impl Driver for PyPolicy {
    fn name(&self) -> &str {
        "python"
    }

    fn perception(&self) -> PerceptConfig {
        self.percept.clone()
    }

    fn drive(&mut self, percept: &Percept<'_>) -> Control {
        if self.stop.stopped() {
            return Control::BRAKE;
        }
        self.act(percept).unwrap_or_else(|e| {
            self.stop.fail(e);
            Control::BRAKE
        })
    }
}

/// Runs a registry agent (`policy` a name) or a Python callable over `routes` × `seeds` into
/// `out`, as `tarmac eval` does; returns the run's counts and, for an unsharded run, the merged
/// report (`results.json`'s content; the tables are written beside it).
#[pyfunction]
#[pyo3(signature = (
    policy,
    routes,
    out,
    seeds = "0",
    traffic = "regular",
    name = None,
    jobs = 0,
    shard = None,
    halt_on_collision = false,
    size = 192,
    meters_per_pixel = 0.2,
    channels = None,
    assets = None,
))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate<'py>(
    py: Python<'py>,
    policy: Bound<'py, PyAny>,
    routes: &str,
    out: PathBuf,
    seeds: &str,
    traffic: &str,
    name: Option<String>,
    jobs: usize,
    shard: Option<String>,
    halt_on_collision: bool,
    size: usize,
    meters_per_pixel: f64,
    channels: Option<Vec<String>>,
    assets: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    crate::guard(|| {
        let traffic = parse_traffic(traffic)?;
        let seeds: SeedRange = seeds
            .parse()
            .map_err(|e: EvalError| PyValueError::new_err(e.to_string()))?;
        let shard = Shard::resolve(shard.as_deref(), |k| std::env::var(k).ok())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let stop = Arc::new(Stop::default());
        let (registry, agent) = if let Ok(agent) = policy.extract::<String>() {
            if name.is_some() {
                return Err(PyValueError::new_err(
                    "name= is for a Python policy; a registry agent keeps its registry name",
                ));
            }
            let registry = tarmac_learn::agents::registry();
            registry.get(&agent).map_err(tarmac_err)?;
            (registry, agent)
        } else if policy.is_callable() {
            let agent = match name {
                Some(n) => n,
                None => policy
                    .getattr("__name__")
                    .and_then(|n| n.extract::<String>())
                    .unwrap_or_else(|_| "python".into()),
            };
            if agent.is_empty() {
                return Err(PyValueError::new_err("name must not be empty"));
            }
            let bev = bev_config(size, meters_per_pixel, channels)?;
            let shape = (bev.num_channels(), bev.height, bev.width);
            let percept = PerceptConfig {
                frames: vec![bev],
                ..PerceptConfig::default()
            };
            tarmac_drive::Perceiver::new(percept.clone()).map_err(tarmac_err)?;
            let callable = Arc::new(policy.clone().unbind());
            let mut registry = Registry::new();
            let stop_for_build = Arc::clone(&stop);
            registry.register(&agent, "a Python policy", move |_| {
                Ok(Box::new(PyPolicy {
                    policy: Arc::clone(&callable),
                    percept: percept.clone(),
                    shape,
                    stop: Arc::clone(&stop_for_build),
                }))
            });
            (registry, agent)
        } else {
            return Err(PyTypeError::new_err(format!(
                "policy must be a registry agent's name or a callable obs -> (acc, steer), got {}",
                policy.get_type().name()?
            )));
        };
        let suite = load_suite(routes, assets)?;
        let cfg = RunConfig {
            agent: agent.clone(),
            traffic,
            protocol: if halt_on_collision {
                Protocol::HaltOnCollision
            } else {
                Protocol::Leaderboard
            },
            seeds,
            shard,
            jobs,
            out: out.clone(),
            progress: false,
        };
        let scenario = Scenario::default();
        let summary = run_interruptible(py, &stop, || {
            evaluate_until(&suite, &cfg, &registry, &scenario, &stop.requested)
        })?;
        if let Some(err) = stop.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err(err);
        }
        let summary = summary.map_err(tarmac_err)?;
        let d = PyDict::new(py);
        d.set_item("agent", &agent)?;
        d.set_item("suite", &suite.name)?;
        d.set_item("seeds", seeds.to_string())?;
        d.set_item("shard", shard.to_string())?;
        d.set_item("total", summary.total)?;
        d.set_item("in_shard", summary.in_shard)?;
        d.set_item("skipped", summary.skipped)?;
        d.set_item("ran", summary.ran)?;
        d.set_item("runs", out.join(RUNS_DIR))?;
        if shard.count == 1 {
            let report = merge_dir(&out).map_err(tarmac_err)?;
            let value = serde_json::to_value(&report).map_err(tarmac_err)?;
            d.set_item("report", json_to_py(py, &value)?)?;
            d.set_item("tables", out.join(RESULTS_MD))?;
        }
        Ok(d)
    })
}

/// Runs `run` on its own thread with the GIL released while this thread watches for Ctrl-C
/// (Python delivers signals to the main thread only); an interrupt stops the run through `stop`
/// and is raised once the run has wound down.
fn run_interruptible<F>(
    py: Python<'_>,
    stop: &Stop,
    run: F,
) -> PyResult<Result<RunSummary, EvalError>>
where
    F: FnOnce() -> Result<RunSummary, EvalError> + Send,
{
    std::thread::scope(|scope| {
        let handle = scope.spawn(run);
        let mut interrupted = None;
        while !handle.is_finished() {
            py.detach(|| std::thread::sleep(Duration::from_millis(20)));
            if interrupted.is_none()
                && let Err(e) = py.check_signals()
            {
                stop.requested.store(true, Ordering::SeqCst);
                interrupted = Some(e);
            }
        }
        let result = handle
            .join()
            .map_err(|_| tarmac_err("the evaluation thread panicked"))?;
        if let Some(e) = interrupted {
            return Err(e);
        }
        Ok(result)
    })
}
