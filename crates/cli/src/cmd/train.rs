//! `tarmac train ego --data DIR --out DIR [--config FILE.toml] [--resume]`: fit the ego forward
//! model (Adam on the unrolled L1 loss of thesis eq. 4.13–4.17), with a progress bar.
//! `tarmac train world --data DIR --out DIR [--config FILE.toml] [--resume]`: train the world
//! model (the conditional VAE of thesis Fig. 4.3 on the unrolled BCE + β·KL loss).
//! `tarmac train policy --data DIR --out DIR [--config FILE.toml] [--resume]`: train the policy
//! network through the differentiable cost (thesis eq. 5.15–5.16) on a `collect world` dataset.
//! `tarmac train weights --data DIR[,DIR] --out DIR [--config FILE.toml] [--resume]`: learn the
//! cost's situational weight sets from the expert (maximum-entropy IOC, `tarmac_learn::weights`).

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tarmac_learn::data::Dataset;
use tarmac_learn::train::{TrainConfig, train_on};

/// What to train.
#[derive(Subcommand)]
pub enum TrainCommand {
    /// Fit the ego model (kinematic bicycle) to a dataset from `tarmac collect ego`.
    Ego(TrainEgoArgs),
    /// Train the world model (conditional VAE over BEV frames) on a dataset from
    /// `tarmac collect world`.
    World(TrainWorldArgs),
    /// Train the policy network through the cost (cost, cost + BC or BC) on a dataset from
    /// `tarmac collect world`, with the frozen ego and world models.
    Policy(TrainPolicyArgs),
    /// Learn the cost's situational weight sets from the expert's drives (maximum-entropy IOC) on
    /// datasets from `tarmac collect world --size 192`.
    Weights(TrainWeightsArgs),
}

/// Arguments of `tarmac train weights`.
#[derive(Args)]
pub struct TrainWeightsArgs {
    /// Dataset directories from `tarmac collect world --size 192` (comma-separated or repeated).
    #[arg(long, required = true, value_delimiter = ',')]
    data: Vec<PathBuf>,
    /// Output directory: weights.json, training.json, checkpoint/.
    #[arg(long)]
    out: PathBuf,
    /// Configuration (TOML; fields every, horizon, rounds, prior, anchor, lights_by_situation,
    /// hazard_floors, random_candidates, seed, threads); defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from OUT/checkpoint (same configuration and data; more rounds allowed).
    #[arg(long)]
    resume: bool,
    /// Print the training report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Arguments of `tarmac train policy`.
#[derive(Args)]
pub struct TrainPolicyArgs {
    /// Dataset directory (with manifest.json) from `tarmac collect world`; the samples the frozen
    /// world model makes of it are cached in DATA/policy-cache/.
    #[arg(long)]
    data: PathBuf,
    /// Output directory: policy.json, policy.safetensors, training.json, loss.png, checkpoint/.
    #[arg(long)]
    out: PathBuf,
    /// Training configuration (TOML; fields loss = "cost"|"cost+bc"|"bc", world_model, hidden,
    /// layers, batch_size, learning_rate, steps, val_every, val_samples, cost_scale, bc_weight,
    /// seed, [samples] horizon/every/seed); defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from OUT/checkpoint (same configuration; more steps allowed).
    #[arg(long)]
    resume: bool,
    /// Compute device: flex (CPU, always), or cuda / wgpu in builds with
    /// `--features tarmac-learn/cuda` / `tarmac-learn/wgpu`.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Print the training report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Arguments of `tarmac train world`.
#[derive(Args)]
pub struct TrainWorldArgs {
    /// Dataset directory (with manifest.json) from `tarmac collect world`.
    #[arg(long)]
    data: PathBuf,
    /// Output directory: world.json, world.safetensors, training.json, loss.png, checkpoint/.
    #[arg(long)]
    out: PathBuf,
    /// Training configuration (TOML; fields case = "simple"|"hard", context, horizon,
    /// compensate, width, latent, persistence_logit, transport, motion_lag, beta, batch_size,
    /// learning_rate, steps, val_every, val_windows, seed, [pos_weight]); defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from OUT/checkpoint (same configuration; more steps allowed).
    #[arg(long)]
    resume: bool,
    /// Compute device: flex (CPU, always), or cuda / wgpu in builds with
    /// `--features tarmac-learn/cuda` / `tarmac-learn/wgpu`.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Print the training report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Arguments of `tarmac train ego`.
#[derive(Args)]
pub struct TrainEgoArgs {
    /// Dataset directory (with manifest.json).
    #[arg(long)]
    data: PathBuf,
    /// Output directory: ego.json, ego.safetensors, training.json, checkpoint/.
    #[arg(long)]
    out: PathBuf,
    /// Training configuration (TOML; fields epochs, batch_size, learning_rate, horizon, seed,
    /// [init]); defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue from OUT/checkpoint (same configuration; more epochs allowed).
    #[arg(long)]
    resume: bool,
    /// Compute device: flex (CPU, always), or cuda / wgpu in builds with
    /// `--features tarmac-learn/cuda` / `tarmac-learn/wgpu`.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Print the training report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac train`.
pub fn run(cmd: TrainCommand) -> anyhow::Result<()> {
    match cmd {
        TrainCommand::Ego(args) => ego(args),
        TrainCommand::World(args) => world(args),
        TrainCommand::Policy(args) => policy(args),
        TrainCommand::Weights(args) => weights(args),
    }
}

fn weights(args: TrainWeightsArgs) -> anyhow::Result<()> {
    use tarmac_learn::weights::train::{WeightsProgress, WeightsTrainConfig, train_weights};
    let config = match &args.config {
        Some(path) => WeightsTrainConfig::from_toml_file(path)?,
        None => WeightsTrainConfig::default(),
    };
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} [{elapsed_precise}] {msg}")
            .context("progress bar template")?,
    );
    let report = train_weights(
        &args.data,
        &args.out,
        &config,
        args.resume,
        &mut |p| match p {
            WeightsProgress::Planning(round, done, total) => {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
                bar.set_message(format!("round {round}: planning"));
            }
            WeightsProgress::Round(round, l2) => {
                bar.println(format!(
                    "round {round}: validation trajectory error {l2:.3} m"
                ));
            }
        },
    )?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        let s = report.states;
        println!(
            "learned from {} training states (drive {}, stop {}, turn {}), {} validation, {} test",
            s[0].iter().sum::<usize>(),
            s[0][0],
            s[0][1],
            s[0][2],
            s[1].iter().sum::<usize>(),
            s[2].iter().sum::<usize>()
        );
        for r in &report.rounds {
            let [val, test] = r.imitation;
            println!(
                "round {}: test first action |Δacc| {:.3} |Δsteer| {:.3}, trajectory {:.3} m (final {:.3} m); validation trajectory {:.3} m",
                r.round,
                test.first_acc_mae,
                test.first_steer_mae,
                test.trajectory_l2,
                test.final_l2,
                val.trajectory_l2
            );
        }
        println!(
            "chose round {}; wrote {}",
            report.chosen_round,
            args.out.join(tarmac_learn::weights::WEIGHTS_FILE).display()
        );
    }
    Ok(())
}

fn policy(args: TrainPolicyArgs) -> anyhow::Result<()> {
    use tarmac_learn::policy::train::{PolicyProgress, PolicyTrainConfig, train_policy};
    use tarmac_learn::world::data::WorldDataset;
    let config = match &args.config {
        Some(path) => PolicyTrainConfig::from_toml_file(path)?,
        None => PolicyTrainConfig::default(),
    };
    let device = tarmac_learn::training_device(&args.device)?;
    let data = WorldDataset::load(&args.data)?;
    let bar = ProgressBar::new(config.steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}",
        )
        .context("progress bar template")?,
    );
    let report = train_policy(
        &data,
        &args.data,
        &args.out,
        &config,
        args.resume,
        &device,
        &mut |p| match p {
            PolicyProgress::Samples(done, total) => {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
                bar.set_message("samples (world model)");
            }
            PolicyProgress::Step(step, steps, loss) => {
                bar.set_length(steps as u64);
                bar.set_position(step as u64);
                bar.set_message(format!("loss {loss:.4}"));
            }
        },
    )?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "trained `{}` on {} samples ({} validation), best step {}",
            report.config.loss.name(),
            report.samples[0],
            report.samples[1],
            report.best_step
        );
        if let Some(last) = report.history.last() {
            println!(
                "validation: cost {:.1}, BC {:.4}; first-action std acc {:.3} steer {:.3} \
                 (expert {:.3} / {:.3}); {:.1} samples/s",
                last.val_cost,
                last.val_bc,
                last.action_std[0],
                last.action_std[1],
                report.expert_action_std[0],
                report.expert_action_std[1],
                report.samples_per_s
            );
        }
        println!("wrote {}", args.out.join("policy.json").display());
    }
    Ok(())
}

fn world(args: TrainWorldArgs) -> anyhow::Result<()> {
    use tarmac_learn::world::data::WorldDataset;
    use tarmac_learn::world::train::{WorldTrainConfig, train_world};
    let config = match &args.config {
        Some(path) => WorldTrainConfig::from_toml_file(path)?,
        None => WorldTrainConfig::default(),
    };
    let device = tarmac_learn::training_device(&args.device)?;
    let data = WorldDataset::load(&args.data)?;
    let bar = ProgressBar::new(config.steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} step {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}",
        )
        .context("progress bar template")?,
    );
    let report = train_world(
        &data,
        &args.data,
        &args.out,
        &config,
        args.resume,
        &device,
        &mut |p| {
            bar.set_position(p.step as u64);
            bar.set_message(format!("loss {:.4}", p.loss));
        },
    )?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "trained on {} windows ({} validation; {:.0} % of the training windows turning), best step {}",
            report.windows[0],
            report.windows[1],
            100.0 * report.train_turning_share,
            report.best_step
        );
        if let Some(last) = report.history.last() {
            println!(
                "final train loss {:.5} (KL {:.2}), val loss {:.5}; {:.2} windows/s",
                last.train, last.train_kl, last.val, report.windows_per_s
            );
        }
        println!("wrote {}", args.out.join("world.json").display());
    }
    Ok(())
}

fn ego(args: TrainEgoArgs) -> anyhow::Result<()> {
    let config = match &args.config {
        Some(path) => TrainConfig::from_toml_file(path)?,
        None => TrainConfig::default(),
    };
    let device = tarmac_learn::training_device(&args.device)?;
    let data = Dataset::load(&args.data)?;
    let bar = ProgressBar::new(config.epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} epoch {pos}/{len} [{elapsed_precise}] {msg}")
            .context("progress bar template")?,
    );
    let report = train_on(&device, &data, &args.out, &config, args.resume, &mut |p| {
        bar.set_position(p.epoch as u64 - 1);
        bar.set_message(format!(
            "batch {}/{} loss {:.4}",
            p.batch, p.batches, p.loss
        ));
    })?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        let best = &report.best;
        println!(
            "fitted on {} windows ({} val), best epoch {}: l_r {:.4} m, wheelbase {:.4} m, accel_gain {:.4} m/s², steer_gain {:.4} rad",
            report.train_windows,
            report.val_windows,
            report.best_epoch,
            best.l_r,
            best.wheelbase,
            best.accel_gain,
            best.steer_gain
        );
        if let Some(last) = report.history.last() {
            println!(
                "final train loss {:.5}, val loss {:.5}; {:.0} windows/s",
                last.train_loss, last.val_loss, report.windows_per_s
            );
        }
        println!("wrote {}", report.model_file.display());
    }
    Ok(())
}
