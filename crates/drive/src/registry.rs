//! Drivers by name: what `tarmac drive`, `tarmac eval` and the Python package offer.
//!
//! The crates that define drivers fill one [`Registry`] through a `register` function each
//! (`tarmac_agents::register`, `tarmac_learn::agents::register`); the callers only read it. An
//! entry is privileged (its agent reads the simulator's world: the expert) or not (a [`Driver`]
//! that sees only the percept, run through [`Perceiving`]), and the two are registered through
//! different methods, so the constructor's type says which.

use std::collections::BTreeMap;

use tarmac_sim::agent::Agent;
use tarmac_sim::expert::Expert;

use crate::driver::{Driver, Perceiving};
use crate::error::DriveError;

/// What a constructor knows when it builds a driver for one episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriverContext<'a> {
    /// The registry name asked for.
    pub name: &'a str,
    /// The episode's seed (for drivers that sample).
    pub seed: u64,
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

    /// A fresh agent for one episode seeded with `seed`; a non-privileged driver comes wrapped
    /// in its [`Perceiving`] adapter.
    pub fn build(&self, seed: u64) -> Result<Box<dyn Agent>, DriveError> {
        let ctx = DriverContext {
            name: &self.name,
            seed,
        };
        let fail = |reason: String| DriveError::Build {
            name: self.name.clone(),
            reason,
        };
        match &self.build {
            Build::Privileged(f) => f(&ctx).map_err(fail),
            Build::Perceiving(f) => {
                let driver = f(&ctx).map_err(fail)?;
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

    /// The entry `name`, or [`DriveError::UnknownDriver`] listing the known ones.
    pub fn get(&self, name: &str) -> Result<&Entry, DriveError> {
        self.entries
            .get(name)
            .ok_or_else(|| DriveError::UnknownDriver {
                name: name.to_string(),
                known: self.names(),
            })
    }

    /// A fresh agent `name` for one episode seeded with `seed`.
    pub fn build(&self, name: &str, seed: u64) -> Result<Box<dyn Agent>, DriveError> {
        self.get(name)?.build(seed)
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
}
