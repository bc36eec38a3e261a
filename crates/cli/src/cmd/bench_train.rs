//! `train.ego` / `train.world` / `train.policy` benchmarks: training throughput of the ego model,
//! the world model and the policy network on one core, in windows (samples) per second, on freshly
//! collected data.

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
    let world = world()?;
    let policy = policy()?;
    Ok(vec![
        serde_json::json!({
            "bench": "train.ego",
            "value": report.windows_per_s,
            "unit": "samples/s",
            "threads": 1,
            "batch_size": config.batch_size,
            "horizon": config.horizon,
            "windows": report.train_windows,
        }),
        world,
        policy,
    ])
}

/// `train.policy`: 100 Adam steps of the default policy configuration (cost + BC, batch 32,
/// T = 10 unrolled through the ego model with the cost over 64 × 64 maps) on samples of 12 expert
/// drives in Town01 (every 16th frame; 12 so that the validation split has a drive) made with the
/// shipped world model. One sample is one
/// 10-step unroll with its backward pass; building the samples is not timed.
fn policy() -> anyhow::Result<serde_json::Value> {
    use tarmac_learn::policy::samples::SampleConfig;
    use tarmac_learn::policy::train::{PolicyTrainConfig, train_policy};
    use tarmac_learn::world::collect::{TownMap, WorldCollectConfig, collect_world};
    use tarmac_learn::world::data::WorldDataset;
    let dir = std::env::temp_dir().join(format!("tarmac-bench-policy-{}", std::process::id()));
    let town = TownMap::load("Town01", &crate::town::resolve_town("Town01")?)?;
    let collect_cfg = WorldCollectConfig {
        episodes: 12,
        seed: 1,
        ..WorldCollectConfig::default()
    };
    collect_world(&[town], &collect_cfg, &dir.join("data"), &mut |_, _| {})?;
    let data = WorldDataset::load(&dir.join("data"))?;
    let config = PolicyTrainConfig {
        steps: 100,
        val_every: 100,
        val_samples: 16,
        samples: SampleConfig {
            every: 16,
            ..SampleConfig::default()
        },
        ..PolicyTrainConfig::default()
    };
    let device = tarmac_learn::training_device("flex")?;
    let report = train_policy(
        &data,
        &dir.join("data"),
        &dir.join("out"),
        &config,
        false,
        &device,
        &mut |_| {},
    )?;
    // Best effort: the benchmark's scratch directory.
    let _ = std::fs::remove_dir_all(&dir);
    Ok(serde_json::json!({
        "bench": "train.policy",
        "value": report.samples_per_s,
        "unit": "samples/s",
        "threads": 1,
        "batch_size": config.batch_size,
        "horizon": config.samples.horizon,
        "loss": config.loss.name(),
        "resolution": [12, 64, 64],
    }))
}

/// `train.world`: 40 Adam steps of the default world-model configuration (simple case, 64 × 64 at
/// 0.6 m/px, N = 10 context and T = 10 unrolled frames, batch 8) on 6 expert drives in Town01.
/// One sample is one window (20 frames, 10 predicted steps with their backward pass).
fn world() -> anyhow::Result<serde_json::Value> {
    use tarmac_learn::world::collect::{TownMap, WorldCollectConfig, collect_world};
    use tarmac_learn::world::data::WorldDataset;
    use tarmac_learn::world::train::{WorldTrainConfig, train_world};
    let dir = std::env::temp_dir().join(format!("tarmac-bench-world-{}", std::process::id()));
    let town = TownMap::load("Town01", &crate::town::resolve_town("Town01")?)?;
    let collect_cfg = WorldCollectConfig {
        episodes: 6,
        seed: 1,
        ..WorldCollectConfig::default()
    };
    collect_world(&[town], &collect_cfg, &dir.join("data"), &mut |_, _| {})?;
    let data = WorldDataset::load(&dir.join("data"))?;
    let config = WorldTrainConfig {
        steps: 40,
        val_every: 40,
        val_windows: 8,
        ..WorldTrainConfig::default()
    };
    let device = tarmac_learn::training_device("flex")?;
    let report = train_world(
        &data,
        &dir.join("data"),
        &dir.join("out"),
        &config,
        false,
        &device,
        &mut |_| {},
    )?;
    // Best effort: the benchmark's scratch directory.
    let _ = std::fs::remove_dir_all(&dir);
    Ok(serde_json::json!({
        "bench": "train.world",
        "value": report.windows_per_s,
        "unit": "samples/s",
        "threads": 1,
        "batch_size": config.batch_size,
        "context": config.context,
        "horizon": config.horizon,
        "resolution": [6, 64, 64],
    }))
}
