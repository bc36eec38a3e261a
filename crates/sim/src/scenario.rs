//! Scenario configuration: traffic density, pedestrians, light timings, the ego vehicle and its
//! route. Serde with `deny_unknown_fields`, validated before a world is built.

use serde::{Deserialize, Serialize};
use tarmac_route::{Route, RouteError, RoutePlanner};
use thiserror::Error;

use crate::dynamics::VehicleParams;
use crate::lights::{LightTimings, LightTimingsError};
use crate::radar::RadarConfig;

/// Driving-lane length of Town03 outside junctions (km), as `Roads::lane_km` measures it: the
/// reference for scaling the NoCrash-like densities to other towns.
pub const TOWN03_LANE_KM: f64 = 8.99;
/// Vehicles of "regular" traffic on Town03.
pub const REGULAR_VEHICLES_TOWN03: f64 = 40.0;
/// Vehicles of "dense" traffic on Town03.
pub const DENSE_VEHICLES_TOWN03: f64 = 80.0;
/// Most parked cars of regular traffic (dense: twice as many).
pub const REGULAR_PARKED_MAX: usize = 20;
/// Pedestrians per lane-km in regular traffic (dense: twice as many).
pub const REGULAR_PEDESTRIANS_PER_KM: f64 = 3.0;

/// Traffic density levels (as CARLA's NoCrash benchmark has them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrafficLevel {
    /// No other vehicles or pedestrians.
    Empty,
    /// ≈ 40 vehicles on Town03, scaled by lane-km elsewhere.
    #[default]
    Regular,
    /// ≈ 80 vehicles on Town03, scaled by lane-km elsewhere.
    Dense,
}

impl TrafficLevel {
    /// NPC vehicles per km of driving lane.
    pub fn vehicles_per_km(self) -> f64 {
        match self {
            TrafficLevel::Empty => 0.0,
            TrafficLevel::Regular => REGULAR_VEHICLES_TOWN03 / TOWN03_LANE_KM,
            TrafficLevel::Dense => DENSE_VEHICLES_TOWN03 / TOWN03_LANE_KM,
        }
    }

    /// Pedestrians per km of driving lane.
    pub fn pedestrians_per_km(self) -> f64 {
        match self {
            TrafficLevel::Empty => 0.0,
            TrafficLevel::Regular => REGULAR_PEDESTRIANS_PER_KM,
            TrafficLevel::Dense => 2.0 * REGULAR_PEDESTRIANS_PER_KM,
        }
    }
}

impl std::str::FromStr for TrafficLevel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "empty" => Ok(TrafficLevel::Empty),
            "regular" => Ok(TrafficLevel::Regular),
            "dense" => Ok(TrafficLevel::Dense),
            other => Err(format!(
                "unknown traffic level '{other}' (expected empty, regular or dense)"
            )),
        }
    }
}

/// Where the ego starts and where it goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RouteSpec {
    /// No ego: a traffic-only world.
    None,
    /// A random route between two spawn points, drawn from the world seed.
    Random {
        /// Minimum length, m.
        min_length_m: f64,
        /// Maximum length, m.
        max_length_m: f64,
    },
    /// A route through these world poses `[x, y]` or `[x, y, yaw]`; the ego starts at the first.
    Waypoints {
        /// The poses, OpenDRIVE frame.
        points: Vec<Vec<f64>>,
    },
}

impl Default for RouteSpec {
    fn default() -> Self {
        RouteSpec::Random {
            min_length_m: 300.0,
            max_length_m: 800.0,
        }
    }
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Density level for vehicles and pedestrians.
    pub traffic: TrafficLevel,
    /// Explicit NPC vehicle count (overrides `traffic` and `vehicle_density`).
    pub vehicles: Option<usize>,
    /// NPC vehicles per km of driving lane (overrides `traffic`).
    pub vehicle_density: Option<f64>,
    /// Explicit pedestrian count (overrides `traffic`).
    pub pedestrians: Option<usize>,
    /// Explicit count of parked cars (static obstacles) on parking lanes and wide shoulders
    /// (default: none in empty traffic, a quarter of the spots in regular and half in dense, at
    /// most [`REGULAR_PARKED_MAX`] and twice that).
    pub parked_vehicles: Option<usize>,
    /// Probability that a pedestrian is a jaywalker (crosses mid-block, accepts shorter gaps).
    pub jaywalk_probability: f64,
    /// NPC cruising speed on straight roads, m/s (8.33 = 30 km/h, CARLA's town speed limit).
    pub npc_speed: f64,
    /// Traffic-light phase durations.
    pub lights: LightTimings,
    /// The ego vehicle's physical parameters.
    pub ego: VehicleParams,
    /// The radar ring.
    pub radar: RadarConfig,
    /// The ego's route.
    pub route: RouteSpec,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            traffic: TrafficLevel::Regular,
            vehicles: None,
            vehicle_density: None,
            pedestrians: None,
            parked_vehicles: None,
            jaywalk_probability: 0.1,
            npc_speed: 8.33,
            lights: LightTimings::default(),
            ego: VehicleParams::default(),
            radar: RadarConfig::default(),
            route: RouteSpec::default(),
        }
    }
}

/// What is wrong with a scenario.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The JSON text does not parse or has unknown keys.
    #[error("{file}:{line}:{column}: {message}")]
    Parse {
        /// File name as given.
        file: String,
        /// Line (1-based).
        line: usize,
        /// Column (1-based).
        column: usize,
        /// What serde said.
        message: String,
    },
    /// A number outside its allowed range.
    #[error("scenario field `{field}` = {value} is invalid: must be {rule}")]
    Invalid {
        /// Field path.
        field: &'static str,
        /// The value.
        value: f64,
        /// The rule.
        rule: &'static str,
    },
    /// Invalid light timings.
    #[error("scenario field `lights`: {0}")]
    Lights(#[from] LightTimingsError),
    /// The ego's spawn point is not on a driving lane.
    #[error("ego spawn ({x:.2}, {y:.2}) is off-road: {reason}")]
    SpawnOffRoad {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// Why.
        reason: String,
    },
    /// The route could not be planned.
    #[error("scenario route: {0}")]
    Route(#[from] RouteError),
}

impl Scenario {
    /// Parses a scenario from JSON text; `file` names it in errors.
    pub fn from_json(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let s: Scenario = serde_json::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_string(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Checks every number against its range.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let bad = |field, value, rule| Err(ScenarioError::Invalid { field, value, rule });
        if let Some(d) = self.vehicle_density
            && !(d.is_finite() && d >= 0.0)
        {
            return bad("vehicle_density", d, "finite and >= 0");
        }
        let p = self.jaywalk_probability;
        if !(0.0..=1.0).contains(&p) {
            return bad("jaywalk_probability", p, "in [0, 1]");
        }
        if !(self.npc_speed.is_finite() && self.npc_speed > 0.0 && self.npc_speed < 40.0) {
            return bad("npc_speed", self.npc_speed, "in (0, 40) m/s");
        }
        self.lights.validate()?;
        let e = &self.ego;
        for (field, value) in [
            ("ego.length", e.length),
            ("ego.width", e.width),
            ("ego.mass", e.mass),
            ("ego.yaw_inertia", e.yaw_inertia),
            ("ego.lf", e.lf),
            ("ego.lr", e.lr),
            ("ego.friction", e.friction),
            ("ego.friction_rear", e.friction_rear),
            ("ego.max_drive_force", e.max_drive_force),
            ("ego.max_power", e.max_power),
            ("ego.max_brake_force", e.max_brake_force),
            ("ego.cornering_stiffness_front", e.cornering_stiffness_front),
            ("ego.cornering_stiffness_rear", e.cornering_stiffness_rear),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, value, "finite and > 0");
            }
        }
        if !(e.max_steer > 0.0 && e.max_steer < 1.5) {
            return bad("ego.max_steer", e.max_steer, "in (0, 1.5) rad");
        }
        if e.substeps == 0 || e.substeps > 1000 {
            return bad("ego.substeps", f64::from(e.substeps), "in 1..=1000");
        }
        if !(self.radar.range.is_finite() && self.radar.range > 0.0) {
            return bad("radar.range", self.radar.range, "finite and > 0");
        }
        if !(self.radar.fov > 0.0 && self.radar.fov < std::f64::consts::PI) {
            return bad("radar.fov", self.radar.fov, "in (0, π) rad");
        }
        match &self.route {
            RouteSpec::Random {
                min_length_m,
                max_length_m,
            } => {
                if !(min_length_m.is_finite() && *min_length_m >= 10.0) {
                    return bad("route.min_length_m", *min_length_m, "finite and >= 10");
                }
                if !(max_length_m.is_finite() && max_length_m >= min_length_m) {
                    return bad("route.max_length_m", *max_length_m, ">= min_length_m");
                }
            }
            RouteSpec::Waypoints { points } => {
                if points.len() < 2 {
                    return bad("route.points", points.len() as f64, "at least 2 poses");
                }
                for p in points {
                    if !(p.len() == 2 || p.len() == 3) || p.iter().any(|v| !v.is_finite()) {
                        return bad(
                            "route.points",
                            p.len() as f64,
                            "[x, y] or [x, y, yaw], finite",
                        );
                    }
                }
            }
            RouteSpec::None => {}
        }
        Ok(())
    }

    /// Plans the ego's route with `planner` (the random one from `seed`). `None` for
    /// [`RouteSpec::None`]. An explicit spawn farther than the planner's snap distance from a
    /// driving lane is [`ScenarioError::SpawnOffRoad`].
    pub fn plan_route(
        &self,
        planner: &RoutePlanner,
        seed: u64,
    ) -> Result<Option<Route>, ScenarioError> {
        match &self.route {
            RouteSpec::None => Ok(None),
            RouteSpec::Random {
                min_length_m,
                max_length_m,
            } => Ok(Some(planner.sample_route(
                seed ^ 0x5eed_0f7a_4ac0,
                *min_length_m,
                *max_length_m,
            )?)),
            RouteSpec::Waypoints { points } => {
                let poses: Vec<(f64, f64, Option<f64>)> = points
                    .iter()
                    .map(|p| (p[0], p[1], p.get(2).copied()))
                    .collect();
                match planner.plan_through(&poses, &tarmac_route::PlanOptions::STRICT) {
                    Ok(route) => Ok(Some(route)),
                    Err(RouteError::OffMap { x, y, max, .. })
                        if (x, y) == (poses[0].0, poses[0].1) =>
                    {
                        Err(ScenarioError::SpawnOffRoad {
                            x,
                            y,
                            reason: format!("no driving lane within {max:.1} m"),
                        })
                    }
                    Err(e) => Err(e.into()),
                }
            }
        }
    }

    /// NPC vehicle count for a town with `lane_km` km of driving lanes.
    pub fn vehicle_count(&self, lane_km: f64) -> usize {
        if let Some(n) = self.vehicles {
            return n;
        }
        let density = self
            .vehicle_density
            .unwrap_or_else(|| self.traffic.vehicles_per_km());
        (density * lane_km).round() as usize
    }

    /// Parked-car count for a town with `spots` parking spots.
    pub fn parked_count(&self, spots: usize) -> usize {
        let default = match self.traffic {
            TrafficLevel::Empty => 0,
            TrafficLevel::Regular => (spots / 4).min(REGULAR_PARKED_MAX),
            TrafficLevel::Dense => (spots / 2).min(2 * REGULAR_PARKED_MAX),
        };
        self.parked_vehicles.unwrap_or(default).min(spots)
    }

    /// Pedestrian count for a town with `lane_km` km of driving lanes.
    pub fn pedestrian_count(&self, lane_km: f64) -> usize {
        self.pedestrians
            .unwrap_or_else(|| (self.traffic.pedestrians_per_km() * lane_km).round() as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_and_bad_values_are_clear_errors() {
        let e = Scenario::from_json("{\"trafic\": \"dense\"}", "s.json").unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("s.json:1:"), "{msg}");
        assert!(msg.contains("unknown field `trafic`"), "{msg}");

        let e = Scenario::from_json("{\"vehicle_density\": -1.0}", "s.json").unwrap_err();
        assert!(e.to_string().contains("vehicle_density"), "{e}");

        let e = Scenario::from_json(
            "{\"route\": {\"kind\": \"random\", \"min_length_m\": 100, \"max_length_m\": 50}}",
            "s.json",
        )
        .unwrap_err();
        assert!(e.to_string().contains("max_length_m"), "{e}");

        let e = Scenario::from_json("{\"lights\": {\"green\": 0}}", "s.json").unwrap_err();
        assert!(e.to_string().contains("green"), "{e}");
    }

    #[test]
    fn densities_scale_with_lane_km() {
        let s = Scenario::default();
        assert_eq!(s.vehicle_count(TOWN03_LANE_KM), 40);
        let dense = Scenario {
            traffic: TrafficLevel::Dense,
            ..Scenario::default()
        };
        assert_eq!(dense.vehicle_count(TOWN03_LANE_KM), 80);
        assert_eq!(dense.vehicle_count(TOWN03_LANE_KM / 2.0), 40);
        let explicit = Scenario {
            vehicles: Some(3),
            ..Scenario::default()
        };
        assert_eq!(explicit.vehicle_count(100.0), 3);
        assert_eq!("Dense".parse::<TrafficLevel>(), Ok(TrafficLevel::Dense));
        assert!("heavy".parse::<TrafficLevel>().is_err());
    }

    #[test]
    fn round_trips_through_json() {
        let s = Scenario::default();
        let text = serde_json::to_string(&s).unwrap();
        assert_eq!(Scenario::from_json(&text, "x").unwrap(), s);
    }
}
