//! `tarmac drive`: one closed-loop episode of an agent on a route, written to
//! `DIR/summary.json` (SPEC §9).
//!
//! Recording (a GIF of the drive) hooks in through the `on_step` callback of
//! [`tarmac_sim::episode::run_episode`], which sees the world after every step.

use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::Args;
use tarmac_agents::picture::{DriveRecording, RecordingPlan};
use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;
use tarmac_sim::agent::Agent;
use tarmac_sim::episode::{EpisodeOptions, EpisodeSummary, run_episode};
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::World;

use crate::town::resolve_town;

/// Arguments of `tarmac drive`.
#[derive(Args, Debug)]
pub struct DriveArgs {
    /// A bundled town (Town01 … Town10HD) or a path to an .xodr file.
    pub town: String,
    /// The agent driving the ego (`tarmac agents` lists them); `NAME@no-curve-speed,
    /// no-throttle-cut,no-steer-limit,no-stop-signs,no-recovery` switches hand rules off.
    #[arg(long, default_value = "expert")]
    pub agent: String,
    /// A Leaderboard 1.0 route, `FILE.xml:ID` (default: a random route drawn from --seed).
    #[arg(long)]
    pub route: Option<String>,
    /// Seed of the episode (traffic, lights, and the random route without --route).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Traffic density: empty, regular or dense.
    #[arg(long, default_value = "regular")]
    pub traffic: TrafficLevel,
    /// A scenario JSON file (its traffic level is overridden by --traffic when both are given).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Stop at the first collision (the thesis's protocol) instead of driving on.
    #[arg(long)]
    pub halt_on_collision: bool,
    /// Output directory for summary.json.
    #[arg(long, default_value = "out/drive")]
    pub out: PathBuf,
    /// Write a GIF of the drive (BEV, predicted trajectory dots, heatmap strip); planner agents only.
    #[arg(long)]
    pub gif: Option<PathBuf>,
    /// Write the thesis-style timelapse PNG (Fig. 5.7); planner agents only.
    #[arg(long)]
    pub timelapse: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Builds the agent named `name` from the driver registry ([`crate::cmd::agents::registry`]),
/// seeded with the episode's seed.
pub fn make_agent(name: &str, seed: u64) -> Result<Box<dyn Agent>> {
    Ok(crate::cmd::agents::registry().build(name, seed)?)
}

/// Loads a town and prepares everything a world needs.
pub fn load_town(town: &str) -> Result<(Arc<RoadNetwork>, Arc<Roads>, RoutePlanner)> {
    let path = resolve_town(town)?;
    let net = Arc::new(
        RoadNetwork::from_file(&path).with_context(|| format!("loading {}", path.display()))?,
    );
    let roads = Arc::new(Roads::new(Arc::clone(&net)));
    let planner = RoutePlanner::new(Arc::clone(&net));
    Ok((net, roads, planner))
}

/// Writes `text` to `path` atomically (see [`tarmac_fs::AtomicFile`]).
pub fn write_atomic(path: &Path, text: &str) -> Result<()> {
    tarmac_fs::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// Runs `tarmac drive`.
pub fn run(args: DriveArgs) -> Result<()> {
    let recording = args.gif.is_some() || args.timelapse.is_some();
    // Built up front so a bad name fails before the town loads; a recorded drive builds its
    // planner agent itself (it needs the concrete type to attach the recorder).
    let mut agent = if recording {
        None
    } else {
        Some(make_agent(&args.agent, args.seed)?)
    };
    let mut scenario = match &args.scenario {
        Some(path) => {
            let text = tarmac_fs::read_text(path)
                .with_context(|| format!("reading {}", path.display()))?;
            Scenario::from_json(&text, &path.display().to_string())?
        }
        None => Scenario::default(),
    };
    scenario.traffic = args.traffic;
    let (_net, roads, planner) = load_town(&args.town)?;
    let route = match &args.route {
        Some(spec) => {
            let (file, id) = spec
                .rsplit_once(':')
                .with_context(|| format!("--route '{spec}' must be FILE.xml:ID"))?;
            let routes = tarmac_route::lb1::load_routes(file)?;
            let wanted = routes
                .iter()
                .find(|r| r.id == id)
                .with_context(|| format!("{file}: no route with id '{id}'"))?;
            let bundled = crate::town::BUNDLED_TOWNS
                .iter()
                .find(|t| t.eq_ignore_ascii_case(&args.town));
            if let Some(town) = bundled
                && !wanted.town.eq_ignore_ascii_case(town)
            {
                bail!(
                    "{file}:{}: route '{id}' is for {}, not {town}",
                    wanted.line,
                    wanted.town
                );
            }
            Some(wanted.plan(&planner)?)
        }
        None => scenario
            .plan_route(&planner, args.seed)
            .with_context(|| format!("{}: planning the ego's route", args.town))?,
    };
    if route.is_none() {
        bail!("the scenario has no route for the ego (route kind 'none')");
    }
    let mut world = World::new(roads, &scenario, args.seed, route)?;
    let options = EpisodeOptions {
        halt_on_collision: args.halt_on_collision,
        max_steps: None,
    };
    let summary = if let Some(agent) = agent.as_mut() {
        run_episode(&mut world, agent.as_mut(), options, |_, _| {})
            .context("the world has no ego route")?
    } else {
        let Some(spec) = tarmac_agents::planner(&args.agent) else {
            let names: Vec<&str> = tarmac_agents::PLANNERS.iter().map(|p| p.name).collect();
            bail!(
                "--gif and --timelapse need a planner agent ({}), not '{}'",
                names.join(", "),
                args.agent
            );
        };
        let mut planner_agent =
            tarmac_drive::Perceiving::new(tarmac_agents::planner_agent(spec, args.seed)?)?;
        for path in [&args.gif, &args.timelapse].into_iter().flatten() {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
        }
        let recording = DriveRecording::attach(
            planner_agent.driver_mut(),
            args.gif.as_deref(),
            RecordingPlan::default(),
        )?;
        let summary = run_episode(&mut world, &mut planner_agent, options, |_, _| {})
            .context("the world has no ego route")?;
        planner_agent.driver_mut().clear_recorder();
        let recording = Rc::try_unwrap(recording)
            .map_err(|_| anyhow::anyhow!("the drive recorder is still in use"))?
            .into_inner();
        recording.finish(args.timelapse.as_deref())?;
        summary
    };
    let mut value = serde_json::to_value(&summary)?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("town".into(), args.town.clone().into());
        obj.insert("seed".into(), args.seed.into());
        obj.insert("traffic".into(), serde_json::to_value(args.traffic)?);
        if let Some(r) = &args.route {
            obj.insert("route".into(), r.clone().into());
        }
    }
    let text = serde_json::to_string_pretty(&value)?;
    let path = args.out.join("summary.json");
    write_atomic(&path, &text)?;
    if args.json {
        println!("{}", serde_json::to_string(&value)?);
    } else {
        print_text(&summary, &path);
    }
    Ok(())
}

fn print_text(s: &EpisodeSummary, path: &Path) {
    println!(
        "{}: DS {:.1}  RC {:.1} %  IS {:.3}  ({} infractions, {:.0} m in {} steps, {:.1} s sim, {:.1} s wall)",
        s.agent,
        s.driving_score,
        s.route_completion,
        s.infraction_penalty,
        s.infractions.len(),
        s.distance_m,
        s.steps,
        s.sim_time_s,
        s.wall_s
    );
    for inf in &s.infractions {
        println!(
            "  t={:7.2} s  {:?} at ({:.1}, {:.1})",
            inf.t, inf.kind, inf.x, inf.y
        );
    }
    println!("wrote {}", path.display());
}
