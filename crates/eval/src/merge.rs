//! `eval merge`: aggregates the result files of a directory into one table per agent, traffic
//! level, protocol and suite, as CARLA Leaderboard 1.0's `compute_global_statistics` does, and
//! writes it as Markdown, CSV and JSON.
//!
//! * DS, RC and IS are means over the runs (route × seed).
//! * Infractions per km are the total count of a kind over all runs divided by the total km
//!   completed, each run counting `max(RC/100 · length, 1 m)` ([`scoring::per_km`] over the sum
//!   of [`scoring::km_completed`], the same count a route's own score uses).
//! * The per-kind columns and fields (`KEY_per_km`) come from [`InfractionKind::TABLE`].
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
use tarmac_sim::scoring::{self, InfractionKind, InfractionsPerKm};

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
    /// All collisions (every collision kind of [`InfractionKind::TABLE`]) per km.
    pub collisions_per_km: f64,
    /// Each kind's events per km, serialised as one `KEY_per_km` field per kind.
    #[serde(flatten, with = "per_km_fields")]
    pub infractions_per_km: InfractionsPerKm,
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

/// [`Aggregate::infractions_per_km`] as flat `KEY_per_km` fields, the same names as its CSV
/// columns.
mod per_km_fields {
    use serde::de::{self, Deserialize, Deserializer};
    use serde::ser::{SerializeMap, Serializer};
    use serde_json::{Map, Value};
    use tarmac_sim::scoring::{InfractionKind, InfractionsPerKm};

    /// Writes one `KEY_per_km` field per kind, in [`InfractionKind::TABLE`]'s order.
    pub fn serialize<S: Serializer>(v: &InfractionsPerKm, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(InfractionKind::COUNT))?;
        for (kind, x) in v.iter() {
            map.serialize_entry(&super::per_km_column(kind), &x)?;
        }
        map.end()
    }

    /// The fields left over by [`super::Aggregate`]'s own, read as [`InfractionsPerKm`]'s keys.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<InfractionsPerKm, D::Error> {
        let stems: Map<String, Value> = Map::<String, Value>::deserialize(d)?
            .into_iter()
            .filter_map(|(k, v)| Some((k.strip_suffix("_per_km")?.to_string(), v)))
            .collect();
        serde_json::from_value(Value::Object(stems)).map_err(de::Error::custom)
    }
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
        .map(|r| scoring::km_completed(r.route_completion, r.route_length_m))
        .sum();
    let events = || runs.iter().flat_map(|r| &r.infractions);
    let collision_kinds: Vec<InfractionKind> = InfractionKind::ALL
        .into_iter()
        .filter(|k| k.is_collision())
        .collect();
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
        collisions_per_km: scoring::per_km(events(), &collision_kinds, km_completed),
        infractions_per_km: InfractionsPerKm::count(events(), km_completed),
        outside_route_lanes_percent: mean(&|r| {
            r.infractions
                .iter()
                .filter(|i| i.kind == InfractionKind::OutsideRouteLanes)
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

/// The Markdown table (one row per group): the scores, collisions per km, and per km each kind
/// that [`InfractionKind::TABLE`] gives a heading.
pub fn markdown(report: &MergeReport) -> String {
    let kinds: Vec<(InfractionKind, &str)> = InfractionKind::ALL
        .into_iter()
        .filter_map(|k| Some((k, k.spec().heading?)))
        .collect();
    let mut s = String::from(
        "| agent | traffic | protocol | suite | runs | DS | RC | IS | collisions/km |",
    );
    for (_, heading) in &kinds {
        s.push_str(&format!(" {heading} |"));
    }
    s.push_str(" blocked | ms/step |\n|---|---|---|---|---:|---:|---:|---:|---:|");
    s.push_str(&"---:|".repeat(kinds.len()));
    s.push_str("---:|---:|\n");
    for a in report.agents.values() {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} ± {:.1} | {:.1} | {:.3} | {:.3} |",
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
        ));
        for (kind, _) in &kinds {
            s.push_str(&format!(" {:.3} |", a.infractions_per_km[*kind]));
        }
        s.push_str(&format!(
            " {:.0} % | {:.2} |\n",
            100.0 * a.blocked_rate,
            a.compute_ms_mean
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

/// The CSV columns before the per-kind ones.
const CSV_HEAD: [&str; 15] = [
    "key",
    "agent",
    "traffic",
    "protocol",
    "suite",
    "routes",
    "distinct_routes",
    "seeds",
    "driving_score",
    "driving_score_std",
    "route_completion",
    "infraction_penalty",
    "km_completed",
    "km_driven",
    "collisions_per_km",
];
/// The CSV columns after the per-kind ones.
const CSV_TAIL: [&str; 6] = [
    "outside_route_lanes_percent",
    "blocked_rate",
    "collision_rate",
    "completion_rate",
    "compute_ms_mean",
    "compute_ms_max",
];

/// The name of a kind's per-km column (CSV) and field (JSON): `KEY_per_km`.
fn per_km_column(kind: InfractionKind) -> String {
    format!("{}_per_km", kind.key())
}

/// The CSV header: the key, every field of [`Aggregate`] in order, one `KEY_per_km` column per
/// kind of [`InfractionKind::TABLE`].
fn csv_header() -> Vec<String> {
    CSV_HEAD
        .into_iter()
        .map(String::from)
        .chain(InfractionKind::ALL.map(per_km_column))
        .chain(CSV_TAIL.into_iter().map(String::from))
        .collect()
}

/// One CSV row, in the order of [`csv_header`]; numbers with six decimals.
fn csv_record(key: &str, a: &Aggregate) -> Vec<String> {
    let num = |v: f64| format!("{v:.6}");
    let head = [
        key.to_string(),
        a.agent.clone(),
        traffic_name(a.traffic).into(),
        protocol_name(a.protocol).into(),
        a.suite.clone(),
        a.routes.to_string(),
        a.distinct_routes.to_string(),
        a.seeds.to_string(),
    ];
    let head_nums = [
        a.driving_score,
        a.driving_score_std,
        a.route_completion,
        a.infraction_penalty,
        a.km_completed,
        a.km_driven,
        a.collisions_per_km,
    ];
    let tail = [
        a.outside_route_lanes_percent,
        a.blocked_rate,
        a.collision_rate,
        a.completion_rate,
        a.compute_ms_mean,
        a.compute_ms_max,
    ];
    head.into_iter()
        .chain(head_nums.map(num))
        .chain(a.infractions_per_km.iter().map(|(_, v)| num(v)))
        .chain(tail.map(num))
        .collect()
}

/// The CSV table: a header (the key, then every field of [`Aggregate`] in order, one `KEY_per_km`
/// column per kind of [`InfractionKind::TABLE`]) and one row per group.
pub fn csv(report: &MergeReport) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    // Writing into a Vec cannot fail, nor can rows of the header's length.
    w.write_record(csv_header()).expect("CSV into memory");
    for (key, a) in &report.agents {
        w.write_record(csv_record(key, a)).expect("CSV into memory");
    }
    String::from_utf8(w.into_inner().expect("CSV into memory")).expect("CSV of UTF-8 fields")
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
        let per_km = &m.infractions_per_km;
        assert!((per_km[InfractionKind::CollisionsVehicle] - 1.0 / 1.5).abs() < 1e-12);
        assert!((per_km[InfractionKind::RedLight] - 1.0 / 1.5).abs() < 1e-12);
        assert!((per_km[InfractionKind::OutsideRouteLanes] - 1.0 / 1.5).abs() < 1e-12);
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

    /// `results.csv`, `results.md` and `results.json` of [`runs`] as written when each kind was a
    /// named field of [`Aggregate`] and the CSV was written by hand.
    const EARLIER_CSV: &str = "key,agent,traffic,protocol,suite,routes,distinct_routes,seeds,driving_score,driving_score_std,route_completion,infraction_penalty,km_completed,km_driven,collisions_per_km,collisions_pedestrian_per_km,collisions_vehicle_per_km,collisions_layout_per_km,red_light_per_km,stop_infraction_per_km,outside_route_lanes_per_km,route_dev_per_km,route_timeout_per_km,vehicle_blocked_per_km,outside_route_lanes_percent,blocked_rate,collision_rate,completion_rate,compute_ms_mean,compute_ms_max\n\
expert,expert,regular,leaderboard,hand,1,1,1,100.000000,0.000000,100.000000,1.000000,1.000000,1.000000,0.000000,0.000000,0.000000,0.000000,0.000000,0.000000,0.000000,0.000000,0.000000,0.000000,-0.000000,0.000000,0.000000,1.000000,0.500000,2.000000\n\
mpc,mpc,regular,leaderboard,hand,3,2,2,50.533333,35.553278,73.333333,0.623333,1.500000,1.500000,1.333333,0.666667,0.666667,0.000000,0.666667,0.000000,0.666667,0.000000,0.000000,0.666667,3.333333,0.333333,0.666667,0.333333,0.500000,2.000000\n\
";
    const EARLIER_MD: &str = "| agent | traffic | protocol | suite | runs | DS | RC | IS | collisions/km | red lights/km | off-route/km | blocked | ms/step |\n\
|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n\
| expert | regular | leaderboard | hand | 1 | 100.0 ± 0.0 | 100.0 | 1.000 | 0.000 | 0.000 | 0.000 | 0 % | 0.50 |\n\
| mpc | regular | leaderboard | hand | 3 | 50.5 ± 35.6 | 73.3 | 0.623 | 1.333 | 0.667 | 0.667 | 33 % | 0.50 |\n\
";
    const EARLIER_JSON: &str = r#"{
  "agents": {
    "expert": {
      "agent": "expert",
      "traffic": "regular",
      "protocol": "leaderboard",
      "suite": "hand",
      "routes": 1,
      "distinct_routes": 1,
      "seeds": 1,
      "driving_score": 100.0,
      "driving_score_std": 0.0,
      "route_completion": 100.0,
      "infraction_penalty": 1.0,
      "km_completed": 1.0,
      "km_driven": 1.0,
      "collisions_per_km": 0.0,
      "collisions_pedestrian_per_km": 0.0,
      "collisions_vehicle_per_km": 0.0,
      "collisions_layout_per_km": 0.0,
      "red_light_per_km": 0.0,
      "stop_infraction_per_km": 0.0,
      "outside_route_lanes_per_km": 0.0,
      "route_dev_per_km": 0.0,
      "route_timeout_per_km": 0.0,
      "vehicle_blocked_per_km": 0.0,
      "outside_route_lanes_percent": -0.0,
      "blocked_rate": 0.0,
      "collision_rate": 0.0,
      "completion_rate": 1.0,
      "compute_ms_mean": 0.5,
      "compute_ms_max": 2.0
    },
    "mpc": {
      "agent": "mpc",
      "traffic": "regular",
      "protocol": "leaderboard",
      "suite": "hand",
      "routes": 3,
      "distinct_routes": 2,
      "seeds": 2,
      "driving_score": 50.53333333333333,
      "driving_score_std": 35.553277704813034,
      "route_completion": 73.33333333333333,
      "infraction_penalty": 0.6233333333333334,
      "km_completed": 1.5,
      "km_driven": 1.5,
      "collisions_per_km": 1.3333333333333333,
      "collisions_pedestrian_per_km": 0.6666666666666666,
      "collisions_vehicle_per_km": 0.6666666666666666,
      "collisions_layout_per_km": 0.0,
      "red_light_per_km": 0.6666666666666666,
      "stop_infraction_per_km": 0.0,
      "outside_route_lanes_per_km": 0.6666666666666666,
      "route_dev_per_km": 0.0,
      "route_timeout_per_km": 0.0,
      "vehicle_blocked_per_km": 0.6666666666666666,
      "outside_route_lanes_percent": 3.3333333333333335,
      "blocked_rate": 0.3333333333333333,
      "collision_rate": 0.6666666666666666,
      "completion_rate": 0.3333333333333333,
      "compute_ms_mean": 0.5,
      "compute_ms_max": 2.0
    }
  },
  "files": 4
}"#;

    #[test]
    fn the_tables_are_those_of_earlier_versions_and_read_back() {
        let report = aggregate(&runs());
        assert_eq!(csv(&report), EARLIER_CSV);
        assert_eq!(markdown(&report), EARLIER_MD);
        assert_eq!(serde_json::to_string_pretty(&report).unwrap(), EARLIER_JSON);
        let back: MergeReport = serde_json::from_str(EARLIER_JSON).unwrap();
        assert_eq!(back, report);
    }

    #[test]
    fn the_csv_header_comes_from_the_kind_table_and_parses_back() {
        let header = csv_header();
        for kind in InfractionKind::ALL {
            let column = format!("{}_per_km", kind.key());
            assert_eq!(
                header.iter().filter(|h| **h == column).count(),
                1,
                "{column}"
            );
        }
        assert_eq!(
            header.len(),
            CSV_HEAD.len() + InfractionKind::COUNT + CSV_TAIL.len()
        );
        let mut r = runs();
        r[3].agent = "expert, \"tuned\"".into();
        let report = aggregate(&r);
        let text = csv(&report);
        let mut reader = ::csv::Reader::from_reader(text.as_bytes());
        assert_eq!(reader.headers().unwrap().iter().collect::<Vec<_>>(), header);
        let rows: Vec<::csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), report.agents.len());
        for (row, (key, a)) in rows.iter().zip(&report.agents) {
            assert_eq!((&row[0], &row[1]), (key.as_str(), a.agent.as_str()));
            for kind in InfractionKind::ALL {
                let column = header
                    .iter()
                    .position(|h| *h == format!("{}_per_km", kind.key()));
                let v: f64 = row[column.unwrap()].parse().unwrap();
                assert!(
                    (v - a.infractions_per_km[kind]).abs() < 1e-6,
                    "{key} {kind:?}"
                );
            }
        }
        assert_eq!(&rows[0][1], "expert, \"tuned\"");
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
