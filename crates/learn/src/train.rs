//! Fitting the ego model: Adam on the unrolled L1 loss of thesis eq. 4.13–4.17.
//!
//! For every window of `horizon` transitions (sliding, stride 1, over the training episodes) the
//! model is unrolled from the window's first true state under the recorded actions, and
//! `J = Σ_t |x_t − x̂_t| + |y_t − ŷ_t| + |cos ψ_t − cos ψ̂_t| + |sin ψ_t − sin ψ̂_t|` is summed over
//! the horizon (eq. 4.17); a batch's loss is the mean of `J` over its windows. After every epoch
//! the validation split's mean `J` is measured; the model with the lowest validation loss is the
//! result (the last epoch's when there is no validation split).
//!
//! With `residual = true` the fitted model is the bicycle plus the MLP correction of
//! [`crate::residual`], trained jointly from `init`.
//!
//! Output directory (everything written atomically):
//! - `ego.json` — the fitted [`KinematicBicycle`] (what planners load; `tarmac-cost`'s serde form),
//!   or `ego_residual.json` — the [`ResidualBicycle`];
//! - `ego.safetensors` / `ego_residual.safetensors` — the same parameters through burn's store
//!   (bicycle tensors `l_r`, `wheelbase`, `accel_gain`, `steer_gain`, each `float32 [1]`);
//! - `training.json` — [`TrainReport`]: configuration, per-epoch losses, throughput;
//! - `checkpoint/` — the state after the last finished epoch: `state.json` naming
//!   `model-eNNNN.safetensors`, `optim-eNNNN.bpk` (Adam's moments, burn's burnpack) and the best
//!   model so far, with their checksums. `--resume` continues from it and reproduces the
//!   uninterrupted run exactly, because each epoch's shuffle is seeded by `(seed, epoch)` alone.

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use tarmac_cost::ego::KinematicBicycle;

use crate::atomic::{read_json, write_atomic, write_json_atomic};
use crate::checkpoint::{
    Best, CheckpointFiles, Checkpointer, RunConfig, RunState, Stamp, StateFile,
};
use crate::data::{Dataset, Split, Window, windows};
use crate::error::{LearnError, Result};
use crate::learner::{self, Finished, Schedule, Trainer};
use crate::model::{BurnBicycle, BurnEgo};
use crate::residual::{BurnResidualBicycle, MlpWeights, ResidualBicycle};

/// Training hyper-parameters (`--config FILE.toml`; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training windows.
    pub epochs: usize,
    /// Windows per Adam step.
    pub batch_size: usize,
    /// Adam's learning rate (the bicycle's parameters are in physical units, so this is roughly
    /// the largest change per step in metres / m·s⁻² / rad).
    pub learning_rate: f64,
    /// Unroll length of the loss (thesis: 10 steps).
    pub horizon: usize,
    /// Seed of the per-epoch shuffles (and of the residual MLP's initial weights).
    pub seed: u64,
    /// Fit the bicycle plus a residual MLP ([`crate::residual`]) instead of the bicycle alone.
    pub residual: bool,
    /// Initial bicycle parameters (the `tarmac-cost` defaults unless given).
    pub init: KinematicBicycle,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 40,
            batch_size: 128,
            learning_rate: 0.02,
            horizon: 10,
            seed: 0,
            residual: false,
            init: KinematicBicycle::default(),
        }
    }
}

impl TrainConfig {
    /// Reads a TOML configuration, naming the file, line and column on error, and checks ranges.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        crate::atomic::read_toml_config(path, Self::validate)
    }

    /// Checks that the settings can train.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.epochs == 0 || self.batch_size == 0 || self.horizon == 0 {
            return Err("epochs, batch_size and horizon must be positive".into());
        }
        use crate::limits::*;
        at_most("batch_size", self.batch_size, MAX_BATCH_SIZE)?;
        at_most("horizon", self.horizon, MAX_HORIZON)?;
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(format!(
                "learning_rate must be positive, got {}",
                self.learning_rate
            ));
        }
        self.init.validate().map_err(|e| format!("init: {e}"))
    }
}

/// Losses of one finished epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Mean training loss `J` (eq. 4.17) over the epoch's batches.
    pub train_loss: f64,
    /// Mean validation loss `J` at the end of the epoch (0 without validation windows).
    pub val_loss: f64,
    /// Bicycle parameters at the end of the epoch.
    pub params: KinematicBicycle,
}

/// Progress of a running fit, for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Current epoch, from 1.
    pub epoch: usize,
    /// Total epochs.
    pub epochs: usize,
    /// Batches done in this epoch.
    pub batch: usize,
    /// Batches per epoch.
    pub batches: usize,
    /// Loss of the last batch.
    pub loss: f64,
}

/// What a finished fit reports (`training.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// The configuration used.
    pub config: TrainConfig,
    /// Dataset directory.
    pub data: PathBuf,
    /// Training windows per epoch.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
    /// Per-epoch losses (all epochs, including those before a resume).
    pub history: Vec<EpochLog>,
    /// Bicycle parameters of the selected model (lowest validation loss).
    pub best: KinematicBicycle,
    /// Epoch of the selected model.
    pub best_epoch: usize,
    /// The file the selected model was written to (`ego.json` or `ego_residual.json`).
    pub model_file: PathBuf,
    /// Training windows per second in this process's epochs (one window = `horizon` transitions).
    pub windows_per_s: f64,
}

/// The checkpoint's `state.json` (the ego trainer's epoch-stamped layout).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct CheckpointState {
    config: TrainConfig,
    epochs_done: usize,
    model_file: String,
    model_fnv1a: String,
    optim_file: String,
    optim_fnv1a: String,
    best_epoch: usize,
    best_file: String,
    best_fnv1a: String,
    history: Vec<EpochLog>,
}

impl RunConfig for TrainConfig {
    const LENGTH: &'static str = "epochs";
    fn length(&self) -> usize {
        self.epochs
    }
    fn with_length(&self, n: usize) -> Self {
        Self {
            epochs: n,
            ..self.clone()
        }
    }
}

impl StateFile for CheckpointState {
    type Config = TrainConfig;
    type Log = EpochLog;
    /// The epoch's loss sum, zero at every checkpoint (one per epoch), so not stored.
    type Pending = f64;
    const STAMP: Stamp = Stamp::Epoch;

    fn pack(state: RunState<TrainConfig, EpochLog, f64>, files: CheckpointFiles) -> Self {
        Self {
            config: state.config,
            epochs_done: state.done,
            model_file: files.model_file,
            model_fnv1a: files.model_fnv1a,
            optim_file: files.optim_file,
            optim_fnv1a: files.optim_fnv1a,
            best_epoch: files.best_step,
            best_file: files.best_file,
            best_fnv1a: files.best_fnv1a,
            history: state.history,
        }
    }

    fn unpack(
        self,
        path: &Path,
    ) -> Result<(RunState<TrainConfig, EpochLog, f64>, CheckpointFiles)> {
        if self.history.len() != self.epochs_done {
            return Err(model_error(
                path,
                format!(
                    "the checkpoint has {} epochs but {} logged",
                    self.epochs_done,
                    self.history.len()
                ),
            ));
        }
        // Not stored: the best epoch's logged loss (the selection compares with the log).
        let best_val = self
            .best_epoch
            .checked_sub(1)
            .and_then(|i| self.history.get(i))
            .map_or(f64::NAN, |h| h.val_loss);
        let files = CheckpointFiles {
            model_file: self.model_file,
            model_fnv1a: self.model_fnv1a,
            optim_file: self.optim_file,
            optim_fnv1a: self.optim_fnv1a,
            best_step: self.best_epoch,
            best_val,
            best_file: self.best_file,
            best_fnv1a: self.best_fnv1a,
        };
        let state = RunState {
            config: self.config,
            done: self.epochs_done,
            history: self.history,
            pending: 0.0,
        };
        Ok((state, files))
    }
}

/// 64-bit FNV-1a, hex: detects a truncated or corrupted checkpoint file before burn decodes it.
pub(crate) fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The safetensors format tag of ego models.
pub const EGO_FORMAT: &str = "tarmac.ego.v1";

/// Serialises a model's parameters as safetensors bytes (format tag [`EGO_FORMAT`]).
pub fn model_to_safetensors<M: Module>(model: &M) -> Result<Vec<u8>> {
    model_to_safetensors_tagged(model, EGO_FORMAT)
}

/// Serialises a model's parameters as safetensors bytes with `format` in the file's metadata.
pub fn model_to_safetensors_tagged<M: Module>(model: &M, format: &str) -> Result<Vec<u8>> {
    let err = |e: String| LearnError::Model {
        path: PathBuf::from("<memory>"),
        message: e,
    };
    let mut store = SafetensorsStore::from_bytes(None).metadata("format", format);
    model
        .save_into(&mut store)
        .map_err(|e| err(e.to_string()))?;
    store.get_bytes().map_err(|e| err(e.to_string()))
}

/// Loads parameters from safetensors `bytes` (read from `path`) into `model`, requiring every
/// tensor the model has.
pub fn load_safetensors_into<M: Module>(model: &mut M, bytes: Vec<u8>, path: &Path) -> Result<()> {
    let bad = |message: String| LearnError::Model {
        path: path.to_path_buf(),
        message,
    };
    check_finite_safetensors(&bytes).map_err(bad)?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes));
    let applied = model
        .load_from(&mut store)
        .map_err(|e| bad(e.to_string()))?;
    if !applied.missing.is_empty() || !applied.errors.is_empty() {
        return Err(bad(format!(
            "missing tensors {:?}, errors {:?}",
            applied.missing.iter().map(|m| &m.0).collect::<Vec<_>>(),
            applied.errors
        )));
    }
    Ok(())
}

/// `Err` naming the first tensor and element of a safetensors file that is NaN or infinite: a
/// checksum proves the weights are the ones written, not that training wrote numbers, and a NaN
/// weight would otherwise evaluate quietly (to an IoU of 0, a policy that does nothing).
pub fn check_finite_safetensors(bytes: &[u8]) -> std::result::Result<(), String> {
    use safetensors::Dtype;
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| e.to_string())?;
    for (name, view) in st.tensors() {
        let data = view.data();
        let bad = match view.dtype() {
            Dtype::F32 => data
                .chunks_exact(4)
                .position(|b| !f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite()),
            Dtype::F64 => data.chunks_exact(8).position(|b| {
                !f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]).is_finite()
            }),
            // Exponent bits all set: infinite or NaN.
            Dtype::F16 => data
                .chunks_exact(2)
                .position(|b| u16::from_le_bytes([b[0], b[1]]) & 0x7c00 == 0x7c00),
            Dtype::BF16 => data
                .chunks_exact(2)
                .position(|b| u16::from_le_bytes([b[0], b[1]]) & 0x7f80 == 0x7f80),
            _ => None,
        };
        if let Some(k) = bad {
            return Err(format!(
                "tensor `{name}` element {k} is not a finite number (NaN or infinite weights)"
            ));
        }
    }
    Ok(())
}

/// A model file that [`load_model_file`] read: the bicycle, or the bicycle with a residual.
#[derive(Debug, Clone, PartialEq)]
pub enum LoadedModel {
    /// `ego.json` / `ego.safetensors`.
    Bicycle(KinematicBicycle),
    /// `ego_residual.json` / `ego_residual.safetensors`.
    Residual(ResidualBicycle),
}

fn model_error(path: &Path, message: String) -> LearnError {
    LearnError::Model {
        path: path.to_path_buf(),
        message,
    }
}

/// Reads a model file: `.json` (a [`KinematicBicycle`] or a [`ResidualBicycle`]) or
/// `.safetensors` (a bicycle, or a residual model when the name contains `residual`); checks the
/// values.
pub fn load_model_file(path: &Path) -> Result<LoadedModel> {
    let is_st = path.extension().is_some_and(|e| e == "safetensors");
    let residual_name = path
        .file_name()
        .is_some_and(|n| n.to_string_lossy().contains("residual"));
    let loaded = if is_st {
        let bytes = tarmac_fs::read_limited(path, tarmac_fs::MAX_INPUT_BYTES)
            .map_err(|e| LearnError::io(path, e))?;
        let device = Device::flex();
        if residual_name {
            let init = ResidualBicycle {
                bicycle: KinematicBicycle::default(),
                residual: MlpWeights::init(0),
            };
            let mut m = BurnResidualBicycle::new(&init, &device);
            load_safetensors_into(&mut m, bytes, path)?;
            LoadedModel::Residual(m.to_plain(crate::DT))
        } else {
            let mut m = BurnBicycle::new(&KinematicBicycle::default(), &device);
            load_safetensors_into(&mut m, bytes, path)?;
            LoadedModel::Bicycle(m.to_plain(crate::DT))
        }
    } else {
        let value: serde_json::Value = read_json(path)?;
        let parsed = if value.get("residual").is_some() {
            serde_json::from_value(value).map(LoadedModel::Residual)
        } else {
            serde_json::from_value(value).map(LoadedModel::Bicycle)
        };
        parsed.map_err(|source| LearnError::Json {
            path: path.to_path_buf(),
            cause: source,
        })?
    };
    let (bicycle, mlp_ok) = match &loaded {
        LoadedModel::Bicycle(b) => (b, true),
        LoadedModel::Residual(r) => (&r.bicycle, r.residual.is_valid()),
    };
    bicycle
        .validate()
        .map_err(|e| model_error(path, e.to_string()))?;
    if !mlp_ok {
        return Err(model_error(
            path,
            "residual MLP weights have wrong sizes or non-finite values".into(),
        ));
    }
    Ok(loaded)
}

/// Writes `model` as `ego.json` + `ego.safetensors` into `dir` (atomically).
pub fn save_model(dir: &Path, model: &KinematicBicycle) -> Result<()> {
    write_json_atomic(&dir.join("ego.json"), model)?;
    let burn = BurnBicycle::new(model, &Device::flex());
    write_atomic(&dir.join("ego.safetensors"), &model_to_safetensors(&burn)?)
}

/// Writes a residual model as `ego_residual.json` + `ego_residual.safetensors` into `dir`.
pub fn save_residual_model(dir: &Path, model: &ResidualBicycle) -> Result<()> {
    write_json_atomic(&dir.join("ego_residual.json"), model)?;
    let burn = BurnResidualBicycle::new(model, &Device::flex());
    write_atomic(
        &dir.join("ego_residual.safetensors"),
        &model_to_safetensors(&burn)?,
    )
}

/// What the trainer needs from a model kind beyond [`BurnEgo`].
trait Fittable: BurnEgo {
    /// The initial model of `config` on `device`.
    fn initial(config: &TrainConfig, device: &Device) -> Self;
    /// Whether the parameters are still usable (finite, positive wheelbase, ...).
    fn check(&self, dt: f64) -> std::result::Result<(), String>;
    /// Writes the output model files into `dir`; returns the JSON file's path.
    fn save(&self, dir: &Path, dt: f64) -> Result<PathBuf>;
}

impl Fittable for BurnBicycle {
    fn initial(config: &TrainConfig, device: &Device) -> Self {
        BurnBicycle::new(&config.init, device)
    }
    fn check(&self, dt: f64) -> std::result::Result<(), String> {
        self.to_plain(dt).validate().map_err(|e| e.to_string())
    }
    fn save(&self, dir: &Path, dt: f64) -> Result<PathBuf> {
        save_model(dir, &self.to_plain(dt))?;
        Ok(dir.join("ego.json"))
    }
}

impl Fittable for BurnResidualBicycle {
    fn initial(config: &TrainConfig, device: &Device) -> Self {
        let init = ResidualBicycle {
            bicycle: config.init,
            residual: MlpWeights::init(config.seed),
        };
        BurnResidualBicycle::new(&init, device)
    }
    fn check(&self, dt: f64) -> std::result::Result<(), String> {
        let plain = self.to_plain(dt);
        plain.bicycle.validate().map_err(|e| e.to_string())?;
        if plain.residual.is_valid() {
            Ok(())
        } else {
            Err("residual weights became non-finite".into())
        }
    }
    fn save(&self, dir: &Path, dt: f64) -> Result<PathBuf> {
        save_residual_model(dir, &self.to_plain(dt))?;
        Ok(dir.join("ego_residual.json"))
    }
}

/// A batch as tensors: start `[B, 4]`, past actions `[B, K, 2]`, actions `[B, T, 2]`, targets
/// `[B, T, 4]`.
struct Batch {
    start: Tensor<2>,
    past: Tensor<3>,
    actions: Tensor<3>,
    targets: Tensor<3>,
}

impl Batch {
    /// Mean `J` of `model` on the batch.
    fn loss<M: BurnEgo>(self, model: &M, dt: f64) -> Tensor<1> {
        unrolled_l1(
            model.unroll(self.start, self.past, self.actions, dt),
            self.targets,
        )
    }
}

/// Packs windows `idx` into a [`Batch`].
fn batch_tensors(ws: &[Window], idx: &[usize], device: &Device) -> Batch {
    let b = idx.len();
    let t = ws[idx[0]].actions.len();
    let k = ws[idx[0]].past.len();
    let mut p = Vec::with_capacity(b * k * 2);
    let mut s = Vec::with_capacity(b * 4);
    let mut a = Vec::with_capacity(b * t * 2);
    let mut y = Vec::with_capacity(b * t * 4);
    for &i in idx {
        let w = &ws[i];
        s.extend(w.start.iter().map(|&v| v as f32));
        p.extend(w.past.iter().flatten().map(|&v| v as f32));
        a.extend(w.actions.iter().flatten().map(|&v| v as f32));
        y.extend(w.targets.iter().flatten().map(|&v| v as f32));
    }
    Batch {
        start: Tensor::from_data(TensorData::new(s, [b, 4]), device),
        past: Tensor::from_data(TensorData::new(p, [b, k, 2]), device),
        actions: Tensor::from_data(TensorData::new(a, [b, t, 2]), device),
        targets: Tensor::from_data(TensorData::new(y, [b, t, 4]), device),
    }
}

/// Mean over the batch of `J` (eq. 4.13–4.17) for predictions and targets `[B, T, 4]`.
fn unrolled_l1(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let [b, _, _] = pred.dims();
    let part = |t: &Tensor<3>, i| t.clone().narrow(2, i, 1);
    let dx = (part(&pred, 0) - part(&target, 0)).abs();
    let dy = (part(&pred, 1) - part(&target, 1)).abs();
    let (yp, yt) = (part(&pred, 2), part(&target, 2));
    let dc = (yp.clone().cos() - yt.clone().cos()).abs();
    let ds = (yp.sin() - yt.sin()).abs();
    (dx + dy + dc + ds).sum().div_scalar(b as f64)
}

/// Mean `J` over `ws` without gradients (batched).
fn mean_loss<M: BurnEgo>(model: &M, ws: &[Window], dt: f64, device: &Device) -> f64 {
    if ws.is_empty() {
        return 0.0;
    }
    let idx: Vec<usize> = (0..ws.len()).collect();
    let mut total = 0.0;
    for chunk in idx.chunks(4096) {
        let l = batch_tensors(ws, chunk, device)
            .loss(model, dt)
            .into_scalar::<f32>();
        total += f64::from(l) * chunk.len() as f64;
    }
    total / ws.len() as f64
}

/// The ego model's part of a training run ([`Trainer`]): windows of `horizon` transitions,
/// shuffled per epoch by `(seed, epoch)`, one Adam step per batch, validation every epoch.
struct EgoTrainer<'a, M: Fittable> {
    config: &'a TrainConfig,
    data: &'a Dataset,
    out: &'a Path,
    device: Device,
    dt: f64,
    train_w: Vec<Window>,
    val_w: Vec<Window>,
    /// Batches per epoch.
    batches: usize,
    /// The window order of the epoch in progress: epoch and shuffled indices.
    order: Option<(usize, Vec<usize>)>,
    /// Training windows of this process's steps.
    windows_done: usize,
    model: PhantomData<M>,
}

impl<M: Fittable> Trainer for EgoTrainer<'_, M> {
    type Model = M;
    type State = CheckpointState;
    type Config = TrainConfig;
    type Log = EpochLog;
    type Pending = f64;
    type Progress = Progress;
    type Report = TrainReport;
    const FORMAT: &'static str = EGO_FORMAT;

    fn config(&self) -> &TrainConfig {
        self.config
    }

    fn schedule(&self) -> Schedule {
        Schedule {
            steps: self.config.epochs * self.batches,
            val_every: self.batches,
            unit: self.batches,
            learning_rate: self.config.learning_rate,
        }
    }

    fn model(&self, _fresh: bool) -> Result<M> {
        Ok(M::initial(self.config, &self.device))
    }

    fn loss(&mut self, model: &M, step: usize, pending: &mut f64) -> Result<(Tensor<1>, f64)> {
        let (epoch, batch) = (step / self.batches + 1, step % self.batches);
        if self.order.as_ref().is_none_or(|(e, _)| *e != epoch) {
            let mut order: Vec<usize> = (0..self.train_w.len()).collect();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                self.config.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch as u64,
            );
            order.shuffle(&mut rng);
            self.order = Some((epoch, order));
        }
        let (_, order) = self.order.as_ref().expect("set above");
        let idx = order
            .chunks(self.config.batch_size)
            .nth(batch)
            .expect("a batch of the epoch");
        let loss = batch_tensors(&self.train_w, idx, &self.device).loss(model, self.dt);
        let value = f64::from(loss.clone().into_scalar::<f32>());
        *pending += value * idx.len() as f64;
        self.windows_done += idx.len();
        Ok((loss, value))
    }

    fn progress(&self, done: usize, loss: f64) -> Progress {
        Progress {
            epoch: (done - 1) / self.batches + 1,
            epochs: self.config.epochs,
            batch: (done - 1) % self.batches + 1,
            batches: self.batches,
            loss,
        }
    }

    fn validate(
        &mut self,
        model: &M,
        epoch: usize,
        step: usize,
        pending: f64,
    ) -> Result<(EpochLog, f64)> {
        model
            .check(self.dt)
            .map_err(|message| LearnError::Diverged { step, message })?;
        // On the training device; the graph this builds is dropped unused.
        let val_loss = mean_loss(model, &self.val_w, self.dt, &self.device);
        let log = EpochLog {
            epoch,
            train_loss: pending / self.train_w.len() as f64,
            val_loss,
            params: model.bicycle().to_plain(self.dt),
        };
        Ok((log, val_loss))
    }

    /// Lower than every validation loss logged so far (every epoch, without validation windows).
    fn improves(&self, val: f64, _best: &Best, history: &[EpochLog]) -> bool {
        match history.iter().map(|h| h.val_loss).reduce(f64::min) {
            None => true,
            Some(lowest) => self.val_w.is_empty() || val < lowest,
        }
    }

    fn report(self, finished: Finished<EpochLog>) -> Result<TrainReport> {
        let Some(best_run) = finished.best else {
            return Err(LearnError::Dataset {
                path: self.data.dir.clone(),
                message: "no epoch was trained".into(),
            });
        };
        let mut best = M::initial(self.config, &Device::flex());
        let state_path = self.out.join("checkpoint").join("state.json");
        load_safetensors_into(&mut best, best_run.bytes, &state_path)?;
        let model_file = best.save(self.out, self.dt)?;
        let elapsed = finished.loop_secs;
        Ok(TrainReport {
            config: self.config.clone(),
            data: self.data.dir.clone(),
            train_windows: self.train_w.len(),
            val_windows: self.val_w.len(),
            history: finished.history,
            best: best.bicycle().to_plain(self.dt),
            best_epoch: best_run.stamp,
            model_file,
            windows_per_s: if elapsed > 0.0 {
                self.windows_done as f64 / elapsed
            } else {
                0.0
            },
        })
    }
}

/// Fits the ego model (the bicycle, or bicycle + residual with `config.residual`) on `data`'s
/// training split on the CPU (`flex`), writing results and checkpoints under `out`.
///
/// With `resume`, continues from `out/checkpoint` (which must exist and match `config`, except
/// for a larger `epochs`); `progress` is called after every batch.
pub fn train(
    data: &Dataset,
    out: &Path,
    config: &TrainConfig,
    resume: bool,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport> {
    train_on(
        &Device::flex().autodiff(),
        data,
        out,
        config,
        resume,
        progress,
    )
}

/// [`train`] on a given autodiff `device` (see [`crate::training_device`]).
pub fn train_on(
    device: &Device,
    data: &Dataset,
    out: &Path,
    config: &TrainConfig,
    resume: bool,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport> {
    if config.residual {
        fit::<BurnResidualBicycle>(device, data, out, config, resume, progress)
    } else {
        fit::<BurnBicycle>(device, data, out, config, resume, progress)
    }
}

fn fit<M: Fittable>(
    device: &Device,
    data: &Dataset,
    out: &Path,
    config: &TrainConfig,
    resume: bool,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport> {
    config.validate().map_err(|message| LearnError::Config {
        path: PathBuf::from("<config>"),
        message,
    })?;
    let train_w = windows(&data.split(Split::Train), config.horizon);
    let val_w = windows(&data.split(Split::Val), config.horizon);
    if train_w.is_empty() {
        return Err(LearnError::Dataset {
            path: data.dir.clone(),
            message: format!(
                "no training window of {} transitions (episodes too short or no train split)",
                config.horizon
            ),
        });
    }
    let ckpt = Checkpointer::open(out, resume)?;
    let trainer = EgoTrainer::<M> {
        config,
        data,
        out,
        device: device.clone(),
        dt: data.manifest.dt,
        batches: train_w.len().div_ceil(config.batch_size),
        train_w,
        val_w,
        order: None,
        windows_done: 0,
        model: PhantomData,
    };
    learner::fit(trainer, out, &ckpt, progress)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::{CollectConfig, EgoTruth, TruthStep, collect};
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;
    use tarmac_cost::ego::EgoModel;
    use tarmac_sim::Control;

    /// A truth that *is* a kinematic bicycle with known parameters.
    struct KinematicTruth {
        model: KinematicBicycle,
        state: [f64; 4],
    }

    impl EgoTruth for KinematicTruth {
        fn town(&self) -> String {
            "kinematic".into()
        }
        fn reset(&mut self, rng: &mut ChaCha8Rng) -> crate::Result<[f64; 4]> {
            self.state = [
                rng.random_range(-50.0..50.0),
                rng.random_range(-50.0..50.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(0.0..10.0),
            ];
            Ok(self.state)
        }
        fn step(&mut self, c: Control) -> TruthStep {
            let acc = if c.brake > 0.0 { -c.brake } else { c.throttle };
            self.state = self.model.step(&self.state, &[acc, c.steer]);
            TruthStep {
                state: self.state,
                collided: false,
                done: false,
            }
        }
        fn describe(&self) -> serde_json::Value {
            serde_json::json!({ "model": "kinematic", "params": self.model })
        }
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tarmac-train-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    const KNOWN: KinematicBicycle = KinematicBicycle {
        l_r: 1.2,
        wheelbase: 2.6,
        accel_gain: 3.5,
        steer_gain: 0.8,
        dt: 0.05,
    };

    fn kinematic_set(dir: &Path, episodes: usize) -> Dataset {
        let mut truth = KinematicTruth {
            model: KNOWN,
            state: [0.0; 4],
        };
        let cfg = CollectConfig {
            episodes,
            seed: 3,
            max_steps: 80,
            ..CollectConfig::default()
        };
        collect(&mut truth, &cfg, dir, &mut |_, _| {}).unwrap();
        Dataset::load(dir).unwrap()
    }

    /// Data generated by a kinematic bicycle with known θ: fitting from the (different) defaults
    /// recovers θ and predicts the held-out episodes almost exactly.
    #[test]
    fn fitting_recovers_known_parameters() {
        let dir = tmpdir("recover");
        let data = kinematic_set(&dir.join("data"), 12);
        let config = TrainConfig {
            epochs: 60,
            batch_size: 64,
            learning_rate: 0.02,
            ..TrainConfig::default()
        };
        let report = train(&data, &dir.join("out"), &config, false, &mut |_| {}).unwrap();
        let got = report.best;
        for (name, g, want) in [
            ("l_r", got.l_r, KNOWN.l_r),
            ("wheelbase", got.wheelbase, KNOWN.wheelbase),
            ("accel_gain", got.accel_gain, KNOWN.accel_gain),
            ("steer_gain", got.steer_gain, KNOWN.steer_gain),
        ] {
            assert!(
                (g - want).abs() < 0.03 * want,
                "{name}: fitted {g}, true {want} (all: {got:?})"
            );
        }
        let eval = crate::eval::evaluate(&got, &data, 10);
        assert!(
            eval.location_mae_m < 0.005,
            "test MAE {}",
            eval.location_mae_m
        );
        assert!(dir.join("out/ego.json").is_file() && dir.join("out/ego.safetensors").is_file());
        let LoadedModel::Bicycle(loaded) =
            load_model_file(&dir.join("out/ego.safetensors")).unwrap()
        else {
            panic!("a bicycle file loads as a bicycle");
        };
        assert!((loaded.wheelbase - got.wheelbase).abs() < 1e-5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Training stopped after 2 epochs and resumed to 4 gives the same parameters and losses as 4
    /// epochs in one go (Adam's moments and the shuffles are restored exactly), bit for bit in
    /// every output file, for the bicycle and for the residual model.
    #[test]
    fn resume_continues_without_loss() {
        let dir = tmpdir("resume");
        let data = kinematic_set(&dir.join("data"), 6);
        let config = TrainConfig {
            epochs: 4,
            batch_size: 32,
            ..TrainConfig::default()
        };
        let straight = train(&data, &dir.join("a"), &config, false, &mut |_| {}).unwrap();
        let half = TrainConfig {
            epochs: 2,
            ..config.clone()
        };
        train(&data, &dir.join("b"), &half, false, &mut |_| {}).unwrap();
        let resumed = train(&data, &dir.join("b"), &config, true, &mut |_| {}).unwrap();
        assert_eq!(resumed.history.len(), 4);
        for (a, b) in straight.history.iter().zip(&resumed.history) {
            assert!((a.train_loss - b.train_loss).abs() < 1e-6, "{a:?} vs {b:?}");
            for (p, q) in a.params.params().iter().zip(b.params.params()) {
                assert!((p - q).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
        crate::fingerprint::assert_same_run("ego", &dir.join("a"), &dir.join("b"));
        let residual = TrainConfig {
            residual: true,
            ..config.clone()
        };
        train(&data, &dir.join("ra"), &residual, false, &mut |_| {}).unwrap();
        let first = TrainConfig {
            epochs: 2,
            ..residual.clone()
        };
        train(&data, &dir.join("rb"), &first, false, &mut |_| {}).unwrap();
        train(&data, &dir.join("rb"), &residual, true, &mut |_| {}).unwrap();
        crate::fingerprint::assert_same_run("ego-residual", &dir.join("ra"), &dir.join("rb"));
        // A corrupted checkpoint is refused with its file named.
        let optim = std::fs::read_dir(dir.join("b/checkpoint"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "bpk"))
            .unwrap();
        let mut bytes = std::fs::read(&optim).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&optim, bytes).unwrap();
        let err = train(&data, &dir.join("b"), &config, true, &mut |_| {}).unwrap_err();
        assert!(err.to_string().contains(".bpk"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_config_names_the_file() {
        let dir = tmpdir("config");
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("train.toml");
        std::fs::write(&p, "epochs = \"many\"\n").unwrap();
        let err = TrainConfig::from_toml_file(&p).unwrap_err().to_string();
        assert!(err.contains("train.toml"), "{err}");
        std::fs::write(&p, "learning_rate = -1.0\n").unwrap();
        assert!(TrainConfig::from_toml_file(&p).is_err());
        std::fs::write(&p, "epochs = 3\n[init]\nwheelbase = 2.7\n").unwrap();
        let c = TrainConfig::from_toml_file(&p).unwrap();
        assert_eq!((c.epochs, c.init.wheelbase, c.init.l_r), (3, 2.7, 1.45));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
