//! The static layers of one road network, built once per map and shared (`Arc`) by every renderer
//! of a process.
//!
//! One [`StaticRaster`] (see [`crate::static_layer`]) holds every static shape as an item:
//! - each driving lane (its polygon) — road, and route lane or other lane depending on the route.
//!   Junction areas are road as the union of their connecting driving lanes, which in CARLA's towns
//!   cover them; the map's convex-hull junction outline is not used because it also covers the kerb
//!   corners between the arms;
//! - every painted road mark (solid lines, and broken lines already cut into dashes by the map;
//!   kerbs are not painted lines and are left out, and so are lines that do not run along a
//!   driving lane, e.g. around parking bays), stroked at `max(painted width, raster resolution)` so a line never falls between pixel
//!   centres and vanishes;
//! - for each traffic light ([`LightSpec`]; by default [`default_lights`]), its governed lane areas
//!   (the lanes starting at its stop lines, which in CARLA's towns are the junction's connecting
//!   lanes: the area from the stop line through the junction) — red/yellow lanes or green lanes by
//!   its state;
//! - for each traffic light, its stop lines (across the start of each governed lane), as bands
//!   [`STOP_LINE_DEPTH`] deep — green lights or red/yellow lights by its state.
//!
//! Offroad is not stored: the renderer writes it as the exact complement of road.

use std::collections::HashMap;

use tarmac_map::{LaneId, RoadMarkType, RoadNetwork};

use crate::error::Result;
use crate::raster::Pt;
use crate::static_layer::{StaticRaster, StaticRasterBuilder};

/// Depth (m, along the lane) of the band drawn for a stop line in the light channels 8/9.
pub const STOP_LINE_DEPTH: f64 = 1.0;
/// Margin (m) added around the map's shapes when sizing the world raster.
pub const MARGIN: f64 = 5.0;

/// What a static item is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Item {
    /// A driving lane's polygon.
    Lane(LaneId),
    /// A painted line or dash.
    Marking,
    /// The governed lane area of traffic light `k` (index into [`MapLayers::lights`]).
    LightArea(usize),
    /// The stop-line band of traffic light `k`.
    LightStop(usize),
}

/// A traffic light to draw: an id (the key of a scene's `lights`) and the lanes it governs; its
/// stop lines are drawn across the start (in travel direction) of each of those lanes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LightSpec {
    /// The light's id.
    pub id: String,
    /// The governed driving lanes (in CARLA's towns: a junction's connecting lanes).
    pub lanes: Vec<LaneId>,
}

/// The traffic lights of `net`: the map's traffic-light signals (id = signal id, lanes = the lanes
/// of their stop lines); and, for every junction that no signal governs but that has three or more
/// incoming roads, one light per incoming road governing the junction lanes entered from it (the
/// SPEC §2 rule for maps without signals, e.g. the bundled Town03 and Town05), with the id
/// `"<junction id>/<incoming road id>"` the simulator also uses.
pub fn default_lights(net: &RoadNetwork) -> Vec<LightSpec> {
    let mut specs: Vec<LightSpec> = net
        .traffic_lights()
        .map(|s| LightSpec {
            id: s.id.clone(),
            lanes: s.stops.iter().map(|st| st.lane).collect(),
        })
        .filter(|s| !s.lanes.is_empty())
        .collect();
    let governed: Vec<Option<usize>> = specs
        .iter()
        .flat_map(|s| s.lanes.iter().map(|&l| net.lane(l).junction))
        .collect();
    for (j, junction) in net.junctions().iter().enumerate() {
        if governed.contains(&Some(j)) {
            continue;
        }
        let members: Vec<LaneId> = net
            .driving_lanes()
            .filter(|&l| net.lane(l).junction == Some(j))
            .collect();
        // The incoming (non-junction) road of each member lane's predecessors.
        let from_road = |l: LaneId| -> Vec<usize> {
            net.predecessors(l)
                .iter()
                .filter(|&&p| net.lane(p).junction.is_none())
                .map(|&p| net.lane(p).lane_ref.road)
                .collect()
        };
        let mut incoming: Vec<usize> = members.iter().flat_map(|&l| from_road(l)).collect();
        incoming.sort_unstable();
        incoming.dedup();
        if incoming.len() < 3 {
            continue;
        }
        for road in incoming {
            specs.push(LightSpec {
                id: format!("{}/{}", junction.id, net.roads()[road].id),
                lanes: members
                    .iter()
                    .copied()
                    .filter(|&l| from_road(l).contains(&road))
                    .collect(),
            });
        }
    }
    specs
}

/// A traffic light as the BEV knows it.
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    /// The map's signal id (the key of a scene's `lights`).
    pub signal_id: String,
    /// The lanes it governs (where its stop lines are).
    pub lanes: Vec<LaneId>,
    /// World position of the light's stop lines' centres (for culling and tests).
    pub stop_centres: Vec<Pt>,
}

/// The static layers of one map.
#[derive(Clone, Debug)]
pub struct MapLayers {
    raster: StaticRaster,
    items: Vec<Item>,
    lights: Vec<Light>,
    light_index: HashMap<String, usize>,
    num_lanes: usize,
}

impl MapLayers {
    /// Builds the layers of `net` with a world raster of `res` metres per cell (use the BEV's
    /// resolution: 0.2 m/px for the SPEC frame), with the lights of [`default_lights`].
    pub fn build(net: &RoadNetwork, res: f64) -> Result<MapLayers> {
        MapLayers::build_with_lights(net, res, &default_lights(net))
    }

    /// Builds the layers with the given traffic lights (e.g. the simulator's own light list, so
    /// light indices and ids agree with it). Lanes that are not in `net` are skipped, and a
    /// repeated id keeps its first definition.
    pub fn build_with_lights(
        net: &RoadNetwork,
        res: f64,
        specs: &[LightSpec],
    ) -> Result<MapLayers> {
        let driving: Vec<LaneId> = net.driving_lanes().collect();
        let polygons: Vec<Vec<Pt>> = driving.iter().map(|&id| net.lane_polygon(id)).collect();
        let marks: Vec<_> = net
            .road_marks()
            .iter()
            .filter(|m| {
                !matches!(
                    m.kind,
                    RoadMarkType::Curb
                        | RoadMarkType::None
                        | RoadMarkType::Grass
                        | RoadMarkType::Other
                )
            })
            .collect();
        let (mut min, mut max) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in polygons
            .iter()
            .flatten()
            .chain(marks.iter().flat_map(|m| &m.points))
        {
            for k in 0..2 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        if !(min[0].is_finite() && max[0].is_finite()) {
            // A network without driving lanes: a token raster, everything offroad.
            (min, max) = ([0.0, 0.0], [1.0, 1.0]);
        }
        let mut builder = StaticRasterBuilder::new(
            [min[0] - MARGIN, min[1] - MARGIN],
            [max[0] + MARGIN, max[1] + MARGIN],
            res,
        )?;
        let mut items = Vec::new();
        for (&lane, poly) in driving.iter().zip(&polygons) {
            builder.fill_polygon(push_item(&mut items, Item::Lane(lane)), poly);
        }
        let marking = push_item(&mut items, Item::Marking);
        let lane_items = driving.len() as u32;
        for m in &marks {
            if borders_road(&builder, lane_items, &m.points) {
                builder.stroke_polyline(marking, &m.points, m.width.max(res));
            }
        }
        let mut lights = Vec::new();
        let mut light_index = HashMap::new();
        for spec in specs {
            if light_index.contains_key(&spec.id) {
                continue;
            }
            let k = lights.len();
            let area = push_item(&mut items, Item::LightArea(k));
            let stop = push_item(&mut items, Item::LightStop(k));
            let mut lanes = Vec::new();
            let mut stop_centres = Vec::new();
            for &lane in &spec.lanes {
                if lane.index() >= net.num_lanes() || lanes.contains(&lane) {
                    continue;
                }
                builder.fill_polygon(area, &net.lane_polygon(lane));
                if let Some(p) = net.centerline(lane).first() {
                    // The stop line runs across the lane where it starts (travel direction).
                    let (sn, cs) = p.yaw.sin_cos();
                    let h = 0.5 * p.width;
                    let ends = [[p.x - h * sn, p.y + h * cs], [p.x + h * sn, p.y - h * cs]];
                    builder.stroke_polyline(stop, &ends, STOP_LINE_DEPTH);
                    stop_centres.push([p.x, p.y]);
                }
                lanes.push(lane);
            }
            light_index.insert(spec.id.clone(), k);
            lights.push(Light {
                signal_id: spec.id.clone(),
                lanes,
                stop_centres,
            });
        }
        Ok(MapLayers {
            raster: builder.build()?,
            items,
            lights,
            light_index,
            num_lanes: net.num_lanes(),
        })
    }

    /// The world raster.
    pub fn raster(&self) -> &StaticRaster {
        &self.raster
    }

    /// The items, indexed by the raster's item ids.
    pub fn items(&self) -> &[Item] {
        &self.items
    }

    /// The traffic lights, in dense light-index order (the order of [`crate::FrameInput::lights`]).
    pub fn lights(&self) -> &[Light] {
        &self.lights
    }

    /// The dense light index of the light with the map's signal id `id`.
    pub fn light_index(&self, id: &str) -> Option<usize> {
        self.light_index.get(id).copied()
    }

    /// Number of lanes of the network (dense [`LaneId`] range), for per-lane route tables.
    pub fn num_lanes(&self) -> usize {
        self.num_lanes
    }
}

/// Offset (m) to either side of a painted line at which [`borders_road`] looks for a driving lane.
const MARK_PROBE: f64 = 0.3;

/// Whether the painted line `pts` runs along a driving lane: at at least half of its points, the
/// point [`MARK_PROBE`] metres to its left or right lies in a driving lane (item ids below
/// `lane_items`). Lines painted only between non-driving lanes (parking bays, shoulders, medians)
/// are not lane markings of the BEV.
fn borders_road(builder: &StaticRasterBuilder, lane_items: u32, pts: &[Pt]) -> bool {
    let mut hits = 0;
    for (k, p) in pts.iter().enumerate() {
        let (a, b) = (pts[k.saturating_sub(1)], pts[(k + 1).min(pts.len() - 1)]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len <= 0.0 {
            continue;
        }
        let n = [
            -(b[1] - a[1]) / len * MARK_PROBE,
            (b[0] - a[0]) / len * MARK_PROBE,
        ];
        let on_road = |q: Pt| builder.items_at(q[0], q[1]).iter().any(|&i| i < lane_items);
        if on_road([p[0] + n[0], p[1] + n[1]]) || on_road([p[0] - n[0], p[1] - n[1]]) {
            hits += 1;
        }
    }
    2 * hits >= pts.len()
}

/// Appends `item` and returns its raster item id.
fn push_item(items: &mut Vec<Item>, item: Item) -> u32 {
    items.push(item);
    (items.len() - 1) as u32
}
