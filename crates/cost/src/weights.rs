//! Cost weights: per-class `W_k` (constant, normal-distributed, or a function of ego and world state,
//! thesis §5.2.1), target weights and action-jerk weights, and the situational weight sets
//! (drive / stop at red / turn) with the rule that picks one.

use crate::bev::{BevView, channel};
use crate::cost::Target;
use crate::ego::State;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// All weights of the total cost C (SPEC §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostWeights {
    /// `W_k`, one per BEV channel.
    pub class: Vec<f64>,
    /// `w_loc`: L1 on the target location, per step.
    pub location: f64,
    /// `w_yaw`: L1 on the wrapped target yaw, per step (used only when the target has a yaw).
    pub yaw: f64,
    /// `w_acc_jerk` on `(acc_t − acc_{t−1})²`.
    pub acc_jerk: f64,
    /// `w_steer_jerk` on `(steer_t − steer_{t−1})²`.
    pub steer_jerk: f64,
}

/// The thesis code's MPC class weights in channel order (SPEC §4; the agent channel and the light
/// trigger shapes are not costed).
pub const THESIS_MPC_CLASS_WEIGHTS: [f64; channel::COUNT] = [
    -0.01, -0.01, 0.05, 0.1, -0.1, 0.05, 10.0, 0.0, 0.0, 0.0, 10.0, 0.05,
];

impl CostWeights {
    /// The thesis code's MPC weights: [`THESIS_MPC_CLASS_WEIGHTS`], target location 300, yaw 100,
    /// jerk acc 100, steer 10.
    pub fn thesis_mpc() -> Self {
        Self {
            class: THESIS_MPC_CLASS_WEIGHTS.to_vec(),
            location: 300.0,
            yaw: 100.0,
            acc_jerk: 100.0,
            steer_jerk: 10.0,
        }
    }
}

impl Default for CostWeights {
    fn default() -> Self {
        Self::thesis_mpc()
    }
}

/// What a weight function may look at: the current ego state, the current BEV frame and the target,
/// all in the BEV's ego frame.
#[derive(Debug, Clone, Copy)]
pub struct WeightContext<'a> {
    /// Current ego state `s_0`.
    pub state: &'a State,
    /// Current (last observed) BEV frame.
    pub frame: &'a BevView<'a>,
    /// The target.
    pub target: &'a Target,
}

/// Chooses the weights for one control step. Called once per planning call (the weights are held
/// fixed over the horizon, so no gradient flows through them, as in the thesis code).
pub trait WeightFunction {
    /// Writes the weights for this context into `out` (reusing its buffers).
    fn weights(&mut self, ctx: &WeightContext<'_>, out: &mut CostWeights);
}

/// Fixed weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstantWeights(pub CostWeights);

impl WeightFunction for ConstantWeights {
    fn weights(&mut self, _ctx: &WeightContext<'_>, out: &mut CostWeights) {
        out.clone_from(&self.0);
    }
}

/// Errors of weight configurations.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WeightError {
    /// Mean and variance vectors differ in length.
    #[error("normal weights: {means} means but {variances} variances")]
    Length {
        /// Number of means.
        means: usize,
        /// Number of variances.
        variances: usize,
    },
    /// A variance is negative or not finite.
    #[error("normal weights: variance of class {class} is {value}, must be finite and ≥ 0")]
    Variance {
        /// Class index.
        class: usize,
        /// The rejected variance.
        value: f64,
    },
}

/// Class weights drawn from independent normals `W_k ~ N(μ_k, σ_k²)` at every call (the stochastic
/// weights of thesis §5.2.1); the other weights are taken from the mean. Seeded, so a run is
/// reproducible.
#[derive(Debug, Clone)]
pub struct NormalWeights {
    mean: CostWeights,
    std: Vec<f64>,
    rng: ChaCha8Rng,
}

impl NormalWeights {
    /// `mean.class[k]` with variance `variance[k]`, sampled from a ChaCha8 stream seeded by `seed`.
    pub fn new(mean: CostWeights, variance: &[f64], seed: u64) -> Result<Self, WeightError> {
        if variance.len() != mean.class.len() {
            return Err(WeightError::Length {
                means: mean.class.len(),
                variances: variance.len(),
            });
        }
        if let Some((class, &value)) = variance
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(WeightError::Variance { class, value });
        }
        Ok(Self {
            mean,
            std: variance.iter().map(|v| v.sqrt()).collect(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// One standard normal draw (Box–Muller; the second variate is discarded to keep the stream
    /// position simple).
    fn standard_normal(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.rng.random::<f64>(); // (0, 1]
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

impl WeightFunction for NormalWeights {
    fn weights(&mut self, _ctx: &WeightContext<'_>, out: &mut CostWeights) {
        out.clone_from(&self.mean);
        for k in 0..self.std.len() {
            let z = self.standard_normal();
            out.class[k] = self.mean.class[k] + self.std[k] * z;
        }
    }
}

/// The situation the rule of [`SituationalWeights`] recognised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Situation {
    /// Lane following toward the target.
    Drive,
    /// A red/yellow light's lane area lies ahead in the ego's corridor.
    StopAtRed,
    /// The target lies well to the side: a turn.
    Turn,
}

/// The rule that picks a situation (all distances in metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SituationRule {
    /// Half-width of the corridor ahead that is searched for red/yellow lane or light pixels.
    pub corridor_half_width: f64,
    /// Fixed part of the look-ahead for red lights.
    pub stop_lookahead: f64,
    /// Deceleration assumed for the stopping-distance part `v²/(2·decel)` of the look-ahead (m/s²).
    pub stop_decel: f64,
    /// Length of the ego's own footprint ahead of its reference point: red pixels closer than this
    /// mean the ego is already in the junction and should clear it (drive, not stop).
    pub own_footprint: f64,
    /// Target bearing `|atan2(y*, x*)|` above which the situation is a turn (rad).
    pub turn_bearing: f64,
}

impl Default for SituationRule {
    fn default() -> Self {
        Self {
            corridor_half_width: 1.5,
            stop_lookahead: 8.0,
            stop_decel: 4.0,
            own_footprint: 2.45,
            turn_bearing: 0.35,
        }
    }
}

impl SituationRule {
    /// Classifies a context: `StopAtRed` if any red/yellow lane (channel 3) or red/yellow light
    /// (channel 9) pixel lies in the corridor `|left| ≤ corridor_half_width`,
    /// `own_footprint < fwd ≤ stop_lookahead + v²/(2·stop_decel) + own_footprint`, and none lies under
    /// the ego's own front half (`fwd ≤ own_footprint`, already committed); else `Turn` if the target's
    /// bearing exceeds `turn_bearing`; else `Drive`. Channels absent from a frame count as empty.
    pub fn classify(&self, ctx: &WeightContext<'_>) -> Situation {
        let f = ctx.frame;
        let v = ctx.state[3].max(0.0);
        let reach = self.own_footprint + self.stop_lookahead + v * v / (2.0 * self.stop_decel);
        let mut ahead = false;
        let mut under = false;
        let res = f.meters_per_pixel();
        for ch in [channel::RED_YELLOW_LANES, channel::RED_YELLOW_LIGHTS] {
            if ch >= f.channels() {
                continue;
            }
            let data = f.channel(ch);
            for i in 0..f.height() {
                let fwd = (f.height() as f64 - 0.5 - i as f64) * res;
                if fwd > reach {
                    continue;
                }
                for j in 0..f.width() {
                    let left = (f.width() as f64 / 2.0 - 0.5 - j as f64) * res;
                    if left.abs() > self.corridor_half_width || data[i * f.width() + j] == 0 {
                        continue;
                    }
                    if fwd <= self.own_footprint {
                        under = true;
                    } else {
                        ahead = true;
                    }
                }
            }
        }
        if ahead && !under {
            return Situation::StopAtRed;
        }
        let t = ctx.target;
        let bearing = (t.y - ctx.state[1]).atan2(t.x - ctx.state[0]) - ctx.state[2];
        let bearing = crate::cost::wrap_angle(bearing).abs();
        if bearing > self.turn_bearing {
            Situation::Turn
        } else {
            Situation::Drive
        }
    }
}

/// The thesis code's situational weights: one weight set per [`Situation`], chosen by a
/// [`SituationRule`] each control step.
///
/// The thesis does not publish the sets' values; the defaults here are ours, built from the MPC
/// weights of SPEC §4: `drive` is [`CostWeights::thesis_mpc`]; `stop` raises red/yellow lanes and
/// red/yellow lights to 10 (like a vehicle, so the ego stops before the stop line), raises other lanes
/// and offroad to 2 (with the drive set's 0.05 the cheapest answer to a red lane area is to swerve
/// around it, found in closed-loop tests) and lowers the target location pull to 30 so the target
/// behind the junction does not drag the ego through; `turn` drops
/// the lane-marking and other-lane weights to 0 (a turn crosses markings and, in junctions, other
/// lanes' areas) and the yaw pull to 30.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SituationalWeights {
    /// Weights while driving.
    pub drive: CostWeights,
    /// Weights while stopping at a red/yellow light.
    pub stop: CostWeights,
    /// Weights while turning.
    pub turn: CostWeights,
    /// The rule.
    pub rule: SituationRule,
}

impl Default for SituationalWeights {
    fn default() -> Self {
        let drive = CostWeights::thesis_mpc();
        let mut stop = drive.clone();
        stop.class[channel::RED_YELLOW_LANES] = 10.0;
        stop.class[channel::RED_YELLOW_LIGHTS] = 10.0;
        stop.class[channel::OTHER_LANES] = 2.0;
        stop.class[channel::OFFROAD] = 2.0;
        stop.location = 30.0;
        let mut turn = drive.clone();
        turn.class[channel::LANE_MARKINGS] = 0.0;
        turn.class[channel::OTHER_LANES] = 0.0;
        turn.yaw = 30.0;
        Self {
            drive,
            stop,
            turn,
            rule: SituationRule::default(),
        }
    }
}

impl SituationalWeights {
    /// The weight set for a situation.
    pub fn set(&self, s: Situation) -> &CostWeights {
        match s {
            Situation::Drive => &self.drive,
            Situation::StopAtRed => &self.stop,
            Situation::Turn => &self.turn,
        }
    }
}

impl WeightFunction for SituationalWeights {
    fn weights(&mut self, ctx: &WeightContext<'_>, out: &mut CostWeights) {
        let s = self.rule.classify(ctx);
        out.clone_from(self.set(s));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bev::Bev;

    #[test]
    fn normal_weights_are_seeded_and_have_the_right_moments() {
        let bev = Bev::zeros(12, 4, 4, 0.2).unwrap();
        let view = bev.view();
        let t = Target {
            x: 10.0,
            y: 0.0,
            yaw: None,
        };
        let ctx = WeightContext {
            state: &[0.0; 4],
            frame: &view,
            target: &t,
        };
        let var = [0.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut a = NormalWeights::new(CostWeights::thesis_mpc(), &var, 7).unwrap();
        let mut b = NormalWeights::new(CostWeights::thesis_mpc(), &var, 7).unwrap();
        let mut out = CostWeights::thesis_mpc();
        let mut out_b = CostWeights::thesis_mpc();
        let (mut sum, mut sum2) = (0.0, 0.0);
        let n = 20_000;
        for _ in 0..n {
            a.weights(&ctx, &mut out);
            b.weights(&ctx, &mut out_b);
            assert_eq!(out, out_b);
            assert_eq!(out.class[0], -0.01);
            let d = out.class[1] + 0.01;
            sum += d;
            sum2 += d * d;
        }
        let mean = sum / n as f64;
        let var_hat = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.05, "mean {mean}");
        assert!((var_hat - 4.0).abs() < 0.2, "var {var_hat}");
        assert!(NormalWeights::new(CostWeights::thesis_mpc(), &[1.0], 0).is_err());
        let mut bad = var;
        bad[3] = -1.0;
        assert_eq!(
            NormalWeights::new(CostWeights::thesis_mpc(), &bad, 0).unwrap_err(),
            WeightError::Variance {
                class: 3,
                value: -1.0
            }
        );
    }

    #[test]
    fn situation_rule() {
        let rule = SituationRule::default();
        let mut bev = Bev::zeros(12, 192, 192, 0.2).unwrap();
        let ahead = Target {
            x: 30.0,
            y: 0.0,
            yaw: None,
        };
        let state = [0.0, 0.0, 0.0, 5.0];
        {
            let v = bev.view();
            let ctx = WeightContext {
                state: &state,
                frame: &v,
                target: &ahead,
            };
            assert_eq!(rule.classify(&ctx), Situation::Drive);
            let side = Target {
                x: 10.0,
                y: 15.0,
                yaw: None,
            };
            let ctx = WeightContext {
                state: &state,
                frame: &v,
                target: &side,
            };
            assert_eq!(rule.classify(&ctx), Situation::Turn);
        }
        // Red lane 6 m ahead (row with fwd ≈ 6.1 m), centre columns.
        for j in 90..102 {
            bev.set(channel::RED_YELLOW_LANES, 161, j, 1);
        }
        {
            let v = bev.view();
            let ctx = WeightContext {
                state: &state,
                frame: &v,
                target: &ahead,
            };
            assert_eq!(rule.classify(&ctx), Situation::StopAtRed);
        }
        // Also under the ego's nose: already committed, keep driving.
        bev.set(channel::RED_YELLOW_LANES, 190, 96, 1);
        let v = bev.view();
        let ctx = WeightContext {
            state: &state,
            frame: &v,
            target: &ahead,
        };
        assert_eq!(rule.classify(&ctx), Situation::Drive);
    }
}
