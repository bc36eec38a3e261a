//! `tarmac bench <what>`: the hot-path benchmarks, one JSON object per result (SPEC §9).
//!
//! Each area's measurements live in its own `bench_<area>` module; this one only dispatches and
//! prints. Results are `{"bench": NAME, "value": NUMBER, "unit": UNIT, "cpu": MODEL, "kernel":
//! KERNEL, ...}` (the CPU's model name and the cost kernel that ran, see `TARMAC_SIMD`), one per
//! line with `--json`, a readable table otherwise.

use anyhow::Result;
use clap::{Args, ValueEnum};
use serde_json::Value;

/// Arguments of `tarmac bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// What to measure.
    what: BenchTarget,
    /// Print one JSON object per result on stdout.
    #[arg(long)]
    json: bool,
}

/// The benchmark areas.
#[derive(Clone, Copy, ValueEnum)]
enum BenchTarget {
    /// Map load per town, nearest-lane query, A* across Town03.
    Map,
    /// Simulator steps per second with regular traffic on Town03, alone and with the BEV.
    Sim,
    /// BEV frames per second, full 12-channel frame.
    Bev,
    /// One cost + gradient evaluation.
    Cost,
    /// One MPC / GradCEM control step.
    Mpc,
    /// Ego-model and world-model training samples per second.
    Train,
    /// Eight simulated hours of traffic per town without ego: NPC stand-stills over 60 s by
    /// what they wait for (anything but a red light counts against liveness).
    Liveness,
}

/// Runs the benchmarks of one area and prints their results.
pub fn run(args: BenchArgs) -> Result<()> {
    let records = match args.what {
        BenchTarget::Map => super::bench_map::run()?,
        BenchTarget::Sim => super::bench_sim::run()?,
        BenchTarget::Bev => super::bench_bev::run()?,
        BenchTarget::Cost => only(super::bench_cost::run()?, &["cost."]),
        BenchTarget::Mpc => only(super::bench_cost::run()?, &["mpc.", "gradcem."]),
        BenchTarget::Train => super::bench_train::run()?,
        BenchTarget::Liveness => super::bench_liveness::run()?,
    };
    // Every record names the machine and the cost kernel that produced it.
    let (cpu, kernel) = (cpu_model(), tarmac_cost::Kernel::from_env()?);
    let records: Vec<Value> = records
        .into_iter()
        .map(|mut r| {
            if let Some(fields) = r.as_object_mut() {
                fields.insert("cpu".into(), cpu.clone().into());
                fields.insert("kernel".into(), kernel.name().into());
            }
            r
        })
        .collect();
    for record in &records {
        if args.json {
            println!("{record}");
        } else {
            let name = record["bench"].as_str().unwrap_or("?");
            let value = record["value"].as_f64().unwrap_or(f64::NAN);
            let unit = record["unit"].as_str().unwrap_or("");
            println!("{name:<40} {value:>14.3} {unit}");
        }
    }
    Ok(())
}

/// The CPU's model name (`/proc/cpuinfo`'s `model name` on Linux), or the architecture where
/// none can be read.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find_map(|l| l.strip_prefix("model name")?.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| format!("unknown {}", std::env::consts::ARCH))
}

/// Keeps the records whose name starts with one of `prefixes`.
fn only(records: Vec<Value>, prefixes: &[&str]) -> Vec<Value> {
    records
        .into_iter()
        .filter(|r| {
            let name = r["bench"].as_str().unwrap_or("");
            prefixes.iter().any(|p| name.starts_with(p))
        })
        .collect()
}
