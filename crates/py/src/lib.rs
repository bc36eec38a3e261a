//! `tarmac._native`, the compiled core of the `tarmac` Python package (`python/`): the driving
//! environment over the simulator and the percept ([`env::Env`]), the driver registry and its
//! agents ([`agent::Agent`]), the differentiable cost ([`cost::cost`]), and the package's
//! exception.
//!
//! Only this crate depends on pyo3. The Python layer (`python/tarmac/`) wraps it in Gymnasium's
//! API; everything here takes and returns plain numbers, strings and numpy arrays.

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod agent;
mod core;
mod cost;
mod data;
mod env;
mod evaluate;
mod planner;
mod vector;

create_exception!(
    _native,
    TarmacError,
    PyException,
    "An error of Tarmac's Rust core (a map, route, model or simulator error); the message names \
     the file and place."
);

/// A [`TarmacError`] carrying `e`'s message.
pub(crate) fn tarmac_err(e: impl std::fmt::Display) -> PyErr {
    TarmacError::new_err(e.to_string())
}

/// Runs `f`, turning a Rust panic (a bug in Tarmac, never the caller's fault) into a
/// [`TarmacError`] rather than pyo3's `PanicException`, which `except Exception` does not catch.
/// An object whose method panicked should be reset or rebuilt before further use.
pub(crate) fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic without a message".into());
        Err(TarmacError::new_err(format!(
            "internal error in Tarmac's Rust core (please report it): {message}"
        )))
    })
}

/// Panics with `message` inside [`guard`]: the package's tests check with it that a Rust panic
/// reaches Python as a `TarmacError`.
#[pyfunction]
fn _panic_probe(message: &str) -> PyResult<()> {
    guard(|| panic!("{message}"))
}

/// The driver registry as a list of `{"name", "description", "privileged"}` dicts, in name order.
#[pyfunction]
fn agents(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    crate::guard(|| {
        tarmac_learn::agents::registry()
            .entries()
            .map(|e| {
                let d = PyDict::new(py);
                d.set_item("name", e.name())?;
                d.set_item("description", e.description())?;
                d.set_item("privileged", e.privileged())?;
                Ok(d)
            })
            .collect()
    })
}

/// The Rust core's version (the workspace version).
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("TarmacError", m.py().get_type::<TarmacError>())?;
    m.add_function(wrap_pyfunction!(agents, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_probe, m)?)?;
    m.add_function(wrap_pyfunction!(cost::cost, m)?)?;
    m.add_function(wrap_pyfunction!(cost::cost_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_ego_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_world_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_class::<env::Env>()?;
    m.add_class::<agent::Agent>()?;
    m.add_class::<vector::VectorEnv>()?;
    m.add_class::<planner::Planner>()?;
    Ok(())
}
