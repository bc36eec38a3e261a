//! Fuzzes `bev render`'s scene JSON: any bytes must give a scene or a `BevError` naming the place,
//! and a scene that parses must render (on CARLA's small Stencil map, 32 × 32 px) without a panic
//! and in bounded time, whatever its coordinates and route segments (a `[[0, 0], [1e10, 1e10]]`
//! route once spun for minutes).
//!
//! Run: `cd fuzz && cargo +nightly fuzz run scene_json corpus/scene_json seeds/scene_json`
#![no_main]

use std::path::Path;
use std::sync::{Arc, OnceLock};

use libfuzzer_sys::fuzz_target;
use tarmac_bev::{BevConfig, BevFrame, BevRenderer, MapLayers, Scene};
use tarmac_map::RoadNetwork;

const STENCIL: &[u8] = include_bytes!("../../assets/maps/small/Stencil.xodr");

fn map() -> &'static (RoadNetwork, Arc<MapLayers>) {
    static MAP: OnceLock<(RoadNetwork, Arc<MapLayers>)> = OnceLock::new();
    MAP.get_or_init(|| {
        let net = RoadNetwork::from_bytes(STENCIL, "Stencil.xodr").expect("Stencil loads");
        let layers = Arc::new(MapLayers::build(&net, 0.4).expect("layers build"));
        (net, layers)
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz.json");
    let Ok(scene) = Scene::from_json(text, path) else {
        return;
    };
    let (net, layers) = map();
    let config = BevConfig {
        height: 32,
        width: 32,
        meters_per_pixel: 0.4,
        ..BevConfig::default()
    };
    let mut renderer = BevRenderer::new(Arc::clone(layers), config.clone()).expect("renderer");
    let mut frame = BevFrame::for_config(&config);
    let _ = renderer.render_scene(net, &scene, path, &mut frame);
});
