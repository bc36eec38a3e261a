//! `tarmac.cost`: the driving cost of thesis §3.3 and its analytic gradient with respect to the
//! actions, batched over a leading dimension and evaluated on Rust threads with the GIL released.
//!
//! Each batch element is exactly a `tarmac cost eval` request (the `f64` engine, the same
//! defaults and parameter names), so the two agree to the bit.

use std::path::PathBuf;

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyReadonlyArray2, PyReadonlyArray3, PyReadonlyArray4, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use serde::de::DeserializeOwned;
use tarmac_cost::io::{ActionWeights, CostEvalOutput, CostEvalRequest, TargetWeights};
use tarmac_cost::{Bev, CostParams, CostWeights, KinematicBicycle, Target};

use crate::tarmac_err;

/// Most batch elements per call (each is a full request).
const MAX_BATCH: usize = 65_536;

/// Most steps per action sequence (the cost is linear in T; the planners use 10).
const MAX_STEPS: usize = 1_000;

/// A parameter dict in the `cost eval` JSON schema, as the Rust struct (defaults for `None`).
pub(crate) fn from_dict<T: DeserializeOwned + Default>(
    py: Python<'_>,
    name: &str,
    dict: Option<&Bound<'_, PyDict>>,
) -> PyResult<T> {
    let Some(dict) = dict else {
        return Ok(T::default());
    };
    let text: String = py
        .import("json")?
        .call_method1("dumps", (dict,))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

/// The defaults of `tarmac.cost`'s parameters, in its schema: `weights` (the class weights, one
/// per channel of the channel table), `target_weights`, `action_weights`, `ego_model` and `cost`
/// (the heatmap and the discount), as the thesis MPC uses them.
#[pyfunction]
pub fn cost_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let value = serde_json::json!({
        "weights": CostWeights::thesis_mpc().class,
        "target_weights": TargetWeights::default(),
        "action_weights": ActionWeights::default(),
        "ego_model": KinematicBicycle::default(),
        "cost": CostParams::default(),
    });
    crate::env::json_to_py(py, &value)
}

/// The cost of each batch element (module docs). Shapes: `bev` `[B, C, H, W]` (0/1), `state`
/// `[B, 4]`, `actions` `[B, T, 2]`, `target` `[B, 2]` or `[B, 3]` (a NaN heading drops the
/// heading term). Returns a dict of arrays: `cost [B]`, `grad [B, T, 2]`, `trajectory
/// [B, T, 4]` and, with `breakdown` (one more pass per class), `per_class [B, C]`, `map`,
/// `target` and `jerk` `[B]`.
#[pyfunction]
#[pyo3(signature = (
    bev, state, actions, target, *,
    meters_per_pixel = 0.2,
    weights = None,
    target_weights = None,
    action_weights = None,
    ego_model = None,
    cost = None,
    breakdown = true,
    precision = "f64",
))]
#[allow(clippy::too_many_arguments)]
pub fn cost<'py>(
    py: Python<'py>,
    bev: PyReadonlyArray4<'py, u8>,
    state: PyReadonlyArray2<'py, f64>,
    actions: PyReadonlyArray3<'py, f64>,
    target: PyReadonlyArray2<'py, f64>,
    meters_per_pixel: f64,
    weights: Option<Vec<f64>>,
    target_weights: Option<Bound<'py, PyDict>>,
    action_weights: Option<Bound<'py, PyDict>>,
    ego_model: Option<Bound<'py, PyDict>>,
    cost: Option<Bound<'py, PyDict>>,
    breakdown: bool,
    precision: &str,
) -> PyResult<Bound<'py, PyDict>> {
    crate::guard(|| {
        let [b, c, h, w]: [usize; 4] = bev.shape().try_into().expect("4-D");
        let [sb, sd]: [usize; 2] = state.shape().try_into().expect("2-D");
        let [ab, t, ad]: [usize; 3] = actions.shape().try_into().expect("3-D");
        let [tb, td]: [usize; 2] = target.shape().try_into().expect("2-D");
        if b == 0 || b > MAX_BATCH {
            return Err(PyValueError::new_err(format!(
                "batch size {b}: expected 1 to {MAX_BATCH}"
            )));
        }
        if (sb, ab, tb) != (b, b, b) {
            return Err(PyValueError::new_err(format!(
                "batch sizes differ: bev {b}, state {sb}, actions {ab}, target {tb}"
            )));
        }
        if sd != 4 || ad != 2 || !(td == 2 || td == 3) {
            return Err(PyValueError::new_err(format!(
                "expected state [B, 4], actions [B, T, 2], target [B, 2] or [B, 3]; got state \
             [{sb}, {sd}], actions [{ab}, {t}, {ad}], target [{tb}, {td}]"
            )));
        }
        if t == 0 || t > MAX_STEPS {
            return Err(PyValueError::new_err(format!(
                "actions have {t} steps: expected 1 to {MAX_STEPS}"
            )));
        }
        let not_contiguous = |name: &str| {
            PyValueError::new_err(format!(
                "{name} must be C-contiguous (np.ascontiguousarray)"
            ))
        };
        let bev = bev.as_slice().map_err(|_| not_contiguous("bev"))?;
        let state = state.as_slice().map_err(|_| not_contiguous("state"))?;
        let actions = actions.as_slice().map_err(|_| not_contiguous("actions"))?;
        let target = target.as_slice().map_err(|_| not_contiguous("target"))?;
        let exact = match precision {
            "f64" => true,
            "f32" => false,
            other => {
                return Err(PyValueError::new_err(format!(
                    "precision '{other}': expected f64 (exact, as cost eval) or f32 (the planners' engine)"
                )));
            }
        };
        if breakdown && !exact {
            return Err(PyValueError::new_err(
                "the breakdown is computed in f64 only: pass breakdown=False with precision='f32'",
            ));
        }
        // The maximum of each chunk vectorises; the position is looked up only on failure.
        let all_binary = bev
            .chunks(1 << 12)
            .all(|c| c.iter().fold(0u8, |m, &v| m.max(v)) <= 1);
        if !all_binary && let Some(k) = bev.iter().position(|&v| v > 1) {
            let (e, rest) = (k / (c * h * w), k % (c * h * w));
            return Err(PyValueError::new_err(format!(
                "bev[{e}, {}, {}, {}] is {}: BEV pixels are 0 or 1",
                rest / (h * w),
                rest % (h * w) / w,
                rest % w,
                bev[k]
            )));
        }
        let weights = CostWeights {
            class: weights.unwrap_or_else(|| CostWeights::thesis_mpc().class),
            ..CostWeights::thesis_mpc()
        };
        if weights.class.len() != c {
            return Err(PyValueError::new_err(format!(
                "{} class weights for a {c}-channel BEV",
                weights.class.len()
            )));
        }
        let tw: TargetWeights = from_dict(py, "target_weights", target_weights.as_ref())?;
        let aw: ActionWeights = from_dict(py, "action_weights", action_weights.as_ref())?;
        let model: KinematicBicycle = from_dict(py, "ego_model", ego_model.as_ref())?;
        let params: CostParams = from_dict(py, "cost", cost.as_ref())?;
        let weights = CostWeights {
            location: tw.location,
            yaw: tw.yaw,
            acc_jerk: aw.acc_jerk,
            steer_jerk: aw.steer_jerk,
            ..weights
        };
        let plane = c * h * w;
        let outputs: Vec<Result<CostEvalOutput, String>> = py.detach(|| {
            (0..b)
                .into_par_iter()
                .map(|i| {
                    let label = PathBuf::from(format!("tarmac.cost[{i}]"));
                    let frame = Bev::from_vec(
                        bev[i * plane..(i + 1) * plane].to_vec(),
                        c,
                        h,
                        w,
                        meters_per_pixel,
                    )
                    .map_err(|e| format!("tarmac.cost[{i}]: bev: {e}"))?;
                    let tgt = &target[i * td..(i + 1) * td];
                    let request = CostEvalRequest {
                        state: state[i * 4..i * 4 + 4].try_into().expect("4 values"),
                        actions: actions[i * t * 2..(i + 1) * t * 2]
                            .chunks_exact(2)
                            .map(|a| [a[0], a[1]])
                            .collect(),
                        target: Target {
                            x: tgt[0],
                            y: tgt[1],
                            yaw: tgt.get(2).copied().filter(|y| !y.is_nan()),
                        },
                        ego_model: model,
                        cost: params,
                        weights: weights.clone(),
                        bev: frame,
                    };
                    if breakdown {
                        return request.evaluate(&label).map_err(|e| e.to_string());
                    }
                    let (cost, grad, trajectory) = if exact {
                        let r = request
                            .cost_and_grad::<f64>(&label)
                            .map_err(|e| e.to_string())?;
                        (r.cost, r.grad, r.engine.trajectory().to_vec())
                    } else {
                        let r = request
                            .cost_and_grad::<f32>(&label)
                            .map_err(|e| e.to_string())?;
                        (r.cost, r.grad, r.engine.trajectory().to_vec())
                    };
                    Ok(CostEvalOutput {
                        cost,
                        grad,
                        trajectory,
                        per_class: Vec::new(),
                        map: f64::NAN,
                        target: f64::NAN,
                        jerk: f64::NAN,
                        breakdown: Default::default(),
                    })
                })
                .collect()
        });
        let mut costs = Array1::zeros(b);
        let mut grads = Array3::zeros((b, t, 2));
        let mut per_class = Array2::zeros((b, c));
        let mut trajectory = Array3::zeros((b, t, 4));
        let (mut map, mut tgt, mut jerk) = (Array1::zeros(b), Array1::zeros(b), Array1::zeros(b));
        for (i, out) in outputs.into_iter().enumerate() {
            let out = out.map_err(tarmac_err)?;
            costs[i] = out.cost;
            map[i] = out.map;
            tgt[i] = out.target;
            jerk[i] = out.jerk;
            for (k, g) in out.grad.iter().enumerate() {
                grads[[i, k, 0]] = g[0];
                grads[[i, k, 1]] = g[1];
            }
            for (k, v) in out.per_class.iter().enumerate() {
                per_class[[i, k]] = *v;
            }
            for (k, s) in out.trajectory.iter().enumerate() {
                for (j, v) in s.iter().enumerate() {
                    trajectory[[i, k, j]] = *v;
                }
            }
        }
        let d = PyDict::new(py);
        d.set_item("cost", costs.into_pyarray(py))?;
        d.set_item("grad", grads.into_pyarray(py))?;
        if breakdown {
            d.set_item("per_class", per_class.into_pyarray(py))?;
            d.set_item("map", map.into_pyarray(py))?;
            d.set_item("target", tgt.into_pyarray(py))?;
            d.set_item("jerk", jerk.into_pyarray(py))?;
        }
        d.set_item("trajectory", trajectory.into_pyarray(py))?;
        Ok(d)
    })
}
