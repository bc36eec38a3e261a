//! Random routes for evaluation suites: deterministic given a seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tarmac_map::LaneId;

use crate::astar::PlanOptions;
use crate::error::RouteError;
use crate::graph::{LanePosition, RoutePlanner};
use crate::route::Route;

/// Default minimum length (m) of a sampled route.
pub const DEFAULT_MIN_LEN: f64 = 300.0;
/// Default maximum length (m) of a sampled route.
pub const DEFAULT_MAX_LEN: f64 = 1500.0;
/// Start/goal pairs tried before [`RoutePlanner::sample_route`] gives up.
pub const SAMPLE_TRIES: usize = 500;
/// Spawn points keep this distance (m) from both ends of their lane, so that a vehicle placed
/// there sits wholly on an ordinary lane.
const SPAWN_MARGIN: f64 = 3.0;

impl RoutePlanner {
    /// A random "spawn point": a uniformly random place (by length) on a driving lane outside
    /// junctions, at least a few metres from the lane's ends. `None` when the map has no such lane.
    pub fn random_spawn(&self, rng: &mut impl Rng) -> Option<LanePosition> {
        let lanes: Vec<(LaneId, f64)> = self
            .net
            .driving_lanes()
            .filter(|&l| self.net.lane(l).junction.is_none())
            .map(|l| (l, self.len(l) - 2.0 * SPAWN_MARGIN))
            .filter(|&(_, usable)| usable > 0.0)
            .collect();
        let total: f64 = lanes.iter().map(|l| l.1).sum();
        if lanes.is_empty() {
            return None;
        }
        let mut r = rng.random::<f64>() * total;
        let mut pick = (lanes[lanes.len() - 1].0, 0.0);
        for &(lane, usable) in &lanes {
            if r < usable {
                pick = (lane, r);
                break;
            }
            r -= usable;
        }
        let (lane, dist) = (pick.0, SPAWN_MARGIN + pick.1);
        let p = self.at(lane, dist);
        Some(LanePosition {
            lane,
            dist,
            s: p.s,
            x: p.x,
            y: p.y,
            yaw: p.yaw,
            offset: 0.0,
        })
    }

    /// A route between two random spawn points whose length lies in `[min_len_m, max_len_m]`
    /// (use [`DEFAULT_MIN_LEN`], [`DEFAULT_MAX_LEN`]), the same for the same seed and map. Tries up
    /// to [`SAMPLE_TRIES`] pairs.
    pub fn sample_route(
        &self,
        rng_seed: u64,
        min_len_m: f64,
        max_len_m: f64,
    ) -> Result<Route, RouteError> {
        let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
        let fail = RouteError::SamplingFailed {
            min_m: min_len_m,
            max_m: max_len_m,
            tries: SAMPLE_TRIES,
        };
        for _ in 0..SAMPLE_TRIES {
            let (Some(a), Some(b)) = (self.random_spawn(&mut rng), self.random_spawn(&mut rng))
            else {
                return Err(fail);
            };
            // Cheap rejection: a route is never shorter than the straight line.
            if (a.x - b.x).hypot(a.y - b.y) > max_len_m {
                continue;
            }
            let Some(found) = self
                .search(&[(a, 0.0)], &[b], &PlanOptions::STRICT)
                .pop()
                .flatten()
            else {
                continue;
            };
            let route = self.build_route(&a, &found.legs);
            if (min_len_m..=max_len_m).contains(&route.length_m) {
                return Ok(route);
            }
        }
        Err(fail)
    }
}
