//! `tarmac eval-ego --data DIR [--model FILE] [--json]`: location and rotation MAE of an ego model
//! over a 10-step horizon on the train and test splits, by horizon, speed and steering (SPEC §9);
//! optionally under the simulator expert's actions, and the figures of thesis Fig. 4.2, 4.4, 4.5.

use std::path::PathBuf;

use clap::Args;
use rand::SeedableRng;
use tarmac_learn::data::{Dataset, Episode, Split, windows};
use tarmac_learn::eval::{evaluate, metrics, most_turning_start, rollout, sequence_mae};
use tarmac_learn::plot::{plot_episode, plot_rollout};
use tarmac_learn::train::{LoadedModel, load_model_file};
use tarmac_learn::truth::{WorldTruth, driven_episode};
use tarmac_sim::scenario::Scenario;

use crate::town::resolve_town;

/// Arguments of `tarmac eval-ego`.
#[derive(Args)]
pub struct EvalEgoArgs {
    /// Dataset directory (with manifest.json).
    #[arg(long)]
    data: PathBuf,
    /// Model file (`ego.json`, `ego.safetensors`, `ego_residual.json`, ...); defaults to the
    /// shipped assets/models/ego/ego.json.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Main horizon in steps.
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Also evaluate on this many episodes of the simulator's expert driving random routes
    /// (realistic actions; 400 steps each) in --expert-town.
    #[arg(long, default_value_t = 0)]
    expert_episodes: usize,
    /// Town of the expert episodes and of the expert rollout figure.
    #[arg(long, default_value = "Town01")]
    expert_town: String,
    /// Who drives the --expert-episodes: `expert`, or any agent of `tarmac agents` (a planner
    /// agent gives its own closed loop: the states it visits under the actions it executes).
    #[arg(long, default_value = "expert")]
    driver: String,
    /// Write figures into this directory: the longest test episode (Fig. 4.2), a 3 s open-loop
    /// rollout under its random actions (Fig. 4.4) and one under the expert's actions (Fig. 4.5),
    /// each over the stretch with the most turning (among the test episodes, and among at least 5
    /// expert episodes).
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Print one JSON object (`location_mae_m`, `rotation_mae`, `horizon`, `samples`, breakdowns)
    /// instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// Steps of each expert episode.
const EXPERT_STEPS: usize = 400;
/// Expert episodes searched for the expert rollout figure.
const PLOT_EXPERT_EPISODES: usize = 5;
/// Seed of the expert episodes' routes and traffic.
const EXPERT_SEED: u64 = 0x00e4_be27;
/// Steps of the rollout figures (3 s).
const ROLLOUT_STEPS: usize = 60;

fn expert_episodes(town: &str, n: usize, driver: &str) -> anyhow::Result<Vec<Episode>> {
    let xodr = resolve_town(town)?;
    let truth = WorldTruth::load(town.to_string(), &xodr, Scenario::default())?;
    let registry = crate::cmd::agents::registry();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(EXPERT_SEED);
    (0..n as u64)
        .map(|k| {
            let mut world = truth.spawn(&mut rng)?;
            let mut agent = registry.build(driver, EXPERT_SEED + k)?;
            Ok(driven_episode(&mut world, agent.as_mut(), EXPERT_STEPS))
        })
        .collect()
}

fn rollout_figure(
    model: &LoadedModel,
    ep: &Episode,
    t0: usize,
    dt: f64,
    what: &str,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    let (truth, pred) = rollout(model, ep, t0, ROLLOUT_STEPS);
    let (loc, rot) = sequence_mae(&truth, &pred);
    plot_rollout(
        &truth,
        &pred,
        dt,
        &format!(
            "ego model vs truth, {what}, {:.1} s open loop: location MAE {:.2} cm, rotation MAE {:.4}",
            truth.len().saturating_sub(1) as f64 * dt,
            loc * 100.0,
            rot
        ),
        path,
    )?;
    Ok(())
}

/// The episode and start of the `ROLLOUT_STEPS` stretch with the most turning among `eps`.
fn most_turning<'a>(eps: impl Iterator<Item = &'a Episode>) -> Option<(&'a Episode, usize)> {
    eps.map(|ep| {
        let (t0, turn) = most_turning_start(ep, ROLLOUT_STEPS);
        (ep, t0, turn)
    })
    .max_by(|a, b| a.2.total_cmp(&b.2))
    .map(|(ep, t0, _)| (ep, t0))
}

/// Runs `tarmac eval-ego`.
pub fn run(args: EvalEgoArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.horizon > 0, "--horizon must be positive");
    tarmac_learn::limits::at_most(
        "--expert-episodes",
        args.expert_episodes,
        tarmac_learn::limits::MAX_EPISODES,
    )
    .map_err(anyhow::Error::msg)?;
    // An unknown driver fails here, before any work.
    crate::cmd::agents::registry().get(&args.driver)?;
    let model = match &args.model {
        Some(path) => load_model_file(path)?,
        None => LoadedModel::Bicycle(tarmac_learn::shipped_ego_model()?),
    };
    let data = Dataset::load(&args.data)?;
    let mut report = evaluate(&model, &data, args.horizon);
    anyhow::ensure!(
        report.samples > 0,
        "{}: no test window of {} steps",
        args.data.display(),
        args.horizon
    );
    let want_expert = if args.plots.is_some() {
        args.expert_episodes.max(PLOT_EXPERT_EPISODES)
    } else {
        args.expert_episodes
    };
    let experts = if want_expert > 0 {
        expert_episodes(&args.expert_town, want_expert, &args.driver)?
    } else {
        Vec::new()
    };
    if args.expert_episodes > 0 {
        let eps: Vec<&Episode> = experts.iter().collect();
        report.expert = Some(metrics(&model, &windows(&eps, args.horizon)));
        report.driver = Some(args.driver.clone());
    }
    if let Some(dir) = &args.plots {
        let dt = data.manifest.dt;
        let test = data.split(Split::Test);
        if let Some(ep) = test.iter().max_by_key(|e| e.len()) {
            plot_episode(
                ep,
                dt,
                "random-action episode (test split)",
                &dir.join("episode.png"),
            )?;
        }
        if let Some((ep, t0)) = most_turning(test.iter().copied()) {
            rollout_figure(
                &model,
                ep,
                t0,
                dt,
                "random actions",
                &dir.join("rollout_random.png"),
            )?;
        }
        if let Some((ep, t0)) = most_turning(experts.iter()) {
            rollout_figure(
                &model,
                ep,
                t0,
                dt,
                "expert actions",
                &dir.join("rollout_expert.png"),
            )?;
        }
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_markdown());
        if let Some(dir) = &args.plots {
            println!("figures in {}", dir.display());
        }
    }
    Ok(())
}
