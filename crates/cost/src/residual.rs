//! The residual ego model: the kinematic bicycle plus a small MLP correction that also reads the
//! last [`PAST_ACTIONS`] actions, with the Jacobians the cost's adjoint needs so that a planner can
//! plan with it ([`ResidualEgo`]).
//!
//! The simulator's truth has what the bicycle cannot express (actuator lags and rate limits, a
//! drive force that falls with speed, drag, brakes stronger than the throttle, understeer). The
//! lags dominate under changing commands, and the actuators' state is not in `s`, so the
//! correction sees the recent actions: `s' = bicycle(s, a) + c(v, a, a_{t−1}, …, a_{t−K})`, where
//! the MLP `[v/10, acc, steer, a_{t−1}, …, a_{t−K}] → tanh(32) → tanh(32) → 4` outputs a per-step
//! correction `(Δlong, Δlat, Δyaw, Δv)` (scaled by [`OUTPUT_SCALE`]), the position part in the ego
//! frame of the old state, and the speed is kept at or above 0.
//!
//! `tarmac-learn` trains it (on burn) and writes its weights as [`ResidualBicycle`]'s JSON form;
//! this crate holds the plain-`f64` model. Written by hand: 32-wide layers, where a tensor library
//! would cost more in dispatch than the arithmetic.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops over (output, input) components read clearer here"
)]

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::ego::{Action, EgoModel, EgoModelError, KinematicBicycle, State, StepJacobian};

/// Actions before a step that the correction reads: 10 steps = 0.5 s, longer than the truth's
/// actuator lags.
pub const PAST_ACTIONS: usize = 10;
/// Hidden width of the MLP.
pub const HIDDEN: usize = 32;
/// Input features: `v / 10`, `acc`, `steer`, then the [`PAST_ACTIONS`] previous actions, newest
/// first.
pub const INPUTS: usize = 3 + 2 * PAST_ACTIONS;
/// Scale of the four outputs `(Δlong m, Δlat m, Δyaw rad, Δv m/s)` per step: the network's raw
/// outputs are O(1) while the corrections are centimetres and centi-radians.
pub const OUTPUT_SCALE: [f64; 4] = [0.02, 0.02, 0.01, 0.05];

/// The MLP's weights, row-major `[in, out]` matrices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MlpWeights {
    /// `[INPUTS, HIDDEN]`.
    pub w1: Vec<f64>,
    /// `[HIDDEN]`.
    pub b1: Vec<f64>,
    /// `[HIDDEN, HIDDEN]`.
    pub w2: Vec<f64>,
    /// `[HIDDEN]`.
    pub b2: Vec<f64>,
    /// `[HIDDEN, 4]`.
    pub w3: Vec<f64>,
    /// `[4]`.
    pub b3: Vec<f64>,
}

/// The MLP's activations at one input, kept for its Jacobian.
struct Activations {
    h1: [f64; HIDDEN],
    h2: [f64; HIDDEN],
    /// The scaled correction.
    c: [f64; 4],
}

impl MlpWeights {
    /// Seeded initialisation: uniform `±1/√fan_in` for the hidden layers, zero output layer (the
    /// residual model starts as the bicycle).
    pub fn init(seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut uni = |n: usize, fan_in: usize| -> Vec<f64> {
            let k = 1.0 / (fan_in as f64).sqrt();
            (0..n).map(|_| rng.random_range(-k..k)).collect()
        };
        Self {
            w1: uni(INPUTS * HIDDEN, INPUTS),
            b1: uni(HIDDEN, INPUTS),
            w2: uni(HIDDEN * HIDDEN, HIDDEN),
            b2: uni(HIDDEN, HIDDEN),
            w3: vec![0.0; HIDDEN * 4],
            b3: vec![0.0; 4],
        }
    }

    /// Whether every array has its shape and finite values.
    pub fn is_valid(&self) -> bool {
        let ok = |v: &[f64], n: usize| v.len() == n && v.iter().all(|x| x.is_finite());
        ok(&self.w1, INPUTS * HIDDEN)
            && ok(&self.b1, HIDDEN)
            && ok(&self.w2, HIDDEN * HIDDEN)
            && ok(&self.b2, HIDDEN)
            && ok(&self.w3, HIDDEN * 4)
            && ok(&self.b3, 4)
    }

    /// The forward pass; `past` newest first (missing ones are 0).
    fn forward(&self, v: f64, a: &Action, past: &[Action]) -> Activations {
        let x = mlp_input(v, a, past);
        let mut h1: [f64; HIDDEN] = self.b1[..HIDDEN].try_into().expect("HIDDEN biases");
        for (xi, row) in x.iter().zip(self.w1.chunks_exact(HIDDEN)) {
            for (h, w) in h1.iter_mut().zip(row) {
                *h += xi * w;
            }
        }
        h1.iter_mut().for_each(|h| *h = h.tanh());
        let mut h2: [f64; HIDDEN] = self.b2[..HIDDEN].try_into().expect("HIDDEN biases");
        for (hi, row) in h1.iter().zip(self.w2.chunks_exact(HIDDEN)) {
            for (h, w) in h2.iter_mut().zip(row) {
                *h += hi * w;
            }
        }
        h2.iter_mut().for_each(|h| *h = h.tanh());
        let mut o: [f64; 4] = self.b3[..4].try_into().expect("4 biases");
        for (hi, row) in h2.iter().zip(self.w3.chunks_exact(4)) {
            for (oj, w) in o.iter_mut().zip(row) {
                *oj += hi * w;
            }
        }
        let c = std::array::from_fn(|r| o[r] * OUTPUT_SCALE[r]);
        Activations { h1, h2, c }
    }

    /// `∂c_r/∂x_i` at the activations `act` (reverse mode, one pass per output).
    fn jacobian(&self, act: &Activations) -> [[f64; INPUTS]; 4] {
        let d1: [f64; HIDDEN] = std::array::from_fn(|j| 1.0 - act.h1[j] * act.h1[j]);
        let d2: [f64; HIDDEN] = std::array::from_fn(|k| 1.0 - act.h2[k] * act.h2[k]);
        std::array::from_fn(|r| {
            let g2: [f64; HIDDEN] =
                std::array::from_fn(|k| OUTPUT_SCALE[r] * self.w3[k * 4 + r] * d2[k]);
            let g1: [f64; HIDDEN] = std::array::from_fn(|j| {
                let row = &self.w2[j * HIDDEN..(j + 1) * HIDDEN];
                d1[j] * row.iter().zip(&g2).map(|(w, g)| w * g).sum::<f64>()
            });
            std::array::from_fn(|i| {
                let row = &self.w1[i * HIDDEN..(i + 1) * HIDDEN];
                row.iter().zip(&g1).map(|(w, g)| w * g).sum::<f64>()
            })
        })
    }
}

/// [`INPUTS`] rounded up to whole 8-lane vectors, for the fast path's rows over the inputs.
const INPUTS_PADDED: usize = INPUTS.div_ceil(8) * 8;

/// The MLP in `f32`, laid out for the planner's hot loop: every loop runs along a contiguous row
/// of 32 (or [`INPUTS_PADDED`]) values, so that the compiler vectorises it (8 lanes per AVX2
/// register, 4 per SSE2 / NEON one), the transposed copies serving the reverse pass.
/// Written by hand: the planner evaluates it ~400 times per control step, too small for a tensor
/// library's dispatch to pay.
#[derive(Debug, Clone, PartialEq)]
struct FastMlp {
    /// `w1[i][j]`: input `i` to hidden unit `j`.
    w1: [[f32; HIDDEN]; INPUTS],
    b1: [f32; HIDDEN],
    /// `w2[j][k]`.
    w2: [[f32; HIDDEN]; HIDDEN],
    b2: [f32; HIDDEN],
    /// `w3t[r][k]`: hidden unit `k` to output `r`, times the output's scale.
    w3t: [[f32; HIDDEN]; 4],
    /// The output biases, times the outputs' scales.
    b3: [f32; 4],
    /// `w2t[k][j] = w2[j][k]`.
    w2t: [[f32; HIDDEN]; HIDDEN],
    /// `w1t[j][i] = w1[i][j]`, zero past [`INPUTS`].
    w1t: [[f32; INPUTS_PADDED]; HIDDEN],
    /// Whether to run the AVX2 build of the loops (the process's kernel is AVX2 or AVX-512).
    avx2: bool,
}

/// Floats of a fast step's record ([`EgoModel::record_len`]): both hidden layers' activations,
/// then the scaled correction.
const RECORD: usize = 2 * HIDDEN + 4;

/// `tanh` for the fast path: `1 − 2/(e^{2x} + 1)` with the cost kernel's branch-free `exp`,
/// odd by construction; within `f32` rounding of `tanh` (absolutely).
#[inline(always)]
fn fast_tanh(x: f32) -> f32 {
    let x = x.clamp(-9.0, 9.0);
    1.0 - 2.0 / (crate::heatmap::fast_exp_f32(2.0 * x) + 1.0)
}

/// `a·b + c`: fused where the build has FMA (`FMA`; elsewhere `mul_add` would be a library call).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// The sum of `a[k]·b[k]` in eight lane sums (a plain fold would keep one scalar sum).
#[inline(always)]
fn dot32<const FMA: bool>(a: &[f32; HIDDEN], b: &[f32; HIDDEN]) -> f32 {
    let mut lanes = [0.0f32; 8];
    for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for l in 0..8 {
            lanes[l] = madd::<FMA>(ca[l], cb[l], lanes[l]);
        }
    }
    lanes.iter().sum()
}

/// The fast path's forward pass: the scaled correction, the record keeping both hidden layers'
/// activations and the correction.
#[inline(always)]
fn fast_forward<const FMA: bool>(m: &FastMlp, x: &[f32; INPUTS], record: &mut [f32; RECORD]) {
    let mut h1 = m.b1;
    for (xi, row) in x.iter().zip(&m.w1) {
        for (h, w) in h1.iter_mut().zip(row) {
            *h = madd::<FMA>(*xi, *w, *h);
        }
    }
    h1.iter_mut().for_each(|h| *h = fast_tanh(*h));
    let mut h2 = m.b2;
    for (hj, row) in h1.iter().zip(&m.w2) {
        for (h, w) in h2.iter_mut().zip(row) {
            *h = madd::<FMA>(*hj, *w, *h);
        }
    }
    h2.iter_mut().for_each(|h| *h = fast_tanh(*h));
    record[..HIDDEN].copy_from_slice(&h1);
    record[HIDDEN..2 * HIDDEN].copy_from_slice(&h2);
    for r in 0..4 {
        record[2 * HIDDEN + r] = m.b3[r] + dot32::<FMA>(&h2, &m.w3t[r]);
    }
}

/// The fast path's reverse pass: `Σ_r μ_r·∂c_r/∂x_i` at the activations of `record`, in one pass
/// (the output layer's rows weighed by `μ` first).
#[inline(always)]
fn fast_vjp<const FMA: bool>(
    m: &FastMlp,
    record: &[f32; RECORD],
    mu: &[f32; 4],
) -> [f32; INPUTS_PADDED] {
    let (h1, h2) = record.split_at(HIDDEN);
    let mut g2 = [0.0f32; HIDDEN];
    for (k, g) in g2.iter_mut().enumerate() {
        let w = (0..4).fold(0.0, |acc, r| madd::<FMA>(mu[r], m.w3t[r][k], acc));
        *g = w * (1.0 - h2[k] * h2[k]);
    }
    let mut g1 = [0.0f32; HIDDEN];
    for (gk, row) in g2.iter().zip(&m.w2t) {
        for (g, w) in g1.iter_mut().zip(row) {
            *g = madd::<FMA>(*gk, *w, *g);
        }
    }
    let mut gx = [0.0f32; INPUTS_PADDED];
    for ((gj, hj), row) in g1.iter().zip(h1).zip(&m.w1t) {
        let gj = gj * (1.0 - hj * hj);
        for (g, w) in gx.iter_mut().zip(row) {
            *g = madd::<FMA>(gj, *w, *g);
        }
    }
    gx
}

/// [`fast_forward`] compiled for AVX2 and FMA (the compiler vectorises its loops eight lanes
/// wide).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fast_forward_avx2(m: &FastMlp, x: &[f32; INPUTS], record: &mut [f32; RECORD]) {
    fast_forward::<true>(m, x, record);
}

/// [`fast_vjp`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fast_vjp_avx2(
    m: &FastMlp,
    record: &[f32; RECORD],
    mu: &[f32; 4],
) -> [f32; INPUTS_PADDED] {
    fast_vjp::<true>(m, record, mu)
}

impl FastMlp {
    fn new(w: &MlpWeights, kernel: crate::Kernel) -> Self {
        let f = |v: f64| v as f32;
        let w1 = std::array::from_fn(|i| std::array::from_fn(|j| f(w.w1[i * HIDDEN + j])));
        let w2 = std::array::from_fn(|j| std::array::from_fn(|k| f(w.w2[j * HIDDEN + k])));
        let w2t = std::array::from_fn(|k| std::array::from_fn(|j| f(w.w2[j * HIDDEN + k])));
        let w1t = std::array::from_fn(|j| {
            std::array::from_fn(|i| {
                if i < INPUTS {
                    f(w.w1[i * HIDDEN + j])
                } else {
                    0.0
                }
            })
        });
        Self {
            w1,
            b1: std::array::from_fn(|j| f(w.b1[j])),
            w2,
            b2: std::array::from_fn(|k| f(w.b2[k])),
            w3t: std::array::from_fn(|r| {
                std::array::from_fn(|k| f(w.w3[k * 4 + r] * OUTPUT_SCALE[r]))
            }),
            b3: std::array::from_fn(|r| f(w.b3[r] * OUTPUT_SCALE[r])),
            w2t,
            w1t,
            avx2: matches!(kernel, crate::Kernel::Avx2 | crate::Kernel::Avx512)
                && kernel.is_supported(),
        }
    }

    /// The correction at input `x`, with its record for [`FastMlp::vjp`].
    fn forward(&self, x: &[f64; INPUTS], record: &mut [f32; RECORD]) -> [f64; 4] {
        let x32: [f32; INPUTS] = std::array::from_fn(|i| x[i] as f32);
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU supports the AVX2 kernel (AVX2 and FMA).
            unsafe { fast_forward_avx2(self, &x32, record) };
        } else {
            fast_forward::<false>(self, &x32, record);
        }
        #[cfg(not(target_arch = "x86_64"))]
        fast_forward::<false>(self, &x32, record);
        std::array::from_fn(|r| f64::from(record[2 * HIDDEN + r]))
    }

    /// `Σ_r μ_r·∂c_r/∂x_i` at the step `record` holds.
    fn vjp(&self, record: &[f32; RECORD], mu: &[f64; 4]) -> [f64; INPUTS] {
        let mu32 = mu.map(|m| m as f32);
        #[cfg(target_arch = "x86_64")]
        let gx = if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU supports the AVX2 kernel (AVX2 and FMA).
            unsafe { fast_vjp_avx2(self, record, &mu32) }
        } else {
            fast_vjp::<false>(self, record, &mu32)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let gx = fast_vjp::<false>(self, record, &mu32);
        std::array::from_fn(|i| f64::from(gx[i]))
    }
}

/// The MLP's input vector: `v/10`, the action, then `past` (newest first, missing ones 0).
fn mlp_input(v: f64, a: &Action, past: &[Action]) -> [f64; INPUTS] {
    let mut x = [0.0; INPUTS];
    x[0] = v / 10.0;
    x[1] = a[0];
    x[2] = a[1];
    for (k, p) in past.iter().take(PAST_ACTIONS).enumerate() {
        x[3 + 2 * k] = p[0];
        x[4 + 2 * k] = p[1];
    }
    x
}

/// The residual model: bicycle step plus MLP correction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResidualBicycle {
    /// The kinematic part (trained jointly with the MLP).
    pub bicycle: KinematicBicycle,
    /// The correction network.
    pub residual: MlpWeights,
}

impl ResidualBicycle {
    /// Checks the bicycle's parameters and the MLP's shapes and values.
    pub fn validate(&self) -> Result<(), EgoModelError> {
        self.bicycle.validate()?;
        if !self.residual.is_valid() {
            return Err(EgoModelError::InvalidParam {
                name: "residual",
                value: f64::NAN,
                why: "the MLP's arrays must have their shapes and finite values",
            });
        }
        Ok(())
    }

    /// One step from state `s` under action `a`, after the actions `past` (oldest first).
    pub fn step(&self, s: &State, a: &Action, past: &[Action]) -> State {
        let mut newest_first = [[0.0; 2]; PAST_ACTIONS];
        for (slot, p) in newest_first.iter_mut().zip(past.iter().rev()) {
            *slot = *p;
        }
        self.step_newest_first(s, a, &newest_first)
    }

    /// Unrolls `actions` from `start` after `past` (oldest first): the states after each action.
    pub fn rollout(&self, start: State, past: &[Action], actions: &[Action]) -> Vec<State> {
        let mut hist: Vec<Action> = past.to_vec();
        let mut s = start;
        let mut out = Vec::with_capacity(actions.len());
        for a in actions {
            s = self.step(&s, a, &hist);
            hist.push(*a);
            out.push(s);
        }
        out
    }

    /// [`ResidualBicycle::step`] with `past` newest first.
    fn step_newest_first(&self, s: &State, a: &Action, past: &[Action]) -> State {
        self.apply(s, a, &self.residual.forward(s[3], a, past).c)
    }

    /// One step with its Jacobians w.r.t. the state, the action and each earlier action (`past`
    /// newest first; `dpast[k]` is `∂s'/∂past[k]`, for the first `past.len()` entries).
    fn step_with_jacobians(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        dpast: &mut [[[f64; 2]; 4]],
    ) -> (State, StepJacobian) {
        let act = self.residual.forward(s[3], a, past);
        let dc = self.residual.jacobian(&act);
        self.apply_with_jacobian(s, a, &act.c, &dc, past.len(), dpast)
    }

    /// The bicycle's step from `s` under `a` plus the correction `c`.
    fn apply(&self, s: &State, a: &Action, c: &[f64; 4]) -> State {
        let mut n = self.bicycle.step(s, a);
        let (sy, cy) = s[2].sin_cos();
        n[0] += cy * c[0] - sy * c[1];
        n[1] += sy * c[0] + cy * c[1];
        n[2] += c[2];
        n[3] = (n[3] + c[3]).max(0.0);
        n
    }

    /// [`ResidualBicycle::apply`] with its Jacobians, given the correction's `dc[r][i] =
    /// ∂c_r/∂x_i` (`x` the MLP's input) and `past` earlier actions.
    fn apply_with_jacobian(
        &self,
        s: &State,
        a: &Action,
        c: &[f64; 4],
        dc: &[[f64; INPUTS]; 4],
        past: usize,
        dpast: &mut [[[f64; 2]; 4]],
    ) -> (State, StepJacobian) {
        let (mut n, mut j) = self.bicycle.step_with_jacobian(s, a);
        let (sy, cy) = s[2].sin_cos();
        n[0] += cy * c[0] - sy * c[1];
        n[1] += sy * c[0] + cy * c[1];
        n[2] += c[2];
        let v_pre = n[3] + c[3];
        n[3] = v_pre.max(0.0);
        // The speed's gate: `max(0, u)` passes its slope for u ≥ 0, as the bicycle's does.
        let gate = if v_pre >= 0.0 { 1.0 } else { 0.0 };
        // The state's rows as functions of the correction's input `i`.
        let rows = |i: usize| -> [f64; 4] {
            [
                cy * dc[0][i] - sy * dc[1][i],
                sy * dc[0][i] + cy * dc[1][i],
                dc[2][i],
                dc[3][i],
            ]
        };
        // Through the rotation of the position part by the old yaw.
        j.ds[0][2] += -sy * c[0] - cy * c[1];
        j.ds[1][2] += cy * c[0] - sy * c[1];
        let dv = rows(0);
        for (r, d) in dv.iter().enumerate() {
            j.ds[r][3] += d / 10.0;
        }
        for col in 0..2 {
            let d = rows(1 + col);
            for (r, dr) in d.iter().enumerate() {
                j.da[r][col] += dr;
            }
        }
        j.ds[3].iter_mut().for_each(|d| *d *= gate);
        j.da[3].iter_mut().for_each(|d| *d *= gate);
        for (k, out) in dpast.iter_mut().enumerate().take(past.min(PAST_ACTIONS)) {
            for col in 0..2 {
                let d = rows(3 + 2 * k + col);
                for r in 0..4 {
                    out[r][col] = d[r] * if r == 3 { gate } else { 1.0 };
                }
            }
        }
        (n, j)
    }
}

impl ResidualBicycle {
    /// [`EgoModel::step_vjp`] of a fast step from `s` under `a` after `past` earlier actions,
    /// recorded in `record` by [`FastMlp::forward`]: the bicycle's Jacobians times `λ`, then the
    /// correction's share by one reverse pass of the MLP.
    fn step_vjp_fast(
        &self,
        mlp: &FastMlp,
        (s, a, past): (&State, &Action, usize),
        record: &[f32; RECORD],
        lam: &State,
        dpast: &mut [Action],
    ) -> (State, Action) {
        let (n, j) = self.bicycle.step_with_jacobian(s, a);
        let c: [f64; 4] = std::array::from_fn(|r| f64::from(record[2 * HIDDEN + r]));
        // The speed's gate (see `apply_with_jacobian`) on every entry of the speed's row.
        let gate = if n[3] + c[3] >= 0.0 { 1.0 } else { 0.0 };
        let l = [lam[0], lam[1], lam[2], lam[3] * gate];
        let mut ds: State = std::array::from_fn(|col| (0..4).map(|r| l[r] * j.ds[r][col]).sum());
        let mut da: Action = std::array::from_fn(|col| (0..4).map(|r| l[r] * j.da[r][col]).sum());
        let (sy, cy) = s[2].sin_cos();
        // Through the rotation of the position part by the old yaw.
        ds[2] += l[0] * (-sy * c[0] - cy * c[1]) + l[1] * (cy * c[0] - sy * c[1]);
        // The correction's adjoint: the position rows rotated back into the correction's frame.
        let mu = [cy * l[0] + sy * l[1], -sy * l[0] + cy * l[1], l[2], l[3]];
        let gx = mlp.vjp(record, &mu);
        ds[3] += gx[0] / 10.0;
        da[0] += gx[1];
        da[1] += gx[2];
        for (k, out) in dpast.iter_mut().enumerate().take(past.min(PAST_ACTIONS)) {
            *out = [gx[3 + 2 * k], gx[4 + 2 * k]];
        }
        (ds, da)
    }
}

/// A [`ResidualBicycle`] as a planner's [`EgoModel`]: its memory holds the actions executed
/// before the plan's first step ([`EgoModel::set_executed`]), and a plan's later steps read the
/// plan's own earlier actions ([`EgoModel::memory`]).
///
/// Its learnable parameters are not exposed through the trait ([`EgoModel::num_params`] is 0):
/// `tarmac-learn` trains the bicycle and the MLP together on burn.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualEgo {
    model: ResidualBicycle,
    /// The executed actions, newest first.
    executed: [Action; PAST_ACTIONS],
    /// The MLP in `f32` for planning ([`ResidualEgo::fast`]); `None`: exact, in `f64`.
    fast: Option<Box<FastMlp>>,
}

impl ResidualEgo {
    /// The planner's model for `model` (validated), exact (`f64`), with no executed actions yet
    /// (all `(0, 0)`: a car at rest with released pedals, as the training data starts an episode).
    pub fn new(model: ResidualBicycle) -> Result<Self, EgoModelError> {
        model.validate()?;
        Ok(Self {
            model,
            executed: [[0.0; 2]; PAST_ACTIONS],
            fast: None,
        })
    }

    /// [`ResidualEgo::new`] with the MLP evaluated in `f32`, vectorised for the process's kernel
    /// ([`crate::Kernel::from_env`]; an invalid `TARMAC_SIMD` falls back to the generic loops
    /// here, and the planner's cost engine reports it): what planners use. Its corrections and
    /// vector–Jacobian products ([`EgoModel::step_vjp`], the cost engine's adjoint pass) agree
    /// with the exact model's to `f32` precision; its full Jacobians are the exact model's.
    pub fn fast(model: ResidualBicycle) -> Result<Self, EgoModelError> {
        let mut ego = Self::new(model)?;
        let kernel = crate::Kernel::from_env().unwrap_or(crate::Kernel::Generic);
        ego.fast = Some(Box::new(FastMlp::new(&ego.model.residual, kernel)));
        Ok(ego)
    }
}

impl EgoModel for ResidualEgo {
    /// The first step of a plan: after the executed actions.
    fn step(&self, s: &State, a: &Action) -> State {
        self.step_after(s, a, &self.executed)
    }

    fn step_with_jacobian(&self, s: &State, a: &Action) -> (State, StepJacobian) {
        self.step_after_with_jacobian(s, a, &self.executed, &mut [])
    }

    fn num_params(&self) -> usize {
        0
    }

    fn params(&self) -> Vec<f64> {
        Vec::new()
    }

    fn param_names(&self) -> &'static [&'static str] {
        &[]
    }

    fn set_params(&mut self, p: &[f64]) -> Result<(), EgoModelError> {
        if p.is_empty() {
            Ok(())
        } else {
            Err(EgoModelError::ParamCount {
                expected: 0,
                got: p.len(),
            })
        }
    }

    fn param_jacobian(&self, _s: &State, _a: &Action, _out: &mut [[f64; 4]]) {}

    fn memory(&self) -> usize {
        PAST_ACTIONS
    }

    fn executed(&self) -> &[Action] {
        &self.executed
    }

    fn set_executed(&mut self, executed: &[Action]) {
        self.executed = [[0.0; 2]; PAST_ACTIONS];
        for (slot, a) in self.executed.iter_mut().zip(executed) {
            *slot = *a;
        }
    }

    /// Exact or fast, as built.
    fn step_after(&self, s: &State, a: &Action, past: &[Action]) -> State {
        match &self.fast {
            None => self.model.step_newest_first(s, a, past),
            Some(f) => {
                let c = f.forward(&mlp_input(s[3], a, past), &mut [0.0; RECORD]);
                self.model.apply(s, a, &c)
            }
        }
    }

    /// The exact model's step and Jacobians, for both builds (the fast one's planner gradient
    /// goes through [`EgoModel::step_vjp`]).
    fn step_after_with_jacobian(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        dpast: &mut [[[f64; 2]; 4]],
    ) -> (State, StepJacobian) {
        self.model.step_with_jacobians(s, a, past, dpast)
    }

    fn record_len(&self) -> usize {
        if self.fast.is_some() { RECORD } else { 0 }
    }

    fn step_after_recorded(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        record: &mut [f32],
    ) -> State {
        match (&self.fast, record.get_mut(..RECORD)) {
            (Some(f), Some(record)) => {
                let record = record.try_into().expect("RECORD floats");
                let c = f.forward(&mlp_input(s[3], a, past), record);
                self.model.apply(s, a, &c)
            }
            _ => self.step_after(s, a, past),
        }
    }

    fn step_vjp(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        record: &[f32],
        lam: &State,
        dpast: &mut [Action],
    ) -> (State, Action) {
        match (&self.fast, record.get(..RECORD)) {
            (Some(f), Some(record)) => {
                let record = record.try_into().expect("RECORD floats");
                self.model
                    .step_vjp_fast(f, (s, a, past.len()), record, lam, dpast)
            }
            _ => crate::ego::vjp_from_jacobians(self, s, a, past, lam, dpast),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A residual model whose output layer is random (the initialisation's is zero).
    fn random_model(seed: u64) -> ResidualBicycle {
        let mut w = MlpWeights::init(seed);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 1);
        w.w3 = (0..HIDDEN * 4)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        w.b3 = vec![0.3, -0.2, 0.1, -0.4];
        ResidualBicycle {
            bicycle: KinematicBicycle::default(),
            residual: w,
        }
    }

    /// Moves one input of a step (state, action or an earlier action) by the given amount.
    type Nudge<'a> = &'a dyn Fn(&mut State, &mut Action, &mut Vec<Action>, f64);

    /// A random state (speed in `speeds`), action and full memory of earlier actions.
    fn random_input(
        rng: &mut rand_chacha::ChaCha8Rng,
        speeds: std::ops::Range<f64>,
    ) -> (State, Action, Vec<Action>) {
        let s: State = [
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(speeds),
        ];
        let mut action = || [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let a = action();
        let past = (0..PAST_ACTIONS).map(|_| action()).collect();
        (s, a, past)
    }

    /// Every Jacobian of a step (state, action, each earlier action) against central finite
    /// differences.
    #[test]
    fn step_jacobians_match_finite_differences() {
        let m = random_model(3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let h = 1e-6;
        for _ in 0..20 {
            let (s, a, past) = random_input(&mut rng, 0.5..12.0);
            let mut dpast = [[[0.0; 2]; 4]; PAST_ACTIONS];
            let (n, j) = m.step_with_jacobians(&s, &a, &past, &mut dpast);
            assert_eq!(n, m.step_newest_first(&s, &a, &past));
            let close = |an: f64, fd: f64, what: &str| {
                assert!(
                    (an - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "{what}: {an} vs {fd}"
                );
            };
            // The central difference of the step when `nudge` moves one input by ±h.
            let central = |nudge: Nudge<'_>| {
                let step = |d: f64| {
                    let (mut s, mut a, mut past) = (s, a, past.clone());
                    nudge(&mut s, &mut a, &mut past, d);
                    m.step_newest_first(&s, &a, &past)
                };
                let (p, q) = (step(h), step(-h));
                std::array::from_fn::<f64, 4, _>(|r| (p[r] - q[r]) / (2.0 * h))
            };
            for c in 0..4 {
                let fd = central(&|s, _, _, d| s[c] += d);
                (0..4).for_each(|r| close(j.ds[r][c], fd[r], "ds"));
            }
            for c in 0..2 {
                let fd = central(&|_, a, _, d| a[c] += d);
                (0..4).for_each(|r| close(j.da[r][c], fd[r], "da"));
                for k in 0..PAST_ACTIONS {
                    let fd = central(&|_, _, past, d| past[k][c] += d);
                    (0..4).for_each(|r| close(dpast[k][r][c], fd[r], "dpast"));
                }
            }
        }
    }

    /// The fast (`f32`) model agrees with the exact one, in every kernel this CPU runs: states to
    /// a few micrometres, vector–Jacobian products (state, action, each earlier action) with
    /// random adjoints to 1e-4 of their largest entry.
    #[test]
    fn the_fast_model_agrees_with_the_exact_one() {
        let m = random_model(5);
        let exact = ResidualEgo::new(m.clone()).expect("valid");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for kernel in crate::Kernel::supported() {
            let mut fast = ResidualEgo::new(m.clone()).expect("valid");
            fast.fast = Some(Box::new(FastMlp::new(&m.residual, kernel)));
            assert_eq!(fast.record_len(), RECORD);
            for _ in 0..50 {
                let (s, a, past) = random_input(&mut rng, 0.0..12.0);
                let lam: State = std::array::from_fn(|_| rng.random_range(-50.0..50.0));
                let mut record = [0.0; RECORD];
                let nf = fast.step_after_recorded(&s, &a, &past, &mut record);
                let ne = exact.step_after(&s, &a, &past);
                assert_eq!(nf, fast.step_after(&s, &a, &past));
                for (x, y) in ne.iter().zip(&nf) {
                    assert!((x - y).abs() < 5e-6, "{kernel:?}: {ne:?} vs {nf:?}");
                }
                let (mut dp_e, mut dp_f) = ([[0.0; 2]; PAST_ACTIONS], [[0.0; 2]; PAST_ACTIONS]);
                let (ds_e, da_e) =
                    crate::ego::vjp_from_jacobians(&exact, &s, &a, &past, &lam, &mut dp_e);
                let (ds_f, da_f) = fast.step_vjp(&s, &a, &past, &record, &lam, &mut dp_f);
                let flat = |ds: &State, da: &Action, dp: &[Action]| -> Vec<f64> {
                    let mut v: Vec<f64> = ds.iter().chain(da).copied().collect();
                    v.extend(dp.iter().flatten());
                    v
                };
                let (fe, ff) = (flat(&ds_e, &da_e, &dp_e), flat(&ds_f, &da_f, &dp_f));
                let scale = fe.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                for (x, y) in fe.iter().zip(&ff) {
                    assert!((x - y).abs() <= 1e-4 * scale, "{kernel:?}: {x} vs {y}");
                }
            }
        }
    }

    /// With the initial (zero) output layer the model is the bicycle, step for step.
    #[test]
    fn a_fresh_residual_is_the_bicycle() {
        let m = ResidualBicycle {
            bicycle: KinematicBicycle::default(),
            residual: MlpWeights::init(1),
        };
        let s = [1.0, 2.0, 0.3, 5.0];
        let a = [0.4, -0.2];
        assert_eq!(m.step(&s, &a, &[[0.1, 0.2]; 3]), m.bicycle.step(&s, &a));
    }

    /// The oldest-first and newest-first forms read the same actions, and the planner's model
    /// starts a plan after its executed actions.
    #[test]
    fn the_executed_actions_are_the_first_step_memory() {
        let m = random_model(8);
        let past: Vec<Action> = (0..PAST_ACTIONS)
            .map(|k| [0.1 * k as f64 - 0.4, 0.05 * k as f64])
            .collect();
        let newest_first: Vec<Action> = past.iter().rev().copied().collect();
        let s = [0.0, 0.0, 0.0, 4.0];
        let a = [0.2, 0.3];
        let mut ego = ResidualEgo::new(m.clone()).expect("valid");
        ego.set_executed(&newest_first);
        assert_eq!(ego.step(&s, &a), m.step(&s, &a, &past));
        assert_eq!(ego.executed(), &newest_first[..]);
        assert_ne!(m.step(&s, &a, &past), m.step(&s, &a, &[]));
        let mut bad = m;
        bad.residual.w2.pop();
        assert!(ResidualEgo::new(bad).is_err());
    }
}
