//! The world forward model (SPEC §3; thesis §4.2.2, Fig. 4.3): a conditional VAE over BEV frames.
//!
//! 1. [`collect`]: the expert drives random routes in traffic; every frame's 12-channel BEV is
//!    stored bit-packed per episode with ego states, actions, light states and radar ([`data`]);
//! 2. [`data`]: windows of `N` context and `T` future frames, a channel subset and a rate, plain or
//!    ego-motion compensated;
//! 3. [`model`]: the CVAE (past and future encoders, posterior and learned prior, decoder), and
//!    [`motion`]: the constant-velocity extrapolation of vehicles (a baseline, and an anchor);
//! 4. [`train`]: Adam on the unrolled BCE + β·KL loss, feeding predictions back, with checkpoints;
//! 5. [`eval`]: per-class IoU / precision / recall / F1 over the horizon, straight vs turning, and
//!    the picture of thesis Fig. 4.6;
//! 6. [`predict`]: the trained model as the planners' world predictor ([`history`]: the model's
//!    view of a running drive, which the policy network's world features also read).
pub mod collect;
pub mod data;
pub mod eval;
pub mod history;
pub mod model;
pub mod motion;
pub mod predict;
pub mod train;

use std::path::PathBuf;

/// The shipped world model the `mpc-world` agent predicts with (an ego-motion-compensated
/// simple-case model, `assets/models/world/<this>/`).
pub const PREDICTOR_MODEL: &str = "simple-n10-comp";

/// The project's `assets/` directory: `$TARMAC_ASSETS` if set, else the one in the source tree.
pub fn assets_dir() -> PathBuf {
    match std::env::var_os("TARMAC_ASSETS") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets")),
    }
}

/// The directory of a shipped world model.
pub fn shipped_model_dir(name: &str) -> PathBuf {
    assets_dir().join("models").join("world").join(name)
}
