//! `tarmac explain RESULT.json`: replays an `eval` result from its seed and says why the ego
//! stood still or collided (`tarmac_eval::explain`), with BEV pictures of the moments.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use tarmac_bev::{BevConfig, legend};
use tarmac_drive::SimView;
use tarmac_eval::explain::{ExplainOptions, Explanation, Moment, Mover, explain};
use tarmac_eval::{Assets, RouteResult, Suite, SuiteSpec};
use tarmac_sim::collision::ObjectKind;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::world::{BlockHow, Cause, NotAsking, WaitChain, World};

use crate::town::assets_dir;

/// Arguments of `tarmac explain`.
#[derive(Args)]
pub struct ExplainArgs {
    /// A result file of `tarmac eval` (`OUT/runs/AGENT/TRAFFIC/SUITE/ROUTE-seedS.json`).
    result: PathBuf,
    /// The suite the result came from, when it was a route file (`FILE.xml`; the bundled and
    /// random suites are found by the name the result holds).
    #[arg(long)]
    routes: Option<String>,
    /// A standstill is the ego below 0.1 m/s for at least this many seconds.
    #[arg(long, default_value_t = 10.0)]
    still: f64,
    /// Also diagnose the ego at these times (seconds, comma-separated).
    #[arg(long, value_delimiter = ',')]
    at: Vec<f64>,
    /// Write a BEV picture of every diagnosed moment (and of the seconds before each collision)
    /// into this directory.
    #[arg(long)]
    pictures: Option<PathBuf>,
    /// Print the explanation as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac explain`.
pub fn run(args: ExplainArgs) -> Result<()> {
    anyhow::ensure!(
        args.still.is_finite() && args.still > 0.0,
        "--still must be a positive number of seconds, not {}",
        args.still
    );
    anyhow::ensure!(
        args.at.iter().all(|t| t.is_finite() && *t >= 0.0),
        "--at takes times in seconds, 0 or more"
    );
    let text = tarmac_fs::read_text(&args.result)
        .with_context(|| format!("cannot read {}", args.result.display()))?;
    let result: RouteResult = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: not a result file of tarmac eval",
            args.result.display()
        )
    })?;
    let spec: SuiteSpec = match &args.routes {
        Some(r) => r.parse()?,
        None => result.suite.parse().map_err(|_| {
            anyhow::anyhow!(
                "{}: suite `{}` came from a route file; name it with --routes FILE.xml",
                args.result.display(),
                result.suite
            )
        })?,
    };
    let suite = Suite::load(&spec, &Assets::under(assets_dir()))?;
    let registry = crate::cmd::agents::registry();
    let options = ExplainOptions {
        still_s: args.still,
        at: args.at.clone(),
        ..ExplainOptions::default()
    };
    if let Some(dir) = &args.pictures {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut view: Option<SimView> = None;
    let mut picture_error: Option<anyhow::Error> = None;
    let mut pictures = 0usize;
    let explanation = explain(
        &result,
        &suite,
        &registry,
        &Scenario::default(),
        &options,
        |world, label| {
            let Some(dir) = &args.pictures else { return };
            if picture_error.is_some() {
                return;
            }
            match picture(world, &mut view, &dir.join(format!("{label}.png"))) {
                Ok(()) => pictures += 1,
                Err(e) => picture_error = Some(e),
            }
        },
    )?;
    if let Some(e) = picture_error {
        return Err(e.context("writing the pictures"));
    }
    if args.json {
        println!("{}", serde_json::to_string(&explanation)?);
    } else {
        print!("{}", markdown(&explanation));
        if let Some(dir) = &args.pictures {
            println!("{pictures} pictures in {}", dir.display());
        }
    }
    Ok(())
}

/// Renders the ego's BEV of `world` (×2) to `path`.
fn picture(world: &World, view: &mut Option<SimView>, path: &std::path::Path) -> Result<()> {
    let roads: &Arc<Roads> = world.roads();
    if !view.as_ref().is_some_and(|v| v.is_for(roads)) {
        *view = Some(SimView::new(roads, BevConfig::default())?);
    }
    let view = view.as_mut().expect("set above");
    if view.render_frame(world, None)? {
        let img = legend::to_rgb(view.frame(), &view.config().channels)?;
        legend::save_png(&legend::upscale(&img, 2), path)?;
    }
    Ok(())
}

/// The explanation in words.
fn markdown(e: &Explanation) -> String {
    let mut out = format!(
        "{} on {} route {} ({}), seed {}: {:?}, DS {:.1}{}\n",
        e.agent,
        e.suite,
        e.route_id,
        e.town,
        e.seed,
        e.end,
        e.driving_score,
        if e.replay_matches {
            ""
        } else {
            " (the replay did not end in the result's state hash: another build or agent \
             version; what follows is the replay's)"
        }
    );
    if e.standstills.is_empty() && e.collisions.is_empty() && e.moments.is_empty() {
        out += "no standstill and no collision\n";
    }
    for (k, s) in e.standstills.iter().enumerate() {
        let _ = writeln!(
            out,
            "\nstandstill {}: {:.1} s to {:.1} s{}",
            k + 1,
            s.from_s,
            s.to_s,
            if s.until_end { " (until the end)" } else { "" }
        );
        out += &moment_text(&s.early);
        if let Some(end) = &s.at_end {
            out += &moment_text(end);
        }
    }
    for (k, c) in e.collisions.iter().enumerate() {
        let _ = writeln!(
            out,
            "\ncollision {}: {:.2} s with {} {} — {} (ego towards it {:.1} m/s, it towards the \
             ego {:.1} m/s)",
            k + 1,
            c.t,
            match c.kind {
                ObjectKind::Vehicle => "vehicle",
                ObjectKind::Pedestrian => "pedestrian",
                ObjectKind::Static => "static obstacle",
            },
            c.other,
            match c.moved_into {
                Mover::Ego => "the ego drove into it",
                Mover::Other => "it drove into the ego",
                Mover::Both => "both moved into each other",
            },
            c.ego_closing,
            c.other_closing
        );
        for s in &c.history {
            let other = s.other.map_or("-".to_string(), |o| {
                format!("({:.1}, {:.1}) {:.1} m/s", o[0], o[1], o[3])
            });
            let why = s
                .ego_why
                .as_ref()
                .map_or("-".to_string(), |w| cause_text(&w.cause));
            let _ = writeln!(
                out,
                "  {:6.2} s  ego ({:.1}, {:.1}) {:.1} m/s   other {other}   ego's road ahead: {why}",
                s.t, s.ego[0], s.ego[1], s.ego[3]
            );
        }
    }
    for m in &e.moments {
        out.push('\n');
        out += &moment_text(m);
    }
    out
}

fn moment_text(m: &Moment) -> String {
    let mut out = format!("  at {:.1} s:\n", m.t);
    out += &chain_text(&m.chain);
    if !m.held_up.is_empty() {
        let held: Vec<String> = m
            .held_up
            .iter()
            .map(|w| {
                let still = w
                    .still_s
                    .map_or(String::new(), |s| format!(", still {s:.0} s"));
                format!("{} at ({:.1}, {:.1}){still}", w.id, w.pose[0], w.pose[1])
            })
            .collect();
        let _ = writeln!(
            out,
            "    holding up {} vehicle{}: {}",
            held.len(),
            if held.len() == 1 { "" } else { "s" },
            held.join("; ")
        );
    }
    out
}

fn chain_text(chain: &WaitChain) -> String {
    let mut out = String::new();
    for w in &chain.links {
        let who = if w.id == 0 {
            "ego".to_string()
        } else {
            format!("vehicle {}", w.id)
        };
        let still = w
            .still_s
            .filter(|s| *s > 0.0)
            .map_or(String::new(), |s| format!(", still {s:.0} s"));
        let gap = w.gap_m.map_or(String::new(), |g| format!(" at {g:.1} m"));
        let _ = writeln!(
            out,
            "    {who} at ({:.1}, {:.1}), {:.1} m/s{still}: {}{gap}",
            w.pose[0],
            w.pose[1],
            w.speed,
            cause_text(&w.cause)
        );
    }
    if let Some(last) = chain.links.last()
        && let Cause::Vehicle { id } = last.cause
        && chain.cycle.is_none()
        && chain.links.iter().all(|w| w.id != id)
    {
        let _ = writeln!(
            out,
            "    vehicle {id}: not a driving NPC (a parked car, or inactive)"
        );
    }
    if let Some(cycle) = &chain.cycle {
        let ids: Vec<String> = cycle.iter().map(u32::to_string).collect();
        let _ = writeln!(out, "    wait-for cycle: {} → {}", ids.join(" → "), ids[0]);
    }
    out
}

fn cause_text(c: &Cause) -> String {
    match c {
        Cause::Free => "free road".into(),
        Cause::Vehicle { id: 0 } => "follows the ego".into(),
        Cause::Vehicle { id } => format!("follows vehicle {id}"),
        Cause::Pedestrian { id: Some(id) } => format!("yields to pedestrian {id}"),
        Cause::Pedestrian { id: None } => "yields to a pedestrian on the road".into(),
        Cause::Light {
            light,
            state,
            changes_in_s,
            next,
        } => match (changes_in_s, next) {
            (Some(s), Some(n)) => format!("light {light} is {state:?}, {n:?} in {s:.1} s"),
            _ => format!("light {light} is {state:?} and never changes"),
        },
        Cause::StopSign => "stop sign".into(),
        Cause::LaneEnds { lane } => format!("waits at the end of {lane} for a gap to merge"),
        Cause::Junction {
            lane,
            asking,
            not_asking,
            queue_ahead,
            blockers,
        } => {
            let mut text = format!("waits to be let into the junction at {lane}");
            if !asking {
                let why = match not_asking {
                    None => "yet".to_string(),
                    Some(NotAsking::HoldsRun { lanes }) => format!(
                        ": it holds another junction run ({}), and asks for one run at a time",
                        lanes.join(", ")
                    ),
                    Some(NotAsking::NoJunctionAhead) => {
                        ": its route has no junction lane within 40 m".into()
                    }
                    Some(NotAsking::TooFar { distance_m }) => format!(
                        ": the junction is {distance_m:.1} m ahead, beyond its asking distance"
                    ),
                    Some(NotAsking::RedLight) => ": the light is red".into(),
                    Some(NotAsking::QueueAhead) => match queue_ahead {
                        Some(id) => format!(": vehicle {id} is ahead of it"),
                        None => ": a vehicle is ahead of it".into(),
                    },
                };
                text += &format!(" (not asking{why})");
            }
            if blockers.is_empty() {
                text += ", nobody blocks it";
            } else {
                let list: Vec<String> = blockers
                    .iter()
                    .map(|b| {
                        let who = if b.id == 0 {
                            "the ego".to_string()
                        } else {
                            format!("vehicle {}", b.id)
                        };
                        let how = match b.how {
                            BlockHow::Holds => "holds",
                            BlockHow::AskedFirst => "asked first for",
                            BlockHow::Covers => "covers",
                            BlockHow::ExitFull => "stands at the exit",
                        };
                        format!("{who} {how} {}", b.lane)
                    })
                    .collect();
                text += &format!("; {}", list.join("; "));
            }
            text
        }
    }
}
