//! The traffic lights: one phase controller per junction controller of the roads, and the state
//! of every light at the current step.

use rand_chacha::ChaCha8Rng;

use crate::lights::{LightController, LightState, LightTimings};
use crate::roads::Roads;

/// The light controllers and the light states they give at the current step.
#[derive(Debug, Clone)]
pub(crate) struct Signals {
    controllers: Vec<LightController>,
    states: Vec<LightState>,
}

impl Signals {
    /// One controller per controller of `roads`, each at a random point of its cycle drawn from
    /// `rng`; every light red until the first [`Signals::update`].
    pub(crate) fn new(roads: &Roads, timings: LightTimings, rng: &mut ChaCha8Rng) -> Signals {
        let controllers = roads
            .controllers
            .iter()
            .map(|c| LightController::with_random_offset(c.lights.len(), timings, rng))
            .collect();
        Signals {
            controllers,
            states: vec![LightState::Red; roads.lights.len()],
        }
    }

    /// Sets every light's state for time `t`.
    pub(crate) fn update(&mut self, roads: &Roads, t: f64) {
        for (ci, c) in roads.controllers.iter().enumerate() {
            for (g, &light) in c.lights.iter().enumerate() {
                self.states[light as usize] = self.controllers[ci].state(g, t);
            }
        }
    }

    /// When light `light` (index into `Roads::lights`) next changes after time `t` and to what,
    /// searched over one cycle of its controller at the simulator's step; `None` if it never
    /// changes (a controller of one group, or a light no controller drives).
    pub(crate) fn next_change(
        &self,
        roads: &Roads,
        light: usize,
        t: f64,
    ) -> Option<(f64, LightState)> {
        let (ci, g) = roads.controllers.iter().enumerate().find_map(|(ci, c)| {
            c.lights
                .iter()
                .position(|&l| l as usize == light)
                .map(|g| (ci, g))
        })?;
        let controller = &self.controllers[ci];
        let now = controller.state(g, t);
        let steps = (controller.cycle() / crate::DT).ceil() as usize + 1;
        (1..=steps).find_map(|k| {
            let dt = k as f64 * crate::DT;
            let next = controller.state(g, t + dt);
            (next != now).then_some((dt, next))
        })
    }

    /// The state of every light (index into `Roads::lights`).
    pub(crate) fn states(&self) -> &[LightState] {
        &self.states
    }
}
