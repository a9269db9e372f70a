//! One way to run core work from Python: release the GIL, keep panics from crossing into
//! Python, and turn core errors into the Python exception that fits them.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// Maps a core error to a Python exception.
pub fn to_pyerr(err: planner_core::Error) -> PyErr {
    match err {
        planner_core::Error::InvalidArgument { .. } => PyValueError::new_err(err.to_string()),
    }
}

/// Runs `f` with the GIL released. A core error becomes its Python exception; a panic (a bug:
/// the core is written never to panic) becomes a RuntimeError instead of aborting Python.
pub fn run_detached<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> planner_core::Result<T> + Send,
{
    match py.detach(|| catch_unwind(AssertUnwindSafe(f))) {
        Ok(result) => result.map_err(to_pyerr),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(PyRuntimeError::new_err(format!(
                "internal error in the offroad planner core (please report it): {msg}"
            )))
        }
    }
}
