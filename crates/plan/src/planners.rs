//! The planners: gradient MPC, GradCEM, MPPI and multi-start gradient MPC.

#![allow(
    clippy::needless_range_loop,
    reason = "index loops over (step, component) read clearer here"
)]

use crate::optim::{AdamConfig, Optimiser};
use crate::{Plan, PlanError, Planner};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tarmac_cost::{
    Action, ConstantWeights, CostEngine, CostParams, CostWeights, EgoModel, State, Target,
    WeightContext, WeightFunction, World,
};

fn config_err(field: &'static str, message: &str) -> PlanError {
    PlanError::Config {
        field,
        message: message.to_owned(),
    }
}

/// A standard normal draw (Box–Muller, one variate per call).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// What every planner shares: the ego model, the cost engine, the weight function, the output and the
/// previous solution for warm starts.
struct Core<M> {
    model: M,
    engine: CostEngine<f32>,
    weight_fn: Box<dyn WeightFunction + Send>,
    weights: CostWeights,
    plan: Plan,
    prev: Vec<Action>,
    /// The pending prior of [`Planner::set_prior`] (clamped), valid while `has_prior`.
    prior: Vec<Action>,
    has_prior: bool,
}

impl<M: EgoModel> Core<M> {
    fn new(
        model: M,
        cost: CostParams,
        weight_fn: Box<dyn WeightFunction + Send>,
    ) -> Result<Self, PlanError> {
        Ok(Self {
            model,
            engine: CostEngine::new(cost)?,
            weight_fn,
            weights: CostWeights::thesis_mpc(),
            plan: Plan::default(),
            prev: Vec::new(),
            prior: Vec::new(),
            has_prior: false,
        })
    }

    /// Stores a prior for the next plan (clamped to `[-1, 1]`; NaN stays NaN and fails there).
    fn set_prior(&mut self, prior: &[Action]) {
        self.prior.clear();
        self.prior
            .extend(prior.iter().map(|a| a.map(|x| x.clamp(-1.0, 1.0))));
        self.has_prior = true;
    }

    /// Forgets the warm start and a pending prior.
    fn reset(&mut self) {
        self.prev.clear();
        self.has_prior = false;
    }

    /// Takes the pending prior (it is forgotten now, whatever follows): `Ok(true)` when one of
    /// length `horizon` with finite components is waiting in `self.prior`.
    fn take_prior(&mut self, horizon: usize) -> Result<bool, PlanError> {
        if !std::mem::take(&mut self.has_prior) {
            return Ok(false);
        }
        if self.prior.len() != horizon {
            return Err(PlanError::PriorLength {
                expected: horizon,
                got: self.prior.len(),
            });
        }
        if let Some((index, &action)) = self
            .prior
            .iter()
            .enumerate()
            .find(|(_, a)| !a.iter().all(|x| x.is_finite()))
        {
            return Err(PlanError::PriorNotFinite { index, action });
        }
        Ok(true)
    }

    /// Picks this step's weights and prepares the engine.
    fn prepare(
        &mut self,
        state: &State,
        world: &World<'_>,
        target: &Target,
    ) -> Result<(), PlanError> {
        let frame = world.current().ok_or(tarmac_cost::CostError::NoFrames)?;
        let ctx = WeightContext {
            state,
            frame,
            target,
        };
        self.weight_fn.weights(&ctx, &mut self.weights);
        self.engine.prepare(world, &self.weights, *target)?;
        Ok(())
    }

    /// The initial sequence: the previous solution shifted by one step (its last action repeated) when
    /// `warm` and one exists for this horizon, else zeros.
    fn initial(&self, horizon: usize, warm: bool, out: &mut Vec<Action>) {
        out.clear();
        if warm && self.prev.len() == horizon {
            out.extend_from_slice(&self.prev[1..]);
            out.push(self.prev[horizon - 1]);
        } else {
            out.resize(horizon, [0.0; 2]);
        }
    }

    /// The single-start planners' initial sequence: [`Core::initial`], replaced by the prior when
    /// one is given (`use_prior`, see [`Core::take_prior`]) and its cost under the prepared engine
    /// is strictly lower.
    fn initial_or_prior(
        &mut self,
        state: &State,
        horizon: usize,
        warm: bool,
        use_prior: bool,
        out: &mut Vec<Action>,
    ) -> Result<(), PlanError> {
        self.initial(horizon, warm, out);
        if use_prior {
            let own = self.engine.cost(&self.model, state, out)?;
            let prior = self.engine.cost(&self.model, state, &self.prior)?;
            if prior < own {
                out.clone_from(&self.prior);
            }
        }
        Ok(())
    }

    /// Fills the plan for the chosen actions (trajectory, cost, breakdown) and remembers them.
    /// `evaluated` is their cost when the engine's last evaluation was of exactly these actions
    /// (its trajectory is then theirs, and is not computed again).
    fn finish(
        &mut self,
        state: &State,
        world: &World<'_>,
        actions: &[Action],
        evaluated: Option<f64>,
    ) -> Result<(), PlanError> {
        let cost = match evaluated {
            Some(cost) => cost,
            None => self.engine.cost(&self.model, state, actions)?,
        };
        let p = &mut self.plan;
        p.cost = cost;
        p.trajectory.clear();
        p.trajectory.extend_from_slice(self.engine.trajectory());
        p.actions.clear();
        p.actions.extend_from_slice(actions);
        p.first_action = actions[0];
        self.engine
            .breakdown(&self.model, state, actions, world, &mut p.breakdown)?;
        self.prev.clear();
        self.prev.extend_from_slice(actions);
        Ok(())
    }
}

fn check_common(horizon: usize, lr: f64) -> Result<(), PlanError> {
    if horizon == 0 {
        return Err(config_err("horizon", "must be at least 1"));
    }
    if !(lr.is_finite() && lr > 0.0) {
        return Err(config_err("lr", "must be positive"));
    }
    Ok(())
}

/// Settings of [`GradientMpc`] (defaults: the thesis code's).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcConfig {
    /// Horizon T (steps of 0.05 s).
    pub horizon: usize,
    /// Adam iterations n per control step.
    pub iterations: usize,
    /// Adam step size.
    pub lr: f64,
    /// Gradient-norm clip (≤ 0 disables).
    pub clip_norm: f64,
    /// Start from the previous solution shifted by one step (else zeros every step); a cheaper prior
    /// of [`Planner::set_prior`] replaces either.
    pub warm_start: bool,
    /// Adam's moments.
    pub adam: AdamConfig,
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            iterations: 40,
            lr: 0.05,
            clip_norm: 1.0,
            warm_start: true,
            adam: AdamConfig::default(),
        }
    }
}

/// Gradient-based MPC, Algorithm 1 of the thesis: n Adam steps on the whole action sequence through
/// the ego model and the cost, execute the first action, warm-start the next step.
pub struct GradientMpc<M> {
    core: Core<M>,
    cfg: MpcConfig,
    opt: Optimiser,
    actions: Vec<Action>,
}

impl<M: EgoModel> GradientMpc<M> {
    /// A planner with the given model, cost parameters, weight function and settings.
    pub fn new(
        model: M,
        cost: CostParams,
        weights: Box<dyn WeightFunction + Send>,
        cfg: MpcConfig,
    ) -> Result<Self, PlanError> {
        check_common(cfg.horizon, cfg.lr)?;
        Ok(Self {
            core: Core::new(model, cost, weights)?,
            cfg,
            opt: Optimiser::new(cfg.adam),
            actions: Vec::new(),
        })
    }

    /// The thesis setup: default cost, the thesis MPC weights (constant), default settings.
    pub fn thesis(model: M) -> Result<Self, PlanError> {
        Self::new(
            model,
            CostParams::default(),
            Box::new(ConstantWeights(CostWeights::thesis_mpc())),
            MpcConfig::default(),
        )
    }

    /// The settings.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }
}

impl<M: EgoModel> Planner for GradientMpc<M> {
    fn plan(
        &mut self,
        state: &State,
        world: &World<'_>,
        target: &Target,
    ) -> Result<&Plan, PlanError> {
        let use_prior = self.core.take_prior(self.cfg.horizon)?;
        self.core.prepare(state, world, target)?;
        self.core.initial_or_prior(
            state,
            self.cfg.horizon,
            self.cfg.warm_start,
            use_prior,
            &mut self.actions,
        )?;
        // `run` ends with an evaluation of the final actions.
        let cost = self.opt.run(
            &mut self.core.engine,
            &self.core.model,
            state,
            &mut self.actions,
            self.cfg.iterations,
            self.cfg.lr,
            self.cfg.clip_norm,
        )?;
        self.core.finish(state, world, &self.actions, Some(cost))?;
        Ok(&self.core.plan)
    }

    fn reset(&mut self) {
        self.core.reset();
    }

    fn set_prior(&mut self, prior: &[Action]) {
        self.core.set_prior(prior);
    }

    fn set_executed(&mut self, executed: &[Action]) {
        self.core.model.set_executed(executed);
    }

    fn name(&self) -> &'static str {
        "mpc"
    }
}

/// Settings of [`GradCem`] (defaults: the thesis code's GradCEM trial).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GradCemConfig {
    /// Horizon T.
    pub horizon: usize,
    /// Samples per CEM iteration.
    pub population: usize,
    /// CEM iterations.
    pub cem_iterations: usize,
    /// Adam steps on each sample per CEM iteration.
    pub grad_iterations: usize,
    /// Elites refit per iteration.
    pub elites: usize,
    /// Initial sampling standard deviation (per action component).
    pub init_std: f64,
    /// Floor on the refit standard deviation, so the search never collapses entirely.
    pub min_std: f64,
    /// Adam step size.
    pub lr: f64,
    /// Gradient-norm clip.
    pub clip_norm: f64,
    /// Centre the first distribution on the shifted previous solution (else zeros); a cheaper prior
    /// of [`Planner::set_prior`] replaces either.
    pub warm_start: bool,
    /// RNG seed (ChaCha8); the stream continues across control steps, so an episode is reproducible.
    pub seed: u64,
    /// Adam's moments.
    pub adam: AdamConfig,
}

impl Default for GradCemConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            population: 10,
            cem_iterations: 5,
            grad_iterations: 8,
            elites: 4,
            init_std: 0.2,
            min_std: 0.01,
            lr: 0.05,
            clip_norm: 1.0,
            warm_start: true,
            seed: 0,
            adam: AdamConfig::default(),
        }
    }
}

/// GradCEM (Bharadhwaj et al. 2020): each CEM iteration samples a population around the mean, refines
/// every sample with a few gradient steps, and refits mean and standard deviation on the elites. The
/// first sample of each iteration is the mean itself, so the search never does worse than refining the
/// warm start. Returns the best refined sample seen.
pub struct GradCem<M> {
    core: Core<M>,
    cfg: GradCemConfig,
    opt: Optimiser,
    rng: ChaCha8Rng,
    mean: Vec<Action>,
    std: Vec<Action>,
    pop: Vec<Action>,
    costs: Vec<f64>,
    order: Vec<usize>,
    best: Vec<Action>,
}

impl<M: EgoModel> GradCem<M> {
    /// A GradCEM planner.
    pub fn new(
        model: M,
        cost: CostParams,
        weights: Box<dyn WeightFunction + Send>,
        cfg: GradCemConfig,
    ) -> Result<Self, PlanError> {
        check_common(cfg.horizon, cfg.lr)?;
        if cfg.population == 0 || cfg.cem_iterations == 0 {
            return Err(config_err(
                "population",
                "and cem_iterations must be at least 1",
            ));
        }
        if cfg.elites == 0 || cfg.elites > cfg.population {
            return Err(config_err("elites", "must be in 1..=population"));
        }
        if !(cfg.init_std >= 0.0 && cfg.min_std >= 0.0) {
            return Err(config_err("init_std", "and min_std must be ≥ 0"));
        }
        Ok(Self {
            core: Core::new(model, cost, weights)?,
            cfg,
            opt: Optimiser::new(cfg.adam),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            mean: Vec::new(),
            std: Vec::new(),
            pop: Vec::new(),
            costs: Vec::new(),
            order: Vec::new(),
            best: Vec::new(),
        })
    }

    /// The thesis GradCEM trial with the thesis MPC weights.
    pub fn thesis(model: M) -> Result<Self, PlanError> {
        Self::new(
            model,
            CostParams::default(),
            Box::new(ConstantWeights(CostWeights::thesis_mpc())),
            GradCemConfig::default(),
        )
    }
}

impl<M: EgoModel> Planner for GradCem<M> {
    fn plan(
        &mut self,
        state: &State,
        world: &World<'_>,
        target: &Target,
    ) -> Result<&Plan, PlanError> {
        let c = self.cfg;
        let t = c.horizon;
        let use_prior = self.core.take_prior(t)?;
        self.core.prepare(state, world, target)?;
        self.core
            .initial_or_prior(state, t, c.warm_start, use_prior, &mut self.mean)?;
        self.std.clear();
        self.std.resize(t, [c.init_std; 2]);
        self.pop.resize(c.population * t, [0.0; 2]);
        self.costs.resize(c.population, 0.0);
        let mut best_cost = f64::INFINITY;
        self.best.clone_from(&self.mean);
        for _ in 0..c.cem_iterations {
            for p in 0..c.population {
                let sample = &mut self.pop[p * t..(p + 1) * t];
                for k in 0..t {
                    for d in 0..2 {
                        let z = if p == 0 {
                            0.0
                        } else {
                            standard_normal(&mut self.rng)
                        };
                        sample[k][d] = (self.mean[k][d] + self.std[k][d] * z).clamp(-1.0, 1.0);
                    }
                }
                let cost = self.opt.run(
                    &mut self.core.engine,
                    &self.core.model,
                    state,
                    sample,
                    c.grad_iterations,
                    c.lr,
                    c.clip_norm,
                )?;
                self.costs[p] = cost;
                if cost < best_cost {
                    best_cost = cost;
                    self.best.clear();
                    self.best.extend_from_slice(sample);
                }
            }
            self.order.clear();
            self.order.extend(0..c.population);
            let costs = &self.costs;
            self.order
                .sort_by(|&a, &b| costs[a].total_cmp(&costs[b]).then(a.cmp(&b)));
            let ne = c.elites as f64;
            for k in 0..t {
                for d in 0..2 {
                    let vals = self.order[..c.elites]
                        .iter()
                        .map(|&e| self.pop[e * t + k][d]);
                    let mean = vals.clone().sum::<f64>() / ne;
                    let var = vals.map(|v| (v - mean) * (v - mean)).sum::<f64>() / ne;
                    self.mean[k][d] = mean;
                    self.std[k][d] = var.sqrt().max(c.min_std);
                }
            }
        }
        let best = std::mem::take(&mut self.best);
        let out = self.core.finish(state, world, &best, None);
        self.best = best;
        out?;
        Ok(&self.core.plan)
    }

    fn reset(&mut self) {
        self.core.reset();
    }

    fn set_prior(&mut self, prior: &[Action]) {
        self.core.set_prior(prior);
    }

    fn set_executed(&mut self, executed: &[Action]) {
        self.core.model.set_executed(executed);
    }

    fn name(&self) -> &'static str {
        "gradcem"
    }
}

/// Settings of [`Mppi`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MppiConfig {
    /// Horizon T.
    pub horizon: usize,
    /// Sampled sequences per iteration.
    pub samples: usize,
    /// Update iterations per control step.
    pub iterations: usize,
    /// Standard deviation of the action noise.
    pub noise_std: f64,
    /// Temperature λ of the exponential weights, in cost units (the thesis weights give costs of order
    /// 10³–10⁴ per horizon, differences between samples of order 10–10²).
    pub temperature: f64,
    /// Centre on the shifted previous solution (else zeros); a cheaper prior of
    /// [`Planner::set_prior`] replaces either.
    pub warm_start: bool,
    /// RNG seed (ChaCha8).
    pub seed: u64,
}

impl Default for MppiConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            samples: 128,
            iterations: 3,
            noise_std: 0.3,
            temperature: 20.0,
            warm_start: true,
            seed: 0,
        }
    }
}

/// MPPI (Williams et al. 2017): sample noisy sequences around the mean, weight them by
/// `exp(−(C − C_min)/λ)`, move the mean to the weighted average; the mean itself is sample 0. Uses the
/// cost only (no gradient). Returns the final mean.
pub struct Mppi<M> {
    core: Core<M>,
    cfg: MppiConfig,
    rng: ChaCha8Rng,
    mean: Vec<Action>,
    samples: Vec<Action>,
    costs: Vec<f64>,
}

impl<M: EgoModel> Mppi<M> {
    /// An MPPI planner.
    pub fn new(
        model: M,
        cost: CostParams,
        weights: Box<dyn WeightFunction + Send>,
        cfg: MppiConfig,
    ) -> Result<Self, PlanError> {
        if cfg.horizon == 0 || cfg.samples == 0 || cfg.iterations == 0 {
            return Err(config_err(
                "horizon",
                "samples and iterations must be at least 1",
            ));
        }
        if !(cfg.temperature.is_finite() && cfg.temperature > 0.0) {
            return Err(config_err("temperature", "must be positive"));
        }
        if !(cfg.noise_std.is_finite() && cfg.noise_std >= 0.0) {
            return Err(config_err("noise_std", "must be ≥ 0"));
        }
        Ok(Self {
            core: Core::new(model, cost, weights)?,
            cfg,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            mean: Vec::new(),
            samples: Vec::new(),
            costs: Vec::new(),
        })
    }
}

impl<M: EgoModel> Planner for Mppi<M> {
    fn plan(
        &mut self,
        state: &State,
        world: &World<'_>,
        target: &Target,
    ) -> Result<&Plan, PlanError> {
        let c = self.cfg;
        let t = c.horizon;
        let use_prior = self.core.take_prior(t)?;
        self.core.prepare(state, world, target)?;
        self.core
            .initial_or_prior(state, t, c.warm_start, use_prior, &mut self.mean)?;
        self.samples.resize(c.samples * t, [0.0; 2]);
        self.costs.resize(c.samples, 0.0);
        for _ in 0..c.iterations {
            for k in 0..c.samples {
                let s = &mut self.samples[k * t..(k + 1) * t];
                for i in 0..t {
                    for d in 0..2 {
                        let z = if k == 0 {
                            0.0
                        } else {
                            standard_normal(&mut self.rng)
                        };
                        s[i][d] = (self.mean[i][d] + c.noise_std * z).clamp(-1.0, 1.0);
                    }
                }
                self.costs[k] = self.core.engine.cost(&self.core.model, state, s)?;
            }
            let cmin = self.costs.iter().copied().fold(f64::INFINITY, f64::min);
            let mut wsum = 0.0;
            self.mean.iter_mut().for_each(|a| *a = [0.0; 2]);
            for k in 0..c.samples {
                let w = (-(self.costs[k] - cmin) / c.temperature).exp();
                wsum += w;
                for i in 0..t {
                    for d in 0..2 {
                        self.mean[i][d] += w * self.samples[k * t + i][d];
                    }
                }
            }
            self.mean.iter_mut().flatten().for_each(|a| *a /= wsum);
        }
        let mean = std::mem::take(&mut self.mean);
        let out = self.core.finish(state, world, &mean, None);
        self.mean = mean;
        out?;
        Ok(&self.core.plan)
    }

    fn reset(&mut self) {
        self.core.reset();
    }

    fn set_prior(&mut self, prior: &[Action]) {
        self.core.set_prior(prior);
    }

    fn set_executed(&mut self, executed: &[Action]) {
        self.core.model.set_executed(executed);
    }

    fn name(&self) -> &'static str {
        "mppi"
    }
}

/// Settings of [`MultiStart`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiStartConfig {
    /// The gradient MPC run from each start.
    pub mpc: MpcConfig,
    /// Constant initial sequences `(acc, steer)` tried besides the warm start and zeros.
    pub constant_starts: Vec<Action>,
    /// Additional uniformly random initial sequences.
    pub random_starts: usize,
    /// RNG seed for the random starts.
    pub seed: u64,
}

impl Default for MultiStartConfig {
    fn default() -> Self {
        Self {
            mpc: MpcConfig::default(),
            constant_starts: vec![[-1.0, 0.0], [0.5, 0.6], [0.5, -0.6], [1.0, 0.0]],
            random_starts: 0,
            seed: 0,
        }
    }
}

/// Gradient MPC from several initial sequences — the shifted previous solution (if any), zeros,
/// the configured constants, random sequences and last the prior of [`Planner::set_prior`] (if
/// any) — keeping the lowest final cost (ties: the earlier start). Costs `starts × n` gradient evaluations per control step.
pub struct MultiStart<M> {
    core: Core<M>,
    cfg: MultiStartConfig,
    opt: Optimiser,
    rng: ChaCha8Rng,
    cand: Vec<Action>,
    best: Vec<Action>,
}

impl<M: EgoModel> MultiStart<M> {
    /// A multi-start planner.
    pub fn new(
        model: M,
        cost: CostParams,
        weights: Box<dyn WeightFunction + Send>,
        cfg: MultiStartConfig,
    ) -> Result<Self, PlanError> {
        check_common(cfg.mpc.horizon, cfg.mpc.lr)?;
        if cfg
            .constant_starts
            .iter()
            .flatten()
            .any(|a| !(-1.0..=1.0).contains(a))
        {
            return Err(config_err(
                "constant_starts",
                "components must be in [-1, 1]",
            ));
        }
        Ok(Self {
            core: Core::new(model, cost, weights)?,
            opt: Optimiser::new(cfg.mpc.adam),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            cfg,
            cand: Vec::new(),
            best: Vec::new(),
        })
    }
}

impl<M: EgoModel> Planner for MultiStart<M> {
    fn plan(
        &mut self,
        state: &State,
        world: &World<'_>,
        target: &Target,
    ) -> Result<&Plan, PlanError> {
        let m = self.cfg.mpc;
        let t = m.horizon;
        let use_prior = self.core.take_prior(t)?;
        self.core.prepare(state, world, target)?;
        let has_warm = m.warm_start && self.core.prev.len() == t;
        let n_starts = usize::from(has_warm)
            + 1
            + self.cfg.constant_starts.len()
            + self.cfg.random_starts
            + usize::from(use_prior);
        let mut best_cost = f64::INFINITY;
        for s in 0..n_starts {
            let idx = s - usize::from(has_warm);
            if use_prior && s == n_starts - 1 {
                self.cand.clone_from(&self.core.prior);
            } else if s == 0 && has_warm {
                self.core.initial(t, true, &mut self.cand);
            } else if idx == 0 {
                self.cand.clear();
                self.cand.resize(t, [0.0; 2]);
            } else if idx <= self.cfg.constant_starts.len() {
                self.cand.clear();
                self.cand.resize(t, self.cfg.constant_starts[idx - 1]);
            } else {
                self.cand.clear();
                for _ in 0..t {
                    let a = [
                        self.rng.random_range(-1.0..=1.0),
                        self.rng.random_range(-1.0..=1.0),
                    ];
                    self.cand.push(a);
                }
            }
            let cost = self.opt.run(
                &mut self.core.engine,
                &self.core.model,
                state,
                &mut self.cand,
                m.iterations,
                m.lr,
                m.clip_norm,
            )?;
            if cost < best_cost {
                best_cost = cost;
                self.best.clone_from(&self.cand);
            }
        }
        let best = std::mem::take(&mut self.best);
        let out = self.core.finish(state, world, &best, None);
        self.best = best;
        out?;
        Ok(&self.core.plan)
    }

    fn reset(&mut self) {
        self.core.reset();
    }

    fn set_prior(&mut self, prior: &[Action]) {
        self.core.set_prior(prior);
    }

    fn set_executed(&mut self, executed: &[Action]) {
        self.core.model.set_executed(executed);
    }

    fn name(&self) -> &'static str {
        "multistart"
    }
}

#[cfg(test)]
mod tests;
