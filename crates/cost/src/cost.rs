//! The total cost `C` of SPEC §4 (thesis eq. 5.9–5.10) over a horizon, its analytic gradient w.r.t.
//! the whole action sequence (per-step pose gradients from the fused heatmap kernel, then the adjoint
//! pass through the ego model's unroll), and the per-class / per-step breakdown.
//!
//! `C = Σ_t γ^(t−1) [ Σ_k W_k Σ_px H_t·M_k + w_loc·(|x_t − x*| + |y_t − y*|) + w_yaw·|wrap(yaw_t − yaw*)| ]
//!    + Σ_{t=2..T} [ w_acc_jerk·(acc_t − acc_{t−1})² + w_steer_jerk·(steer_t − steer_{t−1})² ]`
//!
//! The frame is pre-combined once per control step into one weighted map `M_w = Σ_k W_k M_k` (in the
//! engine's precision) so the kernel touches one value per pixel; the per-class split is computed only
//! by [`CostEngine::breakdown`]. `|·|` uses `sign(0) = 0`.

use crate::bev::{BevError, BevView};
use crate::ego::{Action, EgoModel, State, StepJacobian, jacobian_products};
use crate::heatmap::{HeatmapError, HeatmapParams, MapGeom, PoseSetup, Real, RowSpan, SupportRows};
use crate::kernel::{Kernel, KernelError};
use crate::weights::CostWeights;
use serde::{Deserialize, Serialize};

/// The planning target in the BEV's ego frame: a location and, optionally, a heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Forward (m).
    pub x: f64,
    /// Left (m).
    pub y: f64,
    /// Heading (rad); `None` disables the yaw term.
    pub yaw: Option<f64>,
}

/// Non-weight parameters of the cost: the heatmap and the per-step discount γ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CostParams {
    /// Heatmap shape.
    #[serde(flatten)]
    pub heatmap: HeatmapParams,
    /// Per-step discount γ (SPEC default 0.97).
    pub discount: f64,
}

impl Default for CostParams {
    fn default() -> Self {
        Self {
            heatmap: HeatmapParams::default(),
            discount: 0.97,
        }
    }
}

/// The world the cost is evaluated against over the horizon.
#[derive(Debug, Clone, Copy)]
pub enum World<'a> {
    /// The last observed frame, used for every step (thesis "last BEV repeated T times").
    Repeated(BevView<'a>),
    /// One predicted frame per step: frame `t−1` for step `t`; needs at least T frames.
    Predicted(&'a [BevView<'a>]),
}

impl<'a> World<'a> {
    /// Number of distinct frames.
    pub fn len(&self) -> usize {
        match self {
            World::Repeated(_) => 1,
            World::Predicted(f) => f.len(),
        }
    }

    /// Whether there is no frame at all (an empty prediction).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The frame of step `t ≥ 1`, if any.
    pub fn frame(&self, t: usize) -> Option<&BevView<'a>> {
        match self {
            World::Repeated(f) => Some(f),
            World::Predicted(f) => f.get(t.checked_sub(1)?),
        }
    }

    /// The frame that stands for "now" (for weight rules): the repeated frame, or the first predicted.
    pub fn current(&self) -> Option<&BevView<'a>> {
        self.frame(1)
    }
}

/// Errors of cost evaluation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CostError {
    /// The number of class weights differs from the number of channels.
    #[error("cost weights: {got} class weights for a {expected}-channel BEV")]
    WeightCount {
        /// Channels of the BEV.
        expected: usize,
        /// Weights given.
        got: usize,
    },
    /// The world has no frames.
    #[error("cost world has no frames")]
    NoFrames,
    /// A predicted frame's shape differs from the first frame's.
    #[error("predicted frame {index} is {got:?} (C, H, W, m/px), frame 0 is {expected:?}")]
    FrameShape {
        /// Index of the offending frame.
        index: usize,
        /// Shape of frame 0.
        expected: (usize, usize, usize, f64),
        /// Shape of this frame.
        got: (usize, usize, usize, f64),
    },
    /// The horizon is longer than the predicted frames.
    #[error("horizon of {steps} steps but only {frames} predicted frames")]
    Horizon {
        /// Actions given.
        steps: usize,
        /// Frames available.
        frames: usize,
    },
    /// The gradient buffer has the wrong length.
    #[error("gradient buffer holds {got} actions, the sequence has {expected}")]
    GradLength {
        /// Actions in the sequence.
        expected: usize,
        /// Buffer length.
        got: usize,
    },
    /// `evaluate` before `prepare`.
    #[error("cost engine used before prepare()")]
    NotPrepared,
    /// A non-finite number where one is required.
    #[error("cost input `{0}` is not finite")]
    NotFinite(&'static str),
    /// The discount is outside (0, 1].
    #[error("cost discount must be in (0, 1], got {0}")]
    Discount(f64),
    /// Bad heatmap parameters.
    #[error(transparent)]
    Heatmap(#[from] HeatmapError),
    /// Bad BEV frame.
    #[error(transparent)]
    Bev(#[from] BevError),
    /// The kernel asked for (`TARMAC_SIMD`) is unknown or not supported by this CPU.
    #[error(transparent)]
    Kernel(#[from] KernelError),
}

pub use tarmac_geom::wrap_angle;

fn sign(a: f64) -> f64 {
    if a > 0.0 {
        1.0
    } else if a < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The cost split by class, step and term, for reporting and interpretation (thesis: "interpretable
/// for detecting failure modes"). Buffers are reused across calls.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CostBreakdown {
    /// Horizon T.
    pub steps: usize,
    /// Channels C.
    pub channels: usize,
    /// Raw overlaps `C_{k,t} = Σ_px H_t·M_k`, index `(t−1)·C + k` (unweighted, undiscounted).
    pub overlap: Vec<f64>,
    /// `Σ_t γ^(t−1) W_k C_{k,t}` per class: the classes' shares of the total.
    pub per_class: Vec<f64>,
    /// `Σ_k W_k C_{k,t}` per step (undiscounted).
    pub map_per_step: Vec<f64>,
    /// Target L1 term per step (weighted, undiscounted).
    pub target_per_step: Vec<f64>,
    /// `|x − x_tgt| + |y − y_tgt|` per step (unweighted, undiscounted).
    pub location_per_step: Vec<f64>,
    /// `|wrap(yaw − yaw_tgt)|` per step (unweighted, undiscounted; 0 without a target yaw).
    pub yaw_per_step: Vec<f64>,
    /// `Σ_t (Δacc)²` and `Σ_t (Δsteer)²` (unweighted): the jerk part is their weighted sum.
    pub jerk_sums: [f64; 2],
    /// Discounted map part `Σ_k per_class[k]`.
    pub map: f64,
    /// Discounted target part.
    pub target: f64,
    /// Action-jerk part.
    pub jerk: f64,
    /// `map + target + jerk`.
    pub total: f64,
}

/// Evaluates C and ∇_a C for one control step's world, weights and target, in precision `R`
/// (`f32`: the fast path planners use; `f64`: the checking path). Allocates only when the frame size
/// or horizon grows; reuse one engine across control steps.
#[derive(Debug, Clone)]
pub struct CostEngine<R: Real = f32> {
    params: CostParams,
    /// The build of the hot loops this engine runs (supported by this CPU).
    kernel: Kernel,
    maps: Vec<Vec<R>>,
    /// The transposes of `maps` (see [`crate::heatmap::step_term_best`]).
    maps_t: Vec<Vec<R>>,
    /// Scratch row of heatmap values for [`CostEngine::breakdown`].
    heat: Vec<R>,
    n_maps: usize,
    repeated: bool,
    geom: Option<(usize, usize, usize, f64)>,
    weights: CostWeights,
    target: Target,
    states: Vec<State>,
    jacs: Vec<StepJacobian>,
    dstate: Vec<State>,
    /// A model with memory's earlier actions for the step being taken (newest first).
    past: Vec<Action>,
    /// `∂s_{t+1}/∂a_{t−1−k}` per step `t` and `k < memory` (empty for a Markov model).
    dpast: Vec<[[f64; 2]; 4]>,
    /// Each step's record for a model's reverse pass ([`EgoModel::record_len`] floats a step),
    /// kept instead of `jacs` and `dpast` for a model that records.
    records: Vec<f32>,
    /// One step's `λᵀ·∂s_{t+1}/∂a_{t−1−k}` for `k < memory`.
    vjp_past: Vec<Action>,
}

impl<R: Real> CostEngine<R> {
    /// A new engine running the process's kernel ([`Kernel::from_env`]); fails on invalid heatmap
    /// parameters or discount, or a `TARMAC_SIMD` this CPU cannot run.
    pub fn new(params: CostParams) -> Result<Self, CostError> {
        Self::with_kernel(params, Kernel::from_env()?)
    }

    /// A new engine running `kernel`; fails as [`CostEngine::new`] does, or when this CPU cannot
    /// run `kernel`.
    pub fn with_kernel(params: CostParams, kernel: Kernel) -> Result<Self, CostError> {
        kernel.checked()?;
        params.heatmap.validate()?;
        if !(params.discount > 0.0 && params.discount <= 1.0) {
            return Err(CostError::Discount(params.discount));
        }
        Ok(Self {
            params,
            kernel,
            maps: Vec::new(),
            maps_t: Vec::new(),
            heat: Vec::new(),
            n_maps: 0,
            repeated: true,
            geom: None,
            weights: CostWeights::thesis_mpc(),
            target: Target {
                x: 0.0,
                y: 0.0,
                yaw: None,
            },
            states: Vec::new(),
            jacs: Vec::new(),
            dstate: Vec::new(),
            past: Vec::new(),
            dpast: Vec::new(),
            records: Vec::new(),
            vjp_past: Vec::new(),
        })
    }

    /// The build of the hot loops this engine runs.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The parameters.
    pub fn params(&self) -> &CostParams {
        &self.params
    }

    /// The weights of the last [`CostEngine::prepare`].
    pub fn weights(&self) -> &CostWeights {
        &self.weights
    }

    /// Sets the world, weights and target for the following evaluations: combines every frame into
    /// its weighted map `M_w = Σ_k W_k M_k`.
    pub fn prepare(
        &mut self,
        world: &World<'_>,
        weights: &CostWeights,
        target: Target,
    ) -> Result<(), CostError> {
        let first = world.frame(1).ok_or(CostError::NoFrames)?;
        let shape = |f: &BevView<'_>| (f.channels(), f.height(), f.width(), f.meters_per_pixel());
        let expected = shape(first);
        if weights.class.len() != first.channels() {
            return Err(CostError::WeightCount {
                expected: first.channels(),
                got: weights.class.len(),
            });
        }
        let finite = weights.class.iter().all(|w| w.is_finite())
            && [
                weights.location,
                weights.yaw,
                weights.acc_jerk,
                weights.steer_jerk,
            ]
            .iter()
            .all(|w| w.is_finite());
        if !finite {
            return Err(CostError::NotFinite("weights"));
        }
        if !(target.x.is_finite() && target.y.is_finite() && target.yaw.is_none_or(f64::is_finite))
        {
            return Err(CostError::NotFinite("target"));
        }
        let n = world.len();
        for t in 1..=n {
            let f = world.frame(t).ok_or(CostError::NoFrames)?;
            if shape(f) != expected {
                return Err(CostError::FrameShape {
                    index: t - 1,
                    expected,
                    got: shape(f),
                });
            }
        }
        let px = first.height() * first.width();
        if self.maps.len() < n {
            self.maps.resize_with(n, Vec::new);
            self.maps_t.resize_with(n, Vec::new);
        }
        for t in 1..=n {
            let f = world.frame(t).ok_or(CostError::NoFrames)?;
            let map = &mut self.maps[t - 1];
            // `combine` writes every element.
            map.resize(px, R::ZERO);
            combine(f, &weights.class, map, self.kernel);
            let map_t = &mut self.maps_t[t - 1];
            crate::heatmap::transpose_into(map, f.height(), f.width(), map_t, self.kernel);
        }
        self.n_maps = n;
        self.repeated = matches!(world, World::Repeated(_));
        self.geom = Some(expected);
        self.weights.clone_from(weights);
        self.target = target;
        Ok(())
    }

    /// The predicted states `s_1 … s_T` of the last evaluation.
    pub fn trajectory(&self) -> &[State] {
        &self.states
    }

    /// C for an action sequence from state `s0`.
    pub fn cost<M: EgoModel>(
        &mut self,
        model: &M,
        s0: &State,
        actions: &[Action],
    ) -> Result<f64, CostError> {
        self.run::<M, false>(model, s0, actions, &mut [])
    }

    /// C and `grad[t] = ∂C/∂a_t` for an action sequence from state `s0`.
    pub fn cost_and_grad<M: EgoModel>(
        &mut self,
        model: &M,
        s0: &State,
        actions: &[Action],
        grad: &mut [Action],
    ) -> Result<f64, CostError> {
        if grad.len() != actions.len() {
            return Err(CostError::GradLength {
                expected: actions.len(),
                got: grad.len(),
            });
        }
        self.run::<M, true>(model, s0, actions, grad)
    }

    fn run<M: EgoModel, const GRAD: bool>(
        &mut self,
        model: &M,
        s0: &State,
        actions: &[Action],
        grad: &mut [Action],
    ) -> Result<f64, CostError> {
        let (_, h, w, res) = self.geom.ok_or(CostError::NotPrepared)?;
        let t_max = actions.len();
        if !self.repeated && t_max > self.n_maps {
            return Err(CostError::Horizon {
                steps: t_max,
                frames: self.n_maps,
            });
        }
        if !s0.iter().all(|v| v.is_finite()) {
            return Err(CostError::NotFinite("state"));
        }
        if !actions.iter().flatten().all(|v| v.is_finite()) {
            return Err(CostError::NotFinite("actions"));
        }
        let geom = MapGeom {
            height: h,
            width: w,
            res,
        };
        let hp = self.params.heatmap;
        let gamma = self.params.discount;
        let wt = &self.weights;
        let target = self.target;
        self.states.clear();
        self.jacs.clear();
        self.dstate.clear();
        let mut s = *s0;
        let mut disc = 1.0;
        let mut total = 0.0;
        let memory = model.memory();
        self.dpast.clear();
        self.records.clear();
        // A model that records its steps takes one vector–Jacobian product per step in the
        // adjoint pass instead of its full Jacobians.
        let record_len = if GRAD { model.record_len() } else { 0 };
        for (t, a) in actions.iter().enumerate() {
            // A Markov model reads no earlier actions (`memory` 0): `past` stays empty and its
            // `step_after*` are its `step*`.
            earlier_actions(model, actions, t, &mut self.past);
            if record_len > 0 {
                let first = self.records.len();
                self.records.resize(first + record_len, 0.0);
                s = model.step_after_recorded(&s, a, &self.past, &mut self.records[first..]);
            } else if GRAD {
                let first = self.dpast.len();
                self.dpast.resize(first + memory, [[0.0; 2]; 4]);
                let (n, j) =
                    model.step_after_with_jacobian(&s, a, &self.past, &mut self.dpast[first..]);
                s = n;
                self.jacs.push(j);
            } else {
                s = model.step_after(&s, a, &self.past);
            }
            self.states.push(s);
            let k = if self.repeated { 0 } else { t };
            let term = crate::heatmap::step_term_best::<R, GRAD>(
                &self.maps[k],
                &self.maps_t[k],
                geom,
                &hp,
                &s,
                self.kernel,
            );
            let (ex, ey) = (s[0] - target.x, s[1] - target.y);
            let mut step_cost = term.value + wt.location * (ex.abs() + ey.abs());
            let mut g = term.grad;
            if GRAD {
                g[0] += wt.location * sign(ex);
                g[1] += wt.location * sign(ey);
            }
            if let Some(yaw) = target.yaw {
                let e = wrap_angle(s[2] - yaw);
                step_cost += wt.yaw * e.abs();
                if GRAD {
                    g[2] += wt.yaw * sign(e);
                }
            }
            total += disc * step_cost;
            if GRAD {
                self.dstate.push(g.map(|x| x * disc));
            }
            disc *= gamma;
        }
        total += jerk(actions, wt, GRAD.then_some(&mut *grad));
        if GRAD {
            // Adjoint pass: λ_t = ∂C/∂s_t; ∂C/∂a_t = λ_tᵀ·∂s_t/∂a_t (and the earlier actions'
            // shares); λ_{t−1} += λ_tᵀ·∂s_t/∂s_{t−1}: from each step's Jacobians, or from the
            // model's vector–Jacobian product of its record.
            self.vjp_past.clear();
            self.vjp_past.resize(memory, [0.0; 2]);
            let mut lam = [0.0; 4];
            for t in (0..t_max).rev() {
                for (l, d) in lam.iter_mut().zip(self.dstate[t]) {
                    *l += d;
                }
                let (ds, da) = if record_len > 0 {
                    earlier_actions(model, actions, t, &mut self.past);
                    let before = if t == 0 { *s0 } else { self.states[t - 1] };
                    let record = &self.records[t * record_len..(t + 1) * record_len];
                    model.step_vjp(
                        &before,
                        &actions[t],
                        &self.past,
                        record,
                        &lam,
                        &mut self.vjp_past,
                    )
                } else {
                    let dpast = &self.dpast[t * memory..(t + 1) * memory];
                    jacobian_products(&self.jacs[t], dpast, &lam, &mut self.vjp_past)
                };
                for (g, d) in grad[t].iter_mut().zip(da) {
                    *g += d;
                }
                // A model with memory: s_{t+1} also reads the plan's earlier actions.
                for k in 0..memory.min(t) {
                    for (g, d) in grad[t - 1 - k].iter_mut().zip(self.vjp_past[k]) {
                        *g += d;
                    }
                }
                lam = ds;
            }
        }
        Ok(total)
    }

    /// Splits the cost of an action sequence by class and step, computing the per-class overlaps
    /// from the raw channels of `world` (which must be the world of the last
    /// [`CostEngine::prepare`]) in the engine's precision (row sums in `f64`). The map parts here
    /// sum to the map part of [`CostEngine::cost`] up to that precision.
    pub fn breakdown<M: EgoModel>(
        &mut self,
        model: &M,
        s0: &State,
        actions: &[Action],
        world: &World<'_>,
        out: &mut CostBreakdown,
    ) -> Result<(), CostError> {
        let first = world.frame(1).ok_or(CostError::NoFrames)?;
        let c = first.channels();
        if c != self.weights.class.len() {
            return Err(CostError::WeightCount {
                expected: c,
                got: self.weights.class.len(),
            });
        }
        let t_max = actions.len();
        if matches!(world, World::Predicted(_)) && t_max > world.len() {
            return Err(CostError::Horizon {
                steps: t_max,
                frames: world.len(),
            });
        }
        let hp = self.params.heatmap;
        let gamma = self.params.discount;
        out.steps = t_max;
        out.channels = c;
        out.overlap.clear();
        out.overlap.resize(t_max * c, 0.0);
        out.per_class.clear();
        out.per_class.resize(c, 0.0);
        out.map_per_step.clear();
        out.target_per_step.clear();
        out.location_per_step.clear();
        out.yaw_per_step.clear();
        let mut s = *s0;
        let (mut map, mut tgt, mut disc) = (0.0, 0.0, 1.0);
        for (t, a) in actions.iter().enumerate() {
            earlier_actions(model, actions, t, &mut self.past);
            s = model.step_after(&s, a, &self.past);
            let f = world.frame(t + 1).ok_or(CostError::NoFrames)?;
            let row_overlap = &mut out.overlap[t * c..(t + 1) * c];
            class_overlaps(f, &hp, &s, row_overlap, &mut self.heat, self.kernel);
            let step_map: f64 = row_overlap
                .iter()
                .zip(&self.weights.class)
                .map(|(o, w)| o * w)
                .sum();
            for (k, o) in row_overlap.iter().enumerate() {
                out.per_class[k] += disc * self.weights.class[k] * o;
            }
            let location = (s[0] - self.target.x).abs() + (s[1] - self.target.y).abs();
            let yaw = self
                .target
                .yaw
                .map_or(0.0, |yaw| wrap_angle(s[2] - yaw).abs());
            let step_t = self.weights.location * location + self.weights.yaw * yaw;
            out.location_per_step.push(location);
            out.yaw_per_step.push(yaw);
            out.map_per_step.push(step_map);
            out.target_per_step.push(step_t);
            map += disc * step_map;
            tgt += disc * step_t;
            disc *= gamma;
        }
        out.map = out.per_class.iter().sum();
        debug_assert!((out.map - map).abs() <= 1e-9 * (1.0 + map.abs()));
        out.target = tgt;
        out.jerk_sums = [0, 1].map(|c| {
            actions
                .windows(2)
                .map(|a| (a[1][c] - a[0][c]).powi(2))
                .sum()
        });
        out.jerk = jerk(actions, &self.weights, None);
        out.total = out.map + out.target + out.jerk;
        Ok(())
    }
}

/// The earlier actions step `t` of `actions` reads under a model with memory, newest first: the
/// plan's own `a_{t−1}, …, a_0`, then the executed ones, then `(0, 0)`.
fn earlier_actions<M: EgoModel>(model: &M, actions: &[Action], t: usize, out: &mut Vec<Action>) {
    let executed = model.executed();
    out.clear();
    out.extend((0..model.memory()).map(|k| {
        if k < t {
            actions[t - 1 - k]
        } else {
            executed.get(k - t).copied().unwrap_or([0.0; 2])
        }
    }));
}

/// The jerk part, adding its gradient into `grad` (which it initialises) when given.
fn jerk(actions: &[Action], w: &CostWeights, grad: Option<&mut [Action]>) -> f64 {
    let mut total = 0.0;
    let wj = [w.acc_jerk, w.steer_jerk];
    if let Some(g) = grad {
        g.iter_mut().for_each(|x| *x = [0.0; 2]);
        for t in 1..actions.len() {
            for c in 0..2 {
                let d = actions[t][c] - actions[t - 1][c];
                total += wj[c] * d * d;
                g[t][c] += 2.0 * wj[c] * d;
                g[t - 1][c] -= 2.0 * wj[c] * d;
            }
        }
    } else {
        for t in 1..actions.len() {
            for c in 0..2 {
                let d = actions[t][c] - actions[t - 1][c];
                total += wj[c] * d * d;
            }
        }
    }
    total
}

/// `map[px] = Σ_k W_k·[M_k(px) ≠ 0]`, overwriting `map`, by the build `kernel` names: AVX-512 adds
/// every channel into a vector of pixels before storing it (`f32` maps), as the portable build
/// does four lanes at a time; `f64` maps (and AVX2) run the generic code, compiled for AVX2 where
/// that is chosen.
fn combine<R: Real>(frame: &BevView<'_>, class_w: &[f64], map: &mut [R], kernel: Kernel) {
    #[cfg(target_arch = "x86_64")]
    let f32_map = R::as_f32_slice(map).is_some();
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 if class_w.len() <= COMBINE_MAX_CHANNELS && f32_map => {
            let map = R::as_f32_mut(map).expect("an f32 map");
            // SAFETY: the kernel was checked to be supported by this CPU.
            unsafe { combine_avx512(frame, class_w, map) }
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 and FMA are implied by both kernels, checked to be supported by this CPU.
        Kernel::Avx2 | Kernel::Avx512 => unsafe { combine_avx2(frame, class_w, map) },
        _ => match R::as_f32_mut(map) {
            Some(map) if class_w.len() <= COMBINE_MAX_CHANNELS => {
                let (planes, weights, used) = weighted_planes(frame, class_w);
                crate::heatmap::combine_portable(&planes[..used], &weights[..used], map);
            }
            _ => combine_body(frame, class_w, map),
        },
    }
}

/// [`combine_body`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn combine_avx2<R: Real>(frame: &BevView<'_>, class_w: &[f64], map: &mut [R]) {
    combine_body(frame, class_w, map);
}

/// Pixels of the map [`combine_body`] adds every channel into before it moves on: a block
/// small enough to stay in the first-level cache across the channels' passes (the whole map,
/// written once per channel, did not).
const COMBINE_BLOCK: usize = 2048;

/// The generic [`combine`] (written to vectorise: branch-free over each channel), block by
/// block of the map.
#[inline(always)]
fn combine_body<R: Real>(frame: &BevView<'_>, class_w: &[f64], map: &mut [R]) {
    map.fill(R::ZERO);
    for (start, block) in (0..map.len())
        .step_by(COMBINE_BLOCK)
        .zip(map.chunks_mut(COMBINE_BLOCK))
    {
        for (k, &wk) in class_w.iter().enumerate() {
            if wk == 0.0 {
                continue;
            }
            let wr = R::from_f64(wk);
            let bytes = &frame.channel(k)[start..start + block.len()];
            for (m, &b) in block.iter_mut().zip(bytes) {
                let on = if b != 0 { wr } else { R::ZERO };
                *m += on;
            }
        }
    }
}

/// Channels [`combine_avx512`] and the portable `f32` combine take (more go the generic way).
const COMBINE_MAX_CHANNELS: usize = 32;

/// The channels of `frame` with a non-zero weight (at most [`COMBINE_MAX_CHANNELS`] of
/// `class_w`), their weights in `f32` and their count: on the stack, so that a control step
/// allocates nothing.
fn weighted_planes<'a>(
    frame: &'a BevView<'_>,
    class_w: &[f64],
) -> (
    [&'a [u8]; COMBINE_MAX_CHANNELS],
    [f32; COMBINE_MAX_CHANNELS],
    usize,
) {
    let mut planes: [&[u8]; COMBINE_MAX_CHANNELS] = [&[]; COMBINE_MAX_CHANNELS];
    let mut weights = [0f32; COMBINE_MAX_CHANNELS];
    let mut used = 0;
    for (k, &wk) in class_w.iter().enumerate().take(COMBINE_MAX_CHANNELS) {
        if wk != 0.0 {
            planes[used] = frame.channel(k);
            weights[used] = wk as f32;
            used += 1;
        }
    }
    (planes, weights, used)
}

/// [`combine`] for `f32` maps, 16 pixels at a time: each channel's bytes become a lane mask
/// (`vptestmb`) under which its weight is added, in the channels' order (so the sums round as the
/// generic code's do).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
fn combine_avx512(frame: &BevView<'_>, class_w: &[f64], map: &mut [f32]) {
    use std::arch::x86_64::*;
    let n = map.len();
    let (planes, weights, used) = weighted_planes(frame, class_w);
    for start in (0..n).step_by(16) {
        let count = (n - start).min(16);
        let lanes = ((1u32 << count) - 1) as __mmask16;
        let mut acc = _mm512_setzero_ps();
        for (plane, &wk) in planes[..used].iter().zip(&weights) {
            let bytes = &plane[start..start + count];
            // SAFETY: only the first `count` lanes are enabled and `bytes` holds `count` bytes;
            // masked-off lanes are neither read nor able to fault.
            let b = unsafe { _mm_maskz_loadu_epi8(lanes, bytes.as_ptr().cast()) };
            acc = _mm512_mask_add_ps(acc, _mm_test_epi8_mask(b, b), acc, _mm512_set1_ps(wk));
        }
        let out = &mut map[start..start + count];
        // SAFETY: as above, with `out` holding `count` f32s.
        unsafe { _mm512_mask_storeu_ps(out.as_mut_ptr(), lanes, acc) };
    }
}

/// Raw overlaps `Σ_px H·M_k` of one pose with every channel of a frame, in precision `R` per row
/// (summed in `f64`), by the build `kernel` names: for `f32`, the AVX-512, AVX2 or portable pass;
/// for `f64`, the generic code, compiled for AVX2 where that is chosen.
fn class_overlaps<R: Real>(
    f: &BevView<'_>,
    hp: &HeatmapParams,
    pose: &State,
    out: &mut [f64],
    heat: &mut Vec<R>,
    kernel: Kernel,
) {
    #[cfg(target_arch = "x86_64")]
    {
        let setup = PoseSetup::new(hp, pose[2], pose[3]);
        let geom = MapGeom {
            height: f.height(),
            width: f.width(),
            res: f.meters_per_pixel(),
        };
        let (data, f32_path) = (f.data(), R::as_f32_slice(heat).is_some());
        match kernel {
            Kernel::Avx512 if f32_path => {
                // SAFETY: the kernel was checked to be supported by this CPU.
                return unsafe {
                    crate::heatmap::simd::avx512::overlaps(data, geom, hp, pose, &setup, out)
                };
            }
            Kernel::Avx2 if f32_path => {
                // SAFETY: the kernel was checked to be supported by this CPU.
                return unsafe {
                    crate::heatmap::simd::avx2::overlaps(data, geom, hp, pose, &setup, out)
                };
            }
            Kernel::Avx2 | Kernel::Avx512 => {
                // SAFETY: AVX2 and FMA are implied by both kernels, checked to be supported.
                return unsafe { class_overlaps_avx2(f, hp, pose, out, heat) };
            }
            Kernel::Generic => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = kernel;
    if let Some(heat) = R::as_f32_vec(heat) {
        let setup = PoseSetup::new(hp, pose[2], pose[3]);
        let geom = MapGeom {
            height: f.height(),
            width: f.width(),
            res: f.meters_per_pixel(),
        };
        return crate::heatmap::overlaps_portable(f.data(), geom, hp, pose, &setup, out, heat);
    }
    class_overlaps_body(f, hp, pose, out, heat);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn class_overlaps_avx2<R: Real>(
    f: &BevView<'_>,
    hp: &HeatmapParams,
    pose: &State,
    out: &mut [f64],
    heat: &mut Vec<R>,
) {
    class_overlaps_body(f, hp, pose, out, heat);
}

/// The body of [`class_overlaps`]: per row span, the heatmap values into `heat` (the formulas of
/// [`HeatmapParams::value`] with the pose's margins and reciprocals hoisted, branch-free so the
/// loop vectorises), then one masked sum per channel.
#[inline(always)]
fn class_overlaps_body<R: Real>(
    f: &BevView<'_>,
    hp: &HeatmapParams,
    pose: &State,
    out: &mut [f64],
    heat: &mut Vec<R>,
) {
    let setup = PoseSetup::new(hp, pose[2], pose[3]);
    let (h, w, res) = (f.height(), f.width(), f.meters_per_pixel());
    let (sn, cs) = (R::from_f64(setup.sin * res), R::from_f64(setup.cos * res));
    let (d_lat, d_long) = (R::from_f64(setup.d_lat), R::from_f64(setup.d_long));
    let (inv_lat, inv_long) = (R::from_f64(setup.inv_lat), R::from_f64(setup.inv_long));
    let alpha = R::from_f64(hp.alpha);
    let (data, n) = (f.data(), h * w);
    for RowSpan {
        i,
        j0,
        j1,
        a_long,
        a_lat,
    } in SupportRows::new(h, w, res, pose, &setup)
    {
        // Offsets relative to the span's first pixel, so that `R = f32` keeps precision.
        let al0 = R::from_f64(a_long);
        let at0 = R::from_f64(a_lat);
        heat.clear();
        heat.extend((0..j1 - j0).map(|d| {
            let df = R::from_f64(d as f64);
            let (a_long, a_lat) = (al0 - df * sn, at0 - df * cs);
            let l = (d_lat - a_lat.abs()) * inv_lat;
            let l = if l > R::ZERO { l } else { R::ZERO };
            let g = (d_long - a_long.abs()) * inv_long;
            let g = if g > R::ZERO { g } else { R::ZERO };
            let g = if g < R::ONE { g } else { R::ONE };
            let p = l * g;
            let valid = p > R::TINY;
            let hv = (if valid { p } else { R::ONE }).pow_pos(alpha);
            if valid { hv } else { R::ZERO }
        }));
        let base = i * w + j0;
        for (k, o) in out.iter_mut().enumerate() {
            let mask = &data[k * n + base..k * n + base + heat.len()];
            let mut acc = R::ZERO;
            for (&hv, &b) in heat.iter().zip(mask) {
                acc += if b != 0 { hv } else { R::ZERO };
            }
            *o += acc.to_f64();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bev::Bev;

    /// A `c`-channel frame of seeded random bits (about a third set) on a 37 × 53 raster at
    /// 0.25 m/px, whose pixel count is not a multiple of any vector width.
    fn random_frame(c: usize, seed: u64) -> Bev {
        let mut bev = Bev::zeros(c, 37, 53, 0.25).expect("frame");
        let mut x = seed;
        for b in bev.data_mut() {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            *b = u8::from((x >> 33).is_multiple_of(3)) * ((x >> 40) as u8 | 1);
        }
        bev
    }

    /// Every build's weighted map and per-class overlaps (each kernel this CPU runs) agree with
    /// the generic code: the map exactly, the overlaps to `f32` precision against `f64`,
    /// for channel counts that take one, several and partial passes.
    #[test]
    fn fast_combine_and_overlaps_match_the_generic_code() {
        let hp = HeatmapParams::default();
        for (c, seed) in [(12, 1), (7, 2), (3, 3), (17, 4)] {
            let bev = random_frame(c, seed);
            let f = bev.view();
            let w: Vec<f64> = (0..c)
                .map(|k| if k == 1 { 0.0 } else { 0.3 * k as f64 - 1.0 })
                .collect();
            let mut expected = vec![0f32; 37 * 53];
            for (k, &wk) in w.iter().enumerate().filter(|&(_, &wk)| wk != 0.0) {
                for (m, &b) in expected.iter_mut().zip(f.channel(k)) {
                    *m += if b != 0 { wk as f32 } else { 0.0 };
                }
            }
            for kernel in Kernel::supported() {
                // Stale contents are overwritten.
                let mut fast = vec![7.0f32; 37 * 53];
                combine(&f, &w, &mut fast, kernel);
                assert_eq!(fast, expected, "{kernel}, {c} channels");
            }
            for pose in [
                [4.0, 0.5, 0.3, 2.0],
                [2.5, -1.0, 1.4, 0.0],
                [6.0, 2.0, -2.5, 5.0],
            ] {
                let mut o64 = vec![0.0; c];
                class_overlaps_body::<f64>(&f, &hp, &pose, &mut o64, &mut Vec::new());
                assert!(
                    o64.iter().any(|&o| o > 1.0),
                    "pose {pose:?} misses the frame"
                );
                for kernel in Kernel::supported() {
                    let mut o32 = vec![0.0; c];
                    class_overlaps::<f32>(&f, &hp, &pose, &mut o32, &mut Vec::new(), kernel);
                    for (a, b) in o32.iter().zip(&o64) {
                        assert!(
                            (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                            "{kernel}, {c} channels: {a} vs {b}"
                        );
                    }
                    let mut o = vec![0.0; c];
                    class_overlaps::<f64>(&f, &hp, &pose, &mut o, &mut Vec::new(), kernel);
                    for (a, b) in o.iter().zip(&o64) {
                        assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{kernel} f64");
                    }
                }
            }
        }
    }

    #[test]
    fn wrap_angle_range() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn jerk_by_hand() {
        let w = CostWeights {
            acc_jerk: 100.0,
            steer_jerk: 10.0,
            ..CostWeights::thesis_mpc()
        };
        let a = [[0.0, 0.0], [0.5, -0.2], [0.5, 0.3]];
        // acc: 0.25·100 + 0; steer: 0.04·10 + 0.25·10
        let mut g = [[9.0; 2]; 3];
        let j = jerk(&a, &w, Some(&mut g));
        assert!((j - (25.0 + 0.4 + 2.5)).abs() < 1e-12);
        assert!((g[0][0] + 100.0).abs() < 1e-12 && (g[1][0] - 100.0).abs() < 1e-12);
        assert!((g[1][1] - (-4.0 - 10.0)).abs() < 1e-12 && (g[2][1] - 10.0).abs() < 1e-12);
    }
}
