//! Route suites: the bundled Leaderboard 1.0 files, seeded random A* routes, or any route file.
//!
//! A suite resolves to a list of planned routes (dense waypoints, commands, targets) with the
//! maps of their towns loaded once and shared. Every route is planned before any is driven, so a
//! waypoint off the map is an error naming the file, line and waypoint before a single result
//! is written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use rayon::prelude::*;
use tarmac_map::RoadNetwork;
use tarmac_route::lb1::{self, RouteSpec, SUPPORTED_TOWNS};
use tarmac_route::{DEFAULT_MAX_LEN, DEFAULT_MIN_LEN, Route, RoutePlanner};

use crate::error::EvalError;
use crate::plan::episode_seed;

/// Bundled file of the Leaderboard 1.0 devtest routes (under the routes directory).
pub const LB1_DEVTEST_FILE: &str = "lb1_routes_devtest.xml";
/// Bundled file of the Leaderboard 1.0 training routes.
pub const LB1_TRAINING_FILE: &str = "lb1_routes_training.xml";
/// The most routes a `random-<TOWN>-<N>` suite may ask for.
pub const MAX_RANDOM_ROUTES: usize = 10_000;

/// Where the bundled maps and route files are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Assets {
    /// Directory of `<TOWN>.xodr` files.
    pub maps: PathBuf,
    /// Directory of the bundled Leaderboard route files.
    pub routes: PathBuf,
}

impl Assets {
    /// The layout of the project's `assets/` directory: `maps/` and `routes/` under `root`.
    pub fn under(root: impl AsRef<Path>) -> Assets {
        let root = root.as_ref();
        Assets {
            maps: root.join("maps"),
            routes: root.join("routes"),
        }
    }

    /// The map file of a bundled town.
    pub fn map_path(&self, town: &str) -> PathBuf {
        self.maps.join(format!("{town}.xodr"))
    }
}

/// What `--routes` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SuiteSpec {
    /// The 4 Leaderboard 1.0 devtest routes.
    Lb1Devtest,
    /// The 50 Leaderboard 1.0 training routes.
    Lb1Training,
    /// `count` random A* routes on `town` between random spawn points, 300 m – 1.5 km long.
    /// Route `i` is sampled from the seed [`episode_seed`]`(0, "random-<TOWN>/<i>")`, so the routes
    /// are fixed for a town (independent of `--seeds`, which varies the traffic) and
    /// `random-Town01-20` is the first 20 routes of `random-Town01-50`.
    Random {
        /// Canonical bundled town name.
        town: String,
        /// Number of routes.
        count: usize,
    },
    /// A Leaderboard 1.0 route file; with `id`, only that route (`FILE.xml:ID`).
    File {
        /// The file.
        path: PathBuf,
        /// One route id, if given.
        id: Option<String>,
    },
}

impl FromStr for SuiteSpec {
    type Err = EvalError;

    /// `lb1-devtest`, `lb1-training`, `random-<TOWN>-<N>`, `PATH.xml` or `PATH.xml:ID`.
    fn from_str(arg: &str) -> Result<Self, EvalError> {
        match arg {
            "lb1-devtest" => return Ok(SuiteSpec::Lb1Devtest),
            "lb1-training" => return Ok(SuiteSpec::Lb1Training),
            _ => {}
        }
        if let Some(rest) = arg.strip_prefix("random-") {
            let bad = |what: String| EvalError::BadRandomSuite {
                arg: arg.to_string(),
                what,
            };
            let (town, n) = rest
                .rsplit_once('-')
                .ok_or_else(|| bad("expected random-<TOWN>-<N>, e.g. random-Town01-20".into()))?;
            let town = SUPPORTED_TOWNS
                .iter()
                .find(|t| t.eq_ignore_ascii_case(town))
                .ok_or_else(|| {
                    bad(format!(
                        "unknown town '{town}' (known: {})",
                        SUPPORTED_TOWNS.join(", ")
                    ))
                })?;
            let count = n
                .parse::<usize>()
                .ok()
                .filter(|c| (1..=MAX_RANDOM_ROUTES).contains(c))
                .ok_or_else(|| {
                    bad(format!(
                        "'{n}' is not a route count in 1..={MAX_RANDOM_ROUTES}"
                    ))
                })?;
            return Ok(SuiteSpec::Random {
                town: town.to_string(),
                count,
            });
        }
        let whole = PathBuf::from(arg);
        if whole.is_file() {
            return Ok(SuiteSpec::File {
                path: whole,
                id: None,
            });
        }
        if let Some((file, id)) = arg.rsplit_once(':')
            && !id.is_empty()
            && Path::new(file).is_file()
        {
            return Ok(SuiteSpec::File {
                path: PathBuf::from(file),
                id: Some(id.to_string()),
            });
        }
        let hint = match std::fs::metadata(&whole) {
            Err(e) if arg.ends_with(".xml") => format!(": {e}"),
            Ok(m) if m.is_dir() => ": it is a directory".to_string(),
            _ => String::new(),
        };
        Err(EvalError::UnknownSuite {
            arg: arg.to_string(),
            hint,
        })
    }
}

impl SuiteSpec {
    /// The suite's name in results and output paths: `lb1-devtest`, `lb1-training`,
    /// `random-Town01-20`, or a route file's stem (with `-ID` for one route of it).
    pub fn name(&self) -> String {
        match self {
            SuiteSpec::Lb1Devtest => "lb1-devtest".into(),
            SuiteSpec::Lb1Training => "lb1-training".into(),
            SuiteSpec::Random { town, count } => format!("random-{town}-{count}"),
            SuiteSpec::File { path, id } => {
                let stem = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "routes".into());
                match id {
                    Some(id) => format!("{stem}-{id}"),
                    None => stem,
                }
            }
        }
    }
}

/// One route of a suite, planned.
#[derive(Debug, Clone)]
pub struct SuiteRoute {
    /// The route's id (the file's `id` attribute, or `0..N` for random suites).
    pub id: String,
    /// Its town (a bundled town name).
    pub town: String,
    /// The dense route.
    pub route: Arc<Route>,
}

/// A resolved suite: its routes in order and the maps they need.
#[derive(Debug, Clone)]
pub struct Suite {
    /// The suite's name (see [`SuiteSpec::name`]).
    pub name: String,
    /// The routes, in file (or sampling) order.
    pub routes: Vec<SuiteRoute>,
    /// One loaded map per town the routes use.
    pub maps: BTreeMap<String, Arc<RoadNetwork>>,
}

impl Suite {
    /// The key of route `i`, `SUITE/ID`: what episode seeds and messages use.
    pub fn route_key(&self, i: usize) -> String {
        format!("{}/{}", self.name, self.routes[i].id)
    }

    /// Resolves a suite: reads its route file or samples its routes, loads each town's map
    /// once, and plans every route (in parallel on the current rayon pool).
    pub fn load(spec: &SuiteSpec, assets: &Assets) -> Result<Suite, EvalError> {
        let name = spec.name();
        let specs = match spec {
            SuiteSpec::Lb1Devtest => read_file(&assets.routes.join(LB1_DEVTEST_FILE), None)?,
            SuiteSpec::Lb1Training => read_file(&assets.routes.join(LB1_TRAINING_FILE), None)?,
            SuiteSpec::File { path, id } => read_file(path, id.as_deref())?,
            SuiteSpec::Random { town, count } => {
                let net = load_map(assets, town)?;
                let planner = RoutePlanner::new(net.clone());
                let routes = (0..*count)
                    .into_par_iter()
                    .map(|i| {
                        let seed = episode_seed(0, &format!("random-{town}/{i}"));
                        planner
                            .sample_route(seed, DEFAULT_MIN_LEN, DEFAULT_MAX_LEN)
                            .map(|r| SuiteRoute {
                                id: i.to_string(),
                                town: town.clone(),
                                route: Arc::new(r),
                            })
                            .map_err(|source| EvalError::Route {
                                context: format!("{name}: route {i}"),
                                cause: Box::new(source),
                            })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                return Ok(Suite {
                    name,
                    routes,
                    maps: BTreeMap::from([(town.clone(), net)]),
                });
            }
        };
        let mut maps = BTreeMap::new();
        for s in &specs {
            if !maps.contains_key(&s.town) {
                maps.insert(s.town.clone(), load_map(assets, &s.town)?);
            }
        }
        let planners: BTreeMap<&str, RoutePlanner> = maps
            .iter()
            .map(|(t, net)| (t.as_str(), RoutePlanner::new(net.clone())))
            .collect();
        let routes = specs
            .par_iter()
            .map(|s| {
                s.plan(&planners[s.town.as_str()])
                    .map(|r| SuiteRoute {
                        id: s.id.clone(),
                        town: s.town.clone(),
                        route: Arc::new(r),
                    })
                    .map_err(|source| EvalError::Route {
                        context: format!("{name}: route {}", s.id),
                        cause: Box::new(source),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Suite { name, routes, maps })
    }
}

fn read_file(path: &Path, id: Option<&str>) -> Result<Vec<RouteSpec>, EvalError> {
    let file = path.display().to_string();
    let specs = lb1::load_routes(path).map_err(|source| EvalError::Route {
        context: "reading routes".into(),
        cause: Box::new(source),
    })?;
    if specs.is_empty() {
        return Err(EvalError::NoRoutes { file });
    }
    match id {
        None => Ok(specs),
        Some(id) => match specs.iter().find(|s| s.id == id) {
            Some(s) => Ok(vec![s.clone()]),
            None => Err(EvalError::RouteNotFound {
                file,
                id: id.into(),
                available: specs.iter().map(|s| s.id.clone()).collect(),
            }),
        },
    }
}

fn load_map(assets: &Assets, town: &str) -> Result<Arc<RoadNetwork>, EvalError> {
    let path = assets.map_path(town);
    RoadNetwork::from_file(&path)
        .map(Arc::new)
        .map_err(|source| EvalError::Map {
            town: town.into(),
            path,
            cause: Box::new(source),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suite_names_parse() {
        assert_eq!(
            "lb1-devtest".parse::<SuiteSpec>().unwrap(),
            SuiteSpec::Lb1Devtest
        );
        assert_eq!(
            "random-town01-20".parse::<SuiteSpec>().unwrap(),
            SuiteSpec::Random {
                town: "Town01".into(),
                count: 20
            }
        );
        assert_eq!(
            "random-Town10HD-3".parse::<SuiteSpec>().unwrap().name(),
            "random-Town10HD-3"
        );
        for (arg, needle) in [
            ("random-Town99-3", "unknown town"),
            ("random-Town01-0", "route count"),
            ("random-Town01", "expected random-<TOWN>-<N>"),
            ("nope.xml", "neither a suite"),
            ("lb1-devtset", "neither a suite"),
        ] {
            let e = arg.parse::<SuiteSpec>().unwrap_err().to_string();
            assert!(e.contains(needle), "{arg}: {e}");
        }
    }

    #[test]
    fn files_with_an_id_parse() {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/routes/lb1_routes_devtest.xml"
        );
        let spec: SuiteSpec = format!("{file}:3").parse().unwrap();
        assert_eq!(
            spec,
            SuiteSpec::File {
                path: file.into(),
                id: Some("3".into())
            }
        );
        assert_eq!(spec.name(), "lb1_routes_devtest-3");
        let e = read_file(Path::new(file), Some("99"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no route with id '99'") && e.contains("0, 1"),
            "{e}"
        );
    }
}
