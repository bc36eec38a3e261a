//! Atomic file output: write to a temporary sibling, flush to disk, then rename over the target,
//! so a crash or a full disk never leaves a half-written dataset, model or checkpoint behind and
//! never destroys the previous version.

use std::path::Path;

use crate::error::{LearnError, Result};

/// Writes `bytes` to `path` atomically (see [`tarmac_fs::AtomicFile`]; temporary file in the
/// same directory + rename; stale temporaries of killed runs are removed).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    tarmac_fs::write_atomic(path, bytes).map_err(|e| LearnError::io(path, e))
}

/// Serialises `value` as pretty JSON and writes it atomically to `path`.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|source| LearnError::Json {
        path: path.to_path_buf(),
        cause: source,
    })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Reads and parses a JSON file, naming the file (and line/column) on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = tarmac_fs::read_text(path).map_err(|e| LearnError::io(path, e))?;
    serde_json::from_str(&text).map_err(|source| LearnError::Json {
        path: path.to_path_buf(),
        cause: source,
    })
}

/// Reads a TOML configuration and checks it with `validate`, naming the file (and, for syntax or
/// unknown keys, the line and column) on failure.
pub fn read_toml_config<T: serde::de::DeserializeOwned>(
    path: &Path,
    validate: impl FnOnce(&T) -> std::result::Result<(), String>,
) -> Result<T> {
    let text = tarmac_fs::read_text(path).map_err(|e| LearnError::io(path, e))?;
    let config: T = toml::from_str(&text).map_err(|e| LearnError::Config {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    validate(&config).map_err(|message| LearnError::Config {
        path: path.to_path_buf(),
        message,
    })?;
    Ok(config)
}
