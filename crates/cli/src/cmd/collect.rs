//! `tarmac collect ego --episodes N --out DIR [--seed S] [--town T]`: random-action ego data
//! (thesis §4.2.1) from random spawns in a simulated town with traffic, until a collision, the
//! end of the route (30 m off it) or the step limit; one `.npz` per episode plus `manifest.json`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tarmac_learn::collect::{CollectConfig, collect};
use tarmac_learn::truth::WorldTruth;
use tarmac_sim::scenario::{RouteSpec, Scenario, TrafficLevel};

use crate::town::resolve_town;

/// What to collect.
#[derive(Subcommand)]
pub enum CollectCommand {
    /// Random actions held for a few steps from random spawns (ego forward-model data).
    Ego(CollectEgoArgs),
}

/// Arguments of `tarmac collect ego`.
#[derive(Args)]
pub struct CollectEgoArgs {
    /// Number of episodes (split 4:1:1 train/val/test by episode: 80/20/20 of 120).
    #[arg(long, default_value_t = 120)]
    episodes: usize,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Town (Town01 … Town10HD) or path to an .xodr.
    #[arg(long, default_value = "Town01")]
    town: String,
    /// Traffic density: empty, regular or dense.
    #[arg(long, default_value = "regular")]
    traffic: TrafficLevel,
    /// Collection seed (with the other settings it reproduces the set bit for bit).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Step limit per episode (20 Hz).
    #[arg(long, default_value_t = 200)]
    max_steps: usize,
    /// Shortest hold of a random action, steps.
    #[arg(long, default_value_t = 2)]
    hold_min: usize,
    /// Longest hold of a random action, steps.
    #[arg(long, default_value_t = 10)]
    hold_max: usize,
    /// Print the manifest as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac collect`.
pub fn run(cmd: CollectCommand) -> anyhow::Result<()> {
    match cmd {
        CollectCommand::Ego(args) => ego(args),
    }
}

fn ego(args: CollectEgoArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be positive");
    anyhow::ensure!(
        args.max_steps >= 2,
        "--max-steps must be at least 2 (one transition)"
    );
    anyhow::ensure!(
        args.hold_min >= 1 && args.hold_min <= args.hold_max,
        "need 1 <= --hold-min <= --hold-max"
    );
    let config = CollectConfig {
        episodes: args.episodes,
        seed: args.seed,
        max_steps: args.max_steps,
        hold_min: args.hold_min,
        hold_max: args.hold_max,
        ..CollectConfig::default()
    };
    let xodr = resolve_town(&args.town)?;
    let scenario = Scenario {
        traffic: args.traffic,
        // Spawns: the start of a random route; a long one, so that the route's deviation limit
        // (30 m) rather than its end stops a wandering episode.
        route: RouteSpec::Random {
            min_length_m: 200.0,
            max_length_m: 1000.0,
        },
        ..Scenario::default()
    };
    let mut truth = WorldTruth::load(args.town.clone(), &xodr, scenario)?;
    let bar = ProgressBar::new(args.episodes as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} episode {pos}/{len} [{elapsed_precise}]")
            .context("progress bar template")?,
    );
    let manifest = collect(&mut truth, &config, &args.out, &mut |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&manifest)?);
    } else {
        let samples: usize = manifest.episodes.iter().map(|e| e.steps).sum();
        let collided = manifest.episodes.iter().filter(|e| e.collided).count();
        println!(
            "{} episodes, {samples} samples ({collided} ended in a collision) in {}",
            manifest.episodes.len(),
            args.out.display()
        );
    }
    Ok(())
}
