//! Learned forward models of Tarmac (SPEC §3, §8; thesis ch. 4), trained with burn.
//!
//! The ego forward model is the kinematic bicycle of thesis eq. 4.4–4.12 with learnable
//! `θ = (l_r, wheelbase, accel_gain, steer_gain)`. Its single definition is
//! [`tarmac_cost::ego::KinematicBicycle`], which the planners unroll in plain Rust;
//! [`model::BurnBicycle`] is the batched, differentiable mirror used for fitting, kept equal to it
//! by tests. The pipeline:
//!
//! 1. [`collect`]: random-action episodes from an [`collect::EgoTruth`] (the simulator's dynamic
//!    single-track model, see [`truth`]) into a [`data`] set (`.npz` per episode + manifest);
//! 2. [`train`]: Adam on the unrolled L1 loss of eq. 4.13–4.17, with checkpoints and resume;
//! 3. [`eval`]: location / rotation MAE over the horizon, by horizon, speed and steering;
//! 4. [`plot`]: the thesis's Fig. 4.2, 4.4 and 4.5 as PNG.
//!
//! The world forward model ([`world`]) is the conditional VAE of thesis Fig. 4.3 over BEV frames:
//! expert data collection ([`world::collect`], [`world::data`]), unrolled training
//! ([`world::train`]), the thesis's per-class metrics and Fig. 4.6 ([`world::eval`]), and the
//! planners' world predictor ([`world::predict`], the `mpc-world` agent).
//!
//! Backends: burn's `flex` CPU backend with autodiff by default; `cuda` / `wgpu` cargo features
//! add burn's GPU backends (they compile without a GPU).

pub mod agents;
pub mod atomic;
mod channels;
pub mod checkpoint;
pub mod collect;
pub mod data;
pub mod error;
pub mod eval;
#[cfg(test)]
mod fingerprint;
pub mod learner;
pub mod limits;
pub mod model;
pub mod npz;
pub mod plot;
pub mod policy;
pub mod residual;
pub mod tensor_cost;
pub mod train;
pub mod truth;
pub mod weights;
pub mod world;

pub use error::{LearnError, Result};

/// The names [`training_device`] accepts in this build.
pub const DEVICES: &[&str] = &[
    "flex",
    #[cfg(feature = "cuda")]
    "cuda",
    #[cfg(feature = "wgpu")]
    "wgpu",
];

/// The autodiff device to train on, by name: `flex` (burn's pure-Rust CPU backend, always
/// available), `cuda` or `wgpu` (only in builds with the crate's feature of that name; the GPU
/// itself is looked for when the first tensor is made).
pub fn training_device(name: &str) -> Result<burn::tensor::Device> {
    use burn::tensor::Device;
    match name {
        "flex" => Ok(Device::flex().autodiff()),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(burn::tensor::DeviceIndex::Default).autodiff()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(burn::tensor::DeviceKind::default()).autodiff()),
        other => Err(LearnError::UnknownDevice {
            name: other.to_string(),
            available: DEVICES.join(", "),
        }),
    }
}

/// The CPU device for inference (no autodiff): burn's `flex` backend.
pub fn inference_device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}

/// The simulation time step (s), SPEC §1.
pub const DT: f64 = tarmac_sim::DT;

/// The ego model the project ships (`assets/models/ego/ego.json`), compiled in so that every
/// tool and planner can use it without locating the assets directory.
pub const SHIPPED_EGO_JSON: &str = include_str!("../../../assets/models/ego/ego.json");

/// Parses [`SHIPPED_EGO_JSON`] (checked by a test, so this fails only on a hand-edited build).
pub fn shipped_ego_model() -> Result<tarmac_cost::ego::KinematicBicycle> {
    let path = std::path::PathBuf::from("assets/models/ego/ego.json");
    let model: tarmac_cost::ego::KinematicBicycle = serde_json::from_str(SHIPPED_EGO_JSON)
        .map_err(|source| LearnError::Json {
            path: path.clone(),
            cause: source,
        })?;
    model.validate().map_err(|e| LearnError::Model {
        path,
        message: e.to_string(),
    })?;
    Ok(model)
}

#[cfg(test)]
mod tests {
    #[test]
    fn shipped_model_parses_and_is_valid() {
        super::shipped_ego_model().expect("shipped ego.json parses and is valid");
    }

    #[test]
    fn devices_by_name() {
        assert!(super::training_device("flex").is_ok());
        let err = super::training_device("tpu").unwrap_err().to_string();
        assert!(err.contains("tpu") && err.contains("flex"), "{err}");
    }
}
