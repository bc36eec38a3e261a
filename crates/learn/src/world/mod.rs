//! The world forward model (SPEC §3; thesis §4.2.2, Fig. 4.3): a conditional VAE over BEV frames.
//!
//! 1. [`collect`]: the expert drives random routes in traffic; every frame's 12-channel BEV is
//!    stored bit-packed per episode with ego states, actions, light states and radar ([`data`]);
//! 2. [`data`]: windows of `N` context and `T` future frames, a channel subset and a rate, plain or
//!    ego-motion compensated.
pub mod collect;
pub mod data;
pub mod eval;
pub mod model;
pub mod train;
