//! `tarmac`: the command-line front end of the Tarmac toolkit (SPEC §9).
//!
//! Each subcommand lives in its own module under `src/cmd/`; this file only parses
//! arguments and dispatches. Errors are reported with `anyhow` and exit code 1.

use clap::{Parser, Subcommand};

// Every command prints through `out`, never through std's macros, which panic on a failed write
// (a full device, a closed pipe). Defined before the modules so these names shadow std's there.
macro_rules! print {
    ($($arg:tt)*) => { $crate::out::print(format_args!($($arg)*)) };
}
macro_rules! println {
    () => { $crate::out::print(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::print(format_args!("{}\n", format_args!($($arg)*))) };
}
macro_rules! eprintln {
    () => { $crate::out::eprint(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::eprint(format_args!("{}\n", format_args!($($arg)*))) };
}

mod cmd;
mod out;
mod town;

/// Model-based urban driving on CARLA's towns, embedded and fast.
#[derive(Parser)]
#[command(name = "tarmac", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect and render road networks.
    #[command(subcommand)]
    Map(cmd::map::MapCommand),
    /// List the agents `drive` and `eval` know (the driver registry).
    Agents(cmd::agents::AgentsArgs),
    /// Drive one episode with an agent on a route (writes DIR/summary.json).
    Drive(cmd::drive::DriveArgs),
    /// Plan routes over the lane graph (A*): dense waypoints, commands, sparse targets.
    #[command(subcommand)]
    Route(cmd::route::RouteCommand),
    /// Render bird's-eye-view frames of described scenes.
    #[command(subcommand)]
    Bev(cmd::bev::BevCommand),
    /// Evaluate the differentiable driving cost and its gradient.
    #[command(subcommand)]
    Cost(cmd::cost::CostCommand),
    /// Closed-loop evaluation on route suites (Leaderboard 1.0 scores), and `eval merge`.
    Eval(cmd::eval::EvalArgs),
    /// Collect training data (random-action ego episodes).
    #[command(subcommand)]
    Collect(cmd::collect::CollectCommand),
    /// Train forward models (the ego kinematic bicycle).
    #[command(subcommand)]
    Train(cmd::train::TrainCommand),
    /// Evaluate an ego forward model: location / rotation MAE over the horizon (SPEC §9).
    EvalEgo(cmd::eval_ego::EvalEgoArgs),
    /// Score the gradient MPC's plans against the expert under the hand and the learned cost
    /// weights, on every state of some datasets (first-action error, trajectory L2).
    EvalWeights(cmd::eval_weights::EvalWeightsArgs),
    /// Evaluate world models: per-class IoU, precision, recall, F1 over the prediction horizon.
    EvalWorld(cmd::eval_world::EvalWorldArgs),
    /// Replay an `eval` result and say why the ego stood still or collided (who it waited for,
    /// and why they did; lights, junction reservations, wait-for cycles), with BEV pictures.
    Explain(cmd::explain::ExplainArgs),
    /// The embedded default main job: an MPC drive on Town01 with a GIF, a timelapse and scores.
    Demo(cmd::demo::DemoArgs),
    /// Benchmark a hot path; `--json` prints one object per result.
    Bench(cmd::bench::BenchArgs),
}

fn main() -> std::process::ExitCode {
    restore_default_sigpipe();
    // clap would exit with code 2 on bad arguments; SPEC §9 asks for 1 on every failure.
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) if err.use_stderr() => {
            let _ = err.print();
            return std::process::ExitCode::FAILURE;
        }
        // `--help` and `--version` go to stdout, through `out` like everything else.
        Err(err) => {
            print!("{}", err.render());
            return exit_status(false);
        }
    };
    // A `TARMAC_SIMD` the CPU cannot run is an error before any work starts.
    if let Err(err) = tarmac_cost::Kernel::from_env() {
        eprintln!("error: {err}");
        return std::process::ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Agents(a) => cmd::agents::run(a),
        Command::Map(c) => cmd::map::run(c),
        Command::Drive(a) => cmd::drive::run(a),
        Command::Route(c) => cmd::route::run(c),
        Command::Bev(c) => cmd::bev::run(c),
        Command::Cost(c) => cmd::cost::run(c),
        Command::Eval(c) => cmd::eval::run(c),
        Command::Collect(c) => cmd::collect::run(c),
        Command::Train(c) => cmd::train::run(c),
        Command::EvalEgo(c) => cmd::eval_ego::run(c),
        Command::Explain(a) => cmd::explain::run(a),
        Command::EvalWeights(c) => cmd::eval_weights::run(c),
        Command::EvalWorld(c) => cmd::eval_world::run(c),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Bench(a) => cmd::bench::run(a),
    };
    let failed = match result {
        Ok(()) => false,
        Err(err) => {
            eprintln!("error: {}", error_message(&err));
            true
        }
    };
    exit_status(failed)
}

/// `err` and its causes joined by `: ` (what `{:#}` prints), leaving out a cause whose text the
/// message already holds: many errors name their cause in their own message and chain it too,
/// which printed "(os error 2): No such file or directory (os error 2)" twice over.
fn error_message(err: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    message
}

/// The exit status once the command is done: 1 when it `failed` or stdout could not take its
/// output, quiet 141 when the reader closed the pipe (see `out`), 0 otherwise.
fn exit_status(failed: bool) -> std::process::ExitCode {
    match out::finish() {
        out::Outcome::Written if !failed => std::process::ExitCode::SUCCESS,
        out::Outcome::Written => std::process::ExitCode::FAILURE,
        // 128 + SIGPIPE, the status a shell reports for a reader that went away.
        out::Outcome::BrokenPipe => std::process::ExitCode::from(141),
        out::Outcome::Failed(e) => {
            eprintln!("error: writing to standard output: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Lets `tarmac … | head` end quietly, as other Unix tools do, instead of panicking in `println!`
/// when the reader closes the pipe (Rust ignores SIGPIPE by default).
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        // As a library error naming its cause in its message and chaining it too.
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let err = anyhow::Error::new(io)
            .context("a.xodr: cannot read: entity not found")
            .context("loading the town");
        assert_eq!(
            error_message(&err),
            "loading the town: a.xodr: cannot read: entity not found"
        );
        let plain: anyhow::Result<()> =
            Err(std::io::Error::other("disk on fire")).context("writing x");
        assert_eq!(
            error_message(&plain.unwrap_err()),
            "writing x: disk on fire"
        );
    }
}
