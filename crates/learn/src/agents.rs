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
//!   costs less than its warm start (the policy prior, [`crate::policy::agent`]);
//! - `mpc-learned`, `gradcem-learned`: the `mpc` and `gradcem` agents planning with the weight
//!   sets learned from the expert by `tarmac train weights` ([`crate::weights`]): the shipped
//!   [`crate::weights::shipped_weights_dir`], or the directory in `$TARMAC_WEIGHTS_MODEL`.
//!
//! Every one takes the hand-rule switches of [`tarmac_drive::HandRules`] (`mpc-learned@no-throttle-cut`).

use std::path::PathBuf;

use tarmac_drive::{Driver, HandRules, Registry};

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
    "mpc-learned",
    "gradcem-learned",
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

fn mpc_agent(
    seed: u64,
    hand: HandRules,
    path: &std::path::Path,
) -> Result<tarmac_agents::PlannerAgent> {
    tarmac_agents::planner_agent_with(tarmac_agents::MPC, seed, hand).map_err(|e| {
        LearnError::Model {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    })
}

/// The directory of the learned weights: `$TARMAC_WEIGHTS_MODEL`, else the shipped one.
fn weights_dir() -> PathBuf {
    std::env::var_os("TARMAC_WEIGHTS_MODEL")
        .map_or_else(crate::weights::shipped_weights_dir, PathBuf::from)
}

/// The planner agent `spec` with the learned weight sets of `dir`, reported as `name`.
fn learned_weights_agent(
    name: &'static str,
    spec: tarmac_agents::PlannerSpec,
    seed: u64,
    hand: HandRules,
    dir: &std::path::Path,
) -> Result<tarmac_agents::PlannerAgent> {
    let file = crate::weights::WeightsFile::load(dir)?;
    let fail = |e: tarmac_agents::AgentError| LearnError::Model {
        path: dir.join(crate::weights::WEIGHTS_FILE),
        message: e.to_string(),
    };
    let mut cfg = tarmac_agents::episode_config(spec, seed, hand).map_err(fail)?;
    cfg.weights = file.situational();
    Ok(tarmac_agents::PlannerAgent::new(cfg)
        .map_err(fail)?
        .named(name))
}

/// One line per learned agent, for `tarmac agents`.
const DESCRIPTIONS: [(&str, &str); 8] = [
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
    (
        "mpc-learned",
        "gradient MPC with the situational weights learned from the expert (tarmac train weights)",
    ),
    (
        "gradcem-learned",
        "GradCEM with the situational weights learned from the expert (tarmac train weights)",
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
            match make_learned_driver(name, ctx.seed, ctx.hand_rules) {
                Some(built) => built.map_err(|e| e.to_string()),
                None => Err(format!("'{name}' is not a learned agent")),
            }
        });
    }
}

/// A fresh learned driver `name` for one episode seeded with `seed`, with the hand rules
/// `hand`; `None` for a name not in [`LEARNED_AGENTS`].
pub fn make_learned_driver(
    name: &str,
    seed: u64,
    hand: HandRules,
) -> Option<Result<Box<dyn Driver>>> {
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
                    mpc_agent(seed, hand, &dir)?.with_predictor(name, Box::new(predictor)),
                ))
            }
            "policy+mpc" => {
                let dir = policy_dir(name);
                let prior = PolicyPrior::load(&dir)?;
                Ok(Box::new(
                    mpc_agent(seed, hand, &dir)?.with_prior(name, Box::new(prior)),
                ))
            }
            "mpc-learned" | "gradcem-learned" => {
                let spec = if name == "mpc-learned" {
                    tarmac_agents::MPC
                } else {
                    tarmac_agents::GRADCEM
                };
                Ok(Box::new(learned_weights_agent(
                    name,
                    spec,
                    seed,
                    hand,
                    &weights_dir(),
                )?))
            }
            "policy-5hz" => Ok(Box::new(
                PolicyAgent::load(name, &policy_dir(name), POLICY_5HZ_REFRESH)?
                    .with_hand_rules(hand),
            )),
            _ => Ok(Box::new(
                PolicyAgent::load(name, &policy_dir(name), 1)?.with_hand_rules(hand),
            )),
        }
    };
    Some(build())
}

#[cfg(test)]
mod tests {
    use tarmac_drive::{HandRules, Registry};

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
        assert!(super::make_learned_driver("mpc", 0, HandRules::default()).is_none());
    }
}
