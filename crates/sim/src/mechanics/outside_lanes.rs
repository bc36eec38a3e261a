//! Leaderboard 1.0's outside-route-lanes test (`OutsideRouteLanesTest` of the scenario runner the
//! Leaderboard 1.0 scores with): whether the ego, at this step, is off the road or in a lane
//! against its direction. Despite the name the route plays no part in it; the route monitor
//! ([`crate::scoring::RouteMonitor`]) turns the flag into distance along the route.
//!
//! * **Off the road**: the centre is farther from the nearest driving lane's centreline than half
//!   that lane's width plus [`ALLOWED_OUT_DISTANCE`], or, where a parking lane's centreline is
//!   nearer, than half the parking lane's width plus the same allowance.
//! * **Wrong lane**: inside a junction never ("lanes and roads are too chaotic at junctions").
//!   Outside one, the state changes only when the nearest driving lane (road and OpenDRIVE lane
//!   id; lane sections do not count) changes: coming out of a junction, the ego is in a wrong
//!   lane when its heading is [`MAX_VEHICLE_LANE_ANGLE`] or more off the lane's direction; between
//!   two lanes outside junctions, a turn of the lane direction by [`MAX_LANE_TURN_ANGLE`] or more
//!   toggles the state (into the opposite lane, or back out of it), and a smaller one clears it
//!   (a change to a lane of the same direction).

use tarmac_map::RoadNetwork;

/// Metres beyond a lane's half width that still count as on it (the shoulder between lane and
/// kerb).
pub(crate) const ALLOWED_OUT_DISTANCE: f64 = 1.3;
/// Heading off the lane's direction, on entering a lane from a junction, that counts as driving
/// against it (degrees).
pub(crate) const MAX_VEHICLE_LANE_ANGLE: f64 = 120.0;
/// Turn of the lane direction between two consecutive lanes that counts as crossing into (or out
/// of) the opposite direction (degrees).
pub(crate) const MAX_LANE_TURN_ANGLE: f64 = 150.0;

/// The lane the ego was last matched to.
#[derive(Debug, Clone, Copy)]
struct LaneMatch {
    road: usize,
    lane: i32,
    /// Direction of travel of the lane at the match (rad).
    heading: f64,
    in_junction: bool,
}

/// The test's state between steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct OutsideLanesTest {
    last: Option<LaneMatch>,
    wrong_lane: bool,
}

/// The absolute difference of two headings, in degrees within `[0, 180]`.
fn angle_between_deg(a: f64, b: f64) -> f64 {
    tarmac_geom::wrap_angle(a - b).abs().to_degrees()
}

impl OutsideLanesTest {
    /// Whether the ego centred at `(x, y)` with heading `yaw` is outside the route lanes at this
    /// step (off the road or in a wrong lane), updating the wrong-lane state.
    pub(crate) fn update(&mut self, net: &RoadNetwork, x: f64, y: f64, yaw: f64) -> bool {
        let Some(driving) = net.nearest_driving_lane(x, y) else {
            return true;
        };
        let info = net.lane(driving.lane);
        let mut off_road = driving.distance > 0.5 * driving.width + ALLOWED_OUT_DISTANCE;
        if let Some(parking) = net.nearest_parking_lane(x, y)
            && parking.distance <= driving.distance
        {
            off_road = parking.distance > 0.5 * parking.width + ALLOWED_OUT_DISTANCE;
        }
        let here = LaneMatch {
            road: info.lane_ref.road,
            lane: info.lane_ref.lane,
            heading: driving.heading,
            in_junction: info.junction.is_some(),
        };
        if here.in_junction {
            self.wrong_lane = false;
        } else if let Some(last) = self.last
            && (last.road, last.lane) != (here.road, here.lane)
        {
            self.wrong_lane = if last.in_junction {
                angle_between_deg(here.heading, yaw) >= MAX_VEHICLE_LANE_ANGLE
            } else {
                angle_between_deg(last.heading, here.heading) >= MAX_LANE_TURN_ANGLE
                    && !self.wrong_lane
            };
        }
        self.last = Some(here);
        off_road || self.wrong_lane
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;

    fn town01() -> Arc<RoadNetwork> {
        let path = format!(
            "{}/../../assets/maps/Town01.xodr",
            env!("CARGO_MANIFEST_DIR")
        );
        Arc::new(RoadNetwork::from_file(path).unwrap())
    }

    /// The middle centreline point `(x, y, travel heading, width)` of a non-junction driving
    /// lane at least 40 m long whose left neighbour is a driving lane of the other direction.
    fn straight_lane(net: &RoadNetwork) -> (f64, f64, f64, f64) {
        for id in net.driving_lanes() {
            let info = net.lane(id);
            let c = net.centerline(id);
            if info.junction.is_some() || info.length < 40.0 {
                continue;
            }
            let mid = c[c.len() / 2];
            let opposite = net
                .neighbor(id, tarmac_map::Side::Left)
                .map(|n| net.lane(n.lane))
                .filter(|o| o.kind == tarmac_map::LaneType::Driving && o.forward != info.forward);
            if opposite.is_some() {
                return (mid.x, mid.y, mid.yaw, mid.width);
            }
        }
        panic!("Town01 has a two-way road");
    }

    #[test]
    fn on_the_lane_is_inside_and_far_off_the_road_is_outside() {
        let net = town01();
        let (x, y, yaw, width) = straight_lane(&net);
        let mut test = OutsideLanesTest::default();
        assert!(!test.update(&net, x, y, yaw));
        // Within the allowance to the right (the kerb side in right-hand traffic): inside.
        let (sn, cs) = yaw.sin_cos();
        let d = 0.5 * width + ALLOWED_OUT_DISTANCE - 0.2;
        assert!(!test.update(&net, x + sn * d, y - cs * d, yaw));
        // Far beyond it: outside.
        let d = 0.5 * width + 30.0;
        assert!(test.update(&net, x + sn * d, y - cs * d, yaw));
    }

    #[test]
    fn crossing_into_the_opposite_lane_toggles_the_wrong_lane_state() {
        let net = town01();
        let (x, y, yaw, width) = straight_lane(&net);
        let (sn, cs) = yaw.sin_cos();
        let mut test = OutsideLanesTest::default();
        assert!(!test.update(&net, x, y, yaw));
        // One lane width to the left: the centre is on the opposite lane.
        let (lx, ly) = (x - sn * width, y + cs * width);
        assert!(test.update(&net, lx, ly, yaw), "entered the opposite lane");
        assert!(test.update(&net, lx, ly, yaw), "still in it");
        assert!(!test.update(&net, x, y, yaw), "back in its own lane");
    }
}
