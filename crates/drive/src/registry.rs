//! Drivers by name: what `tarmac drive`, `tarmac eval` and the Python package offer.
//!
//! The crates that define drivers fill one [`Registry`] through a `register` function each
//! (`tarmac_agents::register`, `tarmac_learn::agents::register`); the callers only read it. An
//! entry is privileged (its agent reads the simulator's world: the expert) or not (a [`Driver`]
//! that sees only the percept, run through [`Perceiving`]), and the two are registered through
//! different methods, so the constructor's type says which.
//!
//! A name asked for may carry hand-rule switches after an `@` (`mpc@no-throttle-cut,no-steer-limit`,
//! [`HandRules::parse`]): the entry before the `@` builds the driver with those rules off, and the
//! whole name is what the run is recorded under.

use std::collections::BTreeMap;

use tarmac_sim::agent::Agent;
use tarmac_sim::expert::Expert;

use crate::driver::{Driver, Perceiving};
use crate::error::DriveError;
use crate::rules::HandRules;

/// What a constructor knows when it builds a driver for one episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriverContext<'a> {
    /// The registry name of the entry (without hand-rule switches).
    pub name: &'a str,
    /// The episode's seed (for drivers that sample).
    pub seed: u64,
    /// The hand rules the driver's [`crate::DriveRules`] must have (all on unless the name asked
    /// for switched some off). A driver built with other rules is refused.
    pub hand_rules: HandRules,
}

type PrivilegedBuild = dyn Fn(&DriverContext<'_>) -> Result<Box<dyn Agent>, String> + Send + Sync;
type DriverBuild = dyn Fn(&DriverContext<'_>) -> Result<Box<dyn Driver>, String> + Send + Sync;

enum Build {
    Privileged(Box<PrivilegedBuild>),
    Perceiving(Box<DriverBuild>),
}

/// One registered driver.
pub struct Entry {
    name: String,
    description: String,
    build: Build,
}

impl std::fmt::Debug for Entry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Entry")
            .field("name", &self.name)
            .field("privileged", &self.privileged())
            .finish_non_exhaustive()
    }
}

impl Entry {
    /// The name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// A one-line description.
    pub fn description(&self) -> &str {
        &self.description
    }

    /// Whether the driver reads the simulator's world rather than only the percept.
    pub fn privileged(&self) -> bool {
        matches!(self.build, Build::Privileged(_))
    }

    /// A fresh agent for one episode seeded with `seed`, all hand rules on; a non-privileged
    /// driver comes wrapped in its [`Perceiving`] adapter.
    pub fn build(&self, seed: u64) -> Result<Box<dyn Agent>, DriveError> {
        self.build_with(seed, HandRules::default())
    }

    /// [`Entry::build`] with `hand_rules`: refused for a privileged driver (it has no drive
    /// rules) and for a driver that came back with other rules than asked.
    pub fn build_with(
        &self,
        seed: u64,
        hand_rules: HandRules,
    ) -> Result<Box<dyn Agent>, DriveError> {
        let ctx = DriverContext {
            name: &self.name,
            seed,
            hand_rules,
        };
        let fail = |reason: String| DriveError::Build {
            name: self.name.clone(),
            reason,
        };
        let no_rules = || {
            fail(format!(
                "it has no hand rules to switch off (asked: {})",
                hand_rules.switches().join(",")
            ))
        };
        match &self.build {
            Build::Privileged(_) if hand_rules != HandRules::default() => Err(no_rules()),
            Build::Privileged(f) => f(&ctx).map_err(fail),
            Build::Perceiving(f) => {
                let driver = f(&ctx).map_err(fail)?;
                if driver.perception().rules.hand != hand_rules {
                    return Err(no_rules());
                }
                Ok(Box::new(Perceiving::new(driver)?))
            }
        }
    }
}

/// Drivers by name (module docs).
#[derive(Debug, Default)]
pub struct Registry {
    entries: BTreeMap<String, Entry>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Registry {
        Registry::default()
    }

    /// A registry with the simulator's privileged `expert`.
    pub fn with_expert() -> Registry {
        let mut r = Registry::new();
        r.register_privileged(
            "expert",
            "the simulator's rule-based expert: reads the world's actors, lights and junction reservations",
            |_| Ok(Box::new(Expert::new())),
        );
        r
    }

    /// Adds (or replaces) a non-privileged driver: `build` returns a [`Driver`], which sees only
    /// the percept.
    pub fn register(
        &mut self,
        name: &str,
        description: &str,
        build: impl Fn(&DriverContext<'_>) -> Result<Box<dyn Driver>, String> + Send + Sync + 'static,
    ) {
        self.insert(name, description, Build::Perceiving(Box::new(build)));
    }

    /// Adds (or replaces) a privileged driver: `build` returns a simulator agent, which reads the
    /// world.
    pub fn register_privileged(
        &mut self,
        name: &str,
        description: &str,
        build: impl Fn(&DriverContext<'_>) -> Result<Box<dyn Agent>, String> + Send + Sync + 'static,
    ) {
        self.insert(name, description, Build::Privileged(Box::new(build)));
    }

    fn insert(&mut self, name: &str, description: &str, build: Build) {
        self.entries.insert(
            name.to_string(),
            Entry {
                name: name.to_string(),
                description: description.to_string(),
                build,
            },
        );
    }

    /// The entries, sorted by name.
    pub fn entries(&self) -> impl Iterator<Item = &Entry> {
        self.entries.values()
    }

    /// The registered names, sorted.
    pub fn names(&self) -> Vec<String> {
        self.entries.keys().cloned().collect()
    }

    /// The entry `name` with the hand rules its `@` switches leave on (module docs), or
    /// [`DriveError::UnknownDriver`] listing the known ones, or the switches' error.
    pub fn get(&self, name: &str) -> Result<Resolved<'_>, DriveError> {
        let (base, switches) = name.split_once('@').unwrap_or((name, ""));
        let entry = self
            .entries
            .get(base)
            .ok_or_else(|| DriveError::UnknownDriver {
                name: base.to_string(),
                known: self.names(),
            })?;
        Ok(Resolved {
            entry,
            hand_rules: HandRules::parse(switches)?,
        })
    }

    /// A fresh agent `name` (switches allowed) for one episode seeded with `seed`.
    pub fn build(&self, name: &str, seed: u64) -> Result<Box<dyn Agent>, DriveError> {
        self.get(name)?.build(seed)
    }
}

/// A registry entry with the hand rules a name asked for ([`Registry::get`]).
#[derive(Debug, Clone, Copy)]
pub struct Resolved<'a> {
    entry: &'a Entry,
    hand_rules: HandRules,
}

impl Resolved<'_> {
    /// The entry's name (without switches).
    pub fn name(&self) -> &str {
        self.entry.name()
    }

    /// The entry's one-line description.
    pub fn description(&self) -> &str {
        self.entry.description()
    }

    /// Whether the driver reads the simulator's world.
    pub fn privileged(&self) -> bool {
        self.entry.privileged()
    }

    /// The hand rules asked for.
    pub fn hand_rules(&self) -> HandRules {
        self.hand_rules
    }

    /// A fresh agent for one episode seeded with `seed`, with the hand rules asked for
    /// ([`Entry::build_with`]).
    pub fn build(&self, seed: u64) -> Result<Box<dyn Agent>, DriveError> {
        self.entry.build_with(seed, self.hand_rules)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_say_whether_they_are_privileged_and_unknown_names_list_the_known() {
        let r = Registry::with_expert();
        let e = r.get("expert").expect("expert");
        assert!(e.privileged());
        assert_eq!(e.build(0).expect("builds").name(), "expert");
        let err = r.get("nobody").unwrap_err().to_string();
        assert!(err.contains("nobody") && err.contains("expert"), "{err}");
    }

    /// Switches after `@` reach the driver's rules; the expert (no drive rules) and a driver
    /// that ignores them refuse them, and an unknown switch is an error.
    #[test]
    fn hand_rule_switches_reach_the_driver_or_are_refused() {
        use crate::percept::{Percept, PerceptConfig};
        use crate::rules::DriveRules;
        struct Still(DriveRules);
        impl Driver for Still {
            fn name(&self) -> &str {
                "still"
            }
            fn perception(&self) -> PerceptConfig {
                PerceptConfig {
                    rules: self.0.clone(),
                    ..PerceptConfig::default()
                }
            }
            fn drive(&mut self, _: &Percept<'_>) -> tarmac_sim::Control {
                tarmac_sim::Control::BRAKE
            }
        }
        let mut r = Registry::with_expert();
        r.register("still", "obeys the switches", |ctx| {
            Ok(Box::new(Still(DriveRules {
                hand: ctx.hand_rules,
                ..DriveRules::default()
            })))
        });
        r.register("deaf", "ignores them", |_| {
            Ok(Box::new(Still(DriveRules::default())))
        });
        let e = r.get("still@no-steer-limit").expect("known");
        assert_eq!(e.name(), "still");
        assert!(!e.hand_rules().steer_limit && e.hand_rules().throttle_cut);
        assert!(e.build(0).is_ok());
        assert!(r.build("deaf", 0).is_ok());
        let err = r
            .build("deaf@no-throttle-cut", 0)
            .err()
            .expect("refused")
            .to_string();
        assert!(err.contains("no hand rules"), "{err}");
        assert!(r.build("expert@no-steer-limit", 0).is_err());
        assert!(r.get("still@no-wheels").is_err());
    }
}
