//! Training the policy through the differentiable cost (thesis eq. 5.13–5.17).
//!
//! For each sample the policy is unrolled `T` steps through the frozen ego model: at step `k` it
//! reads the predicted ego state (and the fixed target, radar and world features), its action
//! moves the ego model, and the cost of SPEC §4 is taken at the new pose against the frozen world
//! model's predicted frame of that step ([`super::samples`]). The loss is
//! - `cost`: `C / cost_scale` (eq. 5.15);
//! - `cost+bc`: `C / cost_scale + bc_weight · Σ_k ‖a_k − â_k‖²` (eq. 5.16, with the expert's
//!   actions `a_k`; squared L2);
//! - `bc`: the BC term alone (behaviour cloning, for comparison).
//!
//! `cost_scale` only balances the two terms (Adam is invariant to a common scale): the thesis
//! code's target pull alone is 300 per metre per step, so `C` is in the thousands where the BC
//! term is of order one.
//!
//! Validation every `val_every` steps reports the cost, the BC error and the spread (standard
//! deviation over the validation samples) of the first action, against the expert's: a policy
//! that "converges to one action" (thesis §5.3.2) shows a spread near zero.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use tarmac_cost::{CostParams, KinematicBicycle};

use crate::atomic::{read_json, read_toml_config, write_atomic, write_json_atomic};
use crate::checkpoint::{Best, Checkpointer, RunConfig, StepState};
use crate::data::Split;
use crate::error::{LearnError, Result};
use crate::learner::{self, Finished, Schedule, Trainer};
use crate::model::BurnBicycle;
use crate::policy::net::{Observation, PolicyNet, PolicyNetConfig, policy_input};
use crate::policy::samples::{PolicySamples, SampleBatch, SampleConfig, load_or_build};
use crate::tensor_cost::{heatmap_dot, pixel_offsets};
use crate::train::{fnv1a, load_safetensors_into};
use crate::world::train::WorldModelFile;

/// Format tag of `policy.json` and of the policy's safetensors.
pub const POLICY_FORMAT: &str = "tarmac.policy.v1";

/// What the policy is trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PolicyLoss {
    /// The cost alone (eq. 5.15).
    #[serde(rename = "cost")]
    Cost,
    /// Cost plus behaviour cloning (eq. 5.16).
    #[serde(rename = "cost+bc")]
    CostBc,
    /// Behaviour cloning alone.
    #[serde(rename = "bc")]
    Bc,
}

impl PolicyLoss {
    /// The name used in configs and tables.
    pub fn name(self) -> &'static str {
        match self {
            PolicyLoss::Cost => "cost",
            PolicyLoss::CostBc => "cost+bc",
            PolicyLoss::Bc => "bc",
        }
    }
}

/// `tarmac train policy --config FILE.toml` (every field optional; defaults below).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyTrainConfig {
    /// The loss (`cost`, `cost+bc`, `bc`; default `cost+bc`).
    pub loss: PolicyLoss,
    /// The frozen world model: a shipped model's name (`assets/models/world/<name>`) or a model
    /// directory (default `simple-n10-comp`).
    pub world_model: String,
    /// Which samples (horizon 10, every 4th frame).
    pub samples: SampleConfig,
    /// Hidden width (256).
    pub hidden: usize,
    /// Hidden layers (2).
    pub layers: usize,
    /// Samples per Adam step (32).
    pub batch_size: usize,
    /// Adam step size (1e-3).
    pub learning_rate: f64,
    /// Adam steps (3000).
    pub steps: usize,
    /// Validate, checkpoint and log every this many steps (250).
    pub val_every: usize,
    /// Validation samples used (512, evenly spread).
    pub val_samples: usize,
    /// The cost is divided by this (1000; module docs).
    pub cost_scale: f64,
    /// Weight of the BC term in `cost+bc` (1.0).
    pub bc_weight: f64,
    /// Seed of the initial weights and the batches.
    pub seed: u64,
}

impl Default for PolicyTrainConfig {
    fn default() -> Self {
        Self {
            loss: PolicyLoss::CostBc,
            world_model: crate::world::PREDICTOR_MODEL.into(),
            samples: SampleConfig::default(),
            hidden: 256,
            layers: 2,
            batch_size: 32,
            learning_rate: 1e-3,
            steps: 3000,
            val_every: 250,
            val_samples: 512,
            cost_scale: 1000.0,
            bc_weight: 1.0,
            seed: 0,
        }
    }
}

impl PolicyTrainConfig {
    /// Reads and validates a TOML config; errors name the file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        read_toml_config(path, Self::validate)
    }

    /// Checks the values.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = |name: &str, v: usize| {
            if v == 0 {
                Err(format!("{name} must be positive"))
            } else {
                Ok(())
            }
        };
        positive("hidden", self.hidden)?;
        positive("layers", self.layers)?;
        positive("batch_size", self.batch_size)?;
        positive("steps", self.steps)?;
        positive("val_every", self.val_every)?;
        positive("val_samples", self.val_samples)?;
        positive("samples.horizon", self.samples.horizon)?;
        positive("samples.every", self.samples.every)?;
        use crate::limits::*;
        at_most("hidden", self.hidden, MAX_HIDDEN)?;
        at_most("layers", self.layers, MAX_LAYERS)?;
        at_most("batch_size", self.batch_size, MAX_BATCH_SIZE)?;
        at_most("val_samples", self.val_samples, MAX_VALIDATION)?;
        at_most("samples.horizon", self.samples.horizon, MAX_HORIZON)?;
        // Weights, gradients and Adam's two moments, 4 bytes each, of the hidden layers alone.
        fits_in_memory(
            &format!(
                "training a policy of {} hidden layers of {}",
                self.layers, self.hidden
            ),
            product(&[self.hidden, self.hidden, self.layers - 1, 16]),
        )?;
        for (name, v) in [
            ("learning_rate", self.learning_rate),
            ("cost_scale", self.cost_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, found {v}"));
            }
        }
        if !(self.bc_weight.is_finite() && self.bc_weight >= 0.0) {
            return Err(format!(
                "bc_weight must be a non-negative number, found {}",
                self.bc_weight
            ));
        }
        Ok(())
    }

    /// The world model's directory.
    pub fn world_model_dir(&self) -> PathBuf {
        resolve_world_model(&self.world_model)
    }
}

/// A shipped world model's directory for a bare name, else the path itself.
pub fn resolve_world_model(name: &str) -> PathBuf {
    let shipped = crate::world::shipped_model_dir(name);
    if !name.contains(['/', '\\']) && shipped.join("world.json").is_file() {
        shipped
    } else {
        PathBuf::from(name)
    }
}

/// `policy.json`: everything needed to rebuild and use a trained policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyFile {
    /// Format tag ([`POLICY_FORMAT`]).
    pub format: String,
    /// The BEV channel-table version of the frames it reads
    /// ([`tarmac_geom::CHANNEL_TABLE_VERSION`]; 1 when the file predates the field).
    #[serde(default = "crate::channels::unrecorded_channel_table")]
    pub channel_table: u32,
    /// The architecture.
    pub net: PolicyNetConfig,
    /// The world model whose features it reads (as configured) and that model's weights'
    /// checksum, so a changed world model is refused rather than silently read.
    pub world_model: String,
    /// Checksum of the world model's weights.
    pub world_model_fnv1a: String,
    /// The training configuration.
    pub train: PolicyTrainConfig,
    /// The safetensors file beside this one.
    pub weights: String,
    /// Checksum of the weights file.
    pub weights_fnv1a: String,
}

fn model_error(path: &Path, message: impl Into<String>) -> LearnError {
    LearnError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl PolicyFile {
    /// Reads `policy.json` from `dir` and loads the network it names (checksum, architecture and
    /// tensors checked; a checkpoint of another architecture is refused with the mismatch).
    pub fn load(dir: &Path, device: &Device) -> Result<(Self, PolicyNet)> {
        let path = dir.join("policy.json");
        let file: PolicyFile = read_json(&path)?;
        if file.format != POLICY_FORMAT {
            return Err(model_error(
                &path,
                format!("format `{}`, expected `{POLICY_FORMAT}`", file.format),
            ));
        }
        crate::channels::check_channel_table(
            &path,
            file.channel_table,
            "retrain the policy with this build",
        )?;
        let weights = dir.join(&file.weights);
        let bytes = tarmac_fs::read_limited(&weights, tarmac_fs::MAX_INPUT_BYTES)
            .map_err(|e| LearnError::io(&weights, e))?;
        if fnv1a(&bytes) != file.weights_fnv1a {
            return Err(model_error(
                &weights,
                "checksum mismatch (truncated or corrupted weights)",
            ));
        }
        let mut net = PolicyNet::new(&file.net, device, 0).map_err(|e| match e {
            LearnError::Model { message, .. } => model_error(&path, message),
            other => other,
        })?;
        load_safetensors_into(&mut net, bytes, &weights).map_err(|e| match e {
            LearnError::Model { path, message } => model_error(
                &path,
                format!(
                    "does not fit the architecture in policy.json ({} inputs, {} × {} hidden): \
                     {message}",
                    file.net.inputs(),
                    file.net.layers,
                    file.net.hidden
                ),
            ),
            other => other,
        })?;
        Ok((file, net))
    }

    /// The world model directory, checked against the recorded checksum.
    pub fn world_model_dir(&self, policy_dir: &Path) -> Result<PathBuf> {
        let dir = resolve_world_model(&self.world_model);
        let wpath = dir.join("world.json");
        let world: WorldModelFile = read_json(&wpath)?;
        if world.weights_fnv1a != self.world_model_fnv1a {
            return Err(model_error(
                &policy_dir.join("policy.json"),
                format!(
                    "trained on the features of world model {} (weights {}), but {} now holds \
                     weights {}",
                    self.world_model,
                    self.world_model_fnv1a,
                    dir.display(),
                    world.weights_fnv1a
                ),
            ));
        }
        Ok(dir)
    }
}

/// One logged point of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyLog {
    /// Adam steps done.
    pub step: usize,
    /// Mean training loss since the previous log.
    pub train: f64,
    /// Validation: mean cost `C` per sample (unscaled).
    pub val_cost: f64,
    /// Validation: mean BC error `Σ_k ‖a_k − â_k‖²` per sample.
    pub val_bc: f64,
    /// Validation: the loss the run minimises.
    pub val_loss: f64,
    /// Validation: standard deviation of the first action (acc, steer) over the samples.
    pub action_std: [f64; 2],
}

/// `training.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyTrainReport {
    /// The configuration.
    pub config: PolicyTrainConfig,
    /// Training / validation samples.
    pub samples: [usize; 2],
    /// Standard deviation of the expert's first action over the validation samples.
    pub expert_action_std: [f64; 2],
    /// The log.
    pub history: Vec<PolicyLog>,
    /// Step of the best validation loss (the weights shipped in `policy.safetensors`).
    pub best_step: usize,
    /// Training samples per second of this process's optimiser steps (each a `T`-step unroll).
    pub samples_per_s: f64,
    /// Seconds of this process's run (sample building, validation and checkpoints included).
    pub seconds: f64,
}

/// Progress of a run.
#[derive(Debug, Clone, Copy)]
pub enum PolicyProgress {
    /// Building the samples of a split with the world model: done, total.
    Samples(usize, usize),
    /// Training: steps done, steps in all, this step's loss.
    Step(usize, usize, f64),
}

/// The unrolled terms of a batch.
pub struct Unrolled {
    /// `[B]` the cost `C` of each sample.
    pub cost: Tensor<1>,
    /// `[B]` the BC error of each sample.
    pub bc: Tensor<1>,
    /// The actions of each step, `[B, 2]`.
    pub actions: Vec<Tensor<2>>,
}

/// Unrolls `net` over `batch` through `ego` (step `dt`): the cost of SPEC §4 at every predicted
/// pose (discounted, with target L1 on location and yaw and the action-jerk terms) and the BC
/// error against the expert.
pub fn unroll(
    net: &PolicyNet,
    ego: &BurnBicycle,
    dt: f64,
    params: &CostParams,
    offsets: [&Tensor<2>; 2],
    batch: &SampleBatch,
) -> Unrolled {
    let [b, _] = batch.start.dims();
    let col = |t: &Tensor<2>, i: usize| t.clone().narrow(1, i, 1);
    let obs = Observation {
        target: batch.target.clone(),
        situation: batch.situation.clone(),
        radar: batch.radar.clone(),
        features: batch.features.clone(),
    };
    let (tx, ty, tyaw) = (
        col(&obs.target, 0),
        col(&obs.target, 1),
        col(&obs.target, 2),
    );
    let w = &batch.weights;
    let (w_loc, w_yaw, w_acc, w_steer) = (col(w, 1), col(w, 2), col(w, 3), col(w, 4));
    let mut state = batch.start.clone();
    let mut cost: Option<Tensor<1>> = None;
    let mut bc: Option<Tensor<1>> = None;
    let mut actions: Vec<Tensor<2>> = Vec::with_capacity(batch.maps.len());
    let mut disc = 1.0;
    let add = |acc: Option<Tensor<1>>, t: Tensor<1>| Some(acc.map_or(t.clone(), |a| a + t));
    for (k, map) in batch.maps.iter().enumerate() {
        let a = net.forward(policy_input(&state, &obs));
        state = ego.step(state, a.clone(), dt);
        let (x, y, yaw, v) = (
            col(&state, 0),
            col(&state, 1),
            col(&state, 2),
            col(&state, 3),
        );
        let heat = heatmap_dot(
            params,
            offsets,
            [x.clone(), y.clone(), yaw.clone(), v],
            map.clone(),
        );
        let loc = ((x - tx.clone()).abs() + (y - ty.clone()).abs()) * w_loc.clone();
        let e = yaw - tyaw.clone();
        let yaw_err = e.clone().sin().atan2(e.cos()).abs() * w_yaw.clone();
        let mut term = (heat + (loc + yaw_err).reshape([b])).mul_scalar(disc);
        if let Some(prev) = actions.last() {
            let d = a.clone() - prev.clone();
            let sq = d.clone() * d;
            let jerk = col(&sq, 0) * w_acc.clone() + col(&sq, 1) * w_steer.clone();
            term = term + jerk.reshape([b]);
        }
        cost = add(cost, term);
        let expert = batch.expert.clone().narrow(1, k, 1).reshape([b, 2]);
        let d = a.clone() - expert;
        bc = add(bc, (d.clone() * d).sum_dim(1).reshape([b]));
        actions.push(a);
        disc *= params.discount;
    }
    let zero = || Tensor::zeros([b], &batch.start.device());
    Unrolled {
        cost: cost.unwrap_or_else(zero),
        bc: bc.unwrap_or_else(zero),
        actions,
    }
}

/// The scalar loss of `u` under `config`.
fn loss_of(u: &Unrolled, config: &PolicyTrainConfig) -> Tensor<1> {
    let cost = u.cost.clone().mean().div_scalar(config.cost_scale);
    let bc = u.bc.clone().mean();
    match config.loss {
        PolicyLoss::Cost => cost,
        PolicyLoss::CostBc => cost + bc.mul_scalar(config.bc_weight),
        PolicyLoss::Bc => bc,
    }
}

/// `n` indices spread evenly over `0..len`.
fn spread(len: usize, n: usize) -> Vec<usize> {
    if len <= n {
        return (0..len).collect();
    }
    (0..n).map(|i| i * len / n).collect()
}

fn std_of(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

fn to_vec(t: Tensor<1>) -> Vec<f64> {
    t.to_data()
        .try_to_vec::<f32>()
        .map(|v| v.into_iter().map(f64::from).collect())
        .unwrap_or_default()
}

/// Validation numbers of `net` on `val` (inference, in batches).
#[allow(clippy::too_many_arguments)]
fn validate(
    net: &PolicyNet,
    ego: &BurnBicycle,
    dt: f64,
    params: &CostParams,
    val: &PolicySamples,
    idx: &[usize],
    config: &PolicyTrainConfig,
    device: &Device,
) -> PolicyLog {
    let (h, w) = (val.size[0], val.size[1]);
    let (fwd, left) = pixel_offsets(h, w, val.meters_per_pixel, device);
    let (mut cost, mut bc) = (Vec::new(), Vec::new());
    let (mut acc, mut steer) = (Vec::new(), Vec::new());
    for chunk in idx.chunks(64) {
        let batch = val.batch(chunk, device);
        let u = unroll(net, ego, dt, params, [&fwd, &left], &batch);
        cost.extend(to_vec(u.cost));
        bc.extend(to_vec(u.bc));
        if let Some(first) = u.actions.first() {
            let v: Vec<f32> = first.to_data().try_to_vec::<f32>().unwrap_or_default();
            for pair in v.chunks_exact(2) {
                acc.push(f64::from(pair[0]));
                steer.push(f64::from(pair[1]));
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let (val_cost, val_bc) = (mean(&cost), mean(&bc));
    let scaled = val_cost / config.cost_scale;
    let val_loss = match config.loss {
        PolicyLoss::Cost => scaled,
        PolicyLoss::CostBc => scaled + config.bc_weight * val_bc,
        PolicyLoss::Bc => val_bc,
    };
    PolicyLog {
        step: 0,
        train: f64::NAN,
        val_cost,
        val_bc,
        val_loss,
        action_std: [std_of(&acc), std_of(&steer)],
    }
}

/// A seeded generator for the batch of step `step`.
fn rng_for(seed: u64, step: usize) -> rand_chacha::ChaCha8Rng {
    let z = seed ^ (step as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    rand_chacha::ChaCha8Rng::seed_from_u64(z.rotate_left(17) ^ 0x5bd1_e995)
}

impl RunConfig for PolicyTrainConfig {
    const LENGTH: &'static str = "steps";
    fn length(&self) -> usize {
        self.steps
    }
    fn with_length(&self, n: usize) -> Self {
        Self {
            steps: n,
            ..self.clone()
        }
    }
}

/// `checkpoint/state.json`: the loss sums since the last log are the training loss's and the
/// steps'.
type State = StepState<PolicyTrainConfig, PolicyLog, [f64; 2]>;

/// The policy's part of a training run ([`Trainer`]).
struct PolicyTrainer<'a> {
    out: &'a Path,
    config: &'a PolicyTrainConfig,
    device: &'a Device,
    world: WorldModelFile,
    train_s: PolicySamples,
    val_s: PolicySamples,
    /// The validation samples used.
    val_idx: Vec<usize>,
    net_cfg: PolicyNetConfig,
    /// The frozen ego model, plain and on the training device.
    ego_model: KinematicBicycle,
    ego: BurnBicycle,
    params: CostParams,
    /// The pixel offsets of the cost ([`pixel_offsets`]) on the training device.
    offsets: (Tensor<2>, Tensor<2>),
    /// Standard deviation of the expert's first action over the validation samples.
    expert_std: [f64; 2],
    /// When the run began (sample building included).
    t0: Instant,
}

impl Trainer for PolicyTrainer<'_> {
    type Model = PolicyNet;
    type State = State;
    type Config = PolicyTrainConfig;
    type Log = PolicyLog;
    type Pending = [f64; 2];
    type Progress = PolicyProgress;
    type Report = PolicyTrainReport;
    const FORMAT: &'static str = POLICY_FORMAT;

    fn config(&self) -> &PolicyTrainConfig {
        self.config
    }

    fn schedule(&self) -> Schedule {
        Schedule {
            steps: self.config.steps,
            val_every: self.config.val_every,
            unit: 1,
            learning_rate: self.config.learning_rate,
        }
    }

    fn model(&self, _fresh: bool) -> Result<PolicyNet> {
        PolicyNet::new(&self.net_cfg, self.device, self.config.seed)
    }

    fn loss(
        &mut self,
        net: &PolicyNet,
        step: usize,
        pending: &mut [f64; 2],
    ) -> Result<(Tensor<1>, f64)> {
        let mut rng = rng_for(self.config.seed, step);
        let idx: Vec<usize> = (0..self.config.batch_size)
            .map(|_| rng.random_range(0..self.train_s.len()))
            .collect();
        let batch = self.train_s.batch(&idx, self.device);
        let (fwd, left) = &self.offsets;
        let u = unroll(
            net,
            &self.ego,
            self.ego_model.dt,
            &self.params,
            [fwd, left],
            &batch,
        );
        let loss = loss_of(&u, self.config);
        let value = f64::from(loss.clone().into_scalar::<f32>());
        pending[0] += value;
        pending[1] += 1.0;
        Ok((loss, value))
    }

    fn progress(&self, done: usize, loss: f64) -> PolicyProgress {
        PolicyProgress::Step(done, self.config.steps, loss)
    }

    fn validate(
        &mut self,
        net: &PolicyNet,
        _stamp: usize,
        step: usize,
        pending: [f64; 2],
    ) -> Result<(PolicyLog, f64)> {
        let inference = net.valid();
        let inf_device = crate::inference_device();
        let ego_inf = BurnBicycle::new(&self.ego_model, &inf_device);
        let mut log = validate(
            &inference,
            &ego_inf,
            self.ego_model.dt,
            &self.params,
            &self.val_s,
            &self.val_idx,
            self.config,
            &inf_device,
        );
        log.step = step;
        log.train = pending[0] / pending[1].max(1.0);
        let val = log.val_loss;
        Ok((log, val))
    }

    fn on_checkpoint(&self, best: &Best, history: &[PolicyLog]) -> Result<()> {
        write_policy_dir(
            self.out,
            &self.net_cfg,
            self.config,
            &self.world,
            &best.bytes,
        )?;
        plot_history(self.out, history)
    }

    fn report(self, finished: Finished<PolicyLog>) -> Result<PolicyTrainReport> {
        let done = finished.steps_run * self.config.batch_size;
        Ok(PolicyTrainReport {
            config: self.config.clone(),
            samples: [self.train_s.len(), self.val_s.len()],
            expert_action_std: self.expert_std,
            history: finished.history,
            best_step: finished.best.map_or(0, |b| b.stamp),
            samples_per_s: if finished.step_secs > 0.0 {
                done as f64 / finished.step_secs
            } else {
                0.0
            },
            seconds: self.t0.elapsed().as_secs_f64(),
        })
    }
}

/// Trains a policy on the world dataset in `data_dir` (`ds`) into `out`: `policy.json` +
/// `policy.safetensors` (the best validation loss), `loss.png`, `training.json`, and
/// `checkpoint/` (resumable with `resume`; only `steps` may change).
#[allow(clippy::too_many_arguments)]
pub fn train_policy(
    ds: &crate::world::data::WorldDataset,
    data_dir: &Path,
    out: &Path,
    config: &PolicyTrainConfig,
    resume: bool,
    device: &Device,
    progress: &mut dyn FnMut(PolicyProgress),
) -> Result<PolicyTrainReport> {
    config.validate().map_err(|message| LearnError::Config {
        path: data_dir.to_path_buf(),
        message,
    })?;
    let t0 = Instant::now();
    let world_dir = config.world_model_dir();
    if !world_dir.join("world.json").is_file() {
        return Err(LearnError::Config {
            path: world_dir.clone(),
            message: format!(
                "`world_model` = \"{}\" is neither a shipped model ({}) nor a directory \
                 holding world.json",
                config.world_model,
                crate::world::shipped_model_dir("<name>").display()
            ),
        });
    }
    let world: WorldModelFile = read_json(&world_dir.join("world.json"))?;
    let ckpt = Checkpointer::open(out, resume)?;
    let mut report_samples = |d: usize, t: usize| progress(PolicyProgress::Samples(d, t));
    let mut samples = |split| {
        load_or_build(
            ds,
            data_dir,
            &world_dir,
            split,
            &config.samples,
            &mut report_samples,
        )
    };
    let train_s = samples(Split::Train)?;
    let val_s = samples(Split::Val)?;
    if train_s.is_empty() || val_s.is_empty() {
        return Err(LearnError::Config {
            path: data_dir.to_path_buf(),
            message: format!(
                "{} training and {} validation samples: the episodes are too short for {} \
                 context and {} future frames",
                train_s.len(),
                val_s.len(),
                world.model.context,
                config.samples.horizon
            ),
        });
    }
    let ego_model = crate::shipped_ego_model()?;
    let val_idx = spread(val_s.len(), config.val_samples);
    let expert_std = {
        let t = val_s.horizon;
        let first = |j: usize| -> Vec<f64> {
            val_idx
                .iter()
                .map(|&i| f64::from(val_s.expert[i * t * 2 + j]))
                .collect()
        };
        [std_of(&first(0)), std_of(&first(1))]
    };
    let trainer = PolicyTrainer {
        out,
        config,
        device,
        world,
        net_cfg: PolicyNetConfig {
            features: train_s.features_dim,
            hidden: config.hidden,
            layers: config.layers,
        },
        ego: BurnBicycle::new(&ego_model, device),
        ego_model,
        params: CostParams::default(),
        offsets: pixel_offsets(
            train_s.size[0],
            train_s.size[1],
            train_s.meters_per_pixel,
            device,
        ),
        expert_std,
        val_idx,
        train_s,
        val_s,
        t0,
    };
    learner::fit(trainer, out, &ckpt, progress)
}

/// Writes a policy directory (`policy.json` naming `policy.safetensors` = `best`) into `out`.
pub(crate) fn write_policy_dir(
    out: &Path,
    net: &PolicyNetConfig,
    config: &PolicyTrainConfig,
    world: &WorldModelFile,
    best: &[u8],
) -> Result<()> {
    let weights = "policy.safetensors".to_string();
    write_atomic(&out.join(&weights), best)?;
    let file = PolicyFile {
        format: POLICY_FORMAT.into(),
        channel_table: crate::channels::current_channel_table(),
        net: net.clone(),
        world_model: config.world_model.clone(),
        world_model_fnv1a: world.weights_fnv1a.clone(),
        train: config.clone(),
        weights,
        weights_fnv1a: fnv1a(best),
    };
    write_json_atomic(&out.join("policy.json"), &file)
}

fn plot_history(out: &Path, history: &[PolicyLog]) -> Result<()> {
    let train: Vec<(f64, f64)> = history.iter().map(|h| (h.step as f64, h.train)).collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter(|h| h.val_loss.is_finite())
        .map(|h| (h.step as f64, h.val_loss))
        .collect();
    crate::plot::plot_curves(
        &out.join("loss.png"),
        "Policy: training loss",
        "loss",
        &[("train", train), ("validation", val)],
    )
}

#[cfg(test)]
pub(crate) mod tests;
