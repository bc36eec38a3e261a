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
mod env;
mod evaluate;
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

/// The driver registry as a list of `{"name", "description", "privileged"}` dicts, in name order.
#[pyfunction]
fn agents(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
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
    m.add_function(wrap_pyfunction!(cost::cost, m)?)?;
    m.add_function(wrap_pyfunction!(cost::cost_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_class::<env::Env>()?;
    m.add_class::<agent::Agent>()?;
    m.add_class::<vector::VectorEnv>()?;
    Ok(())
}
