//! Driving agents that act by optimising the differentiable cost (thesis §5.2.2) in the embedded
//! simulator, and the thesis's pictures of them.
//!
//! - [`agent`]: [`PlannerAgent`] — a [`tarmac_drive::Driver`]: the percept's BEV and route target,
//!   a planner of `tarmac-plan` (gradient MPC, GradCEM, MPPI, multi-start), first action through
//!   the drive rules' safety layers.
//! - [`picture`]: the Fig. 5.7 timelapse (BEV with predicted positions over heatmaps) and drive-GIF
//!   frames.
//!
//! [`register`] adds every planner of [`PLANNERS`] to a driver registry.

pub mod agent;
pub mod error;
pub mod picture;

pub use agent::{
    ActionPrior, AgentConfig, AgentStats, PLAN_HORIZON, PlannerAgent, PlannerSettings, PlannerSpec,
    PlanningEgo, Recorder, Snapshot, WorldPredictor,
};
pub use error::AgentError;

use std::path::Path;

use tarmac_cost::{KinematicBicycle, ResidualBicycle};
use tarmac_drive::{HandRules, Registry};
use tarmac_plan::{
    GradCem, GradCemConfig, GradientMpc, MpcConfig, Mppi, MppiConfig, MultiStart, MultiStartConfig,
};

/// The shipped ego model (`assets/models/ego/ego.json`, written by `tarmac train ego`), compiled
/// in so that a fresh clone drives with it from any working directory.
const SHIPPED_EGO_MODEL: &str = include_str!("../../../assets/models/ego/ego.json");

/// The shipped residual ego model (`assets/models/ego/ego_residual.json`, written by `tarmac train
/// ego` with `assets/models/ego/residual.toml`), compiled in for [`MPC_RESIDUAL`].
const SHIPPED_RESIDUAL_EGO_MODEL: &str =
    include_str!("../../../assets/models/ego/ego_residual.json");

/// The registry name of gradient MPC planning with the shipped residual ego model.
pub const MPC_RESIDUAL: &str = "mpc-residual";

/// Gradient MPC, Algorithm 1 (T = 10, n = 40 Adam steps, warm start).
pub const MPC: PlannerSpec = PlannerSpec {
    name: "mpc",
    description: "gradient MPC (thesis Algorithm 1): Adam on the action sequence through the cost, warm-started",
    build: |s| {
        Ok(Box::new(GradientMpc::new(
            s.model,
            s.cost,
            s.weights,
            MpcConfig::default(),
        )?))
    },
};

/// GradCEM: 10 samples × 5 CEM × 8 gradient iterations, top 4 (the thesis code's trial).
pub const GRADCEM: PlannerSpec = PlannerSpec {
    name: "gradcem",
    description: "GradCEM: cross-entropy sampling with gradient refinement of every sample",
    build: |s| {
        Ok(Box::new(GradCem::new(
            s.model,
            s.cost,
            s.weights,
            GradCemConfig {
                seed: s.seed,
                ..GradCemConfig::default()
            },
        )?))
    },
};

/// MPPI (sampling only).
pub const MPPI: PlannerSpec = PlannerSpec {
    name: "mppi",
    description: "MPPI: path-integral sampling around the shifted previous solution, no gradients",
    build: |s| {
        Ok(Box::new(Mppi::new(
            s.model,
            s.cost,
            s.weights,
            MppiConfig {
                seed: s.seed,
                ..MppiConfig::default()
            },
        )?))
    },
};

/// Gradient MPC from several starts (warm start, zeros, full brake, gentle left and right turns,
/// full throttle), keeping the cheapest.
pub const MULTISTART: PlannerSpec = PlannerSpec {
    name: "multistart",
    description: "gradient MPC from six initial sequences (warm start, zeros, brake, left, right, throttle), the cheapest kept",
    build: |s| {
        Ok(Box::new(MultiStart::new(
            s.model,
            s.cost,
            s.weights,
            MultiStartConfig {
                seed: s.seed,
                ..MultiStartConfig::default()
            },
        )?))
    },
};

/// The planners the agents drive with; [`register`] offers each under its name.
pub const PLANNERS: [PlannerSpec; 4] = [MPC, GRADCEM, MPPI, MULTISTART];

/// The planner named `name`, if it is one of [`PLANNERS`].
pub fn planner(name: &str) -> Option<PlannerSpec> {
    PLANNERS.into_iter().find(|p| p.name == name)
}

/// A fresh planner agent with the default settings ([`AgentConfig::new`]) for one episode
/// seeded with `seed`.
pub fn planner_agent(spec: PlannerSpec, seed: u64) -> Result<PlannerAgent, AgentError> {
    planner_agent_with(spec, seed, HandRules::default())
}

/// [`planner_agent`] with the hand rules `hand` (an ablation switches some off).
pub fn planner_agent_with(
    spec: PlannerSpec,
    seed: u64,
    hand: HandRules,
) -> Result<PlannerAgent, AgentError> {
    PlannerAgent::new(episode_config(spec, seed, hand)?)
}

/// The default settings of `spec` ([`AgentConfig::new`]) for one episode seeded with `seed`,
/// with the hand rules `hand`: what [`planner_agent_with`] builds, for callers that change more.
pub fn episode_config(
    spec: PlannerSpec,
    seed: u64,
    hand: HandRules,
) -> Result<AgentConfig, AgentError> {
    let mut cfg = AgentConfig::new(spec)?;
    cfg.seed = seed;
    cfg.rules.hand = hand;
    Ok(cfg)
}

/// Adds every planner of [`PLANNERS`] to `registry` as a (non-privileged) planner agent, and
/// [`MPC_RESIDUAL`].
pub fn register(registry: &mut Registry) {
    for spec in PLANNERS {
        registry.register(spec.name, spec.description, move |ctx| {
            planner_agent_with(spec, ctx.seed, ctx.hand_rules)
                .map(|a| Box::new(a) as Box<dyn tarmac_drive::Driver>)
                .map_err(|e| e.to_string())
        });
    }
    registry.register(
        MPC_RESIDUAL,
        "gradient MPC planning with the residual ego model (the bicycle plus an MLP over the last 10 executed actions)",
        |ctx| {
            residual_mpc_agent(ctx.seed, ctx.hand_rules)
                .map(|a| Box::new(a) as Box<dyn tarmac_drive::Driver>)
                .map_err(|e| e.to_string())
        },
    );
}

/// Gradient MPC planning with the shipped residual ego model ([`MPC_RESIDUAL`]).
pub fn residual_mpc_agent(seed: u64, hand: HandRules) -> Result<PlannerAgent, AgentError> {
    let mut cfg = episode_config(MPC, seed, hand)?;
    cfg.residual_ego = Some(shipped_residual_ego_model()?);
    Ok(PlannerAgent::new(cfg)?.named(MPC_RESIDUAL))
}

/// The shipped residual ego model (validated).
pub fn shipped_residual_ego_model() -> Result<ResidualBicycle, AgentError> {
    parse_model(
        SHIPPED_RESIDUAL_EGO_MODEL,
        Path::new("assets/models/ego/ego_residual.json"),
        ResidualBicycle::validate,
    )
}

fn parse_ego_model(text: &str, path: &Path) -> Result<KinematicBicycle, AgentError> {
    parse_model(text, path, KinematicBicycle::validate)
}

/// An ego model from its JSON `text` (read from `path`), checked by `validate`; errors name the
/// file and the place.
fn parse_model<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
    validate: impl Fn(&T) -> Result<(), tarmac_cost::EgoModelError>,
) -> Result<T, AgentError> {
    let error = |reason: String| AgentError::EgoModel {
        path: path.to_path_buf(),
        reason,
    };
    let model: T = serde_json::from_str(text)
        .map_err(|e| error(format!("line {} column {}: {e}", e.line(), e.column())))?;
    validate(&model).map_err(|e| error(e.to_string()))?;
    Ok(model)
}

/// The shipped kinematic ego model (the learned parameters once `tarmac train ego` has written
/// them; until then the cost crate's documented defaults, which the file holds).
pub fn shipped_ego_model() -> Result<KinematicBicycle, AgentError> {
    parse_ego_model(SHIPPED_EGO_MODEL, Path::new("assets/models/ego/ego.json"))
}

/// Reads a kinematic ego model from an `ego.json` file (the cost crate's serde form).
pub fn load_ego_model(path: &Path) -> Result<KinematicBicycle, AgentError> {
    let text = std::fs::read_to_string(path).map_err(|e| AgentError::EgoModel {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    parse_ego_model(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_planner_registers_under_its_name_and_builds() {
        let mut registry = Registry::new();
        register(&mut registry);
        for spec in PLANNERS {
            let entry = registry.get(spec.name).expect("registered");
            assert!(!entry.privileged());
            assert_eq!(entry.build(3).expect("builds").name(), spec.name);
            assert_eq!(planner(spec.name).map(|p| p.name), Some(spec.name));
        }
        let residual = registry.get(MPC_RESIDUAL).expect("registered");
        assert!(!residual.privileged());
        assert_eq!(residual.build(3).expect("builds").name(), MPC_RESIDUAL);
        assert_eq!(registry.names().len(), PLANNERS.len() + 1);
        assert!(planner("expert").is_none());
    }

    #[test]
    fn ego_model_errors_name_file_and_place() {
        assert!(shipped_ego_model().is_ok());
        let e = parse_ego_model("{\"l_r\": 1.0,\n \"wheelbase\": }", Path::new("m.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("m.json") && e.contains("line 2"), "{e}");
        let e = parse_ego_model(
            r#"{"l_r": 1.45, "wheelbase": -2.9, "accel_gain": 5, "steer_gain": 0.6, "dt": 0.05}"#,
            Path::new("n.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("n.json"), "{e}");
        assert!(load_ego_model(Path::new("/nonexistent/ego.json")).is_err());
    }
}
