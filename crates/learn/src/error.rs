//! The error type of `tarmac-learn`: every variant names the file (or directory) it is about, so a
//! corrupted dataset or checkpoint is reported where it is, never as a panic.

use std::path::PathBuf;

/// Errors from reading or writing datasets, models and checkpoints, and from training.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// An operating-system I/O failure on `path`.
    // The cause is in the message and not chained as a `source`, so `{:#}` prints it once.
    #[error("{path}: {cause}")]
    Io {
        /// The file or directory being read or written.
        path: PathBuf,
        /// The underlying failure.
        cause: std::io::Error,
    },
    /// A `.npz` archive that cannot be opened or whose array cannot be decoded (truncated or
    /// corrupted file, wrong dtype, missing array).
    #[error("{path}: cannot read {what}: {message}")]
    NpzRead {
        /// The `.npz` file.
        path: PathBuf,
        /// What was being read: `npz archive` or ``npz array `NAME` ``.
        what: String,
        /// What went wrong, from the decoder.
        message: String,
    },
    /// A `.npz` archive that could not be written.
    #[error("{path}: cannot write npz: {message}")]
    NpzWrite {
        /// The `.npz` file.
        path: PathBuf,
        /// What went wrong, from the encoder.
        message: String,
    },
    /// An array with the wrong shape, or inconsistent with the other arrays of its episode.
    #[error("{path}: array `{array}`: {message}")]
    BadShape {
        /// The `.npz` file.
        path: PathBuf,
        /// The offending array.
        array: String,
        /// Expected versus found.
        message: String,
    },
    /// A value outside its allowed range (a light state code, a turning flag, an action).
    #[error("{path}: array `{array}` at {index}: {message}")]
    BadValue {
        /// The `.npz` file.
        path: PathBuf,
        /// The offending array.
        array: String,
        /// Where in the array (`row 5`, `row 5 column 1`).
        index: String,
        /// The value and the allowed range.
        message: String,
    },
    /// A NaN or infinite value in a sample.
    #[error("{path}: array `{array}` row {row} column {column} is not finite ({value})")]
    NonFinite {
        /// The `.npz` file.
        path: PathBuf,
        /// The offending array.
        array: String,
        /// Row (time step) of the bad value.
        row: usize,
        /// Column of the bad value.
        column: usize,
        /// The value itself.
        value: f64,
    },
    /// A malformed JSON document (manifest, parameters, checkpoint state).
    #[error("{path}: invalid JSON: {cause}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The parser's error, with line and column.
        cause: serde_json::Error,
    },
    /// A malformed or out-of-range configuration (a training TOML, or a collection's settings).
    #[error("{path}: invalid configuration: {message}")]
    Config {
        /// The TOML file, or the directory the settings were for.
        path: PathBuf,
        /// The parser's error, with line and column.
        message: String,
    },
    /// A manifest that is well-formed JSON but inconsistent (missing episode file, bad split).
    #[error("{path}: {message}")]
    Manifest {
        /// The `manifest.json` file.
        path: PathBuf,
        /// What is inconsistent.
        message: String,
    },
    /// A dataset or model file whose channel lists were written under another version of the BEV
    /// channel table ([`tarmac_geom::CHANNEL_TABLE_VERSION`]): its channel names or order may mean
    /// something else now.
    #[error(
        "{path}: written with BEV channel table version {found}, this build has version {expected} \
         (channels were added, removed, renamed or reordered since); {remedy}"
    )]
    ChannelTable {
        /// The manifest or model JSON file.
        path: PathBuf,
        /// The version the file records.
        found: u32,
        /// This build's version.
        expected: u32,
        /// What to do about it (re-collect the dataset, retrain the model).
        remedy: &'static str,
    },
    /// A model or checkpoint file that burn's store cannot read, or whose contents do not match.
    #[error("{path}: cannot load model: {message}")]
    Model {
        /// The safetensors/burnpack/JSON model file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A dataset without enough data for the requested operation (e.g. no training windows).
    #[error("{path}: {message}")]
    Dataset {
        /// The dataset directory.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
    /// An output that would overwrite an earlier dataset or training run.
    #[error("{path}: {message}")]
    WouldOverwrite {
        /// The existing file or directory.
        path: PathBuf,
        /// What exists and what to do instead.
        message: String,
    },
    /// A training device this build does not have.
    #[error("unknown or unavailable device `{name}` (this build has: {available})")]
    UnknownDevice {
        /// The name asked for.
        name: String,
        /// The names this build accepts.
        available: String,
    },
    /// The simulator could not start an episode (no route could be planned, bad scenario).
    #[error("simulator ({town}): {message}")]
    Truth {
        /// The map.
        town: String,
        /// What failed.
        message: String,
    },
    /// Training diverged (a non-finite loss or parameter).
    #[error("training diverged at step {step}: {message}")]
    Diverged {
        /// Optimiser step at which it happened.
        step: usize,
        /// What became non-finite.
        message: String,
    },
}

/// The result type of `tarmac-learn`.
pub type Result<T> = std::result::Result<T, LearnError>;

impl LearnError {
    /// Wraps an I/O error with the path it concerns.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            cause: source,
        }
    }
}
