//! The checkpoint files the world-model and policy trainers share: the model, the optimiser state
//! and the best model so far, each written atomically under a step-stamped name with its checksum
//! recorded in the run's `state.json`, so that a resumed run continues exactly and a truncated or
//! corrupted file is refused rather than read.

use std::path::Path;

use burn::optim::{AdamConfig, ModuleOptimizer};
use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::error::{LearnError, Result};
use crate::train::fnv1a;

/// The names and checksums of one checkpoint's files (flattened into each trainer's
/// `state.json`).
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
    /// The step of the best validation loss so far.
    pub best_step: usize,
    /// That loss.
    pub best_val: f64,
    /// The model of that step.
    pub best_file: String,
    /// Its checksum.
    pub best_fnv1a: String,
}

fn model_error(path: &Path, message: impl Into<String>) -> LearnError {
    LearnError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Writes the checkpoint of `step` into `ckpt`: the model `model`, the optimiser `optim` and the
/// best model `best` (of `best_step`, validation loss `best_val`), and removes the files of
/// earlier checkpoints. The caller then writes `state.json` naming the returned files.
pub fn write_checkpoint(
    ckpt: &Path,
    step: usize,
    model: &[u8],
    optim: &ModuleOptimizer,
    best: (usize, f64, &[u8]),
) -> Result<CheckpointFiles> {
    let (best_step, best_val, best_bytes) = best;
    let model_file = format!("model-s{step:07}.safetensors");
    let optim_file = format!("optim-s{step:07}.bpk");
    let best_file = format!("best-s{best_step:07}.safetensors");
    let obytes: Vec<u8> = optim
        .into_bytes()
        .map_err(|e| model_error(&ckpt.join(&optim_file), e.to_string()))?
        .to_vec();
    write_atomic(&ckpt.join(&model_file), model)?;
    write_atomic(&ckpt.join(&optim_file), &obytes)?;
    write_atomic(&ckpt.join(&best_file), best_bytes)?;
    let files = CheckpointFiles {
        model_fnv1a: fnv1a(model),
        model_file,
        optim_fnv1a: fnv1a(&obytes),
        optim_file,
        best_step,
        best_val,
        best_fnv1a: fnv1a(best_bytes),
        best_file,
    };
    prune(
        ckpt,
        &[&files.model_file, &files.optim_file, &files.best_file],
    );
    Ok(files)
}

/// A checkpoint read back: the model's and the best model's safetensors bytes and the optimiser.
pub struct Restored {
    /// The model's bytes.
    pub model: Vec<u8>,
    /// The optimiser state.
    pub optim: ModuleOptimizer,
    /// The best model's bytes.
    pub best: Vec<u8>,
}

/// Reads the checkpoint `files` from `ckpt`, checking every checksum.
pub fn read_checkpoint(ckpt: &Path, files: &CheckpointFiles) -> Result<Restored> {
    let read_checked = |file: &str, want: &str| -> Result<Vec<u8>> {
        let path = ckpt.join(file);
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
        .map_err(|e| model_error(&ckpt.join(&files.optim_file), e.to_string()))?;
    let best = read_checked(&files.best_file, &files.best_fnv1a)?;
    Ok(Restored { model, optim, best })
}

/// Checks that a checkpoint at `step` trained with `saved` may be resumed with `asked` (equal
/// configurations up to the step count, which may only grow), naming `state_path`.
pub fn check_resume<C: PartialEq>(
    state_path: &Path,
    saved: &C,
    asked: &C,
    step: usize,
    steps: usize,
) -> Result<()> {
    if saved != asked {
        return Err(model_error(
            state_path,
            "the checkpoint was trained with a different configuration; pass the same \
             --config (only `steps` may grow) to resume",
        ));
    }
    if step > steps {
        return Err(model_error(
            state_path,
            format!("the checkpoint is at step {step}, past the {steps} asked for"),
        ));
    }
    Ok(())
}

/// The error for a fresh run into a directory that already holds a checkpointed run.
pub fn already_checkpointed(state_path: &Path) -> LearnError {
    model_error(
        state_path,
        "a training run is already checkpointed here; pass --resume to continue it or \
         choose another --out",
    )
}

/// Removes checkpoint files other than `keep` (best effort).
fn prune(ckpt: &Path, keep: &[&String]) {
    if let Ok(entries) = std::fs::read_dir(ckpt) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let ours = ["model-s", "optim-s", "best-s"]
                .iter()
                .any(|p| name.starts_with(p));
            if ours && !keep.iter().any(|k| **k == name) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}
