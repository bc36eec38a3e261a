//! The driving cost of SPEC §4 (thesis eq. 5.1–5.10) written as burn tensor ops over a batch of
//! action sequences, differentiable by burn's autodiff.
//!
//! The planners use `tarmac_cost`'s fused kernel with its hand-derived gradient; this is the same
//! function the slow, obvious way (every pixel of every step as a tensor element), which is what a
//! network trained through the cost (the policy of thesis §5.2.3) needs, and what the kernel's
//! analytic gradient is checked against (this module's tests).
//!
//! `C = Σ_t γ^(t−1) [ Σ_px H_t·M_w + w_loc·(|x_t − x*| + |y_t − y*|) + w_yaw·|wrap(yaw_t − yaw*)| ]
//!    + Σ_{t≥2} [ w_acc_jerk·(acc_t − acc_{t−1})² + w_steer_jerk·(steer_t − steer_{t−1})² ]`
//! with `M_w = Σ_k W_k·[M_k ≠ 0]` and the heatmap `H = (L·G)^α` of SPEC §4 in the pose's frame.

use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use tarmac_cost::{BevView, CostParams, CostWeights};

use crate::error::{LearnError, Result};
use crate::model::BurnBicycle;

/// The pixel centres of an `h × w` frame at `res` m/px in the ego frame (SPEC §1: the ego's
/// reference point at the middle of the bottom edge, x forward, y left): `(ahead, left)`, each
/// `[1, h·w]` in metres, row-major.
pub fn pixel_offsets(h: usize, w: usize, res: f64, device: &Device) -> (Tensor<2>, Tensor<2>) {
    let mut fwd = Vec::with_capacity(h * w);
    let mut left = Vec::with_capacity(h * w);
    for i in 0..h {
        for j in 0..w {
            fwd.push(((h as f64 - 0.5 - i as f64) * res) as f32);
            left.push(((w as f64 / 2.0 - 0.5 - j as f64) * res) as f32);
        }
    }
    let row = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [1, h * w]), device);
    (row(fwd), row(left))
}

/// `Σ_px H·M` for poses `[x, y, yaw, v]` (each `[B, 1]`) over the pixels at `offsets`
/// ([`pixel_offsets`]) against weighted maps `map` (`[1, P]` shared or `[B, P]` per sample),
/// `[B]`: the heatmap `H = (L·G)^α` of SPEC §4 in each pose's frame.
pub fn heatmap_dot(
    params: &CostParams,
    offsets: [&Tensor<2>; 2],
    pose: [Tensor<2>; 4],
    map: Tensor<2>,
) -> Tensor<1> {
    let hp = &params.heatmap;
    let [x, y, yaw, v] = pose;
    let dx = offsets[0].clone() - x;
    let dy = offsets[1].clone() - y;
    let (c, s) = (yaw.clone().cos(), yaw.sin());
    let a_long = c.clone() * dx.clone() + s.clone() * dy.clone();
    let a_lat = c * dy - s * dx;
    let d_lat = v
        .clone()
        .mul_scalar(hp.k_lat_v)
        .add_scalar(hp.k_lat * hp.width + hp.b_lat + hp.b_lat_v);
    let d_long = v
        .mul_scalar(hp.k_long_v)
        .add_scalar(hp.k_long * hp.length + hp.b_long + hp.b_long_v);
    let l = relu((d_lat.clone() - a_lat.abs()) / d_lat.sub_scalar(hp.width / 2.0));
    let g = ((d_long.clone() - a_long.abs()) / d_long.sub_scalar(hp.length / 2.0)).clamp(0.0, 1.0);
    let heat = (l * g).powf_scalar(hp.alpha);
    let [b, _] = heat.dims();
    (heat * map).sum_dim(1).reshape([b])
}

/// The cost over fixed frames, for batches of action sequences.
#[derive(Debug, Clone)]
pub struct TensorCost {
    /// Pixel centres ahead (m), `[1, H·W]`.
    fwd: Tensor<2>,
    /// Pixel centres to the left (m), `[1, H·W]`.
    left: Tensor<2>,
    /// Weighted map of each frame, `[1, H·W]`; one frame is repeated over the horizon.
    maps: Vec<Tensor<2>>,
    params: CostParams,
    weights: CostWeights,
}

impl TensorCost {
    /// The cost against `frames` (one frame: repeated over the horizon; else frame `t−1` for step
    /// `t`) with `weights` and `params`.
    pub fn new(
        frames: &[BevView<'_>],
        weights: &CostWeights,
        params: CostParams,
        device: &Device,
    ) -> Result<Self> {
        let first = frames.first().ok_or_else(|| LearnError::Config {
            path: "<tensor cost>".into(),
            message: "no frames".into(),
        })?;
        let (c, h, w, res) = (
            first.channels(),
            first.height(),
            first.width(),
            first.meters_per_pixel(),
        );
        if weights.class.len() != c {
            return Err(LearnError::Config {
                path: "<tensor cost>".into(),
                message: format!(
                    "{} class weights for a {c}-channel BEV",
                    weights.class.len()
                ),
            });
        }
        let (fwd, left) = pixel_offsets(h, w, res, device);
        let row = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [1, h * w]), device);
        let maps = frames
            .iter()
            .map(|f| {
                let mut m = vec![0.0f32; h * w];
                for (k, &wk) in weights.class.iter().enumerate() {
                    for (px, &b) in m.iter_mut().zip(f.channel(k)) {
                        if b != 0 {
                            *px += wk as f32;
                        }
                    }
                }
                row(m)
            })
            .collect();
        Ok(Self {
            fwd,
            left,
            maps,
            params,
            weights: weights.clone(),
        })
    }

    /// `Σ_px H·M_w` of the frame of step `t` (1-based) for poses `x, y, yaw, v` (each `[B, 1]`),
    /// `[B]`.
    fn map_term(
        &self,
        t: usize,
        x: Tensor<2>,
        y: Tensor<2>,
        yaw: Tensor<2>,
        v: Tensor<2>,
    ) -> Tensor<1> {
        let map = &self.maps[if self.maps.len() == 1 { 0 } else { t - 1 }];
        heatmap_dot(
            &self.params,
            [&self.fwd, &self.left],
            [x, y, yaw, v],
            map.clone(),
        )
    }

    /// The total cost `[B]` of `actions [B, T, 2]` from `start [B, 4]` through `ego` (step `dt`)
    /// towards `target [B, 3]` (`x, y, yaw` in the frames' ego frame; the yaw term only with
    /// `use_yaw`).
    pub fn cost(
        &self,
        ego: &BurnBicycle,
        dt: f64,
        start: Tensor<2>,
        actions: Tensor<3>,
        target: Tensor<2>,
        use_yaw: bool,
    ) -> Tensor<1> {
        let [b, t_max, _] = actions.dims();
        let col = |t: &Tensor<2>, i: usize| t.clone().narrow(1, i, 1);
        let (tx, ty, tyaw) = (col(&target, 0), col(&target, 1), col(&target, 2));
        let w = &self.weights;
        let mut s = start;
        let mut total: Option<Tensor<1>> = None;
        let mut disc = 1.0;
        let mut prev: Option<Tensor<2>> = None;
        for t in 0..t_max {
            let a = actions.clone().narrow(1, t, 1).reshape([b, 2]);
            s = ego.step(s, a.clone(), dt);
            let (x, y, yaw, v) = (col(&s, 0), col(&s, 1), col(&s, 2), col(&s, 3));
            let mut step = self.map_term(t + 1, x.clone(), y.clone(), yaw.clone(), v);
            let loc = (x - tx.clone()).abs() + (y - ty.clone()).abs();
            step = step + loc.mul_scalar(w.location).reshape([b]);
            if use_yaw {
                let e = yaw - tyaw.clone();
                let wrapped = e.clone().sin().atan2(e.cos());
                step = step + wrapped.abs().mul_scalar(w.yaw).reshape([b]);
            }
            let mut term = step.mul_scalar(disc);
            if let Some(p) = prev {
                let d = a.clone() - p;
                let jerk_w = Tensor::<2>::from_data(
                    TensorData::new(vec![w.acc_jerk as f32, w.steer_jerk as f32], [1, 2]),
                    &d.device(),
                );
                term = term + (d.clone() * d * jerk_w).sum_dim(1).reshape([b]);
            }
            prev = Some(a);
            total = Some(match total {
                Some(acc) => acc + term,
                None => term,
            });
            disc *= self.params.discount;
        }
        total.unwrap_or_else(|| Tensor::zeros([b], &self.fwd.device()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use tarmac_cost::{Bev, CostEngine, KinematicBicycle, Target, World};

    /// The fused kernel's cost and analytic gradient (the planners' `f64` checking path) equal the
    /// tensor-op cost and burn's autodiff gradient, on random frames, states, actions and targets
    /// (a 1 % change of the heatmap's α fails it).
    #[test]
    fn kernel_gradient_equals_burn_autodiff() {
        let device = Device::flex().autodiff();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (h, w, res) = (48usize, 40usize, 0.5);
        let model = KinematicBicycle::default();
        let ego = BurnBicycle::new(&model, &device);
        let params = CostParams::default();
        for case in 0..6 {
            // Every other case without the target pull, so the map part dominates the value.
            let weights = if case % 2 == 0 {
                CostWeights::thesis_mpc()
            } else {
                CostWeights {
                    location: 0.0,
                    yaw: 0.0,
                    ..CostWeights::thesis_mpc()
                }
            };
            let mut bev = Bev::zeros(12, h, w, res).unwrap();
            for b in bev.data_mut().iter_mut() {
                *b = u8::from(rng.random_bool(0.3));
            }
            let world = World::Repeated(bev.view());
            let target = Target {
                x: rng.random_range(5.0..20.0),
                y: rng.random_range(-3.0..3.0),
                yaw: Some(rng.random_range(-0.5..0.5)),
            };
            let s0 = [
                rng.random_range(0.0..2.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.5..8.0),
            ];
            let actions: Vec<[f64; 2]> = (0..10)
                .map(|_| [rng.random_range(-0.8..0.8), rng.random_range(-0.5..0.5)])
                .collect();
            // Round the inputs to f32 so both sides see the same numbers.
            let r = |x: f64| f64::from(x as f32);
            let s0 = s0.map(r);
            let actions: Vec<[f64; 2]> = actions.iter().map(|a| a.map(r)).collect();
            let target = Target {
                x: r(target.x),
                y: r(target.y),
                yaw: target.yaw.map(r),
            };
            let mut engine = CostEngine::<f64>::new(params).unwrap();
            engine.prepare(&world, &weights, target).unwrap();
            let mut grad = vec![[0.0; 2]; 10];
            let exact = engine
                .cost_and_grad(&model, &s0, &actions, &mut grad)
                .unwrap();

            let cost = TensorCost::new(&[bev.view()], &weights, params, &device).unwrap();
            let f = |v: Vec<f64>, shape: Vec<usize>| {
                let v: Vec<f32> = v.into_iter().map(|x| x as f32).collect();
                TensorData::new(v, shape)
            };
            let start = Tensor::<2>::from_data(f(s0.to_vec(), vec![1, 4]), &device);
            let acts = Tensor::<3>::from_data(
                f(actions.iter().flatten().copied().collect(), vec![1, 10, 2]),
                &device,
            )
            .require_grad();
            let tgt = Tensor::<2>::from_data(
                f(vec![target.x, target.y, target.yaw.unwrap()], vec![1, 3]),
                &device,
            );
            let value = cost.cost(&ego, model.dt, start, acts.clone(), tgt, true);
            let got = f64::from(value.clone().sum().into_scalar::<f32>());
            let grads = value.sum().backward();
            let g = acts
                .grad(&grads)
                .expect("actions are tracked")
                .to_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert!(
                (got - exact).abs() <= 1e-4 * exact.abs().max(1.0),
                "case {case}: tensor cost {got} vs kernel {exact}"
            );
            let scale = grad.iter().flatten().fold(1.0f64, |m, x| m.max(x.abs()));
            for (k, (a, b)) in grad.iter().flatten().zip(&g).enumerate() {
                assert!(
                    (a - f64::from(*b)).abs() <= 2e-3 * scale,
                    "case {case}, component {k}: kernel {a} vs autodiff {b} (scale {scale})"
                );
            }
        }
    }
}
