//! Driving agents that act by optimising the differentiable cost (thesis §5.2.2) in the embedded
//! simulator, the thesis's pictures of them, and scripted thesis scenarios.
//!
//! - [`agent`]: [`PlannerAgent`] — BEV of the world each step, target on the route, a planner of
//!   `tarmac-plan` (gradient MPC, GradCEM, MPPI), first action to the simulator's control.
//! - [`view`]: the bridge from the simulator's world to the BEV renderer (simulator lights, route
//!   lanes, reused buffers).
//! - [`script`]: scripted actors (static box, slow vehicle, crossing pedestrian) for the scenarios.
//! - [`picture`]: the Fig. 5.7 timelapse (BEV with predicted positions over heatmaps) and drive-GIF
//!   frames.
//!
//! The registry ([`agent_names`], [`make_agent`]) is what `tarmac drive` and `tarmac eval` offer.

pub mod agent;
pub mod error;
pub mod picture;
pub mod script;
pub mod view;
pub mod weights;

pub use agent::{
    ActionPrior, AgentConfig, AgentStats, PLAN_HORIZON, PlannerAgent, PlannerKind, Recorder,
    Snapshot, TargetMode, WorldPredictor, governed_control, route_target, steer_limit,
    target_in_ego_frame,
};
pub use error::AgentError;
pub use script::ScriptedActors;
pub use weights::RouteSituationalWeights;

use std::path::Path;

use tarmac_cost::KinematicBicycle;
use tarmac_sim::agent::Agent;

/// The shipped ego model (`assets/models/ego/ego.json`, written by `tarmac train ego`), compiled
/// in so that a fresh clone drives with it from any working directory.
const SHIPPED_EGO_MODEL: &str = include_str!("../../../assets/models/ego/ego.json");

/// The names [`make_agent`] knows.
const NAMES: [&str; 3] = ["mpc", "gradcem", "mppi"];

/// The agents of this crate, by name: `mpc` (gradient MPC), `gradcem`, `mppi`.
pub fn agent_names() -> &'static [&'static str] {
    &NAMES
}

/// What [`make_agent`] needs to know about the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AgentContext {
    /// The episode's seed (the sampling planners' RNG).
    pub seed: u64,
}

/// A fresh agent `name` with the default settings ([`AgentConfig::new`]) for one episode; `None`
/// for a name not in [`agent_names`]. The agent builds its BEV layers from the world it first sees
/// (cached per town), so it needs no map here.
pub fn make_agent(name: &str, ctx: &AgentContext) -> Option<Result<Box<dyn Agent>, AgentError>> {
    make_planner_agent(name, ctx).map(|r| r.map(|a| Box::new(a) as Box<dyn Agent>))
}

/// As [`make_agent`], as the concrete [`PlannerAgent`] (for recorders: GIFs and timelapses, see
/// [`picture::DriveRecording::attach`]).
pub fn make_planner_agent(
    name: &str,
    ctx: &AgentContext,
) -> Option<Result<PlannerAgent, AgentError>> {
    let kind = match name {
        "mpc" => PlannerKind::Mpc,
        "gradcem" => PlannerKind::GradCem,
        "mppi" => PlannerKind::Mppi,
        _ => return None,
    };
    Some(AgentConfig::new(kind).and_then(|mut cfg| {
        cfg.seed = ctx.seed;
        PlannerAgent::new(cfg)
    }))
}

fn parse_ego_model(text: &str, path: &Path) -> Result<KinematicBicycle, AgentError> {
    let model: KinematicBicycle = serde_json::from_str(text).map_err(|e| AgentError::EgoModel {
        path: path.to_path_buf(),
        reason: format!("line {} column {}: {e}", e.line(), e.column()),
    })?;
    model.validate().map_err(|e| AgentError::EgoModel {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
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
    fn registry_knows_its_names_only() {
        for name in agent_names() {
            let agent = make_agent(name, &AgentContext::default())
                .expect("known")
                .expect("builds");
            assert_eq!(agent.name(), *name);
        }
        assert!(make_agent("expert", &AgentContext::default()).is_none());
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
