//! The error type of the BEV crate.

use std::path::PathBuf;

use thiserror::Error;

/// Why a BEV configuration, scene, file or image could not be used.
///
/// Every variant that concerns a file names it; variants about content name the place
/// (a JSON path such as `vehicles[3].yaw`, or a header field of an `.npy` file).
#[derive(Debug, Error)]
pub enum BevError {
    /// A [`crate::BevConfig`] value is out of range (zero size, non-finite resolution, ...).
    #[error("invalid BEV configuration: {0}")]
    Config(String),
    /// Reading or writing a file failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error (shown in the message, not chained, so it prints once).
        error: std::io::Error,
    },
    /// An `.npy` file does not hold a `[C, H, W]` array of 0/1 bytes.
    #[error("{}: not a BEV .npy array: {reason}", path.display())]
    Npy {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the header field or the offending byte.
        reason: String,
    },
    /// A scene description (SPEC §9 scene JSON) is malformed.
    #[error("{}: {place}: {reason}", path.display())]
    Scene {
        /// The file (or `<memory>` for scenes parsed from a string).
        path: PathBuf,
        /// Where in the document (e.g. `vehicles[2].length`, or `line 3 column 7`).
        place: String,
        /// What is wrong.
        reason: String,
    },
    /// Encoding an image (PNG or GIF) failed.
    #[error("{}: cannot encode image: {reason}", path.display())]
    Image {
        /// The file being written.
        path: PathBuf,
        /// The encoder's message.
        reason: String,
    },
    /// A frame's dynamic input is unusable (a non-finite ego pose or size).
    #[error("invalid frame input: {0}")]
    Input(String),
    /// Frames given to one image or timelapse do not have the same size, or a size is unusable.
    #[error("bad image size: {0}")]
    ImageSize(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = BevError> = std::result::Result<T, E>;
