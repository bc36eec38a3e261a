//! The result of one route × seed (one JSON file), and atomic file output.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tarmac_sim::scenario::TrafficLevel;
use tarmac_sim::scoring::{Infraction, InfractionsPerKm, RouteEnd};

use crate::error::EvalError;

/// The directory under an output directory that holds the per-route result files.
pub const RUNS_DIR: &str = "runs";

/// How a trial ends on a collision.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// CARLA Leaderboard 1.0: collisions are penalised and the route goes on.
    #[default]
    Leaderboard,
    /// The thesis's protocol: the trial halts at the first collision (scored as Leaderboard 1.0
    /// scores what was driven up to then).
    HaltOnCollision,
}

impl Protocol {
    /// A short tag for paths and table keys: `""` for the Leaderboard protocol, `"halt"` else.
    pub fn tag(self) -> &'static str {
        match self {
            Protocol::Leaderboard => "",
            Protocol::HaltOnCollision => "halt",
        }
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Route completed (RC > 99 % and within 10 m of the end).
    Completed,
    /// 30 m or more from the route.
    Deviated,
    /// Below 0.1 m/s for more than 180 s.
    Blocked,
    /// Past the time budget `0.8 s/m · length + 5 s`.
    TimedOut,
    /// The first collision, under [`Protocol::HaltOnCollision`].
    Collision,
}

impl From<RouteEnd> for EndReason {
    fn from(e: RouteEnd) -> Self {
        match e {
            RouteEnd::Completed => EndReason::Completed,
            RouteEnd::Deviated => EndReason::Deviated,
            RouteEnd::Blocked => EndReason::Blocked,
            RouteEnd::TimedOut => EndReason::TimedOut,
        }
    }
}

/// One route × seed: the Leaderboard 1.0 scores, every infraction, and what identifies the run.
/// This is the JSON of each result file (SPEC §9 keys first).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteResult {
    /// Route completion, 0–100.
    pub route_completion: f64,
    /// Infraction penalty, 0–1.
    pub infraction_penalty: f64,
    /// Driving score = RC · IS, 0–100.
    pub driving_score: f64,
    /// Every infraction with time, place and other actor (Leaderboard 1.0 kinds, including the
    /// route-ending `route_dev`, `route_timeout`, `vehicle_blocked` and the one
    /// `outside_route_lanes` summary event with its percentage).
    pub infractions: Vec<Infraction>,
    /// Whether the ego collided with anything.
    pub collided: bool,
    /// Whether the route ended because the ego was blocked.
    pub blocked: bool,
    /// Distance the ego drove, m.
    pub distance_m: f64,
    /// Simulation steps run.
    pub steps: u64,
    /// Why the episode ended.
    pub end: EndReason,
    /// The route's length, m.
    pub route_length_m: f64,
    /// Simulated time at the end, s.
    pub sim_time_s: f64,
    /// Infractions per completed km (Leaderboard 1.0's per-route statistic).
    pub infractions_per_km: InfractionsPerKm,
    /// Steps whose control the simulator had to repair (NaN or out of range).
    pub control_warnings: u64,
    /// Hash of the final world state (hex): equal hashes mean bit-identical episodes.
    pub state_hash: String,
    /// Mean wall time of the agent's control computation per step, ms.
    pub compute_ms_mean: f64,
    /// Largest wall time of one control computation, ms.
    pub compute_ms_max: f64,
    /// Wall time of the whole episode (world construction included), s.
    pub wall_s: f64,
    /// The agent's name.
    pub agent: String,
    /// Traffic density.
    pub traffic: TrafficLevel,
    /// Collision protocol.
    pub protocol: Protocol,
    /// Suite name.
    pub suite: String,
    /// Route id within the suite.
    pub route_id: String,
    /// The route's town.
    pub town: String,
    /// The global seed (from `--seeds`).
    pub seed: u64,
    /// The world's seed, derived from `seed` and `SUITE/ROUTE_ID` ([`crate::episode_seed`]).
    pub episode_seed: u64,
    /// The tarmac version that produced the result.
    pub tarmac_version: String,
}

impl RouteResult {
    /// Reads a result file and checks it, so a hand-edited, damaged or misplaced file is
    /// [`EvalError::BadResult`] rather than a finished task: it must parse, its scores must be in
    /// range (RC 0–100, IP 0–1, DS = RC · IP), and what it says it is (agent, traffic, protocol,
    /// suite, route, seed) must be what its place in the output directory says ([`result_path`]).
    pub fn read(path: &Path) -> Result<RouteResult, EvalError> {
        let bad = |what: String| EvalError::BadResult {
            path: path.to_path_buf(),
            what,
        };
        let text = tarmac_fs::read_text(path).map_err(|e| EvalError::io("cannot read", path, e))?;
        let result: RouteResult = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        result.check(path).map_err(bad)?;
        Ok(result)
    }

    /// The checks of [`RouteResult::read`]: a message naming the field, or `Ok`.
    fn check(&self, path: &Path) -> Result<(), String> {
        let ranges = [
            ("route_completion", self.route_completion, 0.0, 100.0),
            ("infraction_penalty", self.infraction_penalty, 0.0, 1.0),
            ("driving_score", self.driving_score, 0.0, 100.0),
            ("distance_m", self.distance_m, 0.0, f64::MAX),
            ("route_length_m", self.route_length_m, 0.0, f64::MAX),
            ("sim_time_s", self.sim_time_s, 0.0, f64::MAX),
        ];
        for (field, v, lo, hi) in ranges {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!(
                    "`{field}` is {v}, expected a number in [{lo}, {hi}]"
                ));
            }
        }
        let ds = self.route_completion * self.infraction_penalty;
        if (self.driving_score - ds).abs() > 1e-6 {
            return Err(format!(
                "`driving_score` is {}, but route_completion × infraction_penalty is {ds}",
                self.driving_score
            ));
        }
        let expected = result_path(
            Path::new(""),
            &self.agent,
            self.traffic,
            self.protocol,
            &self.suite,
            &self.route_id,
            self.seed,
        );
        if !path.ends_with(&expected) {
            return Err(format!(
                "it says it is agent `{}`, {} traffic{}, suite `{}`, route `{}`, seed {}, which \
                 belongs at {}, not here",
                self.agent,
                traffic_name(self.traffic),
                match self.protocol {
                    Protocol::Leaderboard => "",
                    Protocol::HaltOnCollision => ", halt on collision",
                },
                self.suite,
                self.route_id,
                self.seed,
                expected.display()
            ));
        }
        Ok(())
    }

    /// The same result with the wall-clock fields zeroed: what two runs of one task agree on
    /// bit for bit (the simulation is deterministic, the clock is not).
    pub fn without_timing(&self) -> RouteResult {
        RouteResult {
            compute_ms_mean: 0.0,
            compute_ms_max: 0.0,
            wall_s: 0.0,
            ..self.clone()
        }
    }
}

/// Keeps `[A-Za-z0-9._-]` and replaces every other character by `_`, so agent, suite and route
/// names make safe single path components (a leading `.` becomes `_` too).
pub fn path_component(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with('.') {
        s.replace_range(0..0, "_");
    }
    s
}

/// The traffic level's name (`empty`, `regular`, `dense`).
pub fn traffic_name(t: TrafficLevel) -> &'static str {
    match t {
        TrafficLevel::Empty => "empty",
        TrafficLevel::Regular => "regular",
        TrafficLevel::Dense => "dense",
    }
}

/// Where a result lives:
/// `OUT/runs/AGENT/TRAFFIC[-halt]/SUITE/ROUTE_ID-seedSEED.json`.
pub fn result_path(
    out: &Path,
    agent: &str,
    traffic: TrafficLevel,
    protocol: Protocol,
    suite: &str,
    route_id: &str,
    seed: u64,
) -> PathBuf {
    let mut level = traffic_name(traffic).to_string();
    if !protocol.tag().is_empty() {
        level = format!("{level}-{}", protocol.tag());
    }
    out.join(RUNS_DIR)
        .join(path_component(agent))
        .join(level)
        .join(path_component(suite))
        .join(format!("{}-seed{seed}.json", path_component(route_id)))
}

/// Writes `bytes` to `path` atomically (see [`tarmac_fs::AtomicFile`]): into a temporary file
/// beside it (`.NAME.tmp.PID.N`), flushed to disk, then renamed over `path`. A crash leaves either
/// the old file or the new one, never a torn one; readers skip the dot-files.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    tarmac_fs::write_atomic(path, bytes).map_err(|e| EvalError::io("cannot write", path, e))
}

/// Writes `value` as pretty JSON (with a final newline) to `path`, atomically.
pub fn write_json_atomic(path: &Path, value: &impl Serialize) -> Result<(), EvalError> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| {
        EvalError::io(
            "cannot serialise",
            path,
            std::io::Error::other(e.to_string()),
        )
    })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::fs;
    use tarmac_sim::scoring::{InfractionKind, score_route};

    /// A hand-made result: `rc` completion, these infractions, a route of `length` m.
    pub(crate) fn result(
        agent: &str,
        route_id: &str,
        seed: u64,
        rc: f64,
        infractions: Vec<Infraction>,
        length: f64,
        end: EndReason,
    ) -> RouteResult {
        let s = score_route(rc, end == EndReason::Completed, &infractions, length);
        RouteResult {
            route_completion: s.route_completion,
            infraction_penalty: s.infraction_penalty,
            driving_score: s.driving_score,
            collided: infractions.iter().any(|i| i.kind.is_collision()),
            blocked: end == EndReason::Blocked,
            infractions,
            distance_m: rc / 100.0 * length,
            steps: 100,
            end,
            route_length_m: length,
            sim_time_s: 5.0,
            infractions_per_km: s.infractions_per_km,
            control_warnings: 0,
            state_hash: format!("{:016x}", seed),
            compute_ms_mean: 0.5,
            compute_ms_max: 2.0,
            wall_s: 0.1,
            agent: agent.into(),
            traffic: TrafficLevel::Regular,
            protocol: Protocol::Leaderboard,
            suite: "hand".into(),
            route_id: route_id.into(),
            town: "Town01".into(),
            seed,
            episode_seed: crate::episode_seed(seed, route_id),
            tarmac_version: "test".into(),
        }
    }

    #[test]
    fn result_json_has_the_spec_keys_and_round_trips() {
        let r = result(
            "expert",
            "3",
            1,
            80.0,
            vec![Infraction::new(InfractionKind::RedLight, 2.0, 1.0, 2.0)],
            500.0,
            EndReason::TimedOut,
        );
        let v = serde_json::to_value(&r).unwrap();
        for key in [
            "route_completion",
            "infraction_penalty",
            "driving_score",
            "infractions",
            "collided",
            "blocked",
            "distance_m",
            "steps",
            "compute_ms_mean",
            "compute_ms_max",
            "agent",
            "traffic",
            "seed",
            "route_id",
            "town",
        ] {
            assert!(v.get(key).is_some(), "missing {key}");
        }
        assert_eq!(v["infractions"][0]["kind"], "red_light");
        assert_eq!(v["traffic"], "regular");
        assert_eq!(v["end"], "timed_out");
        let back: RouteResult = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
    }

    /// A result file as written when `infractions_per_km` was a struct with one field per kind.
    const EARLIER_RESULT: &str = r#"{
  "route_completion": 40.0,
  "infraction_penalty": 0.45,
  "driving_score": 18.0,
  "infractions": [
    {
      "kind": "collisions_pedestrian",
      "t": 1.0,
      "x": 0.0,
      "y": 0.0
    },
    {
      "kind": "vehicle_blocked",
      "t": 1.0,
      "x": 0.0,
      "y": 0.0
    },
    {
      "kind": "outside_route_lanes",
      "t": 1.0,
      "x": 0.0,
      "y": 0.0,
      "percentage": 10.0
    }
  ],
  "collided": true,
  "blocked": true,
  "distance_m": 200.0,
  "steps": 100,
  "end": "blocked",
  "route_length_m": 500.0,
  "sim_time_s": 5.0,
  "infractions_per_km": {
    "collisions_pedestrian": 5.0,
    "collisions_vehicle": 0.0,
    "collisions_layout": 0.0,
    "red_light": 0.0,
    "stop_infraction": 0.0,
    "outside_route_lanes": 5.0,
    "route_dev": 0.0,
    "route_timeout": 0.0,
    "vehicle_blocked": 5.0
  },
  "control_warnings": 0,
  "state_hash": "0000000000000001",
  "compute_ms_mean": 0.5,
  "compute_ms_max": 2.0,
  "wall_s": 0.1,
  "agent": "mpc",
  "traffic": "regular",
  "protocol": "leaderboard",
  "suite": "hand",
  "route_id": "0",
  "town": "Town01",
  "seed": 1,
  "episode_seed": 3281037029436261577,
  "tarmac_version": "test"
}
"#;

    #[test]
    fn result_files_of_earlier_versions_are_read_and_written_alike() {
        let r = result(
            "mpc",
            "0",
            1,
            40.0,
            [
                InfractionKind::CollisionsPedestrian,
                InfractionKind::VehicleBlocked,
            ]
            .map(|k| Infraction::new(k, 1.0, 0.0, 0.0))
            .into_iter()
            .chain([Infraction {
                percentage: Some(10.0),
                ..Infraction::new(InfractionKind::OutsideRouteLanes, 1.0, 0.0, 0.0)
            }])
            .collect(),
            500.0,
            EndReason::Blocked,
        );
        let dir = std::env::temp_dir().join(format!("tarmac-eval-earlier-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let path = result_path(
            &dir,
            &r.agent,
            r.traffic,
            r.protocol,
            &r.suite,
            &r.route_id,
            1,
        );
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(&path, EARLIER_RESULT).unwrap();
        let read = RouteResult::read(&path).unwrap();
        assert_eq!(read, r);
        assert_eq!(read.infractions_per_km[InfractionKind::VehicleBlocked], 5.0);
        write_json_atomic(&path, &read).unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), EARLIER_RESULT);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn paths_are_safe_and_atomic_writes_leave_no_temp_files() {
        assert_eq!(path_component("a/b c"), "a_b_c");
        assert_eq!(path_component("..x"), "_..x");
        assert_eq!(path_component(""), "_");
        let out = Path::new("/o");
        assert_eq!(
            result_path(
                out,
                "mpc",
                TrafficLevel::Dense,
                Protocol::HaltOnCollision,
                "lb1-devtest",
                "2",
                7
            ),
            Path::new("/o/runs/mpc/dense-halt/lb1-devtest/2-seed7.json")
        );
        let dir = std::env::temp_dir().join(format!("tarmac-eval-atomic-{}", std::process::id()));
        let path = dir.join("x/y.json");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(fs::read_to_string(&path).unwrap(), "two");
        let names: Vec<_> = fs::read_dir(dir.join("x"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("y.json")]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn results_out_of_range_or_out_of_place_are_refused() {
        let dir = std::env::temp_dir().join(format!("tarmac-eval-check-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let good = result("expert", "0", 0, 100.0, vec![], 500.0, EndReason::Completed);
        let at = |r: &RouteResult| {
            result_path(
                &dir,
                &r.agent,
                r.traffic,
                r.protocol,
                &r.suite,
                &r.route_id,
                r.seed,
            )
        };
        let expert_path = at(&good);
        write_json_atomic(&expert_path, &good).unwrap();
        assert_eq!(RouteResult::read(&expert_path).unwrap(), good);
        let cases = [
            (
                RouteResult {
                    driving_score: 250.0,
                    ..good.clone()
                },
                "`driving_score` is 250",
            ),
            (
                RouteResult {
                    route_completion: -5.0,
                    driving_score: -5.0,
                    ..good.clone()
                },
                "`route_completion` is -5",
            ),
            (
                RouteResult {
                    driving_score: 40.0,
                    ..good.clone()
                },
                "route_completion × infraction_penalty is 100",
            ),
            // Another agent's result stored at the expert's path.
            (
                RouteResult {
                    agent: "mpc".into(),
                    seed: 99,
                    ..good.clone()
                },
                "agent `mpc`",
            ),
        ];
        for (r, needle) in cases {
            write_json_atomic(&expert_path, &r).unwrap();
            let e = RouteResult::read(&expert_path).unwrap_err().to_string();
            assert!(e.contains(needle), "{e} should say {needle}");
            assert!(e.contains(expert_path.to_str().unwrap()), "{e}");
        }
        fs::remove_dir_all(&dir).unwrap();
    }
}
