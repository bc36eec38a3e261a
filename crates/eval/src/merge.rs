//! `eval merge`: aggregates the result files of a directory into one table per agent, traffic
//! level, protocol and suite, as CARLA Leaderboard 1.0's `compute_global_statistics` does, and
//! writes it as Markdown, CSV and JSON.
//!
//! * DS, RC and IS are means over the runs (route × seed).
//! * Infractions per km are the total count of a kind over all runs divided by the total km
//!   completed, each run counting `max(RC/100 · length, 1 m)`.
//! * Rates (`blocked_rate`, `collision_rate`, `completion_rate`) are fractions of runs, 0–1.
//!
//! JSON keys of `agents`: the agent's name, then `@TRAFFIC` when the directory holds more than
//! one traffic level, `+halt` for the halt-at-first-collision protocol when the directory holds
//! both protocols, and `/SUITE` when it holds more than one suite (e.g. `mpc@dense/lb1-devtest`).
//! Each entry repeats `agent`, `traffic`, `protocol` and `suite`, so tools need not parse keys.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tarmac_sim::scenario::TrafficLevel;
use tarmac_sim::scoring::InfractionKind;

use crate::error::EvalError;
use crate::result::{EndReason, Protocol, RUNS_DIR, RouteResult, traffic_name, write_atomic};

/// Markdown table file written into the directory.
pub const RESULTS_MD: &str = "results.md";
/// CSV table file.
pub const RESULTS_CSV: &str = "results.csv";
/// JSON file (`{"agents": {KEY: Aggregate}}`).
pub const RESULTS_JSON: &str = "results.json";

/// The aggregate of one agent × traffic × protocol × suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// Agent name.
    pub agent: String,
    /// Traffic level.
    pub traffic: TrafficLevel,
    /// Collision protocol.
    pub protocol: Protocol,
    /// Suite name.
    pub suite: String,
    /// Number of runs (route × seed result files).
    pub routes: usize,
    /// Number of distinct routes.
    pub distinct_routes: usize,
    /// Number of distinct global seeds.
    pub seeds: usize,
    /// Mean driving score, 0–100.
    pub driving_score: f64,
    /// Population standard deviation of the driving score over the runs.
    pub driving_score_std: f64,
    /// Mean route completion, 0–100.
    pub route_completion: f64,
    /// Mean infraction penalty, 0–1.
    pub infraction_penalty: f64,
    /// Km completed over all runs (the per-km denominator).
    pub km_completed: f64,
    /// Km driven over all runs (odometer).
    pub km_driven: f64,
    /// All collisions (pedestrian + vehicle + static) per km.
    pub collisions_per_km: f64,
    /// Pedestrian collisions per km.
    pub collisions_pedestrian_per_km: f64,
    /// Vehicle collisions per km.
    pub collisions_vehicle_per_km: f64,
    /// Static-object collisions per km.
    pub collisions_layout_per_km: f64,
    /// Red lights run per km.
    pub red_light_per_km: f64,
    /// Stop signs run per km.
    pub stop_infraction_per_km: f64,
    /// Outside-route-lanes (off-road / off-route) events per km.
    pub outside_route_lanes_per_km: f64,
    /// Route deviations per km.
    pub route_dev_per_km: f64,
    /// Timeouts per km.
    pub route_timeout_per_km: f64,
    /// Blocked ends per km.
    pub vehicle_blocked_per_km: f64,
    /// Mean percentage of the route length driven outside the route lanes.
    pub outside_route_lanes_percent: f64,
    /// Fraction of runs that ended blocked.
    pub blocked_rate: f64,
    /// Fraction of runs with at least one collision.
    pub collision_rate: f64,
    /// Fraction of runs that completed the route.
    pub completion_rate: f64,
    /// Mean over runs of the mean control compute time per step, ms (wall clock).
    pub compute_ms_mean: f64,
    /// Largest control compute time of any step, ms (wall clock).
    pub compute_ms_max: f64,
}

/// What `eval merge` produces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MergeReport {
    /// One aggregate per group, keyed as the module documentation says.
    pub agents: BTreeMap<String, Aggregate>,
    /// Result files read.
    pub files: usize,
}

/// Reads every result under `DIR/runs/` (recursively; dot-files, i.e. unfinished temporary
/// files, are skipped), sorted by path.
pub fn load_results(dir: &Path) -> Result<Vec<(PathBuf, RouteResult)>, EvalError> {
    let runs = dir.join(RUNS_DIR);
    if !dir.is_dir() {
        return Err(EvalError::io(
            "cannot read",
            dir,
            std::io::Error::new(std::io::ErrorKind::NotFound, "not a directory"),
        ));
    }
    let mut files = Vec::new();
    if runs.is_dir() {
        collect_json(&runs, &mut files)?;
    }
    files.sort();
    if files.is_empty() {
        return Err(EvalError::NoResults { dir: runs });
    }
    files
        .into_iter()
        .map(|p| RouteResult::read(&p).map(|r| (p, r)))
        .collect()
}

fn collect_json(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), EvalError> {
    let entries = fs::read_dir(dir).map_err(|e| EvalError::io("cannot read", dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| EvalError::io("cannot read", dir, e))?;
        let path = entry.path();
        let name = entry.file_name();
        if name.to_string_lossy().starts_with('.') {
            continue;
        }
        let kind = entry
            .file_type()
            .map_err(|e| EvalError::io("cannot read", &path, e))?;
        if kind.is_dir() {
            collect_json(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "json") {
            out.push(path);
        }
    }
    Ok(())
}

/// Agent, traffic level (as its rank: `TrafficLevel` is not `Ord`), protocol, suite.
type GroupKey = (String, u8, Protocol, String);

/// Aggregates results (in any order; the report is the same for any order).
pub fn aggregate(results: &[RouteResult]) -> MergeReport {
    let mut groups: BTreeMap<GroupKey, Vec<&RouteResult>> = BTreeMap::new();
    for r in results {
        groups
            .entry((
                r.agent.clone(),
                r.traffic as u8,
                r.protocol,
                r.suite.clone(),
            ))
            .or_default()
            .push(r);
    }
    // Sort within groups so that float sums do not depend on the input order.
    for runs in groups.values_mut() {
        runs.sort_by(|a, b| (&a.route_id, a.seed).cmp(&(&b.route_id, b.seed)));
    }
    let distinct = |f: fn(&GroupKey) -> String| groups.keys().map(f).collect::<BTreeSet<_>>().len();
    let many_traffic = distinct(|k| k.1.to_string()) > 1;
    let many_protocols = distinct(|k| format!("{:?}", k.2)) > 1;
    let many_suites = distinct(|k| k.3.clone()) > 1;
    let agents = groups
        .iter()
        .map(|(k, runs)| {
            let mut key = k.0.clone();
            if many_traffic {
                key = format!("{key}@{}", traffic_name(runs[0].traffic));
            }
            if many_protocols && !k.2.tag().is_empty() {
                key = format!("{key}+{}", k.2.tag());
            }
            if many_suites {
                key = format!("{key}/{}", k.3);
            }
            (key, aggregate_group(k, runs))
        })
        .collect();
    MergeReport {
        agents,
        files: results.len(),
    }
}

fn aggregate_group(k: &GroupKey, runs: &[&RouteResult]) -> Aggregate {
    let n = runs.len() as f64;
    let mean = |f: &dyn Fn(&RouteResult) -> f64| runs.iter().map(|r| f(r)).sum::<f64>() / n;
    let ds = mean(&|r| r.driving_score);
    let var = mean(&|r| (r.driving_score - ds).powi(2));
    let km_completed: f64 = runs
        .iter()
        .map(|r| (r.route_completion / 100.0 * r.route_length_m / 1000.0).max(0.001))
        .sum();
    let count = |kinds: &[InfractionKind]| {
        runs.iter()
            .flat_map(|r| &r.infractions)
            .filter(|i| kinds.contains(&i.kind))
            .count() as f64
            / km_completed
    };
    use InfractionKind::*;
    let rate = |f: &dyn Fn(&RouteResult) -> bool| runs.iter().filter(|r| f(r)).count() as f64 / n;
    Aggregate {
        agent: k.0.clone(),
        traffic: runs[0].traffic,
        protocol: k.2,
        suite: k.3.clone(),
        routes: runs.len(),
        distinct_routes: runs
            .iter()
            .map(|r| &r.route_id)
            .collect::<BTreeSet<_>>()
            .len(),
        seeds: runs.iter().map(|r| r.seed).collect::<BTreeSet<_>>().len(),
        driving_score: ds,
        driving_score_std: var.sqrt(),
        route_completion: mean(&|r| r.route_completion),
        infraction_penalty: mean(&|r| r.infraction_penalty),
        km_completed,
        km_driven: runs.iter().map(|r| r.distance_m).sum::<f64>() / 1000.0,
        collisions_per_km: count(&[CollisionsPedestrian, CollisionsVehicle, CollisionsLayout]),
        collisions_pedestrian_per_km: count(&[CollisionsPedestrian]),
        collisions_vehicle_per_km: count(&[CollisionsVehicle]),
        collisions_layout_per_km: count(&[CollisionsLayout]),
        red_light_per_km: count(&[RedLight]),
        stop_infraction_per_km: count(&[StopInfraction]),
        outside_route_lanes_per_km: count(&[OutsideRouteLanes]),
        route_dev_per_km: count(&[RouteDev]),
        route_timeout_per_km: count(&[RouteTimeout]),
        vehicle_blocked_per_km: count(&[VehicleBlocked]),
        outside_route_lanes_percent: mean(&|r| {
            r.infractions
                .iter()
                .filter(|i| i.kind == OutsideRouteLanes)
                .filter_map(|i| i.percentage)
                .sum()
        }),
        blocked_rate: rate(&|r| r.blocked),
        collision_rate: rate(&|r| r.collided),
        completion_rate: rate(&|r| r.end == EndReason::Completed),
        compute_ms_mean: mean(&|r| r.compute_ms_mean),
        compute_ms_max: runs.iter().map(|r| r.compute_ms_max).fold(0.0, f64::max),
    }
}

/// The Markdown table (one row per group).
pub fn markdown(report: &MergeReport) -> String {
    let mut s = String::from(
        "| agent | traffic | protocol | suite | runs | DS | RC | IS | collisions/km | red lights/km | off-route/km | blocked | ms/step |\n\
         |---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for a in report.agents.values() {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} ± {:.1} | {:.1} | {:.3} | {:.3} | {:.3} | {:.3} | {:.0} % | {:.2} |\n",
            a.agent,
            traffic_name(a.traffic),
            protocol_name(a.protocol),
            a.suite,
            a.routes,
            a.driving_score,
            a.driving_score_std,
            a.route_completion,
            a.infraction_penalty,
            a.collisions_per_km,
            a.red_light_per_km,
            a.outside_route_lanes_per_km,
            100.0 * a.blocked_rate,
            a.compute_ms_mean,
        ));
    }
    s
}

fn protocol_name(p: Protocol) -> &'static str {
    match p {
        Protocol::Leaderboard => "leaderboard",
        Protocol::HaltOnCollision => "halt_on_collision",
    }
}

/// The CSV table: a header and one row per group, every field of [`Aggregate`] plus the key.
pub fn csv(report: &MergeReport) -> String {
    let mut s = String::from(
        "key,agent,traffic,protocol,suite,routes,distinct_routes,seeds,driving_score,driving_score_std,\
         route_completion,infraction_penalty,km_completed,km_driven,collisions_per_km,\
         collisions_pedestrian_per_km,collisions_vehicle_per_km,collisions_layout_per_km,\
         red_light_per_km,stop_infraction_per_km,outside_route_lanes_per_km,route_dev_per_km,\
         route_timeout_per_km,vehicle_blocked_per_km,outside_route_lanes_percent,blocked_rate,\
         collision_rate,completion_rate,compute_ms_mean,compute_ms_max\n",
    );
    let quote = |f: &str| {
        if f.contains([',', '"', '\n']) {
            format!("\"{}\"", f.replace('"', "\"\""))
        } else {
            f.to_string()
        }
    };
    for (key, a) in &report.agents {
        let text = [
            quote(key),
            quote(&a.agent),
            traffic_name(a.traffic).into(),
            protocol_name(a.protocol).into(),
            quote(&a.suite),
            a.routes.to_string(),
            a.distinct_routes.to_string(),
            a.seeds.to_string(),
        ];
        let nums = [
            a.driving_score,
            a.driving_score_std,
            a.route_completion,
            a.infraction_penalty,
            a.km_completed,
            a.km_driven,
            a.collisions_per_km,
            a.collisions_pedestrian_per_km,
            a.collisions_vehicle_per_km,
            a.collisions_layout_per_km,
            a.red_light_per_km,
            a.stop_infraction_per_km,
            a.outside_route_lanes_per_km,
            a.route_dev_per_km,
            a.route_timeout_per_km,
            a.vehicle_blocked_per_km,
            a.outside_route_lanes_percent,
            a.blocked_rate,
            a.collision_rate,
            a.completion_rate,
            a.compute_ms_mean,
            a.compute_ms_max,
        ];
        let row: Vec<String> = text
            .into_iter()
            .chain(nums.iter().map(|v| format!("{v:.6}")))
            .collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// Reads `dir`'s results, aggregates them, and writes `results.md`, `results.csv` and
/// `results.json` into `dir` (each atomically). Nothing is written when reading fails.
pub fn merge_dir(dir: &Path) -> Result<MergeReport, EvalError> {
    let results: Vec<RouteResult> = load_results(dir)?.into_iter().map(|(_, r)| r).collect();
    let report = aggregate(&results);
    write_atomic(&dir.join(RESULTS_MD), markdown(&report).as_bytes())?;
    write_atomic(&dir.join(RESULTS_CSV), csv(&report).as_bytes())?;
    crate::result::write_json_atomic(&dir.join(RESULTS_JSON), &report)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::tests::result;
    use tarmac_sim::scoring::Infraction;

    fn ev(kind: InfractionKind) -> Infraction {
        Infraction::new(kind, 1.0, 0.0, 0.0)
    }

    /// Three hand-made runs of one agent and one of another, with known Leaderboard numbers.
    fn runs() -> Vec<RouteResult> {
        vec![
            // 80 % of 1 km with a vehicle collision and a red light: DS 33.6 (SPEC example).
            result(
                "mpc",
                "0",
                0,
                80.0,
                vec![
                    ev(InfractionKind::CollisionsVehicle),
                    ev(InfractionKind::RedLight),
                ],
                1000.0,
                EndReason::TimedOut,
            ),
            // Completed 500 m, clean: DS 100.
            result("mpc", "1", 0, 100.0, vec![], 500.0, EndReason::Completed),
            // Blocked at 40 % of 500 m after hitting a pedestrian, and 10 % outside the lanes.
            result(
                "mpc",
                "0",
                1,
                40.0,
                vec![
                    ev(InfractionKind::CollisionsPedestrian),
                    ev(InfractionKind::VehicleBlocked),
                    Infraction {
                        percentage: Some(10.0),
                        ..ev(InfractionKind::OutsideRouteLanes)
                    },
                ],
                500.0,
                EndReason::Blocked,
            ),
            result(
                "expert",
                "0",
                0,
                100.0,
                vec![],
                1000.0,
                EndReason::Completed,
            ),
        ]
    }

    #[test]
    fn merge_of_hand_made_results_gives_the_leaderboard_table() {
        let report = aggregate(&runs());
        assert_eq!(report.files, 4);
        assert_eq!(
            report.agents.keys().collect::<Vec<_>>(),
            vec!["expert", "mpc"]
        );
        let m = &report.agents["mpc"];
        assert_eq!((m.routes, m.distinct_routes, m.seeds), (3, 2, 2));
        let ds = [33.6, 100.0, 40.0 * 0.5 * 0.9];
        let mean_ds = ds.iter().sum::<f64>() / 3.0;
        assert!(
            (m.driving_score - mean_ds).abs() < 1e-9,
            "{}",
            m.driving_score
        );
        let std = (ds.iter().map(|d| (d - mean_ds).powi(2)).sum::<f64>() / 3.0).sqrt();
        assert!((m.driving_score_std - std).abs() < 1e-9);
        assert!((m.route_completion - 220.0 / 3.0).abs() < 1e-9);
        assert!((m.infraction_penalty - (0.42 + 1.0 + 0.45) / 3.0).abs() < 1e-12);
        // km completed: 0.8 + 0.5 + 0.2 = 1.5.
        assert!((m.km_completed - 1.5).abs() < 1e-12);
        assert!((m.collisions_per_km - 2.0 / 1.5).abs() < 1e-12);
        assert!((m.collisions_vehicle_per_km - 1.0 / 1.5).abs() < 1e-12);
        assert!((m.red_light_per_km - 1.0 / 1.5).abs() < 1e-12);
        assert!((m.outside_route_lanes_per_km - 1.0 / 1.5).abs() < 1e-12);
        assert!((m.outside_route_lanes_percent - 10.0 / 3.0).abs() < 1e-12);
        assert!((m.blocked_rate - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.collision_rate - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.completion_rate - 1.0 / 3.0).abs() < 1e-12);
        let e = &report.agents["expert"];
        assert_eq!(
            (e.driving_score, e.collisions_per_km, e.routes),
            (100.0, 0.0, 1)
        );

        let md = markdown(&report);
        assert!(
            md.contains("| mpc | regular | leaderboard | hand | 3 | 50.5 ± "),
            "{md}"
        );
        let csv = csv(&report);
        assert_eq!(csv.lines().count(), 3);
        assert!(
            csv.lines()
                .nth(2)
                .unwrap()
                .starts_with("mpc,mpc,regular,leaderboard,hand,3,2,2,50.533333,"),
            "{csv}"
        );
        let header: Vec<_> = csv.lines().next().unwrap().split(',').collect();
        assert_eq!(header.len(), csv.lines().nth(1).unwrap().split(',').count());
    }

    #[test]
    fn the_table_does_not_depend_on_file_order_and_keys_widen_with_groups() {
        let mut r = runs();
        let a = aggregate(&r);
        r.reverse();
        assert_eq!(aggregate(&r), a);
        r[0].traffic = TrafficLevel::Dense;
        r[1].suite = "other".into();
        let keys: Vec<String> = aggregate(&r).agents.into_keys().collect();
        assert_eq!(
            keys,
            vec!["expert@dense/hand", "mpc@regular/hand", "mpc@regular/other"]
        );
    }

    #[test]
    fn merge_dir_writes_three_tables_and_fails_cleanly() {
        let dir = std::env::temp_dir().join(format!("tarmac-eval-merge-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let e = merge_dir(&dir).unwrap_err().to_string();
        assert!(e.starts_with("no result files under"), "{e}");
        for r in runs() {
            let p = crate::result::result_path(
                &dir,
                &r.agent,
                r.traffic,
                r.protocol,
                &r.suite,
                &r.route_id,
                r.seed,
            );
            crate::result::write_json_atomic(&p, &r).unwrap();
        }
        // An unfinished temporary file is ignored.
        fs::write(dir.join(RUNS_DIR).join(".r.json.tmp-1-1"), "{").unwrap();
        let report = merge_dir(&dir).unwrap();
        assert_eq!(report, aggregate(&runs()));
        let json: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(dir.join(RESULTS_JSON)).unwrap()).unwrap();
        for key in [
            "driving_score",
            "route_completion",
            "infraction_penalty",
            "routes",
        ] {
            assert!(json["agents"]["mpc"].get(key).is_some(), "{key}");
        }
        assert!(dir.join(RESULTS_MD).is_file() && dir.join(RESULTS_CSV).is_file());

        // A corrupt result: a clear error naming it, and the earlier tables stay.
        let before = fs::read(dir.join(RESULTS_JSON)).unwrap();
        let bad = dir.join(RUNS_DIR).join("mpc/bad.json");
        fs::write(&bad, "{\"route_completion\": 1").unwrap();
        let e = merge_dir(&dir).unwrap_err().to_string();
        assert!(
            e.contains("bad.json") && e.contains("not a valid result file"),
            "{e}"
        );
        assert_eq!(fs::read(dir.join(RESULTS_JSON)).unwrap(), before);
        fs::remove_dir_all(&dir).unwrap();
    }
}
