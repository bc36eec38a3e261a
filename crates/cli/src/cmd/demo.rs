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

use std::cell::RefCell;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use tarmac_agents::picture::{Column, save_timelapse};
use tarmac_agents::{AgentConfig, PlannerAgent, PlannerKind, Snapshot};
use tarmac_bev::timelapse::GifWriter;
use tarmac_cost::channel;
use tarmac_sim::agent::Agent;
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
/// A GIF frame every this many control steps.
const GIF_EVERY: u64 = 4;
/// A timelapse candidate every this many control steps.
const COLUMN_EVERY: u64 = 5;
/// Timelapse columns, and their spacing in candidates (2 × 5 steps = 0.5 s).
const COLUMNS: usize = 7;
const COLUMN_SPACING: usize = 2;

/// Arguments of `tarmac demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

/// What the MPC run's recorder keeps.
struct Recording {
    gif: Option<GifWriter>,
    gif_error: Option<String>,
    steps: u64,
    /// Timelapse candidates with their "interest": the vehicle, pedestrian and red-light share of
    /// the plan's cost.
    columns: VecDeque<(f64, Column)>,
    bar: ProgressBar,
}

impl Recording {
    fn record(&mut self, s: &Snapshot<'_>) {
        self.steps += 1;
        if self.steps % GIF_EVERY == 1
            && let Some(gif) = self.gif.as_mut()
        {
            let pushed = Column::of(s)
                .stacked(4)
                .map_err(|e| e.to_string())
                .and_then(|img| gif.push(&img).map_err(|e| e.to_string()));
            if let Err(e) = pushed {
                self.gif_error = Some(e);
                self.gif = None;
            }
        }
        if self.steps % COLUMN_EVERY == 1 {
            let pc = &s.plan.breakdown.per_class;
            let interest: f64 = [
                channel::VEHICLES,
                channel::PEDESTRIANS,
                channel::RED_YELLOW_LANES,
            ]
            .iter()
            .filter_map(|&k| pc.get(k))
            .map(|c| c.abs())
            .sum();
            self.columns.push_back((interest, Column::of(s)));
        }
        self.bar.set_position(s.t as u64);
    }

    /// Seven columns around the most interesting candidate.
    fn timelapse(&self) -> Vec<Column> {
        let n = self.columns.len();
        let best = (0..n)
            .max_by(|&a, &b| self.columns[a].0.total_cmp(&self.columns[b].0))
            .unwrap_or(0);
        let half = COLUMNS / 2 * COLUMN_SPACING;
        let start = best
            .saturating_sub(half)
            .min(n.saturating_sub(COLUMNS * COLUMN_SPACING));
        (start..n)
            .step_by(COLUMN_SPACING)
            .take(COLUMNS)
            .map(|k| self.columns[k].1.clone())
            .collect()
    }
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
    let cfg = AgentConfig::new(PlannerKind::Mpc)?;
    let (w, h) = (cfg.bev.width as u32, 2 * cfg.bev.height as u32 + 4);
    let rec = Rc::new(RefCell::new(Recording {
        gif: Some(GifWriter::create(&gif_path, w, h, 20)?),
        gif_error: None,
        steps: 0,
        columns: VecDeque::new(),
        bar: bar(timeout, "mpc"),
    }));
    let mut mpc = PlannerAgent::new(cfg)?;
    let sink = Rc::clone(&rec);
    mpc.set_recorder(Box::new(move |s| sink.borrow_mut().record(s)));
    let mut world = World::new(
        Arc::clone(&roads),
        &scenario,
        DEMO_SEED,
        Some(route.clone()),
    )?;
    let mpc_summary = run_episode(&mut world, &mut mpc, EpisodeOptions::default(), |_, _| {})
        .context("the demo world has no ego route")?;
    mpc.clear_recorder();
    let mut rec = Rc::try_unwrap(rec)
        .map_err(|_| anyhow::anyhow!("the recorder is still in use"))?
        .into_inner();
    rec.bar.finish_and_clear();
    if let Some(e) = &rec.gif_error {
        anyhow::bail!("{}: {e}", gif_path.display());
    }
    if let Some(gif) = rec.gif.take() {
        gif.finish()?;
    }
    let timelapse_path = out.join("timelapse.png");
    save_timelapse(&rec.timelapse(), &timelapse_path)?;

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
        &mpc,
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
         Files: `drive.gif` (BEV with predicted positions above the heatmaps, every {GIF_EVERY}th \
         step), `timelapse.png` (Fig. 5.7 style, {COLUMNS} columns 0.5 s apart), `summary.json`.\n",
        mpc.name(),
        st.situations[0],
        st.situations[1],
        st.situations[2]
    ));
    md
}
