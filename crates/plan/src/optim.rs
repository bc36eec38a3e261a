//! Adam over an action sequence with gradient-norm clipping and the `[-1, 1]` box, as the thesis
//! code's `torch.optim.Adam` + `clip_grad_norm_` + clamp loop.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops over (step, component) read clearer here"
)]

use crate::PlanError;
use tarmac_cost::{Action, CostEngine, EgoModel, State};

/// Adam's hyper-parameters (PyTorch defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// First-moment decay β1.
    pub beta1: f64,
    /// Second-moment decay β2.
    pub beta2: f64,
    /// Denominator guard ε.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Gradient descent on the cost with Adam, reusing its buffers across calls.
#[derive(Debug, Clone, Default)]
pub struct Optimiser {
    /// Adam settings.
    pub adam: AdamConfig,
    grad: Vec<Action>,
    m: Vec<Action>,
    v: Vec<Action>,
}

impl Optimiser {
    /// A new optimiser.
    pub fn new(adam: AdamConfig) -> Self {
        Self {
            adam,
            ..Self::default()
        }
    }

    /// Runs `iterations` Adam steps of size `lr` on `actions` (in place) from fresh moments: each step
    /// takes ∇C, scales it to norm `clip_norm` if longer (`clip_norm ≤ 0` disables), updates, then
    /// clamps every component to `[-1, 1]`. Returns the cost of the final actions, which is the
    /// engine's last evaluation.
    #[allow(clippy::too_many_arguments)] // the optimisation problem and its settings, all needed
    pub fn run<M: EgoModel>(
        &mut self,
        engine: &mut CostEngine<f32>,
        model: &M,
        s0: &State,
        actions: &mut [Action],
        iterations: usize,
        lr: f64,
        clip_norm: f64,
    ) -> Result<f64, PlanError> {
        let n = actions.len();
        for buf in [&mut self.grad, &mut self.m, &mut self.v] {
            buf.clear();
            buf.resize(n, [0.0; 2]);
        }
        let AdamConfig { beta1, beta2, eps } = self.adam;
        let (mut b1t, mut b2t) = (1.0, 1.0);
        for _ in 0..iterations {
            engine.cost_and_grad(model, s0, actions, &mut self.grad)?;
            let norm = self
                .grad
                .iter()
                .flatten()
                .map(|g| g * g)
                .sum::<f64>()
                .sqrt();
            let scale = if clip_norm > 0.0 && norm > clip_norm {
                clip_norm / (norm + 1e-6)
            } else {
                1.0
            };
            b1t *= beta1;
            b2t *= beta2;
            for t in 0..n {
                for c in 0..2 {
                    let g = self.grad[t][c] * scale;
                    self.m[t][c] = beta1 * self.m[t][c] + (1.0 - beta1) * g;
                    self.v[t][c] = beta2 * self.v[t][c] + (1.0 - beta2) * g * g;
                    let mh = self.m[t][c] / (1.0 - b1t);
                    let vh = self.v[t][c] / (1.0 - b2t);
                    actions[t][c] = (actions[t][c] - lr * mh / (vh.sqrt() + eps)).clamp(-1.0, 1.0);
                }
            }
        }
        Ok(engine.cost(model, s0, actions)?)
    }
}
