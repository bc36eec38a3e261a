//! `bench bev`: BEV frames per second on one core (SPEC §9 bench shape), and allocations per frame.
//!
//! The scenario is [`tarmac_bev::bench::FrameBench`] on Town03: a full 12 × 192 × 192 frame with
//! the 40 nearest vehicles (≈ 39 inside the frame's radius), 10 pedestrians and cycling lights,
//! the ego driving a 500 m route; plus the world model's 8-class 96² frame.
//!
//! `value` is frames per second of wall time; `cpu_frames_per_s` divides by the CPU time the
//! thread really ran (Linux), the fairer one-core figure on a busy machine.
//!
//! With the `alloc-count` feature (`cargo build --release -p tarmac --features alloc-count`) the
//! binary's global allocator is `tarmac_bev::bench::CountingAllocator` (the system allocator plus
//! one thread-local increment per call) and the result carries `allocations_per_frame`; without
//! it every other command runs on the plain system allocator and the field is absent. The bev
//! crate's `tests/alloc.rs` checks the zero-allocation property in CI either way.

use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use tarmac_bev::bench::{FrameBench, thread_allocations};
use tarmac_bev::{BevConfig, MapLayers};
use tarmac_map::RoadNetwork;

use crate::town::resolve_town;

#[cfg(feature = "alloc-count")]
#[global_allocator]
static GLOBAL: tarmac_bev::bench::CountingAllocator = tarmac_bev::bench::CountingAllocator;

/// Runs the BEV benchmarks; one JSON object per result.
pub fn run() -> Result<Vec<serde_json::Value>> {
    let net = RoadNetwork::from_file(resolve_town("Town03")?)?;
    let mut out = Vec::new();
    for (name, config) in [
        ("bev.frame", BevConfig::default()),
        (
            "bev.frame.world_model_hard_96",
            BevConfig::world_model_hard(96)?,
        ),
    ] {
        let t = Instant::now();
        let layers = Arc::new(MapLayers::build(&net, config.meters_per_pixel)?);
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        if name == "bev.frame" {
            out.push(serde_json::json!({
                "bench": "bev.static_layers.Town03",
                "value": build_ms,
                "unit": "ms",
                "meters_per_pixel": config.meters_per_pixel,
                "bytes": layers.raster().byte_len(),
                "classes": layers.raster().classes().len(),
            }));
        }
        let mut bench = FrameBench::new(&net, layers, config.clone(), 40, 10)?;
        let r = bench.run(2.0, &thread_allocations)?;
        let mut result = serde_json::json!({
            "bench": name,
            "value": r.frames_per_second(),
            "unit": "frames/s",
            "channels": config.num_channels(),
            "size": config.height,
            "threads": 1,
            "cpu_frames_per_s": r.frames_per_cpu_second(),
            "vehicles_in_view": r.vehicles_in_view,
            "frames": r.frames,
            "town": "Town03",
        });
        if cfg!(feature = "alloc-count") {
            result["allocations_per_frame"] =
                (r.allocations as f64 / r.frames.max(1) as f64).into();
        }
        out.push(result);
    }
    Ok(out)
}
