//! `tarmac agents`: the driver registry — every agent `tarmac drive` and `tarmac eval` know, with
//! a line on each and whether it reads the simulator's world (privileged) or only the percept.

use anyhow::Result;
use clap::Args;
use tarmac_drive::Registry;

/// Arguments of `tarmac agents`.
#[derive(Args, Debug)]
pub struct AgentsArgs {
    /// Print the registry as JSON (an array of `{name, privileged, description}`).
    #[arg(long)]
    pub json: bool,
}

/// The one registry of the binary ([`tarmac_learn::agents::registry`]).
pub fn registry() -> Registry {
    tarmac_learn::agents::registry()
}

/// Runs `tarmac agents`.
pub fn run(args: AgentsArgs) -> Result<()> {
    let registry = registry();
    if args.json {
        let list: Vec<serde_json::Value> = registry
            .entries()
            .map(|e| {
                serde_json::json!({
                    "name": e.name(),
                    "privileged": e.privileged(),
                    "description": e.description(),
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(());
    }
    let width = registry
        .entries()
        .map(|e| e.name().len())
        .max()
        .unwrap_or(0);
    for e in registry.entries() {
        let tag = if e.privileged() { " (privileged)" } else { "" };
        println!("{:width$}  {}{tag}", e.name(), e.description());
    }
    println!(
        "\nA non-privileged agent's hand rules switch off with NAME@no-curve-speed,no-throttle-cut,no-steer-limit,no-stop-signs,no-recovery \
         (any of them)."
    );
    Ok(())
}
