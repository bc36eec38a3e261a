//! Planners that act by optimising the differentiable driving cost (thesis §5.2.2, SPEC §5).
//!
//! Every planner implements [`Planner`]: given the current ego state (in the BEV's ego frame), the
//! world over the horizon ([`World`]: the last frame repeated or T predicted frames) and the target,
//! it returns a [`Plan`]: the first action to execute, the optimised sequence, the predicted ego
//! trajectory and the cost split by class and step. Planners own every buffer they use, so after the
//! first call a control step allocates nothing but what the weight function's sets may clone
//! (none for the provided ones, whose buffers are reused).
//!
//! - [`GradientMpc`]: Algorithm 1 with the thesis code's settings (T = 10, n = 40 Adam iterations,
//!   lr 0.05, gradient-norm clip 1, zero initial actions, warm start from the shifted solution).
//! - [`GradCem`]: GradCEM (Bharadhwaj et al. 2020): a sampled population refined by gradient steps,
//!   refit on the elites.
//! - [`Mppi`]: model-predictive path integral control (sampling only, no gradient).
//! - [`MultiStart`]: gradient MPC from several initialisations, the best kept.
//!
//! Every planner takes an optional one-shot action prior ([`Planner::set_prior`]): an initial
//! sequence proposed by someone else (a learned policy: "policy + MPC", issue #9), tried against
//! the planner's own start.

pub mod bench;
mod optim;
mod planners;

pub use optim::{AdamConfig, Optimiser};
pub use planners::{
    GradCem, GradCemConfig, GradientMpc, MpcConfig, Mppi, MppiConfig, MultiStart, MultiStartConfig,
};
pub use tarmac_cost::{
    Action, CostBreakdown, CostParams, CostWeights, EgoModel, State, Target, World,
};

/// Errors of planning.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    /// The cost could not be evaluated (bad frame, weights, state…).
    #[error("planner cost: {0}")]
    Cost(#[from] tarmac_cost::CostError),
    /// A configuration value is invalid.
    #[error("planner config: `{field}` {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The action prior given by [`Planner::set_prior`] has the wrong length for the horizon.
    #[error("planner prior: {got} actions given for a horizon of {expected}")]
    PriorLength {
        /// The planner's horizon.
        expected: usize,
        /// The prior's length.
        got: usize,
    },
    /// The action prior given by [`Planner::set_prior`] holds a NaN or infinite component.
    #[error("planner prior: action {index} is not finite ({action:?})")]
    PriorNotFinite {
        /// Index of the first bad action in the prior.
        index: usize,
        /// The action.
        action: Action,
    },
}

/// The result of one planning call.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plan {
    /// The action to execute now (`actions[0]`).
    pub first_action: Action,
    /// The optimised action sequence over the horizon, each component in `[-1, 1]`.
    pub actions: Vec<Action>,
    /// Predicted ego states `s_1 … s_T` under `actions`.
    pub trajectory: Vec<State>,
    /// The cost of `actions` (as optimised, in the planner's `f32` engine).
    pub cost: f64,
    /// Exact split of the cost by class, step and term.
    pub breakdown: CostBreakdown,
}

/// A planner over the differentiable cost.
pub trait Planner {
    /// Plans one control step. `state` and `target` are in the frame of `world`'s rasters (the
    /// current ego usually at the origin, x forward).
    fn plan(
        &mut self,
        state: &State,
        world: &World<'_>,
        target: &Target,
    ) -> Result<&Plan, PlanError>;
    /// Forgets the warm start (e.g. at the start of an episode), and a prior not yet used.
    fn reset(&mut self);
    /// The next [`Planner::plan`] call also considers `prior` — an action sequence of the planner's
    /// horizon, e.g. a learned policy's proposal, as TD-MPC seeds its planner with its policy — as
    /// an initial sequence; components are clamped to `[-1, 1]`. It is used by that one call and
    /// then forgotten (also when the call fails). The single-start planners start from whichever of
    /// the usual start (the shifted previous solution, or zeros) and the prior has the lower cost
    /// under that step's weights and world (ties: the usual start); [`MultiStart`] adds it as one
    /// more start. A prior of the wrong length or with a non-finite component makes that `plan`
    /// call fail with [`PlanError::PriorLength`] / [`PlanError::PriorNotFinite`] rather than being
    /// ignored, so that a caller's horizon mismatch cannot go unnoticed.
    fn set_prior(&mut self, prior: &[Action]);
    /// The actions executed before the next plan's first step, newest first: the memory of an ego
    /// model that reads earlier actions ([`EgoModel::memory`]); ignored by a Markov model.
    fn set_executed(&mut self, executed: &[Action]);
    /// Short name for logs (`mpc`, `gradcem`, `mppi`, `multistart`).
    fn name(&self) -> &'static str;
}
