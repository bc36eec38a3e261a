//! The checkpoint of a training run, shared by the ego, world-model and policy trainers: the
//! model, the optimiser state and the best model so far, each written atomically under a stamped
//! name with its checksum recorded in the run's `state.json`, so that a resumed run continues
//! exactly and a truncated or corrupted file is refused rather than read.
//!
//! [`Checkpointer`] owns `out/checkpoint/`: it refuses a fresh run into a directory that holds
//! one, checks on resume that the configuration is the checkpoint's (up to a longer run), reads
//! the files back with their checksums, writes new checkpoints and removes superseded files. What
//! `state.json` holds is a trainer's [`StateFile`]: [`StepState`] for the step-stamped runs (world
//! model, policy), the ego trainer's own epoch-stamped layout for the ego model.

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use burn::optim::{AdamConfig, ModuleOptimizer};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::atomic::{read_json, write_atomic, write_json_atomic};
use crate::error::{LearnError, Result};
use crate::train::fnv1a;

/// A training configuration as its checkpoint sees it: a run resumes only with an equal
/// configuration, except for the run's length, which may grow (to continue a finished run).
pub trait RunConfig: Clone + PartialEq {
    /// The name of the length field (`epochs`, `steps`), for messages.
    const LENGTH: &'static str;
    /// The run's length, in the units the checkpoint counts.
    fn length(&self) -> usize;
    /// This configuration with length `n`.
    fn with_length(&self, n: usize) -> Self;
}

/// How a run stamps its checkpoint files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stamp {
    /// By epoch: `model-eNNNN.safetensors` (the ego trainer).
    Epoch,
    /// By optimiser step: `model-sNNNNNNN.safetensors` (world model, policy).
    Step,
}

impl Stamp {
    /// The name of the `kind` file (`model`, `optim`, `best`) of checkpoint `n`.
    fn file(self, kind: &str, n: usize) -> String {
        let ext = if kind == "optim" {
            "bpk"
        } else {
            "safetensors"
        };
        match self {
            Stamp::Epoch => format!("{kind}-e{n:04}.{ext}"),
            Stamp::Step => format!("{kind}-s{n:07}.{ext}"),
        }
    }

    /// Whether `name` is a checkpoint file of this stamp.
    fn owns(self, name: &str) -> bool {
        let tag = match self {
            Stamp::Epoch => "-e",
            Stamp::Step => "-s",
        };
        ["model", "optim", "best"]
            .iter()
            .any(|kind| name.starts_with(&format!("{kind}{tag}")))
    }
}

/// The names and checksums of one checkpoint's files (flattened into [`StepState`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointFiles {
    /// The model after the checkpoint's step.
    pub model_file: String,
    /// Its checksum.
    pub model_fnv1a: String,
    /// The optimiser state.
    pub optim_file: String,
    /// Its checksum.
    pub optim_fnv1a: String,
    /// The step (the stamp's unit) of the best validation loss so far.
    pub best_step: usize,
    /// That loss.
    pub best_val: f64,
    /// The model of that step.
    pub best_file: String,
    /// Its checksum.
    pub best_fnv1a: String,
}

/// The state of a run that a checkpoint records besides its files.
#[derive(Debug, Clone, PartialEq)]
pub struct RunState<C, L, P> {
    /// The configuration.
    pub config: C,
    /// Units done (epochs or steps, as the run's [`Stamp`]).
    pub done: usize,
    /// The validation log.
    pub history: Vec<L>,
    /// The trainer's loss sums since the last log.
    pub pending: P,
}

/// A trainer's `state.json`: the run state and the checkpoint files in that trainer's layout.
pub trait StateFile: Serialize + DeserializeOwned {
    /// The training configuration.
    type Config: RunConfig;
    /// One entry of the validation log.
    type Log;
    /// The loss sums since the last log.
    type Pending;
    /// How the files are named.
    const STAMP: Stamp;
    /// The file of `state` with checkpoint `files`.
    fn pack(
        state: RunState<Self::Config, Self::Log, Self::Pending>,
        files: CheckpointFiles,
    ) -> Self;
    /// The state and files back, or an error naming `path` when they are inconsistent.
    #[allow(clippy::type_complexity)]
    fn unpack(
        self,
        path: &Path,
    ) -> Result<(
        RunState<Self::Config, Self::Log, Self::Pending>,
        CheckpointFiles,
    )>;
}

/// `state.json` of the step-stamped runs (world model, policy).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepState<C, L, P> {
    /// The configuration.
    pub config: C,
    /// Optimiser steps done.
    pub step: usize,
    /// The validation log.
    pub history: Vec<L>,
    /// The checkpoint's files.
    #[serde(flatten)]
    pub files: CheckpointFiles,
    /// Loss sums since the last log (so a resumed run logs the same numbers).
    pub pending: P,
}

impl<C, L, P> StateFile for StepState<C, L, P>
where
    C: RunConfig + Serialize + DeserializeOwned,
    L: Serialize + DeserializeOwned,
    P: Serialize + DeserializeOwned,
{
    type Config = C;
    type Log = L;
    type Pending = P;
    const STAMP: Stamp = Stamp::Step;

    fn pack(state: RunState<C, L, P>, files: CheckpointFiles) -> Self {
        Self {
            config: state.config,
            step: state.done,
            history: state.history,
            files,
            pending: state.pending,
        }
    }

    fn unpack(self, _path: &Path) -> Result<(RunState<C, L, P>, CheckpointFiles)> {
        let state = RunState {
            config: self.config,
            done: self.step,
            history: self.history,
            pending: self.pending,
        };
        Ok((state, self.files))
    }
}

/// The best model so far: its stamp, validation loss and safetensors bytes.
#[derive(Debug, Clone)]
pub struct Best {
    /// The checkpoint unit (epoch or step) it was taken at.
    pub stamp: usize,
    /// Its validation loss.
    pub val: f64,
    /// Its safetensors bytes.
    pub bytes: Vec<u8>,
}

/// A checkpoint read back.
pub struct Resumed<C, L, P> {
    /// The run state.
    pub state: RunState<C, L, P>,
    /// The path of the model file (for errors).
    pub model_path: PathBuf,
    /// The model's safetensors bytes.
    pub model: Vec<u8>,
    /// The optimiser state.
    pub optim: ModuleOptimizer,
    /// The best model so far.
    pub best: Best,
}

/// The checkpoint directory `out/checkpoint/` of a run whose `state.json` is an `S`.
pub struct Checkpointer<S> {
    dir: PathBuf,
    resume: bool,
    state: PhantomData<S>,
}

fn model_error(path: &Path, message: impl Into<String>) -> LearnError {
    LearnError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl<S: StateFile> Checkpointer<S> {
    /// The checkpoint directory of a run into `out`: a run that continues it with `resume`, or
    /// a fresh run, refused when the directory already holds a checkpoint. The directory is made
    /// by the first checkpoint.
    pub fn open(out: &Path, resume: bool) -> Result<Self> {
        let dir = out.join("checkpoint");
        let state_path = dir.join("state.json");
        if !resume && state_path.exists() {
            return Err(LearnError::WouldOverwrite {
                path: state_path,
                message: "a training run is already checkpointed here; pass --resume to \
                          continue it or choose another --out"
                    .into(),
            });
        }
        Ok(Self {
            dir,
            resume,
            state: PhantomData,
        })
    }

    /// The checkpoint's `state.json`.
    pub fn state_path(&self) -> PathBuf {
        self.dir.join("state.json")
    }

    /// Reads the checkpoint back when the run continues one (checksums checked), after checking
    /// that the run's configuration `asked` may continue it; `None` for a fresh run, or for
    /// `--resume` where nothing was checkpointed yet.
    #[allow(clippy::type_complexity)]
    pub fn resume(
        &self,
        asked: &S::Config,
    ) -> Result<Option<Resumed<S::Config, S::Log, S::Pending>>> {
        let state_path = self.state_path();
        // A run killed before its first checkpoint left nothing to continue: `--resume` then
        // starts it afresh (what it would have continued from is the fresh start).
        if !self.resume || !state_path.exists() {
            return Ok(None);
        }
        let file: S = read_json(&state_path)?;
        let (state, files) = file.unpack(&state_path)?;
        check_resume(&state_path, &state.config, asked, state.done)?;
        let read_checked = |file: &str, want: &str| -> Result<Vec<u8>> {
            let path = self.dir.join(file);
            let bytes = tarmac_fs::read_limited(&path, tarmac_fs::MAX_INPUT_BYTES)
                .map_err(|e| LearnError::io(&path, e))?;
            if fnv1a(&bytes) != want {
                return Err(model_error(
                    &path,
                    "checksum mismatch (truncated or corrupted checkpoint)",
                ));
            }
            Ok(bytes)
        };
        let model = read_checked(&files.model_file, &files.model_fnv1a)?;
        let obytes = read_checked(&files.optim_file, &files.optim_fnv1a)?;
        let optim = AdamConfig::new()
            .init()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(obytes))
            .map_err(|e| model_error(&self.dir.join(&files.optim_file), e.to_string()))?;
        let best = Best {
            stamp: files.best_step,
            val: files.best_val,
            bytes: read_checked(&files.best_file, &files.best_fnv1a)?,
        };
        Ok(Some(Resumed {
            state,
            model_path: self.dir.join(&files.model_file),
            model,
            optim,
            best,
        }))
    }

    /// Writes the checkpoint of `state` (`state.done` units done): the model `model`, the
    /// optimiser `optim` and the best model `best`, then `state.json` naming them, then removes
    /// the files of earlier checkpoints (so an interruption at any point leaves a `state.json`
    /// whose files exist).
    pub fn save(
        &self,
        state: RunState<S::Config, S::Log, S::Pending>,
        model: &[u8],
        optim: &ModuleOptimizer,
        best: &Best,
    ) -> Result<()> {
        let model_file = S::STAMP.file("model", state.done);
        let optim_file = S::STAMP.file("optim", state.done);
        let best_file = S::STAMP.file("best", best.stamp);
        let obytes: Vec<u8> = optim
            .into_bytes()
            .map_err(|e| model_error(&self.dir.join(&optim_file), e.to_string()))?
            .to_vec();
        write_atomic(&self.dir.join(&model_file), model)?;
        write_atomic(&self.dir.join(&optim_file), &obytes)?;
        write_atomic(&self.dir.join(&best_file), &best.bytes)?;
        let files = CheckpointFiles {
            model_fnv1a: fnv1a(model),
            model_file,
            optim_fnv1a: fnv1a(&obytes),
            optim_file,
            best_step: best.stamp,
            best_val: best.val,
            best_fnv1a: fnv1a(&best.bytes),
            best_file,
        };
        let keep = [
            files.model_file.clone(),
            files.optim_file.clone(),
            files.best_file.clone(),
        ];
        write_json_atomic(&self.state_path(), &S::pack(state, files))?;
        self.prune(&keep);
        Ok(())
    }

    /// Removes checkpoint files other than `keep` (best effort: a stale file is harmless).
    fn prune(&self, keep: &[String]) {
        if let Ok(entries) = std::fs::read_dir(&self.dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if S::STAMP.owns(&name) && !keep.contains(&name) {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
    }
}

/// Checks that a checkpoint of `done` units trained with `saved` may be resumed with `asked`
/// (equal configurations up to the length, which may only grow), naming `state_path`.
fn check_resume<C: RunConfig>(state_path: &Path, saved: &C, asked: &C, done: usize) -> Result<()> {
    if saved.with_length(asked.length()) != *asked {
        return Err(model_error(
            state_path,
            format!(
                "the checkpoint was trained with a different configuration; pass the same \
                 --config (only `{}` may grow) to resume",
                C::LENGTH
            ),
        ));
    }
    if done > asked.length() {
        return Err(model_error(
            state_path,
            format!(
                "the checkpoint has {done} {} done, more than the {} asked for",
                C::LENGTH,
                asked.length()
            ),
        ));
    }
    Ok(())
}
