//! The registry's drivers from Python: `tarmac.Agent(name, seed)` built from the one driver
//! registry (`tarmac_learn::agents::registry`), acting on an environment's current step.

use pyo3::prelude::*;

use crate::env::Env;
use crate::tarmac_err;

/// A driver of the registry, built for one episode.
#[pyclass(unsendable, module = "tarmac._native")]
pub struct Agent {
    inner: Box<dyn tarmac_sim::agent::Agent>,
    /// The registry name.
    #[pyo3(get)]
    name: String,
    /// Whether it reads the simulator's world (then only a privileged environment may host it).
    #[pyo3(get)]
    privileged: bool,
}

#[pymethods]
impl Agent {
    /// The registry's driver `name`, built with `seed` (as `tarmac eval` builds it for an episode
    /// from the episode seed, `info["episode_seed"]` after a reset).
    #[new]
    #[pyo3(signature = (name, seed = 0))]
    fn new(name: &str, seed: u64) -> PyResult<Agent> {
        crate::guard(|| {
            let registry = tarmac_learn::agents::registry();
            let entry = registry.get(name).map_err(tarmac_err)?;
            let privileged = entry.privileged();
            let inner = entry.build(seed).map_err(tarmac_err)?;
            Ok(Agent {
                inner,
                name: name.to_string(),
                privileged,
            })
        })
    }

    /// The action `(acc, steer)` the driver takes at `env`'s current step (acc = throttle −
    /// brake). A privileged driver needs an environment made with `privileged=True`.
    fn act(&mut self, env: &Env) -> PyResult<(f64, f64)> {
        crate::guard(|| {
            if self.privileged && !env.privileged() {
                return Err(tarmac_err(format!(
                    "agent '{}' reads the simulator's world: make the environment with privileged=True",
                    self.name
                )));
            }
            let episode = env.slot.running().map_err(tarmac_err)?;
            let obs = tarmac_sim::agent::Observation::of(&episode.world)
                .ok_or_else(|| tarmac_err("the world has no ego"))?;
            let c = self.inner.act(&obs);
            Ok((c.throttle - c.brake, c.steer))
        })
    }
}
