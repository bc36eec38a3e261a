//! `tarmac cost eval`: the differentiable cost and its gradient for a given state, action sequence
//! and BEV (SPEC §9), evaluated exactly (`f64`) by `tarmac-cost`.

use anyhow::Context;
use std::path::PathBuf;
use tarmac_cost::channel;
use tarmac_cost::io::CostEvalRequest;

/// Subcommands of `tarmac cost`.
#[derive(clap::Subcommand)]
pub enum CostCommand {
    /// Cost, per-class breakdown and gradient w.r.t. the actions for a JSON request
    /// (`state`, `actions`, `target`, `bev`, optional parameters; see SPEC §9).
    Eval {
        /// The request file.
        #[arg(long)]
        input: PathBuf,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// Runs a `tarmac cost` subcommand.
pub fn run(cmd: CostCommand) -> anyhow::Result<()> {
    match cmd {
        CostCommand::Eval { input, json } => {
            let req = CostEvalRequest::load(&input)?;
            let out = req.evaluate(&input)?;
            if json {
                let text = serde_json::to_string(&out).context("serialising the answer")?;
                println!("{text}");
                return Ok(());
            }
            println!(
                "cost {:.6}  (map {:.6}, target {:.6}, jerk {:.6})",
                out.cost, out.map, out.target, out.jerk
            );
            println!("per class (discounted, weighted):");
            for (k, v) in out.per_class.iter().enumerate() {
                let name = channel::NAMES.get(k).copied().unwrap_or("channel");
                println!("  {k:>2} {name:<18} {v:>14.6}");
            }
            println!("gradient [d_acc, d_steer] per step:");
            for (t, g) in out.grad.iter().enumerate() {
                println!("  {:>2} {:>14.6} {:>14.6}", t + 1, g[0], g[1]);
            }
            Ok(())
        }
    }
}
