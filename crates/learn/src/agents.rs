//! The agents built on the learned models, for `tarmac drive` and `tarmac eval` beside the
//! planner agents of `tarmac_agents`:
//! - `mpc-world`: the `mpc` agent planning against the predictions of the shipped world model
//!   [`crate::world::PREDICTOR_MODEL`] (or the model directory in `$TARMAC_WORLD_MODEL`);
//! - `policy`: the shipped policy trained on cost + BC (or the policy directory in
//!   `$TARMAC_POLICY_MODEL`); `policy-cost` and `policy-bc`: the shipped policies trained on the
//!   cost alone and on BC alone (thesis §5.3.2's comparison);
//! - `policy-5hz`: `policy` with its world features recomputed every fourth control step (the
//!   past encoder is most of the policy's compute);
//! - `policy+mpc`: the `mpc` agent starting from the `policy`'s unrolled action sequence when it
//!   costs less than its warm start (the policy prior, [`crate::policy::agent`]).

use std::path::PathBuf;

use tarmac_drive::{Driver, Registry};

use crate::error::{LearnError, Result};
use crate::policy::agent::{PolicyAgent, PolicyPrior};
use crate::world::predict::WorldModelPredictor;

/// The learned agents' names.
pub const LEARNED_AGENTS: &[&str] = &[
    "mpc-world",
    "policy",
    "policy-5hz",
    "policy-cost",
    "policy-bc",
    "policy+mpc",
];

/// Control steps between world-feature refreshes of `policy-5hz` (20 Hz / 4).
pub const POLICY_5HZ_REFRESH: usize = 4;

/// The shipped policy of each training loss: `assets/models/policy/<dir>`.
pub const SHIPPED_POLICIES: [(&str, &str); 3] = [
    ("policy", "cost-bc"),
    ("policy-cost", "cost"),
    ("policy-bc", "bc"),
];

/// The directory of a shipped policy.
pub fn shipped_policy_dir(dir: &str) -> PathBuf {
    crate::world::assets_dir()
        .join("models")
        .join("policy")
        .join(dir)
}

/// The policy directory of agent `name` (`policy`, `policy-cost`, `policy-bc`, `policy+mpc`).
fn policy_dir(name: &str) -> PathBuf {
    let base = if matches!(name, "policy+mpc" | "policy-5hz") {
        "policy"
    } else {
        name
    };
    if base == "policy"
        && let Some(dir) = std::env::var_os("TARMAC_POLICY_MODEL")
    {
        return PathBuf::from(dir);
    }
    let dir = SHIPPED_POLICIES
        .iter()
        .find(|(agent, _)| *agent == base)
        .map_or("cost-bc", |(_, d)| d);
    shipped_policy_dir(dir)
}

fn mpc_agent(seed: u64, path: &std::path::Path) -> Result<tarmac_agents::PlannerAgent> {
    tarmac_agents::planner_agent(tarmac_agents::MPC, seed).map_err(|e| LearnError::Model {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// One line per learned agent, for `tarmac agents`.
const DESCRIPTIONS: [(&str, &str); 6] = [
    (
        "mpc-world",
        "gradient MPC planning against the shipped world model's predicted vehicles",
    ),
    (
        "policy",
        "the shipped policy network trained through the cost and on the expert (cost + BC)",
    ),
    (
        "policy-5hz",
        "`policy` with its world features recomputed every fourth control step",
    ),
    (
        "policy-cost",
        "the shipped policy trained through the cost alone",
    ),
    (
        "policy-bc",
        "the shipped policy trained on the expert alone (BC)",
    ),
    (
        "policy+mpc",
        "gradient MPC starting from the policy's unrolled sequence where it costs less",
    ),
];

/// The whole driver registry: the simulator's expert, the planner agents of `tarmac_agents` and
/// the learned agents, each crate filling it through its `register` function. The CLI and the
/// Python package read this one.
pub fn registry() -> Registry {
    let mut registry = Registry::with_expert();
    tarmac_agents::register(&mut registry);
    register(&mut registry);
    registry
}

/// Adds every learned agent of [`LEARNED_AGENTS`] to `registry` (non-privileged drivers).
pub fn register(registry: &mut Registry) {
    for (name, description) in DESCRIPTIONS {
        registry.register(name, description, move |ctx| {
            match make_learned_driver(name, ctx.seed) {
                Some(built) => built.map_err(|e| e.to_string()),
                None => Err(format!("'{name}' is not a learned agent")),
            }
        });
    }
}

/// A fresh learned driver `name` for one episode seeded with `seed`; `None` for a name not in
/// [`LEARNED_AGENTS`].
pub fn make_learned_driver(name: &str, seed: u64) -> Option<Result<Box<dyn Driver>>> {
    let name: &'static str = LEARNED_AGENTS.iter().find(|&&n| n == name)?;
    let build = || -> Result<Box<dyn Driver>> {
        match name {
            "mpc-world" => {
                let dir = std::env::var_os("TARMAC_WORLD_MODEL").map_or_else(
                    || crate::world::shipped_model_dir(crate::world::PREDICTOR_MODEL),
                    PathBuf::from,
                );
                let predictor = WorldModelPredictor::load(&dir, seed)?;
                Ok(Box::new(
                    mpc_agent(seed, &dir)?.with_predictor(name, Box::new(predictor)),
                ))
            }
            "policy+mpc" => {
                let dir = policy_dir(name);
                let prior = PolicyPrior::load(&dir)?;
                Ok(Box::new(
                    mpc_agent(seed, &dir)?.with_prior(name, Box::new(prior)),
                ))
            }
            "policy-5hz" => Ok(Box::new(PolicyAgent::load(
                name,
                &policy_dir(name),
                POLICY_5HZ_REFRESH,
            )?)),
            _ => Ok(Box::new(PolicyAgent::load(name, &policy_dir(name), 1)?)),
        }
    };
    Some(build())
}

#[cfg(test)]
mod tests {
    use tarmac_drive::Registry;

    /// Every learned agent builds from the shipped models under its own name, is registered with
    /// a description and is not privileged; an unknown name is not a learned agent.
    #[test]
    fn shipped_learned_agents_build() {
        let mut registry = Registry::new();
        super::register(&mut registry);
        assert_eq!(registry.names().len(), super::LEARNED_AGENTS.len());
        for &name in super::LEARNED_AGENTS {
            let entry = registry.get(name).expect("registered");
            assert!(!entry.privileged() && !entry.description().is_empty());
            let agent = entry.build(0).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(agent.name(), name);
        }
        assert!(super::make_learned_driver("mpc", 0).is_none());
    }
}
