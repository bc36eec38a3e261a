//! Input and output of `tarmac cost eval` (SPEC §9): parse and validate the JSON request (with the
//! BEV as a `.npy` uint8 `[C, H, W]` path, relative to the JSON file, or a nested array), evaluate it
//! exactly (`f64`), and shape the answer.

use crate::bev::{Bev, BevError};
use crate::cost::{CostBreakdown, CostEngine, CostError, CostParams, Target, World};
use crate::ego::{Action, KinematicBicycle, State};
use crate::weights::{CostWeights, THESIS_MPC_CLASS_WEIGHTS};
use ndarray::Array3;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
    #[error("{json}: field `bev`: {npy}: {err}")]
    Npy {
        /// The JSON file naming it.
        json: PathBuf,
        /// The `.npy` file.
        npy: PathBuf,
        /// The reader's error.
        err: ndarray_npy::ReadNpyError,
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum BevSource {
    /// Path to a `.npy` uint8 `[C, H, W]` file (relative paths are relative to the JSON file).
    Path(PathBuf),
    /// The raster inline, `[C][H][W]` of 0/1.
    Nested(Vec<Vec<Vec<u8>>>),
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
        let text = std::fs::read_to_string(path).map_err(|err| CostIoError::Read {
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
        for (t, a) in input.actions.iter().enumerate() {
            if let Some(c) = a.iter().position(|v| !v.is_finite()) {
                return Err(field(
                    &format!("actions[{t}][{c}]"),
                    "not a finite number".into(),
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
        let bev = match input.bev {
            BevSource::Path(p) => {
                let npy = if p.is_relative() {
                    path.parent().unwrap_or(Path::new(".")).join(p)
                } else {
                    p
                };
                let arr: Array3<u8> =
                    ndarray_npy::read_npy(&npy).map_err(|err| CostIoError::Npy {
                        json: path.to_owned(),
                        npy: npy.clone(),
                        err,
                    })?;
                let (c, h, w) = arr.dim();
                let data: Vec<u8> = arr.iter().copied().collect();
                Bev::from_vec(data, c, h, w, input.meters_per_pixel)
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

    /// Evaluates the request exactly (`f64` engine).
    pub fn evaluate(&self, path: &Path) -> Result<CostEvalOutput, CostIoError> {
        let err = |err| CostIoError::Cost {
            path: path.to_owned(),
            err,
        };
        let mut engine = CostEngine::<f64>::new(self.cost).map_err(err)?;
        let world = World::Repeated(self.bev.view());
        engine
            .prepare(&world, &self.weights, self.target)
            .map_err(err)?;
        let mut grad = vec![[0.0; 2]; self.actions.len()];
        let cost = engine
            .cost_and_grad(&self.ego_model, &self.state, &self.actions, &mut grad)
            .map_err(err)?;
        let trajectory = engine.trajectory().to_vec();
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
}
