//! The planning agents: each control step they read the percept's BEV, aim at the percept's
//! route target, plan with a planner over the differentiable cost (last frame repeated over the
//! horizon, as the thesis's MPC ran "for computational efficiency", §5.2.4) and execute the first
//! action through the drive rules' safety layers ([`tarmac_drive::rules`]).
//!
//! A planner agent is a [`Driver`]: it sees the [`Percept`] and nothing else of the world. The
//! planner comes from a [`PlannerSpec`] (name, description, constructor), so that adding a
//! planner agent is one [`tarmac_plan::Planner`] implementation plus one [`PlannerSpec`] in
//! [`crate::PLANNERS`].
//!
//! # Around the plan
//! - **Standstill restart**: at rest a braking plan has no gradient through the speed
//!   (`v = max(0, v + a·dt)` is flat for `a < 0`), so a warm start from it never finds the
//!   throttle again (a local optimum like thesis Fig. 5.8); when the ego stands and last braked,
//!   the planner starts from zeros.
//! - A [`WorldPredictor`] ([`PlannerAgent::with_predictor`]) may replace the repeated frame by
//!   predicted frames (SPEC §5).
//! - An [`ActionPrior`] ([`PlannerAgent::with_prior`]) may propose the planner's initial sequence
//!   each step (a learned policy's: "policy + MPC", issue #9); the planner keeps it where it costs
//!   less than its own warm start ([`Planner::set_prior`]).
//!
//! Why the defaults are what they are: the look-ahead target and the steer limit are discussed in
//! [`tarmac_drive::rules`]; the weight changes in [`AgentConfig::lane_keeping`].

use tarmac_bev::{BevConfig, BevFrame};
use tarmac_cost::residual::PAST_ACTIONS;
use tarmac_cost::{
    Action, BevView, CostParams, EgoModel, EgoModelError, KinematicBicycle, ResidualBicycle,
    ResidualEgo, Situation, SituationalWeights, State, StepJacobian, Target, World,
};
use tarmac_drive::{
    DriveRules, Driver, Percept, PerceptConfig, Recovery, RouteSituationalWeights, ScriptedActors,
};
use tarmac_plan::{Plan, PlanError, Planner};
use tarmac_sim::Control;
use tarmac_sim::world::EgoState;

use crate::error::AgentError;

/// The ego model a planner agent plans with: the kinematic bicycle, or the residual model whose
/// memory the agent fills with the actions it executed.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanningEgo {
    /// The kinematic bicycle (SPEC §3).
    Bicycle(KinematicBicycle),
    /// The bicycle plus an MLP correction over the recent actions ([`tarmac_cost::residual`]).
    Residual(Box<ResidualEgo>),
}

/// Forwards every call to the model inside.
macro_rules! forward {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            PlanningEgo::Bicycle($m) => $e,
            PlanningEgo::Residual($m) => $e,
        }
    };
}

impl EgoModel for PlanningEgo {
    fn step(&self, s: &State, a: &Action) -> State {
        forward!(self, m => m.step(s, a))
    }
    fn step_with_jacobian(&self, s: &State, a: &Action) -> (State, StepJacobian) {
        forward!(self, m => m.step_with_jacobian(s, a))
    }
    fn num_params(&self) -> usize {
        forward!(self, m => m.num_params())
    }
    fn params(&self) -> Vec<f64> {
        forward!(self, m => m.params())
    }
    fn param_names(&self) -> &'static [&'static str] {
        forward!(self, m => m.param_names())
    }
    fn set_params(&mut self, p: &[f64]) -> Result<(), EgoModelError> {
        forward!(self, m => m.set_params(p))
    }
    fn param_jacobian(&self, s: &State, a: &Action, out: &mut [[f64; 4]]) {
        forward!(self, m => m.param_jacobian(s, a, out))
    }
    fn memory(&self) -> usize {
        forward!(self, m => m.memory())
    }
    fn executed(&self) -> &[Action] {
        forward!(self, m => m.executed())
    }
    fn set_executed(&mut self, executed: &[Action]) {
        forward!(self, m => m.set_executed(executed))
    }
    fn step_after(&self, s: &State, a: &Action, past: &[Action]) -> State {
        forward!(self, m => m.step_after(s, a, past))
    }
    fn step_after_with_jacobian(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        dpast: &mut [[[f64; 2]; 4]],
    ) -> (State, StepJacobian) {
        forward!(self, m => m.step_after_with_jacobian(s, a, past, dpast))
    }
    fn record_len(&self) -> usize {
        forward!(self, m => m.record_len())
    }
    fn step_after_recorded(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        record: &mut [f32],
    ) -> State {
        forward!(self, m => m.step_after_recorded(s, a, past, record))
    }
    fn step_vjp(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        record: &[f32],
        lam: &State,
        dpast: &mut [Action],
    ) -> (State, Action) {
        forward!(self, m => m.step_vjp(s, a, past, record, lam, dpast))
    }
}

/// What a [`PlannerSpec`]'s constructor gets.
pub struct PlannerSettings {
    /// The ego forward model.
    pub model: PlanningEgo,
    /// Heatmap and discount.
    pub cost: CostParams,
    /// The weight rule (the situational sets keyed on the route's stop line).
    pub weights: Box<dyn tarmac_cost::WeightFunction + Send>,
    /// The episode's seed (the sampling planners' RNG).
    pub seed: u64,
}

/// A planner the agents can drive with: its agent name, a one-line description and its
/// constructor.
#[derive(Clone, Copy)]
pub struct PlannerSpec {
    /// The agent name (`mpc`, `gradcem`, ...).
    pub name: &'static str,
    /// One line for `tarmac agents`.
    pub description: &'static str,
    /// Builds the planner.
    pub build: fn(PlannerSettings) -> Result<Box<dyn Planner + Send>, PlanError>,
}

impl std::fmt::Debug for PlannerSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlannerSpec")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

/// Settings of a [`PlannerAgent`]. Defaults: see each field.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// The planner.
    pub planner: PlannerSpec,
    /// Target, desired speed, safety layers and the situation rule (default:
    /// [`DriveRules::default`]). `rules.situation` is the one rule the agent uses: for the
    /// percept's situation and for the planner's choice of weight set.
    pub rules: DriveRules,
    /// Seed of the sampling planners.
    pub seed: u64,
    /// The BEV (default: SPEC §1's 12 × 192 × 192 at 0.2 m/px).
    pub bev: BevConfig,
    /// The ego forward model (default: the shipped `assets/models/ego/ego.json`); the drive
    /// rules' steer limit reads it.
    pub ego_model: KinematicBicycle,
    /// Plan with this residual model (the bicycle plus an MLP over the recent actions) instead of
    /// `ego_model` (default: none).
    pub residual_ego: Option<ResidualBicycle>,
    /// The weights: the thesis code's situational drive / stop / turn sets (default: the cost
    /// crate's [`SituationalWeights`] with [`AgentConfig::lane_keeping`] applied), chosen each step
    /// by [`RouteSituationalWeights`] under `rules.situation` (the sets' own `rule` is replaced by
    /// it).
    pub weights: SituationalWeights,
    /// Heatmap and discount (default: the thesis code's).
    pub cost: CostParams,
    /// Scripted actors drawn into the agent's BEV (the scenario tests', see
    /// [`tarmac_drive::script`]; empty: none).
    pub script: ScriptedActors,
}

impl AgentConfig {
    /// The defaults for `planner` (see the fields), with the shipped ego model.
    pub fn new(planner: PlannerSpec) -> Result<AgentConfig, AgentError> {
        Ok(AgentConfig {
            planner,
            rules: DriveRules::default(),
            seed: 0,
            bev: BevConfig::default(),
            ego_model: crate::shipped_ego_model()?,
            residual_ego: None,
            weights: Self::default_weights(),
            cost: CostParams::default(),
            script: ScriptedActors::default(),
        })
    }

    /// The cost crate's situational weight sets with [`AgentConfig::lane_keeping`] applied:
    /// what every planner agent plans with.
    pub fn default_weights() -> SituationalWeights {
        let mut weights = SituationalWeights::default();
        Self::lane_keeping(&mut weights);
        weights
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
        self.rules.validate()?;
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
    /// Recovery manoeuvres started ([`tarmac_drive::Recovery`]).
    pub recoveries: u64,
    /// Steps the recovery manoeuvre drove (the planner did not plan).
    pub recovery_steps: u64,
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
    planner: Box<dyn Planner + Send>,
    recorder: Option<Recorder>,
    stats: AgentStats,
    last_error: Option<String>,
    /// Whether the last executed plan braked.
    braking: bool,
    /// The model actions of the controls sent, newest first (the memory of a residual ego model).
    executed: Vec<Action>,
    /// The recovery manoeuvre ([`tarmac_drive::HandRules::recovery`]).
    recovery: Recovery,
}

/// Horizon of the planner agents' plans (steps of 0.05 s; every planner's default).
pub const PLAN_HORIZON: usize = 10;

/// Predicts the world over a planner agent's horizon (SPEC §5: the cost is evaluated against
/// either the last frame repeated or a sequence of predicted frames). Implemented by the learned
/// world model in `tarmac-learn`; this crate only calls it.
pub trait WorldPredictor: Send {
    /// The frame the predictor reads from the percept besides the agent's (its own size,
    /// resolution and channels), if any.
    fn frame(&self) -> Option<BevConfig>;

    /// Called every control step with the percept and the agent's current dense frame
    /// (`current`, in the ego frame of now). Writes `horizon` frames of `current`'s shape into
    /// `out` (frame-major, 0/1 bytes, in the ego frame of now: the cost places the predicted ego
    /// poses in that frame) and returns `true`; returns `false` when it has nothing to offer, and
    /// the agent then plans on the repeated frame.
    fn predict(
        &mut self,
        percept: &Percept<'_>,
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
    /// The frame the prior reads from the percept besides the agent's, if any.
    fn frame(&self) -> Option<BevConfig>;

    /// Called every control step, after the standstill restart and before planning, with the
    /// percept, the planner's start state in the ego frame (`[0, 0, 0, v]`), the target in the ego
    /// frame, the step's desired speed (m/s) and the planner's horizon. Writes `horizon` model
    /// actions `(acc, steer)` into `out` and returns `true`; the planner then starts from them
    /// where they cost less than its own start ([`Planner::set_prior`]). Returns `false` when it
    /// has nothing to offer. A sequence of another length fails the step (the agent brakes and
    /// counts a failure).
    fn propose(
        &mut self,
        percept: &Percept<'_>,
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
/// plans switch lock to lock and the closed loop weaves across the lane; 100 damps it.
pub const STEER_JERK_WEIGHT: f64 = 100.0;

/// Speed under which the ego counts as standing, m/s.
const STANDSTILL: f64 = 0.1;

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
        let model = match &cfg.residual_ego {
            Some(r) => {
                PlanningEgo::Residual(Box::new(ResidualEgo::fast(r.clone()).map_err(|e| {
                    AgentError::Option {
                        field: "residual_ego",
                        reason: e.to_string(),
                    }
                })?))
            }
            None => PlanningEgo::Bicycle(cfg.ego_model),
        };
        let planner = (cfg.planner.build)(PlannerSettings {
            model,
            cost: cfg.cost,
            weights: Box::new(RouteSituationalWeights {
                sets: SituationalWeights {
                    rule: cfg.rules.situation,
                    ..cfg.weights.clone()
                },
            }),
            seed: cfg.seed,
        })?;
        Ok(PlannerAgent {
            cfg,
            predictor: None,
            prior: None,
            name: None,
            predicted: Vec::new(),
            prior_seq: Vec::new(),
            planner,
            recorder: None,
            stats: AgentStats::default(),
            last_error: None,
            braking: false,
            executed: Vec::new(),
            recovery: Recovery::default(),
        })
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

    /// Reports itself as `name` (an agent built from other settings than its planner's
    /// defaults, such as learned weights).
    pub fn named(mut self, name: &'static str) -> PlannerAgent {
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
        AgentStats {
            recoveries: self.recovery.manoeuvres(),
            ..self.stats
        }
    }

    /// The last planner or renderer error, if any step failed.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    fn step(&mut self, percept: &Percept<'_>) -> Result<Control, AgentError> {
        if percept.new_map {
            self.planner.reset();
            self.executed.clear();
        }
        let Some(route) = percept.route else {
            return Ok(Control::BRAKE);
        };
        let ego = percept.ego;
        let (target, v_des) = (route.target, route.desired_speed);
        let state = percept.ego_frame_state();
        if ego.v.abs() < STANDSTILL && self.braking {
            // At rest a braking plan has no gradient through the speed (`max(0, v + a·dt)` is flat
            // for `a < 0`), so a warm start from it could never find the throttle again.
            self.planner.reset();
        }
        if let Some(prior) = self.prior.as_mut()
            && prior.propose(
                percept,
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
        let main = percept.main();
        let dense = main.dense()?;
        let situation = route.situation;
        self.stats.situations[match situation {
            Situation::Drive => 0,
            Situation::StopAtRed => 1,
            Situation::Turn => 2,
        }] += 1;
        let predicted = match self.predictor.as_mut() {
            Some(p) => p.predict(percept, &dense, PLAN_HORIZON, &mut self.predicted)?,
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
        self.planner.set_executed(&self.executed);
        let plan = self.planner.plan(&state, &cost_world, &target)?;
        self.braking = plan.first_action[0] < 0.0;
        let control = self.cfg.rules.governed_control(
            &self.cfg.ego_model,
            plan.first_action,
            ego.v,
            v_des,
            route.stop_in_m,
        );
        if let Some(rec) = self.recorder.as_mut() {
            rec(&Snapshot {
                t: percept.t,
                ego,
                frame: main.packed(),
                config: main.config(),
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

impl Driver for PlannerAgent {
    fn name(&self) -> &str {
        self.name.unwrap_or(self.cfg.planner.name)
    }

    /// The agent's frame first, then the predictor's and the prior's.
    fn perception(&self) -> PerceptConfig {
        let mut p = PerceptConfig {
            frames: vec![self.cfg.bev.clone()],
            rules: self.cfg.rules.clone(),
            script: self.cfg.script.clone(),
        };
        let extra = [
            self.predictor.as_ref().and_then(|x| x.frame()),
            self.prior.as_ref().and_then(|x| x.frame()),
        ];
        for frame in extra.into_iter().flatten() {
            p.request(frame);
        }
        p
    }

    /// Plans and returns the first action as a control; on a planner or renderer error (which
    /// valid worlds do not produce) it brakes and counts the failure, never panics.
    fn drive(&mut self, percept: &Percept<'_>) -> Control {
        self.stats.steps += 1;
        let recovering = if self.cfg.rules.hand.recovery {
            self.recovery.step(percept)
        } else {
            None
        };
        let control = if let Some(c) = recovering {
            // The warm start and the braking flag predate the manoeuvre.
            self.planner.reset();
            self.braking = false;
            self.stats.recovery_steps += 1;
            c
        } else {
            match self.step(percept) {
                Ok(c) => c,
                Err(e) => {
                    self.stats.failures += 1;
                    self.last_error = Some(e.to_string());
                    Control::BRAKE
                }
            }
        };
        self.executed
            .insert(0, [control.throttle - control.brake, control.steer]);
        self.executed.truncate(PAST_ACTIONS);
        control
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
        fn frame(&self) -> Option<BevConfig> {
            None
        }

        fn propose(
            &mut self,
            _percept: &Percept<'_>,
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

    /// What the recorder saw at one control step.
    struct Recorded {
        /// The planned sequence.
        actions: Vec<[f64; 2]>,
        /// The plan's first predicted state.
        first: State,
        /// The ego's speed.
        v: f64,
        /// The control sent.
        control: Control,
    }

    /// Gradient MPC with the default settings, offered `prior` each step when given.
    fn mpc_agent(prior: Option<ConstantPrior>) -> PlannerAgent {
        let agent =
            PlannerAgent::new(AgentConfig::new(crate::MPC).expect("config")).expect("agent");
        match prior {
            Some(p) => agent.with_prior("mpc-prior", Box::new(p)),
            None => agent,
        }
    }

    /// Drives `agent` `steps` steps on a Town01 route without traffic; returns it and what its
    /// recorder saw each step.
    fn drive(agent: PlannerAgent, steps: usize) -> (PlannerAgent, Vec<Recorded>) {
        use std::sync::{Arc, Mutex, OnceLock};
        use tarmac_drive::Perceiving;
        use tarmac_map::RoadNetwork;
        use tarmac_route::Route;
        use tarmac_route::RoutePlanner;
        use tarmac_sim::agent::{Agent, Observation};
        use tarmac_sim::roads::Roads;
        use tarmac_sim::scenario::Scenario;
        use tarmac_sim::world::World as SimWorld;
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
        let mut agent = agent;
        let plans = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&plans);
        agent.set_recorder(Box::new(move |s: &Snapshot<'_>| {
            sink.lock().expect("lock").push(Recorded {
                actions: s.plan.actions.clone(),
                first: s.plan.trajectory[0],
                v: s.ego.v,
                control: s.control,
            });
        }));
        let mut agent = Perceiving::new(agent).expect("perceiver");
        for _ in 0..steps {
            let obs = Observation::of(&world).expect("observation");
            let control = agent.act(&obs);
            world.step(control);
        }
        let mut agent = agent.into_driver();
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
        let (plain, plain_plans) = drive(mpc_agent(None), 4);
        let (primed, primed_plans) = drive(mpc_agent(Some(prior(1.0, PLAN_HORIZON))), 4);
        assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), 4);
        assert_eq!(primed.stats().prior_steps, 4);
        assert_eq!(plain.stats().prior_steps, 0);
        assert_eq!(primed.stats().failures, 0, "{:?}", primed.last_error());
        assert_eq!(primed.name(), "mpc-prior");
        assert_eq!(plain_plans.len(), 4);
        assert_ne!(
            plain_plans[0].actions, primed_plans[0].actions,
            "the full-throttle prior beats zeros from a standstill and changes the plan"
        );
        let (bad, _) = drive(mpc_agent(Some(prior(0.5, 3))), 2);
        assert_eq!(bad.stats().failures, 2);
        assert!(
            bad.last_error().is_some_and(|e| e.contains("prior")),
            "{:?}",
            bad.last_error()
        );
    }

    /// The residual planner drives off, and plans each step after the actions it sent: its
    /// plan's first state is the residual model's step after the controls of the steps before.
    #[test]
    fn the_residual_planner_plans_after_the_actions_it_sent() {
        let residual = crate::shipped_residual_ego_model().expect("shipped model");
        let (agent, steps) = drive(
            crate::residual_mpc_agent(0, tarmac_drive::HandRules::default()).expect("agent"),
            60,
        );
        assert_eq!(agent.name(), crate::MPC_RESIDUAL);
        assert_eq!(agent.stats().failures, 0, "{:?}", agent.last_error());
        assert!(steps.last().expect("steps").v > 2.0, "it drives off");
        let mut model = ResidualEgo::fast(residual).expect("valid");
        let mut sent: Vec<Action> = Vec::new();
        for step in &steps {
            model.set_executed(&sent);
            let expect = model.step(&[0.0, 0.0, 0.0, step.v.max(0.0)], &step.actions[0]);
            assert_eq!(step.first, expect);
            let c = step.control;
            sent.insert(0, [c.throttle - c.brake, c.steer]);
            sent.truncate(PAST_ACTIONS);
        }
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
