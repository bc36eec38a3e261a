//! Closed-loop evaluation of driving agents on route suites, scored as CARLA Leaderboard 1.0
//! (SPEC §2 "Scoring", §6, §9): what `tarmac eval` and `tarmac eval merge` run.
//!
//! * **Suites** ([`SuiteSpec`]): `lb1-devtest`, `lb1-training` (the bundled Leaderboard 1.0
//!   files), `random-<TOWN>-<N>` (N seeded A* routes between random spawn points, 300 m – 1.5 km),
//!   or a route file `FILE.xml` / `FILE.xml:ID`. [`Suite::load`] plans every route up front.
//! * **Tasks**: every route × global seed ([`SeedRange`]). The world of a task is seeded by
//!   [`episode_seed`]`(seed, "SUITE/ROUTE_ID")`, so results do not depend on sharding, threads
//!   or order. [`Shard`] picks task `k` when `k mod N = I` (from `--shard` or the Slurm /
//!   Kubernetes environment, see [`Shard::resolve`]).
//! * **Runs** ([`run_tasks`]): the shard's missing tasks in parallel (rayon, one world per task)
//!   with a progress bar; one JSON [`RouteResult`] per task at
//!   `OUT/runs/AGENT/TRAFFIC[-halt]/SUITE/ROUTE_ID-seedSEED.json`, written atomically; existing
//!   results are skipped (resume) and never overwritten.
//! * **Merge** ([`merge_dir`]): per agent × traffic × protocol × suite, mean DS / RC / IS,
//!   infractions per km, blocked rate, written to `results.md`, `results.csv`, `results.json`.
//!
//! * **Agents** come from a [`tarmac_drive::Registry`] that the caller fills (the CLI adds the
//!   planners and the learned agents), so this crate does not depend on them; [`evaluate`] drives
//!   each task with the simulator's episode loop.
//!
//! Scoring itself (the penalty factors, completion, deviation, blocking, timeout) is the
//! simulator's [`tarmac_sim::scoring`]; this crate runs episodes and bookkeeps.

pub mod compare;
mod episode;
mod error;
pub mod explain;
mod merge;
mod plan;
mod result;
mod runner;
mod suite;

pub use episode::{drive, drive_watched, evaluate, evaluate_until};
pub use error::EvalError;
pub use merge::{
    Aggregate, MergeReport, RESULTS_CSV, RESULTS_JSON, RESULTS_MD, aggregate, csv, load_results,
    markdown, merge_dir,
};
pub use plan::{
    ENV_K8S_INDEX, ENV_SHARD, ENV_SHARD_COUNT, ENV_SLURM_COUNT, ENV_SLURM_ID, ENV_SLURM_MIN,
    MAX_SEEDS, SeedRange, Shard, episode_seed,
};
pub use result::{
    EndReason, Protocol, RUNS_DIR, RouteResult, path_component, result_path, traffic_name,
    write_atomic, write_json_atomic,
};
pub use runner::{
    EpisodeSpec, MAX_JOBS, RunConfig, RunSummary, Task, check_output_dir, run_tasks, tasks,
};
pub use suite::{
    Assets, LB1_DEVTEST_FILE, LB1_TRAINING_FILE, MAX_RANDOM_ROUTES, Suite, SuiteRoute, SuiteSpec,
};
