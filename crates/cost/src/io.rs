//! Input and output of `tarmac cost eval` (SPEC §9): parse and validate the JSON request (with the
//! BEV as a `.npy` uint8 `[C, H, W]` path, relative to the JSON file, or a nested array), evaluate it
//! exactly (`f64`), and shape the answer.

use crate::bev::{Bev, BevError};
use crate::cost::{CostBreakdown, CostEngine, CostError, CostParams, Target, World};
use crate::ego::{Action, KinematicBicycle, State};
use crate::heatmap::Real;
use crate::weights::{CostWeights, THESIS_MPC_CLASS_WEIGHTS};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The most actions (T) a request may hold: the gradient's cost grows as T², and 10,000 steps
/// (500 s at 20 Hz) take about half a second; longer horizons are refused before any work.
pub const MAX_ACTIONS: usize = 10_000;

/// The most BEV values (C × H × W) a request may hold, 2^28 (256 MiB as `uint8`): a `.npy` header
/// claiming more is refused before anything is allocated.
pub const MAX_BEV_VALUES: usize = 1 << 28;

/// Errors of `cost eval` input, each naming the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum CostIoError {
    /// The JSON file cannot be read.
    #[error("{path}: cannot read: {err}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error (shown in the message, not chained, so `{:#}` prints it once).
        err: std::io::Error,
    },
    /// The JSON is malformed or a field has the wrong type (serde names the field and position).
    #[error("{path}: {err}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parse error.
        err: serde_json::Error,
    },
    /// A field has a valid type but an invalid value.
    #[error("{path}: field `{field}`: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `bev[2][10]`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The `.npy` BEV cannot be read.
    #[error("{json}: field `bev`: {npy}: {reason}")]
    Npy {
        /// The JSON file naming it.
        json: PathBuf,
        /// The `.npy` file.
        npy: PathBuf,
        /// What is wrong (the header field or the element).
        reason: String,
    },
    /// Evaluation failed on the validated input.
    #[error("{path}: {err}")]
    Cost {
        /// The file.
        path: PathBuf,
        /// The error.
        err: CostError,
    },
}

/// Where the BEV comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum BevSource {
    /// Path to a `.npy` uint8 `[C, H, W]` file (relative paths are relative to the JSON file).
    Path(PathBuf),
    /// The raster inline, `[C][H][W]` of 0/1.
    Nested(Vec<Vec<Vec<u8>>>),
}

impl<'de> Deserialize<'de> for BevSource {
    /// A string is a path; anything else must be `[C][H][W]` of 0/1, and a mistake is named by
    /// its place (`bev[2][10][4] is 300, expected 0 or 1`) rather than serde's "did not match any
    /// variant".
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        use serde_json::Value;
        let kind = |v: &Value| match v {
            Value::Null => "null",
            Value::Bool(_) => "a boolean",
            Value::Number(_) => "a number",
            Value::String(_) => "a string",
            Value::Array(_) => "an array",
            Value::Object(_) => "an object",
        };
        let array = |v: &Value, at: &str| -> Result<Vec<Value>, D::Error> {
            match v {
                Value::Array(a) => Ok(a.clone()),
                other => Err(D::Error::custom(format!(
                    "{at} is {}; `bev` is a .npy path or a nested array [C][H][W] of 0/1",
                    kind(other)
                ))),
            }
        };
        let value = Value::deserialize(d)?;
        if let Value::String(p) = value {
            return Ok(BevSource::Path(PathBuf::from(p)));
        }
        let mut channels = Vec::new();
        for (c, chan) in array(&value, "bev")?.iter().enumerate() {
            let mut rows = Vec::new();
            for (i, row) in array(chan, &format!("bev[{c}]"))?.iter().enumerate() {
                let mut cols = Vec::new();
                for (j, v) in array(row, &format!("bev[{c}][{i}]"))?.iter().enumerate() {
                    match v.as_u64() {
                        Some(b @ (0 | 1)) => cols.push(b as u8),
                        _ => {
                            return Err(D::Error::custom(format!(
                                "bev[{c}][{i}][{j}] is {v}, expected 0 or 1"
                            )));
                        }
                    }
                }
                rows.push(cols);
            }
            channels.push(rows);
        }
        Ok(BevSource::Nested(channels))
    }
}

/// Target weights of the JSON request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetWeights {
    /// `w_loc`.
    pub location: f64,
    /// `w_yaw`.
    pub yaw: f64,
}

impl Default for TargetWeights {
    fn default() -> Self {
        let w = CostWeights::thesis_mpc();
        Self {
            location: w.location,
            yaw: w.yaw,
        }
    }
}

/// Action-jerk weights of the JSON request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActionWeights {
    /// `w_acc_jerk`.
    pub acc_jerk: f64,
    /// `w_steer_jerk`.
    pub steer_jerk: f64,
}

impl Default for ActionWeights {
    fn default() -> Self {
        let w = CostWeights::thesis_mpc();
        Self {
            acc_jerk: w.acc_jerk,
            steer_jerk: w.steer_jerk,
        }
    }
}

fn default_weights() -> Vec<f64> {
    THESIS_MPC_CLASS_WEIGHTS.to_vec()
}

fn default_res() -> f64 {
    0.2
}

/// The `cost eval` request (SPEC §9). Everything but `state`, `actions`, `target` and `bev` has the
/// SPEC defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostEvalInput {
    /// `[x, y, yaw, v]` in the BEV's frame.
    pub state: [f64; 4],
    /// `[[acc, steer], …]`, T of them.
    pub actions: Vec<[f64; 2]>,
    /// `[x, y]` or `[x, y, yaw]`.
    pub target: Vec<f64>,
    /// Ego model parameters.
    #[serde(default)]
    pub ego_model: KinematicBicycle,
    /// Heatmap parameters and discount.
    #[serde(default)]
    pub cost: CostParams,
    /// One class weight per channel.
    #[serde(default = "default_weights")]
    pub weights: Vec<f64>,
    /// Target weights.
    #[serde(default)]
    pub target_weights: TargetWeights,
    /// Jerk weights.
    #[serde(default)]
    pub action_weights: ActionWeights,
    /// The BEV.
    pub bev: BevSource,
    /// Resolution of the BEV (m/px).
    #[serde(default = "default_res")]
    pub meters_per_pixel: f64,
}

/// A validated request with its BEV loaded.
#[derive(Debug, Clone)]
pub struct CostEvalRequest {
    /// Initial state.
    pub state: State,
    /// Actions.
    pub actions: Vec<Action>,
    /// Target.
    pub target: Target,
    /// Ego model.
    pub ego_model: KinematicBicycle,
    /// Cost parameters.
    pub cost: CostParams,
    /// All weights.
    pub weights: CostWeights,
    /// The BEV frame (used for every step).
    pub bev: Bev,
}

/// The cost and gradient of a request ([`CostEvalRequest::cost_and_grad`]) and the engine that
/// computed them.
#[derive(Debug)]
pub struct CostAndGrad<R: Real> {
    /// The engine, prepared for the request (its trajectory is the rollout of the actions).
    pub engine: CostEngine<R>,
    /// C.
    pub cost: f64,
    /// `∂C/∂a_t` per step.
    pub grad: Vec<[f64; 2]>,
}

/// The `cost eval` answer: SPEC §9's `cost`, `per_class`, `grad`, plus the split by term and step
/// and the predicted trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostEvalOutput {
    /// C.
    pub cost: f64,
    /// `Σ_t γ^(t−1) W_k C_{k,t}` per channel.
    pub per_class: Vec<f64>,
    /// `∂C/∂a_t` per step, `[d_acc, d_steer]`.
    pub grad: Vec<[f64; 2]>,
    /// Discounted map part.
    pub map: f64,
    /// Discounted target part.
    pub target: f64,
    /// Jerk part.
    pub jerk: f64,
    /// Per-step detail.
    pub breakdown: CostBreakdown,
    /// Predicted states `s_1 … s_T`.
    pub trajectory: Vec<[f64; 4]>,
}

impl CostEvalRequest {
    /// Reads, parses and validates a request file.
    pub fn load(path: &Path) -> Result<Self, CostIoError> {
        let text = tarmac_fs::read_text(path).map_err(|err| CostIoError::Read {
            path: path.to_owned(),
            err,
        })?;
        let input: CostEvalInput =
            serde_json::from_str(&text).map_err(|err| CostIoError::Json {
                path: path.to_owned(),
                err,
            })?;
        Self::from_input(input, path)
    }

    /// Validates a parsed request; `path` is the JSON file (for messages and relative `.npy` paths).
    pub fn from_input(input: CostEvalInput, path: &Path) -> Result<Self, CostIoError> {
        let field = |field: &str, message: String| CostIoError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        if let Some(i) = input.state.iter().position(|v| !v.is_finite()) {
            return Err(field(&format!("state[{i}]"), "not a finite number".into()));
        }
        if input.actions.is_empty() {
            return Err(field("actions", "needs at least one action".into()));
        }
        if input.actions.len() > MAX_ACTIONS {
            return Err(field(
                "actions",
                format!(
                    "{} actions; at most {MAX_ACTIONS} are allowed",
                    input.actions.len()
                ),
            ));
        }
        for (t, a) in input.actions.iter().enumerate() {
            if let Some(c) = a.iter().position(|v| !(-1.0..=1.0).contains(v)) {
                return Err(field(
                    &format!("actions[{t}][{c}]"),
                    format!("is {}, expected a number in [-1, 1]", a[c]),
                ));
            }
        }
        let target = match input.target.as_slice() {
            &[x, y] => Target { x, y, yaw: None },
            &[x, y, yaw] => Target {
                x,
                y,
                yaw: Some(yaw),
            },
            other => {
                return Err(field(
                    "target",
                    format!("needs 2 or 3 numbers, got {}", other.len()),
                ));
            }
        };
        if !(target.x.is_finite() && target.y.is_finite() && target.yaw.is_none_or(f64::is_finite))
        {
            return Err(field("target", "not finite".into()));
        }
        input
            .ego_model
            .validate()
            .map_err(|e| field("ego_model", e.to_string()))?;
        input
            .cost
            .heatmap
            .validate()
            .map_err(|e| field("cost", e.to_string()))?;
        if !(input.cost.discount > 0.0 && input.cost.discount <= 1.0) {
            return Err(field(
                "cost.discount",
                format!("must be in (0, 1], got {}", input.cost.discount),
            ));
        }
        if let Some(k) = input.weights.iter().position(|v| !v.is_finite()) {
            return Err(field(
                &format!("weights[{k}]"),
                "not a finite number".into(),
            ));
        }
        let scalar_weights = [
            ("target_weights.location", input.target_weights.location),
            ("target_weights.yaw", input.target_weights.yaw),
            ("action_weights.acc_jerk", input.action_weights.acc_jerk),
            ("action_weights.steer_jerk", input.action_weights.steer_jerk),
        ];
        if let Some((name, v)) = scalar_weights.iter().find(|(_, v)| !v.is_finite()) {
            return Err(field(name, format!("is {v}, not a finite number")));
        }
        let bev = match input.bev {
            BevSource::Path(p) => {
                let npy = if p.is_relative() {
                    path.parent().unwrap_or(Path::new(".")).join(p)
                } else {
                    p
                };
                let npy_err = |reason: String| CostIoError::Npy {
                    json: path.to_owned(),
                    npy: npy.clone(),
                    reason,
                };
                // The project's one `.npy` reader: it checks the header's shape against the bytes
                // actually there before allocating, and every value against {0, 1}.
                let bytes = tarmac_fs::read_limited(&npy, MAX_BEV_VALUES as u64 + MAX_NPY_HEADER)
                    .map_err(|e| npy_err(e.to_string()))?;
                let ([c, h, w], data) = tarmac_fs::npy::parse_binary_3d(&bytes).map_err(npy_err)?;
                if c * h * w > MAX_BEV_VALUES {
                    return Err(npy_err(format!(
                        "shape ({c}, {h}, {w}) holds more than {MAX_BEV_VALUES} values"
                    )));
                }
                Bev::from_vec(data.to_vec(), c, h, w, input.meters_per_pixel)
                    .map_err(|e| bev_field(path, "bev", e))?
            }
            BevSource::Nested(n) => nested_bev(&n, input.meters_per_pixel, path)?,
        };
        if input.weights.len() != bev.view().channels() {
            return Err(field(
                "weights",
                format!(
                    "{} weights for a {}-channel BEV",
                    input.weights.len(),
                    bev.view().channels()
                ),
            ));
        }
        let weights = CostWeights {
            class: input.weights,
            location: input.target_weights.location,
            yaw: input.target_weights.yaw,
            acc_jerk: input.action_weights.acc_jerk,
            steer_jerk: input.action_weights.steer_jerk,
        };
        Ok(Self {
            state: input.state,
            actions: input.actions,
            target,
            ego_model: input.ego_model,
            cost: input.cost,
            weights,
            bev,
        })
    }

    /// The cost and its gradient alone (no breakdown: the hot path of training through the cost)
    /// in the engine of precision `R` (`f64`: exact, what [`CostEvalRequest::evaluate`] uses;
    /// `f32`: the planners' fast engine), with the engine that computed them (its
    /// [`CostEngine::trajectory`] is the rollout); the same checks as `evaluate`.
    pub fn cost_and_grad<R: Real>(&self, path: &Path) -> Result<CostAndGrad<R>, CostIoError> {
        let err = |err| CostIoError::Cost {
            path: path.to_owned(),
            err,
        };
        let mut engine = CostEngine::<R>::new(self.cost).map_err(err)?;
        let world = World::Repeated(self.bev.view());
        engine
            .prepare(&world, &self.weights, self.target)
            .map_err(err)?;
        let mut grad = vec![[0.0; 2]; self.actions.len()];
        let cost = engine
            .cost_and_grad(&self.ego_model, &self.state, &self.actions, &mut grad)
            .map_err(err)?;
        if let Some(t) = grad.iter().position(|g| !g.iter().all(|v| v.is_finite())) {
            return Err(CostIoError::Field {
                path: path.to_owned(),
                field: format!("actions[{t}]"),
                message: "the gradient there is not finite: the inputs or weights are too large"
                    .into(),
            });
        }
        if !cost.is_finite() {
            return Err(CostIoError::Field {
                path: path.to_owned(),
                field: "weights".into(),
                message: format!(
                    "the cost is {cost}, not finite: the inputs or weights are too large"
                ),
            });
        }
        Ok(CostAndGrad { engine, cost, grad })
    }

    /// Evaluates the request exactly (`f64` engine).
    pub fn evaluate(&self, path: &Path) -> Result<CostEvalOutput, CostIoError> {
        let CostAndGrad {
            mut engine,
            cost,
            grad,
        } = self.cost_and_grad::<f64>(path)?;
        let trajectory = engine.trajectory().to_vec();
        let world = World::Repeated(self.bev.view());
        let err = |err| CostIoError::Cost {
            path: path.to_owned(),
            err,
        };
        let mut breakdown = CostBreakdown::default();
        engine
            .breakdown(
                &self.ego_model,
                &self.state,
                &self.actions,
                &world,
                &mut breakdown,
            )
            .map_err(err)?;
        Ok(CostEvalOutput {
            cost,
            per_class: breakdown.per_class.clone(),
            grad,
            map: breakdown.map,
            target: breakdown.target,
            jerk: breakdown.jerk,
            breakdown,
            trajectory,
        })
    }
}

/// Room for a `.npy` header beyond [`MAX_BEV_VALUES`] when reading one.
const MAX_NPY_HEADER: u64 = 1 << 16;

fn bev_field(path: &Path, field: &str, e: BevError) -> CostIoError {
    CostIoError::Field {
        path: path.to_owned(),
        field: field.to_owned(),
        message: e.to_string(),
    }
}

fn nested_bev(n: &[Vec<Vec<u8>>], res: f64, path: &Path) -> Result<Bev, CostIoError> {
    let field = |field: String, message: String| CostIoError::Field {
        path: path.to_owned(),
        field,
        message,
    };
    let c = n.len();
    let h = n.first().map_or(0, Vec::len);
    let w = n.first().and_then(|r| r.first()).map_or(0, Vec::len);
    let mut data = Vec::with_capacity(c * h * w);
    for (ci, chan) in n.iter().enumerate() {
        if chan.len() != h {
            return Err(field(
                format!("bev[{ci}]"),
                format!("has {} rows, bev[0] has {h}", chan.len()),
            ));
        }
        for (i, row) in chan.iter().enumerate() {
            if row.len() != w {
                return Err(field(
                    format!("bev[{ci}][{i}]"),
                    format!("has {} columns, bev[0][0] has {w}", row.len()),
                ));
            }
            data.extend_from_slice(row);
        }
    }
    Bev::from_vec(data, c, h, w, res).map_err(|e| bev_field(path, "bev", e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tarmac-cost-io-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn nested_and_npy_inputs_agree() {
        let dir = tmpdir("agree");
        let mut arr = Array3::<u8>::zeros((12, 40, 40));
        for i in 0..20 {
            for j in 10..30 {
                arr[[0, i, j]] = 1;
            }
        }
        for i in 10..14 {
            for j in 18..22 {
                arr[[6, i, j]] = 1;
            }
        }
        ndarray_npy::write_npy(dir.join("bev.npy"), &arr).unwrap();
        let nested: Vec<Vec<Vec<u8>>> = (0..12)
            .map(|c| {
                (0..40)
                    .map(|i| (0..40).map(|j| arr[[c, i, j]]).collect())
                    .collect()
            })
            .collect();
        let base = r#""state": [0, 0, 0, 3], "actions": [[0.5, 0.1], [0.2, -0.1], [0.0, 0.0]],
            "target": [6, 1, 0.2]"#;
        let p1 = write(&dir, "a.json", &format!(r#"{{{base}, "bev": "bev.npy"}}"#));
        let p2 = write(
            &dir,
            "b.json",
            &format!(
                r#"{{{base}, "bev": {}}}"#,
                serde_json::to_string(&nested).unwrap()
            ),
        );
        let o1 = CostEvalRequest::load(&p1).unwrap().evaluate(&p1).unwrap();
        let o2 = CostEvalRequest::load(&p2).unwrap().evaluate(&p2).unwrap();
        assert_eq!(o1, o2);
        assert!(
            o1.per_class[6] > 0.0,
            "the vehicle pixels are inside the heatmap"
        );
        assert!((o1.map + o1.target + o1.jerk - o1.cost).abs() < 1e-9 * o1.cost.abs());
        assert_eq!(o1.grad.len(), 3);
    }

    #[test]
    fn errors_name_file_and_field() {
        let dir = tmpdir("errors");
        let cases = [
            (
                r#"{"actions": [[0,0]], "target": [1,2], "bev": "x.npy"}"#,
                "state",
            ),
            (
                r#"{"state": [0,0,0,0], "actions": [[0,0]], "target": [1], "bev": [[[0]]]}"#,
                "target",
            ),
            (
                r#"{"state": [0,0,0,0], "actions": [[0,0]], "target": [1,2], "bev": [[[0,0],[0]]]}"#,
                "bev[0][1]",
            ),
            (
                r#"{"state": [0,0,0,0], "actions": [[0,0]], "target": [1,2], "weights": [1], "bev": [[[0]],[[1]]]}"#,
                "weights",
            ),
            (
                r#"{"state": [0,0,0,0], "actions": [[0,0]], "target": [1,2], "bev": "missing.npy"}"#,
                "missing.npy",
            ),
            (
                r#"{"state": [0,0,0,0], "actions": [[0,0]], "target": [1,2], "cost": {"discount": 2}, "bev": [[[0]]]}"#,
                "cost.discount",
            ),
        ];
        for (i, (text, needle)) in cases.iter().enumerate() {
            let p = write(&dir, &format!("e{i}.json"), text);
            let err = CostEvalRequest::load(&p)
                .map(|_| ())
                .unwrap_err()
                .to_string();
            assert!(err.contains(&format!("e{i}.json")), "{err}");
            assert!(err.contains(needle), "{err} should mention {needle}");
        }
    }

    /// A `.npy` of `len` bytes whose header claims `shape`.
    fn npy_claiming(shape: &str, data: &[u8]) -> Vec<u8> {
        let dict = format!("{{'descr': '|u1', 'fortran_order': False, 'shape': {shape}, }}");
        let mut h = b"\x93NUMPY\x01\x00".to_vec();
        let pad = 64 - (10 + dict.len() + 1) % 64;
        let text = format!("{dict}{}\n", " ".repeat(pad % 64));
        h.extend_from_slice(&(text.len() as u16).to_le_bytes());
        h.extend_from_slice(text.as_bytes());
        h.extend_from_slice(data);
        h
    }

    #[test]
    fn bad_values_are_refused_not_evaluated() {
        let dir = tmpdir("bad-values");
        let base = r#""state": [0,0,0,3], "target": [5,0]"#;
        let one = r#"[[[0,1],[1,0]]]"#;
        let many: Vec<String> = (0..MAX_ACTIONS + 1).map(|_| "[0,0]".to_string()).collect();
        let cases = [
            // Weights so large the cost overflows: refused, not `"cost": null`.
            (
                format!(
                    r#"{{{base}, "actions": [[0.5,0.1]], "weights": [1e308], "bev": [[[1,1],[1,1]]]}}"#
                ),
                "not finite",
            ),
            (
                format!(
                    r#"{{{base}, "actions": [[0.5,0.1]], "weights": [1], "target_weights": {{"location": 1e308, "yaw": 1e308}}, "bev": {one}}}"#
                ),
                "not finite",
            ),
            (
                format!(r#"{{{base}, "actions": [[1e300, 0]], "weights": [1], "bev": {one}}}"#),
                "actions[0][0]",
            ),
            (
                format!(
                    r#"{{{base}, "actions": [[0, 0]], "weights": [1], "bev": [[[0,2],[1,0]]]}}"#
                ),
                "bev[0][0][1] is 2, expected 0 or 1",
            ),
            (
                format!(r#"{{{base}, "actions": [[0, 0]], "weights": [1], "bev": [[[0,300]]]}}"#),
                "bev[0][0][1] is 300",
            ),
            (
                format!(r#"{{{base}, "actions": [[0, 0]], "weights": [1], "bev": [[0, 1]]}}"#),
                "bev[0][0] is a number",
            ),
            (
                format!(
                    r#"{{{base}, "actions": [{}], "weights": [1], "bev": {one}}}"#,
                    many.join(",")
                ),
                "at most 10000",
            ),
        ];
        for (i, (text, needle)) in cases.iter().enumerate() {
            let p = write(&dir, &format!("v{i}.json"), text);
            let err = CostEvalRequest::load(&p)
                .and_then(|r| r.evaluate(&p))
                .map(|_| ())
                .unwrap_err()
                .to_string();
            assert!(err.contains(&format!("v{i}.json")), "{err}");
            assert!(err.contains(needle), "{err} should mention {needle}");
        }
    }

    #[test]
    fn npy_headers_claiming_huge_shapes_are_refused_before_allocating() {
        let dir = tmpdir("npy-huge");
        let base = r#""state": [0,0,0,3], "actions": [[0,0]], "target": [5,0], "weights": [1]"#;
        for (k, (shape, data, needle)) in [
            ("(12, 100000, 100000)", &[0u8; 16][..], "data bytes"),
            ("(1000000, 1000000, 1000000)", &[0u8; 16][..], "data bytes"),
            (
                "(10000000, 10000000, 10000000)",
                &[0u8; 16][..],
                "overflows",
            ),
            ("(1, 2, 2)", &[0, 1, 7, 0][..], "is 7, expected 0 or 1"),
        ]
        .into_iter()
        .enumerate()
        {
            std::fs::write(dir.join(format!("h{k}.npy")), npy_claiming(shape, data)).unwrap();
            let p = write(
                &dir,
                &format!("h{k}.json"),
                &format!(r#"{{{base}, "bev": "h{k}.npy"}}"#),
            );
            let err = CostEvalRequest::load(&p)
                .map(|_| ())
                .unwrap_err()
                .to_string();
            assert!(err.contains(&format!("h{k}.npy")), "{err}");
            assert!(err.contains(needle), "{err} should mention {needle}");
        }
        // A "file" without end is read only up to the limit.
        #[cfg(unix)]
        {
            let p = write(
                &dir,
                "zero.json",
                &format!(r#"{{{base}, "bev": "/dev/zero"}}"#),
            );
            let err = CostEvalRequest::load(&p)
                .map(|_| ())
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("/dev/zero") && err.contains("larger than"),
                "{err}"
            );
        }
    }
}
