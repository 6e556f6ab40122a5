//! `ssac._ssac`: the Rust side of the Python package `ssac` (python/ssac/).
//!
//! - [`envs`]: the systems as Gymnasium-style environments (one scalar environment per system,
//!   the SIMD-batched acrobot for vector environments);
//! - [`controller`]: trained runs and built-in controllers, and rollouts as `ssac simulate`;
//! - [`train`]: `ssac train` in-process.
//!
//! Everything goes through the library's own code paths (the ones the CLI runs); this crate
//! only converts between Python and Rust. The Gymnasium classes themselves are Python
//! (python/ssac/envs.py).

use std::path::PathBuf;

use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use ssac::config::Config;

mod controller;
mod envs;
mod train;

create_exception!(
    _ssac,
    SsacError,
    PyValueError,
    "An invalid argument, configuration value or run directory (the message says which)."
);

/// An `anyhow` error as `SsacError`, with its whole chain of context.
pub(crate) fn py_err(e: anyhow::Error) -> PyErr {
    SsacError::new_err(format!("{e:#}"))
}

/// The configuration as the CLI builds it: defaults, `--preset`, `--config FILE`, `--set`s.
pub(crate) fn load_config(
    config: Option<PathBuf>,
    preset: Option<String>,
    set: &[String],
) -> PyResult<Config> {
    Config::load_preset(preset.as_deref(), config.as_deref(), set).map_err(py_err)
}

#[pymodule]
fn _ssac(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SsacError", m.py().get_type::<SsacError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    envs::register(m)?;
    controller::register(m)?;
    train::register(m)?;
    Ok(())
}
