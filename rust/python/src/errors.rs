//! Every Python exception the extension raises, in one place.

use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::PyErr;

create_exception!(_native, ConfigError, PyValueError, "A configuration (rig, target, hand) is invalid; the message names the field.");
create_exception!(_native, DpmError, PyRuntimeError, "The shared memory (iceoryx2) failed.");

/// A bad configuration: ConfigError.
pub fn config(e: impl ToString) -> PyErr {
    ConfigError::new_err(e.to_string())
}

/// The DPM failed: DpmError.
pub fn dpm(e: String) -> PyErr {
    DpmError::new_err(e)
}

/// A bad argument to one call (a command vector, a hand sample): ValueError.
pub fn value(e: impl ToString) -> PyErr {
    PyValueError::new_err(e.to_string())
}
