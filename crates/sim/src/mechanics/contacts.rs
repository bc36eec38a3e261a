//! Collision detection: the collision shape of every actor and parked car, a uniform grid over
//! the map to find overlapping pairs, and a contact tracker that reports contacts as they begin
//! (the ego's as infractions, the others' as NPC contacts).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::driving::Npc;
use super::ego::{Ego, ego_obb};
use super::walking::Ped;
use super::{EventHandler, PED_RADIUS};
use crate::collision::{ContactTracker, Disc, Obb, ObjectKind, Shape};
use crate::roads::{Roads, same_level};
use crate::scenario::Scenario;
use crate::scoring::{Infraction, InfractionKind, OtherActor};
use crate::world::EGO_ID;

/// Side of a grid cell (m).
const GRID_CELL: f64 = 16.0;

/// A collision body: actor id, kind, shape, height (m). Bodies on different levels (see
/// [`same_level`]) never touch.
pub(crate) type Body = (u32, ObjectKind, Shape, f64);

/// Parked cars, the bodies of the last step and the contacts between them.
#[derive(Debug, Clone)]
pub(crate) struct Contacts {
    /// Parked cars (static obstacles), ids from `parked_first_id`.
    pub parked: Vec<Obb>,
    /// The parked cars' heights (m).
    pub parked_z: Vec<f64>,
    pub parked_first_id: u32,
    bodies: Vec<Body>,
    grid_start: Vec<u32>,
    grid_items: Vec<u32>,
    grid_cell_of: Vec<u32>,
    grid_dims: [usize; 2],
    tracker: ContactTracker,
}

impl Contacts {
    /// No bodies yet; the grid covers `roads.bounds`.
    pub(crate) fn new(roads: &Roads) -> Contacts {
        let width = ((roads.bounds[2] - roads.bounds[0]) / GRID_CELL)
            .ceil()
            .max(1.0) as usize;
        let height = ((roads.bounds[3] - roads.bounds[1]) / GRID_CELL)
            .ceil()
            .max(1.0) as usize;
        Contacts {
            parked: Vec::new(),
            parked_z: Vec::new(),
            parked_first_id: 0,
            bodies: Vec::new(),
            grid_start: vec![0; width * height + 1],
            grid_items: Vec::new(),
            grid_cell_of: Vec::new(),
            grid_dims: [width, height],
            tracker: ContactTracker::new(),
        }
    }

    /// Parks the scenario's number of cars on distinct random spots of `roads`, clear of the
    /// ego's start `ego_xy`, with ids from `first_id`.
    pub(crate) fn park(
        &mut self,
        roads: &Roads,
        scenario: &Scenario,
        ego_xy: Option<(f64, f64)>,
        first_id: u32,
        rng: &mut ChaCha8Rng,
    ) {
        let spots = &roads.parking_spots;
        let n_parked = scenario.parked_count(spots.len());
        let mut order: Vec<usize> = (0..spots.len()).collect();
        for k in 0..n_parked {
            let pick = rng.random_range(k..order.len());
            order.swap(k, pick);
        }
        for &k in &order[..n_parked] {
            let [x, y, yaw, z] = roads.parking_spots[k];
            if ego_xy.is_some_and(|(ex, ey)| (ex - x).hypot(ey - y) < 6.0) {
                continue;
            }
            self.parked.push(Obb::new(x, y, yaw, 4.5, 1.9));
            self.parked_z.push(z);
        }
        self.parked_first_id = first_id;
    }

    /// The collision bodies of the last rebuild (ego first, parked cars last).
    pub(crate) fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// The collision shapes of every actor (ego first), which the radar also reads.
    pub(crate) fn rebuild_bodies(&mut self, ego: Option<&Ego>, npcs: &[Npc], peds: &[Ped]) {
        self.bodies.clear();
        if let Some(e) = ego {
            self.bodies.push((
                EGO_ID,
                ObjectKind::Vehicle,
                Shape::Box(ego_obb(&e.vehicle)),
                e.z,
            ));
        }
        for n in npcs.iter().filter(|n| n.active) {
            self.bodies.push((
                n.id,
                ObjectKind::Vehicle,
                Shape::Box(Obb::new(n.x, n.y, n.yaw, n.length, n.width)),
                n.z,
            ));
        }
        for p in peds {
            self.bodies.push((
                p.id,
                ObjectKind::Pedestrian,
                Shape::Disc(Disc {
                    x: p.x,
                    y: p.y,
                    radius: PED_RADIUS,
                }),
                p.z,
            ));
        }
        for (k, (o, &z)) in self.parked.iter().zip(&self.parked_z).enumerate() {
            self.bodies.push((
                self.parked_first_id + k as u32,
                ObjectKind::Static,
                Shape::Box(*o),
                z,
            ));
        }
    }

    /// Rebuilds the bodies, finds the overlapping pairs and reports the contacts begun at time
    /// `t` (the ego's placed where it is).
    pub(crate) fn detect(
        &mut self,
        roads: &Roads,
        t: f64,
        ego: Option<&Ego>,
        npcs: &[Npc],
        peds: &[Ped],
        events: &mut impl EventHandler,
    ) {
        self.rebuild_bodies(ego, npcs, peds);
        self.fill_grid(roads);
        self.touch_overlaps(roads);
        let bodies = &self.bodies;
        let kind_of = |id: u32| {
            bodies
                .iter()
                .find(|b| b.0 == id)
                .map_or(ObjectKind::Static, |b| b.1)
        };
        let ego_pos = ego.map(Ego::position);
        self.tracker.finish_step(|a, b| {
            if a == EGO_ID {
                let kind = kind_of(b);
                let (x, y) = ego_pos.unwrap_or((0.0, 0.0));
                events.on_infraction(Infraction {
                    other: Some(OtherActor { id: b, kind }),
                    ..Infraction::new(InfractionKind::collision_with(kind), t, x, y)
                });
            } else {
                events.on_npc_contact(t, a, b, (kind_of(a), kind_of(b)));
            }
        });
    }

    /// The grid cell of `(x, y)`, clamped to the grid.
    fn cell(&self, roads: &Roads, x: f64, y: f64) -> (usize, usize) {
        let [gw, gh] = self.grid_dims;
        let b = roads.bounds;
        let cx = (((x - b[0]) / GRID_CELL).floor().max(0.0) as usize).min(gw - 1);
        let cy = (((y - b[1]) / GRID_CELL).floor().max(0.0) as usize).min(gh - 1);
        (cx, cy)
    }

    /// Sorts the bodies into the uniform grid by their centres (counting sort into cells).
    fn fill_grid(&mut self, roads: &Roads) {
        let gw = self.grid_dims[0];
        self.grid_start.iter_mut().for_each(|c| *c = 0);
        self.grid_cell_of.clear();
        for i in 0..self.bodies.len() {
            let (x, y) = centre(&self.bodies[i].2);
            let (cx, cy) = self.cell(roads, x, y);
            let k = cy * gw + cx;
            self.grid_cell_of.push(k as u32);
            self.grid_start[k + 1] += 1;
        }
        for k in 0..gw * self.grid_dims[1] {
            self.grid_start[k + 1] += self.grid_start[k];
        }
        self.grid_items.clear();
        self.grid_items.resize(self.bodies.len(), 0);
        let mut fill = self.grid_start.clone();
        for (i, &k) in self.grid_cell_of.iter().enumerate() {
            self.grid_items[fill[k as usize] as usize] = i as u32;
            fill[k as usize] += 1;
        }
    }

    /// Tells the tracker about every overlapping pair of bodies in neighbouring cells.
    fn touch_overlaps(&mut self, roads: &Roads) {
        let [gw, gh] = self.grid_dims;
        for (i, body) in self.bodies.iter().enumerate() {
            // Parked cars come last: their pairs are found from the moving side.
            if body.1 == ObjectKind::Static {
                break;
            }
            let (x, y) = centre(&body.2);
            let (cx, cy) = self.cell(roads, x, y);
            for ny in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
                for nx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                    let k = ny * gw + nx;
                    for &j in &self.grid_items
                        [self.grid_start[k] as usize..self.grid_start[k + 1] as usize]
                    {
                        let j = j as usize;
                        if j <= i {
                            continue;
                        }
                        let other = &self.bodies[j];
                        // Pedestrians pass each other and step around parked cars (not
                        // simulated); parked cars never touch each other.
                        let kinds = (body.1, other.1);
                        if matches!(
                            kinds,
                            (ObjectKind::Pedestrian, ObjectKind::Pedestrian)
                                | (ObjectKind::Pedestrian, ObjectKind::Static)
                                | (ObjectKind::Static, ObjectKind::Pedestrian)
                                | (ObjectKind::Static, ObjectKind::Static)
                        ) {
                            continue;
                        }
                        if same_level(body.3, other.3) && body.2.overlaps(&other.2) {
                            self.tracker.touch(body.0, other.0);
                        }
                    }
                }
            }
        }
    }
}

/// The centre of a shape.
fn centre(s: &Shape) -> (f64, f64) {
    match s {
        Shape::Box(o) => (o.x, o.y),
        Shape::Disc(d) => (d.x, d.y),
    }
}
