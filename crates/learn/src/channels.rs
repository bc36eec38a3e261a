//! The BEV channel-table version recorded in datasets and model files, and its check on load.
//!
//! Files name their channels, but a name only means what the table says it means; when the table
//! in `tarmac_geom` changes, its version is bumped and files written under the old one are
//! refused with [`LearnError::ChannelTable`] instead of being read with shifted meanings.

use std::path::Path;

use tarmac_geom::CHANNEL_TABLE_VERSION;

use crate::error::{LearnError, Result};

/// The version assumed for a file that records none: files written before the version was recorded
/// were all written under table version 1.
pub(crate) fn unrecorded_channel_table() -> u32 {
    1
}

/// This build's channel-table version, for new files.
pub(crate) fn current_channel_table() -> u32 {
    CHANNEL_TABLE_VERSION
}

/// Refuses `path`, a file that records channel-table version `found`, unless it is this build's.
pub(crate) fn check_channel_table(path: &Path, found: u32, remedy: &'static str) -> Result<()> {
    if found == CHANNEL_TABLE_VERSION {
        return Ok(());
    }
    Err(LearnError::ChannelTable {
        path: path.to_path_buf(),
        found,
        expected: CHANNEL_TABLE_VERSION,
        remedy,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_version_is_refused_naming_the_file_and_both_versions() {
        let path = Path::new("data/world/manifest.json");
        assert!(check_channel_table(path, CHANNEL_TABLE_VERSION, "x").is_ok());
        let err = check_channel_table(path, CHANNEL_TABLE_VERSION + 1, "re-collect the dataset")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("data/world/manifest.json: "), "{err}");
        assert!(
            err.contains(&format!("version {}", CHANNEL_TABLE_VERSION + 1)),
            "{err}"
        );
        assert!(
            err.contains(&format!("this build has version {CHANNEL_TABLE_VERSION}")),
            "{err}"
        );
        assert!(err.ends_with("re-collect the dataset"), "{err}");
    }
}
