//! `tarmac train weights`: the situational weight sets learned from the expert's drives by
//! maximum-entropy IOC ([`super::ioc`]), refined over rounds in which the planner's own optima
//! under the current weights join the alternatives (as maximum-margin planning adds the loss-
//! augmented optimum of each iterate): the alternatives a planner actually finds are the ones the
//! weights must make dearer than the expert's drive.
//!
//! # Demonstrations
//! Frames of `tarmac collect world --size 192` datasets (SPEC §1's 12 × 192 × 192 frame at
//! 0.2 m/px, exactly the planner agents' percept), every [`WeightsTrainConfig::every`]-th frame
//! with [`WeightsTrainConfig::horizon`] recorded frames after it: the ego speed, the recorded route
//! target, the expert's executed actions `a_t … a_{t+T−1}` and its recorded positions
//! `t+1 … t+T` (for the imitation figures). Each state's situation is the planner agents' rule
//! on the frame ([`tarmac_drive::RouteSituationalWeights`]), so each set learns from the states
//! it plans in.
//!
//! # Candidates of a state
//! The expert's sequence, then [`perturbations`] of it (constant and ramped offsets of either
//! action, full brake, coasting, full throttle, no steer, seeded random walks), then for every
//! weight set so far (the hand sets first) the gradient MPC's optimum from zeros and from the
//! expert's sequence, on the frame repeated, as the `mpc` agent plans.
//!
//! # Rounds
//! Round `r` plans with the sets of round `r` (round 0: the hand sets of
//! [`tarmac_agents::AgentConfig::default_weights`]), scores those plans against the expert on the
//! validation and test states (first-action error, trajectory error), adds them to every state's
//! candidates and fits the sets of round `r + 1` on the training states. The sets of the round with
//! the lowest validation trajectory error are written.
//!
//! # Files
//! `OUT/weights.json` (the sets, [`super::WeightsFile`]), `OUT/training.json` (every round's
//! fits, likelihoods and imitation figures) and `OUT/checkpoint/state.json` (the rounds done and
//! their sets, written atomically after each round). `--resume` replays the finished rounds' plans
//! from the recorded sets (the fits are not redone; the result is the same as an uninterrupted run)
//! and continues.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tarmac_agents::{AgentConfig, PLAN_HORIZON};
use tarmac_bev::{BevConfig, Channel};
use tarmac_cost::{
    Action, BevView, CostParams, KinematicBicycle, Situation, SituationalWeights, State, Target,
    WeightContext, World,
};
use tarmac_drive::{RouteSituationalWeights, target_in_ego_frame};
use tarmac_plan::{GradientMpc, MpcConfig, Planner};
use tarmac_sim::world::EgoState;

use super::WeightsFile;
use super::ioc::{self, FeatureEngine, Features, FitConfig};
use crate::atomic::{read_json, write_json_atomic};
use crate::data::Split;
use crate::error::{LearnError, Result};
use crate::world::data::WorldDataset;

/// Settings of a weight-learning run (`--config FILE.toml`; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WeightsTrainConfig {
    /// A state every this many frames of an episode.
    pub every: usize,
    /// Horizon `T` of the candidates (the planner agents' 10 steps).
    pub horizon: usize,
    /// Rounds of fitting (each adds the planner's optima under the newest sets).
    pub rounds: usize,
    /// Strength of the prior around the scaled hand weights ([`FitConfig::prior`]).
    pub prior: f64,
    /// Learn the target pull and the jerks as one feature at the hand sets' ratio
    /// ([`FitConfig::anchor`]).
    pub anchor: bool,
    /// Keep the hand weights of the light channels ([`ioc::LIGHTS`]) in the drive and turn
    /// sets: the situation rule decides when a light matters (it switches to the stop set at
    /// the route's own red stop line), and a light weight in those sets would also weigh the
    /// crossing roads' red lanes, which the ego's corridor crosses on a green light.
    pub lights_by_situation: bool,
    /// Keep the hazard weights at least the hand sets' ([`FitConfig::hazard_floors`]).
    pub hazard_floors: bool,
    /// Seeded random-walk perturbations of the expert's sequence per state.
    pub random_candidates: usize,
    /// Seed of the random perturbations.
    pub seed: u64,
    /// Worker threads (0: all cores); the result does not depend on it.
    pub threads: usize,
}

impl Default for WeightsTrainConfig {
    fn default() -> Self {
        Self {
            every: 4,
            horizon: PLAN_HORIZON,
            rounds: 3,
            prior: FitConfig::default().prior,
            anchor: false,
            lights_by_situation: false,
            hazard_floors: true,
            random_candidates: 8,
            seed: 0,
            threads: 0,
        }
    }
}

impl WeightsTrainConfig {
    /// Reads and validates a TOML configuration; errors name the file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        crate::atomic::read_toml_config(path, Self::validate)
    }

    /// Checks the values.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.every == 0 || self.rounds == 0 {
            return Err("`every` and `rounds` must be positive".into());
        }
        if self.horizon != PLAN_HORIZON {
            return Err(format!(
                "`horizon` must be the planner agents' {PLAN_HORIZON} steps (the weights are \
                 learned for their plans)"
            ));
        }
        if !(self.prior.is_finite() && self.prior >= 0.0) {
            return Err(format!("`prior` {} must be finite and ≥ 0", self.prior));
        }
        crate::limits::at_most("rounds", self.rounds, 50)?;
        crate::limits::at_most("random_candidates", self.random_candidates, 256)?;
        crate::limits::at_most("threads", self.threads, crate::limits::MAX_THREADS)?;
        Ok(())
    }
}

/// The planner's fit to the expert on a set of states.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Imitation {
    /// States scored.
    pub states: usize,
    /// Mean absolute error of the first action's acceleration (model units, `[-1, 1]`).
    pub first_acc_mae: f64,
    /// Mean absolute error of the first action's steer (model units).
    pub first_steer_mae: f64,
    /// Mean distance between the plan's positions and the expert's recorded ones over the
    /// horizon, m.
    pub trajectory_l2: f64,
    /// Distance at the horizon's last step, m.
    pub final_l2: f64,
}

/// One situation's fit in a round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SituationFit {
    /// `drive`, `stop` or `turn`.
    pub situation: String,
    /// Training states.
    pub states: usize,
    /// The fitted inverse temperature of the hand weights' direction.
    pub scale: f64,
    /// Mean negative log-likelihood of the expert among the training candidates: hand weights at
    /// that scale, learned weights.
    pub nll_train: [f64; 2],
    /// The same on the validation states' candidates.
    pub nll_val: [f64; 2],
    /// Newton iterations.
    pub iterations: usize,
}

/// One round of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundLog {
    /// The round: its plans used the sets of this round (0: hand).
    pub round: usize,
    /// The sets planned with.
    pub sets: WeightSets,
    /// Their imitation on the validation and test states.
    pub imitation: [Imitation; 2],
    /// The fits of the next round's sets (empty for the last round).
    pub fits: Vec<SituationFit>,
}

/// Three weight sets (the serialised part of [`SituationalWeights`] that is learned).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightSets {
    /// Drive.
    pub drive: tarmac_cost::CostWeights,
    /// Stop at a red light.
    pub stop: tarmac_cost::CostWeights,
    /// Turn.
    pub turn: tarmac_cost::CostWeights,
}

impl WeightSets {
    /// The sets of `w`.
    pub fn of(w: &SituationalWeights) -> Self {
        Self {
            drive: w.drive.clone(),
            stop: w.stop.clone(),
            turn: w.turn.clone(),
        }
    }

    /// These sets with the default situation rule.
    pub fn situational(&self) -> SituationalWeights {
        SituationalWeights {
            drive: self.drive.clone(),
            stop: self.stop.clone(),
            turn: self.turn.clone(),
            rule: tarmac_drive::DriveRules::default().situation,
        }
    }

    fn set(&self, s: Situation) -> &tarmac_cost::CostWeights {
        match s {
            Situation::Drive => &self.drive,
            Situation::StopAtRed => &self.stop,
            Situation::Turn => &self.turn,
        }
    }

    fn set_mut(&mut self, s: Situation) -> &mut tarmac_cost::CostWeights {
        match s {
            Situation::Drive => &mut self.drive,
            Situation::StopAtRed => &mut self.stop,
            Situation::Turn => &mut self.turn,
        }
    }
}

/// `OUT/checkpoint/state.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    config: WeightsTrainConfig,
    data: Vec<DataRef>,
    /// The rounds whose plans and fits are done.
    log: Vec<RoundLog>,
}

/// A dataset a run learned from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataRef {
    /// Its directory as given.
    pub path: PathBuf,
    /// Its towns.
    pub towns: Vec<String>,
    /// Its traffic.
    pub traffic: String,
    /// Checksum of its manifest.
    pub manifest_fnv1a: String,
}

/// `OUT/training.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WeightsReport {
    /// The configuration.
    pub config: WeightsTrainConfig,
    /// The datasets.
    pub data: Vec<DataRef>,
    /// States per split (train, val, test) and situation (drive, stop, turn).
    pub states: [[usize; 3]; 3],
    /// Candidates per state in the last round.
    pub candidates_last_round: usize,
    /// Every round.
    pub rounds: Vec<RoundLog>,
    /// The round whose sets were written.
    pub chosen_round: usize,
    /// Seconds of this process.
    pub seconds: f64,
}

/// What the trainer reports while it runs.
#[derive(Debug, Clone, Copy)]
pub enum WeightsProgress {
    /// Round, states planned, states in all.
    Planning(usize, usize, usize),
    /// A round finished: round, validation trajectory error of its sets (m).
    Round(usize, f64),
}

/// One demonstration state.
#[derive(Debug, Clone)]
struct Demo {
    dataset: usize,
    episode: usize,
    t: usize,
    split: Split,
    situation: Situation,
    speed: f64,
    target: Target,
    expert: Vec<Action>,
    /// The expert's recorded positions `t+1 … t+T` in the ego frame of `t`.
    future: Vec<[f64; 2]>,
}

fn situation_index(s: Situation) -> usize {
    match s {
        Situation::Drive => 0,
        Situation::StopAtRed => 1,
        Situation::Turn => 2,
    }
}

const SITUATIONS: [Situation; 3] = [Situation::Drive, Situation::StopAtRed, Situation::Turn];

fn situation_name(s: Situation) -> &'static str {
    match s {
        Situation::Drive => "drive",
        Situation::StopAtRed => "stop",
        Situation::Turn => "turn",
    }
}

/// Checks that a dataset's frames are the planner agents' percept, naming the directory.
fn check_frames(ds: &WorldDataset, dir: &Path) -> Result<()> {
    let f = &ds.manifest.frame;
    let want = BevConfig::default();
    let names: Vec<&str> = Channel::ALL.iter().map(|c| c.name()).collect();
    if f.height != want.height
        || f.width != want.width
        || (f.meters_per_pixel - want.meters_per_pixel).abs() > 1e-9
        || f.channels != names
    {
        return Err(LearnError::Config {
            path: dir.to_path_buf(),
            message: format!(
                "frames are {}×{} at {} m/px with channels {:?}; learning weights needs the planner \
                 agents' frame, all 12 channels at {}×{} and {} m/px (`tarmac collect world --size {}`)",
                f.height,
                f.width,
                f.meters_per_pixel,
                f.channels,
                want.height,
                want.width,
                want.meters_per_pixel,
                want.height
            ),
        });
    }
    Ok(())
}

/// Unpacks frame `t` of an episode into 0/1 bytes, channel-major.
fn dense_frame(ds: &WorldDataset, e: usize, t: usize, out: &mut Vec<u8>) {
    let ep = &ds.episodes[e];
    let [_, c, h, w] = ep.shape;
    let p = h * w;
    out.clear();
    out.resize(c * p, 0);
    for ch in 0..c {
        let bytes = ep.packed_channel(t, ch);
        for (px, o) in out[ch * p..(ch + 1) * p].iter_mut().enumerate() {
            *o = (bytes[px / 8] >> (7 - px % 8)) & 1;
        }
    }
}

fn view(dense: &[u8]) -> Result<BevView<'_>> {
    let c = BevConfig::default();
    BevView::new(
        dense,
        Channel::ALL.len(),
        c.height,
        c.width,
        c.meters_per_pixel,
    )
    .map_err(|e| LearnError::Config {
        path: PathBuf::from("<frame>"),
        message: e.to_string(),
    })
}

/// The demonstration states of the datasets (module docs).
fn demos(sets: &[WorldDataset], config: &WeightsTrainConfig) -> Result<Vec<Demo>> {
    let rule = RouteSituationalWeights {
        sets: AgentConfig::default_weights(),
    };
    let t_max = config.horizon;
    let mut out = Vec::new();
    let mut dense = Vec::new();
    for (d, ds) in sets.iter().enumerate() {
        for (e, entry) in ds.manifest.episodes.iter().enumerate() {
            let ep = &ds.episodes[e];
            let Some(target_rows) = ep.target.as_ref() else {
                continue;
            };
            let mut t = 0;
            while t + t_max < ep.len() {
                let [x, y, yaw, v] = [0, 1, 2, 3].map(|j| ep.ego[[t, j]]);
                let ego = EgoState { x, y, yaw, v };
                let [tx, ty, tyaw] = [0, 1, 2].map(|j| target_rows[[t, j]]);
                let target = target_in_ego_frame(&ego, [tx, ty, tyaw]);
                let state = [0.0, 0.0, 0.0, v.max(0.0)];
                dense_frame(ds, e, t, &mut dense);
                let frame = view(&dense)?;
                let situation = rule.classify(&WeightContext {
                    state: &state,
                    frame: &frame,
                    target: &target,
                });
                let pose = tarmac_geom::Pose2::new(x, y, yaw);
                let future = (1..=t_max)
                    .map(|k| pose.to_local([ep.ego[[t + k, 0]], ep.ego[[t + k, 1]]]))
                    .collect();
                let expert = (0..t_max)
                    .map(|k| [ep.actions[[t + k, 0]], ep.actions[[t + k, 1]]])
                    .collect();
                out.push(Demo {
                    dataset: d,
                    episode: e,
                    t,
                    split: entry.split,
                    situation,
                    speed: v.max(0.0),
                    target,
                    expert,
                    future,
                });
                t += config.every;
            }
        }
    }
    Ok(out)
}

/// The fixed and random perturbations of the expert's sequence `a` (module docs), each action
/// clamped to `[-1, 1]`.
pub fn perturbations(a: &[Action], random: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<Action>> {
    let n = a.len() as f64;
    let clamp = |x: f64| x.clamp(-1.0, 1.0);
    let map = |f: &dyn Fn(usize, &Action) -> Action| -> Vec<Action> {
        a.iter().enumerate().map(|(t, x)| f(t, x)).collect()
    };
    let mut out = Vec::new();
    for d in [-0.5, -0.2, 0.2, 0.5] {
        out.push(map(&|_, x| [clamp(x[0] + d), x[1]]));
    }
    for d in [-0.15, -0.05, 0.05, 0.15] {
        out.push(map(&|_, x| [x[0], clamp(x[1] + d)]));
    }
    for d in [-0.6, 0.6] {
        out.push(map(&|t, x| [clamp(x[0] + d * (t + 1) as f64 / n), x[1]]));
    }
    for d in [-0.2, 0.2] {
        out.push(map(&|t, x| [x[0], clamp(x[1] + d * (t + 1) as f64 / n)]));
    }
    out.push(map(&|_, x| [-1.0, x[1]]));
    out.push(map(&|_, x| [0.0, x[1]]));
    out.push(map(&|_, x| [1.0, x[1]]));
    out.push(map(&|_, x| [x[0], 0.0]));
    for _ in 0..random {
        let (mut da, mut ds) = (0.0, 0.0);
        out.push(
            a.iter()
                .map(|x| {
                    da += 0.15 * (rng.random::<f64>() * 2.0 - 1.0);
                    ds += 0.05 * (rng.random::<f64>() * 2.0 - 1.0);
                    [clamp(x[0] + da), clamp(x[1] + ds)]
                })
                .collect(),
        );
    }
    out
}

/// Per-thread scratch of the candidate computation.
struct Worker {
    features: FeatureEngine,
    dense: Vec<u8>,
    planner: Option<(usize, GradientMpc<KinematicBicycle>)>,
}

fn worker() -> Worker {
    Worker {
        features: FeatureEngine::new(CostParams::default()).expect("default cost parameters"),
        dense: Vec::new(),
        planner: None,
    }
}

/// One optimum of the planner: its actions, predicted states and features.
type PlanOptimum = (Vec<Action>, Vec<State>, Features);

/// The two optima of the `mpc` planner with `sets` on demo `d` (from zeros, from the expert's
/// sequence) and their features.
fn plan_optima(
    w: &mut Worker,
    round: usize,
    sets: &WeightSets,
    model: &KinematicBicycle,
    ds: &WorldDataset,
    d: &Demo,
) -> Result<[PlanOptimum; 2]> {
    if w.planner.as_ref().is_none_or(|(r, _)| *r != round) {
        let weights = RouteSituationalWeights {
            sets: sets.situational(),
        };
        let mpc = GradientMpc::new(
            *model,
            CostParams::default(),
            Box::new(weights),
            MpcConfig::default(),
        )
        .map_err(|e| LearnError::Config {
            path: PathBuf::from("<planner>"),
            message: e.to_string(),
        })?;
        w.planner = Some((round, mpc));
    }
    dense_frame(ds, d.episode, d.t, &mut w.dense);
    let frame = view(&w.dense)?;
    let state = [0.0, 0.0, 0.0, d.speed];
    let (_, planner) = w.planner.as_mut().expect("built above");
    let mut plans = Vec::with_capacity(2);
    for from_expert in [false, true] {
        planner.reset();
        if from_expert {
            planner.set_prior(&d.expert);
        }
        let plan = planner
            .plan(&state, &World::Repeated(frame), &d.target)
            .map_err(|e| LearnError::Config {
                path: PathBuf::from("<planner>"),
                message: e.to_string(),
            })?;
        plans.push((plan.actions.clone(), plan.trajectory.clone()));
    }
    w.features.prepare(&frame, d.target).map_err(cost_error)?;
    let mut out = Vec::with_capacity(2);
    for (actions, traj) in plans {
        let phi = w
            .features
            .features(model, &state, &actions, &frame)
            .map_err(cost_error)?;
        out.push((actions, traj, phi));
    }
    let b = out.pop().expect("two plans");
    let a = out.pop().expect("two plans");
    Ok([a, b])
}

fn cost_error(e: tarmac_cost::CostError) -> LearnError {
    LearnError::Config {
        path: PathBuf::from("<cost>"),
        message: e.to_string(),
    }
}

/// The expert's and the perturbations' features of demo `d` (index `i`).
fn base_candidates(
    w: &mut Worker,
    model: &KinematicBicycle,
    ds: &WorldDataset,
    d: &Demo,
    i: usize,
    config: &WeightsTrainConfig,
) -> Result<Vec<Features>> {
    dense_frame(ds, d.episode, d.t, &mut w.dense);
    let frame = view(&w.dense)?;
    let state = [0.0, 0.0, 0.0, d.speed];
    w.features.prepare(&frame, d.target).map_err(cost_error)?;
    let mut rng =
        ChaCha8Rng::seed_from_u64(config.seed ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let mut out = vec![
        w.features
            .features(model, &state, &d.expert, &frame)
            .map_err(cost_error)?,
    ];
    for a in perturbations(&d.expert, config.random_candidates, &mut rng) {
        out.push(
            w.features
                .features(model, &state, &a, &frame)
                .map_err(cost_error)?,
        );
    }
    Ok(out)
}

/// Accumulates the imitation figures of plans against demos.
#[derive(Default)]
struct ImitationSum {
    n: usize,
    acc: f64,
    steer: f64,
    l2: f64,
    last: f64,
}

impl ImitationSum {
    fn add(&mut self, d: &Demo, actions: &[Action], traj: &[State]) {
        self.n += 1;
        self.acc += (actions[0][0] - d.expert[0][0]).abs();
        self.steer += (actions[0][1] - d.expert[0][1]).abs();
        let dist: Vec<f64> = traj
            .iter()
            .zip(&d.future)
            .map(|(s, p)| ((s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2)).sqrt())
            .collect();
        self.l2 += dist.iter().sum::<f64>() / dist.len().max(1) as f64;
        self.last += dist.last().copied().unwrap_or(0.0);
    }

    fn finish(&self) -> Imitation {
        let n = self.n.max(1) as f64;
        Imitation {
            states: self.n,
            first_acc_mae: self.acc / n,
            first_steer_mae: self.steer / n,
            trajectory_l2: self.l2 / n,
            final_l2: self.last / n,
        }
    }
}

/// The datasets of `data`, each at the planner agents' frame and with recorded route targets.
fn load_datasets(data: &[PathBuf]) -> Result<Vec<WorldDataset>> {
    data.iter()
        .map(|dir| {
            let ds = WorldDataset::load(dir)?;
            check_frames(&ds, dir)?;
            if ds.episodes.iter().any(|e| e.target.is_none()) {
                return Err(LearnError::Config {
                    path: dir.to_path_buf(),
                    message: "episodes without recorded route targets (collected before targets \
                              were recorded); collect the dataset again"
                        .into(),
                });
            }
            Ok(ds)
        })
        .collect()
}

/// The planner agents' shipped ego model.
fn ego_model() -> Result<KinematicBicycle> {
    tarmac_agents::shipped_ego_model().map_err(|e| LearnError::Config {
        path: PathBuf::from("assets/models/ego/ego.json"),
        message: e.to_string(),
    })
}

/// A pool of `threads` workers (0: all cores); `path` names the run in the error.
fn thread_pool(threads: usize, path: &Path) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| LearnError::Config {
            path: path.to_path_buf(),
            message: format!("thread pool: {e}"),
        })
}

fn fingerprint(dir: &Path) -> Result<String> {
    let path = dir.join(crate::data::MANIFEST_FILE);
    let bytes = tarmac_fs::read_limited(&path, tarmac_fs::MAX_INPUT_BYTES)
        .map_err(|e| LearnError::io(&path, e))?;
    Ok(crate::train::fnv1a(&bytes))
}

/// Learns the weight sets from the datasets in `data` into `out` (module docs); `resume`
/// continues `out/checkpoint/`.
pub fn train_weights(
    data: &[PathBuf],
    out: &Path,
    config: &WeightsTrainConfig,
    resume: bool,
    progress: &mut (dyn FnMut(WeightsProgress) + Send),
) -> Result<WeightsReport> {
    config.validate().map_err(|message| LearnError::Config {
        path: out.to_path_buf(),
        message,
    })?;
    let started = Instant::now();
    let state_path = out.join("checkpoint").join("state.json");
    if !resume && state_path.exists() {
        return Err(LearnError::WouldOverwrite {
            path: state_path,
            message: "a weight-learning run is already checkpointed here; pass --resume to \
                      continue it or choose another --out"
                .into(),
        });
    }
    let sets_data = load_datasets(data)?;
    let refs = data
        .iter()
        .zip(&sets_data)
        .map(|(dir, ds)| {
            Ok(DataRef {
                path: dir.clone(),
                towns: ds.manifest.towns.clone(),
                traffic: ds.manifest.traffic.clone(),
                manifest_fnv1a: fingerprint(dir)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let mut log: Vec<RoundLog> = Vec::new();
    if resume && state_path.exists() {
        let saved: CheckpointState = read_json(&state_path)?;
        let longer = WeightsTrainConfig {
            rounds: config.rounds,
            ..saved.config.clone()
        };
        if longer != *config
            || saved
                .data
                .iter()
                .map(|d| &d.manifest_fnv1a)
                .ne(refs.iter().map(|d| &d.manifest_fnv1a))
        {
            return Err(LearnError::Model {
                path: state_path,
                message: "the checkpoint was made with another configuration or other data; pass \
                          the same --config and --data (only `rounds` may grow) to resume"
                    .into(),
            });
        }
        log = saved.log;
        log.truncate(config.rounds + 1);
    }
    let demos = demos(&sets_data, config)?;
    let model = ego_model()?;
    let pool = thread_pool(config.threads, out)?;
    let mut counts = [[0usize; 3]; 3];
    for d in &demos {
        let s = match d.split {
            Split::Train => 0,
            Split::Val => 1,
            Split::Test => 2,
        };
        counts[s][situation_index(d.situation)] += 1;
    }
    // The expert's and the perturbations' features, every state.
    let mut candidates: Vec<Vec<Features>> = pool.install(|| {
        demos
            .par_iter()
            .enumerate()
            .map_init(worker, |w, (i, d)| {
                base_candidates(w, &model, &sets_data[d.dataset], d, i, config)
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let hand = WeightSets::of(&AgentConfig::default_weights());
    let mut current = hand.clone();
    let fit_config = FitConfig {
        prior: config.prior,
        anchor: config.anchor,
        hazard_floors: config.hazard_floors,
        ..FitConfig::default()
    };
    for round in 0..=config.rounds {
        // Plans of this round's sets on every state.
        let done = std::sync::atomic::AtomicUsize::new(0);
        let total = demos.len();
        let progress_lock = std::sync::Mutex::new(&mut *progress);
        let plans = pool.install(|| {
            demos
                .par_iter()
                .map_init(worker, |w, d| {
                    let r = plan_optima(w, round, &current, &model, &sets_data[d.dataset], d);
                    let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    if (n.is_multiple_of(64) || n == total)
                        && let Ok(mut p) = progress_lock.lock()
                    {
                        (**p)(WeightsProgress::Planning(round, n, total));
                    }
                    r
                })
                .collect::<Result<Vec<_>>>()
        })?;
        let mut imitation = [ImitationSum::default(), ImitationSum::default()];
        for (d, [zero, _]) in demos.iter().zip(&plans) {
            match d.split {
                Split::Val => imitation[0].add(d, &zero.0, &zero.1),
                Split::Test => imitation[1].add(d, &zero.0, &zero.1),
                Split::Train => {}
            }
        }
        for (c, [a, b]) in candidates.iter_mut().zip(&plans) {
            c.push(a.2);
            c.push(b.2);
        }
        let imitation = [imitation[0].finish(), imitation[1].finish()];
        progress(WeightsProgress::Round(round, imitation[0].trajectory_l2));
        let mut entry = RoundLog {
            round,
            sets: current.clone(),
            imitation,
            fits: Vec::new(),
        };
        if round == config.rounds {
            if log.len() <= round {
                log.push(entry);
            }
            break;
        }
        let next = if let Some(saved) = log.get(round + 1) {
            // Resumed: the next round's sets were fitted before the interruption.
            entry.fits = log[round].fits.clone();
            saved.sets.clone()
        } else {
            let mut next = current.clone();
            for s in SITUATIONS {
                let of_split = |split: Split| -> Vec<Vec<Features>> {
                    demos
                        .iter()
                        .zip(&candidates)
                        .filter(|(d, _)| d.split == split && d.situation == s)
                        .map(|(_, c)| c.clone())
                        .collect()
                };
                let (train, val) = (of_split(Split::Train), of_split(Split::Val));
                let hand_v = ioc::to_vector(hand.set(s));
                let mut fit_config = fit_config;
                if config.lights_by_situation && s != Situation::StopAtRed {
                    for k in ioc::LIGHTS {
                        fit_config.keep[k] = true;
                    }
                }
                let Some(fit) = ioc::fit(&train, &hand_v, &fit_config) else {
                    continue;
                };
                let scaled = hand_v.map(|x| x * fit.scale);
                entry.fits.push(SituationFit {
                    situation: situation_name(s).into(),
                    states: train.len(),
                    scale: fit.scale,
                    nll_train: [fit.nll_hand, fit.nll],
                    nll_val: [ioc::nll(&val, &scaled), ioc::nll(&val, &fit.raw)],
                    iterations: fit.iterations,
                });
                *next.set_mut(s) = ioc::from_vector(&fit.weights);
            }
            next
        };
        if log.len() <= round {
            log.push(entry);
        } else {
            log[round] = entry;
        }
        write_json_atomic(
            &state_path,
            &CheckpointState {
                config: config.clone(),
                data: refs.clone(),
                log: log.clone(),
            },
        )?;
        current = next;
    }
    // The learned round with the lowest validation trajectory error.
    let chosen = log
        .iter()
        .skip(1)
        .min_by(|a, b| {
            a.imitation[0]
                .trajectory_l2
                .total_cmp(&b.imitation[0].trajectory_l2)
        })
        .map_or(0, |r| r.round);
    let report = WeightsReport {
        config: config.clone(),
        data: refs.clone(),
        states: counts,
        candidates_last_round: candidates.first().map_or(0, Vec::len),
        rounds: log.clone(),
        chosen_round: chosen,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_json_atomic(
        &out.join(super::WEIGHTS_FILE),
        &WeightsFile::new(log[chosen].sets.clone(), &refs, chosen),
    )?;
    write_json_atomic(&out.join("training.json"), &report)?;
    write_json_atomic(
        &state_path,
        &CheckpointState {
            config: config.clone(),
            data: refs,
            log,
        },
    )?;
    Ok(report)
}

/// The imitation of one weight source on every state of some datasets ([`eval_weights`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightsImitation {
    /// Where the sets came from (`hand`, or a directory).
    pub source: String,
    /// Over all states.
    pub all: Imitation,
    /// Per situation (drive, stop, turn).
    pub by_situation: [Imitation; 3],
}

/// The gradient MPC's plans under each of `sources` (name and sets) against the expert on every
/// state of the datasets in `data` (every split: datasets the weights were not learned on, such
/// as other towns'), a state every `every` frames; `threads` workers (0: all cores).
pub fn eval_weights(
    data: &[PathBuf],
    sources: &[(String, WeightSets)],
    every: usize,
    threads: usize,
) -> Result<Vec<WeightsImitation>> {
    let config = WeightsTrainConfig {
        every,
        threads,
        ..WeightsTrainConfig::default()
    };
    let first = data.first().cloned().unwrap_or_default();
    config.validate().map_err(|message| LearnError::Config {
        path: first.clone(),
        message,
    })?;
    let sets_data = load_datasets(data)?;
    let demos = demos(&sets_data, &config)?;
    let model = ego_model()?;
    let pool = thread_pool(threads, &first)?;
    let mut out = Vec::new();
    for (i, (source, sets)) in sources.iter().enumerate() {
        let plans = pool.install(|| {
            demos
                .par_iter()
                .map_init(worker, |w, d| {
                    plan_optima(w, i, sets, &model, &sets_data[d.dataset], d)
                })
                .collect::<Result<Vec<_>>>()
        })?;
        let mut all = ImitationSum::default();
        let mut by = [
            ImitationSum::default(),
            ImitationSum::default(),
            ImitationSum::default(),
        ];
        for (d, [zero, _]) in demos.iter().zip(&plans) {
            all.add(d, &zero.0, &zero.1);
            by[situation_index(d.situation)].add(d, &zero.0, &zero.1);
        }
        out.push(WeightsImitation {
            source: source.clone(),
            all: all.finish(),
            by_situation: [by[0].finish(), by[1].finish(), by[2].finish()],
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::collect::{TownMap, WorldCollectConfig, collect_world};

    /// A real run on a small Town01 collection: every round is logged, the written sets load
    /// back and hold the hazard floors, the thread count changes nothing, a second run into the
    /// same directory is refused, and a resumed run gives the same weights.
    #[test]
    fn small_weight_learning_on_town01() {
        let xodr = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town01.xodr");
        let town = TownMap::load("Town01", Path::new(xodr)).unwrap();
        let base = std::env::temp_dir().join(format!("tarmac-wlearn-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let data = base.join("data");
        let collect = WorldCollectConfig {
            episodes: 3,
            seed: 5,
            size: 192,
            steps: 120,
            route_candidates: 2,
            straight_keep: None,
            min_episode: 20,
            threads: 1,
            ..WorldCollectConfig::default()
        };
        collect_world(std::slice::from_ref(&town), &collect, &data, &mut |_, _| {}).unwrap();
        let config = WeightsTrainConfig {
            every: 8,
            rounds: 1,
            random_candidates: 2,
            threads: 1,
            ..WeightsTrainConfig::default()
        };
        let (a, b) = (base.join("a"), base.join("b"));
        let report =
            train_weights(std::slice::from_ref(&data), &a, &config, false, &mut |_| {}).unwrap();
        assert_eq!(report.rounds.len(), 2);
        assert!(report.states[0].iter().sum::<usize>() > 0);
        let written = WeightsFile::load(&a).unwrap();
        let hand = WeightSets::of(&AgentConfig::default_weights());
        for s in SITUATIONS {
            let (w, h) = (written.sets.set(s), hand.set(s));
            for k in ioc::HAZARDS {
                assert!(w.class[k] >= h.class[k], "{s:?} hazard {k}");
            }
        }
        let two = WeightsTrainConfig {
            threads: 2,
            ..config.clone()
        };
        train_weights(std::slice::from_ref(&data), &b, &two, false, &mut |_| {}).unwrap();
        assert_eq!(WeightsFile::load(&b).unwrap(), written);
        let err = train_weights(std::slice::from_ref(&data), &a, &config, false, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("--resume"), "{err}");
        train_weights(std::slice::from_ref(&data), &a, &config, true, &mut |_| {}).unwrap();
        assert_eq!(WeightsFile::load(&a).unwrap(), written);
        // Every state is scored, each under its situation.
        let scored = eval_weights(
            std::slice::from_ref(&data),
            &[("hand".into(), hand), ("learned".into(), written.sets)],
            config.every,
            1,
        )
        .unwrap();
        let total: usize = report.states.iter().flatten().sum();
        assert_eq!(scored[0].all.states, total);
        let by: usize = scored[0].by_situation.iter().map(|i| i.states).sum();
        assert_eq!(by, total);
        assert!(scored[1].all.trajectory_l2.is_finite());
        let _ = std::fs::remove_dir_all(&base);
    }
}
