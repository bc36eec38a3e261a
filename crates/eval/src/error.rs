//! Errors of the evaluation harness. Every variant names the file, route, argument or
//! environment variable at fault, so the CLI can print it as is. The underlying error is part of
//! the message (fields named `cause`, not exposed as `source()`), so that printing the error
//! chain does not repeat it.

use std::path::PathBuf;

use tarmac_drive::DriveError;
use thiserror::Error;

/// Everything that can go wrong while resolving a suite, running routes or merging results.
#[derive(Debug, Error)]
pub enum EvalError {
    /// `--agent` names no agent of the registry ([`DriveError::UnknownDriver`], which lists the
    /// registered names), or the registry's error as it is.
    #[error(transparent)]
    Driver(#[from] DriveError),
    /// A suite argument is neither a known suite nor a readable route file.
    #[error(
        "'{arg}' is neither a suite (lb1-devtest, lb1-training, random-<TOWN>-<N>) nor a readable route file{hint}"
    )]
    UnknownSuite {
        /// The argument as given.
        arg: String,
        /// Extra detail (e.g. the I/O error), empty or starting with ": ".
        hint: String,
    },
    /// `random-<TOWN>-<N>` with a bad town or count.
    #[error("suite '{arg}': {what}")]
    BadRandomSuite {
        /// The argument as given.
        arg: String,
        /// What is wrong.
        what: String,
    },
    /// `FILE.xml:ID` names an id the file does not have.
    #[error("{file}: no route with id '{id}' (ids in the file: {})", available.join(", "))]
    RouteNotFound {
        /// The route file.
        file: String,
        /// The id asked for.
        id: String,
        /// The ids the file has.
        available: Vec<String>,
    },
    /// A route file is empty.
    #[error("{file}: the file has no <route> elements")]
    NoRoutes {
        /// The route file.
        file: String,
    },
    /// Reading or planning a route failed (the message names file, line and waypoint).
    #[error("{context}: {cause}")]
    Route {
        /// Which suite route was being prepared.
        context: String,
        /// The routing error (boxed: it is large).
        cause: Box<tarmac_route::RouteError>,
    },
    /// A town's map could not be loaded.
    #[error("town {town} ({}): {cause}", path.display())]
    Map {
        /// The town name.
        town: String,
        /// The map file.
        path: PathBuf,
        /// The loader's error (boxed: it is large).
        cause: Box<tarmac_map::MapError>,
    },
    /// A `--shard` value or a shard environment variable is malformed or out of range.
    #[error("bad shard {source_name} = '{value}': {what}")]
    BadShard {
        /// Where the value came from (`--shard` or an environment variable's name).
        source_name: String,
        /// The value.
        value: String,
        /// What is wrong.
        what: String,
    },
    /// A `--seeds` value is malformed or empty.
    #[error("bad --seeds '{value}': {what}")]
    BadSeeds {
        /// The value.
        value: String,
        /// What is wrong.
        what: String,
    },
    /// A file-system operation failed.
    #[error("{op} {}: {cause}", path.display())]
    Io {
        /// What was being done ("cannot read", "cannot write", ...).
        op: &'static str,
        /// The path.
        path: PathBuf,
        /// The I/O error.
        cause: std::io::Error,
    },
    /// A result file exists but is not a valid result.
    #[error("{}: not a valid result file ({what}); delete it to run that route again", path.display())]
    BadResult {
        /// The file.
        path: PathBuf,
        /// What serde said.
        what: String,
    },
    /// Two result directories that cannot be compared pairwise.
    #[error("{}: {what}", dir.display())]
    Compare {
        /// The directory at fault.
        dir: PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// `eval merge` found nothing to merge.
    #[error("no result files under {}", dir.display())]
    NoResults {
        /// The directory searched.
        dir: PathBuf,
    },
    /// One episode could not be set up or run (world construction, agent construction).
    #[error("route {route} seed {seed}: {what}")]
    Episode {
        /// `suite/id` of the route.
        route: String,
        /// The global seed.
        seed: u64,
        /// What went wrong.
        what: String,
    },
    /// The worker thread pool could not be built.
    #[error("cannot start {jobs} worker threads: {what}")]
    ThreadPool {
        /// Threads asked for.
        jobs: usize,
        /// rayon's message.
        what: String,
    },
}

impl EvalError {
    /// An [`EvalError::Io`] for `path`.
    pub(crate) fn io(op: &'static str, path: impl Into<PathBuf>, cause: std::io::Error) -> Self {
        EvalError::Io {
            op,
            path: path.into(),
            cause,
        }
    }
}
