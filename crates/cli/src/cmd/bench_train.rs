//! `train.ego` benchmark: training throughput of the ego model on one core, in windows (samples)
//! per second, on a freshly collected random-action set driven on the simulator's dynamics.

use tarmac_learn::collect::{CollectConfig, collect};
use tarmac_learn::data::Dataset;
use tarmac_learn::train::{TrainConfig, train};
use tarmac_learn::truth::PlaneTruth;

/// Runs the benchmark: 24 episodes × 200 steps, 3 epochs of the default configuration. One
/// sample is one 10-step training window. burn's `flex` backend is built without its `rayon`
/// feature, so this is one thread.
pub fn run() -> anyhow::Result<Vec<serde_json::Value>> {
    let dir = std::env::temp_dir().join(format!("tarmac-bench-train-{}", std::process::id()));
    let mut truth = PlaneTruth::new(tarmac_sim::VehicleParams::default());
    let collect_cfg = CollectConfig {
        episodes: 24,
        seed: 1,
        ..CollectConfig::default()
    };
    collect(&mut truth, &collect_cfg, &dir.join("data"), &mut |_, _| {})?;
    let data = Dataset::load(&dir.join("data"))?;
    let config = TrainConfig {
        epochs: 3,
        ..TrainConfig::default()
    };
    let report = train(&data, &dir.join("out"), &config, false, &mut |_| {})?;
    // Best effort: the benchmark's scratch directory.
    let _ = std::fs::remove_dir_all(&dir);
    Ok(vec![serde_json::json!({
        "bench": "train.ego",
        "value": report.windows_per_s,
        "unit": "samples/s",
        "threads": 1,
        "batch_size": config.batch_size,
        "horizon": config.horizon,
        "windows": report.train_windows,
    })])
}
