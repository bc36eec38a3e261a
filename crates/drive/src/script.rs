//! Scripted actors for the thesis scenarios (Fig. 5.6, 5.7, A.1): a parked box, a slow vehicle
//! ahead on the route, a pedestrian crossing the road.
//!
//! The simulator has no API to place scripted actors (its NPCs are spawned at random and driven by
//! their autopilot), so the scenarios script them here, as pure functions of simulation time: the
//! agent sees them in its BEV (see [`crate::view::SimView::render`]) and a test checks contacts with
//! [`ScriptedActors::contact`] against the ego's box. They do not react to the ego (a scripted slow
//! vehicle does not brake when hit), which is what a scenario test wants: the ego alone must avoid
//! them.

use std::sync::Arc;

use tarmac_bev::{Pedestrian, VehicleBox};
use tarmac_route::Route;
use tarmac_sim::collision::{Disc, Obb};

use crate::error::DriveError;

/// A polyline with arc lengths, `(x, y, yaw, dist)` per point.
#[derive(Debug, Clone, PartialEq)]
struct Path(Arc<Vec<[f64; 4]>>);

impl Path {
    fn of(route: &Route) -> Result<Path, DriveError> {
        if route.points.len() < 2 {
            return Err(DriveError::Script(
                "the route has fewer than 2 points".into(),
            ));
        }
        Ok(Path(Arc::new(
            route
                .points
                .iter()
                .map(|p| [p.x, p.y, p.yaw, p.dist])
                .collect(),
        )))
    }

    /// The pose at arc length `s` (clamped to the path), linearly interpolated.
    fn pose(&self, s: f64) -> [f64; 3] {
        let p = &self.0;
        let s = s.clamp(p[0][3], p[p.len() - 1][3]);
        let k = p.partition_point(|q| q[3] <= s).clamp(1, p.len() - 1);
        let (a, b) = (p[k - 1], p[k]);
        let u = if b[3] > a[3] {
            (s - a[3]) / (b[3] - a[3])
        } else {
            0.0
        };
        let dyaw = tarmac_route::wrap_angle(b[2] - a[2]);
        [
            a[0] + u * (b[0] - a[0]),
            a[1] + u * (b[1] - a[1]),
            a[2] + u * dyaw,
        ]
    }
}

/// One scripted actor.
#[derive(Debug, Clone, PartialEq)]
enum Actor {
    /// A box standing still.
    Static(Obb),
    /// A vehicle driving along a path at constant speed from arc length `s0` at `t = 0`.
    Vehicle {
        path: Path,
        s0: f64,
        speed: f64,
        length: f64,
        width: f64,
    },
    /// A pedestrian standing at `from` until `t0`, then walking to `to` at `speed`, then standing.
    Walker {
        from: [f64; 2],
        to: [f64; 2],
        t0: f64,
        speed: f64,
        radius: f64,
    },
}

/// A set of scripted actors (see the module docs). Cheap to clone (paths are shared).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScriptedActors {
    actors: Vec<Actor>,
}

/// Where a scripted actor is at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActorPose {
    /// A vehicle or static box.
    Box(Obb),
    /// A pedestrian.
    Disc(Disc),
}

impl ScriptedActors {
    /// No actors.
    pub fn new() -> ScriptedActors {
        ScriptedActors::default()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.actors.is_empty()
    }

    /// A static box of `length × width` at arc length `s` of `route`, its centre `lateral` metres to
    /// the left of the route line (negative: to the right), aligned with the route.
    pub fn add_static_on_route(
        &mut self,
        route: &Route,
        s: f64,
        lateral: f64,
        length: f64,
        width: f64,
    ) -> Result<&mut Self, DriveError> {
        let [x, y, yaw] = Path::of(route)?.pose(s);
        let (sn, cs) = yaw.sin_cos();
        self.actors.push(Actor::Static(Obb::new(
            x - sn * lateral,
            y + cs * lateral,
            yaw,
            length,
            width,
        )));
        Ok(self)
    }

    /// A vehicle on `route`'s line starting at arc length `s0` and driving on at `speed` m/s
    /// (it stops at the route's end).
    pub fn add_vehicle_on_route(
        &mut self,
        route: &Route,
        s0: f64,
        speed: f64,
        length: f64,
        width: f64,
    ) -> Result<&mut Self, DriveError> {
        self.actors.push(Actor::Vehicle {
            path: Path::of(route)?,
            s0,
            speed,
            length,
            width,
        });
        Ok(self)
    }

    /// A pedestrian crossing `route` at arc length `s`: from `half_span` metres right of the route
    /// line to `half_span` metres left of it, starting at time `t0`, walking at `speed` m/s.
    pub fn add_crossing_pedestrian(
        &mut self,
        route: &Route,
        s: f64,
        half_span: f64,
        t0: f64,
        speed: f64,
    ) -> Result<&mut Self, DriveError> {
        if !(speed > 0.0 && speed.is_finite()) {
            return Err(DriveError::Script(format!(
                "pedestrian speed {speed} must be positive"
            )));
        }
        let [x, y, yaw] = Path::of(route)?.pose(s);
        let (sn, cs) = yaw.sin_cos();
        let (lx, ly) = (-sn * half_span, cs * half_span);
        self.actors.push(Actor::Walker {
            from: [x - lx, y - ly],
            to: [x + lx, y + ly],
            t0,
            speed,
            radius: tarmac_bev::scene::PEDESTRIAN_RADIUS,
        });
        Ok(self)
    }

    /// Every actor's pose at time `t`.
    pub fn poses_at(&self, t: f64) -> impl Iterator<Item = ActorPose> + '_ {
        self.actors.iter().map(move |a| match a {
            Actor::Static(b) => ActorPose::Box(*b),
            Actor::Vehicle {
                path,
                s0,
                speed,
                length,
                width,
            } => {
                let [x, y, yaw] = path.pose(s0 + speed * t.max(0.0));
                ActorPose::Box(Obb::new(x, y, yaw, *length, *width))
            }
            Actor::Walker {
                from,
                to,
                t0,
                speed,
                radius,
            } => {
                let len = (to[0] - from[0]).hypot(to[1] - from[1]);
                let u = if len > 0.0 {
                    ((t - t0) * speed / len).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                ActorPose::Disc(Disc {
                    x: from[0] + u * (to[0] - from[0]),
                    y: from[1] + u * (to[1] - from[1]),
                    radius: *radius,
                })
            }
        })
    }

    /// Appends the actors at time `t` to the renderer's input lists (no allocation once the lists
    /// have grown).
    pub fn extend_at(&self, t: f64, vehicles: &mut Vec<VehicleBox>, peds: &mut Vec<Pedestrian>) {
        for pose in self.poses_at(t) {
            match pose {
                ActorPose::Box(b) => vehicles.push(VehicleBox {
                    x: b.x,
                    y: b.y,
                    yaw: b.yaw,
                    length: 2.0 * b.half_length,
                    width: 2.0 * b.half_width,
                }),
                ActorPose::Disc(d) => peds.push(Pedestrian {
                    x: d.x,
                    y: d.y,
                    radius: d.radius,
                }),
            }
        }
    }

    /// Whether `ego` touches any actor at time `t`.
    pub fn contact(&self, t: f64, ego: &Obb) -> bool {
        self.poses_at(t).any(|p| match p {
            ActorPose::Box(b) => ego.overlaps(&b),
            ActorPose::Disc(d) => ego.overlaps_disc(&d),
        })
    }

    /// The smallest distance between `ego`'s centre and an actor's centre at time `t`, minus
    /// nothing: a coarse gap measure for tests (`∞` without actors).
    pub fn nearest_centre(&self, t: f64, x: f64, y: f64) -> f64 {
        self.poses_at(t)
            .map(|p| match p {
                ActorPose::Box(b) => (b.x - x).hypot(b.y - y),
                ActorPose::Disc(d) => (d.x - x).hypot(d.y - y),
            })
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_interpolates_and_clamps() {
        let p = Path(Arc::new(vec![
            [0.0, 0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0, 10.0],
            [10.0, 10.0, std::f64::consts::FRAC_PI_2, 20.0],
        ]));
        assert_eq!(p.pose(5.0), [5.0, 0.0, 0.0]);
        let q = p.pose(15.0);
        assert!((q[0] - 10.0).abs() < 1e-12 && (q[1] - 5.0).abs() < 1e-12);
        assert_eq!(p.pose(-3.0), [0.0, 0.0, 0.0]);
        assert_eq!(p.pose(99.0)[1], 10.0);
    }

    #[test]
    fn walker_moves_between_its_ends() {
        let s = ScriptedActors {
            actors: vec![Actor::Walker {
                from: [0.0, -4.0],
                to: [0.0, 4.0],
                t0: 2.0,
                speed: 1.0,
                radius: 0.3,
            }],
        };
        let at = |t| match s.poses_at(t).next().unwrap() {
            ActorPose::Disc(d) => d.y,
            ActorPose::Box(_) => unreachable!(),
        };
        assert_eq!(at(0.0), -4.0);
        assert_eq!(at(6.0), 0.0);
        assert_eq!(at(100.0), 4.0);
        let ego = Obb::new(0.0, 0.0, 0.0, 4.9, 2.1);
        assert!(!s.contact(0.0, &ego));
        assert!(s.contact(6.0, &ego));
    }
}
