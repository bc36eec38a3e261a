//! `tarmac demo`: the embedded default main job (SPEC §7). Drives one route on Town01 in regular
//! traffic with the gradient-MPC agent, then the expert on the same route and seed, and writes to
//! `DIR` (default `out/demo/`):
//! - `drive.gif`: the MPC drive, BEV with the predicted ego positions as yellow dots above the
//!   heatmaps of the predicted poses, every 4th control step (5 frames per simulated second);
//! - `timelapse.png`: the thesis-style timelapse (Fig. 5.7): seven columns 0.5 s apart around the
//!   moment the vehicle, pedestrian or red-light cost peaked;
//! - `summary.md` and `summary.json`: the Leaderboard 1.0 scores of both agents.
//!
//! Every file is written atomically. The route (seed [`DEMO_SEED`], 300–500 m) was picked because it
//! turns at a junction with lights and meets traffic; it takes well under two minutes on two cores
//! in a release build.

use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tarmac_agents::picture::{DriveRecording, RecordingPlan};
use tarmac_agents::{AgentConfig, MPC, PlannerAgent};
use tarmac_drive::{Driver, Perceiving};
use tarmac_sim::episode::{EpisodeOptions, EpisodeSummary, run_episode};
use tarmac_sim::expert::Expert;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::World;

use crate::cmd::drive::{load_town, write_atomic};

/// The demo's town.
pub const DEMO_TOWN: &str = "Town01";
/// The demo's seed (route, traffic and lights).
pub const DEMO_SEED: u64 = 3;
/// Route length bounds, m.
const ROUTE_LENGTH: (f64, f64) = (300.0, 500.0);
/// Arguments of `tarmac demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} s simulated ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// Runs `tarmac demo`.
pub fn run(args: DemoArgs) -> Result<()> {
    let start = std::time::Instant::now();
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (_net, roads, planner) = load_town(DEMO_TOWN)?;
    let route = planner
        .sample_route(DEMO_SEED, ROUTE_LENGTH.0, ROUTE_LENGTH.1)
        .with_context(|| format!("planning the demo route on {DEMO_TOWN}"))?;
    let scenario = Scenario {
        traffic: TrafficLevel::Regular,
        ..Scenario::default()
    };
    let timeout = (0.8 * route.length_m + 5.0).ceil() as u64;

    // The MPC drive, recorded.
    let gif_path = out.join("drive.gif");
    let timelapse_path = out.join("timelapse.png");
    let mut mpc = Perceiving::new(PlannerAgent::new(AgentConfig::new(MPC)?)?)?;
    let rec = DriveRecording::attach(mpc.driver_mut(), Some(&gif_path), RecordingPlan::default())?;
    let mpc_bar = bar(timeout, "mpc");
    let mut world = World::new(
        Arc::clone(&roads),
        &scenario,
        DEMO_SEED,
        Some(route.clone()),
    )?;
    let mpc_summary = run_episode(&mut world, &mut mpc, EpisodeOptions::default(), |w, _| {
        mpc_bar.set_position(w.time() as u64);
    })
    .context("the demo world has no ego route")?;
    mpc_bar.finish_and_clear();
    mpc.driver_mut().clear_recorder();
    let rec = Rc::try_unwrap(rec)
        .map_err(|_| anyhow::anyhow!("the recorder is still in use"))?
        .into_inner();
    rec.finish(Some(&timelapse_path))?;

    // The expert on the same route and seed.
    let expert_bar = bar(timeout, "expert");
    let mut expert = Expert::new();
    let mut world = World::new(roads, &scenario, DEMO_SEED, Some(route.clone()))?;
    let expert_summary = run_episode(
        &mut world,
        &mut expert,
        EpisodeOptions::default(),
        |w, _| {
            expert_bar.set_position(w.time() as u64);
        },
    )
    .context("the demo world has no ego route")?;
    expert_bar.finish_and_clear();

    let wall = start.elapsed().as_secs_f64();
    let md = summary_markdown(
        &route.length_m,
        &[&mpc_summary, &expert_summary],
        mpc.driver(),
        wall,
    );
    let summary_md = out.join("summary.md");
    write_atomic(&summary_md, &md)?;
    let json = serde_json::json!({
        "town": DEMO_TOWN,
        "seed": DEMO_SEED,
        "traffic": "regular",
        "route_length_m": route.length_m,
        "wall_s": wall,
        "agents": {"mpc": mpc_summary, "expert": expert_summary},
    });
    write_atomic(
        &out.join("summary.json"),
        &serde_json::to_string_pretty(&json)?,
    )?;
    println!(
        "{DEMO_TOWN}, {:.0} m route, regular traffic, seed {DEMO_SEED} ({wall:.1} s)",
        route.length_m
    );
    for s in [&mpc_summary, &expert_summary] {
        println!(
            "  {:<7} driving score {:5.1}  route completion {:5.1} %  infraction penalty {:.3}",
            s.agent, s.driving_score, s.route_completion, s.infraction_penalty
        );
    }
    for p in [&gif_path, &timelapse_path, &summary_md] {
        println!("wrote {}", display(p));
    }
    Ok(())
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

/// The Markdown summary: one row per agent, then each agent's infractions.
fn summary_markdown(
    length: &f64,
    runs: &[&EpisodeSummary],
    mpc: &PlannerAgent,
    wall: f64,
) -> String {
    let mut md = format!(
        "# Tarmac demo\n\n{DEMO_TOWN}, a {length:.0} m route (seed {DEMO_SEED}), regular traffic, \
         CARLA Leaderboard 1.0 scoring. Wall time {wall:.1} s.\n\n\
         | agent | driving score | route completion (%) | infraction penalty | infractions | \
         collided | blocked | steps | agent ms/step |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    for s in runs {
        let counted = s
            .infractions
            .iter()
            .filter(|i| i.kind.penalty().is_some())
            .count();
        md.push_str(&format!(
            "| {} | {:.1} | {:.1} | {:.3} | {} | {} | {} | {} | {:.2} |\n",
            s.agent,
            s.driving_score,
            s.route_completion,
            s.infraction_penalty,
            counted,
            s.collided,
            s.blocked,
            s.steps,
            s.agent_ms_per_step
        ));
    }
    for s in runs {
        md.push_str(&format!("\n## {} infractions\n\n", s.agent));
        if s.infractions.is_empty() {
            md.push_str("none\n");
        }
        for i in &s.infractions {
            md.push_str(&format!(
                "- {:?} at t = {:.1} s, ({:.1}, {:.1}){}\n",
                i.kind,
                i.t,
                i.x,
                i.y,
                i.percentage
                    .map(|p| format!(", {p:.1} % of the route"))
                    .unwrap_or_default()
            ));
        }
    }
    let st = mpc.stats();
    md.push_str(&format!(
        "\nThe MPC agent ({}): gradient MPC (T = 10, 40 Adam steps) on the last BEV repeated, \
         look-ahead target on the route, the thesis code's situational weights \
         (steps with drive / stop / turn weights: {} / {} / {}).\n\n\
         Files: `drive.gif` (BEV with predicted positions above the heatmaps, every 4th step), \
         `timelapse.png` (Fig. 5.7 style, 7 columns 0.5 s apart), `summary.json`.\n",
        mpc.name(),
        st.situations[0],
        st.situations[1],
        st.situations[2]
    ));
    md
}
