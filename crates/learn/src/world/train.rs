//! Training the world model (thesis §4.2.2, eq. 4.21–4.22): Adam on the unrolled CVAE loss.
//!
//! Each optimiser step draws `batch_size` windows of `N` context and `T` future frames from the
//! training split. The context is encoded, then for `τ = 1 … T` the posterior (which sees the true
//! frame `t + τ`) draws `z`, the decoder predicts frame `t + τ`, the loss adds the per-channel BCE
//! and `β·KL(q ‖ p)`, and the *predicted* frame (its probabilities) enters the context for the next
//! step, so the model learns to run on its own outputs. Gradients flow through the whole unroll.
//!
//! Every draw (windows, `ε`) comes from a generator seeded by `(seed, step)` alone, so `--resume`
//! continues an interrupted run exactly as if it had not stopped.
//!
//! Output directory (everything written atomically):
//! - `world.json` — [`WorldModelFile`]: the architecture, the data settings it was trained with
//!   and the training configuration; `world.safetensors` — the best model by validation loss
//!   (format tag `tarmac.world.v1`);
//! - `training.json` — [`WorldTrainReport`]: the loss history and throughput;
//!   `loss.png` — training and validation curves;
//! - `checkpoint/` — `state.json` naming `model-sNNNNNNN.safetensors`, `optim-sNNNNNNN.bpk` and
//!   the best model so far, with checksums.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::DT;
use crate::atomic::{read_json, write_atomic, write_json_atomic};
use crate::checkpoint::{Best, Checkpointer, RunConfig, StepState};
use crate::data::Split;
use crate::error::{LearnError, Result};
use crate::learner::{self, Finished, Schedule, Trainer};
use crate::train::{fnv1a, load_safetensors_into, model_to_safetensors_tagged};
use crate::world::data::{
    WindowSpec, WorldDataset, WorldWindow, coverage_channels, fill_window, world_windows,
};
use crate::world::model::{
    WorldModel, WorldModelConfig, bce_per_channel, probabilities, soft_iou_per_channel,
};
use crate::world::motion::ConstantVelocity;

/// The safetensors format tag of world models.
pub const WORLD_MODEL_FORMAT: &str = "tarmac.world.v1";

/// The two channel/rate settings of the thesis (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Case {
    /// Road, lane markings, vehicles, green lights, red/yellow lights, offroad; 20 Hz.
    Simple,
    /// Road, route lanes, other lanes, red/yellow lanes, green lanes, lane markings, vehicles,
    /// offroad; 5 Hz.
    Hard,
}

impl Case {
    /// The case's channel names (SPEC §1 names), in model order: those of
    /// [`tarmac_bev::BevConfig::world_model_simple`] / [`tarmac_bev::BevConfig::world_model_hard`].
    pub fn channels(self) -> Vec<String> {
        // Any size gives the same channel list; 64 is valid for both.
        let config = match self {
            Case::Simple => tarmac_bev::BevConfig::world_model_simple(64),
            Case::Hard => tarmac_bev::BevConfig::world_model_hard(64),
        }
        .expect("the world-model BEV configurations are valid");
        config
            .channels
            .iter()
            .map(|c| c.name().to_string())
            .collect()
    }

    /// Frames between samples at the dataset's 20 Hz: 1 (20 Hz) or 4 (5 Hz).
    pub fn stride(self) -> usize {
        match self {
            Case::Simple => 1,
            Case::Hard => 4,
        }
    }
}

/// Training hyper-parameters (`--config FILE.toml`; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldTrainConfig {
    /// Channel subset and rate.
    pub case: Case,
    /// Context horizon `N`.
    pub context: usize,
    /// Prediction horizon `T` of the training unroll.
    pub horizon: usize,
    /// Re-project every frame of a window into the newest context frame's ego frame (SPEC §3).
    pub compensate: bool,
    /// Base width of the convolutions.
    pub width: usize,
    /// Size of the global latent `z`.
    pub latent: usize,
    /// [`WorldModelConfig::persistence_logit`]: 0 (the thesis's decoder) or the logit by which
    /// the decoder starts from the newest context frame.
    pub persistence_logit: f64,
    /// [`WorldModelConfig::transport`]: 0 (off) or the side of the learned per-pixel transport
    /// of the newest frame that the persistence offset then points at.
    pub transport: usize,
    /// [`WorldModelConfig::motion_lag`]: 0 (off) or the lag of the frame difference the
    /// transport head also sees.
    pub motion_lag: usize,
    /// [`WorldModelConfig::velocity_anchor`]: anchor the decoder at the newest frame with its
    /// vehicles moved on at constant velocity (tracked back up to 0.95 s,
    /// [`ConstantVelocity::for_rate`]).
    pub velocity_anchor: bool,
    /// Start from the weights of this trained model directory (its architecture must match,
    /// the anchor aside) instead of a fresh draw: a finer decoder from a coarser one's weights.
    pub init: Option<PathBuf>,
    /// Weight β of the KL term (thesis: 1e-4).
    pub beta: f64,
    /// Weight of a soft-IoU term added to the BCE (0: the thesis's loss): per step and channel,
    /// `1 − Σ p·t / Σ (p + t − p·t)` over the batch, summed over channels. The BCE rewards
    /// hedging a pixel it is unsure of below 0.5, which the thesis's 0.5 reading scores as a
    /// miss; this term prices the misses and false alarms the way the IoU does.
    pub iou_weight: f64,
    /// In the compensated mode, leave the pixels the future ego did not see out of the loss
    /// ([`LossWeights::coverage`]).
    pub masked_loss: bool,
    /// Positive-pixel weights of the BCE by channel name (absent: 1).
    pub pos_weight: BTreeMap<String, f32>,
    /// Windows per Adam step.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Adam steps.
    pub steps: usize,
    /// Validate (and checkpoint) every this many steps.
    pub val_every: usize,
    /// Validation windows (a fixed, evenly spaced subset of the validation split).
    pub val_windows: usize,
    /// Seed of every draw.
    pub seed: u64,
}

impl Default for WorldTrainConfig {
    fn default() -> Self {
        Self {
            case: Case::Simple,
            context: 10,
            horizon: 10,
            compensate: false,
            width: 16,
            latent: 16,
            persistence_logit: 0.0,
            transport: 0,
            motion_lag: 0,
            velocity_anchor: false,
            init: None,
            beta: 1e-4,
            iou_weight: 0.0,
            masked_loss: false,
            pos_weight: BTreeMap::new(),
            batch_size: 8,
            learning_rate: 1e-3,
            steps: 3000,
            val_every: 250,
            val_windows: 48,
            seed: 0,
        }
    }
}

impl WorldTrainConfig {
    /// Reads a TOML configuration, naming the file and place on error, and checks ranges.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        crate::atomic::read_toml_config(path, Self::validate)
    }

    /// Checks ranges.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = [
            ("context", self.context),
            ("horizon", self.horizon),
            ("width", self.width),
            ("latent", self.latent),
            ("batch_size", self.batch_size),
            ("steps", self.steps),
            ("val_every", self.val_every),
            ("val_windows", self.val_windows),
        ];
        for (name, v) in positive {
            if v == 0 {
                return Err(format!("`{name}` must be positive"));
            }
        }
        use crate::limits::*;
        at_most("context", self.context, MAX_HORIZON)?;
        at_most("horizon", self.horizon, MAX_HORIZON)?;
        at_most("width", self.width, MAX_WORLD_WIDTH)?;
        at_most("latent", self.latent, MAX_LATENT)?;
        at_most("batch_size", self.batch_size, MAX_BATCH_SIZE)?;
        at_most("val_windows", self.val_windows, MAX_VALIDATION)?;
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(format!("bad learning_rate {}", self.learning_rate));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(format!("bad beta {}", self.beta));
        }
        if !(self.iou_weight.is_finite() && self.iou_weight >= 0.0) {
            return Err(format!("bad iou_weight {}", self.iou_weight));
        }
        crate::world::model::check_decoder(
            self.persistence_logit,
            self.transport,
            self.motion_lag,
            self.context,
        )?;
        if self.velocity_anchor && (self.persistence_logit <= 0.0 || self.context < 2) {
            return Err(
                "`velocity_anchor` needs a positive `persistence_logit` and a context of 2 or more"
                    .into(),
            );
        }
        let channels = self.case.channels();
        for (name, w) in &self.pos_weight {
            if !channels.contains(name) {
                return Err(format!(
                    "pos_weight for `{name}`, which the {:?} case does not model ({})",
                    self.case,
                    channels.join(", ")
                ));
            }
            if !(w.is_finite() && *w > 0.0) {
                return Err(format!("pos_weight `{name}` = {w} must be positive"));
            }
        }
        Ok(())
    }

    /// The window specification of this configuration on `ds` (channel names resolved).
    pub fn window_spec(&self, ds: &WorldDataset, dir: &Path) -> Result<WindowSpec> {
        Ok(WindowSpec {
            channels: channel_indices(ds, &self.case.channels(), dir)?,
            context: self.context,
            horizon: self.horizon,
            stride: self.case.stride(),
            compensate: self.compensate,
        })
    }
}

/// The dataset channel index of each of `names`, or an error naming `dir` and the channels the
/// dataset has.
pub fn channel_indices(ds: &WorldDataset, names: &[String], dir: &Path) -> Result<Vec<usize>> {
    names
        .iter()
        .map(|name| {
            ds.channel_index(name).ok_or_else(|| LearnError::Config {
                path: dir.to_path_buf(),
                message: format!(
                    "the dataset has no `{name}` channel (it has {})",
                    ds.channel_names().join(", ")
                ),
            })
        })
        .collect()
}

/// `world.json`: everything needed to rebuild and use a trained model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldModelFile {
    /// Format tag ([`WORLD_MODEL_FORMAT`]).
    pub format: String,
    /// The BEV channel-table version of `model.channels` ([`tarmac_geom::CHANNEL_TABLE_VERSION`];
    /// 1 when the file predates the field).
    #[serde(default = "crate::channels::unrecorded_channel_table")]
    pub channel_table: u32,
    /// The architecture.
    pub model: WorldModelConfig,
    /// Frames between samples at 20 Hz (1 or 4).
    pub stride: usize,
    /// Whether the model predicts in the newest context frame's ego frame.
    pub compensate: bool,
    /// The training configuration.
    pub train: WorldTrainConfig,
    /// The safetensors file beside this one.
    pub weights: String,
    /// Checksum of the weights file.
    pub weights_fnv1a: String,
}

impl WorldModelFile {
    /// Reads `world.json` from `dir` and loads the model it names, checking the checksum, the
    /// architecture and the tensors.
    pub fn load(dir: &Path, device: &Device) -> Result<(Self, WorldModel)> {
        let path = dir.join("world.json");
        let file: WorldModelFile = read_json(&path)?;
        if file.format != WORLD_MODEL_FORMAT {
            return Err(LearnError::Model {
                path,
                message: format!("format `{}`, expected `{WORLD_MODEL_FORMAT}`", file.format),
            });
        }
        crate::channels::check_channel_table(
            &path,
            file.channel_table,
            "retrain the world model with this build",
        )?;
        let weights = dir.join(&file.weights);
        let bytes = tarmac_fs::read_limited(&weights, tarmac_fs::MAX_INPUT_BYTES)
            .map_err(|e| LearnError::io(&weights, e))?;
        if fnv1a(&bytes) != file.weights_fnv1a {
            return Err(LearnError::Model {
                path: weights,
                message: "checksum mismatch (truncated or corrupted weights)".into(),
            });
        }
        let mut model = WorldModel::new(&file.model, device, 0).map_err(|e| match e {
            LearnError::Model { message, .. } => LearnError::Model {
                path: path.clone(),
                message,
            },
            other => other,
        })?;
        load_safetensors_into(&mut model, bytes, &weights)?;
        Ok((file, model))
    }
}

/// One logged point of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossLog {
    /// Adam steps done.
    pub step: usize,
    /// Mean training loss per unrolled step since the previous log (BCE summed over channels
    /// + β·KL).
    pub train: f64,
    /// Mean training KL per unrolled step since the previous log.
    pub train_kl: f64,
    /// Validation loss per unrolled step (posterior `z`, as in training).
    pub val: f64,
}

/// `training.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldTrainReport {
    /// The configuration.
    pub config: WorldTrainConfig,
    /// Training / validation windows available.
    pub windows: [usize; 2],
    /// Share of turning windows in the training split.
    pub train_turning_share: f64,
    /// The log.
    pub history: Vec<LossLog>,
    /// Step of the best validation loss.
    pub best_step: usize,
    /// Training windows per second of this process's optimiser steps (batch assembly, forward,
    /// backward, update; validation and checkpoints excluded). Each window is `N + T` frames.
    pub windows_per_s: f64,
    /// Seconds of this process's run (validation and checkpoints included).
    pub seconds: f64,
}

/// Progress of a run, after every step.
#[derive(Debug, Clone, Copy)]
pub struct WorldProgress {
    /// Steps done.
    pub step: usize,
    /// Steps in all.
    pub steps: usize,
    /// This step's loss per unrolled step.
    pub loss: f64,
}

/// A seeded generator for draw `k` of step `step`.
fn rng_for(seed: u64, step: usize, k: u64) -> rand_chacha::ChaCha8Rng {
    let mut z = seed ^ (step as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ k.rotate_left(32);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    rand_chacha::ChaCha8Rng::seed_from_u64(z ^ (z >> 31))
}

/// Standard-normal `ε` of `shape`, from `rng` (Box–Muller).
pub fn normal_eps(rng: &mut impl Rng, shape: [usize; 4], device: &Device) -> Tensor<4> {
    let n: usize = shape.iter().product();
    let mut v = Vec::with_capacity(n + 1);
    while v.len() < n {
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        v.push((r * a.cos()) as f32);
        v.push((r * a.sin()) as f32);
    }
    v.truncate(n);
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// The frames of a batch of windows: `N + T` tensors `[B, C, S, S]`.
pub fn batch_frames(
    ds: &WorldDataset,
    windows: &[&WorldWindow],
    spec: &WindowSpec,
    device: &Device,
) -> Vec<Tensor<4>> {
    let [_, _, h, w] = ds.episodes[windows[0].episode].shape;
    let c = spec.channels.len();
    let frames = spec.context + spec.horizon;
    let per_frame = c * h * w;
    let b = windows.len();
    let mut one = vec![0.0f32; frames * per_frame];
    // Frame-major over the batch: frame k of every window is one contiguous block.
    let mut all = vec![0.0f32; frames * b * per_frame];
    for (i, win) in windows.iter().enumerate() {
        fill_window(ds, win, spec, &mut one);
        for k in 0..frames {
            let dst = (k * b + i) * per_frame;
            all[dst..dst + per_frame].copy_from_slice(&one[k * per_frame..(k + 1) * per_frame]);
        }
    }
    (0..frames)
        .map(|k| {
            let block = all[k * b * per_frame..(k + 1) * b * per_frame].to_vec();
            Tensor::from_data(TensorData::new(block, [b, c, h, w]), device)
        })
        .collect()
}

/// The weights of an unrolled loss's terms.
#[derive(Debug, Clone, PartialEq)]
pub struct LossWeights {
    /// β of the KL term.
    pub beta: f64,
    /// Per channel, the BCE weight of positive pixels.
    pub pos_weight: Vec<f32>,
    /// Weight of the soft-IoU term ([`WorldTrainConfig::iou_weight`]).
    pub iou: f64,
    /// In the compensated mode, the model-order indices of `road` and `offroad`: the loss then
    /// counts only the pixels of a true frame that the future ego saw (road or offroad), as the
    /// evaluation does; elsewhere every channel is 0 for want of a view, not of things there, and
    /// learning that taught the decoder to fade vehicles near the frame's edges.
    pub coverage: Option<(usize, usize)>,
}

/// The unrolled loss of a batch (mean per step), its KL part, and the loss tensor for backprop.
pub fn unrolled_loss(
    model: &WorldModel,
    frames: &[Tensor<4>],
    context: usize,
    weights: &LossWeights,
    rng: &mut impl Rng,
) -> (Tensor<1>, f64) {
    let device = frames[0].device();
    let mut ctx = model.context(&frames[..context]);
    let horizon = frames.len() - context;
    let mut total: Option<Tensor<1>> = None;
    let mut kl_sum = 0.0;
    for target in &frames[context..] {
        let [b, ..] = target.dims();
        let past_dims = {
            let p = model.prior(&model.past(&ctx));
            p.mean.dims()
        };
        let eps = normal_eps(rng, [b, past_dims[1], past_dims[2], past_dims[3]], &device);
        let out = model.step(&ctx, Some(target.clone()), eps);
        let mask = weights.coverage.map(|(road, off)| {
            (target.clone().narrow(1, road, 1) + target.clone().narrow(1, off, 1)).clamp(0.0, 1.0)
        });
        let mut recon = bce_per_channel(
            out.logits.clone(),
            target.clone(),
            &weights.pos_weight,
            mask.as_ref(),
        )
        .sum();
        if weights.iou > 0.0 {
            let p = probabilities(out.logits.clone());
            let miss = soft_iou_per_channel(p, target.clone(), mask.as_ref())
                .neg()
                .add_scalar(1.0);
            recon = recon + miss.sum().mul_scalar(weights.iou);
        }
        let kl = out
            .posterior
            .as_ref()
            .expect("training steps see the future")
            .kl(&out.prior)
            .mean();
        kl_sum += f64::from(kl.clone().into_scalar::<f32>());
        let step = recon + kl.mul_scalar(weights.beta);
        total = Some(match total {
            Some(t) => t + step,
            None => step,
        });
        model.push(&mut ctx, probabilities(out.logits));
    }
    let loss = total.expect("horizon >= 1").div_scalar(horizon as f64);
    (loss, kl_sum / horizon as f64)
}

/// The loss weights of `config`.
fn loss_weights(config: &WorldTrainConfig) -> LossWeights {
    LossWeights {
        beta: config.beta,
        pos_weight: pos_weights(config),
        iou: config.iou_weight,
        coverage: if config.compensate && config.masked_loss {
            coverage_channels(&config.case.channels())
        } else {
            None
        },
    }
}

fn pos_weights(config: &WorldTrainConfig) -> Vec<f32> {
    config
        .case
        .channels()
        .iter()
        .map(|c| config.pos_weight.get(c).copied().unwrap_or(1.0))
        .collect()
}

fn model_config(config: &WorldTrainConfig, ds: &WorldDataset) -> WorldModelConfig {
    WorldModelConfig {
        channels: config.case.channels(),
        size: ds.episodes.first().map_or(0, |e| e.shape[2]),
        meters_per_pixel: ds.manifest.frame.meters_per_pixel,
        context: config.context,
        width: config.width,
        latent: config.latent,
        persistence_logit: config.persistence_logit,
        transport: config.transport,
        motion_lag: config.motion_lag,
        velocity_anchor: config.velocity_anchor.then(|| {
            let meters_per_pixel = ds.manifest.frame.meters_per_pixel;
            let cv = ConstantVelocity::for_rate(config.case.stride() as f64 * DT, meters_per_pixel);
            let lag = cv.lag.min(config.context - 1);
            ConstantVelocity {
                lag,
                every: cv.every.min(lag),
                ..cv
            }
        }),
    }
}

/// Copies the weights of the trained model in `dir` into `model` (of architecture `mcfg`), after
/// checking that the two architectures match but for the velocity anchor (which has no weights).
fn init_from(
    model: &mut WorldModel,
    mcfg: &WorldModelConfig,
    dir: &Path,
    device: &Device,
) -> Result<()> {
    let (file, init) = WorldModelFile::load(dir, device)?;
    let comparable = WorldModelConfig {
        velocity_anchor: mcfg.velocity_anchor,
        ..file.model.clone()
    };
    if &comparable != mcfg {
        return Err(model_error(
            &dir.join("world.json"),
            format!(
                "`init`: this model's architecture ({:?}) does not match the run's ({mcfg:?})",
                file.model
            ),
        ));
    }
    let bytes = model_to_safetensors_tagged(&init, WORLD_MODEL_FORMAT)?;
    load_safetensors_into(model, bytes, &dir.join(&file.weights))
}

/// Mean validation loss per step over `windows` (posterior draws seeded by the window index).
fn validation_loss(
    model: &WorldModel,
    ds: &WorldDataset,
    windows: &[WorldWindow],
    spec: &WindowSpec,
    config: &WorldTrainConfig,
    device: &Device,
) -> f64 {
    let weights = loss_weights(config);
    let mut sum = 0.0;
    let mut n = 0usize;
    for (k, chunk) in windows.chunks(config.batch_size).enumerate() {
        let refs: Vec<&WorldWindow> = chunk.iter().collect();
        let frames = batch_frames(ds, &refs, spec, device);
        let mut rng = rng_for(config.seed ^ 0x5a17, 0, k as u64);
        let (loss, _) = unrolled_loss(model, &frames, spec.context, &weights, &mut rng);
        sum += f64::from(loss.into_scalar::<f32>()) * chunk.len() as f64;
        n += chunk.len();
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// An evenly spaced subset of at most `n` windows.
pub fn spread(windows: Vec<WorldWindow>, n: usize) -> Vec<WorldWindow> {
    if windows.len() <= n {
        return windows;
    }
    let step = windows.len() as f64 / n as f64;
    (0..n)
        .map(|k| windows[(k as f64 * step) as usize])
        .collect()
}

fn model_error(path: &Path, message: impl Into<String>) -> LearnError {
    LearnError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl RunConfig for WorldTrainConfig {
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

/// `checkpoint/state.json`: the loss sums since the last log are those of the training loss, its
/// KL part and the steps.
type State = StepState<WorldTrainConfig, LossLog, [f64; 3]>;

/// The world model's part of a training run ([`Trainer`]).
struct WorldTrainer<'a> {
    ds: &'a WorldDataset,
    out: &'a Path,
    config: &'a WorldTrainConfig,
    device: &'a Device,
    spec: WindowSpec,
    mcfg: WorldModelConfig,
    weights: LossWeights,
    train_w: Vec<WorldWindow>,
    val_w: Vec<WorldWindow>,
    /// Share of turning windows in the training split.
    turning: f64,
}

impl Trainer for WorldTrainer<'_> {
    type Model = WorldModel;
    type State = State;
    type Config = WorldTrainConfig;
    type Log = LossLog;
    type Pending = [f64; 3];
    type Progress = WorldProgress;
    type Report = WorldTrainReport;
    const FORMAT: &'static str = WORLD_MODEL_FORMAT;

    fn config(&self) -> &WorldTrainConfig {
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

    fn model(&self, fresh: bool) -> Result<WorldModel> {
        let mut model = WorldModel::new(&self.mcfg, self.device, self.config.seed)?;
        if let (true, Some(dir)) = (fresh, &self.config.init) {
            init_from(&mut model, &self.mcfg, dir, self.device)?;
        }
        Ok(model)
    }

    fn loss(
        &mut self,
        model: &WorldModel,
        step: usize,
        pending: &mut [f64; 3],
    ) -> Result<(Tensor<1>, f64)> {
        let mut rng = rng_for(self.config.seed, step, 0);
        let picks: Vec<&WorldWindow> = (0..self.config.batch_size)
            .map(|_| &self.train_w[rng.random_range(0..self.train_w.len())])
            .collect();
        let frames = batch_frames(self.ds, &picks, &self.spec, self.device);
        let (loss, kl) = unrolled_loss(model, &frames, self.spec.context, &self.weights, &mut rng);
        let value = f64::from(loss.clone().into_scalar::<f32>());
        pending[0] += value;
        pending[1] += kl;
        pending[2] += 1.0;
        Ok((loss, value))
    }

    fn progress(&self, done: usize, loss: f64) -> WorldProgress {
        WorldProgress {
            step: done,
            steps: self.config.steps,
            loss,
        }
    }

    fn validate(
        &mut self,
        model: &WorldModel,
        _stamp: usize,
        step: usize,
        pending: [f64; 3],
    ) -> Result<(LossLog, f64)> {
        let val = validation_loss(
            model,
            self.ds,
            &self.val_w,
            &self.spec,
            self.config,
            self.device,
        );
        let log = LossLog {
            step,
            train: pending[0] / pending[2],
            train_kl: pending[1] / pending[2],
            val,
        };
        Ok((log, val))
    }

    fn on_checkpoint(&self, best: &Best, history: &[LossLog]) -> Result<()> {
        write_model_dir(self.out, &self.mcfg, self.config, &self.spec, &best.bytes)?;
        plot_history(self.out, history)
    }

    fn report(self, finished: Finished<LossLog>) -> Result<WorldTrainReport> {
        let done = finished.steps_run * self.config.batch_size;
        Ok(WorldTrainReport {
            config: self.config.clone(),
            windows: [self.train_w.len(), self.val_w.len()],
            train_turning_share: self.turning,
            history: finished.history,
            best_step: finished.best.map_or(0, |b| b.stamp),
            windows_per_s: if finished.step_secs > 0.0 {
                done as f64 / finished.step_secs
            } else {
                0.0
            },
            seconds: finished.loop_secs,
        })
    }
}

/// Trains a world model on `ds` (loaded from `data_dir`) into `out` on `device` (an autodiff
/// device, see [`crate::training_device`]). With `resume`, continues `out/checkpoint`, which must
/// have been written with the same configuration (a larger `steps` extends the run).
pub fn train_world(
    ds: &WorldDataset,
    data_dir: &Path,
    out: &Path,
    config: &WorldTrainConfig,
    resume: bool,
    device: &Device,
    progress: &mut dyn FnMut(WorldProgress),
) -> Result<WorldTrainReport> {
    config.validate().map_err(|message| LearnError::Config {
        path: data_dir.to_path_buf(),
        message,
    })?;
    let spec = config.window_spec(ds, data_dir)?;
    let train_w = world_windows(ds, Split::Train, &spec);
    let val_w = spread(world_windows(ds, Split::Val, &spec), config.val_windows);
    if train_w.is_empty() {
        return Err(LearnError::Config {
            path: data_dir.to_path_buf(),
            message: format!(
                "no training windows of {} context + {} future frames at stride {} \
                 (episodes too short?)",
                spec.context, spec.horizon, spec.stride
            ),
        });
    }
    let mcfg = model_config(config, ds);
    batch_fits(config, &mcfg, crate::limits::machine_memory_bytes()).map_err(|message| {
        LearnError::Config {
            path: data_dir.to_path_buf(),
            message,
        }
    })?;
    let ckpt = Checkpointer::open(out, resume)?;
    let trainer = WorldTrainer {
        ds,
        out,
        config,
        device,
        turning: train_w.iter().filter(|w| w.turning).count() as f64 / train_w.len() as f64,
        mcfg,
        weights: loss_weights(config),
        spec,
        train_w,
        val_w,
    };
    learner::fit(trainer, out, &ckpt, progress)
}

/// `Err` when a training batch of `config` at the dataset's frame size (`mcfg`) cannot fit in
/// `memory`: each of the batch's `B × (N + T)` frames holds at least
/// [`WorldModelConfig::frame_activation_bytes`] for the backward pass.
pub(crate) fn batch_fits(
    config: &WorldTrainConfig,
    mcfg: &WorldModelConfig,
    memory: u64,
) -> std::result::Result<(), String> {
    let frames = config.context + config.horizon;
    crate::limits::fits_in(
        &format!(
            "a batch of {} windows of {frames} frames of {}² px at width {}",
            config.batch_size, mcfg.size, config.width
        ),
        mcfg.frame_activation_bytes().and_then(|b| {
            b.checked_mul(frames as u64)?
                .checked_mul(config.batch_size as u64)
        }),
        memory,
    )
}

/// Writes a model directory (`world.json` naming `world.safetensors` = `best`) into `out`.
pub(crate) fn write_model_dir(
    out: &Path,
    mcfg: &WorldModelConfig,
    config: &WorldTrainConfig,
    spec: &WindowSpec,
    best: &[u8],
) -> Result<()> {
    let weights = "world.safetensors".to_string();
    write_atomic(&out.join(&weights), best)?;
    let file = WorldModelFile {
        format: WORLD_MODEL_FORMAT.into(),
        channel_table: crate::channels::current_channel_table(),
        model: mcfg.clone(),
        stride: spec.stride,
        compensate: spec.compensate,
        train: config.clone(),
        weights,
        weights_fnv1a: fnv1a(best),
    };
    write_json_atomic(&out.join("world.json"), &file)
}

fn plot_history(out: &Path, history: &[LossLog]) -> Result<()> {
    let train: Vec<(f64, f64)> = history.iter().map(|h| (h.step as f64, h.train)).collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter(|h| h.val.is_finite())
        .map(|h| (h.step as f64, h.val))
        .collect();
    crate::plot::plot_curves(
        &out.join("loss.png"),
        "World model: loss per unrolled step (BCE + β·KL)",
        "loss",
        &[("train", train), ("validation", val)],
    )
}

#[cfg(test)]
mod tests;
