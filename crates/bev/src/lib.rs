//! The bird's-eye-view rasteriser: the world state of every model and the cost's input.
//!
//! A BEV frame is a binary `C × H × W` raster of the semantic classes of SPEC §1 (default all 12,
//! 192 × 192 at 0.2 m/px, 38.4 m ahead of the ego), stored bit-packed ([`BevFrame`]). Shapes are
//! rasterised exactly — a pixel is set iff its centre lies inside the shape ([`raster`]); static map
//! layers are pre-rendered once per map into a world-frame raster and sampled through the ego pose
//! each frame ([`static_layer`]). Frames export to `.npy` ([`npy`]) and to colour images with the
//! thesis legend ([`legend`]), and [`timelapse`] writes animated GIFs and PNG strips of any RGB
//! frames for the rest of the project.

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
pub use map_layers::MapLayers;
pub use renderer::BevRenderer;
pub use scene::{Ego, FrameInput, LightState, Pedestrian, Scene, VehicleBox};
