//! Resolving a town argument (`Town01` … `Town10HD`, or a path to any `.xodr`) to a file.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

/// The towns bundled in `assets/maps/`.
pub const BUNDLED_TOWNS: [&str; 8] = [
    "Town01", "Town02", "Town03", "Town04", "Town05", "Town06", "Town07", "Town10HD",
];

/// The project's `assets/` directory: `$TARMAC_ASSETS` if set, else the one in the source tree.
pub fn assets_dir() -> PathBuf {
    match std::env::var_os("TARMAC_ASSETS") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets"),
    }
}

/// Resolves a town name or a path to an `.xodr` file.
pub fn resolve_town(arg: &str) -> Result<PathBuf> {
    if let Some(name) = BUNDLED_TOWNS.iter().find(|t| t.eq_ignore_ascii_case(arg)) {
        return Ok(assets_dir().join("maps").join(format!("{name}.xodr")));
    }
    let path = PathBuf::from(arg);
    if path.is_file() {
        return Ok(path);
    }
    bail!(
        "'{arg}' is neither a bundled town ({}) nor a readable .xodr file",
        BUNDLED_TOWNS.join(", ")
    )
}
