//! Export of a trained policy for deployment: dependency-free C99 ([`c`]) and ONNX ([`onnx`]),
//! both from the plain-data [`model::Model`] of a run directory. Imports the run machinery only
//! to read the run directory (`run.json`, `config.toml`, `model.safetensors`).

pub mod c;
pub mod model;
pub mod onnx;

use std::path::{Path, PathBuf};

use anyhow::Result;

pub use c::Precision;
pub use model::Model;

use crate::io::{create_dir, write_atomic};

/// What `ssac export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// `policy.h` and `policy.c` (C99, only `<math.h>`).
    C,
    /// `policy.onnx` (IR 7, opset 13, float32).
    Onnx,
}

/// Exports the policy of the run directory `run` into the directory `out`; returns the files
/// written.
pub fn export(
    run: &Path,
    format: Format,
    precision: Precision,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let model = Model::from_run(run)?;
    let source = run.display().to_string();
    create_dir(out)?;
    let mut written = Vec::new();
    match format {
        Format::C => {
            let (h, c) = c::generate(&model, precision, &source);
            for (name, text) in [("policy.h", h), ("policy.c", c)] {
                let path = out.join(name);
                write_atomic(&path, text.as_bytes())?;
                written.push(path);
            }
        }
        Format::Onnx => {
            let path = out.join("policy.onnx");
            write_atomic(&path, &onnx::encode(&model, &source))?;
            written.push(path);
        }
    }
    Ok(written)
}
