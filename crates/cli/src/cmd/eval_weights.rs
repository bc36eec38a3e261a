//! `tarmac eval-weights --data DIR[,DIR] [--weights DIR] [--json]`: how closely the gradient MPC's
//! plans follow the expert on every state of some datasets, under the hand weight sets and under
//! learned ones (`tarmac train weights`): the imitation figures of the trainer, on data the weights
//! were not learned from (other towns, other seeds).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use tarmac_agents::AgentConfig;
use tarmac_learn::weights::train::{Imitation, WeightSets, eval_weights};
use tarmac_learn::weights::{WeightsFile, shipped_weights_dir};

/// Arguments of `tarmac eval-weights`.
#[derive(Args)]
pub struct EvalWeightsArgs {
    /// Dataset directories from `tarmac collect world --size 192` (comma-separated or repeated).
    #[arg(long, required = true, value_delimiter = ',')]
    data: Vec<PathBuf>,
    /// Directory of the learned weights (weights.json); defaults to the shipped
    /// assets/models/weights/situational.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// A state every this many frames.
    #[arg(long, default_value_t = 4)]
    every: usize,
    /// Worker threads (0: all cores); the figures do not depend on it.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Print the figures as JSON instead of a Markdown table.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac eval-weights`.
pub fn run(args: EvalWeightsArgs) -> anyhow::Result<()> {
    let name = args.weights.as_ref().map_or_else(
        || "learned (shipped)".to_string(),
        |d| d.display().to_string(),
    );
    let dir = args.weights.unwrap_or_else(shipped_weights_dir);
    let learned = WeightsFile::load(&dir)?;
    let sources = [
        (
            "hand".to_string(),
            WeightSets::of(&AgentConfig::default_weights()),
        ),
        (name, learned.sets),
    ];
    let scored = eval_weights(&args.data, &sources, args.every, args.threads)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&scored).context("serialising the figures")?
        );
        return Ok(());
    }
    println!(
        "| weights | situation | states | first action \\|Δacc\\| | first action \\|Δsteer\\| | trajectory L2 (m) | final position (m) |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|");
    let row = |source: &str, situation: &str, i: &Imitation| {
        println!(
            "| {source} | {situation} | {} | {:.3} | {:.3} | {:.3} | {:.3} |",
            i.states, i.first_acc_mae, i.first_steer_mae, i.trajectory_l2, i.final_l2
        );
    };
    for s in &scored {
        row(&s.source, "all", &s.all);
        for (name, i) in ["drive", "stop", "turn"].iter().zip(&s.by_situation) {
            row(&s.source, name, i);
        }
    }
    Ok(())
}
