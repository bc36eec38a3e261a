//! The planners from Python: `tarmac.GradientMPC`, `tarmac.GradCem`, `tarmac.Mppi` over the
//! differentiable cost with the kinematic bicycle, planning on a BEV, a start state and a target
//! and returning the plan, the predicted trajectory and the cost's breakdown.
//!
//! A planner keeps its warm start between calls, as it does driving (`reset()` forgets it).

use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tarmac_cost::io::{ActionWeights, TargetWeights};
use tarmac_cost::{Bev, ConstantWeights, CostParams, CostWeights, KinematicBicycle, Target, World};
use tarmac_plan::{GradCem, GradCemConfig, GradientMpc, MpcConfig, Mppi, MppiConfig};

use crate::cost::from_dict;
use crate::env::json_to_py;
use crate::tarmac_err;

/// The most samples, iterations and steps a planner from Python may ask for.
const MAX_SETTING: usize = 100_000;

fn check_sizes(sizes: &[(&str, usize)]) -> PyResult<()> {
    for &(name, v) in sizes {
        if v == 0 || v > MAX_SETTING {
            return Err(PyValueError::new_err(format!(
                "{name} = {v}: expected 1 to {MAX_SETTING}"
            )));
        }
    }
    Ok(())
}

/// One planner (module docs).
#[pyclass(unsendable, module = "tarmac._native")]
pub struct Planner {
    inner: Box<dyn tarmac_plan::Planner>,
    channels: usize,
    /// The planner's short name (`mpc`, `gradcem`, `mppi`).
    #[pyo3(get)]
    kind: &'static str,
}

#[pymethods]
impl Planner {
    /// A planner of `kind` (`mpc`, `gradcem`, `mppi`) with `settings` (the fields of its Rust
    /// config, `MpcConfig`, `GradCemConfig` or `MppiConfig`, defaults for the rest) and
    /// the cost's parameters in `tarmac.cost`'s schema (`weights` one per channel).
    #[new]
    #[pyo3(signature = (
        kind, settings = None, *,
        weights = None,
        target_weights = None,
        action_weights = None,
        ego_model = None,
        cost = None,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        kind: &str,
        settings: Option<Bound<'_, PyDict>>,
        weights: Option<Vec<f64>>,
        target_weights: Option<Bound<'_, PyDict>>,
        action_weights: Option<Bound<'_, PyDict>>,
        ego_model: Option<Bound<'_, PyDict>>,
        cost: Option<Bound<'_, PyDict>>,
    ) -> PyResult<Planner> {
        crate::guard(|| {
            let tw: TargetWeights = from_dict(py, "target_weights", target_weights.as_ref())?;
            let aw: ActionWeights = from_dict(py, "action_weights", action_weights.as_ref())?;
            let model: KinematicBicycle = from_dict(py, "ego_model", ego_model.as_ref())?;
            let params: CostParams = from_dict(py, "cost", cost.as_ref())?;
            let base = CostWeights::thesis_mpc();
            let w = CostWeights {
                class: weights.unwrap_or(base.class),
                location: tw.location,
                yaw: tw.yaw,
                acc_jerk: aw.acc_jerk,
                steer_jerk: aw.steer_jerk,
            };
            let channels = w.class.len();
            let weight_fn = Box::new(ConstantWeights(w));
            let bad = |e: tarmac_plan::PlanError| PyValueError::new_err(format!("{kind}: {e}"));
            let settings = settings.as_ref();
            let (inner, kind): (Box<dyn tarmac_plan::Planner>, &'static str) = match kind {
                "mpc" => {
                    let cfg: MpcConfig = from_dict(py, "settings", settings)?;
                    check_sizes(&[("horizon", cfg.horizon), ("iterations", cfg.iterations)])?;
                    let p = GradientMpc::new(model, params, weight_fn, cfg).map_err(bad)?;
                    (Box::new(p), "mpc")
                }
                "gradcem" => {
                    let cfg: GradCemConfig = from_dict(py, "settings", settings)?;
                    check_sizes(&[
                        ("horizon", cfg.horizon),
                        ("population", cfg.population),
                        ("cem_iterations", cfg.cem_iterations),
                        ("grad_iterations", cfg.grad_iterations),
                        ("elites", cfg.elites),
                    ])?;
                    let p = GradCem::new(model, params, weight_fn, cfg).map_err(bad)?;
                    (Box::new(p), "gradcem")
                }
                "mppi" => {
                    let cfg: MppiConfig = from_dict(py, "settings", settings)?;
                    check_sizes(&[
                        ("horizon", cfg.horizon),
                        ("samples", cfg.samples),
                        ("iterations", cfg.iterations),
                    ])?;
                    let p = Mppi::new(model, params, weight_fn, cfg).map_err(bad)?;
                    (Box::new(p), "mppi")
                }
                other => {
                    return Err(PyValueError::new_err(format!(
                        "planner '{other}': expected one of mpc, gradcem, mppi"
                    )));
                }
            };
            Ok(Planner {
                inner,
                channels,
                kind,
            })
        })
    }

    /// Plans from `state` (`[4]`, `x, y, yaw, v` in the BEV's ego frame) against `bev`
    /// (`uint8 [C, H, W]`, 0/1, SPEC §1 layout, at `meters_per_pixel`) towards `target` (`[2]`
    /// or `[3]`; a NaN heading drops the heading term), considering `prior` (`[T, 2]`) as one
    /// more start. Returns `actions [T, 2]`, `first_action [2]`, `trajectory [T, 4]`, `cost`
    /// and `breakdown` (the cost split by class, step and term).
    #[pyo3(signature = (bev, state, target, *, meters_per_pixel = 0.2, prior = None))]
    fn plan<'py>(
        &mut self,
        py: Python<'py>,
        bev: PyReadonlyArray3<'py, u8>,
        state: PyReadonlyArray1<'py, f64>,
        target: PyReadonlyArray1<'py, f64>,
        meters_per_pixel: f64,
        prior: Option<PyReadonlyArray2<'py, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        crate::guard(|| {
            let [c, h, w]: [usize; 3] = bev.shape().try_into().expect("3-D");
            if c != self.channels {
                return Err(PyValueError::new_err(format!(
                    "bev has {c} channels; the planner's weights have {}",
                    self.channels
                )));
            }
            let state = state.as_array();
            let target = target.as_array();
            if state.len() != 4 || !(target.len() == 2 || target.len() == 3) {
                return Err(PyValueError::new_err(format!(
                    "expected state [4] and target [2] or [3]; got state [{}], target [{}]",
                    state.len(),
                    target.len()
                )));
            }
            let data: Vec<u8> = bev.as_array().iter().copied().collect();
            if let Some(k) = data.iter().position(|&v| v > 1) {
                return Err(PyValueError::new_err(format!(
                    "bev[{}, {}, {}] is {}: BEV pixels are 0 or 1",
                    k / (h * w),
                    k % (h * w) / w,
                    k % w,
                    data[k]
                )));
            }
            let frame = Bev::from_vec(data, c, h, w, meters_per_pixel)
                .map_err(|e| PyValueError::new_err(format!("bev: {e}")))?;
            let s: [f64; 4] = [state[0], state[1], state[2], state[3]];
            let goal = Target {
                x: target[0],
                y: target[1],
                yaw: target.get(2).copied().filter(|y| !y.is_nan()),
            };
            if let Some(prior) = prior {
                let p = prior.as_array();
                if p.ncols() != 2 {
                    return Err(PyValueError::new_err(format!(
                        "prior must be [T, 2], got {:?}",
                        p.shape()
                    )));
                }
                let actions: Vec<[f64; 2]> = p.outer_iter().map(|r| [r[0], r[1]]).collect();
                self.inner.set_prior(&actions);
            }
            let world = World::Repeated(frame.view());
            let plan = self
                .inner
                .plan(&s, &world, &goal)
                .map_err(|e| PyValueError::new_err(format!("{}: {e}", self.kind)))?;
            let t = plan.actions.len();
            let actions = Array2::from_shape_fn((t, 2), |(i, j)| plan.actions[i][j]);
            let trajectory =
                Array2::from_shape_fn((plan.trajectory.len(), 4), |(i, j)| plan.trajectory[i][j]);
            let d = PyDict::new(py);
            d.set_item("actions", actions.into_pyarray(py))?;
            d.set_item(
                "first_action",
                Array1::from(plan.first_action.to_vec()).into_pyarray(py),
            )?;
            d.set_item("trajectory", trajectory.into_pyarray(py))?;
            d.set_item("cost", plan.cost)?;
            let breakdown = serde_json::to_value(&plan.breakdown).map_err(tarmac_err)?;
            d.set_item("breakdown", json_to_py(py, &breakdown)?)?;
            Ok(d)
        })
    }

    /// Forgets the warm start (at the start of an episode).
    fn reset(&mut self) {
        self.inner.reset();
    }
}
