//! The policy MLP of thesis Fig. 5.5 and the vector it reads (eq. 5.13).
//!
//! Input `v = [s_ego, s_target, situation, o, f_world]`, all in the ego frame of "now" (the frame of the BEV
//! the world features come from, ego at the origin, x forward):
//! - ego state `(x/10, y/10, sin ψ, cos ψ, v/10)` — at "now" `(0, 0, 0, 1, v/10)`; during the
//!   unroll the predicted state;
//! - target `(x'/10, y'/10, sin ψ', cos ψ', v_des/10)`: the route target seen from the (predicted)
//!   ego pose and the planner agents' desired speed — the target relative to the pose the action
//!   is taken from, so the network does not have to learn the rigid transform;
//! - the planner agents' situation, one-hot (drive / stop at a red light / turn): the rule that
//!   picks the MPC's weight set (`tarmac_agents::RouteSituationalWeights`: a red stop line on the
//!   route within the braking reach ahead, or a target bearing past the turn threshold). The
//!   thesis's inputs carry no light state; without it, BC policies trained on our data drove
//!   through red lights (three on one Town01 route, one on another, DS 34–42), because the world
//!   features alone did not tell them — the MPC gets the same flag through its weights;
//! - radar proximity `(R − d)/R` per radar (`d` the reading, `R` = 10 m; 0 when nothing is seen),
//!   so that nearer obstacles give larger inputs and "nothing" is 0;
//! - the world model's past-encoder features (`4w` numbers per cell of a coarse grid,
//!   [`crate::world::model::WorldModel::past_features`]).
//!
//! Distances are divided by 10 m and speeds by 10 m/s to keep the inputs near unit scale. The
//! MLP is `layers` hidden layers of `hidden` units with leaky ReLUs and a `tanh` output, so
//! `(acc, steer) ∈ (−1, 1)²` (SPEC §1's model action).

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{leaky_relu, tanh};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};
use crate::world::model::SequentialIds;

/// Negative slope of the hidden layers' leaky ReLUs.
const SLOPE: f64 = 0.01;

/// Numbers of the ego-state part of the input.
pub const EGO_INPUTS: usize = 5;
/// Numbers of the target part.
pub const TARGET_INPUTS: usize = 5;
/// The situation one-hot.
pub const SITUATION_INPUTS: usize = 3;
/// Radar readings (SPEC §2: eight radars).
pub const RADAR_INPUTS: usize = 8;
/// Range of the radars (m), for the proximity encoding.
pub const RADAR_RANGE: f64 = 10.0;
/// Length scale of the positions (m).
const LENGTH_SCALE: f64 = 10.0;
/// Speed scale (m/s).
const SPEED_SCALE: f64 = 10.0;

/// The architecture: what a checkpoint must match.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyNetConfig {
    /// Number of world features (the world model's `4w` per grid cell).
    pub features: usize,
    /// Width of the hidden layers.
    pub hidden: usize,
    /// Number of hidden layers (≥ 1).
    pub layers: usize,
}

impl PolicyNetConfig {
    /// Length of the input vector.
    pub fn inputs(&self) -> usize {
        EGO_INPUTS + TARGET_INPUTS + SITUATION_INPUTS + RADAR_INPUTS + self.features
    }

    /// Checks the sizes a network can be built with.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.hidden == 0 || self.layers == 0 {
            return Err(format!(
                "hidden ({}) and layers ({}) must be positive",
                self.hidden, self.layers
            ));
        }
        use crate::limits::*;
        at_most("hidden", self.hidden, MAX_HIDDEN)?;
        at_most("layers", self.layers, MAX_LAYERS)?;
        at_most("features", self.features, MAX_FEATURES)?;
        fits_in_memory(
            "the policy network's weights",
            self.parameters().and_then(|p| p.checked_mul(4)),
        )
    }

    /// The number of weights of the hidden layers (a lower bound of the network's parameters;
    /// `None` on overflow).
    pub fn parameters(&self) -> Option<u64> {
        let first = crate::limits::product(&[self.inputs(), self.hidden])?;
        let rest = crate::limits::product(&[self.hidden, self.hidden, self.layers - 1])?;
        first.checked_add(rest)
    }
}

/// The policy network π.
#[derive(Module, Debug)]
pub struct PolicyNet {
    hidden: Vec<Linear>,
    out: Linear,
}

impl PolicyNet {
    /// A freshly initialised network of `config` on `device`, its weights drawn from a generator
    /// seeded with `seed` (under the lock every model construction of this crate shares, since
    /// burn's backend RNG is process-global), with parameter ids in visiting order so that a
    /// saved optimiser state matches a rebuilt network.
    pub fn new(config: &PolicyNetConfig, device: &Device, seed: u64) -> Result<Self> {
        config.validate().map_err(|message| LearnError::Model {
            path: "<policy config>".into(),
            message,
        })?;
        let net = crate::world::model::with_seeded_init(device, seed, || {
            let mut hidden = Vec::with_capacity(config.layers);
            let mut width = config.inputs();
            for _ in 0..config.layers {
                hidden.push(LinearConfig::new(width, config.hidden).init(device));
                width = config.hidden;
            }
            // burn draws initial values lazily, on first use: renumbering is that use, so it
            // happens under the seeded lock.
            Self {
                hidden,
                out: LinearConfig::new(width, 2).init(device),
            }
            .map(&mut SequentialIds(0x5b_0000))
        });
        Ok(net)
    }

    /// The actions `[B, 2]` for inputs `[B, D]`.
    pub fn forward(&self, input: Tensor<2>) -> Tensor<2> {
        let mut h = input;
        for layer in &self.hidden {
            h = leaky_relu(layer.forward(h), SLOPE);
        }
        tanh(self.out.forward(h))
    }
}

/// What the policy sees that stays fixed over an unroll: the target (ego frame of now, `x, y,
/// yaw, v_des`), the radar proximities and the world features, batched.
#[derive(Debug, Clone)]
pub struct Observation {
    /// `[B, 4]`: target `x, y, yaw` in the ego frame of now, and `v_des`.
    pub target: Tensor<2>,
    /// `[B, 3]`: the situation one-hot ([`situation_one_hot`]).
    pub situation: Tensor<2>,
    /// `[B, 8]`: radar proximities ([`radar_proximity`]).
    pub radar: Tensor<2>,
    /// `[B, F]`: world features.
    pub features: Tensor<2>,
}

/// The situation encoding of the module docs: drive, stop at red, turn.
pub fn situation_one_hot(situation: tarmac_cost::Situation) -> [f32; SITUATION_INPUTS] {
    match situation {
        tarmac_cost::Situation::Drive => [1.0, 0.0, 0.0],
        tarmac_cost::Situation::StopAtRed => [0.0, 1.0, 0.0],
        tarmac_cost::Situation::Turn => [0.0, 0.0, 1.0],
    }
}

/// The radar encoding of the module docs: `(R − d)/R` for a hit at `d` metres, 0 for none.
pub fn radar_proximity(reading: f64) -> f32 {
    if reading > 0.0 {
        ((RADAR_RANGE - reading.min(RADAR_RANGE)) / RADAR_RANGE) as f32
    } else {
        0.0
    }
}

/// The input `[B, D]` for predicted ego states `state [B, 4]` (`x, y, yaw, v`, ego frame of now)
/// and the fixed part `obs`.
pub fn policy_input(state: &Tensor<2>, obs: &Observation) -> Tensor<2> {
    let col = |t: &Tensor<2>, i: usize| t.clone().narrow(1, i, 1);
    let (x, y, yaw, v) = (col(state, 0), col(state, 1), col(state, 2), col(state, 3));
    let (tx, ty, tyaw, vdes) = (
        col(&obs.target, 0),
        col(&obs.target, 1),
        col(&obs.target, 2),
        col(&obs.target, 3),
    );
    let (s, c) = (yaw.clone().sin(), yaw.clone().cos());
    let (dx, dy) = (tx - x.clone(), ty - y.clone());
    let rel_x = c.clone() * dx.clone() + s.clone() * dy.clone();
    let rel_y = c.clone() * dy - s.clone() * dx;
    let rel_yaw = tyaw - yaw;
    let inv_l = 1.0 / LENGTH_SCALE;
    Tensor::cat(
        vec![
            x.mul_scalar(inv_l),
            y.mul_scalar(inv_l),
            s,
            c,
            v.mul_scalar(1.0 / SPEED_SCALE),
            rel_x.mul_scalar(inv_l),
            rel_y.mul_scalar(inv_l),
            rel_yaw.clone().sin(),
            rel_yaw.cos(),
            vdes.mul_scalar(1.0 / SPEED_SCALE),
            obs.situation.clone(),
            obs.radar.clone(),
            obs.features.clone(),
        ],
        1,
    )
}
