//! The BEV of the simulator's world around the ego, rendered every control step.
//!
//! The simulator and the renderer do not know each other (the renderer sits beside the simulator in
//! the crate graph), so this module is the bridge: it builds the renderer's static layers with the
//! **simulator's** traffic lights (ids `"<junction>/<incoming road>"`, governed junction lanes), so
//! that light `k` of the world is light `k` of the layers, and every step copies the world's
//! vehicles, pedestrians and light states into reused buffers, renders the bit-packed frame and
//! unpacks it into the dense `u8` raster the cost reads. After the first step nothing allocates.
//!
//! Static layers cost a few hundred milliseconds per town, so they are built once per road view
//! ([`Roads`], shared by `Arc` across every world of a town) and cached process-wide.

use std::sync::{Arc, Mutex, Weak};

use tarmac_bev::{
    BevConfig, BevFrame, BevRenderer, Ego, FrameInput, LightSpec, LightState, MapLayers,
    Pedestrian, VehicleBox,
};
use tarmac_cost::BevView;
use tarmac_route::Route;
use tarmac_sim::lights::LightState as SimLight;
use tarmac_sim::roads::Roads;
use tarmac_sim::world::World;

use crate::error::DriveError;
use crate::script::ScriptedActors;

/// Layers already built: the road view they belong to, the resolution, the layers.
type LayerCache = Vec<(Weak<Roads>, u64, Arc<MapLayers>)>;

static LAYERS: Mutex<LayerCache> = Mutex::new(Vec::new());

/// The light specs of the simulator's lights, in the simulator's order: each light governs the
/// junction lanes of its stop lines.
pub fn sim_light_specs(roads: &Roads) -> Vec<LightSpec> {
    roads
        .lights
        .iter()
        .map(|l| LightSpec {
            id: l.id.clone(),
            lanes: l
                .stop_lines
                .iter()
                .map(|s| roads.lanes[s.lane as usize].id)
                .collect(),
        })
        .collect()
}

/// The static BEV layers of `roads` at `res` m/px with the simulator's lights, built once per
/// road view and resolution and shared afterwards (thread-safe).
pub fn layers_for(roads: &Arc<Roads>, res: f64) -> Result<Arc<MapLayers>, DriveError> {
    let key = res.to_bits();
    {
        let mut cache = LAYERS.lock().unwrap_or_else(|p| p.into_inner());
        cache.retain(|(w, _, _)| w.strong_count() > 0);
        if let Some((_, _, l)) = cache
            .iter()
            .find(|(w, k, _)| *k == key && w.upgrade().is_some_and(|r| Arc::ptr_eq(&r, roads)))
        {
            return Ok(Arc::clone(l));
        }
    }
    let layers = Arc::new(MapLayers::build_with_lights(
        &roads.net,
        res,
        &sim_light_specs(roads),
    )?);
    let mut cache = LAYERS.lock().unwrap_or_else(|p| p.into_inner());
    cache.push((Arc::downgrade(roads), key, Arc::clone(&layers)));
    Ok(layers)
}

fn bev_light(s: SimLight) -> LightState {
    match s {
        SimLight::Green => LightState::Green,
        SimLight::Yellow => LightState::Yellow,
        SimLight::Red => LightState::Red,
    }
}

/// Renders the ego's BEV of a simulator world (see the module docs).
#[derive(Debug)]
pub struct SimView {
    renderer: BevRenderer,
    frame: BevFrame,
    dense: Vec<u8>,
    vehicles: Vec<VehicleBox>,
    pedestrians: Vec<Pedestrian>,
    /// Layer light index of each simulator light (`None`: not drawn).
    light_slot: Vec<Option<usize>>,
    lights: Vec<LightState>,
    route: Option<Weak<Route>>,
    roads: Weak<Roads>,
}

impl SimView {
    /// A view of worlds on `roads` with frames of `config`.
    pub fn new(roads: &Arc<Roads>, config: BevConfig) -> Result<SimView, DriveError> {
        let layers = layers_for(roads, config.meters_per_pixel)?;
        let light_slot = roads
            .lights
            .iter()
            .map(|l| layers.light_index(&l.id))
            .collect();
        let n_lights = layers.lights().len();
        let renderer = BevRenderer::new(layers, config)?;
        let frame = BevFrame::for_config(renderer.config());
        let c = renderer.config();
        Ok(SimView {
            dense: vec![0; c.num_channels() * c.height * c.width],
            frame,
            renderer,
            vehicles: Vec::new(),
            pedestrians: Vec::new(),
            light_slot,
            lights: vec![LightState::Off; n_lights],
            route: None,
            roads: Arc::downgrade(roads),
        })
    }

    /// Whether this view was built for `roads`.
    pub fn is_for(&self, roads: &Arc<Roads>) -> bool {
        self.roads.upgrade().is_some_and(|r| Arc::ptr_eq(&r, roads))
    }

    /// The frame configuration.
    pub fn config(&self) -> &BevConfig {
        self.renderer.config()
    }

    /// The last rendered frame, bit-packed (for pictures).
    pub fn frame(&self) -> &BevFrame {
        &self.frame
    }

    /// The last rendered frame as the cost's dense view.
    pub fn dense(&self) -> Result<BevView<'_>, DriveError> {
        let c = self.renderer.config();
        Ok(BevView::new(
            &self.dense,
            c.num_channels(),
            c.height,
            c.width,
            c.meters_per_pixel,
        )?)
    }

    /// Clears "other lanes" (channel 2) wherever "route lanes" (channel 1) is set, in the dense
    /// raster the cost reads. Inside junctions the route's junction lane overlaps the junction's
    /// other connecting lanes, which the renderer draws as other lanes: costed as they are, every
    /// pixel of the route through a junction would be forbidden and a stopped ego could not start
    /// into its own turn (the look-ahead of the heatmap grows with speed, so any throttle raises the
    /// other-lanes cost: the local optimum of thesis Fig. 5.8). The pictures keep the frame as
    /// rendered.
    fn route_lanes_win(&mut self) {
        use tarmac_cost::channel::{OTHER_LANES, ROUTE_LANES};
        let c = self.renderer.config();
        let (Some(route), Some(other)) = (
            c.slot(tarmac_bev::Channel::RouteLanes),
            c.slot(tarmac_bev::Channel::OtherLanes),
        ) else {
            return;
        };
        debug_assert!(route == ROUTE_LANES || c.num_channels() != 12);
        debug_assert!(other == OTHER_LANES || c.num_channels() != 12);
        let n = c.height * c.width;
        let (lo, hi) = self.dense.split_at_mut(other.max(route) * n);
        let (r, o) = if route < other {
            (&lo[route * n..(route + 1) * n], &mut hi[..n])
        } else {
            (&hi[..n], &mut lo[other * n..(other + 1) * n])
        };
        for (o, &r) in o.iter_mut().zip(r) {
            *o &= u8::from(r == 0);
        }
    }

    /// Renders `world`'s ego view into the bit-packed frame, with the `script`'s actors at the world's time added to the
    /// vehicles and pedestrians. Route lanes come from the world's route (set again only when the
    /// route changes). Returns `false` (and renders nothing) in a world without ego.
    pub fn render_frame(
        &mut self,
        world: &World,
        script: Option<&ScriptedActors>,
    ) -> Result<bool, DriveError> {
        let Some(ego) = world.ego_state() else {
            return Ok(false);
        };
        if let Some(route) = world.route() {
            let same = self
                .route
                .as_ref()
                .and_then(Weak::upgrade)
                .is_some_and(|r| Arc::ptr_eq(&r, route));
            if !same {
                self.renderer
                    .set_route_lanes(&world.roads().net, &route.route_lanes);
                self.route = Some(Arc::downgrade(route));
            }
        }
        self.vehicles.clear();
        // Only the ego's level: a car on a bridge above or a road below is no obstacle.
        self.vehicles.extend(
            world
                .vehicles()
                .filter(|v| world.on_ego_level(v.z))
                .map(|v| VehicleBox {
                    x: v.obb.x,
                    y: v.obb.y,
                    yaw: v.obb.yaw,
                    length: 2.0 * v.obb.half_length,
                    width: 2.0 * v.obb.half_width,
                }),
        );
        self.pedestrians.clear();
        self.pedestrians.extend(
            world
                .pedestrians()
                .filter(|p| world.on_ego_level(p.z))
                .map(|p| Pedestrian {
                    x: p.disc.x,
                    y: p.disc.y,
                    radius: p.disc.radius,
                }),
        );
        if let Some(s) = script {
            s.extend_at(world.time(), &mut self.vehicles, &mut self.pedestrians);
        }
        self.lights.fill(LightState::Off);
        for (k, (_, state)) in world.lights().enumerate() {
            if let Some(Some(slot)) = self.light_slot.get(k) {
                self.lights[*slot] = bev_light(state);
            }
        }
        let params = &world.scenario().ego;
        let input = FrameInput {
            ego: Ego {
                x: ego.x,
                y: ego.y,
                yaw: ego.yaw,
                v: ego.v,
                length: params.length,
                width: params.width,
            },
            vehicles: &self.vehicles,
            pedestrians: &self.pedestrians,
            lights: &self.lights,
        };
        self.renderer.render(&input, &mut self.frame)?;
        Ok(true)
    }

    /// [`SimView::render_frame`], then unpacks the frame into the dense raster the cost reads
    /// ([`SimView::dense`]).
    pub fn render(
        &mut self,
        world: &World,
        script: Option<&ScriptedActors>,
    ) -> Result<bool, DriveError> {
        if !self.render_frame(world, script)? {
            return Ok(false);
        }
        self.frame.write_dense_u8(&mut self.dense);
        self.route_lanes_win();
        Ok(true)
    }
}
