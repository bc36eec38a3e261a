//! The trained policy driving (thesis §5.2.3, "During inference…"), and as the action prior of
//! gradient MPC (the multi-step refinement the thesis proposes as future work, as TD-MPC uses its
//! policy: `policy+mpc`).
//!
//! The policy is a [`Driver`]: it sees only the percept. Every control step the world model's
//! view of the drive ([`FrameHistory`]) takes the world model's channels of the percept's
//! 12-channel frame at the world model's resolution, the past encoder turns the last `N`
//! (ego-motion compensated) into the world features, the radar is read, the route target and
//! desired speed come from the drive rules ([`tarmac_drive::DriveRules`]), and the situation from
//! the route's weight rule on that frame (as in the training samples). The policy's action then
//! passes the same safety layers as the planner agents' plans
//! ([`tarmac_drive::DriveRules::governed_control`]: throttle cut above the desired speed, steer
//! limited to the lateral-acceleration bound), so that policy and MPC are compared on what they
//! decide, not on their guards.
//!
//! As a prior ([`PolicyPrior`]) the policy is unrolled over the planner's horizon through the
//! ego model, exactly as in training, and the planner starts from that sequence when it costs
//! less than its own shifted previous solution (`tarmac_plan::Planner::set_prior`).

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use tarmac_agents::{ActionPrior, AgentConfig, AgentError};
use tarmac_bev::{BevConfig, Channel};
use tarmac_cost::{Target, WeightContext, ego::KinematicBicycle};
use tarmac_drive::{DriveRules, Driver, Percept, PerceptConfig, RouteSituationalWeights};
use tarmac_sim::Control;

use crate::error::{LearnError, Result};
use crate::model::BurnBicycle;
use crate::policy::net::{
    Observation as PolicyObservation, PolicyNet, policy_input, radar_proximity, situation_one_hot,
};
use crate::policy::train::PolicyFile;
use crate::world::history::FrameHistory;
use crate::world::model::WorldModel;
use crate::world::train::WorldModelFile;

/// The policy with what it reads: its world model and that model's view of the drive.
pub struct PolicyDriver {
    net: PolicyNet,
    world: WorldModel,
    history: FrameHistory,
    ego: BurnBicycle,
    ego_model: KinematicBicycle,
    /// The grid the world features are pooled over.
    grid: usize,
    /// A full 12-channel frame at the world model's resolution, for the situation rule; the
    /// world model's channels are taken from it.
    full: BevConfig,
    /// Index in the full frame of each of the world model's channels.
    model_channels: Vec<usize>,
    /// Recompute the world features every this many control steps (1: every step).
    refresh: usize,
    /// Control steps observed, and the last features with the step they were computed at.
    steps: u64,
    features: Option<(u64, Tensor<2>)>,
    rule: RouteSituationalWeights,
    device: Device,
}

impl std::fmt::Debug for PolicyDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyDriver")
            .field("history", &self.history)
            .finish_non_exhaustive()
    }
}

impl PolicyDriver {
    /// Loads the policy in `dir` and the world model it was trained with (refused when that
    /// model's weights changed since), on the CPU inference device.
    pub fn load(dir: &Path) -> Result<Self> {
        let device = crate::inference_device();
        let (file, net) = PolicyFile::load(dir, &device)?;
        let world_dir = file.world_model_dir(dir)?;
        let (wfile, world): (WorldModelFile, WorldModel) =
            WorldModelFile::load(&world_dir, &device)?;
        let bad = |message: String| LearnError::Model {
            path: world_dir.join("world.json"),
            message,
        };
        let grid = file.train.samples.feature_grid.max(1);
        if 4 * wfile.model.width * grid * grid != file.net.features {
            return Err(bad(format!(
                "gives {} features on a {grid}×{grid} grid, the policy reads {}",
                4 * wfile.model.width * grid * grid,
                file.net.features
            )));
        }
        let channels = wfile
            .model
            .channels
            .iter()
            .map(|n| Channel::from_name(n).ok_or_else(|| bad(format!("unknown channel `{n}`"))))
            .collect::<Result<Vec<_>>>()?;
        let s = wfile.model.size;
        let model_channels = channels.iter().map(|c| c.index()).collect();
        let config = BevConfig::new(s, s, wfile.model.meters_per_pixel, channels)
            .map_err(|e| bad(e.to_string()))?;
        let history = FrameHistory::new(config, wfile.model.context, wfile.compensate);
        let ego_model = crate::shipped_ego_model()?;
        let full = BevConfig::new(s, s, wfile.model.meters_per_pixel, Channel::ALL.to_vec())
            .map_err(|e| bad(e.to_string()))?;
        Ok(Self {
            net,
            world,
            history,
            ego: BurnBicycle::new(&ego_model, &device),
            ego_model,
            grid,
            full,
            model_channels,
            refresh: 1,
            steps: 0,
            features: None,
            rule: RouteSituationalWeights {
                sets: AgentConfig::default_weights(),
            },
            device,
        })
    }

    /// Recomputes the world features only every `refresh` control steps (≥ 1) and reuses them in
    /// between; the frames are still taken every step, so each refresh sees the last `N`. The
    /// past encoder is most of a step's compute (its convolutions over `N` frames), so
    /// `refresh = 4` (features at 5 Hz) cuts the policy's cost to about a third.
    pub fn with_refresh(mut self, refresh: usize) -> Self {
        self.refresh = refresh.max(1);
        self
    }

    /// Takes this step's frame from `percept` and returns the fixed part of the policy's input,
    /// or `None` when the percept lacks the policy's frame (its driver did not ask for it).
    fn observe(
        &mut self,
        percept: &Percept<'_>,
        target: &Target,
        v_des: f64,
    ) -> std::result::Result<Option<PolicyObservation>, AgentError> {
        if percept.new_map {
            self.history.clear();
        }
        let Some(frame) = percept.frame(&self.full) else {
            return Ok(None);
        };
        let frame = frame.dense()?;
        let ego = percept.ego;
        self.history
            .push_from([ego.x, ego.y, ego.yaw], &frame, &self.model_channels);
        let situation = self.rule.classify(&WeightContext {
            state: &percept.ego_frame_state(),
            frame: &frame,
            target,
        });
        let step = self.steps;
        self.steps += 1;
        let features = match &self.features {
            Some((made, f)) if step - made < self.refresh as u64 => f.clone(),
            _ => {
                let context = self.history.context_tensors(&self.device);
                let f = self.world.past_features_of(&context, self.grid);
                self.features = Some((step, f.clone()));
                f
            }
        };
        let radar: Vec<f32> = percept.radar.iter().map(|&r| radar_proximity(r)).collect();
        let n = radar.len();
        let row = |v: Vec<f32>, w: usize| {
            Tensor::<2>::from_data(TensorData::new(v, [1, w]), &self.device)
        };
        let yaw = target.yaw.unwrap_or(0.0);
        Ok(Some(PolicyObservation {
            target: row(
                vec![target.x as f32, target.y as f32, yaw as f32, v_des as f32],
                4,
            ),
            situation: row(situation_one_hot(situation).to_vec(), 3),
            radar: row(radar, n),
            features,
        }))
    }

    /// The policy's actions over `horizon` steps from the ego frame state `(0, 0, 0, v)`,
    /// unrolled through the ego model (one step: the action to take now).
    fn actions(
        &self,
        obs: &PolicyObservation,
        v: f64,
        horizon: usize,
    ) -> std::result::Result<Vec<[f64; 2]>, AgentError> {
        let mut state = Tensor::<2>::from_data(
            TensorData::new(vec![0.0, 0.0, 0.0, v.max(0.0) as f32], [1, 4]),
            &self.device,
        );
        let mut out = Vec::with_capacity(horizon);
        for k in 0..horizon {
            let a = self.net.forward(policy_input(&state, obs));
            let v: Vec<f32> = a
                .to_data()
                .try_to_vec::<f32>()
                .map_err(|e| AgentError::Predictor(format!("policy output: {e:?}")))?;
            out.push([f64::from(v[0]), f64::from(v[1])]);
            if k + 1 < horizon {
                state = self.ego.step(state, a, self.ego_model.dt);
            }
        }
        Ok(out)
    }
}

/// The `policy` agent (module docs).
pub struct PolicyAgent {
    name: &'static str,
    driver: PolicyDriver,
    rules: DriveRules,
    failures: u64,
    last_error: Option<String>,
}

impl std::fmt::Debug for PolicyAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyAgent")
            .field("name", &self.name)
            .field("failures", &self.failures)
            .finish_non_exhaustive()
    }
}

impl PolicyAgent {
    /// The policy in `dir` driving, reported as `name`, with the planner agents' default target
    /// rule and safety layers, its world features refreshed every `refresh` control steps
    /// ([`PolicyDriver::with_refresh`]).
    pub fn load(name: &'static str, dir: &Path, refresh: usize) -> Result<Self> {
        let driver = PolicyDriver::load(dir)?.with_refresh(refresh);
        Ok(Self {
            name,
            driver,
            rules: DriveRules::default(),
            failures: 0,
            last_error: None,
        })
    }

    /// This agent with the hand rules `hand` (an ablation switches some off).
    pub fn with_hand_rules(mut self, hand: tarmac_drive::HandRules) -> Self {
        self.rules.hand = hand;
        self
    }

    /// Steps that failed (the agent braked instead), and the last error.
    pub fn failures(&self) -> (u64, Option<&str>) {
        (self.failures, self.last_error.as_deref())
    }

    fn step(&mut self, percept: &Percept<'_>) -> std::result::Result<Control, AgentError> {
        let Some(route) = percept.route else {
            return Ok(Control::BRAKE);
        };
        let v_des = route.desired_speed;
        let Some(pobs) = self.driver.observe(percept, &route.target, v_des)? else {
            return Ok(Control::BRAKE);
        };
        let v = percept.ego.v;
        let action = self.driver.actions(&pobs, v, 1)?[0];
        Ok(self
            .rules
            .governed_control(&self.driver.ego_model, action, v, v_des, route.stop_in_m))
    }
}

impl Driver for PolicyAgent {
    fn name(&self) -> &str {
        self.name
    }

    /// The 12-channel frame at the world model's size and resolution, the default rules.
    fn perception(&self) -> PerceptConfig {
        PerceptConfig {
            frames: vec![self.driver.full.clone()],
            rules: self.rules.clone(),
            script: Default::default(),
        }
    }

    /// The policy's action through the safety layers; on an error (which valid worlds do not
    /// produce) it brakes and counts the failure, never panics.
    fn drive(&mut self, percept: &Percept<'_>) -> Control {
        match self.step(percept) {
            Ok(c) => c,
            Err(e) => {
                self.failures += 1;
                self.last_error = Some(e.to_string());
                Control::BRAKE
            }
        }
    }
}

/// The policy's unrolled action sequence as a planner's prior (`policy+mpc`).
#[derive(Debug)]
pub struct PolicyPrior {
    driver: PolicyDriver,
}

impl PolicyPrior {
    /// The policy in `dir` as a prior.
    pub fn load(dir: &Path) -> Result<Self> {
        Ok(Self {
            driver: PolicyDriver::load(dir)?,
        })
    }
}

impl ActionPrior for PolicyPrior {
    fn frame(&self) -> Option<BevConfig> {
        Some(self.driver.full.clone())
    }

    fn propose(
        &mut self,
        percept: &Percept<'_>,
        state: &tarmac_cost::State,
        target: &Target,
        desired_speed: f64,
        horizon: usize,
        out: &mut Vec<[f64; 2]>,
    ) -> std::result::Result<bool, AgentError> {
        let Some(pobs) = self.driver.observe(percept, target, desired_speed)? else {
            return Ok(false);
        };
        out.clear();
        out.extend(self.driver.actions(&pobs, state[3], horizon)?);
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::train::PolicyLoss;
    use crate::policy::train::tests::trained;
    use std::sync::Arc;
    use tarmac_drive::{Perceiver, Perceiving};
    use tarmac_sim::agent::{Agent, Observation};
    use tarmac_sim::scenario::Scenario;
    use tarmac_sim::world::World as SimWorld;

    /// A (briefly trained) policy drives a Town01 route without failing a step, its controls
    /// finite; as a prior it proposes a full horizon of actions in [−1, 1]; a policy whose world
    /// model changed since it was trained is refused.
    #[test]
    fn drives_and_proposes_priors() {
        let (root, _) = trained("agent", PolicyLoss::Bc, 20);
        let dir = root.join("policy");
        let xodr = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town01.xodr");
        let town = crate::world::collect::TownMap::load("Town01", Path::new(xodr)).unwrap();
        let route = town.planner.sample_route(4, 100.0, 300.0).unwrap();
        let mut world = SimWorld::new(
            Arc::clone(&town.roads),
            &Scenario::default(),
            2,
            Some(route),
        )
        .unwrap();
        let mut agent = Perceiving::new(PolicyAgent::load("policy", &dir, 2).unwrap()).unwrap();
        let mut prior = PolicyPrior::load(&dir).unwrap();
        let mut perceiver = Perceiver::new(PerceptConfig {
            frames: vec![prior.frame().expect("the policy's frame")],
            ..PerceptConfig::default()
        })
        .unwrap();
        assert_eq!(agent.name(), "policy");
        for _ in 0..6 {
            let obs = Observation::of(&world).unwrap();
            let control = agent.act(&obs);
            assert!(
                [control.throttle, control.brake, control.steer]
                    .iter()
                    .all(|x| x.is_finite()),
                "{control:?}"
            );
            let mut seq = Vec::new();
            let target = Target {
                x: 8.0,
                y: 0.0,
                yaw: Some(0.0),
            };
            let state = [0.0, 0.0, 0.0, obs.ego.v];
            let percept = perceiver.perceive(&obs).unwrap().expect("an ego");
            assert!(
                prior
                    .propose(&percept, &state, &target, 7.0, 10, &mut seq)
                    .unwrap()
            );
            assert_eq!(seq.len(), 10);
            assert!(seq.iter().flatten().all(|a| a.abs() <= 1.0));
            world.step(control);
        }
        assert_eq!(agent.failures(), (0, None));
        assert_eq!(agent.driver().failures(), (0, None));

        // Retrain the world model's weights under the policy: refused, naming policy.json.
        crate::policy::train::tests::tiny_world_model_seeded(&root.join("world"), 77);
        let err = PolicyAgent::load("policy", &dir, 1)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("policy.json") && err.contains("world model"),
            "{err}"
        );
        std::fs::remove_dir_all(&root).ok();
    }
}
