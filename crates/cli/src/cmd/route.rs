//! `tarmac route plan <TOWN> --from X,Y[,YAW] --to X,Y[,YAW] [--json]`: A* over the lane graph
//! (SPEC §9). Coordinates are the world (OpenDRIVE) frame; yaw in radians, CCW from +x.

use std::sync::Arc;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use tarmac_map::RoadNetwork;
use tarmac_route::{Route, RoutePlanner};

use crate::town::resolve_town;

/// Route subcommands.
#[derive(Subcommand)]
pub enum RouteCommand {
    /// Plan a route between two poses: dense waypoints, commands, sparse targets.
    Plan(PlanArgs),
}

/// Arguments of `tarmac route plan`.
#[derive(Args)]
pub struct PlanArgs {
    /// Town name (Town01 … Town10HD) or path to an .xodr file.
    town: String,
    /// Start `X,Y` or `X,Y,YAW` (world frame, m and rad); with a yaw, only lanes heading within
    /// 90° of it are considered.
    #[arg(long, allow_hyphen_values = true)]
    from: String,
    /// Goal `X,Y` or `X,Y,YAW`.
    #[arg(long, allow_hyphen_values = true)]
    to: String,
    /// Print `{"waypoints", "commands", "targets", "length_m", ...}` as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `tarmac route`.
pub fn run(cmd: RouteCommand) -> anyhow::Result<()> {
    match cmd {
        RouteCommand::Plan(args) => plan(args),
    }
}

/// Parses `X,Y` or `X,Y,YAW`.
fn parse_pose(flag: &str, text: &str) -> anyhow::Result<(f64, f64, Option<f64>)> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if !(2..=3).contains(&parts.len()) {
        bail!("--{flag} '{text}': expected X,Y or X,Y,YAW");
    }
    let mut v = Vec::with_capacity(3);
    for p in &parts {
        let x: f64 = p
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite())
            .with_context(|| format!("--{flag} '{text}': '{p}' is not a finite number"))?;
        v.push(x);
    }
    Ok((v[0], v[1], v.get(2).copied()))
}

fn plan(args: PlanArgs) -> anyhow::Result<()> {
    let from = parse_pose("from", &args.from)?;
    let to = parse_pose("to", &args.to)?;
    let path = resolve_town(&args.town)?;
    let net = RoadNetwork::from_file(&path)?;
    let planner = RoutePlanner::new(Arc::new(net));
    let route = planner
        .plan(from, to)
        .with_context(|| format!("planning on {}", path.display()))?;
    if args.json {
        println!("{}", route_json(&route));
    } else {
        print_human(&route);
    }
    Ok(())
}

/// The SPEC §9 shape: `waypoints [[x, y, yaw]…]`, `commands` (one CARLA `RoadOption` name per
/// waypoint), `targets [[x, y, yaw, command]…]`, `length_m`; extended with `lanes` (per-waypoint
/// lane ids), `segments` and `route_lanes`.
pub fn route_json(route: &Route) -> serde_json::Value {
    serde_json::json!({
        "waypoints": route.points.iter().map(|p| [p.x, p.y, p.yaw]).collect::<Vec<_>>(),
        "commands": route.points.iter().map(|p| p.command.carla_name()).collect::<Vec<_>>(),
        "targets": route
            .targets
            .iter()
            .map(|t| serde_json::json!([t.x, t.y, t.yaw, t.command.carla_name()]))
            .collect::<Vec<_>>(),
        "length_m": route.length_m,
        "lanes": route.points.iter().map(|p| p.lane.0).collect::<Vec<_>>(),
        "segments": route
            .segments
            .iter()
            .map(|s| serde_json::json!({"command": s.command.carla_name(), "start": s.start, "end": s.end}))
            .collect::<Vec<_>>(),
        "route_lanes": route.route_lanes.iter().map(|l| l.0).collect::<Vec<_>>(),
    })
}

fn print_human(route: &Route) {
    println!(
        "route: {:.1} m, {} waypoints, {} segments, {} targets, {} route lanes",
        route.length_m,
        route.points.len(),
        route.segments.len(),
        route.targets.len(),
        route.route_lanes.len()
    );
    println!("targets (x, y, yaw°, command, at m):");
    for t in &route.targets {
        println!(
            "  {:9.2} {:9.2} {:7.1}  {:<15} {:8.1}",
            t.x,
            t.y,
            t.yaw.to_degrees(),
            t.command.carla_name(),
            t.dist
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse() {
        assert_eq!(parse_pose("from", "1,-2").unwrap(), (1.0, -2.0, None));
        assert_eq!(
            parse_pose("from", "1, 2, 0.5").unwrap(),
            (1.0, 2.0, Some(0.5))
        );
        assert!(parse_pose("from", "1").is_err());
        assert!(
            parse_pose("from", "1,x")
                .unwrap_err()
                .to_string()
                .contains("'x'")
        );
        assert!(parse_pose("from", "1,2,3,4").is_err());
        assert!(parse_pose("from", "1,inf").is_err());
    }
}
