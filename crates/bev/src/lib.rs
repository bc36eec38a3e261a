//! The bird's-eye-view rasteriser: the world state of every model and the cost's input.
//!
//! A BEV frame is a binary `C × H × W` raster of the semantic classes of SPEC §1 (default all 12,
//! 192 × 192 at 0.2 m/px, 38.4 m ahead of the ego), stored bit-packed ([`BevFrame`]). Shapes are
//! rasterised exactly — a pixel is set iff its centre lies inside the shape ([`raster`]); static map
//! layers are pre-rendered once per map into a world-frame raster and sampled through the ego pose
//! each frame ([`static_layer`]). Frames export to `.npy` ([`npy`]) and to colour images with the
//! thesis legend ([`legend`]), and [`timelapse`] writes animated GIFs and PNG strips of any RGB
//! frames for the rest of the project.
//!
//! Rendering a frame each simulation step:
//!
//! ```text
//! let layers = Arc::new(MapLayers::build(&net, 0.2)?);          // once per map, share across threads
//! let mut renderer = BevRenderer::new(layers, BevConfig::default())?; // once per environment
//! renderer.set_route_polyline(&net, &route_xy);                  // once per route
//! let mut frame = BevFrame::for_config(renderer.config());       // reuse every step
//! renderer.render(&FrameInput { ego, vehicles: &boxes, pedestrians: &peds, lights: &states }, &mut frame)?;
//! frame.write_dense_f32(&mut tensor_buffer);                     // or to_npy_bytes / legend::to_rgb
//! ```
//!
//! `lights[k]` is the state of `layers.lights()[k]` (map a signal id once with
//! `layers.light_index(id)`). After warm-up a frame allocates nothing.

pub mod bench;
pub mod compare;
pub mod config;
pub mod error;
pub mod frame;
mod fsutil;
pub mod legend;
pub mod map_layers;
pub mod npy;
pub mod raster;
pub mod renderer;
pub mod scene;
pub mod static_layer;
pub mod timelapse;

pub use config::{BevConfig, Channel};
pub use error::{BevError, Result};
pub use frame::BevFrame;
pub use map_layers::{Item, LightSpec, MapLayers, default_lights};
pub use renderer::BevRenderer;
pub use scene::{Ego, FrameInput, LightState, Pedestrian, Scene, VehicleBox};
