//! The resumable, shardable, parallel run over a suite's route × seed tasks.
//!
//! Tasks are numbered in a fixed order — routes in suite order, and for each route the seeds in
//! increasing order — and task `k` belongs to shard `k mod N`. Each task runs in its own world on
//! a rayon worker; its result depends only on the task (the episode seed comes from the global
//! seed and the route's key), so results are identical whatever the thread or shard count. A
//! task whose result file already exists is skipped (resume); results are written atomically,
//! so a killed run leaves only whole files, and nothing that exists is ever overwritten.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use tarmac_sim::scenario::TrafficLevel;

use crate::error::EvalError;
use crate::plan::{SeedRange, Shard, episode_seed};
use crate::result::{Protocol, RouteResult, result_path, write_atomic, write_json_atomic};
use crate::suite::{Suite, SuiteRoute};

/// What to run: one agent at one traffic level over seeds, one shard, into one directory.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The agent's registry name.
    pub agent: String,
    /// Traffic density.
    pub traffic: TrafficLevel,
    /// Collision protocol.
    pub protocol: Protocol,
    /// Global seeds.
    pub seeds: SeedRange,
    /// This process's shard.
    pub shard: Shard,
    /// Worker threads (0: one per core).
    pub jobs: usize,
    /// Output directory.
    pub out: PathBuf,
    /// Draw a progress bar on stderr (indicatif hides it when stderr is not a terminal).
    pub progress: bool,
}

/// One episode to drive: everything an episode runner needs to know.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeSpec<'a> {
    /// The agent's registry name.
    pub agent: &'a str,
    /// Traffic density.
    pub traffic: TrafficLevel,
    /// Collision protocol.
    pub protocol: Protocol,
    /// The suite's name.
    pub suite: &'a str,
    /// The route (with its town).
    pub route: &'a SuiteRoute,
    /// The route's map.
    pub map: &'a std::sync::Arc<tarmac_map::RoadNetwork>,
    /// The global seed.
    pub seed: u64,
    /// The world's seed ([`episode_seed`] of the global seed and `SUITE/ROUTE_ID`).
    pub episode_seed: u64,
}

/// One route × seed of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Task {
    /// The task's number in the run's fixed order (what sharding uses).
    pub number: usize,
    /// Index of the route in the suite.
    pub route: usize,
    /// The global seed.
    pub seed: u64,
    /// The world's seed.
    pub episode_seed: u64,
    /// Where its result goes.
    pub path: PathBuf,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSummary {
    /// Tasks of the whole run (all shards).
    pub total: usize,
    /// Tasks of this shard.
    pub in_shard: usize,
    /// Tasks of this shard skipped because their result existed.
    pub skipped: usize,
    /// Tasks driven now.
    pub ran: usize,
}

/// Every task of the run (all shards), in the fixed order.
pub fn tasks(suite: &Suite, cfg: &RunConfig) -> Vec<Task> {
    let mut out = Vec::new();
    for (i, r) in suite.routes.iter().enumerate() {
        let key = suite.route_key(i);
        for seed in cfg.seeds.iter() {
            out.push(Task {
                number: out.len(),
                route: i,
                seed,
                episode_seed: episode_seed(seed, &key),
                path: result_path(
                    &cfg.out,
                    &cfg.agent,
                    cfg.traffic,
                    cfg.protocol,
                    &suite.name,
                    &r.id,
                    seed,
                ),
            });
        }
    }
    out
}

/// Checks that `out` exists or can be created, can be listed and can be written (by writing and
/// removing a probe file), before any work starts.
pub fn check_output_dir(out: &Path) -> Result<(), EvalError> {
    std::fs::create_dir_all(out)
        .map_err(|e| EvalError::io("cannot create output directory", out, e))?;
    std::fs::read_dir(out).map_err(|e| EvalError::io("cannot read output directory", out, e))?;
    let probe = out.join(format!(".write-probe-{}", std::process::id()));
    write_atomic(&probe, b"").map_err(|_| {
        EvalError::io(
            "cannot write into output directory",
            out,
            std::io::Error::new(std::io::ErrorKind::PermissionDenied, "write test failed"),
        )
    })?;
    match std::fs::remove_file(&probe) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(EvalError::io("cannot remove", &probe, e))
        }
        _ => Ok(()),
    }
}

/// The most worker threads `--jobs` may ask for.
pub const MAX_JOBS: usize = 1024;

/// Runs this shard's missing tasks with `episode`, writing one result file per task.
///
/// Before anything runs: the output directory is checked, and every existing result of the shard
/// is read, so a corrupt file is an error up front ([`EvalError::BadResult`]), never silently
/// replaced. The first failing episode stops the run (results already written stay).
pub fn run_tasks<F>(suite: &Suite, cfg: &RunConfig, episode: F) -> Result<RunSummary, EvalError>
where
    F: Fn(&EpisodeSpec) -> Result<RouteResult, EvalError> + Sync,
{
    check_output_dir(&cfg.out)?;
    let all = tasks(suite, cfg);
    let total = all.len();
    let mine: Vec<Task> = all
        .into_iter()
        .filter(|t| cfg.shard.owns(t.number))
        .collect();
    let in_shard = mine.len();
    let mut pending = Vec::new();
    for t in mine {
        let exists = t
            .path
            .try_exists()
            .map_err(|e| EvalError::io("cannot read", &t.path, e))?;
        if exists {
            RouteResult::read(&t.path)?;
        } else {
            pending.push(t);
        }
    }
    let skipped = in_shard - pending.len();
    let bar = if cfg.progress {
        ProgressBar::new(pending.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} routes, eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    if cfg.jobs > MAX_JOBS {
        return Err(EvalError::ThreadPool {
            jobs: cfg.jobs,
            what: format!("at most {MAX_JOBS} are allowed"),
        });
    }
    // Never more threads than tasks: `--jobs 64` for four tasks starts four.
    let threads = if cfg.jobs == 0 {
        0
    } else {
        cfg.jobs.min(pending.len().max(1))
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| EvalError::ThreadPool {
            jobs: cfg.jobs,
            what: e.to_string(),
        })?;
    pool.install(|| {
        pending.par_iter().with_max_len(1).try_for_each(|t| {
            let route = &suite.routes[t.route];
            let map = suite
                .maps
                .get(&route.town)
                .ok_or_else(|| EvalError::Episode {
                    route: suite.route_key(t.route),
                    seed: t.seed,
                    what: format!("the suite has no map of {}", route.town),
                })?;
            let spec = EpisodeSpec {
                agent: &cfg.agent,
                traffic: cfg.traffic,
                protocol: cfg.protocol,
                suite: &suite.name,
                route,
                map,
                seed: t.seed,
                episode_seed: t.episode_seed,
            };
            let start = Instant::now();
            let mut result = episode(&spec)?;
            result.wall_s = start.elapsed().as_secs_f64();
            write_json_atomic(&t.path, &result)?;
            bar.set_message(format!("{} seed {}", suite.route_key(t.route), t.seed));
            bar.inc(1);
            Ok::<(), EvalError>(())
        })
    })?;
    bar.finish_and_clear();
    Ok(RunSummary {
        total,
        in_shard,
        skipped,
        ran: pending.len(),
    })
}
