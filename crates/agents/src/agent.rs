//! The planning agents: each control step renders the ego's BEV, picks a target on the route,
//! plans with a planner over the differentiable cost (last frame repeated over the horizon, as the
//! thesis's MPC ran "for computational efficiency", §5.2.4) and executes the first action.
//!
//! # Frames and signs
//! The planner works in the BEV's ego frame: the ego's reference point (the box centre, which is
//! also the simulator's centre of gravity) at the origin, x forward, y left, so the state is
//! `(0, 0, 0, v)` and a world target `(x*, y*, ψ*)` becomes `R(−ψ)·(x* − x, y* − y)` with heading
//! `wrap(ψ* − ψ)`. The model action `(acc, steer)` maps to the simulator's control by SPEC §1
//! ([`Control::from_action`]: `acc > 0` throttle, `acc < 0` brake); both the cost crate's ego model
//! and the simulator take `steer > 0` as a left (counter-clockwise) turn, and the kinematic model's
//! `steer_gain` (0.6 rad) matches the simulator's full-lock road-wheel angle (0.611 rad), so
//! `steer` passes through unchanged.
//!
//! # Targets
//! - [`TargetMode::Sparse`] (the thesis): the route's next sparse target (§3.1), with its heading.
//! - [`TargetMode::Lookahead`] (default): the dense route's point `max(min_lookahead,
//!   lookahead_time · v_des)` metres ahead of the ego's progress, with its heading.
//!
//! The target's L1 pull has the same magnitude at any distance (SPEC §4: 300 per metre and step),
//! so with a far sparse target nothing in the cost limits speed or holds the ego on the lane line;
//! a near look-ahead point (`max(6 m, 0.8 s · v_des)`, about one horizon ahead) steers like pure
//! pursuit and keeps the ego on its lane. Measured on random Town01 routes (seeds 0–3, regular
//! traffic, release): driving scores 98.4 / 97.6 / 98.6 / 96.9 with the look-ahead, 15.0 / 1.4 /
//! 18.7 / 7.0 with sparse targets (blocked after weaving off the lane line), so the look-ahead is
//! the default and the sparse target stays available for the thesis's setting.
//!
//! # Safety layers around the plan
//! - **Speed governor**: above the desired speed `v_des = min(cruise_speed,
//!   √(lateral_accel / κ))` (κ the route's largest curvature within the braking distance ahead)
//!   the throttle is cut (the plan may still brake).
//! - **Steer limit**: the executed steer is clamped to the kinematic lateral acceleration
//!   [`AgentConfig::max_lateral_accel`]; full lock at town speeds saturates the simulated car's
//!   front tyres and it ploughs straight on.
//! - **Standstill restart**: at rest a braking plan has no gradient through the speed
//!   (`v = max(0, v + a·dt)` is flat for `a < 0`), so a warm start from it never finds the
//!   throttle again (a local optimum like thesis Fig. 5.8); when the ego stands and last braked,
//!   the planner starts from zeros.
//!
//! An [`ActionPrior`] ([`PlannerAgent::with_prior`]) may propose the planner's initial sequence
//! each step (a learned policy's: "policy + MPC", issue #9); the planner keeps it where it costs
//! less than its own warm start ([`Planner::set_prior`]).
//!
//! The target rule ([`route_target`], [`target_in_ego_frame`]) and the speed governor and steer
//! limit ([`governed_control`], [`steer_limit`]) are public functions, so that an agent that is
//! not a planner (the learned policy of `tarmac-learn`) drives with exactly the same layers.

use tarmac_bev::{BevConfig, BevFrame};
use tarmac_cost::{
    BevView, CostParams, KinematicBicycle, Situation, SituationalWeights, State, Target,
    WeightContext, World, wrap_angle,
};
use tarmac_plan::{
    GradCem, GradCemConfig, GradientMpc, MpcConfig, Mppi, MppiConfig, Plan, Planner,
};
use tarmac_route::Route;
use tarmac_sim::Control;
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::world::{EgoState, World as SimWorld};

use crate::error::AgentError;
use crate::script::ScriptedActors;
use crate::view::SimView;
use crate::weights::RouteSituationalWeights;

/// Which planner drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    /// Gradient MPC, Algorithm 1 (T = 10, n = 40 Adam steps, warm start).
    Mpc,
    /// GradCEM: 10 samples × 5 CEM × 8 gradient iterations, top 4 (the thesis code's trial).
    GradCem,
    /// MPPI (sampling only).
    Mppi,
}

impl PlannerKind {
    /// The agent name (`mpc`, `gradcem`, `mppi`).
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Mpc => "mpc",
            PlannerKind::GradCem => "gradcem",
            PlannerKind::Mppi => "mppi",
        }
    }
}

/// How the planning target is chosen (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetMode {
    /// The route's next sparse target (thesis §3.1).
    Sparse,
    /// A point on the dense route a speed-dependent distance ahead.
    Lookahead,
}

/// Settings of a [`PlannerAgent`]. Defaults: see each field.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// The planner.
    pub planner: PlannerKind,
    /// How the target is chosen (default [`TargetMode::Lookahead`]).
    pub target: TargetMode,
    /// Desired speed on straight roads, m/s (7.0, a little under the NPCs' 8.33 m/s town speed).
    pub cruise_speed: f64,
    /// Lateral acceleration allowed in bends, m/s² (2.0, the NPCs' comfort value).
    pub lateral_accel: f64,
    /// Lateral acceleration the steering is limited to, m/s² (4.0: the simulator's front tyres
    /// saturate near 9 m/s², and a plan that asks for more makes the car plough straight on).
    pub max_lateral_accel: f64,
    /// Look-ahead time of [`TargetMode::Lookahead`], s (0.8).
    pub lookahead_time: f64,
    /// Smallest look-ahead distance, m (6.0: from a standstill a nearer point at a junction's turn
    /// lies inside the ego's turning circle and cannot be reached).
    pub min_lookahead: f64,
    /// Seed of the sampling planners.
    pub seed: u64,
    /// The BEV (default: SPEC §1's 12 × 192 × 192 at 0.2 m/px).
    pub bev: BevConfig,
    /// The ego forward model (default: the shipped `assets/models/ego/ego.json`).
    pub ego_model: KinematicBicycle,
    /// The weights: the thesis code's situational drive / stop / turn sets (default: the cost
    /// crate's [`SituationalWeights`] with [`AgentConfig::lane_keeping`] applied), chosen each step
    /// by [`RouteSituationalWeights`]' rule.
    pub weights: SituationalWeights,
    /// Heatmap and discount (default: the thesis code's).
    pub cost: CostParams,
}

impl AgentConfig {
    /// The defaults for `planner` (see the fields), with the shipped ego model.
    pub fn new(planner: PlannerKind) -> Result<AgentConfig, AgentError> {
        let mut weights = SituationalWeights::default();
        Self::lane_keeping(&mut weights);
        Ok(AgentConfig {
            planner,
            target: TargetMode::Lookahead,
            cruise_speed: 7.0,
            lateral_accel: 2.0,
            max_lateral_accel: 4.0,
            lookahead_time: 0.8,
            min_lookahead: 6.0,
            seed: 0,
            bev: BevConfig::default(),
            ego_model: crate::shipped_ego_model()?,
            weights,
            cost: CostParams::default(),
        })
    }

    /// The agent's changes to the thesis code's weight sets: the drive set's other-lanes and
    /// offroad weights from 0.05 to 1.0 (the stop set keeps its 2.0, the turn set its 0 for other
    /// lanes, since a turn crosses them) — with 0.05 the cheapest answer to a slower car ahead is
    /// to overtake through the oncoming lane (the plan crate's tests found the same); every set's
    /// pedestrian weight to [`PEDESTRIAN_WEIGHT`] and steer jerk to [`STEER_JERK_WEIGHT`].
    pub fn lane_keeping(weights: &mut SituationalWeights) {
        use tarmac_cost::channel::{OFFROAD, OTHER_LANES, PEDESTRIANS};
        let set = &mut weights.drive;
        set.class[OTHER_LANES] = set.class[OTHER_LANES].max(1.0);
        set.class[OFFROAD] = set.class[OFFROAD].max(1.0);
        for set in [&mut weights.drive, &mut weights.stop, &mut weights.turn] {
            set.class[PEDESTRIANS] = set.class[PEDESTRIANS].max(PEDESTRIAN_WEIGHT);
            set.steer_jerk = set.steer_jerk.max(STEER_JERK_WEIGHT);
        }
    }

    fn validate(&self) -> Result<(), AgentError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(AgentError::Option {
                    field,
                    reason: format!("{v} must be a positive number"),
                })
            }
        };
        positive("cruise_speed", self.cruise_speed)?;
        positive("lateral_accel", self.lateral_accel)?;
        positive("max_lateral_accel", self.max_lateral_accel)?;
        positive("lookahead_time", self.lookahead_time)?;
        positive("min_lookahead", self.min_lookahead)?;
        self.ego_model.validate().map_err(|e| AgentError::Option {
            field: "ego_model",
            reason: e.to_string(),
        })?;
        self.bev.validate()?;
        Ok(())
    }
}

/// Counters of an agent's episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AgentStats {
    /// Control steps.
    pub steps: u64,
    /// Steps the planner or renderer failed on (the agent braked instead).
    pub failures: u64,
    /// Steps planned with each situation's weights: drive, stop at red, turn.
    pub situations: [u64; 3],
    /// Steps on which the [`ActionPrior`] offered the planner a sequence.
    pub prior_steps: u64,
}

/// What a recorder sees after each control step (for GIFs and timelapses).
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Simulation time, s.
    pub t: f64,
    /// The ego in the world frame.
    pub ego: EgoState,
    /// The BEV the plan was made on.
    pub frame: &'a BevFrame,
    /// Its configuration.
    pub config: &'a BevConfig,
    /// The plan (trajectory in the BEV's ego frame, per-class breakdown).
    pub plan: &'a Plan,
    /// The target, ego frame.
    pub target: Target,
    /// The control sent.
    pub control: Control,
    /// The desired speed of this step, m/s.
    pub desired_speed: f64,
    /// The weight set the rule picked.
    pub situation: Situation,
    /// The heatmap parameters (to draw the heatmaps).
    pub cost: &'a CostParams,
}

/// A recorder called after every control step.
pub type Recorder = Box<dyn FnMut(&Snapshot<'_>)>;

/// A driving agent around one of the planners (see the module docs).
pub struct PlannerAgent {
    cfg: AgentConfig,
    /// Predicts the horizon's frames; without it the planner sees the last frame repeated.
    predictor: Option<Box<dyn WorldPredictor>>,
    /// Proposes the planner's initial sequence each step (issue #9's policy prior).
    prior: Option<Box<dyn ActionPrior>>,
    /// The name the agent reports when it is not its planner's.
    name: Option<&'static str>,
    /// The predictor's frames, `T × C × H × W`.
    predicted: Vec<u8>,
    /// The prior's sequence, `T` actions.
    prior_seq: Vec<[f64; 2]>,
    /// A copy of the planner's weight rule, to report the situation of each step.
    rule: RouteSituationalWeights,
    planner: Box<dyn Planner + Send>,
    view: Option<SimView>,
    script: Option<ScriptedActors>,
    recorder: Option<Recorder>,
    stats: AgentStats,
    last_error: Option<String>,
    /// Whether the last executed plan braked.
    braking: bool,
}

/// Horizon of the planner agents' plans (steps of 0.05 s; every planner's default).
pub const PLAN_HORIZON: usize = 10;

/// Predicts the world over a planner agent's horizon (SPEC §5: the cost is evaluated against
/// either the last frame repeated or a sequence of predicted frames). Implemented by the learned
/// world model in `tarmac-learn`; this crate only calls it.
pub trait WorldPredictor: Send {
    /// Called every control step with the simulator world and the agent's current dense frame
    /// (`current`, in the ego frame of now). Writes `horizon` frames of `current`'s shape into
    /// `out` (frame-major, 0/1 bytes, in the ego frame of now: the cost places the predicted ego
    /// poses in that frame) and returns `true`; returns `false` when it has nothing to offer, and
    /// the agent then plans on the repeated frame.
    fn predict(
        &mut self,
        world: &SimWorld,
        current: &BevView<'_>,
        horizon: usize,
        out: &mut Vec<u8>,
    ) -> Result<bool, AgentError>;
}

/// Proposes an initial action sequence for the planner each control step (SPEC §5 hybrids; the
/// policy prior of issue #9: "policy + MPC", the policy's sequence as the planner's initialisation,
/// as TD-MPC seeds its planner with its policy). Implemented by the learned policy in
/// `tarmac-learn`; this crate only calls it.
pub trait ActionPrior: Send {
    /// Called every control step, after the standstill restart and before planning, with the
    /// simulator world, the planner's start state in the ego frame (`[0, 0, 0, v]`), the target
    /// in the ego frame, the step's desired speed (m/s) and the planner's horizon. Writes
    /// `horizon` model actions `(acc, steer)` into `out` and returns `true`; the planner then
    /// starts from them where they cost less than its own start ([`Planner::set_prior`]). Returns
    /// `false` when it has nothing to offer. A sequence of another length fails the step (the agent
    /// brakes and counts a failure).
    fn propose(
        &mut self,
        world: &SimWorld,
        state: &State,
        target: &Target,
        desired_speed: f64,
        horizon: usize,
        out: &mut Vec<[f64; 2]>,
    ) -> Result<bool, AgentError>;
}

/// The pedestrian weight of every set: the thesis's 10 per pixel, scaled by the ratio of a car's
/// BEV area to a pedestrian's (4.9 m × 2.1 m against a 0.3 m disc, ≈ 36): with 10 a pedestrian
/// of seven pixels costs less than a metre of target pull and the ego drives into it.
pub const PEDESTRIAN_WEIGHT: f64 = 360.0;

/// The steer-jerk weight of every set (the thesis's is 10). The simulated car's steering lags
/// (0.1 s actuator, 1.2 rad/s rate limit) where the kinematic model's is instant, and with 10 the
/// plans switch lock to lock and the closed loop weaves across the lane with a period of about a
/// second; 100 damps it (driving scores on four random Town01 routes 59–98 → 97–99).
pub const STEER_JERK_WEIGHT: f64 = 100.0;

/// Speed under which the ego counts as standing, m/s.
const STANDSTILL: f64 = 0.1;

/// The steer magnitude whose kinematic lateral acceleration `v²·tan(δ)/L` is
/// [`AgentConfig::max_lateral_accel`] at speed `v` (full lock at low speed): the planner agents'
/// steer limit (module docs), public so that other agents drive with the same limit.
pub fn steer_limit(cfg: &AgentConfig, v: f64) -> f64 {
    let m = &cfg.ego_model;
    if v < 0.5 {
        return 1.0;
    }
    let delta = (m.wheelbase * cfg.max_lateral_accel / (v * v)).atan();
    (delta / m.steer_gain).clamp(0.05, 1.0)
}

/// The desired speed at route distance `dist` for the ego now at speed `v` (module docs).
fn desired_speed(cfg: &AgentConfig, route: &Route, dist: f64, v: f64) -> f64 {
    let pts = &route.points;
    let reach = 10.0 + v * v / (2.0 * 3.0);
    let start = pts.partition_point(|p| p.dist < dist);
    let mut kappa: f64 = 0.0;
    let mut k = start;
    while k + 4 < pts.len() && pts[k].dist < dist + reach {
        let ds = pts[k + 4].dist - pts[k].dist;
        if ds > 1.0 {
            kappa = kappa.max(wrap_angle(pts[k + 4].yaw - pts[k].yaw).abs() / ds);
        }
        k += 1;
    }
    let cap = if kappa > 1e-6 {
        (cfg.lateral_accel / kappa).sqrt()
    } else {
        f64::INFINITY
    };
    cfg.cruise_speed.min(cap).max(1.5)
}

/// The planner agents' target rule (module docs, [`AgentConfig::target`]): the world-frame target
/// `(x, y, yaw)` and the desired speed `v_des` of this step; `None` when the world has no route
/// (or, with [`TargetMode::Sparse`], the observation no sparse target). Public so that other agents
/// (the learned policy) aim at the same targets as [`PlannerAgent`].
pub fn route_target(cfg: &AgentConfig, obs: &Observation<'_>) -> Option<([f64; 3], f64)> {
    let world = obs.world;
    let route = world.route()?;
    let dist = world.monitor().map_or(0.0, |m| m.progress().1);
    let v_des = desired_speed(cfg, route, dist, obs.ego.v);
    let target = match cfg.target {
        TargetMode::Sparse => {
            let t = obs.target?;
            [t.x, t.y, t.yaw]
        }
        TargetMode::Lookahead => {
            let ahead = (cfg.lookahead_time * v_des).max(cfg.min_lookahead);
            let pts = &route.points;
            // Progress is the last passed waypoint; measure the look-ahead from the ego's own
            // projection, which is within a waypoint spacing of it.
            let s = dist + ahead;
            let k = pts.partition_point(|p| p.dist < s).min(pts.len() - 1);
            let p = &pts[k];
            [p.x, p.y, p.yaw]
        }
    };
    Some((target, v_des))
}

/// A world-frame target `(x, y, yaw)` in the ego frame of `ego` (module docs, "Frames and signs"):
/// `R(−ψ)·(x − x_ego, y − y_ego)` with heading `wrap(yaw − ψ)`.
pub fn target_in_ego_frame(ego: &EgoState, world_target: [f64; 3]) -> Target {
    let (sn, cs) = ego.yaw.sin_cos();
    let (dx, dy) = (world_target[0] - ego.x, world_target[1] - ego.y);
    Target {
        x: cs * dx + sn * dy,
        y: -sn * dx + cs * dy,
        yaw: Some(wrap_angle(world_target[2] - ego.yaw)),
    }
}

/// The planner agents' safety layers (module docs) applied to a model action `(acc, steer)` at
/// speed `v` with desired speed `v_des`: the throttle is cut above `v_des` (braking stays), the
/// steer is clamped to [`steer_limit`], and the result maps to the simulator's control by
/// [`Control::from_action`]. Public so that other agents drive with the same layers.
pub fn governed_control(cfg: &AgentConfig, action: [f64; 2], v: f64, v_des: f64) -> Control {
    let [mut acc, steer] = action;
    if v > v_des {
        acc = acc.min(0.0);
    }
    let limit = steer_limit(cfg, v);
    Control::from_action(acc, steer.clamp(-limit, limit))
}

impl std::fmt::Debug for PlannerAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerAgent")
            .field("cfg", &self.cfg)
            .field("predictor", &self.predictor.is_some())
            .field("prior", &self.prior.is_some())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl PlannerAgent {
    /// An agent with `cfg` (validated).
    pub fn new(cfg: AgentConfig) -> Result<PlannerAgent, AgentError> {
        cfg.validate()?;
        let model = cfg.ego_model;
        let weights = Box::new(RouteSituationalWeights {
            sets: cfg.weights.clone(),
        });
        let rule = RouteSituationalWeights {
            sets: cfg.weights.clone(),
        };
        let planner: Box<dyn Planner + Send> = match cfg.planner {
            PlannerKind::Mpc => Box::new(GradientMpc::new(
                model,
                cfg.cost,
                weights,
                MpcConfig::default(),
            )?),
            PlannerKind::GradCem => Box::new(GradCem::new(
                model,
                cfg.cost,
                weights,
                GradCemConfig {
                    seed: cfg.seed,
                    ..GradCemConfig::default()
                },
            )?),
            PlannerKind::Mppi => Box::new(Mppi::new(
                model,
                cfg.cost,
                weights,
                MppiConfig {
                    seed: cfg.seed,
                    ..MppiConfig::default()
                },
            )?),
        };
        Ok(PlannerAgent {
            cfg,
            predictor: None,
            prior: None,
            name: None,
            predicted: Vec::new(),
            prior_seq: Vec::new(),
            rule,
            planner,
            view: None,
            script: None,
            recorder: None,
            stats: AgentStats::default(),
            last_error: None,
            braking: false,
        })
    }

    /// Adds scripted actors the agent sees in its BEV (the scenario tests' workaround for a
    /// simulator without scripted actors, see [`crate::script`]).
    pub fn with_script(mut self, script: ScriptedActors) -> PlannerAgent {
        self.script = Some(script);
        self
    }

    /// Plans against `predictor`'s frames instead of the last frame repeated (SPEC §5), and
    /// reports itself as `name` (combines with [`PlannerAgent::with_prior`]: the name given last
    /// is reported).
    pub fn with_predictor(
        mut self,
        name: &'static str,
        predictor: Box<dyn WorldPredictor>,
    ) -> PlannerAgent {
        self.predictor = Some(predictor);
        self.name = Some(name);
        self
    }

    /// Offers the planner `prior`'s sequence as an initial sequence each step ([`ActionPrior`]),
    /// and reports itself as `name`. Combines with [`PlannerAgent::with_predictor`]; of the two
    /// names, the one given last is reported.
    pub fn with_prior(mut self, name: &'static str, prior: Box<dyn ActionPrior>) -> PlannerAgent {
        self.prior = Some(prior);
        self.name = Some(name);
        self
    }

    /// Calls `recorder` after every control step.
    pub fn set_recorder(&mut self, recorder: Recorder) {
        self.recorder = Some(recorder);
    }

    /// Removes the recorder.
    pub fn clear_recorder(&mut self) {
        self.recorder = None;
    }

    /// The settings.
    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }

    /// The episode's counters.
    pub fn stats(&self) -> AgentStats {
        self.stats
    }

    /// The last planner or renderer error, if any step failed.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    fn step(&mut self, obs: &Observation<'_>) -> Result<Control, AgentError> {
        let world: &SimWorld = obs.world;
        if !self.view.as_ref().is_some_and(|v| v.is_for(world.roads())) {
            self.view = Some(SimView::new(world.roads(), self.cfg.bev.clone())?);
            self.planner.reset();
        }
        let Some(view) = self.view.as_mut() else {
            return Ok(Control::BRAKE);
        };
        if !view.render(world, self.script.as_ref())? {
            return Ok(Control::BRAKE);
        }
        let Some((tw, v_des)) = route_target(&self.cfg, obs) else {
            return Ok(Control::BRAKE);
        };
        let ego = obs.ego;
        let target = target_in_ego_frame(&ego, tw);
        let state = [0.0, 0.0, 0.0, ego.v.max(0.0)];
        if ego.v < STANDSTILL && self.braking {
            // At rest a braking plan has no gradient through the speed (`max(0, v + a·dt)` is flat
            // for `a < 0`), so a warm start from it could never find the throttle again.
            self.planner.reset();
        }
        if let Some(prior) = self.prior.as_mut()
            && prior.propose(
                world,
                &state,
                &target,
                v_des,
                PLAN_HORIZON,
                &mut self.prior_seq,
            )?
        {
            self.planner.set_prior(&self.prior_seq);
            self.stats.prior_steps += 1;
        }
        let Some(view) = self.view.as_ref() else {
            return Ok(Control::BRAKE);
        };
        let dense = view.dense()?;
        let situation = self.rule.classify(&WeightContext {
            state: &state,
            frame: &dense,
            target: &target,
        });
        self.stats.situations[match situation {
            Situation::Drive => 0,
            Situation::StopAtRed => 1,
            Situation::Turn => 2,
        }] += 1;
        let predicted = match self.predictor.as_mut() {
            Some(p) => p.predict(world, &dense, PLAN_HORIZON, &mut self.predicted)?,
            None => false,
        };
        let views: Vec<BevView<'_>> = if predicted {
            let n = dense.data().len();
            self.predicted
                .chunks_exact(n)
                .map(|f| {
                    BevView::new(
                        f,
                        dense.channels(),
                        dense.height(),
                        dense.width(),
                        dense.meters_per_pixel(),
                    )
                })
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        let cost_world = if predicted {
            World::Predicted(&views)
        } else {
            World::Repeated(dense)
        };
        let plan = self.planner.plan(&state, &cost_world, &target)?;
        self.braking = plan.first_action[0] < 0.0;
        let control = governed_control(&self.cfg, plan.first_action, ego.v, v_des);
        if let Some(rec) = self.recorder.as_mut() {
            rec(&Snapshot {
                t: obs.t,
                ego,
                frame: view.frame(),
                config: view.config(),
                plan,
                target,
                control,
                desired_speed: v_des,
                situation,
                cost: &self.cfg.cost,
            });
        }
        Ok(control)
    }
}

impl Agent for PlannerAgent {
    fn name(&self) -> &str {
        self.name.unwrap_or(self.cfg.planner.name())
    }

    /// Plans and returns the first action as a control; on a planner or renderer error (which
    /// valid worlds do not produce) it brakes and counts the failure, never panics.
    fn act(&mut self, obs: &Observation<'_>) -> Control {
        self.stats.steps += 1;
        match self.step(obs) {
            Ok(c) => c,
            Err(e) => {
                self.stats.failures += 1;
                self.last_error = Some(e.to_string());
                Control::BRAKE
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Offers `len` actions `(acc, 0)` every step and counts the calls.
    struct ConstantPrior {
        acc: f64,
        len: usize,
        calls: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    }

    impl ActionPrior for ConstantPrior {
        fn propose(
            &mut self,
            _world: &SimWorld,
            state: &State,
            target: &Target,
            desired_speed: f64,
            horizon: usize,
            out: &mut Vec<[f64; 2]>,
        ) -> Result<bool, AgentError> {
            assert_eq!(state[..3], [0.0; 3], "the start state is in the ego frame");
            assert!(target.x > 0.0 && desired_speed > 0.0 && horizon == PLAN_HORIZON);
            self.calls
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            out.clear();
            out.resize(self.len, [self.acc, 0.0]);
            Ok(true)
        }
    }

    /// Drives `steps` steps on a Town01 route without traffic; returns the agent and each step's
    /// planned sequence.
    fn drive(prior: Option<ConstantPrior>, steps: usize) -> (PlannerAgent, Vec<Vec<[f64; 2]>>) {
        use std::sync::{Arc, Mutex, OnceLock};
        use tarmac_map::RoadNetwork;
        use tarmac_route::RoutePlanner;
        use tarmac_sim::roads::Roads;
        use tarmac_sim::scenario::Scenario;
        static TOWN: OnceLock<(Arc<Roads>, Route)> = OnceLock::new();
        let (roads, route) = TOWN.get_or_init(|| {
            let net = Arc::new(
                RoadNetwork::from_file(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/../../assets/maps/Town01.xodr"
                ))
                .expect("Town01"),
            );
            let route = RoutePlanner::new(Arc::clone(&net))
                .sample_route(0, 300.0, 800.0)
                .expect("route");
            (Arc::new(Roads::new(net)), route)
        });
        let scenario = Scenario {
            vehicles: Some(0),
            pedestrians: Some(0),
            ..Scenario::default()
        };
        let mut world =
            SimWorld::new(Arc::clone(roads), &scenario, 7, Some(route.clone())).expect("world");
        let mut agent =
            PlannerAgent::new(AgentConfig::new(PlannerKind::Mpc).expect("config")).expect("agent");
        if let Some(p) = prior {
            agent = agent.with_prior("mpc-prior", Box::new(p));
        }
        let plans = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&plans);
        agent.set_recorder(Box::new(move |s: &Snapshot<'_>| {
            sink.lock().expect("lock").push(s.plan.actions.clone());
        }));
        for _ in 0..steps {
            let obs = Observation::of(&world).expect("observation");
            let control = agent.act(&obs);
            world.step(control);
        }
        agent.clear_recorder();
        let plans = std::mem::take(&mut *plans.lock().expect("lock"));
        (agent, plans)
    }

    /// The prior is asked every step, reaches the planner (the plans change) and is counted; a
    /// prior of the wrong length fails the steps.
    #[test]
    fn action_prior_is_asked_each_step_and_reaches_the_planner() {
        let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let prior = |acc, len| ConstantPrior {
            acc,
            len,
            calls: std::sync::Arc::clone(&calls),
        };
        let (plain, plain_plans) = drive(None, 4);
        let (primed, primed_plans) = drive(Some(prior(1.0, PLAN_HORIZON)), 4);
        assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), 4);
        assert_eq!(primed.stats().prior_steps, 4);
        assert_eq!(plain.stats().prior_steps, 0);
        assert_eq!(primed.stats().failures, 0, "{:?}", primed.last_error());
        assert_eq!(primed.name(), "mpc-prior");
        assert_eq!(plain_plans.len(), 4);
        assert_ne!(
            plain_plans[0], primed_plans[0],
            "the full-throttle prior beats zeros from a standstill and changes the plan"
        );
        let (bad, _) = drive(Some(prior(0.5, 3)), 2);
        assert_eq!(bad.stats().failures, 2);
        assert!(
            bad.last_error().is_some_and(|e| e.contains("prior")),
            "{:?}",
            bad.last_error()
        );
    }

    /// A target ahead and to the left of a rotated ego lands at positive x and y in its frame.
    #[test]
    fn target_in_ego_frame_rotates_and_wraps() {
        let ego = EgoState {
            x: 10.0,
            y: 5.0,
            yaw: std::f64::consts::FRAC_PI_2,
            v: 3.0,
        };
        // 4 m along the ego's heading (+y in the world) and 1 m to its left (−x in the world).
        let t = target_in_ego_frame(&ego, [9.0, 9.0, -3.0]);
        assert!(
            (t.x - 4.0).abs() < 1e-12 && (t.y - 1.0).abs() < 1e-12,
            "{t:?}"
        );
        let yaw = t.yaw.expect("heading");
        assert!((yaw - wrap_angle(-3.0 - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
        assert!((-std::f64::consts::PI..=std::f64::consts::PI).contains(&yaw));
    }

    /// The governor cuts throttle above v_des but keeps brake, and the steer is clamped.
    #[test]
    fn governed_control_applies_both_layers() {
        let cfg = AgentConfig::new(PlannerKind::Mpc).expect("config");
        let fast = governed_control(&cfg, [0.8, 1.0], 8.0, 7.0);
        assert_eq!(fast.throttle, 0.0);
        let limit = steer_limit(&cfg, 8.0);
        assert!(limit < 1.0);
        assert!((fast.steer - limit).abs() < 1e-12, "{fast:?}");
        assert_eq!(
            governed_control(&cfg, [-0.5, 0.0], 8.0, 7.0),
            Control::from_action(-0.5, 0.0)
        );
        assert_eq!(
            governed_control(&cfg, [0.8, -1.0], 3.0, 7.0),
            Control::from_action(0.8, -steer_limit(&cfg, 3.0))
        );
        assert_eq!(steer_limit(&cfg, 0.2), 1.0);
    }

    /// The horizon of predicted frames is every planner's horizon.
    #[test]
    fn plan_horizon_is_the_planners_horizon() {
        assert_eq!(
            super::PLAN_HORIZON,
            tarmac_plan::MpcConfig::default().horizon
        );
        assert_eq!(
            super::PLAN_HORIZON,
            tarmac_plan::GradCemConfig::default().horizon
        );
        assert_eq!(
            super::PLAN_HORIZON,
            tarmac_plan::MppiConfig::default().horizon
        );
    }
}
