//! Fitting the ego model: Adam on the unrolled L1 loss of thesis eq. 4.13–4.17.
//!
//! For every window of `horizon` transitions (sliding, stride 1, over the training episodes) the
//! model is unrolled from the window's first true state under the recorded actions, and
//! `J = Σ_t |x_t − x̂_t| + |y_t − ŷ_t| + |cos ψ_t − cos ψ̂_t| + |sin ψ_t − sin ψ̂_t|` is summed over
//! the horizon (eq. 4.17); a batch's loss is the mean of `J` over its windows. After every epoch
//! the validation split's mean `J` is measured; the parameters with the lowest validation loss are
//! the result.
//!
//! Output directory (everything written atomically):
//! - `ego.json` — the fitted [`KinematicBicycle`] (what planners load; `tarmac-cost`'s serde form);
//! - `ego.safetensors` — the same parameters through burn's store (tensors `l_r`, `wheelbase`,
//!   `accel_gain`, `steer_gain`, each `float32 [1]`);
//! - `training.json` — [`TrainReport`]: configuration, per-epoch losses, throughput;
//! - `checkpoint/` — the state after the last finished epoch: `state.json` naming
//!   `model-eNNNN.safetensors` and `optim-eNNNN.bpk` (Adam's moments, burn's burnpack) with
//!   their checksums. `--resume` continues from it and reproduces the uninterrupted run
//!   exactly, because each epoch's shuffle is seeded by `(seed, epoch)` alone.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use tarmac_cost::ego::KinematicBicycle;

use crate::atomic::{read_json, write_atomic, write_json_atomic};
use crate::data::{Dataset, Split, Window, windows};
use crate::error::{LearnError, Result};
use crate::model::BurnBicycle;

/// Training hyper-parameters (`--config FILE.toml`; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training windows.
    pub epochs: usize,
    /// Windows per Adam step.
    pub batch_size: usize,
    /// Adam's learning rate (parameters are in physical units, so this is roughly the largest
    /// change per step in metres / m·s⁻² / rad).
    pub learning_rate: f64,
    /// Unroll length of the loss (thesis: 10 steps).
    pub horizon: usize,
    /// Seed of the per-epoch shuffles.
    pub seed: u64,
    /// Initial parameters (the `tarmac-cost` defaults unless given).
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
            init: KinematicBicycle::default(),
        }
    }
}

impl TrainConfig {
    /// Reads a TOML configuration, naming the file, line and column on error, and checks ranges.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
        let config: Self = toml::from_str(&text).map_err(|e| LearnError::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        config.validate().map_err(|message| LearnError::Config {
            path: path.to_path_buf(),
            message,
        })?;
        Ok(config)
    }

    /// Checks that the settings can train.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.epochs == 0 || self.batch_size == 0 || self.horizon == 0 {
            return Err("epochs, batch_size and horizon must be positive".into());
        }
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
    /// Mean validation loss `J` at the end of the epoch (NaN-free; 0 windows gives 0).
    pub val_loss: f64,
    /// Parameters at the end of the epoch.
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
    /// The selected parameters (lowest validation loss).
    pub best: KinematicBicycle,
    /// Epoch of the selected parameters.
    pub best_epoch: usize,
    /// Training windows per second in this process's epochs (one window = `horizon` transitions).
    pub windows_per_s: f64,
}

/// The checkpoint's `state.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct CheckpointState {
    config: TrainConfig,
    epochs_done: usize,
    model_file: String,
    model_fnv1a: String,
    optim_file: String,
    optim_fnv1a: String,
    history: Vec<EpochLog>,
}

/// 64-bit FNV-1a, hex: detects a truncated or corrupted checkpoint file before burn decodes it.
fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Serialises `model`'s parameters as safetensors bytes.
pub fn model_to_safetensors(model: &BurnBicycle) -> Result<Vec<u8>> {
    let mut store = SafetensorsStore::from_bytes(None).metadata("format", "tarmac.ego.v1");
    model.save_into(&mut store).map_err(|e| LearnError::Model {
        path: PathBuf::from("<memory>"),
        message: e.to_string(),
    })?;
    store.get_bytes().map_err(|e| LearnError::Model {
        path: PathBuf::from("<memory>"),
        message: e.to_string(),
    })
}

/// Loads parameters from safetensors `bytes` (read from `path`) into `model`, requiring all four
/// tensors and finite, valid values.
pub fn load_safetensors_into(model: &mut BurnBicycle, bytes: Vec<u8>, path: &Path) -> Result<()> {
    let bad = |message: String| LearnError::Model {
        path: path.to_path_buf(),
        message,
    };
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
    model
        .to_plain(crate::DT)
        .validate()
        .map_err(|e| bad(e.to_string()))
}

/// Reads a model file: `.json` (the `KinematicBicycle` serde form) or `.safetensors`.
pub fn load_model_file(path: &Path) -> Result<KinematicBicycle> {
    let model: KinematicBicycle = if path.extension().is_some_and(|e| e == "safetensors") {
        let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
        let mut m = BurnBicycle::new(&KinematicBicycle::default(), &Device::flex());
        load_safetensors_into(&mut m, bytes, path)?;
        m.to_plain(crate::DT)
    } else {
        read_json(path)?
    };
    model.validate().map_err(|e| LearnError::Model {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(model)
}

/// Writes `model` as `ego.json` + `ego.safetensors` into `dir` (atomically).
pub fn save_model(dir: &Path, model: &KinematicBicycle) -> Result<()> {
    write_json_atomic(&dir.join("ego.json"), model)?;
    let burn = BurnBicycle::new(model, &Device::flex());
    write_atomic(&dir.join("ego.safetensors"), &model_to_safetensors(&burn)?)
}

/// Packs windows `idx` into tensors: start `[B, 4]`, actions `[B, T, 2]`, targets `[B, T, 4]`.
fn batch_tensors(
    ws: &[Window],
    idx: &[usize],
    device: &Device,
) -> (Tensor<2>, Tensor<3>, Tensor<3>) {
    let b = idx.len();
    let t = ws[idx[0]].actions.len();
    let mut s = Vec::with_capacity(b * 4);
    let mut a = Vec::with_capacity(b * t * 2);
    let mut y = Vec::with_capacity(b * t * 4);
    for &i in idx {
        let w = &ws[i];
        s.extend(w.start.iter().map(|&v| v as f32));
        a.extend(w.actions.iter().flatten().map(|&v| v as f32));
        y.extend(w.targets.iter().flatten().map(|&v| v as f32));
    }
    (
        Tensor::from_data(TensorData::new(s, [b, 4]), device),
        Tensor::from_data(TensorData::new(a, [b, t, 2]), device),
        Tensor::from_data(TensorData::new(y, [b, t, 4]), device),
    )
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
fn mean_loss(model: &BurnBicycle, ws: &[Window], dt: f64, device: &Device) -> f64 {
    if ws.is_empty() {
        return 0.0;
    }
    let idx: Vec<usize> = (0..ws.len()).collect();
    let mut total = 0.0;
    for chunk in idx.chunks(4096) {
        let (s, a, y) = batch_tensors(ws, chunk, device);
        let l = unrolled_l1(model.unroll(s, a, dt), y).into_scalar::<f32>();
        total += f64::from(l) * chunk.len() as f64;
    }
    total / ws.len() as f64
}

/// A fitting run in progress.
struct Run {
    config: TrainConfig,
    device: Device,
    model: BurnBicycle,
    optim: ModuleOptimizer,
    history: Vec<EpochLog>,
}

impl Run {
    fn fresh(config: &TrainConfig) -> Self {
        let device = Device::flex().autodiff();
        Self {
            config: config.clone(),
            model: BurnBicycle::new(&config.init, &device),
            optim: AdamConfig::new().init(),
            device,
            history: Vec::new(),
        }
    }

    fn resume(dir: &Path, config: &TrainConfig) -> Result<Self> {
        let state_path = dir.join("state.json");
        let state: CheckpointState = read_json(&state_path)?;
        // The epoch count may grow (continuing a finished run); everything else must match.
        let same = TrainConfig {
            epochs: config.epochs,
            ..state.config.clone()
        };
        if same != *config {
            return Err(LearnError::Model {
                path: state_path,
                message: "the checkpoint was trained with a different configuration; \
                          pass the same --config (or none) to resume"
                    .into(),
            });
        }
        if state.epochs_done > config.epochs {
            return Err(LearnError::Model {
                path: state_path,
                message: format!(
                    "the checkpoint has {} epochs, more than the {} asked for",
                    state.epochs_done, config.epochs
                ),
            });
        }
        let read_checked = |file: &str, want: &str| -> Result<Vec<u8>> {
            let path = dir.join(file);
            let bytes = std::fs::read(&path).map_err(|e| LearnError::io(&path, e))?;
            if fnv1a(&bytes) != want {
                return Err(LearnError::Model {
                    path,
                    message: "checksum mismatch (truncated or corrupted checkpoint)".into(),
                });
            }
            Ok(bytes)
        };
        let mut run = Self::fresh(config);
        let model_bytes = read_checked(&state.model_file, &state.model_fnv1a)?;
        load_safetensors_into(&mut run.model, model_bytes, &dir.join(&state.model_file))?;
        let optim_bytes = read_checked(&state.optim_file, &state.optim_fnv1a)?;
        run.optim = AdamConfig::new()
            .init()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(optim_bytes))
            .map_err(|e| LearnError::Model {
                path: dir.join(&state.optim_file),
                message: e.to_string(),
            })?;
        if state.history.len() != state.epochs_done {
            return Err(LearnError::Model {
                path: state_path,
                message: "history does not match epochs_done".into(),
            });
        }
        run.history = state.history;
        Ok(run)
    }

    fn checkpoint(&self, dir: &Path) -> Result<()> {
        let e = self.history.len();
        let model_file = format!("model-e{e:04}.safetensors");
        let optim_file = format!("optim-e{e:04}.bpk");
        let model_bytes = model_to_safetensors(&self.model)?;
        let optim_bytes: Vec<u8> = self
            .optim
            .into_bytes()
            .map_err(|err| LearnError::Model {
                path: dir.join(&optim_file),
                message: err.to_string(),
            })?
            .to_vec();
        write_atomic(&dir.join(&model_file), &model_bytes)?;
        write_atomic(&dir.join(&optim_file), &optim_bytes)?;
        let state = CheckpointState {
            config: self.config.clone(),
            epochs_done: e,
            model_fnv1a: fnv1a(&model_bytes),
            model_file,
            optim_fnv1a: fnv1a(&optim_bytes),
            optim_file,
            history: self.history.clone(),
        };
        write_json_atomic(&dir.join("state.json"), &state)?;
        // The previous epoch's files are superseded once state.json points at the new ones.
        if e > 1 {
            for old in [
                format!("model-e{:04}.safetensors", e - 1),
                format!("optim-e{:04}.bpk", e - 1),
            ] {
                let _ = std::fs::remove_file(dir.join(old));
            }
        }
        Ok(())
    }
}

/// Fits the ego model on `data`'s training split, writing results and checkpoints under `out`.
///
/// With `resume`, continues from `out/checkpoint` (which must exist and match `config`);
/// `progress` is called after every batch. Stops after `config.epochs` epochs in total.
pub fn train(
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
    let dt = data.manifest.dt;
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
    let ckpt = out.join("checkpoint");
    let mut run = if resume {
        Run::resume(&ckpt, config)?
    } else {
        Run::fresh(config)
    };
    let batches = train_w.len().div_ceil(config.batch_size);
    let started = Instant::now();
    let mut windows_done = 0usize;
    for epoch in run.history.len() + 1..=config.epochs {
        let mut order: Vec<usize> = (0..train_w.len()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
            config.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch as u64,
        );
        order.shuffle(&mut rng);
        let mut epoch_loss = 0.0;
        for (bi, idx) in order.chunks(config.batch_size).enumerate() {
            let (s, a, y) = batch_tensors(&train_w, idx, &run.device);
            let loss = unrolled_l1(run.model.unroll(s, a, dt), y);
            let value = f64::from(loss.clone().into_scalar::<f32>());
            let step = (epoch - 1) * batches + bi;
            if !value.is_finite() {
                return Err(LearnError::Diverged {
                    step,
                    message: format!("loss is {value}"),
                });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &run.model);
            run.model = run.optim.step(config.learning_rate, run.model, grads);
            epoch_loss += value * idx.len() as f64;
            windows_done += idx.len();
            progress(Progress {
                epoch,
                epochs: config.epochs,
                batch: bi + 1,
                batches,
                loss: value,
            });
        }
        let params = run.model.to_plain(dt);
        if params.validate().is_err() {
            return Err(LearnError::Diverged {
                step: epoch * batches,
                message: format!("parameters became invalid: {params:?}"),
            });
        }
        let val_loss = mean_loss(&run.model.valid(), &val_w, dt, &Device::flex());
        run.history.push(EpochLog {
            epoch,
            train_loss: epoch_loss / train_w.len() as f64,
            val_loss,
            params,
        });
        run.checkpoint(&ckpt)?;
    }
    let elapsed = started.elapsed().as_secs_f64();
    let best_log = run
        .history
        .iter()
        .min_by(|a, b| a.val_loss.total_cmp(&b.val_loss))
        .cloned()
        .ok_or_else(|| LearnError::Dataset {
            path: data.dir.clone(),
            message: "no epoch was trained".into(),
        })?;
    // Without validation data every val_loss is 0 and the last epoch is taken.
    let best_log = if val_w.is_empty() {
        run.history.last().cloned().unwrap_or(best_log)
    } else {
        best_log
    };
    save_model(out, &best_log.params)?;
    let report = TrainReport {
        config: config.clone(),
        data: data.dir.clone(),
        train_windows: train_w.len(),
        val_windows: val_w.len(),
        history: run.history,
        best: best_log.params,
        best_epoch: best_log.epoch,
        windows_per_s: if elapsed > 0.0 {
            windows_done as f64 / elapsed
        } else {
            0.0
        },
    };
    write_json_atomic(&out.join("training.json"), &report)?;
    Ok(report)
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
        let loaded = load_model_file(&dir.join("out/ego.safetensors")).unwrap();
        assert!((loaded.wheelbase - got.wheelbase).abs() < 1e-5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Training stopped after 2 epochs and resumed to 4 gives the same parameters and losses as 4
    /// epochs in one go (Adam's moments and the shuffles are restored exactly).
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
