//! `tarmac eval` (closed-loop evaluation of an agent on a route suite) and `tarmac eval merge`
//! (the results table), SPEC §6 and §9. The harness is `tarmac-eval`; this module parses
//! arguments, holds the agent registry and prints.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::{Args, Subcommand};
use tarmac_eval::{
    Assets, Protocol, RESULTS_CSV, RESULTS_JSON, RESULTS_MD, RUNS_DIR, RunConfig, SeedRange, Shard,
    Suite, SuiteSpec, check_output_dir, evaluate, markdown, merge_dir,
};
use tarmac_sim::scenario::{Scenario, TrafficLevel};

use crate::town::assets_dir;

/// `tarmac eval ...`: run a suite, or `tarmac eval merge DIR`.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalArgs {
    #[command(subcommand)]
    command: Option<EvalCommand>,
    #[command(flatten)]
    run: RunArgs,
}

/// Subcommands of `tarmac eval`.
#[derive(Subcommand)]
enum EvalCommand {
    /// Aggregate a directory's results into results.md, results.csv and results.json.
    Merge(MergeArgs),
    /// Compare two directories pair by pair (same routes, seeds, traffic): each side's scores
    /// on the shared pairs and the mean DS difference with its bootstrap 95 % interval.
    Compare(CompareArgs),
}

/// Arguments of `tarmac eval compare`.
#[derive(Args)]
struct CompareArgs {
    /// The baseline's output directory (one agent per suite and traffic).
    before: PathBuf,
    /// The other output directory.
    after: PathBuf,
    /// Print the comparisons as JSON instead of a Markdown table.
    #[arg(long)]
    json: bool,
}

/// Runs every route × seed of a suite with one agent, one JSON result per run.
#[derive(Args)]
struct RunArgs {
    /// The agent (`tarmac agents` lists them); `NAME@no-curve-speed,no-throttle-cut,no-steer-limit,no-stop-signs,no-recovery`
    /// switches hand rules off.
    #[arg(long, required = true)]
    agent: Option<String>,
    /// lb1-devtest, lb1-training, random-<TOWN>-<N>, FILE.xml or FILE.xml:ID.
    #[arg(long, required = true)]
    routes: Option<String>,
    /// Traffic density: empty, regular or dense.
    #[arg(long, default_value = "regular")]
    traffic: TrafficLevel,
    /// Global seeds: A..B (B excluded), A..=B, or S.
    #[arg(long, default_value = "0")]
    seeds: String,
    /// Output directory (results go to DIR/runs/...; existing results are kept and skipped).
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// This process's shard I/N (0-based). Default: TARMAC_SHARD, else Slurm's
    /// SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT, else Kubernetes' JOB_COMPLETION_INDEX with
    /// TARMAC_SHARD_COUNT, else 0/1. A bare N takes the index from Slurm or Kubernetes.
    #[arg(long)]
    shard: Option<String>,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// The thesis's protocol: halt each route at the first collision.
    #[arg(long)]
    halt_on_collision: bool,
    /// Print a JSON summary on stdout instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct MergeArgs {
    /// The output directory of one or more `tarmac eval` runs.
    dir: PathBuf,
    /// Print results.json on stdout instead of the Markdown table.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    match args.command {
        Some(EvalCommand::Merge(m)) => merge(m),
        Some(EvalCommand::Compare(c)) => compare(c),
        None => run_suite(args.run),
    }
}

fn run_suite(a: RunArgs) -> Result<()> {
    let (Some(agent), Some(routes), Some(out)) = (a.agent, a.routes, a.out) else {
        anyhow::bail!("tarmac eval needs --agent, --routes and --out (see --help)");
    };
    let registry = crate::cmd::agents::registry();
    registry.get(&agent)?;
    let seeds: SeedRange = a.seeds.parse()?;
    let shard = Shard::resolve(a.shard.as_deref(), |k| std::env::var(k).ok())?;
    let spec: SuiteSpec = routes.parse()?;
    check_output_dir(&out)?;
    let start = Instant::now();
    let suite = Suite::load(&spec, &Assets::under(assets_dir()))?;
    let cfg = RunConfig {
        agent: agent.clone(),
        traffic: a.traffic,
        protocol: if a.halt_on_collision {
            Protocol::HaltOnCollision
        } else {
            Protocol::Leaderboard
        },
        seeds,
        shard,
        jobs: a.jobs,
        out: out.clone(),
        progress: !a.json,
    };
    let summary = evaluate(&suite, &cfg, &registry, &Scenario::default())?;
    let wall_s = start.elapsed().as_secs_f64();
    if a.json {
        let v = serde_json::json!({
            "agent": agent,
            "suite": suite.name,
            "traffic": tarmac_eval::traffic_name(a.traffic),
            "seeds": seeds.to_string(),
            "shard": shard.to_string(),
            "total": summary.total,
            "in_shard": summary.in_shard,
            "skipped": summary.skipped,
            "ran": summary.ran,
            "wall_s": wall_s,
            "out": out,
        });
        println!("{v}");
        return Ok(());
    }
    let mut text = format!(
        "{agent} on {} ({} routes x {} seeds, {} traffic), shard {shard}: ran {}, skipped {} already done, of {} in this shard; {wall_s:.1} s\n",
        suite.name,
        suite.routes.len(),
        seeds.len(),
        tarmac_eval::traffic_name(a.traffic),
        summary.ran,
        summary.skipped,
        summary.in_shard,
    );
    text += &format!("results: {}\n", out.join(RUNS_DIR).display());
    if shard.count == 1 {
        let report = merge_dir(&out)?;
        text += &markdown(&report);
        text += &format!("tables: {}\n", out.join(RESULTS_MD).display());
    } else {
        text += &format!(
            "when every shard has finished: tarmac eval merge {}\n",
            out.display()
        );
    }
    print!("{text}");
    Ok(())
}

fn compare(c: CompareArgs) -> Result<()> {
    let comparisons = tarmac_eval::compare::compare_dirs(&c.before, &c.after)?;
    anyhow::ensure!(
        !comparisons.is_empty(),
        "{} and {} share no route × seed of one suite and traffic",
        c.before.display(),
        c.after.display()
    );
    if c.json {
        println!("{}", serde_json::to_string_pretty(&comparisons)?);
    } else {
        print!("{}", tarmac_eval::compare::markdown(&comparisons));
    }
    Ok(())
}

fn merge(m: MergeArgs) -> Result<()> {
    let report = merge_dir(&m.dir)?;
    if m.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}{} result files; wrote {}, {} and {} in {}",
            markdown(&report),
            report.files,
            RESULTS_MD,
            RESULTS_CSV,
            RESULTS_JSON,
            m.dir.display()
        );
    }
    Ok(())
}
