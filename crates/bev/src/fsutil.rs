//! Atomic file output through [`tarmac_fs::AtomicFile`]: a crash or an error never leaves a
//! half-written file or destroys an earlier output.

use std::path::Path;

use crate::error::{BevError, Result};

/// Writes whatever `fill` produces to `path` atomically (see [`tarmac_fs::AtomicFile`]).
pub(crate) fn write_atomic<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut tarmac_fs::AtomicFile) -> Result<()>,
{
    let io_err = |error| BevError::Io {
        path: path.to_path_buf(),
        error,
    };
    let mut file = tarmac_fs::AtomicFile::create(path).map_err(io_err)?;
    fill(&mut file)?;
    file.commit().map_err(io_err)
}
