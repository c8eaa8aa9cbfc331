//! The one conversion point from Rust errors to the Python `EcorustError` hierarchy
//! (`python/ecorust/exceptions.py`, DESIGN §3), and the one helper that releases the GIL.
//!
//! Every binding returns `PyResult<T>`; core errors become `CoreError` by `?` and then a typed
//! Python exception by `From<CoreError> for PyErr`. `detach` also catches a panic of the core so
//! that no Rust panic ever crosses into Python (it becomes `EcorustError`).

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Which Python exception class an error becomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `ecorust.exceptions.EcorustError` (internal errors, caught panics).
    Ecorust,
    /// `DataError`: bad input file, column or value.
    Data,
    /// `ConfigError`: bad option.
    Config,
    /// `SolverError`: no solution / infeasible.
    Solver,
    /// `ModelError`: bad model file.
    Model,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Kind::Ecorust => "EcorustError",
            Kind::Data => "DataError",
            Kind::Config => "ConfigError",
            Kind::Solver => "SolverError",
            Kind::Model => "ModelError",
        }
    }
}

/// An error from any core crate, tagged with its Python class.
#[derive(Debug)]
pub struct CoreError {
    kind: Kind,
    message: String,
}

impl CoreError {
    /// Build an error of the given kind.
    pub fn new(kind: Kind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }
}

impl From<ecorust_emission::EmissionError> for CoreError {
    fn from(error: ecorust_emission::EmissionError) -> Self {
        use ecorust_emission::EmissionError as E;
        let kind = match &error {
            E::Data(_) => Kind::Data,
            E::Config(_) => Kind::Config,
            E::Model(_) => Kind::Model,
        };
        CoreError::new(kind, error.to_string())
    }
}

impl From<ecorust_flow::FlowError> for CoreError {
    fn from(error: ecorust_flow::FlowError) -> Self {
        use ecorust_flow::FlowError as E;
        let kind = match &error {
            E::Data(_) => Kind::Data,
            E::Config(_) => Kind::Config,
            E::Solver(_) => Kind::Solver,
        };
        CoreError::new(kind, error.to_string())
    }
}

impl From<ecorust_scenario::ScenarioError> for CoreError {
    fn from(error: ecorust_scenario::ScenarioError) -> Self {
        use ecorust_scenario::ScenarioError as E;
        let kind = match &error {
            E::Data(_) => Kind::Data,
            E::Config(_) => Kind::Config,
        };
        CoreError::new(kind, error.to_string())
    }
}

impl From<ecorust_control::ControlError> for CoreError {
    fn from(error: ecorust_control::ControlError) -> Self {
        use ecorust_control::ControlError as E;
        let kind = match &error {
            E::Data(_)
            | E::Unknown(_)
            | E::Length { .. }
            | E::Shape { .. }
            | E::SignalLink { .. }
            | E::OneHot { .. }
            | E::NoLink { .. }
            | E::UnknownVehicle { .. }
            | E::DemandRow { .. } => Kind::Data,
            E::Config(_) | E::Setting { .. } | E::NoRun { .. } => Kind::Config,
        };
        CoreError::new(kind, error.to_string())
    }
}

impl From<CoreError> for PyErr {
    fn from(error: CoreError) -> Self {
        Python::attach(|py| {
            let class = py
                .import("ecorust.exceptions")
                .and_then(|module| module.getattr(error.kind.class_name()));
            match class {
                Ok(class) => match class.call1((error.message.clone(),)) {
                    Ok(instance) => PyErr::from_value(instance),
                    Err(call_error) => call_error,
                },
                // The Python package is always importable when `_core` is; this path only
                // guards against a broken installation.
                Err(_) => PyRuntimeError::new_err(error.message),
            }
        })
    }
}

/// Run `work` with the GIL released, turning a panic into `EcorustError`.
///
/// Inputs must be extracted into owned Rust values before the call (STYLE: tokenizers).
pub fn detach<T, E, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    T: Send,
    E: Into<CoreError> + Send,
    F: FnOnce() -> Result<T, E> + Send,
{
    let outcome = py.detach(|| catch_unwind(AssertUnwindSafe(work)));
    match outcome {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(error)) => Err(PyErr::from(error.into())),
        Err(payload) => {
            let detail = payload
                .downcast_ref::<&str>()
                .map(|text| (*text).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(PyErr::from(CoreError::new(
                Kind::Ecorust,
                format!("internal error in the Rust core (please report): {detail}"),
            )))
        }
    }
}

/// Raise each error kind from Rust, for the tests of the conversion point.
#[pyfunction]
pub fn _raise_for_test(py: Python<'_>, kind: &str) -> PyResult<()> {
    let kind = match kind {
        "data" => Kind::Data,
        "config" => Kind::Config,
        "solver" => Kind::Solver,
        "model" => Kind::Model,
        "panic" => {
            return detach(py, || -> Result<(), CoreError> {
                #[allow(clippy::panic)]
                {
                    panic!("deliberate test panic")
                }
            })
        }
        _ => Kind::Ecorust,
    };
    Err(CoreError::new(kind, format!("test error of kind `{kind:?}`")).into())
}
