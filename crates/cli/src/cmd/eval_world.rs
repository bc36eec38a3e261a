//! `tarmac eval-world --data DIR [--model DIR]... [--json]`: per-class IoU, precision, recall and
//! F1 of world models over a 10-step prediction horizon on the test split, for all, straight and
//! turning windows, in the thesis's table layout (Appendix A.1/A.2); optionally the persistence
//! and constant-velocity baselines on the same windows and the picture of thesis Fig. 4.6.

use std::path::PathBuf;

use clap::Args;
use tarmac_learn::data::Split;
use tarmac_learn::world::data::{WorldDataset, world_windows};
use tarmac_learn::world::eval::{
    Predictor, Threshold, eval_world, markdown_table, save_prediction_figure, spec_for,
};
use tarmac_learn::world::train::WorldModelFile;

use crate::town::assets_dir;

/// Arguments of `tarmac eval-world`.
#[derive(Args)]
pub struct EvalWorldArgs {
    /// Dataset directory (with manifest.json) from `tarmac collect world`.
    #[arg(long)]
    data: PathBuf,
    /// Model directories (with world.json), repeatable; defaults to every model shipped under
    /// assets/models/world/.
    #[arg(long)]
    model: Vec<PathBuf>,
    /// Prediction horizon of the evaluation (the thesis evaluates every model at 10).
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Split to evaluate on.
    #[arg(long, default_value = "test")]
    split: String,
    /// At most this many windows per model (evenly spaced over the split).
    #[arg(long, default_value_t = 400)]
    max_windows: usize,
    /// Write the Fig. 4.6 picture of the first model (two straight and one turning window) here.
    #[arg(long)]
    figure: Option<PathBuf>,
    /// Read each channel's output at the threshold where the probability it stands for is 0.5,
    /// `w / (1 + w)` for its BCE positive weight `w`, instead of at 0.5 (the thesis's reading).
    #[arg(long)]
    calibrated: bool,
    /// After each model, rows for two baselines on the same windows: the newest context frame
    /// repeated over the horizon (persistence), and its vehicles moved on at the velocity they
    /// were tracked at, frame by frame over up to the last 0.95 s (constant velocity).
    #[arg(long)]
    baseline: bool,
    /// Print one JSON object per model instead of Markdown tables.
    #[arg(long)]
    json: bool,
}

/// The models shipped in `assets/models/world/*/world.json`, sorted by name.
fn shipped_models() -> anyhow::Result<Vec<PathBuf>> {
    let root = assets_dir().join("models").join("world");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&root)
        .map_err(|e| anyhow::anyhow!("{}: {e}", root.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("world.json").is_file())
        .collect();
    dirs.sort();
    anyhow::ensure!(!dirs.is_empty(), "no world models under {}", root.display());
    Ok(dirs)
}

/// Runs `tarmac eval-world`.
pub fn run(args: EvalWorldArgs) -> anyhow::Result<()> {
    let split = match args.split.as_str() {
        "train" => Split::Train,
        "val" => Split::Val,
        "test" => Split::Test,
        other => anyhow::bail!("unknown split `{other}` (train, val or test)"),
    };
    if args.max_windows == 0 {
        anyhow::bail!("--max-windows must be at least 1");
    }
    anyhow::ensure!(args.horizon > 0, "--horizon must be positive");
    let models = if args.model.is_empty() {
        shipped_models()?
    } else {
        args.model.clone()
    };
    let data = WorldDataset::load(&args.data)?;
    let device = tarmac_learn::inference_device();
    let mut reports = Vec::new();
    let predictors: &[Predictor] = if args.baseline {
        &[
            Predictor::Model,
            Predictor::LastFrame,
            Predictor::ConstantVelocity,
        ]
    } else {
        &[Predictor::Model]
    };
    let threshold = if args.calibrated {
        Threshold::Calibrated
    } else {
        Threshold::Half
    };
    for dir in &models {
        for &predictor in predictors {
            let report = eval_world(
                &data,
                &args.data,
                dir,
                predictor,
                threshold,
                split,
                args.horizon,
                args.max_windows,
                &device,
            )?;
            if args.json {
                println!("{}", serde_json::to_string(&report)?);
            }
            reports.push(report);
        }
    }
    if !args.json {
        for group in ["all", "straight", "turning"] {
            println!(
                "### {group} windows ({} split, horizon {})\n",
                split.name(),
                args.horizon
            );
            println!("{}", markdown_table(&reports, group));
        }
    }
    if let Some(path) = &args.figure {
        let (file, model) = WorldModelFile::load(&models[0], &device)?;
        let spec = spec_for(&file, &data, &args.data, args.horizon)?;
        let windows = world_windows(&data, split, &spec);
        let straight = windows.iter().filter(|w| !w.turning);
        let turning = windows.iter().filter(|w| w.turning);
        let n_straight = straight.clone().count();
        let mut picks: Vec<_> = straight
            .enumerate()
            .filter(|(k, _)| *k == n_straight / 3 || *k == 2 * n_straight / 3)
            .map(|(_, w)| *w)
            .collect();
        picks.extend(turning.skip(1).take(1).copied());
        anyhow::ensure!(!picks.is_empty(), "no windows to draw");
        save_prediction_figure(
            &data,
            &args.data,
            (&file, &model),
            &picks,
            (args.horizon, threshold),
            4,
            path,
        )?;
        if !args.json {
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}
