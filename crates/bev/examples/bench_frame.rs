//! Prints the `bev.frame` benchmark (the same scenario as `tarmac bench bev`) without the CLI:
//! `cargo run --release -p tarmac-bev --example bench_frame [TOWN.xodr] [SECONDS]`.

use std::sync::Arc;
use std::time::Instant;

use tarmac_bev::bench::{CountingAllocator, FrameBench, thread_allocations};
use tarmac_bev::{BevConfig, MapLayers};
use tarmac_map::RoadNetwork;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let town = args.next().unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town03.xodr").into()
    });
    let seconds: f64 = args.next().map_or(Ok(2.0), |s| s.parse())?;
    let net = RoadNetwork::from_file(&town)?;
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
        let mut bench = FrameBench::new(&net, layers.clone(), config.clone(), 40, 10)?;
        let r = bench.run(seconds, &thread_allocations)?;
        println!(
            "{{\"bench\": \"{name}\", \"value\": {:.1}, \"unit\": \"frames/s\", \"channels\": {}, \"size\": {}, \"threads\": 1, \"allocations_per_frame\": {}, \"cpu_frames_per_s\": {:.1}, \"vehicles_in_view\": {:.1}, \"static_layers_ms\": {build_ms:.1}, \"static_raster_bytes\": {}, \"classes\": {}}}",
            r.frames_per_second(),
            config.num_channels(),
            config.height,
            r.allocations as f64 / r.frames as f64,
            r.frames_per_cpu_second().unwrap_or(f64::NAN),
            r.vehicles_in_view,
            layers.raster().byte_len(),
            layers.raster().classes().len(),
        );
    }
    Ok(())
}
