//! Optional residual correction: a small MLP on top of the kinematic bicycle.
//!
//! The simulator's truth has what the kinematic bicycle cannot express: actuator lags and rate
//! limits (the road wheels reach a new steering command only after up to 0.5 s), a drive force
//! that falls with speed, drag, brakes stronger than the throttle under one `accel_gain`,
//! understeer and saturating tyres. Under random actions that switch every 0.1–0.5 s the lags
//! dominate, and no function of `(s, a)` alone can undo them, because the actuators' state is not
//! in `s`. The residual model therefore also sees the last [`PAST_ACTIONS`] actions:
//! `s' = bicycle(s, a) + c(v, a, a_{t−1}, …, a_{t−K})`, where the MLP
//! `[v/10, acc, steer, a_{t−1}, …, a_{t−K}] → tanh(32) → tanh(32) → 4` outputs a per-step
//! correction `(Δlong, Δlat, Δyaw, Δv)` (scaled by [`OUTPUT_SCALE`]), the position part in the
//! ego frame of the old state. The `mpc-residual` agent plans with it (its memory filled with the
//! actions it executed); it is not the planners' default ego model.
//!
//! [`BurnResidualBicycle`] is trained by [`crate::train`]; [`ResidualBicycle`] (in `tarmac-cost`,
//! where planners use it) is its plain-Rust, `f64` copy (JSON-serialisable), kept equal to it by a
//! test.

use burn::module::{Module, Param, ParamId};
use burn::tensor::{Device, Tensor, TensorData};
pub use tarmac_cost::residual::{HIDDEN, INPUTS, MlpWeights, OUTPUT_SCALE, ResidualBicycle};

use crate::data::PAST_ACTIONS;
use crate::model::{BurnBicycle, BurnEgo, action_steps};

/// First parameter id of the MLP (fixed ids make optimiser checkpoints resumable).
const ID_BASE: u64 = 0x7b_0000;

fn param2(
    id: u64,
    rows: usize,
    cols: usize,
    values: Vec<f32>,
    device: &Device,
) -> Param<Tensor<2>> {
    let t = Tensor::<2>::from_data(TensorData::new(values, [rows, cols]), device);
    let t = if t.is_autodiff() { t.require_grad() } else { t };
    Param::initialized(ParamId::from(id), t)
}

fn param1(id: u64, values: Vec<f32>, device: &Device) -> Param<Tensor<1>> {
    let n = values.len();
    let t = Tensor::<1>::from_data(TensorData::new(values, [n]), device);
    let t = if t.is_autodiff() { t.require_grad() } else { t };
    Param::initialized(ParamId::from(id), t)
}

/// The MLP as a burn module with fixed parameter ids.
#[derive(Module, Debug)]
pub struct BurnMlp {
    w1: Param<Tensor<2>>,
    b1: Param<Tensor<1>>,
    w2: Param<Tensor<2>>,
    b2: Param<Tensor<1>>,
    w3: Param<Tensor<2>>,
    b3: Param<Tensor<1>>,
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

fn f64s(p: &Tensor<2>) -> Vec<f64> {
    p.to_data()
        .try_to_vec::<f32>()
        .map(|v| v.into_iter().map(f64::from).collect())
        .unwrap_or_default()
}

fn f64s1(p: &Tensor<1>) -> Vec<f64> {
    p.to_data()
        .try_to_vec::<f32>()
        .map(|v| v.into_iter().map(f64::from).collect())
        .unwrap_or_default()
}

impl BurnMlp {
    /// The burn copy of `w` on `device`.
    pub fn new(w: &MlpWeights, device: &Device) -> Self {
        Self {
            w1: param2(ID_BASE + 1, INPUTS, HIDDEN, f32s(&w.w1), device),
            b1: param1(ID_BASE + 2, f32s(&w.b1), device),
            w2: param2(ID_BASE + 3, HIDDEN, HIDDEN, f32s(&w.w2), device),
            b2: param1(ID_BASE + 4, f32s(&w.b2), device),
            w3: param2(ID_BASE + 5, HIDDEN, 4, f32s(&w.w3), device),
            b3: param1(ID_BASE + 6, f32s(&w.b3), device),
        }
    }

    /// The weights in plain Rust (empty arrays if a tensor cannot be read, caught by
    /// [`MlpWeights::is_valid`]).
    pub fn to_plain(&self) -> MlpWeights {
        MlpWeights {
            w1: f64s(&self.w1.val()),
            b1: f64s1(&self.b1.val()),
            w2: f64s(&self.w2.val()),
            b2: f64s1(&self.b2.val()),
            w3: f64s(&self.w3.val()),
            b3: f64s1(&self.b3.val()),
        }
    }

    /// Scaled corrections `[B, 4]` for speeds `v [B, 1]`, actions `[B, 2]` and the previous
    /// actions (oldest first, each `[B, 2]`).
    fn forward(&self, v: Tensor<2>, action: Tensor<2>, past: &[Tensor<2>]) -> Tensor<2> {
        let mut parts = vec![v.div_scalar(10.0), action];
        parts.extend(past.iter().rev().take(PAST_ACTIONS).cloned());
        let x = Tensor::cat(parts, 1);
        let h = (x.matmul(self.w1.val()) + self.b1.val().unsqueeze::<2>()).tanh();
        let h = (h.matmul(self.w2.val()) + self.b2.val().unsqueeze::<2>()).tanh();
        let o = h.matmul(self.w3.val()) + self.b3.val().unsqueeze::<2>();
        let scale =
            Tensor::<2>::from_data(TensorData::new(f32s(&OUTPUT_SCALE), [1, 4]), &o.device());
        o * scale
    }
}

/// Bicycle + MLP on burn, for training.
#[derive(Module, Debug)]
pub struct BurnResidualBicycle {
    /// The kinematic part.
    pub bicycle: BurnBicycle,
    /// The correction network.
    pub residual: BurnMlp,
}

impl BurnResidualBicycle {
    /// The burn copy of `m` on `device`.
    pub fn new(m: &ResidualBicycle, device: &Device) -> Self {
        Self {
            bicycle: BurnBicycle::new(&m.bicycle, device),
            residual: BurnMlp::new(&m.residual, device),
        }
    }

    /// The plain-Rust copy, with time step `dt`.
    pub fn to_plain(&self, dt: f64) -> ResidualBicycle {
        ResidualBicycle {
            bicycle: self.bicycle.to_plain(dt),
            residual: self.residual.to_plain(),
        }
    }
}

impl BurnResidualBicycle {
    /// One step from `state [B, 4]` under `action [B, 2]` after `past` (oldest first).
    fn step(&self, state: Tensor<2>, action: Tensor<2>, past: &[Tensor<2>], dt: f64) -> Tensor<2> {
        let next = self.bicycle.step(state.clone(), action.clone(), dt);
        let col = |t: &Tensor<2>, i: usize| t.clone().narrow(1, i, 1);
        let c = self.residual.forward(col(&state, 3), action, past);
        let (sy, cy) = (col(&state, 2).sin(), col(&state, 2).cos());
        let (d_long, d_lat) = (col(&c, 0), col(&c, 1));
        let x = col(&next, 0) + cy.clone() * d_long.clone() - sy.clone() * d_lat.clone();
        let y = col(&next, 1) + sy * d_long + cy * d_lat;
        let yaw = col(&next, 2) + col(&c, 2);
        let v = burn::tensor::activation::relu(col(&next, 3) + col(&c, 3));
        Tensor::cat(vec![x, y, yaw, v], 1)
    }
}

impl BurnEgo for BurnResidualBicycle {
    fn unroll(&self, start: Tensor<2>, past: Tensor<3>, actions: Tensor<3>, dt: f64) -> Tensor<3> {
        let mut hist = action_steps(&past);
        let mut s = start;
        let mut out = Vec::new();
        for a in action_steps(&actions) {
            s = self.step(s, a.clone(), &hist, dt);
            hist.push(a);
            out.push(s.clone().unsqueeze_dim::<3>(1));
        }
        Tensor::cat(out, 1)
    }

    fn bicycle(&self) -> &BurnBicycle {
        &self.bicycle
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use tarmac_cost::ego::KinematicBicycle;

    /// The plain-Rust residual model and its burn copy agree (random weights, states, actions).
    #[test]
    fn plain_and_burn_residual_agree() {
        let device = Device::flex();
        let mut w = MlpWeights::init(5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        w.w3 = (0..HIDDEN * 4)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        w.b3 = vec![0.3, -0.2, 0.1, -0.4];
        let plain = ResidualBicycle {
            bicycle: KinematicBicycle::default(),
            residual: w,
        };
        let burn_model = BurnResidualBicycle::new(&plain, &device);
        let states: Vec<[f64; 4]> = (0..32)
            .map(|_| {
                [
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(0.0..12.0),
                ]
            })
            .collect();
        let actions: Vec<[f64; 2]> = (0..32)
            .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
            .collect();
        let st = Tensor::<2>::from_data(
            TensorData::new(
                states
                    .iter()
                    .flatten()
                    .map(|&v| v as f32)
                    .collect::<Vec<_>>(),
                [32, 4],
            ),
            &device,
        );
        let at = Tensor::<2>::from_data(
            TensorData::new(
                actions
                    .iter()
                    .flatten()
                    .map(|&v| v as f32)
                    .collect::<Vec<_>>(),
                [32, 2],
            ),
            &device,
        );
        let past: Vec<[f64; 2]> = (0..32 * PAST_ACTIONS)
            .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
            .collect();
        let pt = Tensor::<3>::from_data(
            TensorData::new(
                past.iter().flatten().map(|&v| v as f32).collect::<Vec<_>>(),
                [32, PAST_ACTIONS, 2],
            ),
            &device,
        );
        let out = burn_model
            .unroll(st, pt, at.reshape([32, 1, 2]), 0.05)
            .to_data()
            .try_to_vec::<f32>()
            .unwrap();
        let f32r = |v: f64| f64::from(v as f32);
        for i in 0..32 {
            let a32 = actions[i].map(f32r);
            let s32 = states[i].map(f32r);
            let p32: Vec<[f64; 2]> = past[i * PAST_ACTIONS..(i + 1) * PAST_ACTIONS]
                .iter()
                .map(|p| p.map(f32r))
                .collect();
            let want = plain.rollout(s32, &p32, &[a32])[0];
            for c in 0..4 {
                let got = f64::from(out[i * 4 + c]);
                assert!(
                    (got - want[c]).abs() < 1e-4 * (1.0 + want[c].abs()),
                    "{i} {c}: {got} vs {}",
                    want[c]
                );
            }
        }
        let back = burn_model.to_plain(0.05);
        assert!(back.residual.is_valid());
        assert!((back.residual.b3[0] - 0.3).abs() < 1e-6);
    }
}
