//! Runs the evaluation harness on a suite with this crate's agents registered beside the expert,
//! then prints the merged table:
//! `cargo run --release -p tarmac-agents --example eval_suite -- AGENT SUITE SEEDS OUT`
//! e.g. `mpc random-Town01-20 0..1 out/eval-mpc` (the wiring `tarmac eval` needs, in miniature).

use std::path::PathBuf;

use tarmac_drive::Registry;
use tarmac_eval::{
    Assets, Protocol, RunConfig, SeedRange, Shard, Suite, SuiteSpec, evaluate, markdown, merge_dir,
};
use tarmac_sim::scenario::{Scenario, TrafficLevel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [agent, suite, seeds, out] = args.as_slice() else {
        return Err("usage: eval_suite AGENT SUITE SEEDS OUT".into());
    };
    let mut registry = Registry::with_expert();
    tarmac_agents::register(&mut registry);
    let spec: SuiteSpec = suite.parse()?;
    let assets = Assets::under(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets"));
    let suite = Suite::load(&spec, &assets)?;
    let cfg = RunConfig {
        agent: agent.clone(),
        traffic: TrafficLevel::Regular,
        protocol: Protocol::Leaderboard,
        seeds: seeds.parse::<SeedRange>()?,
        shard: Shard::resolve(None, |_| None)?,
        jobs: 0,
        out: PathBuf::from(out),
        progress: true,
    };
    let start = std::time::Instant::now();
    let summary = evaluate(&suite, &cfg, &registry, &Scenario::default())?;
    println!("{summary:?} in {:.1} s", start.elapsed().as_secs_f64());
    println!("{}", markdown(&merge_dir(&cfg.out)?));
    Ok(())
}
