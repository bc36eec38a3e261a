//! The training run skeleton the ego, world-model and policy trainers share, in the manner of
//! burn-train's `Learner`: [`fit`] owns the optimiser steps, the validation cadence, the best
//! model, the progress reports, the checkpoints ([`crate::checkpoint::Checkpointer`]) and
//! `training.json`; a [`Trainer`] supplies the model-specific parts.
//!
//! burn-train itself is not used: its checkpoints are burn records per epoch (not the stamped,
//! checksummed files and `state.json` that shipped runs resume from), its loop is epochs over a
//! data loader where the world and policy trainers draw each step's batch from a generator seeded
//! by the step alone, and it brings its own terminal dashboard; adopting it would change the
//! on-disk formats and the runs.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use serde::Serialize;

use crate::atomic::write_json_atomic;
use crate::checkpoint::{Best, Checkpointer, RunConfig, RunState, StateFile};
use crate::error::{LearnError, Result};
use crate::train::{load_safetensors_into, model_to_safetensors_tagged};

/// When a run steps, validates and checkpoints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Optimiser steps in all.
    pub steps: usize,
    /// Validate and checkpoint after every this many steps (and after the last).
    pub val_every: usize,
    /// Steps per unit of the checkpoint's count (1: steps; an epoch's batches: epochs).
    pub unit: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
}

/// What a finished run hands its trainer for the report.
#[derive(Debug, Clone)]
pub struct Finished<L> {
    /// The validation log (including the entries before a resume).
    pub history: Vec<L>,
    /// The best model, if any step was validated.
    pub best: Option<Best>,
    /// Optimiser steps done by this process.
    pub steps_run: usize,
    /// Seconds of those steps (batch, forward, backward, update).
    pub step_secs: f64,
    /// Seconds of this process's loop (validation and checkpoints included).
    pub loop_secs: f64,
}

/// The model-specific parts of a training run.
pub trait Trainer {
    /// The model trained (on an autodiff device).
    type Model: Module;
    /// `checkpoint/state.json`.
    type State: StateFile<Config = Self::Config, Log = Self::Log, Pending = Self::Pending>;
    /// The training configuration.
    type Config: RunConfig;
    /// One validation log entry.
    type Log: Clone;
    /// Loss sums between validations (reset to its default after each).
    type Pending: Default;
    /// What the progress callback receives.
    type Progress;
    /// `training.json`.
    type Report: Serialize;
    /// The safetensors format tag of the model's files.
    const FORMAT: &'static str;

    /// The configuration the checkpoint records.
    fn config(&self) -> &Self::Config;
    /// The run's schedule.
    fn schedule(&self) -> Schedule;
    /// The initial model; `fresh` when no checkpoint is restored into it.
    fn model(&self, fresh: bool) -> Result<Self::Model>;
    /// The loss of optimiser step `step` (from 0) and its value, adding to `pending`.
    fn loss(
        &mut self,
        model: &Self::Model,
        step: usize,
        pending: &mut Self::Pending,
    ) -> Result<(Tensor<1>, f64)>;
    /// The progress after `done` steps, the last of loss `loss`.
    fn progress(&self, done: usize, loss: f64) -> Self::Progress;
    /// Validates `model` at unit `stamp` (after `step` steps): the log entry, built with the
    /// loss sums `pending`, and the validation loss that ranks models.
    fn validate(
        &mut self,
        model: &Self::Model,
        stamp: usize,
        step: usize,
        pending: Self::Pending,
    ) -> Result<(Self::Log, f64)>;
    /// Whether validation loss `val` replaces `best`, given the log before it.
    fn improves(&self, val: f64, best: &Best, _history: &[Self::Log]) -> bool {
        val < best.val || best.val.is_nan()
    }
    /// Writes the trainer's outputs after a checkpoint (the best model so far `best`).
    fn on_checkpoint(&self, _best: &Best, _history: &[Self::Log]) -> Result<()> {
        Ok(())
    }
    /// The report of the finished run (and its final outputs).
    fn report(self, finished: Finished<Self::Log>) -> Result<Self::Report>;
}

/// A run in progress.
struct Run<T: Trainer> {
    model: T::Model,
    optim: ModuleOptimizer,
    step: usize,
    history: Vec<T::Log>,
    pending: T::Pending,
    best: Option<Best>,
}

/// Trains with `trainer` into `out` (the run's checkpoint `ckpt`): a fresh run, or the
/// continuation of the checkpoint; then writes `out/training.json` and returns the report.
pub fn fit<T: Trainer>(
    mut trainer: T,
    out: &Path,
    ckpt: &Checkpointer<T::State>,
    progress: &mut dyn FnMut(T::Progress),
) -> Result<T::Report> {
    let schedule = trainer.schedule();
    let mut run = start(&trainer, ckpt, &schedule)?;
    let started = Instant::now();
    let first_step = run.step;
    let mut step_secs = 0.0;
    while run.step < schedule.steps {
        let t_step = Instant::now();
        let (loss, value) = trainer.loss(&run.model, run.step, &mut run.pending)?;
        if !value.is_finite() {
            return Err(LearnError::Diverged {
                step: run.step,
                message: format!("loss is {value}"),
            });
        }
        let grads = GradientsParams::from_grads(loss.backward(), &run.model);
        run.model = run.optim.step(schedule.learning_rate, run.model, grads);
        step_secs += t_step.elapsed().as_secs_f64();
        run.step += 1;
        progress(trainer.progress(run.step, value));
        if run.step.is_multiple_of(schedule.val_every) || run.step == schedule.steps {
            checkpoint(&mut trainer, ckpt, &schedule, &mut run)?;
        }
    }
    let finished = Finished {
        history: run.history,
        best: run.best,
        steps_run: run.step - first_step,
        step_secs,
        loop_secs: started.elapsed().as_secs_f64(),
    };
    let report = trainer.report(finished)?;
    write_json_atomic(&out.join("training.json"), &report)?;
    Ok(report)
}

/// The run at its start: the trainer's initial model and a fresh Adam, or the checkpoint's.
fn start<T: Trainer>(
    trainer: &T,
    ckpt: &Checkpointer<T::State>,
    schedule: &Schedule,
) -> Result<Run<T>> {
    let Some(resumed) = ckpt.resume(trainer.config())? else {
        return Ok(Run {
            model: trainer.model(true)?,
            optim: AdamConfig::new().init(),
            step: 0,
            history: Vec::new(),
            pending: T::Pending::default(),
            best: None,
        });
    };
    let mut model = trainer.model(false)?;
    load_safetensors_into(&mut model, resumed.model, &resumed.model_path)?;
    Ok(Run {
        model,
        optim: resumed.optim,
        step: resumed.state.done * schedule.unit,
        history: resumed.state.history,
        pending: resumed.state.pending,
        best: Some(resumed.best),
    })
}

/// Validates, updates the best model and writes the checkpoint and the trainer's outputs.
fn checkpoint<T: Trainer>(
    trainer: &mut T,
    ckpt: &Checkpointer<T::State>,
    schedule: &Schedule,
    run: &mut Run<T>,
) -> Result<()> {
    let stamp = run.step / schedule.unit;
    let pending = std::mem::take(&mut run.pending);
    let (log, val) = trainer.validate(&run.model, stamp, run.step, pending)?;
    let better = run
        .best
        .as_ref()
        .is_none_or(|best| trainer.improves(val, best, &run.history));
    run.history.push(log);
    let bytes = model_to_safetensors_tagged(&run.model, T::FORMAT)?;
    if better {
        run.best = Some(Best {
            stamp,
            val,
            bytes: bytes.clone(),
        });
    }
    let best = run.best.as_ref().expect("set above when none");
    let state = RunState {
        config: trainer.config().clone(),
        done: stamp,
        history: run.history.clone(),
        pending: T::Pending::default(),
    };
    ckpt.save(state, &bytes, &run.optim, best)?;
    trainer.on_checkpoint(best, &run.history)
}
