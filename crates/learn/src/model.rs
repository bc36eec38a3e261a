//! The ego forward model on burn: the reference kinematic bicycle of SPEC §3 (thesis eq. 4.4–4.12)
//! with learnable `θ = (l_r, wheelbase, accel_gain, steer_gain)`, batched.
//!
//! There is one definition of the model: [`tarmac_cost::ego::KinematicBicycle`] (plain Rust, `f64`,
//! what the planners unroll). [`BurnBicycle`] is its batched, differentiable mirror: built from a
//! `KinematicBicycle`, turned back into one after fitting, and kept equal to its
//! [`EgoModel::step`](tarmac_cost::ego::EgoModel::step) by this crate's tests on random inputs.

use burn::module::{Module, Param, ParamId};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use tarmac_cost::ego::KinematicBicycle;

/// Fixed parameter ids, so that an optimiser state saved by one process matches the parameters of
/// a model rebuilt by another (resuming a training run).
const PARAM_IDS: [u64; 4] = [0x7a_0001, 0x7a_0002, 0x7a_0003, 0x7a_0004];

/// The kinematic bicycle as a burn [`Module`] with four scalar parameters (each a `[1]` tensor,
/// stored in safetensors under the names `l_r`, `wheelbase`, `accel_gain`, `steer_gain`).
#[derive(Module, Debug)]
pub struct BurnBicycle {
    /// Distance from the rear axle to the reference point (m).
    pub l_r: Param<Tensor<1>>,
    /// Distance between the axles (m).
    pub wheelbase: Param<Tensor<1>>,
    /// Longitudinal acceleration at `acc = ±1` (m/s²).
    pub accel_gain: Param<Tensor<1>>,
    /// Road-wheel angle at `steer = ±1` (rad).
    pub steer_gain: Param<Tensor<1>>,
}

fn scalar_param(id: u64, value: f64, device: &Device) -> Param<Tensor<1>> {
    let t = Tensor::<1>::from_data(TensorData::from([value as f32]), device);
    // Gradients are tracked on an autodiff device; a plain device (inference, export) has none.
    let t = if t.is_autodiff() { t.require_grad() } else { t };
    Param::initialized(ParamId::from(id), t)
}

fn read_scalar(p: &Param<Tensor<1>>) -> f64 {
    let data = p.val().to_data();
    data.try_to_vec::<f32>()
        .map(|v| f64::from(v[0]))
        .unwrap_or(f64::NAN)
}

impl BurnBicycle {
    /// The burn mirror of `model`'s parameters on `device` (`dt` is not learnable and stays with
    /// the caller).
    pub fn new(model: &KinematicBicycle, device: &Device) -> Self {
        Self {
            l_r: scalar_param(PARAM_IDS[0], model.l_r, device),
            wheelbase: scalar_param(PARAM_IDS[1], model.wheelbase, device),
            accel_gain: scalar_param(PARAM_IDS[2], model.accel_gain, device),
            steer_gain: scalar_param(PARAM_IDS[3], model.steer_gain, device),
        }
    }

    /// The current parameters as the plain-Rust model, with time step `dt`.
    pub fn to_plain(&self, dt: f64) -> KinematicBicycle {
        KinematicBicycle {
            l_r: read_scalar(&self.l_r),
            wheelbase: read_scalar(&self.wheelbase),
            accel_gain: read_scalar(&self.accel_gain),
            steer_gain: read_scalar(&self.steer_gain),
            dt,
        }
    }
}

/// A batched, differentiable ego model that the trainer can fit: the bicycle alone or with a
/// residual correction ([`crate::residual`]).
pub trait BurnEgo: Module + Clone + std::fmt::Debug {
    /// Unrolls `actions [B, T, 2]` from `start [B, 4]`, returning the predicted states
    /// `[B, T, 4]` after each action. `past [B, K, 2]` are the actions before the start, oldest
    /// first (models without action memory ignore them).
    fn unroll(&self, start: Tensor<2>, past: Tensor<3>, actions: Tensor<3>, dt: f64) -> Tensor<3>;

    /// The kinematic part (for reporting its parameters).
    fn bicycle(&self) -> &BurnBicycle;
}

impl BurnBicycle {
    /// One batched step: `state [B, 4]` = `(x, y, yaw, v)`, `action [B, 2]` = `(acc, steer)` →
    /// next state `[B, 4]`, exactly the arithmetic of `KinematicBicycle::step` (explicit Euler
    /// from the old state; speed clamped at 0).
    pub fn step(&self, state: Tensor<2>, action: Tensor<2>, dt: f64) -> Tensor<2> {
        let col = |t: &Tensor<2>, i: usize| t.clone().narrow(1, i, 1);
        let (x, y, yaw, v) = (
            col(&state, 0),
            col(&state, 1),
            col(&state, 2),
            col(&state, 3),
        );
        let (acc, steer) = (col(&action, 0), col(&action, 1));
        let p = |q: &Param<Tensor<1>>| q.val().unsqueeze::<2>();
        let wheelbase = p(&self.wheelbase);
        let a = acc * p(&self.accel_gain);
        let tan_d = (steer * p(&self.steer_gain)).tan();
        let beta = (tan_d.clone() * p(&self.l_r) / wheelbase.clone()).atan();
        let heading = yaw.clone() + beta.clone();
        let vdt = v.clone().mul_scalar(dt);
        let x1 = x + vdt.clone() * heading.clone().cos();
        let y1 = y + vdt.clone() * heading.sin();
        let yaw1 = yaw + vdt * beta.cos() * tan_d / wheelbase;
        let v1 = relu(v + a.mul_scalar(dt));
        Tensor::cat(vec![x1, y1, yaw1, v1], 1)
    }
}

/// Splits `actions [B, T, 2]` into `T` tensors `[B, 2]`.
pub(crate) fn action_steps(actions: &Tensor<3>) -> Vec<Tensor<2>> {
    let [b, t, _] = actions.dims();
    (0..t)
        .map(|k| actions.clone().narrow(1, k, 1).reshape([b, 2]))
        .collect()
}

impl BurnEgo for BurnBicycle {
    fn unroll(&self, start: Tensor<2>, _past: Tensor<3>, actions: Tensor<3>, dt: f64) -> Tensor<3> {
        let mut s = start;
        let mut out = Vec::new();
        for a in action_steps(&actions) {
            s = self.step(s, a, dt);
            out.push(s.clone().unsqueeze_dim::<3>(1));
        }
        Tensor::cat(out, 1)
    }

    fn bicycle(&self) -> &BurnBicycle {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use tarmac_cost::ego::EgoModel;

    /// The burn forward and the cost crate's plain-Rust step agree on random states, actions and
    /// parameters (within `f32` precision), over single steps and a 10-step unroll.
    #[test]
    fn burn_step_equals_plain_rust_step() {
        let device = Device::flex();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        for _ in 0..20 {
            let plain = KinematicBicycle {
                l_r: rng.random_range(0.5..2.0),
                wheelbase: rng.random_range(2.0..3.5),
                accel_gain: rng.random_range(1.0..9.0),
                steer_gain: rng.random_range(0.2..1.0),
                dt: 0.05,
            };
            let model = BurnBicycle::new(&plain, &device);
            let b = 64;
            let t = 10;
            let states: Vec<[f64; 4]> = (0..b)
                .map(|_| {
                    [
                        rng.random_range(-20.0..20.0),
                        rng.random_range(-20.0..20.0),
                        rng.random_range(-3.1..3.1),
                        rng.random_range(0.0..15.0),
                    ]
                })
                .collect();
            let actions: Vec<[f64; 2]> = (0..b * t)
                .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
                .collect();
            let s_flat: Vec<f32> = states.iter().flatten().map(|&v| v as f32).collect();
            let a_flat: Vec<f32> = actions.iter().flatten().map(|&v| v as f32).collect();
            let start = Tensor::<2>::from_data(TensorData::new(s_flat, [b, 4]), &device);
            let acts = Tensor::<3>::from_data(TensorData::new(a_flat, [b, t, 2]), &device);
            let past = Tensor::<3>::zeros([b, 1, 2], &device);
            let pred = model
                .unroll(start, past, acts, plain.dt)
                .to_data()
                .try_to_vec::<f32>()
                .unwrap();
            for i in 0..b {
                let mut s = states[i];
                for k in 0..t {
                    let a = actions[i * t + k];
                    let a32 = [f64::from(a[0] as f32), f64::from(a[1] as f32)];
                    s = plain.step(&s, &a32);
                    for c in 0..4 {
                        let got = f64::from(pred[(i * t + k) * 4 + c]);
                        let tol = 1e-4 * (1.0 + s[c].abs());
                        assert!(
                            (got - s[c]).abs() < tol,
                            "sample {i} step {k} comp {c}: burn {got} vs plain {}",
                            s[c]
                        );
                    }
                }
            }
            let back = model.to_plain(plain.dt);
            for (p, q) in back.params().iter().zip(plain.params()) {
                assert!((p - q).abs() < 1e-6 * q.abs().max(1.0));
            }
        }
    }

    /// The burn gradient of one step w.r.t. the parameters matches the cost crate's analytic
    /// `param_jacobian` (so the learner and the planners differentiate the same function).
    #[test]
    fn burn_parameter_gradient_matches_plain_jacobian() {
        let device = Device::flex().autodiff();
        let plain = KinematicBicycle::default();
        let model = BurnBicycle::new(&plain, &device);
        let s = [1.0, 2.0, 0.4, 7.0];
        let a = [0.6, -0.35];
        let st = Tensor::<2>::from_data(
            TensorData::new(s.iter().map(|&v| v as f32).collect::<Vec<_>>(), [1, 4]),
            &device,
        );
        let at = Tensor::<2>::from_data(
            TensorData::new(a.iter().map(|&v| v as f32).collect::<Vec<_>>(), [1, 2]),
            &device,
        );
        let mut jac = [[0.0; 4]; 4];
        let a32 = [f64::from(a[0] as f32), f64::from(a[1] as f32)];
        plain.param_jacobian(&s, &a32, &mut jac);
        for r in 0..4 {
            let out = model
                .step(st.clone(), at.clone(), plain.dt)
                .narrow(1, r, 1)
                .sum();
            let grads = out.backward();
            let params = [
                &model.l_r,
                &model.wheelbase,
                &model.accel_gain,
                &model.steer_gain,
            ];
            for (param, jac_p) in params.iter().zip(&jac) {
                let g = param
                    .val()
                    .grad(&grads)
                    .map(|g| f64::from(g.to_data().try_to_vec::<f32>().unwrap()[0]))
                    .unwrap_or(0.0);
                assert!(
                    (g - jac_p[r]).abs() < 1e-4 * (1.0 + jac_p[r].abs()),
                    "d s'[{r}] / d θ: burn {g} vs analytic {}",
                    jac_p[r]
                );
            }
        }
    }
}
