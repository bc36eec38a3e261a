//! Runs the expert on the Leaderboard 1.0 Town01 routes (devtest + training) and on seeded
//! random routes of Town02 and Town03, regular traffic, and prints route completion, collisions
//! and time per route: `cargo run --release -p tarmac-sim --example expert_suite [N_RANDOM]
//! [empty|regular|dense]`.

use std::sync::Arc;

use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;
use tarmac_sim::episode::{EpisodeOptions, EpisodeSummary, run_episode};
use tarmac_sim::expert::Expert;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{RouteSpec, Scenario, TrafficLevel};
use tarmac_sim::scoring::InfractionKind;
use tarmac_sim::world::World;

fn assets() -> String {
    format!("{}/../../assets", env!("CARGO_MANIFEST_DIR"))
}

fn load(town: &str) -> (Arc<Roads>, RoutePlanner) {
    let net = Arc::new(RoadNetwork::from_file(format!("{}/maps/{town}.xodr", assets())).unwrap());
    (
        Arc::new(Roads::new(Arc::clone(&net))),
        RoutePlanner::new(net),
    )
}

fn report(label: &str, runs: &[EpisodeSummary]) {
    let n = runs.len().max(1) as f64;
    let rc = runs.iter().map(|s| s.route_completion).sum::<f64>() / n;
    let ds = runs.iter().map(|s| s.driving_score).sum::<f64>() / n;
    let collided = runs.iter().filter(|s| s.collided).count();
    let blocked = runs.iter().filter(|s| s.blocked).count();
    let reds: usize = runs
        .iter()
        .map(|s| {
            s.infractions
                .iter()
                .filter(|i| i.kind == InfractionKind::RedLight)
                .count()
        })
        .sum();
    println!(
        "| {label} | {} | {rc:.1} | {ds:.1} | {collided} | {reds} | {blocked} |",
        runs.len()
    );
}

fn main() {
    let n_random: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20);
    let traffic: TrafficLevel = std::env::args()
        .nth(2)
        .map_or(Ok(TrafficLevel::Regular), |a| a.parse())
        .unwrap();
    let scenario = Scenario {
        traffic,
        ..Scenario::default()
    };
    let mut table = Vec::new();
    let (roads, planner) = load("Town01");
    for file in ["lb1_routes_devtest.xml", "lb1_routes_training.xml"] {
        let routes = tarmac_route::lb1::load_routes(format!("{}/routes/{file}", assets())).unwrap();
        let mut runs = Vec::new();
        for (k, spec) in routes.iter().filter(|r| r.town == "Town01").enumerate() {
            let route = spec.plan(&planner).unwrap();
            let mut world =
                World::new(Arc::clone(&roads), &scenario, k as u64, Some(route)).unwrap();
            let s = run_episode(
                &mut world,
                &mut Expert::new(),
                EpisodeOptions::default(),
                |_, _| {},
            )
            .unwrap();
            eprintln!(
                "{file} {} RC {:.1} DS {:.1} end {:?} collided {} {:?}",
                spec.id,
                s.route_completion,
                s.driving_score,
                s.route_end,
                s.collided,
                s.infractions
                    .iter()
                    .map(|i| (i.kind, (i.t * 10.0).round() / 10.0))
                    .collect::<Vec<_>>()
            );
            runs.push(s);
        }
        table.push((format!("Town01 {file}"), runs));
    }
    for town in ["Town02", "Town03"] {
        let (roads, planner) = load(town);
        let scenario = Scenario {
            route: RouteSpec::Random {
                min_length_m: 300.0,
                max_length_m: 1500.0,
            },
            traffic,
            ..Scenario::default()
        };
        let mut runs = Vec::new();
        for seed in 0..n_random {
            let route = scenario.plan_route(&planner, seed).unwrap();
            let mut world = World::new(Arc::clone(&roads), &scenario, seed, route).unwrap();
            let s = run_episode(
                &mut world,
                &mut Expert::new(),
                EpisodeOptions::default(),
                |_, _| {},
            )
            .unwrap();
            eprintln!(
                "{town} seed {seed} RC {:.1} DS {:.1} end {:?} collided {} {:?}",
                s.route_completion,
                s.driving_score,
                s.route_end,
                s.collided,
                s.infractions
                    .iter()
                    .map(|i| (i.kind, (i.t * 10.0).round() / 10.0))
                    .collect::<Vec<_>>()
            );
            runs.push(s);
        }
        table.push((format!("{town} random-{n_random}"), runs));
    }
    println!("| routes | n | mean RC | mean DS | collided | red lights | blocked |");
    println!("|---|---|---|---|---|---|---|");
    for (label, runs) in &table {
        report(label, runs);
    }
}
