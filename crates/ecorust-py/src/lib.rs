//! `ecorust._core`: the compiled module. Thin bindings only (STYLE: extract inputs, call the
//! core with the GIL released, convert the result). Each submodule mirrors one core crate.

use pyo3::prelude::*;

mod control;
mod emission;
mod errors;
mod flow;
mod scenario;

/// The compiled extension module `ecorust._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(errors::_raise_for_test, m)?)?;
    control::register(m)?;
    emission::register(m)?;
    flow::register(m)?;
    scenario::register(m)?;
    Ok(())
}
