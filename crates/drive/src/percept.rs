//! What a non-privileged driver gets at one step, and the perceiver that produces it.
//!
//! A [`Percept`] is everything a driver without access to the simulator's world may use: the BEV
//! frames it asked for (each at its own size, resolution and channel subset, all rendered from the
//! same world state), the ego's state, the route target in the ego frame with the desired speed
//! and the situation the weight rule reads from the frame (and, under the stop-sign rule, the
//! distance to a stop sign's stopping point), the radar and the parking sensors, the state of the
//! next light on the route, and the time. The [`Perceiver`] renders it once per step from the
//! world through [`SimView`]s (one per requested frame configuration, built once per town), so
//! that a planner, its world predictor and its action prior all read the same frames.

use std::sync::Arc;

use tarmac_bev::{BevConfig, BevFrame, Channel};
use tarmac_cost::{BevView, Situation, Target, WeightContext};
use tarmac_sim::agent::{Observation, RadarReadings, RouteTarget};
use tarmac_sim::lights::LightState;
use tarmac_sim::radar::RadarConfig;
use tarmac_sim::roads::Roads;
use tarmac_sim::world::{EgoState, World};

use crate::error::DriveError;
use crate::rules::{DriveRules, STOP_SIGN_DECEL, target_in_ego_frame};
use crate::script::ScriptedActors;
use crate::situation::{bearing_situation, route_situation};
use crate::view::SimView;

/// How far ahead along the route the next light is looked for, m.
pub const LIGHT_RANGE: f64 = 50.0;

/// What a driver asks its perceiver for.
#[derive(Debug, Clone, PartialEq)]
pub struct PerceptConfig {
    /// The BEV frames to render each step, the main frame first (the one the route situation is
    /// read from). Equal configurations are rendered once.
    pub frames: Vec<BevConfig>,
    /// The target, speed and situation rules.
    pub rules: DriveRules,
    /// Scripted actors drawn into every frame (the scenario tests' actors, see
    /// [`crate::script`]; empty: none).
    pub script: ScriptedActors,
}

impl Default for PerceptConfig {
    /// SPEC §1's 12 × 192 × 192 frame at 0.2 m/px and the default rules.
    fn default() -> Self {
        PerceptConfig {
            frames: vec![BevConfig::default()],
            rules: DriveRules::default(),
            script: ScriptedActors::default(),
        }
    }
}

impl PerceptConfig {
    /// Adds `frame` to the frames rendered each step unless an equal one is there already.
    pub fn request(&mut self, frame: BevConfig) {
        if !self.frames.contains(&frame) {
            self.frames.push(frame);
        }
    }
}

/// The route part of a percept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoutePercept {
    /// The target in the world frame, `(x, y, yaw)`.
    pub target_world: [f64; 3],
    /// The target in the ego frame.
    pub target: Target,
    /// The desired speed of this step, m/s ([`DriveRules::desired_speed`]).
    pub desired_speed: f64,
    /// The situation the route's weight rule reads from the main frame
    /// ([`crate::situation::route_situation`]).
    pub situation: Situation,
    /// The route's next sparse target (thesis §3.1), `None` past the last one.
    pub sparse: Option<RouteTarget>,
    /// Distance driven along the route, m.
    pub progress_m: f64,
    /// Metres left to the stopping point before the line of a stop sign ahead that the ego has
    /// not stood at yet ([`crate::HandRules::stop_signs`]; `None` without one, or with the rule
    /// off): the safety layers brake to stop there.
    pub stop_in_m: Option<f64>,
}

/// The next traffic light on the route ahead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LightAhead {
    /// Its state now.
    pub state: LightState,
    /// Distance along the route to the junction it governs, whole metres below.
    pub distance_m: u32,
}

/// One rendered frame of a percept.
#[derive(Debug, Clone, Copy)]
pub struct PerceivedFrame<'a> {
    view: &'a SimView,
}

impl<'a> PerceivedFrame<'a> {
    /// The frame's configuration.
    pub fn config(&self) -> &'a BevConfig {
        self.view.config()
    }

    /// The frame as the cost reads it: dense 0/1 bytes, `C × H × W`, with other lanes cleared
    /// under route lanes ([`SimView::render`]).
    pub fn dense(&self) -> Result<BevView<'a>, DriveError> {
        self.view.dense()
    }

    /// The frame as rendered, bit-packed (for pictures).
    pub fn packed(&self) -> &'a BevFrame {
        self.view.frame()
    }
}

/// Everything a non-privileged driver gets at one step (module docs).
#[derive(Debug, Clone, Copy)]
pub struct Percept<'a> {
    /// Simulation time, s.
    pub t: f64,
    /// The ego's pose and speed in the world frame.
    pub ego: EgoState,
    /// Radar readings (m, 0 = nothing), see [`tarmac_sim::radar`].
    pub radar: RadarReadings,
    /// Parking sensors ([`PARKING_SENSORS`]): the nearest obstacle in a wide sector ahead of the
    /// front bumper and behind the rear bumper (m, 0 = nothing). The radar's narrow beams miss a
    /// car a little off the ego's axis; a manoeuvre needs to know the space around the bumpers.
    pub parking: [f64; 2],
    /// The route target, desired speed and situation; `None` without a route (or without a
    /// target under [`crate::TargetMode::Sparse`]).
    pub route: Option<RoutePercept>,
    /// The next light on the route within [`LIGHT_RANGE`], if any.
    pub light: Option<LightAhead>,
    /// Whether the frames are the first of a new town (drivers that keep state across steps,
    /// such as frame histories and warm starts, start afresh).
    pub new_map: bool,
    views: &'a [SimView],
}

impl<'a> Percept<'a> {
    /// The main frame (the first of [`PerceptConfig::frames`]).
    pub fn main(&self) -> PerceivedFrame<'a> {
        PerceivedFrame {
            view: &self.views[0],
        }
    }

    /// The frame rendered with `config`, if it was requested.
    pub fn frame(&self, config: &BevConfig) -> Option<PerceivedFrame<'a>> {
        self.views
            .iter()
            .find(|v| v.config() == config)
            .map(|view| PerceivedFrame { view })
    }

    /// A percept without frames, for unit tests of what reads only its other fields.
    #[cfg(test)]
    pub(crate) fn without_frames(
        t: f64,
        ego: EgoState,
        parking: [f64; 2],
        route: Option<RoutePercept>,
        light: Option<LightAhead>,
    ) -> Percept<'static> {
        Percept {
            t,
            ego,
            radar: [0.0; 8],
            parking,
            route,
            light,
            new_map: false,
            views: &[],
        }
    }

    /// The planners' start state in the ego frame, `(0, 0, 0, v)` (speed clamped at 0).
    pub fn ego_frame_state(&self) -> [f64; 4] {
        [0.0, 0.0, 0.0, self.ego.v.max(0.0)]
    }
}

/// The parking sensors of [`Percept::parking`]: one at the middle of each bumper, each seeing a
/// 150° sector out to 6 m (the radar model of [`tarmac_sim::radar`] with two wide beams).
pub const PARKING_SENSORS: RadarConfig = RadarConfig {
    count: 2,
    fov: 150.0 * std::f64::consts::PI / 180.0,
    range: 6.0,
};

/// How far ahead along the route the stop-sign rule ([`crate::HandRules::stop_signs`]) looks for
/// a stop sign's line, m.
pub const STOP_SIGN_RANGE: f64 = 30.0;

/// Where the stop-sign rule stops the ego's front before the line, m (the Leaderboard counts a
/// stop within 4 m of it).
const STOP_SIGN_MARGIN: f64 = 1.5;

/// Produces a [`Percept`] from the world each step (module docs).
#[derive(Debug)]
pub struct Perceiver {
    config: PerceptConfig,
    views: Vec<SimView>,
    /// The stop sign (index into `Roads::stop_signs`) the ego has stood at, which the stop-sign
    /// rule lets it pass.
    stood_at_sign: Option<u32>,
    /// The time of the last percept: an earlier one starts a new episode.
    last_t: f64,
}

impl Perceiver {
    /// A perceiver rendering `config`'s frames (which must be valid BEV configurations) with its
    /// rules.
    pub fn new(mut config: PerceptConfig) -> Result<Perceiver, DriveError> {
        if config.frames.is_empty() {
            config.frames.push(BevConfig::default());
        }
        for f in &config.frames {
            f.validate()?;
        }
        config.rules.validate()?;
        Ok(Perceiver {
            config,
            views: Vec::new(),
            stood_at_sign: None,
            last_t: f64::NEG_INFINITY,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PerceptConfig {
        &self.config
    }

    /// The main frame of the last [`Perceiver::perceive`] (`None` before the first), for showing
    /// what was perceived without rendering it again.
    pub fn last_main(&self) -> Option<PerceivedFrame<'_>> {
        self.views.first().map(|view| PerceivedFrame { view })
    }

    fn views_for(&mut self, roads: &Arc<Roads>) -> Result<bool, DriveError> {
        if self.views.first().is_some_and(|v| v.is_for(roads)) {
            return Ok(false);
        }
        self.views = self
            .config
            .frames
            .iter()
            .map(|c| SimView::new(roads, c.clone()))
            .collect::<Result<_, _>>()?;
        Ok(true)
    }

    /// The percept of `obs`'s world now; `None` in a world without ego.
    pub fn perceive<'s>(
        &'s mut self,
        obs: &Observation<'_>,
    ) -> Result<Option<Percept<'s>>, DriveError> {
        let world = obs.world;
        let new_map = self.views_for(world.roads())?;
        let script = Some(&self.config.script).filter(|s| !s.is_empty());
        for view in &mut self.views {
            if !view.render(world, script)? {
                return Ok(None);
            }
        }
        if new_map || obs.t < self.last_t {
            self.stood_at_sign = None;
        }
        self.last_t = obs.t;
        let mut route = self.route_percept(obs)?;
        if self.config.rules.hand.stop_signs
            && let Some(r) = route.as_mut()
        {
            self.hold_for_stop_sign(obs, r);
        }
        let mut parking = [0.0; 2];
        world.radar(&PARKING_SENSORS, &mut parking);
        Ok(Some(Percept {
            t: obs.t,
            ego: obs.ego,
            radar: obs.radar,
            parking,
            route,
            light: light_ahead(world),
            new_map,
            views: &self.views,
        }))
    }

    fn route_percept(&self, obs: &Observation<'_>) -> Result<Option<RoutePercept>, DriveError> {
        let world = obs.world;
        let Some(route) = world.route() else {
            return Ok(None);
        };
        let progress_m = world.monitor().map_or(0.0, |m| m.progress().1);
        let rules = &self.config.rules;
        let Some((target_world, desired_speed)) =
            rules.route_target(route, progress_m, obs.ego.v, obs.target)
        else {
            return Ok(None);
        };
        let target = target_in_ego_frame(&obs.ego, target_world);
        let main = &self.views[0];
        let frame = main.dense()?;
        let state = [0.0, 0.0, 0.0, obs.ego.v.max(0.0)];
        // The stop-line rule reads channels by the cost's layout; without it only the bearing
        // counts.
        let situation = if main.config().channels == Channel::ALL {
            route_situation(
                &rules.situation,
                &WeightContext {
                    state: &state,
                    frame: &frame,
                    target: &target,
                },
            )
        } else {
            bearing_situation(&rules.situation, &state, &target)
        };
        Ok(Some(RoutePercept {
            target_world,
            target,
            desired_speed,
            situation,
            sparse: obs.target,
            progress_m,
            stop_in_m: None,
        }))
    }
}

impl Perceiver {
    /// The stop-sign rule ([`crate::HandRules::stop_signs`]): before the line of a stop sign on
    /// the route that the ego has not stood at yet, the percept gets the distance to the route
    /// point where its front stands [`STOP_SIGN_MARGIN`] before the line (the safety layers brake
    /// to stop there), the target moves to that point (when it is nearer than the target) and
    /// the desired speed is capped to stop there at [`STOP_SIGN_DECEL`]. Standing still (below
    /// 0.1 m/s) with its front within 4 m of the line passes the sign.
    fn hold_for_stop_sign(&mut self, obs: &Observation<'_>, r: &mut RoutePercept) {
        let world = obs.world;
        let Some((sign, front_to_line)) = stop_sign_ahead(world, &obs.ego) else {
            return;
        };
        if self.stood_at_sign == Some(sign) {
            return;
        }
        if obs.ego.v.abs() < 0.1 && front_to_line < 4.0 {
            self.stood_at_sign = Some(sign);
            return;
        }
        let stop_at = (front_to_line - STOP_SIGN_MARGIN).max(0.0);
        r.stop_in_m = Some(stop_at);
        r.desired_speed = r
            .desired_speed
            .min((2.0 * STOP_SIGN_DECEL * stop_at).sqrt());
        let Some(route) = world.route() else {
            return;
        };
        let s = r.progress_m + stop_at;
        let k = route.points.partition_point(|p| p.dist < s);
        let Some(p) = route.points.get(k) else {
            return;
        };
        let target = target_in_ego_frame(&obs.ego, [p.x, p.y, p.yaw]);
        if target.x < r.target.x {
            r.target_world = [p.x, p.y, p.yaw];
            r.target = target;
        }
    }
}

/// The nearest stop sign whose line the ego's front crosses, in its direction of travel, when it
/// follows the route ahead within [`STOP_SIGN_RANGE`] (the expert's test: a line of any lane
/// the path crosses, as the infraction check counts them): its index and the front's distance
/// to the line along the route.
fn stop_sign_ahead(world: &World, ego: &EgoState) -> Option<(u32, f64)> {
    let route = world.route()?;
    let progress = world.monitor().map_or(0, |m| m.progress().0);
    let here = route.points.get(progress)?.dist;
    let half_length = world.ego_vehicle().map_or(2.45, |v| v.params.length / 2.0);
    let pts = &route.points[progress..];
    (0u32..)
        .zip(&world.roads().stop_signs)
        .flat_map(|(sign, stop)| stop.stop_lines.iter().map(move |line| (sign, line)))
        .filter_map(|(sign, line)| {
            line.crossing_along(
                pts,
                here,
                (ego.x, ego.y, ego.yaw),
                half_length,
                STOP_SIGN_RANGE,
            )
            .map(|c| (sign, c.at_line))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The next light on `world`'s route ahead of the ego's progress, within [`LIGHT_RANGE`].
fn light_ahead(world: &World) -> Option<LightAhead> {
    let route = world.route()?;
    let progress = world.monitor().map_or(0, |m| m.progress().0);
    let start = route.points.get(progress)?.dist;
    let roads = world.roads();
    for p in &route.points[progress..] {
        let d = p.dist - start;
        if d > LIGHT_RANGE {
            return None;
        }
        let Some(lane) = roads.index_of(p.lane) else {
            continue;
        };
        if let Some(state) = world.lane_light(lane) {
            return Some(LightAhead {
                state,
                distance_m: d.max(0.0) as u32,
            });
        }
    }
    None
}
