//! Standard output and standard error for the whole CLI.
//!
//! `main.rs` shadows `print!`, `println!` and `eprintln!` with macros that come here, so every
//! command's output goes through one place. std's macros panic when a write fails ("failed
//! printing to stdout: No space left on device"); these record the first failure instead, stop
//! writing, and let `main` turn it into the exit status once the command is done:
//!
//! - a closed pipe (`tarmac … | head -1`) ends quietly. With SIGPIPE at its default (see `main`)
//!   the kernel ends the process on the write, as it does for other Unix tools; where SIGPIPE is
//!   blocked the write fails with `EPIPE` and the exit status is the same 128 + 13 = 141;
//! - any other failure (`> /dev/full`) is an error message on stderr and exit status 1.
//!
//! A closed stdout (`>&-`) is no failure: std treats a missing descriptor as a sink.

use std::fmt;
use std::io::{self, Write};
use std::sync::Mutex;

/// The first failed write to stdout, if any; later writes are skipped.
static STDOUT_FAILURE: Mutex<Option<io::Error>> = Mutex::new(None);

/// What became of the command's standard output.
#[derive(Debug)]
pub enum Outcome {
    /// Every write reached stdout.
    Written,
    /// The reader closed the pipe; the command ends quietly.
    BrokenPipe,
    /// A write failed otherwise (a full device, an I/O error): reported as an error.
    Failed(io::Error),
}

/// Writes `args` to stdout unless an earlier write failed; records the first failure.
pub fn print(args: fmt::Arguments<'_>) {
    let mut failure = STDOUT_FAILURE.lock().unwrap_or_else(|e| e.into_inner());
    if failure.is_some() {
        return;
    }
    if let Err(e) = io::stdout().lock().write_fmt(args) {
        *failure = Some(e);
    }
}

/// Writes `args` to stderr. A failure is dropped: there is nowhere left to report it.
pub fn eprint(args: fmt::Arguments<'_>) {
    let _ = io::stderr().lock().write_fmt(args);
}

/// Flushes stdout and says what became of everything written to it.
pub fn finish() -> Outcome {
    let mut failure = STDOUT_FAILURE.lock().unwrap_or_else(|e| e.into_inner());
    if failure.is_none()
        && let Err(e) = io::stdout().lock().flush()
    {
        *failure = Some(e);
    }
    match failure.take() {
        None => Outcome::Written,
        Some(e) if e.kind() == io::ErrorKind::BrokenPipe => Outcome::BrokenPipe,
        Some(e) => Outcome::Failed(e),
    }
}
