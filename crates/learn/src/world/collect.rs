//! World-model data collection (thesis §4.2.2): the simulator's expert drives seeded random routes
//! in traffic while every 20 Hz frame is rendered with all 12 BEV channels and stored with the ego
//! state, the expert's action, the governing light, the radar, the planner agents' route target and
//! a turning flag ([`super::data`]).
//!
//! **Balance.** The thesis's model failed in turns because its data held too few of them. Two
//! honest measures raise the share of turning frames, both recorded in the manifest:
//!
//! 1. *Turn-rich routes*: each drive samples [`WorldCollectConfig::route_candidates`] random routes
//!    and keeps the one with the largest heading change per metre over the stretch the drive can
//!    cover (its step budget at the expert's cruising speed).
//! 2. *Cut straight stretches*: after the drive, only the frames within
//!    [`WorldCollectConfig::straight_keep`] frames of a turning frame are kept (the approach to and
//!    the exit from every turn); the rest of a long straight run is cut out, which splits the
//!    drive into contiguous pieces. Each piece is its own episode in
//!    the manifest (with its drive and first step), so no window spans a cut; pieces shorter than
//!    [`WorldCollectConfig::min_episode`] are dropped.
//!
//! Drives are independent and seeded by [`crate::collect::episode_seed`]`(seed, i)`, so they run in
//! parallel and the dataset is the same for every thread count; towns are used round-robin. A
//! drive ends at its step budget, at the end of its route (reached, blocked, timed out, off route)
//! or at the ego's first collision.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tarmac_bev::BevConfig;
use tarmac_drive::{DriveRules, SimView};
use tarmac_geom::wrap_angle;
use tarmac_route::{Route, RoutePlanner};
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::expert::{EXPERT_SPEED, Expert};
use tarmac_sim::lights::LightState;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{RouteSpec, Scenario, TrafficLevel};
use tarmac_sim::scoring::InfractionKind;
use tarmac_sim::world::World;
use tarmac_sim::{Control, DT};

use super::data::{
    FrameSpec, LIGHT_LOOKAHEAD_M, RADAR_BEAMS, RATE_HZ, TURN_YAW_RATE, WORLD_FORMAT, WorldEpisode,
    WorldEpisodeEntry, WorldManifest, YAW_RATE_HALF_SPAN, pack_dense, packed_len, turning_share,
};
use crate::collect::episode_seed;
use crate::data::{MANIFEST_FILE, assign_splits};
use crate::error::{LearnError, Result};

/// A town ready for collection: its lanes (shared by every world on it) and route planner.
pub struct TownMap {
    /// The name recorded in the manifest.
    pub name: String,
    /// The simulator's road view.
    pub roads: Arc<Roads>,
    /// The route planner.
    pub planner: RoutePlanner,
}

impl TownMap {
    /// Loads the OpenDRIVE map at `xodr`, named `name` in the manifest.
    pub fn load(name: &str, xodr: &Path) -> Result<Self> {
        let net = tarmac_map::RoadNetwork::from_file(xodr).map_err(|e| LearnError::Truth {
            town: name.to_string(),
            message: format!("{}: {e}", xodr.display()),
        })?;
        let net = Arc::new(net);
        Ok(Self {
            name: name.to_string(),
            roads: Arc::new(Roads::new(Arc::clone(&net))),
            planner: RoutePlanner::new(net),
        })
    }
}

/// Settings of a world-model collection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldCollectConfig {
    /// Number of drives (each may give several episodes, see the module docs).
    pub episodes: usize,
    /// Collection seed.
    pub seed: u64,
    /// Frame height and width (pixels); the frame covers 38.4 m (`BevConfig::full_at`).
    pub size: usize,
    /// Step budget of one drive (20 Hz; 600 = 30 s).
    pub steps: usize,
    /// Traffic level.
    pub traffic: TrafficLevel,
    /// Random routes sampled per drive; the most turning one is driven.
    pub route_candidates: usize,
    /// Shortest sampled route (m).
    pub min_route_m: f64,
    /// Longest sampled route (m).
    pub max_route_m: f64,
    /// Straight frames kept before and after every turn: frames farther than this from any
    /// turning frame are cut (`None`: no cutting).
    pub straight_keep: Option<usize>,
    /// Shortest episode kept after cutting (frames).
    pub min_episode: usize,
    /// Worker threads (0: all available cores). Does not change the result.
    pub threads: usize,
}

impl Default for WorldCollectConfig {
    fn default() -> Self {
        Self {
            episodes: 120,
            seed: 0,
            size: 64,
            steps: 600,
            traffic: TrafficLevel::Regular,
            route_candidates: 8,
            min_route_m: 100.0,
            max_route_m: 600.0,
            straight_keep: Some(80),
            min_episode: 60,
            threads: 0,
        }
    }
}

impl WorldCollectConfig {
    /// Checks the counts against [`crate::limits`] and the route lengths against their ranges,
    /// naming the field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        use crate::limits::*;
        if self.episodes == 0 || self.steps == 0 || self.route_candidates == 0 {
            return Err("`episodes`, `steps` and `route_candidates` must be positive".into());
        }
        at_most("episodes", self.episodes, MAX_EPISODES)?;
        at_most("steps", self.steps, MAX_EPISODE_STEPS)?;
        at_most("threads", self.threads, MAX_THREADS)?;
        at_most(
            "route_candidates",
            self.route_candidates,
            MAX_ROUTE_CANDIDATES,
        )?;
        at_most("size", self.size, MAX_FRAME_SIZE)?;
        if !(self.min_route_m.is_finite()
            && self.min_route_m > 0.0
            && self.max_route_m.is_finite()
            && self.max_route_m >= self.min_route_m)
        {
            return Err(format!(
                "route lengths {}..{} m must be positive, finite and in order",
                self.min_route_m, self.max_route_m
            ));
        }
        Ok(())
    }
}

/// One recorded drive before cutting.
struct Drive {
    town: String,
    seed: u64,
    shape: [usize; 3],
    frames: Vec<Vec<u8>>,
    ego: Vec<[f64; 4]>,
    actions: Vec<[f64; 2]>,
    light: Vec<u8>,
    radar: Vec<[f32; RADAR_BEAMS]>,
    target: Vec<[f64; 4]>,
    turning: Vec<bool>,
    collided: bool,
    route_turn_per_km: f64,
}

/// Heading change (rad) per km of `route` over its first `reach_m` metres.
pub fn route_turning_per_km(route: &Route, reach_m: f64) -> f64 {
    let mut turn = 0.0;
    let mut last = 0.0;
    for pair in route.points.windows(2) {
        if pair[1].dist > reach_m {
            break;
        }
        turn += wrap_angle(pair[1].yaw - pair[0].yaw).abs();
        last = pair[1].dist;
    }
    if last > 0.0 {
        turn / last * 1000.0
    } else {
        0.0
    }
}

/// Turning flags from the yaws of a drive: `|yaw rate| ≥ TURN_YAW_RATE`, the yaw rate a central
/// difference over ±[`YAW_RATE_HALF_SPAN`] frames (one-sided at the ends).
pub fn turning_flags(yaws: &[f64], dt: f64) -> Vec<bool> {
    let n = yaws.len();
    (0..n)
        .map(|t| {
            let (lo, hi) = (
                t.saturating_sub(YAW_RATE_HALF_SPAN),
                (t + YAW_RATE_HALF_SPAN).min(n.saturating_sub(1)),
            );
            hi > lo
                && (wrap_angle(yaws[hi] - yaws[lo]) / ((hi - lo) as f64 * dt)).abs()
                    >= TURN_YAW_RATE
        })
        .collect()
}

/// The pieces `[start, end)` of a drive with turning flags `turning` that are kept: the frames
/// at most `keep` frames from a turning frame (so a straight run keeps `keep` frames on each side
/// that borders a turn, and a drive without any turn keeps nothing); `None` keeps everything.
/// Pieces shorter than `min_len` are dropped.
pub fn keep_pieces(turning: &[bool], keep: Option<usize>, min_len: usize) -> Vec<(usize, usize)> {
    let n = turning.len();
    let mut kept = vec![keep.is_none(); n];
    if let Some(keep) = keep {
        for t in (0..n).filter(|&t| turning[t]) {
            kept[t.saturating_sub(keep)..(t + keep + 1).min(n)].fill(true);
        }
    }
    let mut pieces = Vec::new();
    let mut t = 0;
    while t < n {
        if !kept[t] {
            t += 1;
            continue;
        }
        let start = t;
        while t < n && kept[t] {
            t += 1;
        }
        if t - start >= min_len.max(1) {
            pieces.push((start, t));
        }
    }
    pieces
}

/// Light code of the ego's lane: the light of the first junction lane of the route within
/// [`LIGHT_LOOKAHEAD_M`] ahead of the ego's progress (0 none, 1 green, 2 yellow, 3 red).
fn governing_light(world: &World) -> u8 {
    let (Some(route), Some(monitor)) = (world.route(), world.monitor()) else {
        return 0;
    };
    let here = monitor.progress().1;
    let roads = world.roads();
    let first = route.points.partition_point(|p| p.dist < here - 1.0);
    for p in &route.points[first..] {
        if p.dist > here + LIGHT_LOOKAHEAD_M {
            break;
        }
        let Some(lane) = roads.index_of(p.lane) else {
            continue;
        };
        if roads.lanes[lane as usize].junction.is_some() {
            return match world.lane_light(lane) {
                None => 0,
                Some(LightState::Green) => 1,
                Some(LightState::Yellow) => 2,
                Some(LightState::Red) => 3,
            };
        }
    }
    0
}

/// The model action `(acc, steer)` of a control (thesis eq. 4.11): `acc = throttle`, or `−brake`.
fn model_action(c: Control) -> [f64; 2] {
    let acc = if c.throttle > 0.0 {
        c.throttle
    } else {
        -c.brake
    };
    [acc.clamp(-1.0, 1.0), c.steer.clamp(-1.0, 1.0)]
}

fn is_collision(kind: InfractionKind) -> bool {
    matches!(
        kind,
        InfractionKind::CollisionsPedestrian
            | InfractionKind::CollisionsVehicle
            | InfractionKind::CollisionsLayout
    )
}

fn truth_err(town: &str, message: String) -> LearnError {
    LearnError::Truth {
        town: town.to_string(),
        message,
    }
}

/// Drives one seeded drive on `town` and records it.
fn drive(town: &TownMap, config: &WorldCollectConfig, seed: u64) -> Result<Drive> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let reach = config.steps as f64 * DT * EXPERT_SPEED;
    let mut best: Option<(f64, Route)> = None;
    let mut last_err = String::new();
    for _ in 0..config.route_candidates.max(1) {
        let route_seed: u64 = rng.random();
        match town
            .planner
            .sample_route(route_seed, config.min_route_m, config.max_route_m)
        {
            Ok(route) => {
                let score = route_turning_per_km(&route, reach);
                if best.as_ref().is_none_or(|(s, _)| score > *s) {
                    best = Some((score, route));
                }
            }
            Err(e) => last_err = e.to_string(),
        }
    }
    let Some((route_turn_per_km, route)) = best else {
        return Err(truth_err(
            &town.name,
            format!("no route could be sampled: {last_err}"),
        ));
    };
    let scenario = Scenario {
        traffic: config.traffic,
        route: RouteSpec::Random {
            min_length_m: config.min_route_m,
            max_length_m: config.max_route_m,
        },
        ..Scenario::default()
    };
    let world_seed: u64 = rng.random();
    let mut world = World::new(Arc::clone(&town.roads), &scenario, world_seed, Some(route))
        .map_err(|e| truth_err(&town.name, e.to_string()))?;
    let bev = BevConfig::full_at(config.size).map_err(|e| truth_err(&town.name, e.to_string()))?;
    let (c, h, w) = (bev.num_channels(), bev.height, bev.width);
    let mut view =
        SimView::new(&town.roads, bev).map_err(|e| truth_err(&town.name, e.to_string()))?;
    let mut expert = Expert::new();
    // The drivers' target rule, recorded for the policy network (issue #9).
    let rules = DriveRules::default();
    let mut dense = vec![0u8; c * h * w];
    let mut rec = Drive {
        town: town.name.clone(),
        seed,
        shape: [c, h, w],
        frames: Vec::new(),
        ego: Vec::new(),
        actions: Vec::new(),
        light: Vec::new(),
        radar: Vec::new(),
        target: Vec::new(),
        turning: Vec::new(),
        collided: false,
        route_turn_per_km,
    };
    for _ in 0..config.steps {
        let Some(obs) = Observation::of(&world) else {
            break;
        };
        let Some((target, v_des)) = rules.target_of(&obs) else {
            break;
        };
        if !view
            .render_frame(&world, None)
            .map_err(|e| truth_err(&town.name, e.to_string()))?
        {
            break;
        }
        view.frame().write_dense_u8(&mut dense);
        rec.frames.push(pack_dense(&dense, c, h, w));
        rec.ego.push([obs.ego.x, obs.ego.y, obs.ego.yaw, obs.ego.v]);
        rec.light.push(governing_light(&world));
        rec.radar.push(obs.radar.map(|r| r as f32));
        rec.target.push([target[0], target[1], target[2], v_des]);
        let (control, _) = expert.act(&obs).sanitized();
        rec.actions.push(model_action(control));
        let result = world.step(control);
        if result.events.iter().any(|e| is_collision(e.kind)) {
            rec.collided = true;
            break;
        }
        if result.route_end.is_some() {
            break;
        }
    }
    let yaws: Vec<f64> = rec.ego.iter().map(|e| e[2]).collect();
    rec.turning = turning_flags(&yaws, DT);
    Ok(rec)
}

impl Drive {
    /// Frames `[a, b)` as an episode.
    fn piece(&self, a: usize, b: usize) -> Result<WorldEpisode> {
        let n = b - a;
        let [c, h, w] = self.shape;
        let mut frames = Vec::with_capacity(n * c * packed_len(h, w));
        for f in &self.frames[a..b] {
            frames.extend_from_slice(f);
        }
        WorldEpisode::from_packed(
            [n, c, h, w],
            frames,
            Array2::from_shape_fn((n, 4), |(i, j)| self.ego[a + i][j]),
            Array2::from_shape_fn((n, 2), |(i, j)| self.actions[a + i][j]),
            self.light[a..b].to_vec(),
            self.turning[a..b].to_vec(),
            Array2::from_shape_fn((n, RADAR_BEAMS), |(i, j)| self.radar[a + i][j]),
        )?
        .with_target(Array2::from_shape_fn((n, 4), |(i, j)| {
            self.target[a + i][j]
        }))
    }
}

/// Statistics of one drive, for the manifest's record.
#[derive(Debug, Clone, Serialize)]
struct DriveRecord {
    town: String,
    seed: u64,
    steps: usize,
    turning_steps: usize,
    kept_frames: usize,
    episodes: usize,
    collided: bool,
    route_turn_rad_per_km: f64,
}

/// Collects `config.episodes` drives on `towns` (round-robin) into `out`: `episode_NNNN.npz` per
/// kept piece and `manifest.json`, all written atomically, the manifest last; `progress(done,
/// total)` is called after each drive is written. Refuses a directory that already holds a
/// dataset.
pub fn collect_world(
    towns: &[TownMap],
    config: &WorldCollectConfig,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<WorldManifest> {
    config.validate().map_err(|message| LearnError::Config {
        path: out.to_path_buf(),
        message,
    })?;
    if towns.is_empty() {
        return Err(LearnError::Dataset {
            path: out.to_path_buf(),
            message: "no towns to collect on".into(),
        });
    }
    if out.join(MANIFEST_FILE).exists() {
        return Err(LearnError::WouldOverwrite {
            path: out.to_path_buf(),
            message: "already holds a dataset (manifest.json); choose another output directory"
                .into(),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| LearnError::io(out, e))?;
    let bev = BevConfig::full_at(config.size).map_err(|e| LearnError::Dataset {
        path: out.to_path_buf(),
        message: format!("frame size {}: {e}", config.size),
    })?;
    let splits = assign_splits(config.episodes, config.seed);
    let threads = match config.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .min(config.episodes.max(1));

    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let mut entries: Vec<WorldEpisodeEntry> = Vec::new();
    let mut records: Vec<DriveRecord> = Vec::new();
    let mut failure: Option<LearnError> = None;
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel::<(usize, Result<Drive>)>();
        for _ in 0..threads {
            let tx = tx.clone();
            let (next, stop) = (&next, &stop);
            scope.spawn(move || {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= config.episodes {
                        break;
                    }
                    let town = &towns[i % towns.len()];
                    let result = drive(town, config, episode_seed(config.seed, i));
                    if tx.send((i, result)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        // Write drives in order as they arrive, so file numbers do not depend on timing.
        let mut pending: BTreeMap<usize, Result<Drive>> = BTreeMap::new();
        let mut written = 0;
        for (i, result) in rx {
            pending.insert(i, result);
            while let Some(result) = pending.remove(&written) {
                let done = result.and_then(|d| {
                    write_drive(
                        &d,
                        written,
                        splits[written],
                        config,
                        out,
                        &mut entries,
                        &mut records,
                    )
                });
                if let Err(e) = done {
                    failure = Some(e);
                    stop.store(true, Ordering::Relaxed);
                    return;
                }
                written += 1;
                progress(written, config.episodes);
            }
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let frames: usize = entries.iter().map(|e| e.frames).sum();
    let turning: usize = entries.iter().map(|e| e.turning_frames).sum();
    let steps: usize = records.iter().map(|r| r.steps).sum();
    let turning_steps: usize = records.iter().map(|r| r.turning_steps).sum();
    let manifest = WorldManifest {
        format: WORLD_FORMAT.into(),
        channel_table: crate::channels::current_channel_table(),
        seed: config.seed,
        towns: towns.iter().map(|t| t.name.clone()).collect(),
        traffic: serde_json::to_value(config.traffic)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
        steps_per_episode: config.steps,
        frame: FrameSpec {
            height: bev.height,
            width: bev.width,
            meters_per_pixel: bev.meters_per_pixel,
            channels: bev.channels.iter().map(|c| c.name().to_string()).collect(),
            rate_hz: RATE_HZ,
        },
        turn_yaw_rate: TURN_YAW_RATE,
        collection: serde_json::json!({
            "method": "expert on the most turning of several random routes; straight runs cut",
            "settings": config,
            "simulated_steps": steps,
            "simulated_turning_share": turning_share(turning_steps, steps),
            "drives": records,
        }),
        episodes: entries,
        frames,
        turning_frames: turning,
        turning_share: turning_share(turning, frames),
    };
    manifest.write(out)?;
    Ok(manifest)
}

/// Cuts drive `index` into pieces, writes them, and records their manifest entries.
fn write_drive(
    d: &Drive,
    index: usize,
    split: crate::data::Split,
    config: &WorldCollectConfig,
    out: &Path,
    entries: &mut Vec<WorldEpisodeEntry>,
    records: &mut Vec<DriveRecord>,
) -> Result<()> {
    let pieces = keep_pieces(&d.turning, config.straight_keep, config.min_episode);
    let mut kept = 0;
    for &(a, b) in &pieces {
        let ep = d.piece(a, b)?;
        let file = format!("episode_{:04}.npz", entries.len());
        ep.write_npz(&out.join(&file))?;
        kept += ep.len();
        entries.push(WorldEpisodeEntry {
            file,
            seed: d.seed,
            town: d.town.clone(),
            split,
            frames: ep.len(),
            turning_frames: ep.turning_frames(),
            drive: index,
            start: a,
        });
    }
    records.push(DriveRecord {
        town: d.town.clone(),
        seed: d.seed,
        steps: d.frames.len(),
        turning_steps: d.turning.iter().filter(|&&t| t).count(),
        kept_frames: kept,
        episodes: pieces.len(),
        collided: d.collided,
        route_turn_rad_per_km: d.route_turn_per_km,
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Split;
    use crate::world::data::WorldDataset;
    use ndarray::{Array1, Array3, Ix1, Ix3, OwnedRepr};
    use ndarray_npy::NpzReader;

    #[test]
    fn turning_flags_follow_the_yaw_rate() {
        // Straight for 20 frames, then 0.5 rad/s for 20 frames, then straight again.
        let mut yaws = vec![3.0; 20];
        for k in 1..=20 {
            yaws.push(wrap_angle(3.0 + 0.5 * DT * k as f64));
        }
        yaws.extend(std::iter::repeat_n(*yaws.last().unwrap(), 20));
        let f = turning_flags(&yaws, DT);
        assert!(f[..10].iter().all(|&t| !t));
        assert!(f[22..38].iter().all(|&t| t), "{f:?}");
        assert!(f[50..].iter().all(|&t| !t));
        // Across ±π (the yaw wraps) it still turns.
        assert!(yaws.iter().any(|&y| y < 0.0));
    }

    #[test]
    fn straight_runs_are_cut_in_the_middle() {
        let mut turning = vec![false; 100];
        turning[40..50].fill(true);
        turning[80..85].fill(true);
        // Turns 40..50 and 80..85; 10 frames kept on each side of each.
        assert_eq!(keep_pieces(&turning, Some(10), 5), vec![(30, 60), (70, 95)]);
        assert_eq!(keep_pieces(&turning, Some(10), 26), vec![(30, 60)]);
        // 15 on each side: the straight run 50..80 (30 frames) is kept whole.
        assert_eq!(keep_pieces(&turning, Some(15), 5), vec![(25, 100)]);
        assert_eq!(keep_pieces(&turning, None, 5), vec![(0, 100)]);
        assert!(keep_pieces(&[false; 50], Some(10), 1).is_empty());
    }

    /// A real collection on Town01: the files load back, the layout is numpy's, the manifest's
    /// turning share is that of the stored flags, and the thread count changes nothing.
    #[test]
    fn small_collection_on_town01() {
        let xodr = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town01.xodr");
        let town = TownMap::load("Town01", Path::new(xodr)).unwrap();
        let config = WorldCollectConfig {
            episodes: 2,
            seed: 3,
            steps: 50,
            route_candidates: 2,
            straight_keep: None,
            min_episode: 5,
            threads: 1,
            ..WorldCollectConfig::default()
        };
        let base = std::env::temp_dir().join(format!("tarmac-wcollect-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let (a, b) = (base.join("a"), base.join("b"));
        let mut calls = 0;
        let m = collect_world(std::slice::from_ref(&town), &config, &a, &mut |_, _| {
            calls += 1
        })
        .unwrap();
        assert_eq!(calls, 2);
        let two = WorldCollectConfig {
            threads: 2,
            ..config.clone()
        };
        let m2 = collect_world(std::slice::from_ref(&town), &two, &b, &mut |_, _| {}).unwrap();
        assert_eq!(m.episodes, m2.episodes);
        for e in &m.episodes {
            assert_eq!(
                std::fs::read(a.join(&e.file)).unwrap(),
                std::fs::read(b.join(&e.file)).unwrap()
            );
        }
        let err = collect_world(std::slice::from_ref(&town), &config, &a, &mut |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("already holds a dataset"), "{err}");

        let ds = WorldDataset::load(&a).unwrap();
        assert_eq!(ds.channel_names().len(), 12);
        assert_eq!(ds.channel_index("vehicles"), Some(6));
        assert!(!ds.episodes.is_empty());
        let frames: usize = ds.episodes.iter().map(|e| e.len()).sum();
        let turning: usize = ds.episodes.iter().map(|e| e.turning_frames()).sum();
        assert_eq!((m.frames, m.turning_frames), (frames, turning));
        assert!((m.turning_share - turning as f64 / frames as f64).abs() < 1e-12);
        assert!(
            ds.split(Split::Train).len() == ds.episodes.len(),
            "2 drives: all train"
        );
        for (e, ep) in m.episodes.iter().zip(&ds.episodes) {
            assert!(e.start + e.frames <= config.steps);
            // The ego is drawn: its channel is non-empty in every frame.
            let mut chan = vec![0.0; 64 * 64];
            for t in 0..ep.len() {
                ep.unpack_channel(t, 7, &mut chan);
                assert!(chan.iter().sum::<f32>() > 10.0, "agent channel at {t}");
            }
            assert!(ep.actions.iter().all(|a| (-1.0..=1.0).contains(a)));
        }
        // The numpy layout, read as numpy would: uint8 [N, 12, 512] frames, int64 shape.
        let file = std::fs::File::open(a.join(&m.episodes[0].file)).unwrap();
        let mut npz = NpzReader::new(file).unwrap();
        let mut names = npz.names().unwrap();
        names.sort();
        assert_eq!(
            names,
            [
                "actions", "ego", "frames", "light", "radar", "shape", "target", "turning"
            ]
        );
        // The planner agents' route target is recorded for every frame: a point ahead of the
        // ego, and a positive desired speed.
        for ep in &ds.episodes {
            let target = ep.target.as_ref().expect("targets recorded");
            for t in 0..ep.len() {
                let (dx, dy) = (
                    target[[t, 0]] - ep.ego[[t, 0]],
                    target[[t, 1]] - ep.ego[[t, 1]],
                );
                let ahead = dx * ep.ego[[t, 2]].cos() + dy * ep.ego[[t, 2]].sin();
                assert!(ahead > 0.0 && target[[t, 3]] > 0.0, "target at {t}");
            }
        }
        let raw: Array3<u8> = npz.by_name::<OwnedRepr<u8>, Ix3>("frames").unwrap();
        let shape: Array1<i64> = npz.by_name::<OwnedRepr<i64>, Ix1>("shape").unwrap();
        let n = m.episodes[0].frames;
        assert_eq!(raw.shape(), [n, 12, 512]);
        assert_eq!(shape.to_vec(), vec![n as i64, 12, 64, 64]);
        // Pixel (i, j) is bit 7 − p % 8 of byte p / 8, p = i·64 + j.
        let mut chan = vec![0.0; 64 * 64];
        ds.episodes[0].unpack_channel(0, 0, &mut chan);
        for p in [0, 7, 2000, 4095] {
            let bit = (raw[[0, 0, p / 8]] >> (7 - p % 8)) & 1;
            assert_eq!(f32::from(bit), chan[p]);
        }
        std::fs::remove_dir_all(&base).unwrap();
    }
}
