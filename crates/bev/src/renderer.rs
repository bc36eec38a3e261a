//! The per-frame BEV renderer.
//!
//! ```text
//! let layers = Arc::new(MapLayers::build(&net, 0.2)?);      // once per map (shareable)
//! let mut r = BevRenderer::new(layers, BevConfig::default())?; // once per environment
//! r.set_route_polyline(&net, &route_xy);                     // once per route
//! let mut frame = BevFrame::for_config(r.config());
//! r.render(&FrameInput { ego, vehicles, pedestrians, lights }, &mut frame)?; // every step
//! ```
//!
//! A frame is: the static channels sampled from the map's world raster through the ego pose
//! (nearest sampling, see [`crate::static_layer`]), offroad written as the exact complement of
//! road, then the vehicles (oriented boxes), the agent (the ego's box, centred on the ego
//! reference point — the box centre — which is the middle of the bottom edge) and the pedestrians
//! (discs) rasterised exactly in the ego frame. After the first frames, rendering allocates
//! nothing: the light-state table and the rasteriser's scratch keep their buffers.

use std::path::Path;
use std::sync::Arc;

use tarmac_geom::wrap_angle;
use tarmac_map::{LaneId, LaneType, RoadNetwork, Side};

use crate::config::{BevConfig, Channel};
use crate::error::{BevError, Result};
use crate::frame::BevFrame;
use crate::map_layers::{Item, MapLayers};
use crate::raster::{Affine, BitPlane, Pt, Rasterizer};
use crate::scene::{FrameInput, LightState, Scene};
use crate::static_layer::Lut;

/// The static classes, by their bit in the world raster's lookup table.
const STATIC_BITS: [Channel; 8] = [
    Channel::Road,
    Channel::RouteLanes,
    Channel::OtherLanes,
    Channel::RedYellowLanes,
    Channel::GreenLanes,
    Channel::LaneMarkings,
    Channel::GreenLights,
    Channel::RedYellowLights,
];

fn bit(channel: Channel) -> u8 {
    let k = STATIC_BITS
        .iter()
        .position(|&c| c == channel)
        .expect("a static channel");
    1 << k
}

/// Spacing (m) at which a route polyline is probed for its lanes.
pub const ROUTE_PROBE_STEP: f64 = 1.0;
/// Largest heading difference (rad) between a route segment and a lane for the lane to count as
/// the route's lane there (rejects crossing and oncoming lanes).
pub const ROUTE_MAX_HEADING_ERROR: f64 = std::f64::consts::FRAC_PI_3;

/// Renders BEV frames of one map for one configuration (see the module docs).
#[derive(Debug)]
pub struct BevRenderer {
    layers: Arc<MapLayers>,
    config: BevConfig,
    static_slots: [Option<usize>; 8],
    offroad: Option<(usize, usize)>,
    vehicles: Option<usize>,
    agent: Option<usize>,
    pedestrians: Option<usize>,
    in_route: Vec<bool>,
    route_lanes: Vec<LaneId>,
    light_states: Vec<LightState>,
    lut: Lut,
    lut_valid: bool,
    rasterizer: Rasterizer,
}

impl BevRenderer {
    /// A renderer of `config` frames over `layers`, with no route (every lane is an "other lane")
    /// and every light off until the first frame says otherwise. Build `layers` at the frame's
    /// resolution (`config.meters_per_pixel`): the static channels are then within one pixel of
    /// exact filling; a coarser world raster makes them proportionally blockier.
    pub fn new(layers: Arc<MapLayers>, config: BevConfig) -> Result<BevRenderer> {
        config.validate()?;
        let mut static_slots = [None; 8];
        for (k, &c) in STATIC_BITS.iter().enumerate() {
            static_slots[k] = config.slot(c);
        }
        let offroad = config.slot(Channel::Offroad).map(|s| (0, s));
        let n_lights = layers.lights().len();
        Ok(BevRenderer {
            in_route: vec![false; layers.num_lanes()],
            vehicles: config.slot(Channel::Vehicles),
            agent: config.slot(Channel::Agent),
            pedestrians: config.slot(Channel::Pedestrians),
            static_slots,
            offroad,
            route_lanes: Vec::new(),
            light_states: vec![LightState::Off; n_lights],
            lut: Lut::default(),
            lut_valid: false,
            rasterizer: Rasterizer::new(),
            layers,
            config,
        })
    }

    /// The frame configuration.
    pub fn config(&self) -> &BevConfig {
        &self.config
    }

    /// The static layers.
    pub fn layers(&self) -> &Arc<MapLayers> {
        &self.layers
    }

    /// The current route lanes (the route's lanes plus their same-direction neighbours).
    pub fn route_lanes(&self) -> &[LaneId] {
        &self.route_lanes
    }

    /// Sets the route lanes to exactly `lanes` (e.g. `tarmac_route::Route::route_lanes`, which
    /// already holds the lane-change targets), so channel 1 agrees with the simulator's "outside
    /// route lanes" test. Lanes not in the network are ignored.
    pub fn set_route_lane_set(&mut self, lanes: &[LaneId]) {
        self.in_route.fill(false);
        self.route_lanes.clear();
        for &l in lanes {
            if l.index() < self.in_route.len()
                && !std::mem::replace(&mut self.in_route[l.index()], true)
            {
                self.route_lanes.push(l);
            }
        }
        self.route_lanes.sort_unstable();
        self.lut_valid = false;
    }

    /// Sets the route from the lanes it drives on: those lanes plus, transitively from every
    /// non-junction lane, the same-direction driving lanes beside it that a lane change may reach
    /// (the shared border has no mark, or a mark that allows crossing somewhere) — the definition
    /// `tarmac-route` uses. All other driving lanes are other lanes. `net` must be the network the
    /// layers were built from.
    pub fn set_route_lanes(&mut self, net: &RoadNetwork, lanes: &[LaneId]) {
        let n = self.in_route.len();
        let mut set: Vec<LaneId> = Vec::new();
        let mut seen = vec![false; n];
        let mut stack: Vec<LaneId> = lanes.iter().copied().filter(|l| l.index() < n).collect();
        while let Some(l) = stack.pop() {
            if std::mem::replace(&mut seen[l.index()], true) {
                continue;
            }
            set.push(l);
            if net.lane(l).junction.is_some() {
                continue;
            }
            for side in [Side::Left, Side::Right] {
                if let Some(nb) = net.neighbor(l, side)
                    && nb.same_direction
                    && (nb.marks.is_empty() || nb.marks.iter().any(|m| m.crossing_allowed))
                    && nb.lane.index() < n
                    && net.lane(nb.lane).kind == LaneType::Driving
                    && !seen[nb.lane.index()]
                {
                    stack.push(nb.lane);
                }
            }
        }
        self.set_route_lane_set(&set);
    }

    /// Sets the route from a world polyline (e.g. the planner's dense waypoints): the polyline is
    /// probed every [`ROUTE_PROBE_STEP`] metres, and at each probe the driving lane containing it
    /// whose centreline heading is closest to the polyline's (within
    /// [`ROUTE_MAX_HEADING_ERROR`]) is a route lane; then as [`BevRenderer::set_route_lanes`].
    /// Returns the lanes found on the polyline itself, in route order.
    pub fn set_route_polyline(&mut self, net: &RoadNetwork, pts: &[Pt]) -> Vec<LaneId> {
        let found = route_lanes_of_polyline(&self.layers, net, pts);
        self.set_route_lanes(net, &found);
        found
    }

    /// Renders `input` into `frame` (which must be shaped like [`BevRenderer::config`]). A
    /// non-finite ego pose is an error; actors with non-finite coordinates are not drawn.
    pub fn render(&mut self, input: &FrameInput<'_>, frame: &mut BevFrame) -> Result<()> {
        let e = &input.ego;
        if ![e.x, e.y, e.yaw, e.length, e.width]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(BevError::Input(format!(
                "ego pose ({}, {}, {}) size {}×{} is not finite",
                e.x, e.y, e.yaw, e.length, e.width
            )));
        }
        self.update_lights(input.lights);
        if !self.lut_valid {
            self.rebuild_lut();
        }
        let c = &self.config;
        if frame.channels() != c.num_channels()
            || frame.height() != c.height
            || frame.width() != c.width
        {
            return Err(BevError::ImageSize(format!(
                "frame is {}×{}×{}, the renderer draws {}×{}×{}",
                frame.channels(),
                frame.height(),
                frame.width(),
                c.num_channels(),
                c.height,
                c.width
            )));
        }
        let ego = input.ego;
        if self.static_slots.iter().any(Option::is_some) || self.offroad.is_some() {
            self.layers.raster().sample_into(
                &self.lut,
                (ego.x, ego.y, ego.yaw),
                c,
                &self.static_slots,
                self.offroad,
                frame,
            );
        }
        let (h, w, res) = (c.height, c.width, c.meters_per_pixel);
        let map = Affine::ego_bev(ego.x, ego.y, ego.yaw, h, w, res);
        let reach = c.bounding_radius();
        if let Some(slot) = self.vehicles {
            frame.channel_words_mut(slot).fill(0);
            let mut plane = BitPlane::new(frame.channel_words_mut(slot), h, w);
            for v in input.vehicles {
                let r = reach + 0.5 * v.length.hypot(v.width);
                let (dx, dy) = (v.x - ego.x, v.y - ego.y);
                if dx * dx + dy * dy > r * r {
                    continue;
                }
                self.rasterizer
                    .fill_box_mapped(&mut plane, &map, v.x, v.y, v.yaw, v.length, v.width);
            }
        }
        if let Some(slot) = self.agent {
            frame.channel_words_mut(slot).fill(0);
            let mut plane = BitPlane::new(frame.channel_words_mut(slot), h, w);
            self.rasterizer.fill_box_mapped(
                &mut plane, &map, ego.x, ego.y, ego.yaw, ego.length, ego.width,
            );
        }
        if let Some(slot) = self.pedestrians {
            frame.channel_words_mut(slot).fill(0);
            let mut plane = BitPlane::new(frame.channel_words_mut(slot), h, w);
            for p in input.pedestrians {
                let (dx, dy, r) = (p.x - ego.x, p.y - ego.y, reach + p.radius);
                if dx * dx + dy * dy > r * r {
                    continue;
                }
                self.rasterizer
                    .fill_disc_mapped(&mut plane, &map, [p.x, p.y], p.radius);
            }
        }
        Ok(())
    }

    /// Renders a [`Scene`] (SPEC §9 scene JSON read from `path`, which errors name): sets the route
    /// from `scene.route` (no route when empty), maps `scene.lights` from signal ids to light
    /// indices, and renders. `net` must be the network the layers were built from. Allocates; for
    /// per-step rendering use [`BevRenderer::render`].
    pub fn render_scene(
        &mut self,
        net: &RoadNetwork,
        scene: &Scene,
        path: &Path,
        frame: &mut BevFrame,
    ) -> Result<()> {
        let mut lights = vec![LightState::Off; self.layers.lights().len()];
        for (id, &state) in &scene.lights {
            let Some(k) = self.layers.light_index(id) else {
                let known: Vec<&str> = self
                    .layers
                    .lights()
                    .iter()
                    .take(8)
                    .map(|l| l.signal_id.as_str())
                    .collect();
                return Err(BevError::Scene {
                    path: path.to_path_buf(),
                    place: format!("lights.{id}"),
                    reason: format!(
                        "no traffic light with signal id '{id}' in {} ({} lights, e.g. {})",
                        net.file_name(),
                        self.layers.lights().len(),
                        known.join(", ")
                    ),
                });
            };
            lights[k] = state;
        }
        self.set_route_polyline(net, &scene.route);
        let input = FrameInput {
            ego: scene.ego,
            vehicles: &scene.vehicles,
            pedestrians: &scene.pedestrians,
            lights: &lights,
        };
        self.render(&input, frame)
    }

    /// Records the light states; invalidates the table when any changed.
    fn update_lights(&mut self, lights: &[LightState]) {
        for (k, state) in self.light_states.iter_mut().enumerate() {
            let new = lights.get(k).copied().unwrap_or(LightState::Off);
            if *state != new {
                *state = new;
                self.lut_valid = false;
            }
        }
    }

    /// Rebuilds the class table. A light's channels follow its state, except on the ego's own
    /// route: where a route lane governed by a light crosses other lights' lane areas (a junction's
    /// connecting lanes overlap), only the lights that govern that route lane draw there, so a
    /// crossing lane's red is not painted over the ego's green path, nor its green over the ego's
    /// red one.
    fn rebuild_lut(&mut self) {
        let items = self.layers.items();
        let light_lanes = self.layers.lights();
        let in_route = &self.in_route;
        let lights = &self.light_states;
        let red_lane = bit(Channel::RedYellowLanes);
        let green_lane = bit(Channel::GreenLanes);
        let red_light = bit(Channel::RedYellowLights);
        let green_light = bit(Channel::GreenLights);
        let state_bits = |k: usize, red: u8, green: u8| match lights[k] {
            LightState::Red | LightState::Yellow => red,
            LightState::Green => green,
            LightState::Off => 0,
        };
        self.layers.raster().build_lut(&mut self.lut, |members| {
            let rules_route = |k: usize| {
                members.iter().any(|&m| match items[m as usize] {
                    Item::Lane(l) => in_route[l.index()] && light_lanes[k].lanes.contains(&l),
                    _ => false,
                })
            };
            let route_ruled = members
                .iter()
                .any(|&m| matches!(items[m as usize], Item::LightArea(k) if rules_route(k)));
            let shown = |k: usize| !route_ruled || rules_route(k);
            members.iter().fold(0u8, |acc, &m| {
                acc | match items[m as usize] {
                    Item::Lane(l) => {
                        bit(Channel::Road)
                            | if in_route[l.index()] {
                                bit(Channel::RouteLanes)
                            } else {
                                bit(Channel::OtherLanes)
                            }
                    }
                    Item::Marking => bit(Channel::LaneMarkings),
                    Item::LightArea(k) if shown(k) => state_bits(k, red_lane, green_lane),
                    Item::LightStop(k) if shown(k) => state_bits(k, red_light, green_light),
                    Item::LightArea(_) | Item::LightStop(_) => 0,
                }
            })
        });
        self.lut_valid = true;
    }
}

/// The lanes a polyline runs along (see [`BevRenderer::set_route_polyline`]).
fn route_lanes_of_polyline(layers: &MapLayers, net: &RoadNetwork, pts: &[Pt]) -> Vec<LaneId> {
    let mut found: Vec<LaneId> = Vec::new();
    let raster = layers.raster();
    for seg in pts.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if !(len > 0.0 && len.is_finite()) {
            continue;
        }
        let dir = (b[1] - a[1]).atan2(b[0] - a[0]);
        let n = (len / ROUTE_PROBE_STEP).ceil() as usize;
        // Probes off the raster find no lane: only the part of the segment over the map is
        // probed (the same probes as before there), so the work is bounded by the map's size,
        // not by the segment's length (a scene's `[[0, 0], [1e10, 1e10]]` used to spin).
        let (cols, rows) = raster.size();
        let lo = [raster.x0(), raster.y0()];
        let hi = [
            lo[0] + cols as f64 * raster.res(),
            lo[1] + rows as f64 * raster.res(),
        ];
        let Some((t0, t1)) = clip_segment(a, b, lo, hi) else {
            continue;
        };
        let first = (t0 * n as f64).ceil() as usize;
        let last = ((t1 * n as f64).floor() as usize).min(n.saturating_sub(1));
        for k in first..=last {
            let t = k as f64 / n as f64;
            let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            let class = raster.class_at(p[0], p[1]);
            let mut best: Option<(f64, LaneId)> = None;
            for &item in &raster.classes()[class as usize] {
                let Item::Lane(lane) = layers.items()[item as usize] else {
                    continue;
                };
                let Some(yaw) = nearest_heading(net, lane, p) else {
                    continue;
                };
                let err = wrap_angle(yaw - dir).abs();
                if err <= ROUTE_MAX_HEADING_ERROR && best.is_none_or(|(e, _)| err < e) {
                    best = Some((err, lane));
                }
            }
            if let Some((_, lane)) = best
                && !found.contains(&lane)
            {
                found.push(lane);
            }
        }
    }
    found
}

/// The parameter interval `[t0, t1]` ⊆ `[0, 1]` of the segment `a + t (b − a)` inside the box
/// `lo..hi` (Liang–Barsky), or `None` when it misses the box.
fn clip_segment(a: Pt, b: Pt, lo: Pt, hi: Pt) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        let d = b[axis] - a[axis];
        for (p, q) in [(-d, a[axis] - lo[axis]), (d, hi[axis] - a[axis])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

/// Travel heading of `lane`'s centreline at its sample nearest to `p`.
fn nearest_heading(net: &RoadNetwork, lane: LaneId, p: Pt) -> Option<f64> {
    net.centerline(lane)
        .iter()
        .min_by(|a, b| {
            let da = (a.x - p[0]).powi(2) + (a.y - p[1]).powi(2);
            let db = (b.x - p[0]).powi(2) + (b.y - p[1]).powi(2);
            da.total_cmp(&db)
        })
        .map(|c| c.yaw)
}
