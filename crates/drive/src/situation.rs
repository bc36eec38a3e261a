//! The situational weights the agents plan with: the cost crate's drive / stop / turn sets
//! ([`SituationalWeights`], the thesis code's scheme), chosen by a rule that reads the **route's**
//! stop line.
//!
//! The cost crate's own rule stops for any red/yellow lane or light pixel in a corridor ahead. In
//! the simulator's BEV the junction lanes of the crossing roads are drawn red while the ego's own
//! light is green, and they cross the ego's corridor, so that rule keeps a car waiting at a green
//! light forever. Here a red light counts only through its stop-line band (channel 9) on a route
//! lane (channel 1) inside the corridor: the stop line of the ego's own lane. The rest of the rule
//! (look-ahead `own_footprint + stop_lookahead + v²/(2·stop_decel)`, "already committed" when a
//! red stop line lies under the ego's front, turn when the target's bearing exceeds
//! `turn_bearing`) is the cost crate's [`tarmac_cost::SituationRule`], with its parameters.

use tarmac_cost::{
    CostWeights, Situation, SituationRule, SituationalWeights, State, Target, WeightContext,
    WeightFunction, channel, wrap_angle,
};

/// Situational weights keyed on the route's own stop line (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct RouteSituationalWeights {
    /// The weight sets and the rule's parameters.
    pub sets: SituationalWeights,
}

impl RouteSituationalWeights {
    /// Classifies a context with the sets' rule ([`route_situation`]).
    pub fn classify(&self, ctx: &WeightContext<'_>) -> Situation {
        route_situation(&self.sets.rule, ctx)
    }
}

/// The situation of a context under `rule` (module docs). Frames without channels 1 or 9 never
/// stop.
pub fn route_situation(rule: &SituationRule, ctx: &WeightContext<'_>) -> Situation {
    let f = ctx.frame;
    if f.channels() > channel::RED_YELLOW_LIGHTS {
        let v = ctx.state[3].max(0.0);
        let reach = rule.own_footprint + rule.stop_lookahead + v * v / (2.0 * rule.stop_decel);
        let res = f.meters_per_pixel();
        let (h, w) = (f.height(), f.width());
        let red = f.channel(channel::RED_YELLOW_LIGHTS);
        let route = f.channel(channel::ROUTE_LANES);
        let half = (rule.corridor_half_width / res).ceil() as usize;
        let (j0, j1) = ((w / 2).saturating_sub(half), (w / 2 + half).min(w));
        let rows = ((reach / res).ceil() as usize).min(h);
        let (mut ahead, mut under) = (false, false);
        for i in h - rows..h {
            let fwd = (h as f64 - 0.5 - i as f64) * res;
            for j in j0..j1 {
                let left = (w as f64 / 2.0 - 0.5 - j as f64) * res;
                let k = i * w + j;
                if left.abs() > rule.corridor_half_width || red[k] == 0 || route[k] == 0 {
                    continue;
                }
                if fwd <= rule.own_footprint {
                    under = true;
                } else if fwd <= reach {
                    ahead = true;
                }
            }
        }
        if ahead && !under {
            return Situation::StopAtRed;
        }
    }
    bearing_situation(rule, ctx.state, ctx.target)
}

/// The situation from the target's bearing alone (turn beyond `rule.turn_bearing`, else drive):
/// [`route_situation`] without a frame to read a stop line from.
pub fn bearing_situation(rule: &SituationRule, state: &State, target: &Target) -> Situation {
    let bearing = wrap_angle((target.y - state[1]).atan2(target.x - state[0]) - state[2]);
    if bearing.abs() > rule.turn_bearing {
        Situation::Turn
    } else {
        Situation::Drive
    }
}

impl WeightFunction for RouteSituationalWeights {
    fn weights(&mut self, ctx: &WeightContext<'_>, out: &mut CostWeights) {
        let s = self.classify(ctx);
        out.clone_from(self.sets.set(s));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tarmac_cost::{Bev, Target};

    #[test]
    fn stops_only_for_a_red_stop_line_on_the_route() {
        let w = RouteSituationalWeights {
            sets: SituationalWeights::default(),
        };
        let mut bev = Bev::zeros(12, 192, 192, 0.2).unwrap();
        let target = Target {
            x: 30.0,
            y: 0.0,
            yaw: None,
        };
        let state = [0.0, 0.0, 0.0, 5.0];
        let classify = |bev: &Bev| {
            let v = bev.view();
            w.classify(&WeightContext {
                state: &state,
                frame: &v,
                target: &target,
            })
        };
        // A crossing road's red lane area across the corridor 6 m ahead: keep driving.
        for j in 0..192 {
            for i in 158..162 {
                bev.set(channel::RED_YELLOW_LANES, i, j, 1);
                bev.set(channel::ROUTE_LANES, i, j, 1);
            }
        }
        assert_eq!(classify(&bev), Situation::Drive);
        // A red stop line off the route (the oncoming lane's): keep driving.
        for j in 90..102 {
            bev.set(channel::RED_YELLOW_LIGHTS, 160, j, 1);
        }
        for j in 0..192 {
            for i in 158..162 {
                bev.set(channel::ROUTE_LANES, i, j, 0);
            }
        }
        assert_eq!(classify(&bev), Situation::Drive);
        // On the route: stop.
        for j in 90..102 {
            bev.set(channel::ROUTE_LANES, 160, j, 1);
        }
        assert_eq!(classify(&bev), Situation::StopAtRed);
        // Already under the ego's front: committed.
        bev.set(channel::RED_YELLOW_LIGHTS, 188, 96, 1);
        bev.set(channel::ROUTE_LANES, 188, 96, 1);
        assert_eq!(classify(&bev), Situation::Drive);
    }
}
