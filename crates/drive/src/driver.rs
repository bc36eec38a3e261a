//! Drivers that see only the percept, and the adapter that runs one in the simulator.
//!
//! The simulator drives the ego through [`tarmac_sim::agent::Agent`], whose observation carries
//! the whole world: only privileged drivers (the expert) implement it directly. Every other
//! driver implements [`Driver`], which gets a [`Percept`] and nothing else, and runs in the
//! simulator inside [`Perceiving`], which owns the [`Perceiver`] and renders the percept the
//! driver asked for each step.

use tarmac_sim::Control;
use tarmac_sim::agent::{Agent, Observation};

use crate::error::DriveError;
use crate::percept::{Perceiver, Percept, PerceptConfig};

/// A non-privileged driver: a control from a percept.
pub trait Driver {
    /// A short name (`mpc`, `policy`, ...), used in results.
    fn name(&self) -> &str;

    /// The frames and rules it wants perceived each step.
    fn perception(&self) -> PerceptConfig;

    /// The control for this step. A driver that cannot act on a percept (a failed plan) brakes
    /// and counts the failure itself; it never panics.
    fn drive(&mut self, percept: &Percept<'_>) -> Control;
}

impl<D: Driver + ?Sized> Driver for Box<D> {
    fn name(&self) -> &str {
        (**self).name()
    }

    fn perception(&self) -> PerceptConfig {
        (**self).perception()
    }

    fn drive(&mut self, percept: &Percept<'_>) -> Control {
        (**self).drive(percept)
    }
}

/// A [`Driver`] in the simulator: perceives each step and hands the percept to the driver
/// (module docs). Without an ego, or when perceiving fails (which valid worlds do not), it
/// brakes and counts the step in [`Perceiving::failures`].
#[derive(Debug)]
pub struct Perceiving<D> {
    driver: D,
    perceiver: Perceiver,
    failures: u64,
    last_error: Option<String>,
}

impl<D: Driver> Perceiving<D> {
    /// `driver` with a perceiver of its [`Driver::perception`].
    pub fn new(driver: D) -> Result<Perceiving<D>, DriveError> {
        let perceiver = Perceiver::new(driver.perception())?;
        Ok(Perceiving {
            driver,
            perceiver,
            failures: 0,
            last_error: None,
        })
    }

    /// The driver.
    pub fn driver(&self) -> &D {
        &self.driver
    }

    /// The driver, taken back out of the adapter.
    pub fn into_driver(self) -> D {
        self.driver
    }

    /// The driver, mutably (to attach a recorder).
    pub fn driver_mut(&mut self) -> &mut D {
        &mut self.driver
    }

    /// Steps on which perceiving failed, and the last error.
    pub fn failures(&self) -> (u64, Option<&str>) {
        (self.failures, self.last_error.as_deref())
    }
}

impl<D: Driver> Agent for Perceiving<D> {
    fn name(&self) -> &str {
        self.driver.name()
    }

    fn act(&mut self, obs: &Observation<'_>) -> Control {
        match self.perceiver.perceive(obs) {
            Ok(Some(percept)) => self.driver.drive(&percept),
            Ok(None) => Control::BRAKE,
            Err(e) => {
                self.failures += 1;
                self.last_error = Some(e.to_string());
                Control::BRAKE
            }
        }
    }
}
