//! `tarmac collect ego --episodes N --out DIR [--seed S] [--town T]`: random-action ego data
//! (thesis §4.2.1) from random spawns in a simulated town with traffic, until a collision, the
//! end of the route (30 m off it) or the step limit; one `.npz` per episode plus `manifest.json`.
//!
//! `tarmac collect world --episodes N --out DIR [--seed S] [--towns T,...] [--size 64]`:
//! world-model data (thesis §4.2.2): the expert drives turn-rich random routes in traffic, every
//! 20 Hz frame rendered with all 12 BEV channels, long straight stretches cut so that at least
//! 30 % of the frames are turning (see `tarmac_learn::world::collect`).

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tarmac_learn::collect::{CollectConfig, collect};
use tarmac_learn::truth::WorldTruth;
use tarmac_learn::world::collect::{TownMap, WorldCollectConfig, collect_world};
use tarmac_sim::scenario::{RouteSpec, Scenario, TrafficLevel};

use crate::town::resolve_town;

/// What to collect.
#[derive(Subcommand)]
pub enum CollectCommand {
    /// Random actions held for a few steps from random spawns (ego forward-model data).
    Ego(CollectEgoArgs),
    /// The expert on turn-rich random routes in traffic, every BEV frame stored (world-model data).
    World(CollectWorldArgs),
}

/// The turning share the world data aims for (the thesis's model failed in turns).
const TARGET_TURNING_SHARE: f64 = 0.30;

/// Arguments of `tarmac collect world`.
#[derive(Args)]
pub struct CollectWorldArgs {
    /// Number of drives (split 4:1:1 train/val/test by drive; each may be cut into several
    /// episodes at long straight stretches).
    #[arg(long, default_value_t = 120)]
    episodes: usize,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Collection seed (with the other settings it reproduces the set bit for bit).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Towns, used round-robin (names Town01 … Town10HD or .xodr paths), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "Town01,Town02,Town03,Town05,Town10HD"
    )]
    towns: Vec<String>,
    /// Frame height and width in pixels (the frame always covers 38.4 m: 64 = 0.6 m/px).
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Step budget of one drive (20 Hz; 600 = 30 s).
    #[arg(long, default_value_t = 600)]
    steps: usize,
    /// Traffic density: empty, regular or dense.
    #[arg(long, default_value = "regular")]
    traffic: TrafficLevel,
    /// Random routes sampled per drive; the one with the most turning per km is driven.
    #[arg(long, default_value_t = 8)]
    route_candidates: usize,
    /// Straight frames kept before and after every turn; frames farther from any turning frame
    /// are cut, splitting the drive into episodes (0: no cutting).
    #[arg(long, default_value_t = 80)]
    straight_keep: usize,
    /// Shortest episode kept after cutting (frames).
    #[arg(long, default_value_t = 60)]
    min_episode: usize,
    /// Worker threads (0: all cores); the data do not depend on it.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Print the manifest as JSON on stdout.
    #[arg(long)]
    json: bool,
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
        CollectCommand::World(args) => world(args),
    }
}

fn world(args: CollectWorldArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be positive");
    anyhow::ensure!(args.steps > 0, "--steps must be positive");
    anyhow::ensure!(
        !args.towns.is_empty(),
        "--towns must name at least one town"
    );
    let config = WorldCollectConfig {
        episodes: args.episodes,
        seed: args.seed,
        size: args.size,
        steps: args.steps,
        traffic: args.traffic,
        route_candidates: args.route_candidates.max(1),
        straight_keep: (args.straight_keep > 0).then_some(args.straight_keep),
        min_episode: args.min_episode,
        threads: args.threads,
        ..WorldCollectConfig::default()
    };
    let started = std::time::Instant::now();
    let towns = args
        .towns
        .iter()
        .map(|t| {
            let xodr = resolve_town(t)?;
            TownMap::load(t, &xodr).with_context(|| format!("loading town {t}"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let bar = ProgressBar::new(args.episodes as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} drive {pos}/{len} [{elapsed_precise}, eta {eta}]")
            .context("progress bar template")?,
    );
    let manifest = collect_world(&towns, &config, &args.out, &mut |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&manifest)?);
        return Ok(());
    }
    println!(
        "{} drives → {} episodes, {} frames ({}×{}, {} channels) in {} [{:.1} s]",
        args.episodes,
        manifest.episodes.len(),
        manifest.frames,
        manifest.frame.height,
        manifest.frame.width,
        manifest.frame.channels.len(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    println!(
        "turning frames: {} of {} = {:.1} %{}",
        manifest.turning_frames,
        manifest.frames,
        100.0 * manifest.turning_share,
        if manifest.turning_share >= TARGET_TURNING_SHARE {
            String::new()
        } else {
            format!(
                " (below the {:.0} % target: lower --straight-keep or raise --route-candidates)",
                100.0 * TARGET_TURNING_SHARE
            )
        }
    );
    Ok(())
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
