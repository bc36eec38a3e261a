//! `tarmac eval-ego --data DIR [--model FILE] [--json]`: location and rotation MAE of an ego model
//! over a 10-step horizon on the train and test splits, by horizon, speed and steering (SPEC §9),
//! and optionally the rollout figures of thesis Fig. 4.2 / 4.4.

use std::path::PathBuf;

use clap::Args;
use tarmac_learn::data::{Dataset, Split};
use tarmac_learn::eval::{evaluate, rollout, sequence_mae};
use tarmac_learn::plot::{plot_episode, plot_rollout};
use tarmac_learn::train::load_model_file;

/// Arguments of `tarmac eval-ego`.
#[derive(Args)]
pub struct EvalEgoArgs {
    /// Dataset directory (with manifest.json).
    #[arg(long)]
    data: PathBuf,
    /// Model file (`ego.json` or `ego.safetensors`); defaults to the shipped
    /// assets/models/ego/ego.json.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Main horizon in steps.
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Also write figures into this directory: a test episode (Fig. 4.2) and a 3 s open-loop
    /// rollout under its random actions (Fig. 4.4).
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Print one JSON object (`location_mae_m`, `rotation_mae`, `horizon`, `samples`, breakdowns)
    /// instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac eval-ego`.
pub fn run(args: EvalEgoArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.horizon > 0, "--horizon must be positive");
    let model = match &args.model {
        Some(path) => load_model_file(path)?,
        None => tarmac_learn::shipped_ego_model()?,
    };
    let data = Dataset::load(&args.data)?;
    let report = evaluate(&model, &data, args.horizon);
    anyhow::ensure!(
        report.samples > 0,
        "{}: no test window of {} steps",
        args.data.display(),
        args.horizon
    );
    if let Some(dir) = &args.plots {
        let test = data.split(Split::Test);
        let dt = data.manifest.dt;
        if let Some(ep) = test.iter().max_by_key(|e| e.len()) {
            plot_episode(ep, dt, "random-action episode (test split)", &dir.join("episode.png"))?;
            let (truth, pred) = rollout(&model, ep, 0, 60);
            let (loc, rot) = sequence_mae(&truth, &pred);
            plot_rollout(
                &truth,
                &pred,
                dt,
                &format!(
                    "ego model vs truth, random actions, {:.1} s open loop: location MAE {:.2} cm, rotation MAE {:.4}",
                    (truth.len().saturating_sub(1)) as f64 * dt,
                    loc * 100.0,
                    rot
                ),
                &dir.join("rollout_random.png"),
            )?;
        }
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.to_markdown());
    }
    Ok(())
}
