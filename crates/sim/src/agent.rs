//! The agent interface: an observation goes in, a control comes out.
//!
//! Every driver of the ego — the privileged [`crate::expert::Expert`], the MPC planners, the
//! policy network — implements [`Agent`]. The [`Observation`] carries what the thesis's agents
//! get (ego state, sparse route target, radar occupancy, §3.1 and §5.2.3) plus read access to the
//! whole world, which only privileged agents (the expert) may use; learned agents build their BEV
//! from it through the renderer, as the thesis's code did from CARLA's HD map.

use tarmac_route::{Command, Target};

use crate::control::Control;
use crate::world::{EgoState, World};

/// Radar readings of the default eight-radar ring.
pub type RadarReadings = [f64; 8];

/// The sparse route target `(x, y, yaw, command)` of thesis §3.1.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RouteTarget {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// High-level command from this target on.
    pub command: Command,
}

impl From<&Target> for RouteTarget {
    fn from(t: &Target) -> RouteTarget {
        RouteTarget {
            x: t.x,
            y: t.y,
            yaw: t.yaw,
            command: t.command,
        }
    }
}

/// What an agent sees at one step.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Simulation time (s).
    pub t: f64,
    /// The ego's state.
    pub ego: EgoState,
    /// The next sparse target on the route (`None` without a route).
    pub target: Option<RouteTarget>,
    /// Radar readings (m, 0 = nothing), see [`crate::radar`].
    pub radar: RadarReadings,
    /// The whole world, for privileged agents and for rendering.
    pub world: &'a World,
}

impl<'a> Observation<'a> {
    /// The observation of `world`'s ego now; `None` in a world without ego.
    pub fn of(world: &'a World) -> Option<Observation<'a>> {
        let ego = world.ego_state()?;
        let mut radar = [0.0; 8];
        world.radar(&world.scenario().radar, &mut radar);
        let target = world.route().and_then(|r| {
            let dist = world.monitor().map_or(0.0, |m| m.progress().1);
            r.next_target(dist).map(RouteTarget::from)
        });
        Some(Observation {
            t: world.time(),
            ego,
            target,
            radar,
            world,
        })
    }
}

/// A driver of the ego.
pub trait Agent {
    /// A short name (`expert`, `mpc`, ...), used in results.
    fn name(&self) -> &str;

    /// The control for this step.
    fn act(&mut self, obs: &Observation<'_>) -> Control;
}
