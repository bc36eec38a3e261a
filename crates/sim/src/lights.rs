//! Traffic-light controllers: timed phases per junction.
//!
//! A controller owns `n` light groups (the lights of one incoming road, or one OpenDRIVE
//! controller's signals, form a group). Groups get the right of way in turn: group `i` is green
//! for [`LightTimings::green`], yellow for [`LightTimings::yellow`], then every group is red for
//! the all-red clearance [`LightTimings::all_red`] before group `i + 1` turns green. A
//! controller with a single group cycles as if it had a second, empty group (a phase in which
//! everyone waits, as for a pedestrian phase), so its red is as long as its green plus yellow plus
//! two clearances.
//!
//! Controllers start at a random point of their cycle drawn from the world's seeded RNG, so
//! neighbouring junctions are not synchronised yet an episode is reproducible from its seed.

use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A light's colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightState {
    /// Go.
    Green,
    /// Stop if you safely can.
    Yellow,
    /// Stop.
    Red,
}

impl LightState {
    /// Whether a vehicle must stop before the stop line (red or yellow), as the BEV's red/yellow
    /// channels and the autopilots treat it.
    pub fn is_stop(self) -> bool {
        !matches!(self, LightState::Green)
    }
}

/// Phase durations, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightTimings {
    /// Green time per group (10 s, CARLA's default).
    pub green: f64,
    /// Yellow time (3 s, CARLA's default).
    pub yellow: f64,
    /// All-red clearance between groups (1 s).
    pub all_red: f64,
}

impl Default for LightTimings {
    fn default() -> Self {
        LightTimings {
            green: 10.0,
            yellow: 3.0,
            all_red: 1.0,
        }
    }
}

/// Invalid light timings.
#[derive(Debug, Error, PartialEq)]
pub enum LightTimingsError {
    /// A duration is negative, NaN or infinite, or green is zero.
    #[error("light timing `{field}` = {value} must be finite and {rule}")]
    Invalid {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
}

impl LightTimings {
    /// Checks that green is positive and yellow and all-red are non-negative, all finite.
    pub fn validate(&self) -> Result<(), LightTimingsError> {
        let check = |field, value: f64, positive: bool| {
            let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
            if ok {
                Ok(())
            } else {
                Err(LightTimingsError::Invalid {
                    field,
                    value,
                    rule: if positive { "> 0" } else { ">= 0" },
                })
            }
        };
        check("green", self.green, true)?;
        check("yellow", self.yellow, false)?;
        check("all_red", self.all_red, false)
    }

    fn slot(&self) -> f64 {
        self.green + self.yellow + self.all_red
    }
}

/// One junction's controller.
#[derive(Debug, Clone, PartialEq)]
pub struct LightController {
    groups: usize,
    timings: LightTimings,
    offset: f64,
}

impl LightController {
    /// A controller for `groups` groups (at least one) that starts `offset` seconds into its
    /// cycle (taken modulo the cycle length).
    pub fn new(groups: usize, timings: LightTimings, offset: f64) -> LightController {
        let mut c = LightController {
            groups: groups.max(1),
            timings,
            offset: 0.0,
        };
        c.offset = offset.rem_euclid(c.cycle());
        c
    }

    /// A controller starting at a uniformly random point of its cycle.
    pub fn with_random_offset(
        groups: usize,
        timings: LightTimings,
        rng: &mut impl Rng,
    ) -> LightController {
        let cycle = LightController::new(groups, timings, 0.0).cycle();
        LightController::new(groups, timings, rng.random::<f64>() * cycle)
    }

    /// Number of groups.
    pub fn groups(&self) -> usize {
        self.groups
    }

    /// Length of the whole cycle, s.
    pub fn cycle(&self) -> f64 {
        self.timings.slot() * self.groups.max(2) as f64
    }

    /// The state of `group` at simulation time `t` (s). Groups beyond the last are red.
    pub fn state(&self, group: usize, t: f64) -> LightState {
        if group >= self.groups {
            return LightState::Red;
        }
        let phase = (t + self.offset).rem_euclid(self.cycle());
        let start = group as f64 * self.timings.slot();
        let into = phase - start;
        if (0.0..self.timings.green).contains(&into) {
            LightState::Green
        } else if (self.timings.green..self.timings.green + self.timings.yellow).contains(&into) {
            LightState::Yellow
        } else {
            LightState::Red
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn groups_take_turns_with_all_red_between() {
        let c = LightController::new(3, LightTimings::default(), 0.0);
        assert_eq!(c.cycle(), 42.0);
        let at = |t: f64| [0, 1, 2].map(|g| c.state(g, t));
        use LightState::*;
        assert_eq!(at(0.0), [Green, Red, Red]);
        assert_eq!(at(11.0), [Yellow, Red, Red]);
        assert_eq!(at(13.5), [Red, Red, Red]);
        assert_eq!(at(14.0), [Red, Green, Red]);
        assert_eq!(at(39.0), [Red, Red, Yellow]);
        assert_eq!(at(42.0), [Green, Red, Red]);
        // Never two greens or yellows at once, sampled over two cycles.
        for k in 0..840 {
            let s = at(k as f64 * 0.1);
            assert!(s.iter().filter(|l| l.is_stop()).count() >= 2);
        }
        assert_eq!(c.state(7, 0.0), Red);
    }

    #[test]
    fn single_group_gets_a_red_phase() {
        let c = LightController::new(1, LightTimings::default(), 0.0);
        assert_eq!(c.cycle(), 28.0);
        assert_eq!(c.state(0, 5.0), LightState::Green);
        assert_eq!(c.state(0, 20.0), LightState::Red);
    }

    #[test]
    fn random_offsets_are_reproducible_from_the_seed() {
        let make = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..5)
                .map(|_| LightController::with_random_offset(4, LightTimings::default(), &mut rng))
                .collect::<Vec<_>>()
        };
        assert_eq!(make(7), make(7));
        assert_ne!(make(7), make(8));
        assert!(make(7).iter().all(|c| (0.0..c.cycle()).contains(&c.offset)));
    }

    #[test]
    fn bad_timings_are_rejected() {
        let t = LightTimings {
            green: 0.0,
            ..LightTimings::default()
        };
        assert!(t.validate().is_err());
        let t = LightTimings {
            yellow: f64::NAN,
            ..LightTimings::default()
        };
        assert!(t.validate().is_err());
        assert!(LightTimings::default().validate().is_ok());
    }
}
