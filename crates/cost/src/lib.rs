//! The differentiable driving cost of the thesis (§5.2.1, SPEC §4) and its analytic gradient.
//!
//! - [`ego`]: the reference kinematic bicycle behind the [`EgoModel`] trait, with the Jacobians the
//!   adjoint pass and parameter learners need.
//! - [`bev`]: the `C × H × W` binary raster in the ego frame of SPEC §1 ([`BevView`], [`Bev`]).
//! - [`residual`]: the bicycle plus an MLP correction that reads the recent actions, as a
//!   planner's model with memory.
//! - [`heatmap`]: the ego heatmap (the thesis code's form) and the fused, support-restricted kernel.
//! - [`weights`]: class / target / jerk weights: constant, normal-distributed, situational.
//! - [`cost`]: the total cost over a horizon, its gradient w.r.t. the actions, and the breakdown.
//! - [`io`]: the `tarmac cost eval` request and answer (SPEC §9).
//! - [`kernel`]: which build of the hot loops runs (generic, AVX2, AVX-512; `TARMAC_SIMD`).
//!
//! This crate does not depend on the map, simulator or BEV renderer crates: the world enters as raw
//! rasters, the ego as `(x, y, yaw, v)` in the raster's ego frame.

pub mod bev;
pub mod cost;
pub mod ego;
pub mod heatmap;
pub mod io;
pub mod kernel;
pub mod residual;
pub mod weights;

pub use bev::{Bev, BevError, BevView, channel};
pub use cost::{CostBreakdown, CostEngine, CostError, CostParams, Target, World, wrap_angle};
pub use ego::{Action, EgoModel, EgoModelError, KinematicBicycle, State, StepJacobian};
pub use heatmap::{HeatmapError, HeatmapParams, Real};
pub use kernel::{Kernel, KernelError, SIMD_ENV};
pub use residual::{ResidualBicycle, ResidualEgo};
pub use weights::{
    ConstantWeights, CostWeights, NormalWeights, Situation, SituationRule, SituationalWeights,
    WeightContext, WeightError, WeightFunction,
};
