//! Drives one random route with a planning agent and the expert and prints both summaries:
//! `cargo run --release -p tarmac-agents --example drive_route -- [TOWN] [SEED] [AGENT] [TARGET]`
//! with TARGET `lookahead` (default) or `sparse`; used for the numbers in the crate's report.

use std::sync::Arc;

use tarmac_agents::{AgentConfig, PlannerAgent};
use tarmac_drive::{Perceiving, TargetMode};
use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;
use tarmac_sim::episode::{EpisodeOptions, run_episode};
use tarmac_sim::expert::Expert;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::Scenario;
use tarmac_sim::world::World;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let town = args.first().map_or("Town01", String::as_str);
    let seed: u64 = args.get(1).map_or(Ok(0), |s| s.parse())?;
    let name = args.get(2).map_or("mpc", String::as_str);
    let kind = tarmac_agents::planner(name).ok_or_else(|| format!("no planner '{name}'"))?;
    let target = match args.get(3).map_or("lookahead", String::as_str) {
        "sparse" => TargetMode::Sparse,
        _ => TargetMode::Lookahead,
    };
    let path = format!(
        "{}/../../assets/maps/{town}.xodr",
        env!("CARGO_MANIFEST_DIR")
    );
    let net = Arc::new(RoadNetwork::from_file(&path)?);
    let roads = Arc::new(Roads::new(Arc::clone(&net)));
    let planner = RoutePlanner::new(Arc::clone(&net));
    let scenario = Scenario::default();
    let route = scenario.plan_route(&planner, seed)?;
    let mut cfg = AgentConfig::new(kind)?;
    cfg.rules.target = target;
    cfg.seed = seed;
    // Tuning overrides: LOOKAHEAD_TIME, MIN_LOOKAHEAD, STEER_JERK, CRUISE.
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Some(v) = env("LOOKAHEAD_TIME") {
        cfg.rules.lookahead_time = v;
    }
    if let Some(v) = env("MIN_LOOKAHEAD") {
        cfg.rules.min_lookahead = v;
    }
    if let Some(v) = env("STEER_JERK") {
        for set in [
            &mut cfg.weights.drive,
            &mut cfg.weights.stop,
            &mut cfg.weights.turn,
        ] {
            set.steer_jerk = v;
        }
    }
    if let Some(v) = env("CRUISE") {
        cfg.rules.cruise_speed = v;
    }
    let mut agent = PlannerAgent::new(cfg)?;
    // TRACE=N prints every Nth control step.
    if let Some(every) = std::env::var("TRACE")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        let mut k = 0u64;
        agent.set_recorder(Box::new(move |s| {
            k += 1;
            if k.is_multiple_of(every.max(1)) {
                let pc = &s.plan.breakdown.per_class;
                println!(
                    "t {:6.2} ({:6.1},{:6.1}) v {:4.1}/{:4.1} {:?} tgt ({:5.1},{:5.1}) a ({:5.2},{:5.2}) veh {:.1} red {:.1} off {:.1} oth {:.1} tgt {:.1}",
                    s.t, s.ego.x, s.ego.y, s.ego.v, s.desired_speed, s.situation, s.target.x, s.target.y,
                    s.plan.first_action[0], s.plan.first_action[1], pc[6], pc[3], pc[11], pc[2], s.plan.breakdown.target
                );
            }
        }));
    }
    let mut world = World::new(Arc::clone(&roads), &scenario, seed, route.clone())?;
    let mut agent = Perceiving::new(agent)?;
    let s = run_episode(&mut world, &mut agent, EpisodeOptions::default(), |_, _| {})
        .ok_or("no route")?;
    let agent = agent.into_driver();
    println!(
        "{} {town} seed {seed}: DS {:.1} RC {:.1} IP {:.3} end {:?} steps {} dist {:.0}/{:.0} m, {:.2} ms/step, stats {:?}",
        kind.name,
        s.driving_score,
        s.route_completion,
        s.infraction_penalty,
        s.route_end,
        s.steps,
        s.distance_m,
        s.route_length_m,
        s.agent_ms_per_step,
        agent.stats()
    );
    for i in &s.infractions {
        println!(
            "  {:?} t={:.1} ({:.0}, {:.0}) {:?}",
            i.kind, i.t, i.x, i.y, i.percentage
        );
    }
    if std::env::var("NO_EXPERT").is_ok() {
        return Ok(());
    }
    let mut world = World::new(roads, &scenario, seed, route)?;
    let e = run_episode(
        &mut world,
        &mut Expert::new(),
        EpisodeOptions::default(),
        |_, _| {},
    )
    .ok_or("no route")?;
    println!(
        "expert: DS {:.1} RC {:.1} IP {:.3} steps {}",
        e.driving_score, e.route_completion, e.infraction_penalty, e.steps
    );
    Ok(())
}
