//! Commands on Town03: known turns at junction 30 (the T-junction at the west end, x ≈ −130,
//! y ≈ 0) and a route across the town.

mod common;

use std::sync::{Arc, OnceLock};

use tarmac_route::{Command, Route, RoutePlanner, TARGET_SPACING, wrap_angle};

fn planner() -> &'static RoutePlanner {
    static P: OnceLock<RoutePlanner> = OnceLock::new();
    P.get_or_init(|| RoutePlanner::new(Arc::new(common::town("Town03"))))
}

/// Which side of the start heading the goal lies on: > 0 left, < 0 right.
fn side_of(from: (f64, f64, f64), to: (f64, f64)) -> f64 {
    from.2.cos() * (to.1 - from.1) - from.2.sin() * (to.0 - from.0)
}

fn commands(route: &Route) -> Vec<Command> {
    route.segments.iter().map(|s| s.command).collect()
}

/// Plans through the turn and checks the geometry the command must agree with.
fn turn(from: (f64, f64, f64), to: (f64, f64, f64)) -> Route {
    let route = planner()
        .plan((from.0, from.1, Some(from.2)), (to.0, to.1, Some(to.2)))
        .unwrap();
    common::assert_connected(planner().net(), &route, "turn");
    // Every junction waypoint of the turn is on junction 30's connecting lanes.
    let net = planner().net();
    for p in route
        .points
        .iter()
        .filter(|p| net.lane(p.lane).junction.is_some())
    {
        assert_eq!(net.lane(p.lane).junction, Some(30));
    }
    route
}

#[test]
fn left_turn_at_junction_30() {
    // Heading south on the west road, turning east into the road towards the town centre.
    let (from, to) = ((-148.99, 28.74, -1.571), (-116.64, -0.28, -0.005));
    assert!(
        side_of(from, (to.0, to.1)) > 20.0,
        "the goal lies to the left"
    );
    assert!((wrap_angle(to.2 - from.2) - std::f64::consts::FRAC_PI_2).abs() < 0.1);
    let route = turn(from, to);
    assert_eq!(
        commands(&route),
        [Command::LaneFollow, Command::Left, Command::LaneFollow]
    );
    // The agent sees LEFT from the junction entry on.
    let entry = route.segments[1].start;
    assert!(
        route
            .targets
            .iter()
            .any(|t| t.index == entry && t.command == Command::Left)
    );
    assert_eq!(route.next_target(0.0).unwrap().command, Command::Left);
}

#[test]
fn right_turn_at_junction_30() {
    // Heading north on the west road, turning east.
    let (from, to) = ((-145.52, -25.56, 1.570), (-116.64, -0.28, -0.005));
    assert!(
        side_of(from, (to.0, to.1)) < -20.0,
        "the goal lies to the right"
    );
    let route = turn(from, to);
    assert_eq!(
        commands(&route),
        [Command::LaneFollow, Command::Right, Command::LaneFollow]
    );
}

#[test]
fn route_across_town03_has_sensible_commands() {
    // West edge (by junction 30) to the east side of the town, ~400 m apart in a straight line.
    let route = planner()
        .plan((-145.5, 12.1, None), (246.3, 30.5, None))
        .unwrap();
    let net = planner().net();
    common::assert_connected(net, &route, "across Town03");
    assert!(
        route.length_m > 400.0 && route.length_m < 1500.0,
        "{} m",
        route.length_m
    );
    let cmds = commands(&route);
    for c in [Command::Left, Command::Right, Command::Straight] {
        assert!(cmds.contains(&c), "no {c:?} in {cmds:?}");
    }
    for s in &route.segments {
        let pts = &route.points[s.start..=s.end];
        let in_junction = pts.iter().all(|p| net.lane(p.lane).junction.is_some());
        match s.command {
            // A junction passage's command matches its heading change (35° threshold).
            Command::Left | Command::Right | Command::Straight => {
                assert!(in_junction, "{s:?} outside a junction");
                let before = route.points[s.start.saturating_sub(1)].yaw;
                let turn = wrap_angle(pts[pts.len() - 1].yaw - before).to_degrees();
                let expect = match s.command {
                    Command::Left => turn >= 35.0,
                    Command::Right => turn <= -35.0,
                    _ => turn.abs() < 35.0,
                };
                assert!(expect, "{s:?} with a heading change of {turn:.0}°");
            }
            Command::LaneFollow => {
                assert!(
                    pts.iter().all(|p| net.lane(p.lane).junction.is_none()),
                    "{s:?}"
                )
            }
            Command::ChangeLaneLeft | Command::ChangeLaneRight => {}
        }
    }
    // A target at every segment start, and none farther than TARGET_SPACING from the previous.
    for s in &route.segments {
        assert!(route.targets.iter().any(|t| t.index == s.start));
    }
    for w in route.targets.windows(2) {
        assert!(w[1].dist - w[0].dist <= TARGET_SPACING + 1.0);
    }
    assert_eq!(route.targets.last().unwrap().index, route.points.len() - 1);
}
