//! Benchmarks of the cost and the planners (`tarmac bench cost|mpc`): single-threaded timings on a
//! synthetic 12 × 192 × 192 frame, as SPEC §9 `bench --json` records.

use serde_json::json;

/// Runs the cost/planner benchmarks and returns one record per benchmark:
/// `cost.eval` (µs per cost + gradient evaluation over T = 10), `mpc.control_step` (ms, 40 Adam
/// iterations), `mpc.control_step.oblique` (the same with the ego heading 0.4 rad off the raster's
/// axes), `gradcem.control_step` (ms, 10 samples × 5 CEM × 8 gradient iterations) and
/// `mpc.control_step.predicted_frames` (ms, 10 distinct frames instead of the repeated one) and
/// `mpc.control_step.residual_ego` (the first, planning with the shipped residual ego model).
pub fn run() -> anyhow::Result<Vec<serde_json::Value>> {
    let residual = tarmac_agents::shipped_residual_ego_model()?;
    let results = tarmac_plan::bench::run(Some(&residual))?;
    Ok(results
        .into_iter()
        .map(|r| {
            json!({
                "bench": r.name,
                "value": r.value,
                "unit": r.unit,
                "cpu_value": r.cpu_value,
                "iterations": r.gradient_evaluations,
                "T": r.horizon,
                "resolution": r.resolution,
                "repetitions": r.repetitions,
                "threads": 1,
            })
        })
        .collect())
}
