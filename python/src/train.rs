//! `ssac train` in-process: the arguments are parsed by the CLI's own parser and run by its
//! own `train` command, so every flag and `--set` key means what it means on the command line.

use clap::Parser;
use pyo3::prelude::*;

use ssac::cli::{Cli, Command, run};

use crate::{SsacError, py_err};

/// Runs `ssac ARGS...` for a `train` command line (global options first, e.g.
/// `["--set", "ssac.gate.data_steps=20000", "train", "--algo", "ssac", "--out", "runs/x"]`),
/// with the GIL released while it trains.
#[pyfunction]
fn train(py: Python<'_>, args: Vec<String>) -> PyResult<()> {
    let argv = std::iter::once("ssac".to_string()).chain(args);
    let cli = Cli::try_parse_from(argv).map_err(|e| SsacError::new_err(e.to_string()))?;
    if !matches!(cli.command, Command::Train(_)) {
        return Err(SsacError::new_err(
            "ssac.train runs `train` command lines only",
        ));
    }
    py.detach(|| run(cli)).map_err(py_err)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(train, m)?)?;
    Ok(())
}
