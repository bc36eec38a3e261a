//! The error type of the loader.

use thiserror::Error;

/// Why an OpenDRIVE file could not be loaded.
///
/// Every variant names the file (as given to the loader); errors about the content also give the
/// 1-based line of the offending element and the element with its enclosing road or junction, e.g.
/// `Town01.xodr:1234: <geometry> in road 17: missing attribute 'hdg'`.
#[derive(Debug, Error)]
pub enum MapError {
    /// The file could not be read from disk.
    // The cause is in the message and not chained as a `source`, so `{:#}` prints it once.
    #[error("{file}: cannot read: {cause}")]
    Io {
        /// The file name.
        file: String,
        /// The underlying I/O error.
        cause: std::io::Error,
    },
    /// The file holds no text at all (or only white space).
    #[error("{file}: empty file (expected an OpenDRIVE XML document)")]
    Empty {
        /// The file name.
        file: String,
    },
    /// The bytes are not UTF-8 text (a binary file, or another encoding).
    #[error(
        "{file}: not UTF-8 text (invalid byte at offset {offset}); expected an OpenDRIVE XML document"
    )]
    NotUtf8 {
        /// The file name.
        file: String,
        /// Byte offset of the first invalid byte.
        offset: usize,
    },
    /// The text is not well-formed XML (truncated, unbalanced tags, ...).
    #[error("{file}:{line}:{column}: malformed XML: {message}")]
    Xml {
        /// The file name.
        file: String,
        /// 1-based line of the problem.
        line: u32,
        /// 1-based column of the problem.
        column: u32,
        /// The XML parser's description.
        message: String,
    },
    /// The network is valid but far larger than any real map (see
    /// [`crate::MAX_LANE_SAMPLES`]).
    #[error("{file}: network too large: {message}")]
    TooLarge {
        /// The file name.
        file: String,
        /// What exceeded the bound.
        message: String,
    },
    /// The XML is well-formed but not valid OpenDRIVE as this loader needs it.
    #[error("{file}:{line}: {element}: {message}")]
    Invalid {
        /// The file name.
        file: String,
        /// 1-based line of the offending element.
        line: u32,
        /// The element and where it sits, e.g. `<geometry> in road 17`.
        element: String,
        /// What is wrong, e.g. `missing attribute 'hdg'`.
        message: String,
    },
}
